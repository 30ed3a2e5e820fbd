"""Emissivity, reflected-temperature and atmospheric correction of thermal textures.

Texels are *apparent* temperatures (°C) as the camera software produced them, possibly already
computed with an emissivity ``image_emissivity`` and reflected temperature
``image_reflected_C``. The correction is non-destructive: callers keep the apparent values and
derive object temperatures with :func:`correct`; :func:`apparent` is the forward model.

Signal model (docs/radiometry.md), with S = σT⁴ ("broadband") or the Planck radiance
integrated over the band ("band", 8-14 µm by default)::

    S_measured = ε τ S_obj + (1 − ε) τ S_refl + (1 − τ) S_atm

All functions are vectorised with numpy broadcasting; NaN propagates as NaN. No bpy here.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

ZERO_C = 273.15
C1L = 1.191042972e8
"""First radiation constant for radiance, 2hc², in W·µm⁴·m⁻²·sr⁻¹."""
C2 = 14387.77
"""Second radiation constant hc/k in µm·K."""
SIGMA = 5.670374419e-8
"""Stefan-Boltzmann constant in W·m⁻²·K⁻⁴."""

GLASS_IEC_62446_3 = [(10.0, 0.88), (35.0, 0.88), (40.0, 0.87), (45.0, 0.86), (50.0, 0.85),
                     (55.0, 0.83), (60.0, 0.80), (65.0, 0.76), (70.0, 0.70), (75.0, 0.60),
                     (80.0, 0.44)]
"""Emissivity of glass against view angle from the normal (degrees), IEC TS 62446-3."""

MODELS = ("band", "broadband")

_GL_NODES = 20          # Gauss-Legendre nodes over the band: relative error ~1e-15
_CHUNK = 1 << 16        # elements per chunk, bounds memory to _CHUNK × _GL_NODES doubles


@lru_cache(maxsize=16)
def _gauss_legendre(band: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = float(band[0]), float(band[1])
    if not (0.0 < lo < hi):
        raise ValueError(f"band must be (low, high) in µm with 0 < low < high, got {band}")
    x, w = np.polynomial.legendre.leggauss(_GL_NODES)
    lam = 0.5 * (hi - lo) * x + 0.5 * (hi + lo)
    return lam, 0.5 * (hi - lo) * w


def _band(band) -> tuple[float, float]:
    return (float(band[0]), float(band[1]))


def _band_integrals(T: np.ndarray, band, derivative: bool):
    """Band radiance (and dL/dT) of a flat array of finite positive kelvin temperatures."""
    lam, w = _gauss_legendre(_band(band))
    L = np.empty_like(T)
    dL = np.empty_like(T) if derivative else None
    for start in range(0, T.size, _CHUNK):
        t = T[start:start + _CHUNK, None]
        x = C2 / (lam[None, :] * t)
        with np.errstate(over="ignore"):
            em1 = np.expm1(x)
            spectral = C1L / lam ** 5 / em1
            L[start:start + _CHUNK] = spectral @ w
            if derivative:
                # dB/dT = B · x eᵡ / ((eᵡ − 1) T), written to stay finite when eᵡ overflows
                ratio = np.where(np.isfinite(em1), (em1 + 1.0) / em1, 1.0)
                dL[start:start + _CHUNK] = (spectral * x * ratio / t) @ w
    return L, dL


def band_radiance(T_kelvin, band=(8.0, 14.0)) -> np.ndarray:
    """Planck radiance integrated over ``band`` (µm) in W·m⁻²·sr⁻¹, for T in kelvin.

    20-node Gauss-Legendre quadrature of c1/λ⁵/(exp(c2/λT) − 1) (relative error ~1e-15).
    T ≤ 0 gives 0; NaN gives NaN.
    """
    T = np.asarray(T_kelvin, dtype=float)
    flat = T.ravel()
    out = np.full(flat.shape, np.nan)
    ok = np.isfinite(flat) & (flat > 0)
    out[np.isfinite(flat) & (flat <= 0)] = 0.0
    out[np.isposinf(flat)] = np.inf
    if ok.any():
        out[ok] = _band_integrals(flat[ok], band, derivative=False)[0]
    return out.reshape(T.shape)


@lru_cache(maxsize=16)
def _inverse_table(band: tuple[float, float]):
    T = np.geomspace(20.0, 20000.0, 2000)
    L, _ = _band_integrals(T, band, derivative=False)
    keep = L > 0
    return np.log(L[keep]), np.log(T[keep])


def inverse_band_radiance(L, band=(8.0, 14.0)) -> np.ndarray:
    """Kelvin temperature whose band radiance (W·m⁻²·sr⁻¹, as :func:`band_radiance`) is L.

    Table start then Newton iterations to |ΔT| < 1e-9 K. L ≤ 0 (no physical temperature, e.g.
    an over-correction) and NaN give NaN.
    """
    L = np.asarray(L, dtype=float)
    flat = L.ravel()
    out = np.full(flat.shape, np.nan)
    ok = np.isfinite(flat) & (flat > 0)
    if ok.any():
        target = flat[ok]
        logL, logT = _inverse_table(_band(band))
        T = np.exp(np.interp(np.log(target), logL, logT))
        active = np.ones(T.shape, dtype=bool)
        for _ in range(60):
            idx = np.nonzero(active)[0]
            if idx.size == 0:
                break
            Lt, dL = _band_integrals(T[idx], band, derivative=True)
            step = (Lt - target[idx]) / dL
            new = T[idx] - step
            new = np.where(new > 0, new, 0.5 * T[idx])   # never leave T > 0
            T[idx] = new
            active[idx] = np.abs(step) > 1e-9 * np.maximum(1.0, new * 1e-3)
        out[ok] = T
    return out.reshape(L.shape)


def _signal(T_kelvin, model, band):
    if model == "band":
        return band_radiance(T_kelvin, band)
    if model == "broadband":
        T = np.asarray(T_kelvin, dtype=float)
        return SIGMA * np.where(T > 0, T, 0.0) ** 4 + np.where(np.isnan(T), np.nan, 0.0)
    raise ValueError(f"model must be one of {MODELS}, got {model!r}")


def _temperature(S, model, band):
    if model == "band":
        return inverse_band_radiance(S, band)
    S = np.asarray(S, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.where(S > 0, np.abs(S / SIGMA) ** 0.25, np.nan)


def _check_fraction(name, value):
    v = np.asarray(value, dtype=float)
    with np.errstate(invalid="ignore"):
        bad = np.isfinite(v) & ((v <= 0) | (v > 1))
    if bad.any():
        raise ValueError(f"{name} must be in (0, 1], got values such as {v[bad].ravel()[0]}")
    return v


def _transfer(T_in_C, eps_in, refl_in_C, tau_in, atm_in_C,
              eps_out, refl_out_C, tau_out, atm_out_C, model, band):
    """Signal of T_in seen through (eps_in, tau_in, ...) solved for T with (eps_out, ...)."""
    e_in = _check_fraction("emissivity", eps_in)
    e_out = _check_fraction("emissivity", eps_out)
    t_in = _check_fraction("tau", tau_in)
    t_out = _check_fraction("tau", tau_out)
    T_in = np.asarray(T_in_C, dtype=float)
    r_in = np.asarray(refl_in_C, dtype=float)
    r_out = np.asarray(refl_out_C, dtype=float)
    a_in = np.asarray(atm_in_C, dtype=float)
    a_out = np.asarray(atm_out_C, dtype=float)

    def sig(t_c):
        return _signal(np.asarray(t_c, dtype=float) + ZERO_C, model, band)

    measured = (e_in * t_in * sig(T_in) + (1.0 - e_in) * t_in * sig(r_in)
                + (1.0 - t_in) * sig(a_in))
    s_obj = (measured - (1.0 - e_out) * t_out * sig(r_out)
             - (1.0 - t_out) * sig(a_out)) / (e_out * t_out)
    T_out = _temperature(s_obj, model, band) - ZERO_C
    # Same parameters in and out: the texel is returned unchanged, bit for bit.
    same = ((e_in == e_out) & (t_in == t_out) & ((e_in == 1.0) | (r_in == r_out))
            & ((t_in == 1.0) | (a_in == a_out)))
    T_out = np.where(same, T_in, T_out)
    return T_out if T_out.ndim else T_out[()]


def _defaults(reflected_C, image_reflected_C, atmosphere_C, image_atmosphere_C):
    """Unset temperatures of correct()/apparent(): image_reflected_C and atmosphere_C default
    to reflected_C, image_atmosphere_C to atmosphere_C."""
    if image_reflected_C is None:
        image_reflected_C = reflected_C
    if atmosphere_C is None:
        atmosphere_C = reflected_C
    if image_atmosphere_C is None:
        image_atmosphere_C = atmosphere_C
    return image_reflected_C, atmosphere_C, image_atmosphere_C


def correct(T_apparent_C, emissivity, reflected_C, model="band", band=(8.0, 14.0),
            image_emissivity=1.0, image_reflected_C=None, tau=1.0, atmosphere_C=None,
            image_tau=1.0, image_atmosphere_C=None):
    """Object temperature (°C) from apparent temperatures (°C).

    First the camera's own correction (``image_emissivity``, ``image_reflected_C``, and
    optionally ``image_tau``/``image_atmosphere_C``) is undone to get the measured signal S;
    then S_obj = [S − (1−ε)τ S_refl − (1−τ) S_atm]/(ετ) with the new ``emissivity``,
    ``reflected_C`` (°C), ``tau`` and ``atmosphere_C`` (°C) and inverted to a temperature.
    ``model`` is "band" (Planck over ``band`` in µm) or "broadband" (σT⁴). Every argument may be
    an array (per texel), broadcast together. Defaults: ``image_reflected_C`` = ``reflected_C``,
    ``atmosphere_C`` = ``reflected_C``, ``image_atmosphere_C`` = ``atmosphere_C``. A signal that
    leaves no positive object radiance gives NaN; emissivities and τ must be in (0, 1].
    """
    image_reflected_C, atmosphere_C, image_atmosphere_C = _defaults(
        reflected_C, image_reflected_C, atmosphere_C, image_atmosphere_C)
    return _transfer(T_apparent_C, image_emissivity, image_reflected_C, image_tau,
                     image_atmosphere_C, emissivity, reflected_C, tau, atmosphere_C,
                     model, band)


def apparent(T_object_C, emissivity, reflected_C, model="band", band=(8.0, 14.0),
             image_emissivity=1.0, image_reflected_C=None, tau=1.0, atmosphere_C=None,
             image_tau=1.0, image_atmosphere_C=None):
    """Forward model, the inverse of :func:`correct` (same arguments): the apparent
    temperature (°C) a camera set to ``image_emissivity``/``image_reflected_C`` shows for an
    object at ``T_object_C`` (°C) with ``emissivity``, ``reflected_C``, ``tau``, ``atmosphere_C``.
    """
    image_reflected_C, atmosphere_C, image_atmosphere_C = _defaults(
        reflected_C, image_reflected_C, atmosphere_C, image_atmosphere_C)
    return _transfer(T_object_C, emissivity, reflected_C, tau, atmosphere_C,
                     image_emissivity, image_reflected_C, image_tau, image_atmosphere_C,
                     model, band)


def water_vapour(humidity_percent, atmosphere_C):
    """FLIR H2O term: RH/100 · exp(1.5587 + 0.06939 t − 0.00027816 t² + 6.8455e−7 t³), t in °C."""
    t = np.asarray(atmosphere_C, dtype=float)
    rh = np.asarray(humidity_percent, dtype=float)
    return rh / 100.0 * np.exp(1.5587 + 0.06939 * t - 0.00027816 * t ** 2 + 6.8455e-7 * t ** 3)


def atmospheric_transmission(distance_m, humidity_percent, atmosphere_C, X=1.9, a1=0.006569,
                             a2=0.01262, b1=-0.002276, b2=-0.00667):
    """Atmospheric transmission τ (FLIR model) over ``distance_m`` (m, per texel allowed) at
    relative humidity ``humidity_percent`` (%) and air temperature ``atmosphere_C`` (°C):
    τ = X·exp(−√d (α1 + β1 √H2O)) + (1−X)·exp(−√d (α2 + β2 √H2O)). τ(0) = 1.
    """
    d = np.asarray(distance_m, dtype=float)
    with np.errstate(invalid="ignore"):
        if (d < 0).any():
            raise ValueError("distance_m must be >= 0")
        rh = np.asarray(humidity_percent, dtype=float)
        if ((rh < 0) | (rh > 100)).any():
            raise ValueError("humidity_percent must be in [0, 100]")
    sq_h2o = np.sqrt(water_vapour(humidity_percent, atmosphere_C))
    sq_d = np.sqrt(d)
    tau = (X * np.exp(-sq_d * (a1 + b1 * sq_h2o))
           + (1.0 - X) * np.exp(-sq_d * (a2 + b2 * sq_h2o)))
    return tau if tau.ndim else tau[()]


def fresnel_emissivity(normal_emissivity, angle_deg):
    """Directional emissivity at ``angle_deg`` from the normal (degrees, 0-90) of a dielectric
    with real index n = (1+√(1−ε_n))/(1−√(1−ε_n)), so that ε(0) = ε_n; ε = 1 − (Rs + Rp)/2
    (unpolarised Fresnel). ε_n = 1 stays 1; angles outside [0, 90] give NaN.
    """
    eps_n = _check_fraction("normal_emissivity", normal_emissivity)
    theta = np.radians(np.asarray(angle_deg, dtype=float))
    r = np.sqrt(1.0 - eps_n)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = (1.0 + r) / (1.0 - r)
        c = np.cos(theta)
        s2 = np.sin(theta) ** 2
        ct = np.sqrt(1.0 - s2 / n ** 2)
        rs = (c - n * ct) / (c + n * ct)
        rp = (n * c - ct) / (n * c + ct)
        eps = 1.0 - 0.5 * (rs ** 2 + rp ** 2)
    eps = np.where(eps_n == 1.0, 1.0, eps)
    eps = np.where(np.isclose(theta, np.pi / 2) & (eps_n < 1.0), 0.0, eps)
    deg = np.degrees(theta)
    eps = np.where((deg < 0) | (deg > 90) | np.isnan(deg) | np.isnan(eps_n), np.nan, eps)
    return eps if eps.ndim else eps[()]


def table_emissivity(angle_deg, table=GLASS_IEC_62446_3):
    """Emissivity at ``angle_deg`` (degrees from the normal) by linear interpolation in a list
    of (angle, ε) pairs; angles before the first entry take its ε, after the last take the
    last ε. NaN gives NaN.
    """
    pts = sorted((float(a), float(e)) for a, e in table)
    if not pts:
        raise ValueError("table is empty")
    a = np.asarray(angle_deg, dtype=float)
    eps = np.interp(a, [p[0] for p in pts], [p[1] for p in pts])
    eps = np.where(np.isnan(a), np.nan, eps)
    return eps if eps.ndim else eps[()]
