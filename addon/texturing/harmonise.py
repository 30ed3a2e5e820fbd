"""Per-image offset (and gain) harmonisation from where the images overlap on the surface.
No bpy. Opt-in: measured values are changed only when the user asks (docs/fusion.md#harmonisation).

Uncooled microbolometers drift between shutter calibrations, so overlapping images of the same
surface disagree by kelvins. The model: image k measures

    T_k(p) = T_true(p) - o_k                       (mode "offsets")
    T_k(p) = T_pivot + (T_true(p) - T_pivot - o_k) / g_k      (mode "gains")

and the harmonised image is T'_k = T_k + o_k, or T'_k = T_pivot + g_k (T_k - T_pivot) + o_k
(°C; T_pivot = the survey's weighted mean temperature, so that gains do not move the level).
The corrections are estimated from the texels seen by several views (the fusion's samples and
weights w_tk, addon.texturing.projection.view_samples_steps): per texel t, m_t is the weighted
mean of its harmonised samples, and

    minimise  sum_t sum_k  a_tk (T'_tk - m_t)^2,    a_tk = w_tk * huber(r_tk / (1.5 sigma))

over the corrections, with m_t eliminated (a linear least-squares problem), re-weighted a few
times (IRLS) so that reflections and moving objects, which disagree with the other views,
count less: huber(x) = min(1, 1/|x|), sigma = 1.4826 * the median |r| of the last
iteration. The level is a constraint: by default the offsets have a weighted mean of zero
(weights: each image's total sample weight c_k) and the gains a weighted mean of one; or the
reference image's correction is zero (offset 0, gain 1). Uncertainties are the formal ones of
the last iteration (sigma^2 times the constrained normal matrix's inverse), scaled by the
square root of the texels per image pixel (neighbouring texels read the same pixels, so their
residuals are not independent).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import SurveyError

MODES = ("offsets", "gains")
#: Texels sampled for the estimate at most (spread evenly over the surface).
MAX_TEXELS = 200_000
ITERATIONS = 8
HUBER_K = 1.5
#: Up to this many parameters the normal matrix is summed in dense blocks of DENSE_CHUNK
#: texels (BLAS); beyond, over the pairs of each texel's samples.
DENSE_MAX_PARAMETERS = 600
DENSE_CHUNK = 8192


@dataclass(frozen=True)
class HarmoniseOptions:
    """``mode``: "offsets" or "gains" (gains and offsets); ``reference``: the name of the
    view whose level is kept (None: the weighted mean of the offsets is zero)."""

    mode: str = "offsets"
    reference: str | None = None
    max_texels: int = MAX_TEXELS

    def as_dict(self) -> dict:
        return {"mode": self.mode, "reference": self.reference,
                "max_texels": self.max_texels}


@dataclass
class Harmonisation:
    """Corrections per image (in the survey's view order): T' = pivot + gain (T - pivot) +
    offset (°C); the *_std are 1-sigma uncertainties (K, and for gains unitless)."""

    mode: str
    offsets: np.ndarray
    gains: np.ndarray
    offset_std: np.ndarray
    gain_std: np.ndarray
    pivot_C: float
    anchor: str                   # "weighted mean" or "reference <name>"
    weights: np.ndarray           # c_k: each image's total sample weight
    samples: np.ndarray           # samples per image used
    texels: int                   # texels with two or more views
    rms_before: float             # weighted rms of the views' spread about m_t, K
    rms_after: float
    sigma: float                  # the robust residual scale of the last iteration, K
    iterations: int
    extra: dict = field(default_factory=dict)

    def apply(self, k: int, image: np.ndarray) -> np.ndarray:
        """Image k harmonised (float32 °C; NaN stays NaN)."""
        img = np.asarray(image, np.float64)
        if self.mode == "gains":
            out = self.pivot_C + self.gains[k] * (img - self.pivot_C) + self.offsets[k]
        else:
            out = img + self.offsets[k]
        return out.astype(np.float32)

    def report(self, keys: list[str]) -> dict:
        """report.json's "harmonisation" section."""
        per = {}
        for k, key in enumerate(keys):
            e = {"offset_K": float(self.offsets[k]), "offset_std_K": float(self.offset_std[k]),
                 "samples": int(self.samples[k]), "weight": float(self.weights[k])}
            if self.mode == "gains":
                e.update(gain=float(self.gains[k]), gain_std=float(self.gain_std[k]))
            per[key] = e
        return {"mode": self.mode, "anchor": self.anchor, "pivot_C": self.pivot_C,
                "model": ("T' = T + offset" if self.mode == "offsets" else
                          "T' = pivot + gain (T - pivot) + offset"),
                "texels": self.texels, "iterations": self.iterations,
                "spread_rms_before_K": self.rms_before, "spread_rms_after_K": self.rms_after,
                "robust_sigma_K": self.sigma, "images": per, **self.extra}


def estimate(samples, n_views: int, options: HarmoniseOptions, names: list[str],
             texels_per_pixel: float = 1.0) -> Harmonisation:
    """The corrections from ``samples`` (addon.texturing.projection.ViewSamples over
    ``n_views`` views named ``names``); SurveyError when the views do not overlap enough
    (an image that shares no texel with another cannot be corrected)."""
    if options.mode not in MODES:
        raise SurveyError(f"unknown harmonisation mode {options.mode!r}.",
                          hint="Use offsets or gains.")
    t, v, w, T = _multi_view(samples)
    ref = None
    if options.reference is not None:
        if options.reference not in names:
            raise SurveyError(f"the harmonisation reference '{options.reference}' is not an "
                              "image of the survey.", hint="Give an image name (its file stem) "
                                                           f"such as '{names[0]}'.")
        ref = names.index(options.reference)
    c = np.bincount(v, weights=w, minlength=n_views)
    counts = np.bincount(v, minlength=n_views)
    lonely = [names[k] for k in range(n_views) if counts[k] == 0]
    if len(t) == 0:
        raise SurveyError("no texel is seen by two images, so the images' offsets cannot be "
                          "compared.", hint="Harmonise only surveys whose images overlap.")
    pivot = float(np.sum(w * T) / np.sum(w))
    gains = options.mode == "gains"
    p = 2 * n_views if gains else n_views
    a = w.copy()
    theta = np.zeros(p)
    rms_before = _spread_rms(t, w, T)
    sigma = 0.0
    for it in range(ITERATIONS):
        A, b = _normal_equations(t, v, a, T - (pivot if gains else 0.0), n_views, gains)
        C, d = _constraints(c, n_views, gains, ref, lonely_mask=counts == 0)
        new, M = _solve(A, b, C, d)
        r = _residuals(t, v, a, T, new, n_views, gains, pivot)
        sigma = max(1.4826 * float(np.median(np.abs(r))), 1e-6)
        a = w * np.minimum(1.0, HUBER_K * sigma / np.maximum(np.abs(r), 1e-12))
        done = np.max(np.abs(new - theta)) < 1e-5
        theta = new
        if done:
            break
    r = _residuals(t, v, a, T, theta, n_views, gains, pivot)
    dof = max(len(r) - len(np.unique(t)) - p + len(d), 1)
    s2 = float(np.sum(a * r * r) / np.sum(a) * len(r) / dof)
    var = np.clip(np.diag(M), 0.0, None) * s2 * max(texels_per_pixel, 1.0)
    std = np.sqrt(var)
    off = (theta[n_views:] if gains else theta).copy()
    g = 1.0 + theta[:n_views] if gains else np.ones(n_views)
    if ref is not None:            # exactly what the constraint holds to 1e-10
        off[ref], g[ref] = 0.0, 1.0
    harm = Harmonisation(
        mode=options.mode, offsets=off, gains=g,
        offset_std=std[n_views:] if gains else std,
        gain_std=std[:n_views] if gains else np.zeros(n_views), pivot_C=pivot,
        anchor="weighted mean" if ref is None else f"reference {names[ref]}",
        weights=c, samples=counts, texels=int(len(np.unique(t))), rms_before=rms_before,
        rms_after=0.0, sigma=sigma, iterations=it + 1)
    T_h = _apply_samples(harm, v, T)
    harm.rms_after = _spread_rms(t, w, T_h)
    if lonely:
        harm.extra["not_overlapping"] = lonely
    return harm


def _multi_view(samples):
    """The samples of texels seen by two or more views, sorted by texel."""
    t = np.asarray(samples.texel, np.int64)
    order = np.argsort(t, kind="stable")
    t, v = t[order], np.asarray(samples.view, np.int64)[order]
    w, T = np.asarray(samples.w, np.float64)[order], np.asarray(samples.T, np.float64)[order]
    ok = np.isfinite(T) & (w > 0)
    t, v, w, T = t[ok], v[ok], w[ok], T[ok]
    _, inv, n = np.unique(t, return_inverse=True, return_counts=True)
    keep = n[inv] >= 2
    _, t = np.unique(inv[keep], return_inverse=True)      # texels 0 .. n - 1
    return t.astype(np.int64), v[keep], w[keep], T[keep]


def _texel_sums(t, x):
    n = int(t.max()) + 1 if len(t) else 0
    return np.bincount(t, weights=x, minlength=n)


def _spread_rms(t, w, T) -> float:
    """Weighted rms of the samples about their texel's weighted mean (K)."""
    W = _texel_sums(t, w)
    m = _texel_sums(t, w * T) / W
    r = T - m[t]
    return float(np.sqrt(np.sum(w * r * r) / np.sum(w)))


def _design(v, Tc, n_views, gains):
    """Per sample, the columns and values of its row of d (x = T + d . theta)."""
    if gains:
        return [(v, Tc), (n_views + v, np.ones_like(Tc))]
    return [(v, np.ones_like(Tc))]


def _normal_equations(t, v, a, Tc, n_views, gains):
    """A theta = b minimising sum_t [sum_s a_s x_s^2 - (sum_s a_s x_s)^2 / W_t] with
    x_s = T_s + d_s . theta (m_t eliminated): A = sum_t [sum_s a d d' - u_t u_t' / W_t],
    u_t = sum_s a_s d_s, b = -sum_t [sum_s a T d - (sum_s a T) u_t / W_t]. ``Tc``: T about
    the pivot (gains) or T; a constant shift of T cancels in b."""
    p = 2 * n_views if gains else n_views
    W = _texel_sums(t, a)
    cols = _design(v, Tc, n_views, gains)
    A = np.zeros(p * p)
    b = np.zeros(p)
    mean_t = (_texel_sums(t, a * Tc) / W)[t]
    for ci, di in cols:
        for cj, dj in cols:
            A += np.bincount(ci * p + cj, weights=a * di * dj, minlength=p * p)
        b += np.bincount(ci, weights=a * di * (Tc - mean_t), minlength=p)
    # u_t per (texel, column), then its outer product per texel over the texel's columns
    keys = np.concatenate([t * p + ci for ci, _ in cols])
    uk, inv = np.unique(keys, return_inverse=True)
    u = np.bincount(inv, weights=np.concatenate([a * di for _, di in cols]))
    kt, kc = uk // p, uk % p               # sorted by texel (keys are texel-major)
    scaled = u / np.sqrt(W[kt])
    if p <= DENSE_MAX_PARAMETERS:          # dense blocks of texels: one BLAS product each
        A = A.reshape(p, p)
        bounds = np.searchsorted(kt, np.arange(0, len(W) + DENSE_CHUNK, DENSE_CHUNK))
        for c0 in range(len(bounds) - 1):
            e0, e1 = bounds[c0], bounds[c0 + 1]
            if e0 == e1:
                continue
            rows = kt[e0:e1] - c0 * DENSE_CHUNK
            U = np.zeros((int(rows.max()) + 1, p))
            U[rows, kc[e0:e1]] = scaled[e0:e1]
            A -= U.T @ U
        return A, -b
    n_entries = np.bincount(kt, minlength=len(W))
    for off in range(int(n_entries.max()) if len(n_entries) else 0):
        i = np.arange(len(kt) - off)
        i = i[kt[i + off] == kt[i]]
        if not len(i):
            break
        val = scaled[i] * scaled[i + off]
        A -= np.bincount(kc[i] * p + kc[i + off], weights=val, minlength=p * p)
        if off:
            A -= np.bincount(kc[i + off] * p + kc[i], weights=val, minlength=p * p)
    return A.reshape(p, p), -b


def _constraints(c, n_views, gains, ref, lonely_mask):
    """C theta = d: the level (and the mean gain), and zero corrections for images that
    share no texel with another."""
    p = 2 * n_views if gains else n_views
    rows, rhs = [], []
    o0 = n_views if gains else 0
    row = np.zeros(p)
    if ref is None:
        row[o0:o0 + n_views] = c / c.sum()
    else:
        row[o0 + ref] = 1.0
    rows.append(row)
    rhs.append(0.0)
    if gains:
        row = np.zeros(p)
        if ref is None:
            row[:n_views] = c / c.sum()
        else:
            row[ref] = 1.0
        rows.append(row)
        rhs.append(0.0)
    for k in np.flatnonzero(lonely_mask):
        for base in ((0, n_views) if gains else (0,)):
            row = np.zeros(p)
            row[base + k] = 1.0
            rows.append(row)
            rhs.append(0.0)
    return np.array(rows), np.array(rhs)


def _solve(A, b, C, d):
    """theta minimising theta' A theta / 2 - b' theta subject to C theta = d (KKT), and the
    parameters' block of the KKT inverse (their covariance up to sigma^2)."""
    p, m = A.shape[0], C.shape[0]
    K = np.zeros((p + m, p + m))
    K[:p, :p] = A
    K[:p, p:] = C.T
    K[p:, :p] = C
    rhs = np.concatenate([b, d])
    Kinv = np.linalg.pinv(K, rcond=1e-12, hermitian=True)
    sol = Kinv @ rhs
    return sol[:p], Kinv[:p, :p]


def _apply_samples(h: Harmonisation, v, T):
    if h.mode == "gains":
        return h.pivot_C + h.gains[v] * (T - h.pivot_C) + h.offsets[v]
    return T + h.offsets[v]


def _residuals(t, v, a, T, theta, n_views, gains, pivot):
    """Harmonised samples minus their texel's weighted mean (weights a)."""
    if gains:
        x = pivot + (1.0 + theta[v]) * (T - pivot) + theta[n_views + v]
    else:
        x = T + theta[v]
    W = _texel_sums(t, a)
    m = _texel_sums(t, a * x) / W
    return x - m[t]


def image_noise(image: np.ndarray) -> float:
    """A robust estimate of an image's pixel noise (K): 1.4826 * the median absolute
    difference of horizontal neighbours / sqrt(2) (scene texture makes it an upper bound)."""
    img = np.asarray(image, np.float64)
    d = np.diff(img, axis=1)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(d)) / np.sqrt(2.0))


def disagreement_warning(std: np.ndarray, n: np.ndarray, noise: float,
                         factor: float = 3.0, floor_K: float = 0.3) -> str | None:
    """The report's warning when the views of a texel disagree much more than the images'
    noise (the fusion's std channel where n >= 2), else None."""
    sel = (n >= 2) & np.isfinite(std)
    if not sel.any():
        return None
    spread = float(np.median(std[sel]))
    limit = max(factor * (noise if np.isfinite(noise) else 0.0), floor_K)
    if spread <= limit:
        return None
    return (f"images disagree by {spread:.1f} K where they overlap (median spread of the "
            f"views per texel; image noise about {noise:.2f} K): the camera may have drifted "
            "between images; see --harmonise offsets (Harmonise in Project Thermal Images)")
