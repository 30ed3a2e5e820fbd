"""Regions of interest on a thermal texture, their statistics, and line profiles. No bpy.

A thermal texture is a per-texel temperature ``T`` (K,) in °C over the covered texels of a
``TexelSurface`` (NaN where no view saw the texel). Regions are boolean masks over those K
texels.

- Areas are 3D surface areas (m²), not texel counts: ``texel_areas`` gives every covered
  texel the share of its face's true 3D area (face area / texels of that face), so a region
  made of whole faces has exactly the area of those faces whatever the UV distortion.
- Statistics (``region_stats``) are area-weighted over the texels with a finite temperature.
- ``grow_region`` grows a temperature range (isotherm) from a seed texel over the SURFACE:
  across UV chart seams too (see its docstring for the approximation).
- ``line_profile`` samples the temperature along the surface between two surface points.

Exports: CSV and JSON for regions, CSV and a PNG plot (OpenCV, no matplotlib) for profiles.
No file is overwritten unless ``overwrite=True`` (SurveyError naming the file otherwise).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import SurveyError
from ..formats.png import rgb_of_bgr, write_png
from ..geometry import face_areas
from ..outputs import atomic_file, check_new, jsonable
from ..raycast import RayCaster
from .alarms import rule_areas

__all__ = [
    "texel_areas", "RegionStats", "region_from_faces", "region_stats", "delta_t",
    "surface_graph", "grow_region", "write_regions_csv", "write_regions_json",
    "line_profile", "texture_lookup", "write_profile_csv", "profile_png",
]


# ===================================================================================== areas

def texel_areas(atlas, surface) -> np.ndarray:
    """(K,) float64 m² of surface each covered texel stands for.

    Per face: the face's 3D area divided equally among its texels, so the sum over a face's
    texels is its true area (to rounding). ``rasterize(small_faces=True)`` gives most faces
    without a texel centre an ``extra`` texel, which is counted like any other. A face left
    with no texel at all (its centroid texel was taken by another face, UV overlaps dropped
    by rasterize, or ``small_faces=False``) gives its area to the covered texel under its UV
    centroid, else to the nearest covered texel within 8 texels; so the total equals the mesh
    area and only such faces' areas land on a neighbouring face's texel. Faces with unusable
    UVs (no atlas corners) and no covered texel nearby are left out.
    """
    Fa = np.asarray(atlas.faces, dtype=np.int64)
    Va = np.asarray(atlas.vertices, dtype=np.float64)
    nF = len(Fa)
    ok = np.all(Fa >= 0, axis=1)
    area = np.zeros(nF)
    area[ok] = face_areas(Va, Fa[ok])
    face = np.asarray(surface.face, dtype=np.int64)
    K = len(face)
    out = np.zeros(K)
    if K == 0:
        return out
    cnt = np.bincount(face, minlength=nF)
    out[:] = area[face] / cnt[face]
    orphans = np.nonzero(ok & (cnt == 0) & (area > 0))[0]
    if len(orphans):
        W, H = int(surface.width), int(surface.height)
        owner = np.full((H, W), -1, np.int64)
        owner[surface.rows, surface.cols] = np.arange(K)
        cu = np.asarray(atlas.uv, dtype=np.float64)[Fa[orphans]].mean(axis=1) * (W, H)
        cj = np.clip(np.floor(cu[:, 0]), 0, W - 1).astype(np.int64)
        ci = np.clip(np.floor(cu[:, 1]), 0, H - 1).astype(np.int64)
        for f, i, j in zip(orphans, ci, cj):
            k = owner[i, j]
            if k < 0:
                for r in range(1, 9):
                    win = owner[max(i - r, 0):i + r + 1, max(j - r, 0):j + r + 1]
                    if (win >= 0).any():
                        yy, xx = np.nonzero(win >= 0)
                        y0, x0 = max(i - r, 0), max(j - r, 0)
                        d = (yy + y0 - i) ** 2 + (xx + x0 - j) ** 2
                        m = int(np.argmin(d))
                        k = win[yy[m], xx[m]]
                        break
            if k >= 0:
                out[k] += area[f]
    return out


# ================================================================================ statistics

@dataclass
class RegionStats:
    """Area-weighted statistics of one region (temperatures in °C, areas in m²).

    ``area_m2``: the region's surface area; ``area_seen_m2``: the part with a finite
    temperature, over which min/max/mean/median/std and the shares are taken.
    ``share_above[limit]`` / ``share_below[limit]``: fraction of the seen area with
    T > limit / T < limit. ``isotherms`` / ``alarms``: {name: {"area_m2", "share"}} of each
    isotherm band and building-audit alarm in the region (addon.inspection.alarms; the
    share of the seen area), when asked for.
    """

    name: str
    n_texels: int
    area_m2: float
    area_seen_m2: float
    min: float
    max: float
    mean: float
    median: float
    std: float
    share_above: dict = field(default_factory=dict)
    share_below: dict = field(default_factory=dict)
    isotherms: dict = field(default_factory=dict)
    alarms: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """Plain JSON-able dict; limits as strings (``"%g"``), NaN as None; "isotherms" and
        "alarms" only when the region has them."""
        def num(x):
            x = None if x is None else float(x)
            return x if x is not None and math.isfinite(x) else None
        extra = {k: {n: {kk: num(vv) for kk, vv in e.items()} for n, e in v.items()}
                 for k, v in (("isotherms", self.isotherms), ("alarms", self.alarms)) if v}
        return {
            "name": self.name, "n_texels": int(self.n_texels),
            "area_m2": num(self.area_m2), "area_seen_m2": num(self.area_seen_m2),
            "min": num(self.min), "max": num(self.max), "mean": num(self.mean),
            "median": num(self.median), "std": num(self.std),
            "share_above": {f"{float(k):g}": num(v) for k, v in self.share_above.items()},
            "share_below": {f"{float(k):g}": num(v) for k, v in self.share_below.items()},
            **extra,
        }


def region_from_faces(surface, face_ids) -> np.ndarray:
    """bool (K,) mask of the texels of the given faces (input face order). Selected faces, a
    material's faces or the faces of a vertex group are mapped to face ids on the Blender
    side."""
    face = np.asarray(surface.face, dtype=np.int64)
    ids = np.unique(np.asarray(face_ids, dtype=np.int64).reshape(-1))
    if len(face) == 0 or len(ids) == 0:
        return np.zeros(len(face), bool)
    n = max(int(face.max()), int(ids.max())) + 1
    sel = np.zeros(n, bool)
    sel[ids[ids >= 0]] = True
    return sel[face]


def _weighted_median(x, w):
    order = np.argsort(x, kind="stable")
    xs, ws = x[order], w[order]
    c = np.cumsum(ws)
    half = 0.5 * c[-1]
    i = int(np.searchsorted(c, half, side="left"))
    i = min(i, len(xs) - 1)
    # exactly half the weight below: midway between the two middle values
    if abs(c[i] - half) <= 1e-12 * c[-1] and i + 1 < len(xs):
        return 0.5 * (xs[i] + xs[i + 1])
    return float(xs[i])


def region_stats(name, T, areas, mask, above=(), below=(), bands=(),
                 alarms=()) -> RegionStats:
    """Statistics of ``T`` (K,) °C (NaN = unseen) over ``mask`` (K,) bool, weighted by
    ``areas`` (K,) m² (``texel_areas``). Median: the area-weighted median (the value where
    the cumulative area reaches half). Std: area-weighted population standard deviation.
    ``bands`` (palettes.IsothermBand) and ``alarms`` (alarms.DewPointAlarm, FrsiAlarm): the
    area and share of each in the region."""
    T = np.asarray(T, dtype=np.float64).reshape(-1)
    a = np.asarray(areas, dtype=np.float64).reshape(-1)
    m = np.asarray(mask, dtype=bool).reshape(-1)
    if not (len(T) == len(a) == len(m)):
        raise ValueError(f"T ({len(T)}), areas ({len(a)}) and mask ({len(m)}) differ in "
                         "length")
    seen = m & np.isfinite(T)
    t, w = T[seen], a[seen]
    area_seen = float(w.sum())
    nan = float("nan")
    if len(t) == 0 or area_seen <= 0:
        mn = mx = mean = med = std = nan
        sa = {float(x): nan for x in above}
        sb = {float(x): nan for x in below}
    else:
        mn, mx = float(t.min()), float(t.max())
        mean = float(np.dot(w, t) / area_seen)
        std = float(math.sqrt(max(float(np.dot(w, (t - mean) ** 2)) / area_seen, 0.0)))
        med = _weighted_median(t, w)
        sa = {float(x): float(w[t > float(x)].sum() / area_seen) for x in above}
        sb = {float(x): float(w[t < float(x)].sum() / area_seen) for x in below}
    iso, alm = {}, {}
    if bands or alarms:
        ra = rule_areas(T, a, bands, alarms, m)
        iso, alm = ra["isotherms"], ra["alarms"]
    return RegionStats(str(name), int(m.sum()), float(a[m].sum()), area_seen, mn, mx, mean,
                       med, std, sa, sb, iso, alm)


def delta_t(a: RegionStats, b: RegionStats) -> dict:
    """ΔT = a - b (°C) of the means, medians, minima and maxima."""
    return {"a": a.name, "b": b.name,
            "mean": a.mean - b.mean, "median": a.median - b.median,
            "min": a.min - b.min, "max": a.max - b.max}


# ============================================================================ region growing

def _components(n, ea, eb):
    """Connected-component labels (min-label hooking + pointer jumping, no scipy)."""
    lab = np.arange(n, dtype=np.int64)
    a, b = ea.astype(np.int64), eb.astype(np.int64)
    while True:
        la, lb = lab[a], lab[b]
        diff = la != lb
        if not diff.any():
            return lab
        la, lb = la[diff], lb[diff]
        np.minimum.at(lab, np.maximum(la, lb), np.minimum(la, lb))
        while True:
            nxt = lab[lab]
            if np.array_equal(nxt, lab):
                break
            lab = nxt


def _seg_dist(P, a, b):
    ab = b - a
    L2 = float(ab @ ab)
    t = np.clip(((P - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(P))
    return np.linalg.norm(P - (a + t[:, None] * ab), axis=1)


def surface_graph(atlas, surface, max_step: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Texel adjacency over the surface: (a, b) int64 texel index pairs.

    - inside a chart: texel 4-neighbours in the image whose faces are in the same chart and
      whose centres are at most ``max_step`` texel sizes apart in 3D (guards against two
      parts of a concave chart that come close in UV only);
    - across seams: for every pair of faces sharing a mesh edge (same input vertices, via
      ``atlas.vertex_map``) but not the same UV edge, the texels of each face nearest that
      edge (within one texel size of the nearest one) are each linked to the nearest such
      texel of the other face.

    Approximation: connectivity is texel-level, so a band narrower than about a texel can
    break, and texels of faces smaller than a texel link only through their nearest texels.
    Build it once per atlas and pass it to ``grow_region`` for repeated clicks.
    """
    W, H = int(surface.width), int(surface.height)
    K = len(surface.face)
    face = np.asarray(surface.face, dtype=np.int64)
    xyz = np.asarray(surface.xyz, dtype=np.float64)
    chart = np.asarray(atlas.chart, dtype=np.int64)[face]
    ts = float(atlas.texel_size)
    idx = np.full((H, W), -1, np.int64)
    idx[surface.rows, surface.cols] = np.arange(K)
    A, B = [], []
    for a, b in ((idx[:, :-1], idx[:, 1:]), (idx[:-1, :], idx[1:, :])):
        a, b = a.ravel(), b.ravel()
        ok = (a >= 0) & (b >= 0)
        a, b = a[ok], b[ok]
        ok = (chart[a] == chart[b]) & (chart[a] >= 0)
        a, b = a[ok], b[ok]
        ok = np.linalg.norm(xyz[a] - xyz[b], axis=1) <= max_step * ts
        A.append(a[ok])
        B.append(b[ok])

    # ---- seams
    Fa = np.asarray(atlas.faces, dtype=np.int64)
    vm = np.asarray(atlas.vertex_map, dtype=np.int64)
    Va = np.asarray(atlas.vertices, dtype=np.float64)
    good = np.nonzero(np.all(Fa >= 0, axis=1))[0]
    if len(good) and K:
        Fi = vm[Fa[good]]
        ek, ua, fe, en = [], [], [], []
        for e in range(3):
            p, q = Fi[:, e], Fi[:, (e + 1) % 3]
            ek.append(np.stack([np.minimum(p, q), np.maximum(p, q)], axis=1))
            pa, qa = Fa[good, e], Fa[good, (e + 1) % 3]
            ua.append(np.stack([np.minimum(pa, qa), np.maximum(pa, qa)], axis=1))
            fe.append(good)
            en.append(np.full(len(good), e))
        ek, ua = np.concatenate(ek), np.concatenate(ua)
        fe, en = np.concatenate(fe), np.concatenate(en)
        order = np.lexsort((ek[:, 1], ek[:, 0]))
        ek, ua, fe, en = ek[order], ua[order], fe[order], en[order]
        same = np.all(ek[1:] == ek[:-1], axis=1) & np.any(ua[1:] != ua[:-1], axis=1) \
            & (fe[1:] != fe[:-1])
        pairs = np.nonzero(same)[0]
        if len(pairs):
            forder = np.argsort(face, kind="stable")
            fstart = np.searchsorted(face[forder], np.arange(len(Fa) + 1))

            def near_edge(f, e):
                ks = forder[fstart[f]:fstart[f + 1]]
                if len(ks) == 0:
                    return ks
                p0, p1 = Va[Fa[f, e]], Va[Fa[f, (e + 1) % 3]]
                d = _seg_dist(xyz[ks], p0, p1)
                return ks[d <= d.min() + ts]

            cache = {}
            for i in pairs:
                sides = []
                for j in (i, i + 1):
                    key = (int(fe[j]), int(en[j]))
                    if key not in cache:
                        cache[key] = near_edge(*key)
                    sides.append(cache[key])
                kf, kg = sides
                if len(kf) == 0 or len(kg) == 0:
                    continue
                d = np.linalg.norm(xyz[kf][:, None, :] - xyz[kg][None, :, :], axis=2)
                A += [kf, kf[np.argmin(d, axis=0)]]
                B += [kg[np.argmin(d, axis=1)], kg]
    a = np.concatenate(A) if A else np.zeros(0, np.int64)
    b = np.concatenate(B) if B else np.zeros(0, np.int64)
    return a.astype(np.int64), b.astype(np.int64)


def seed_texel(surface, point) -> int:
    """The texel nearest a surface point (x, y, z in the mesh's frame): where a region grown
    by temperature (grow_region) starts."""
    return int(np.argmin(np.linalg.norm(surface.xyz - np.asarray(point, np.float64), axis=1)))


def grow_region(atlas, surface, T, seed_texel: int, lo, hi, graph=None) -> np.ndarray:
    """bool (K,) mask: the texels with ``lo <= T <= hi`` connected to ``seed_texel`` over the
    surface (``surface_graph``: 4-neighbours inside charts plus links across seams).
    SurveyError when the seed's temperature is outside the range or unseen."""
    T = np.asarray(T, dtype=np.float64).reshape(-1)
    K = len(surface.face)
    if len(T) != K:
        raise ValueError(f"T has {len(T)} values for {K} texels")
    seed = int(seed_texel)
    if not 0 <= seed < K:
        raise ValueError(f"seed texel {seed} outside 0..{K - 1}")
    lo, hi = float(min(lo, hi)), float(max(lo, hi))
    inr = np.isfinite(T) & (T >= lo) & (T <= hi)
    if not inr[seed]:
        ts = "unseen (no temperature)" if not np.isfinite(T[seed]) else f"{T[seed]:.2f} °C"
        raise SurveyError(f"the clicked point is {ts}, outside the range {lo:g} to {hi:g} °C.",
                          hint="Click inside the area to select, or widen the range.")
    a, b = graph if graph is not None else surface_graph(atlas, surface)
    ok = inr[a] & inr[b]
    lab = _components(K, a[ok], b[ok])
    return inr & (lab == lab[seed])


# ==================================================================================== export

def _fmt(x):
    x = float(x)
    return "" if not math.isfinite(x) else repr(x)


def write_regions_csv(path, stats_list, overwrite: bool = False) -> str:
    """One row per region: name, n_texels, area_m2, area_seen_m2, min_C, max_C, mean_C,
    median_C, std_C, then share_above_<limit>, share_below_<limit> columns (union of the
    limits; empty where a region has no such limit or no seen area), then
    "<band> area_m2" / "<band> share" of each isotherm band and alarm (union of the names)."""
    path = check_new(path, overwrite, "the file")
    above = sorted({float(k) for s in stats_list for k in s.share_above})
    below = sorted({float(k) for s in stats_list for k in s.share_below})
    rules = [(kind, n) for kind in ("isotherms", "alarms")
             for n in dict.fromkeys(n for s in stats_list for n in getattr(s, kind, {}) or {})]
    head = ["name", "n_texels", "area_m2", "area_seen_m2", "min_C", "max_C", "mean_C",
            "median_C", "std_C"] + [f"share_above_{x:g}" for x in above] \
        + [f"share_below_{x:g}" for x in below] \
        + [f"{n} {q}" for _, n in rules for q in ("area_m2", "share")]
    with atomic_file(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(head)
        for s in stats_list:
            sa = {float(k): v for k, v in s.share_above.items()}
            sb = {float(k): v for k, v in s.share_below.items()}
            w.writerow([s.name, int(s.n_texels)] + [_fmt(v) for v in (
                s.area_m2, s.area_seen_m2, s.min, s.max, s.mean, s.median, s.std)]
                + [_fmt(sa[x]) if x in sa else "" for x in above]
                + [_fmt(sb[x]) if x in sb else "" for x in below]
                + [_fmt(_rule(s, kind, n, q)) for kind, n in rules
                   for q in ("area_m2", "share")])
    return path


def _rule(s, kind, name, q) -> float:
    v = (getattr(s, kind, {}) or {}).get(name, {}).get(q)
    return float("nan") if v is None else v


def write_regions_json(path, stats_list, metadata: dict | None = None,
                       overwrite: bool = False, deltas=()) -> str:
    """``{"metadata": {...}, "regions": [RegionStats.as_dict()...], "delta_t": [...]}``
    (metadata: ε, T_refl, distance, humidity, palette, span, date... as the caller has
    them). NaN is written as null."""
    path = check_new(path, overwrite, "the file")
    doc = {"metadata": jsonable(dict(metadata or {})),
           "units": {"temperature": "°C", "area": "m²"},
           "regions": [s.as_dict() for s in stats_list],
           "delta_t": jsonable(list(deltas))}
    with atomic_file(path, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=2, ensure_ascii=False, allow_nan=False)
        f.write("\n")
    return path


# ============================================================================= line profile

def _closest_faces(V, F, P):
    """Index of the triangle nearest each point of P (brute force, vectorised per point)."""
    tri = V[F]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    out = []
    for p in np.atleast_2d(P):
        # closest point on each triangle (Ericson, Real-Time Collision Detection 5.1.5)
        ab, ac, ap = b - a, c - a, p - a
        d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
        bp = p - b
        d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
        cp = p - c
        d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
        va = d3 * d6 - d5 * d4
        vb = d5 * d2 - d1 * d6
        vc = d1 * d4 - d3 * d2
        den = va + vb + vc
        den = np.where(den == 0, 1.0, den)
        v = vb / den
        w = vc / den
        q = a + ab * v[:, None] + ac * w[:, None]
        # vertex / edge regions
        conds = [
            ((d1 <= 0) & (d2 <= 0), a),
            ((d3 >= 0) & (d4 <= d3), b),
            ((d6 >= 0) & (d5 <= d6), c),
        ]
        with np.errstate(divide="ignore", invalid="ignore"):
            e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
            q = np.where(e_ab[:, None], a + ab * (d1 / (d1 - d3))[:, None], q)
            e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
            q = np.where(e_ac[:, None], a + ac * (d2 / (d2 - d6))[:, None], q)
            e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
            tt = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            q = np.where(e_bc[:, None], b + (c - b) * tt[:, None], q)
        for cond, pt in conds:
            q = np.where(cond[:, None], pt, q)
        d = np.linalg.norm(q - p, axis=1)
        d = np.where(np.isfinite(d), d, np.inf)
        out.append(int(np.argmin(d)))
    return np.asarray(out, np.int64)


#: A step between consecutive profile hits beyond this many sample spacings (chord / (n-1))
#: is a gap in the surface, not surface (a slope of 78° to the chord is 5 spacings).
GAP_FACTOR = 5.0


def line_profile(V, F, T_lookup, p0, p1, n: int = 200, faces=None, caster=None) -> dict:
    """Temperatures along the surface between two surface points ``p0``, ``p1``.

    The straight 3D segment p0-p1 is projected onto the mesh: ``n`` points evenly spaced on
    it each cast a ray along the averaged unit normal of the two end faces, both ways
    (``addon.raycast.RayCaster``), and the nearest hit is kept. ``s`` is the cumulative 3D
    distance between consecutive hits (the length along the surface, which for a path over
    an edge is the sum of the legs, not the chord; a corner is cut by at most one sample
    step). ``T_lookup(points (N,3), faces (N,)) -> (N,) °C`` gives the temperatures (e.g.
    ``texture_lookup``). ``faces``: the end faces when known (a click's face index),
    otherwise the nearest faces.

    Returns a dict of arrays: ``s`` (n,) m (NaN where the ray missed), ``xyz`` (n,3),
    ``face`` (n,) (-1 on a miss), ``T`` (n,) °C, ``gap`` (n,) bool (the hit follows a jump of
    more than GAP_FACTOR sample spacings: the surface broke off before it; ``s`` crosses the
    gap by the chord's distance), and floats ``length_m`` (along the surface, gaps not
    counted), ``chord_m``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    p0 = np.asarray(p0, dtype=np.float64).reshape(3)
    p1 = np.asarray(p1, dtype=np.float64).reshape(3)
    n = max(int(n), 2)
    if faces is None:
        f0, f1 = _closest_faces(V, F, np.stack([p0, p1]))
    else:
        f0, f1 = (int(x) for x in faces)
    tri = V[F[[f0, f1]]]
    nr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nr /= np.maximum(np.linalg.norm(nr, axis=1, keepdims=True), 1e-300)
    d = nr[0] + nr[1]
    if np.linalg.norm(d) < 1e-6:        # opposite end faces: use the first one's normal
        d = nr[0]
    d = d / np.linalg.norm(d)
    if caster is None:
        caster = RayCaster(V, F)
    t = np.linspace(0.0, 1.0, n)
    Q = p0[None] + t[:, None] * (p1 - p0)[None]
    ext = float(np.ptp(V, axis=0).max()) if len(V) else 1.0
    eps = 1e-5 * ext + 1e-9
    D = np.broadcast_to(d, Q.shape)
    # start each ray a little behind its point so that a point on the surface is hit at ~eps
    ta, fa, _, _ = caster.intersect(Q - eps * D, D)
    tb, fb, _, _ = caster.intersect(Q + eps * D, -D)
    ta, tb = np.abs(ta - eps), np.abs(tb - eps)
    use_a = ta <= tb
    tt = np.where(use_a, ta, tb)
    face = np.where(use_a, fa, fb)
    sign = np.where(use_a, 1.0, -1.0)
    hit = np.isfinite(tt) & (face >= 0)
    xyz = np.full((n, 3), np.nan)
    xyz[hit] = Q[hit] + (sign[hit] * tt[hit])[:, None] * d[None]
    face = np.where(hit, face, -1)
    s = np.full(n, np.nan)
    gap = np.zeros(n, bool)
    chord = float(np.linalg.norm(p1 - p0))
    length = float("nan")
    if hit.any():
        P = xyz[hit]
        step = np.r_[0.0, np.linalg.norm(np.diff(P, axis=0), axis=1)]
        # a step far beyond the sample spacing leaves the surface (a wall's edge, a far
        # surface behind an opening): the path is broken there; s goes on by the chord's
        # distance (so that a plot shows the gap as a gap) and the surface length by nothing
        jump = step > GAP_FACTOR * chord / (n - 1)
        across = np.r_[0.0, np.linalg.norm(np.diff(Q[hit], axis=0), axis=1)]
        gap[np.flatnonzero(hit)[jump]] = True
        s[hit] = np.cumsum(np.where(jump, across, step))
        length = float(step[~jump].sum())
    T = np.full(n, np.nan)
    if hit.any():
        T[hit] = np.asarray(T_lookup(xyz[hit], face[hit]), dtype=np.float64).reshape(-1)
    return {"s": s, "xyz": xyz, "face": face, "T": T, "gap": gap, "length_m": length,
            "chord_m": chord, "direction": d}


def texture_lookup(atlas, surface, T):
    """A ``T_lookup(points, faces)`` for ``line_profile``: the value of the texel under each
    point's UV (barycentrics of the point in its face, input face order = atlas face order);
    where that texel is uncovered or NaN, the nearest texel of the same face."""
    Fa = np.asarray(atlas.faces, dtype=np.int64)
    Va = np.asarray(atlas.vertices, dtype=np.float64)
    uv = np.asarray(atlas.uv, dtype=np.float64)
    W, H = int(surface.width), int(surface.height)
    T = np.asarray(T, dtype=np.float64).reshape(-1)
    img = np.full((H, W), np.nan)
    img[surface.rows, surface.cols] = T
    fid = np.full((H, W), -1, np.int64)
    fid[surface.rows, surface.cols] = surface.face
    sface = np.asarray(surface.face, dtype=np.int64)

    def lookup(points, faces):
        P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1)
        tri = Va[Fa[f]]
        e1, e2, ep = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], P - tri[:, 0]
        d00 = np.einsum("ij,ij->i", e1, e1)
        d01 = np.einsum("ij,ij->i", e1, e2)
        d11 = np.einsum("ij,ij->i", e2, e2)
        d20 = np.einsum("ij,ij->i", ep, e1)
        d21 = np.einsum("ij,ij->i", ep, e2)
        den = d00 * d11 - d01 * d01
        den = np.where(den == 0, 1.0, den)
        b1 = (d11 * d20 - d01 * d21) / den
        b2 = (d00 * d21 - d01 * d20) / den
        u = uv[Fa[f]]
        q = u[:, 0] + b1[:, None] * (u[:, 1] - u[:, 0]) + b2[:, None] * (u[:, 2] - u[:, 0])
        j = np.clip(np.floor(q[:, 0] * W), 0, W - 1).astype(np.int64)
        i = np.clip(np.floor(q[:, 1] * H), 0, H - 1).astype(np.int64)
        out = img[i, j]
        bad = np.nonzero(~np.isfinite(out) | (fid[i, j] != f))[0]
        for k in bad:
            ks = np.nonzero((sface == f[k]) & np.isfinite(T))[0]
            if len(ks):
                dd = (surface.rows[ks] - i[k]) ** 2 + (surface.cols[ks] - j[k]) ** 2
                out[k] = T[ks[int(np.argmin(dd))]]
            else:
                out[k] = np.nan
        return out

    return lookup


def write_profile_csv(path, profile, overwrite: bool = False) -> str:
    """Columns s_m, x, y, z, face, T_C (empty where the ray missed or T is unseen)."""
    path = check_new(path, overwrite, "the file")
    with atomic_file(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["s_m", "x", "y", "z", "face", "T_C"])
        for s, p, fc, t in zip(profile["s"], profile["xyz"], profile["face"], profile["T"]):
            w.writerow([_fmt(s), _fmt(p[0]), _fmt(p[1]), _fmt(p[2]), int(fc), _fmt(t)])
    return path


def _nice_ticks(lo, hi, n=6):
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = 0.0, 1.0
    if hi <= lo:
        pad = max(abs(lo) * 0.05, 0.5)
        lo, hi = lo - pad, hi + pad
    raw = (hi - lo) / max(n - 1, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    t0 = math.floor(lo / step) * step
    t1 = math.ceil(hi / step) * step
    ticks = np.arange(t0, t1 + 0.5 * step, step)
    return float(t0), float(t1), ticks, step


def _tick_label(v, step):
    dec = max(0, -int(math.floor(math.log10(step)))) if step < 1 else 0
    if step < 1 and abs(step * 10 ** dec - round(step * 10 ** dec)) > 1e-9:
        dec += 1
    return f"{v:.{dec}f}"


def _text(img, text, org, scale=0.5, color=(0, 0, 0), thick=1):
    """cv2.putText with '°' drawn as a small circle (Hershey fonts are ASCII only); other
    non-ASCII characters become '?'. Returns the text width."""
    import cv2

    x, y = org
    font = cv2.FONT_HERSHEY_SIMPLEX
    parts = str(text).split("°")
    x0 = x
    for k, part in enumerate(parts):
        part = part.encode("ascii", "replace").decode("ascii")
        if part:
            cv2.putText(img, part, (int(x), int(y)), font, scale, color, thick, cv2.LINE_AA)
            x += cv2.getTextSize(part, font, scale, thick)[0][0]
        if k < len(parts) - 1:
            r = max(2, int(round(4 * scale)))
            cv2.circle(img, (int(x + r + 1), int(y - 22 * scale)), r, color, thick,
                       cv2.LINE_AA)
            x += 2 * r + 3
    return int(x - x0)


def _text_width(text, scale=0.5, thick=1):
    probe = np.zeros((10, 10, 3), np.uint8)
    return _text(probe, text, (0, 5), scale, (0, 0, 0), thick)


def _draw_run(img, run) -> None:
    """One unbroken stretch of a profile curve (pixel points): a line, or a dot for one."""
    import cv2

    if len(run) == 1:
        cv2.circle(img, tuple(int(c) for c in run[0]), 2, (40, 40, 200), -1)
    else:
        cv2.polylines(img, [np.asarray(run, np.int32)], False, (40, 40, 200), 2, cv2.LINE_AA)


def profile_png(path, profile, title: str = "", units: str = "°C", overwrite: bool = False,
                size=(900, 500)) -> str:
    """A PNG plot (OpenCV drawing) of T against distance along the surface: axes, ticks with
    labels, axis titles and a title; gaps where the profile has no value."""
    import cv2

    path = check_new(path, overwrite, "the file")
    Wd, Hd = int(size[0]), int(size[1])
    img = np.full((Hd, Wd, 3), 255, np.uint8)
    L, R, Tp, Bm = 80, 25, 45, 60
    x0p, x1p, y0p, y1p = L, Wd - R, Tp, Hd - Bm
    s = np.asarray(profile["s"], dtype=np.float64)
    T = np.asarray(profile["T"], dtype=np.float64)
    ok = np.isfinite(s) & np.isfinite(T)
    smax = float(np.nanmax(s)) if np.isfinite(s).any() else 1.0
    xs0, xs1, xt, xstep = _nice_ticks(0.0, max(smax, 1e-9))
    if ok.any():
        ys0, ys1, yt, ystep = _nice_ticks(float(T[ok].min()), float(T[ok].max()))
    else:
        ys0, ys1, yt, ystep = _nice_ticks(0.0, 1.0)

    def px(v):
        return x0p + (v - xs0) / (xs1 - xs0) * (x1p - x0p)

    def py(v):
        return y1p - (v - ys0) / (ys1 - ys0) * (y1p - y0p)

    grid, black = (225, 225, 225), (0, 0, 0)
    for v in xt:
        X = int(round(px(v)))
        cv2.line(img, (X, y0p), (X, y1p), grid, 1)
        cv2.line(img, (X, y1p), (X, y1p + 5), black, 1)
        lab = _tick_label(v, xstep)
        _text(img, lab, (X - _text_width(lab, 0.45) // 2, y1p + 22), 0.45)
    for v in yt:
        Y = int(round(py(v)))
        cv2.line(img, (x0p, Y), (x1p, Y), grid, 1)
        cv2.line(img, (x0p - 5, Y), (x0p, Y), black, 1)
        lab = _tick_label(v, ystep)
        _text(img, lab, (x0p - 8 - _text_width(lab, 0.45), Y + 5), 0.45)
    cv2.rectangle(img, (x0p, y0p), (x1p, y1p), black, 1)
    # the curve, broken where values are missing
    pts = np.stack([px(np.where(ok, s, 0)), py(np.where(ok, T, 0))], axis=1)
    pts = np.rint(pts).astype(np.int32)
    run = []
    gap = np.asarray(profile.get("gap", np.zeros(len(s), bool)), bool)
    for k in range(len(s)):
        if gap[k] and run:                  # the surface broke off: end the curve there
            _draw_run(img, run)
            run = []
        if ok[k]:
            run.append(pts[k])
        if (not ok[k] or k == len(s) - 1) and run:
            _draw_run(img, run)
            run = []
    xl = "distance along the surface (m)"
    _text(img, xl, ((x0p + x1p) // 2 - _text_width(xl, 0.5) // 2, Hd - 15), 0.5)
    yl = f"temperature ({units})"
    wl = _text_width(yl, 0.5) + 10
    strip = np.full((30, wl, 3), 255, np.uint8)
    _text(strip, yl, (5, 20), 0.5)
    strip = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    yc = (y0p + y1p) // 2 - strip.shape[0] // 2
    yc = max(0, min(yc, Hd - strip.shape[0]))
    h = min(strip.shape[0], Hd - yc)
    img[yc:yc + h, 5:5 + strip.shape[1]] = strip[:h]
    if title:
        _text(img, title, ((Wd - _text_width(title, 0.6)) // 2, 28), 0.6)

    return write_png(path, rgb_of_bgr(img), what="the profile plot")
