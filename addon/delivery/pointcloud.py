"""Thermally attributed point clouds: the temperature texture sampled at the mesh's vertices or
at the points of a given cloud, written as PLY for CloudCompare. No bpy.

Conventions
-----------
- World units are metres, temperatures °C. ``uv_corners`` is (F, 3, 2) per face-corner UVs in
  glTF convention (v down, ``(u W, v H)`` are texel coordinates with texel centres at
  ``+0.5``), in the mesh's face order; an ``addon.texturing.atlas.Atlas`` may be passed instead
  (``atlas.uv[atlas.faces]``, same face order as the input mesh).
- ``channels`` are the texture's (H, W) images, rows top-down, as ``TexturingResult.channels``
  or ``temperature.exr`` hold them: ``T`` (°C, NaN unseen, gutters filled) and optionally
  ``n`` (views used), ``std`` (spread of the views about T, °C) and others.

Texture sampling (``sample_texture``), shared with ``addon.delivery.orthophoto``:

- ``T`` is bilinear between the four texel centres around the sample, over those with a
  finite T only (weights renormalised; the gutter around charts is filled, so chart borders
  read their own chart). NaN only where all four are NaN: an unseen area shrinks by at most
  one texel.
- Every other channel (``n``, ``std``, ``best``, ``angle``...) is taken from the nearest *seen*
  texel (finite T and n > 0) within the 5 x 5 texels around the sample: gutters hold n = 0 and
  no std, and a view count or a camera index must not be interpolated. Where no texel there is
  seen, the value of the texel under the sample (n = 0, std NaN).

PLY files (``write_ply``): ``binary_little_endian 1.0`` (or ASCII), one ``vertex`` element
with ``x y z`` as ``float`` (``double`` when a coordinate reaches ``DOUBLE_FROM`` = 10 km in
magnitude, where float32 steps exceed 1 mm) and one ``float`` property per field (e.g.
``temperature`` °C, ``views``, ``spread`` °C, ``distance`` m). CloudCompare loads every extra
vertex property as a scalar field; NaN values are kept (CloudCompare shows them as invalid) or
the points are dropped (``drop_nan``). No file is overwritten unless ``overwrite=True``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import SurveyError
from ..outputs import atomic_file, check_new

__all__ = [
    "corner_uv", "uv_at", "sample_texture", "closest_points", "PointSamples",
    "sample_texture_at", "write_ply", "read_ply", "DOUBLE_FROM",
]

DOUBLE_FROM = 1.0e4          # |coordinate| (m) from which x, y, z are written as double
DISCRETE = ("n", "best")     # channels a vertex takes from one corner, not averaged
NEAREST_RADIUS = 2           # texels around the sample searched for a seen texel
_PAIRS = 1 << 21             # point-triangle pairs evaluated at once


# ================================================================================ texture

def corner_uv(uv_corners, n_faces: int | None = None) -> np.ndarray:
    """(F, 3, 2) float64 per-corner glTF UVs from an (F, 3, 2) array or an Atlas."""
    if hasattr(uv_corners, "uv") and hasattr(uv_corners, "faces"):
        uv = np.asarray(uv_corners.uv, np.float64)[np.asarray(uv_corners.faces, np.int64)]
    else:
        uv = np.asarray(uv_corners, np.float64)
    if uv.ndim != 3 or uv.shape[1:] != (3, 2) or (n_faces is not None and len(uv) != n_faces):
        raise SurveyError(f"the UVs have shape {uv.shape}, expected ({n_faces or 'F'}, 3, 2): "
                          "one (u, v) per face corner, in the mesh's face order.",
                          hint="Pass the atlas of the texture (or atlas.uv[atlas.faces]).")
    return uv


def uv_at(uv_corners: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """(N, 2) UVs of points given by face index and barycentrics (b1, b2) (N, 2): the point is
    ``V0 + b1 (V1 - V0) + b2 (V2 - V0)`` (Embree's u, v) and its UV the same combination."""
    t = uv_corners[np.asarray(face, np.int64)]
    b = np.asarray(bary, np.float64)
    return t[:, 0] + b[:, :1] * (t[:, 1] - t[:, 0]) + b[:, 1:2] * (t[:, 2] - t[:, 0])


def texture_channels(channels) -> tuple[dict, int, int]:
    if isinstance(channels, np.ndarray):
        channels = {"T": channels}
    if "T" not in channels:
        raise SurveyError(f"the texture has no temperature channel 'T' (channels: "
                          f"{sorted(channels)}).",
                          hint="Pass the channels of temperature.exr or of the texturing "
                               "result.")
    H, W = np.shape(channels["T"])[:2]
    for k, c in channels.items():
        if np.shape(c)[:2] != (H, W) or np.ndim(c) != 2:
            raise SurveyError(f"texture channel {k!r} has shape {np.shape(c)}, expected "
                              f"({H}, {W}) like 'T'.", hint="Pass single-channel images.")
    return dict(channels), H, W


def sample_texture(channels, uv: np.ndarray) -> dict:
    """Sample texture channels at glTF UVs (N, 2) (see the module docstring for the rules).
    Returns {name: (N,) float64}; UVs outside 0..1 are clamped to the border texels."""
    ch, H, W = texture_channels(channels)
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    x = np.clip(uv[:, 0] * W, 0.0, W) - 0.5
    y = np.clip(uv[:, 1] * H, 0.0, H) - 0.5
    x0f, y0f = np.floor(x), np.floor(y)
    fx, fy = x - x0f, y - y0f
    x0, y0 = x0f.astype(np.int64), y0f.astype(np.int64)
    T = ch["T"]
    num = np.zeros(len(uv))
    den = np.zeros(len(uv))
    for dy, wy in ((0, 1 - fy), (1, fy)):
        i = np.clip(y0 + dy, 0, H - 1)
        for dx, wx in ((0, 1 - fx), (1, fx)):
            v = T[i, np.clip(x0 + dx, 0, W - 1)].astype(np.float64)
            w = np.where(np.isfinite(v), wy * wx, 0.0)
            num += w * np.nan_to_num(v)
            den += w
    out = {"T": np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)}
    others = [k for k in ch if k != "T"]
    if not others:
        return out
    n = ch.get("n")

    def seen(i, j):
        s = np.isfinite(T[i, j])
        return s & (n[i, j] > 0) if n is not None else s

    # the texel under the sample, then the nearest seen texel around it
    ci = np.clip(np.floor(y + 0.5), 0, H - 1).astype(np.int64)
    cj = np.clip(np.floor(x + 0.5), 0, W - 1).astype(np.int64)
    bi, bj = ci.copy(), cj.copy()
    miss = np.flatnonzero(~seen(ci, cj))
    if len(miss):
        r = NEAREST_RADIUS
        best = np.full(len(miss), np.inf)
        for di in range(-r, r + 1):
            for dj in range(-r, r + 1):
                i, j = ci[miss] + di, cj[miss] + dj
                ok = (i >= 0) & (i < H) & (j >= 0) & (j < W)
                i, j = np.clip(i, 0, H - 1), np.clip(j, 0, W - 1)
                d2 = (i - y[miss]) ** 2 + (j - x[miss]) ** 2
                take = ok & seen(i, j) & (d2 < best)
                best[take] = d2[take]
                bi[miss[take]], bj[miss[take]] = i[take], j[take]
    for k in others:
        out[k] = np.asarray(ch[k][bi, bj], np.float64)
    return out


# ========================================================================= closest points

def _closest_on_triangles(ap, ab, ac):
    """Closest points on triangles to points, all relative to the triangles' first corners a:
    ap = p - a, ab = b - a, ac = c - a ((N, 3) each). Returns barycentrics (b1, b2) with
    q = a + b1 ab + b2 ac (Ericson, Real-Time Collision Detection 5.1.5, vectorised; the
    first matching Voronoi region wins)."""
    dot = lambda u, v: np.einsum("ij,ij->i", u, v)
    d1, d2 = dot(ab, ap), dot(ac, ap)
    aa, ac_ab, cc = dot(ab, ab), dot(ab, ac), dot(ac, ac)
    d3, d4 = d1 - aa, d2 - ac_ab           # (p - b) . ab, (p - b) . ac
    d5, d6 = d1 - ac_ab, d2 - cc           # (p - c) . ab, (p - c) . ac
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        v = np.nan_to_num(vb / den)
        w = np.nan_to_num(vc / den)
        regions = [
            ((d1 <= 0) & (d2 <= 0), 0.0, 0.0),
            ((d3 >= 0) & (d4 <= d3), 1.0, 0.0),
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), d1 / (d1 - d3), 0.0),
            ((d6 >= 0) & (d5 <= d6), 0.0, 1.0),
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), 0.0, d2 / (d2 - d6)),
            ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
             1.0 - (d4 - d3) / ((d4 - d3) + (d5 - d6)), (d4 - d3) / ((d4 - d3) + (d5 - d6))),
        ]
        for cond, rv, rw in reversed(regions):
            v = np.where(cond, rv, v)
            w = np.where(cond, rw, w)
    return np.nan_to_num(v), np.nan_to_num(w)


class _Level:
    """Triangles binned into the cubic cells of one grid level (cell side h0 4^L) by their
    bounding boxes; per non-empty cell: the union of its triangles' boxes (``box``) and, for
    L > 0, its children cells on level L - 1."""

    def __init__(self, ilo, ihi, lo, hi, f):
        a, b = ilo // f, ihi // f
        self.dims = b.max(axis=0) + 1
        span = b - a + 1
        cnt = span.prod(axis=1)
        tri = np.repeat(np.arange(len(a)), cnt)
        k = np.arange(len(tri)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        sy, sz = span[tri, 1], span[tri, 2]
        cell = a[tri] + np.stack([k // (sy * sz), (k // sz) % sy, k % sz], axis=1)
        key = self.key(cell)
        order = np.argsort(key, kind="stable")
        self.tri, key, cell = tri[order], key[order], cell[order]
        self.keys, self.start, self.count = np.unique(key, return_index=True,
                                                      return_counts=True)
        self.cell = cell[self.start]
        self.box = np.concatenate([np.minimum.reduceat(lo[self.tri], self.start),
                                   np.maximum.reduceat(hi[self.tri], self.start)], axis=1)

    def key(self, cell):
        d = self.dims
        return (cell[..., 0] * d[1] + cell[..., 1]) * d[2] + cell[..., 2]

    def find(self, cell):
        """Index of each cell (..., 3) among this level's non-empty cells, -1 if none."""
        inside = np.all((cell >= 0) & (cell < self.dims), axis=-1)
        key = np.where(inside, self.key(np.maximum(cell, 0)), -1)
        pos = np.clip(np.searchsorted(self.keys, key), 0, len(self.keys) - 1)
        return np.where(inside & (self.keys[pos] == key), pos, -1)

    def link(self, finer: "_Level"):
        """Children of each cell of this level: cells of ``finer`` (4x smaller) inside it."""
        parent = np.searchsorted(self.keys, self.key(finer.cell // 4))
        self.children = np.argsort(parent, kind="stable")
        self.child_count = np.bincount(parent, minlength=len(self.keys))
        self.child_start = np.cumsum(self.child_count) - self.child_count


def _box_bounds(q, box):
    """Distances from points q (N, 3) to boxes (N, 6): nearest (lower bound for anything in
    the box) and farthest corner (upper bound)."""
    lo, hi = box[:, :3] - q, q - box[:, 3:]
    gap = np.maximum(lo, 0.0) + np.maximum(hi, 0.0)
    far = np.maximum(np.abs(lo), np.abs(hi))
    return (np.sqrt(np.einsum("ij,ij->i", gap, gap)),
            np.sqrt(np.einsum("ij,ij->i", far, far)))


def _group_min(values, groups, n):
    """Minimum of values per group id 0..n-1 (equal ids contiguous), inf for none."""
    out = np.full(n, np.inf)
    if len(values):
        head = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
        out[groups[head]] = np.minimum.reduceat(values, head)
    return out


def _expand(start, count):
    """Concatenated ranges start[i] .. start[i] + count[i] and the index i of each."""
    owner = np.repeat(np.arange(len(count)), count)
    return np.repeat(start, count) + np.arange(len(owner)) - np.repeat(np.cumsum(count) - count,
                                                                       count), owner


_OFFSETS = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)


def closest_points(V, F, P, max_distance: float | None = None):
    """Exact closest points on the mesh (V, F) to points P (N, 3), metres.

    Returns (face (N,) int64, bary (N, 2) float64 as in ``uv_at``, distance (N,) float64,
    unsigned). Points farther than ``max_distance`` from every face get face -1 and distance
    inf. Search: the triangles' bounding boxes are binned into nested cubic grids (cells of
    about one median triangle size, then 4x, 16x... up to one cell). (1) An upper bound d:
    the triangles of the point's own cell (clamped to the grid; on the first level where it
    is not empty, at most 32 of them). (2) On the finest level whose cells are not smaller
    than d, the (at most 27) cells that the ball of radius d touches; down the levels only
    the cells whose box of triangles is not farther than the best bound so far (nearest
    farthest-corner distance) are kept; the triangles of the remaining finest cells whose
    bounding boxes are within it are examined exactly. Nothing closer is ever pruned, so the
    result equals a brute-force search; a point near the surface costs a few dozen
    triangles, a far one a few thousand.
    """
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    P = np.asarray(P, np.float64).reshape(-1, 3)
    if len(P) == 0:
        return np.full(0, -1, np.int64), np.zeros((0, 2)), np.full(0, np.inf)
    q = _ClosestSearch(V, F, P, np.inf if max_distance is None else float(max_distance))
    q.own_cells()
    q.balls()
    far = ~(q.best <= q.limit)
    q.face[far], q.best[far] = -1, np.inf
    q.bary[far] = 0.0
    return q.face, q.bary, q.best


class _ClosestSearch:
    """One closest_points query: the nested grids of the triangles' boxes (in local
    coordinates, shifted by the mesh's box centre: survey frames) and, per point, the best
    face, its barycentric coordinates, its exact distance ``best`` and an upper bound
    ``ub`` of the distance (best or a box corner), metres."""

    def __init__(self, V, F, P, limit: float):
        N = len(P)
        self.limit = limit
        self.face = np.full(N, -1, np.int64)
        self.bary = np.zeros((N, 2))
        self.best = np.full(N, np.inf)
        self.ub = np.full(N, np.inf)
        shift = 0.5 * (V.min(axis=0) + V.max(axis=0))
        tri = V[F] - shift
        self.Pl = P - shift
        lo, hi = tri.min(axis=1), tri.max(axis=1)
        self.gmin = gmin = lo.min(axis=0)
        extent = float(np.ptp(np.concatenate([lo, hi]), axis=0).max()) or 1.0
        h0 = max(float(np.median(np.ptp(tri, axis=1).max(axis=1))), 1e-9 * extent)

        def n_pairs(h):
            return int((np.floor((hi - gmin) / h) - np.floor((lo - gmin) / h) + 1)
                       .prod(axis=1).sum())

        while n_pairs(h0) > 8 * len(F) + 1024:
            h0 *= 2.0
        self.h0 = h0
        ilo = np.floor((lo - gmin) / h0).astype(np.int64)
        ihi = np.floor((hi - gmin) / h0).astype(np.int64)
        self.levels = [_Level(ilo, ihi, lo, hi, 1)]
        while np.any(self.levels[-1].dims > 1):
            self.levels.append(_Level(ilo, ihi, lo, hi, 4 ** len(self.levels)))
            self.levels[-1].link(self.levels[-2])
        self.geo = np.concatenate([tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]],
                                  axis=1)
        self.bb = np.concatenate([lo, hi], axis=1)

    def cell_size(self, L: int) -> float:
        """The cell size of level L, metres."""
        return self.h0 * 4.0 ** L

    def examine(self, pt, t) -> None:
        """Exact distances of points pt to triangles t (pairs grouped by point); keeps the
        best of each point."""
        best, ub = self.best, self.ub
        for s0 in range(0, len(t), _PAIRS):
            ts, ps = t[s0:s0 + _PAIRS], pt[s0:s0 + _PAIRS]
            q = self.Pl[ps]
            blb, _ = _box_bounds(q, self.bb[ts])
            ok = blb <= np.minimum(ub[ps], self.limit)
            ts, ps, q = ts[ok], ps[ok], q[ok]
            if not len(ts):
                continue
            g9 = self.geo[ts]
            ap, ab, ac = q - g9[:, :3], g9[:, 3:6], g9[:, 6:]
            b1, b2 = _closest_on_triangles(ap, ab, ac)
            r = b1[:, None] * ab + b2[:, None] * ac - ap
            d = np.sqrt(np.einsum("ij,ij->i", r, r))
            o = np.lexsort((d, ps))
            j = o[np.r_[True, ps[o][1:] != ps[o][:-1]]]
            j = j[d[j] < best[ps[j]]]
            best[ps[j]], self.face[ps[j]] = d[j], ts[j]
            self.bary[ps[j]] = np.stack([b1[j], b2[j]], axis=1)
            ub[ps[j]] = np.minimum(ub[ps[j]], d[j])

    def own_cells(self) -> None:
        """(1) Upper bounds from the triangles of each point's own cell."""
        todo = np.arange(len(self.Pl))
        for L, lv in enumerate(self.levels):
            if not len(todo) or (L and self.cell_size(L) > 2 * self.limit):
                break
            cell = np.clip(np.floor((self.Pl[todo] - self.gmin) / self.cell_size(L))
                           .astype(np.int64), 0, lv.dims - 1)
            c = lv.find(cell)
            has = c >= 0
            pts, c = todo[has], c[has]
            cnt = lv.count[c] if L == 0 else np.minimum(lv.count[c], 32)
            stride = np.maximum(lv.count[c] // np.maximum(cnt, 1), 1)
            k, own = _expand(np.zeros(len(c), np.int64), cnt)
            self.examine(pts[own], lv.tri[lv.start[c][own] + k * stride[own]])
            todo = todo[~np.isfinite(self.best[todo])]

    def balls(self) -> None:
        """(2) The ball of radius d (the bound from (1)) around each point, refined down
        the levels."""
        d = np.minimum(self.best, self.limit)
        with np.errstate(divide="ignore"):
            start = np.maximum(np.ceil(np.log(np.maximum(d, 1e-300) / self.h0)
                                       / np.log(4.0)), 0)
        start = start.astype(np.int64)
        start += d > self.h0 * 4.0 ** start                 # rounding: d <= h, always
        start = np.minimum(start, len(self.levels) - 1)
        for S in np.unique(start):
            grp = np.flatnonzero(start == S)
            for g0 in range(0, len(grp), 8192):
                self._ball_group(grp[g0:g0 + 8192], d, int(S))

    def _ball_group(self, pts, d, S: int) -> None:
        """balls for points pts whose ball fits the cells of level S."""
        lv = self.levels[S]
        Pl, ub = self.Pl, self.ub
        c0 = np.floor((Pl[pts] - d[pts, None] - self.gmin) / self.cell_size(S)).astype(np.int64)
        c1 = np.floor((Pl[pts] + d[pts, None] - self.gmin) / self.cell_size(S)).astype(np.int64)
        c0, c1 = np.maximum(c0, 0), np.minimum(c1, lv.dims - 1)   # the rest is empty
        cells = c0[:, None, :] + _OFFSETS[None]
        c = lv.find(cells)
        c[np.any(cells > c1[:, None, :], axis=2)] = -1
        loc = np.repeat(np.arange(len(pts)), len(_OFFSETS))   # index into pts
        ok = c.ravel() >= 0
        loc, cell = loc[ok], c.ravel()[ok]
        for L in range(S, -1, -1):
            lv = self.levels[L]
            lb, u = _box_bounds(Pl[pts[loc]], lv.box[cell])
            ub[pts] = np.minimum(ub[pts], _group_min(u, loc, len(pts)))
            keep = lb <= np.minimum(ub[pts[loc]], self.limit)
            loc, cell = loc[keep], cell[keep]
            if L:
                k, own = _expand(lv.child_start[cell], lv.child_count[cell])
                loc, cell = loc[own], lv.children[k]
        k, own = _expand(self.levels[0].start[cell], self.levels[0].count[cell])
        self.examine(pts[loc[own]], self.levels[0].tri[k])


# ============================================================================= sampling

@dataclass
class PointSamples:
    """Texture values at points: ``xyz`` (N, 3) m, ``temperature`` °C (NaN unseen),
    ``views`` (number of views fused), ``spread`` °C (std of the views), ``distance`` m to the
    surface (None for mesh vertices; NaN beyond max_distance), ``face`` (the closest face, -1
    beyond max_distance; None for vertices) and ``extra`` (other channels by name)."""

    xyz: np.ndarray
    temperature: np.ndarray
    views: np.ndarray
    spread: np.ndarray
    distance: np.ndarray | None = None
    face: np.ndarray | None = None
    extra: dict | None = None

    def fields(self) -> dict:
        """The PLY properties: temperature, views, spread (and distance)."""
        out = {"temperature": self.temperature, "views": self.views, "spread": self.spread}
        if self.distance is not None:
            out["distance"] = self.distance
        return out


def _split(s: dict, n: int) -> tuple:
    nan = np.full(n, np.nan)
    T = s.get("T", nan)
    views = s.get("n", np.zeros(n))
    spread = s.get("std", nan)
    extra = {k: v for k, v in s.items() if k not in ("T", "n", "std")}
    return T, views, spread, extra


def sample_texture_at(V, F, uv_corners, channels, points=None,
                      max_distance: float | None = None) -> PointSamples:
    """The temperature texture at the mesh's vertices (``points=None``) or at given points.

    - Vertices: every corner of every face is sampled at its own UV (a vertex on a UV seam
      has one corner per chart); a vertex gets the mean over its corners with a finite value
      for T, std and the other float channels, and ``n`` and ``best`` of its corner with the
      most views. Vertices used by no face get NaN and views 0.
    - Points (N, 3): the exact closest point on the mesh (``closest_points``) is sampled;
      ``distance`` is the unsigned distance to it (m). Points farther than ``max_distance``
      (m; None: no limit) get NaN everywhere, views 0 and face -1; a limit also makes points
      far from the mesh (vegetation, neighbours in a scan) cheap to search.

    ``uv_corners``: (F, 3, 2) glTF UVs or the Atlas; ``channels``: {'T', 'n', 'std', ...}
    (H, W) texture images (or the T image alone).
    """
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    uvc = corner_uv(uv_corners, len(F))
    if points is None:
        s = sample_texture(channels, uvc.reshape(-1, 2))
        vid = F.reshape(-1)
        nv = len(V)
        # the corner with the most views (first among ties) gives n and best
        nc = np.nan_to_num(s.get("n", np.zeros(len(vid))))
        o = np.lexsort((-nc, vid))
        first = o[np.r_[True, vid[o][1:] != vid[o][:-1]]] if len(o) else o
        agg = {}
        for k, val in s.items():
            out = np.full(nv, np.nan)
            if k in DISCRETE:
                out[vid[first]] = val[first]
            else:
                ok = np.isfinite(val)
                cnt = np.bincount(vid[ok], minlength=nv)
                tot = np.bincount(vid[ok], weights=val[ok], minlength=nv)
                np.divide(tot, cnt, out=out, where=cnt > 0)
            agg[k] = out
        if "n" in agg:
            agg["n"] = np.nan_to_num(agg["n"])
        T, views, spread, extra = _split(agg, nv)
        return PointSamples(V.copy(), T, views, spread, None, None, extra)
    P = np.asarray(points, np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(P)):
        raise SurveyError("the point cloud has NaN or infinite coordinates.",
                          hint="Remove the broken points first.")
    face, bary, dist = closest_points(V, F, P, max_distance)
    far = face < 0
    s = sample_texture(channels, uv_at(uvc, np.maximum(face, 0), bary))
    T, views, spread, extra = _split(s, len(P))
    for arr in (T, spread, *extra.values()):
        arr[far] = np.nan
    views = np.where(far, 0.0, views)
    d = np.where(far, np.nan, dist)
    return PointSamples(P.copy(), T, views, spread, d, face, extra)


# ================================================================================= PLY

def write_ply(path, xyz, fields: dict | None = None, binary: bool = True,
              drop_nan: bool = False, double: bool | None = None, overwrite: bool = False,
              comments=()) -> dict:
    """Write points (N, 3) m with float32 scalar ``fields`` ({name: (N,)}) as a PLY vertex
    element (see the module docstring). ``double``: x, y, z as float64 (None: when a
    coordinate reaches DOUBLE_FROM in magnitude). ``drop_nan``: leave out the points whose
    ``temperature`` (else first field) is NaN. Returns {"path", "points", "dropped",
    "double"}."""
    path = check_new(path, overwrite, "the file")
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    fields = {str(k): np.asarray(v, np.float32).reshape(-1) for k, v in (fields or {}).items()}
    for k, v in fields.items():
        if len(v) != len(xyz):
            raise ValueError(f"field {k!r} has {len(v)} values for {len(xyz)} points")
        if not k.isidentifier():
            raise ValueError(f"PLY property name {k!r} must be a plain identifier")
    keep = np.ones(len(xyz), bool)
    if drop_nan and fields:
        keep = np.isfinite(fields.get("temperature", next(iter(fields.values()))))
    if double is None:
        double = bool(len(xyz)) and float(np.abs(xyz).max()) >= DOUBLE_FROM
    ct = "double" if double else "float"
    dt = np.dtype([(c, "<f8" if double else "<f4") for c in "xyz"]
                  + [(k, "<f4") for k in fields])
    rec = np.empty(int(keep.sum()), dt)
    for d, c in enumerate("xyz"):
        rec[c] = xyz[keep, d]
    for k, v in fields.items():
        rec[k] = v[keep]
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    head += [f"comment {c}" for c in comments]
    head += [f"element vertex {len(rec)}"] + [f"property {ct} {c}" for c in "xyz"]
    head += [f"property float {k}" for k in fields] + ["end_header"]
    with atomic_file(path) as f:
        f.write(("\n".join(head) + "\n").encode("ascii"))
        if binary:
            f.write(rec.tobytes())
        else:
            fx = "%.17g" if double else "%.9g"
            fmt = " ".join([fx] * 3 + ["%.9g"] * len(fields))
            np.savetxt(f, np.column_stack([rec[n].astype(np.float64) for n in dt.names]),
                       fmt=fmt, newline="\n")
    return {"path": path, "points": len(rec), "dropped": int((~keep).sum()),
            "double": bool(double)}


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
              "double": "f8", "float64": "f8"}


def read_ply(path) -> tuple[np.ndarray, dict, dict]:
    """Read a PLY point cloud with one vertex element of scalar properties (as ``write_ply``
    writes; binary little/big endian or ASCII). Returns (xyz (N, 3) float64, {property: (N,)
    array in its file type} for the other properties, header {"format", "comments",
    "properties": [(type, name)]})."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as err:
        raise SurveyError(f"cannot read the point cloud ({err.strerror or err}).", path,
                          hint="Give an existing PLY file (e.g. exported from CloudCompare "
                               "or Metashape).") from err
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise SurveyError("this is not a PLY file (no 'ply' / 'end_header').", path,
                          hint="Export the point cloud as PLY.")
    body = data[data.index(b"\n", end) + 1:]
    fmt, comments, props, n, element = None, [], [], 0, None
    for line in data[:end].decode("ascii", "replace").splitlines()[1:]:
        w = line.split()
        if not w:
            continue
        if w[0] == "format":
            fmt = w[1]
        elif w[0] == "comment":
            comments.append(line[8:])
        elif w[0] == "element":
            element = w[1]
            if element == "vertex":
                n = int(w[2])
            elif int(w[2]) and not props:
                raise SurveyError(f"the PLY file has a '{element}' element before its "
                                  "vertices.", path, hint="Export the vertices only.")
        elif w[0] == "property" and element == "vertex":
            if w[1] == "list" or w[1] not in _PLY_TYPES:
                raise SurveyError(f"unsupported vertex property '{line.strip()}'.", path,
                                  hint="Export scalar vertex properties only.")
            props.append((w[1], w[2]))
    if fmt == "ascii":
        rows = np.loadtxt(body.decode("ascii").splitlines()[:n], dtype=np.float64, ndmin=2)
        cols = {name: rows[:, k].astype(_PLY_TYPES[t]) for k, (t, name) in enumerate(props)}
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        dt = np.dtype([(name, order + _PLY_TYPES[t]) for t, name in props])
        rec = np.frombuffer(body, dt, count=n)
        cols = {name: rec[name].astype(rec.dtype[name].newbyteorder("=")) for _, name in props}
    xyz = np.stack([cols.pop(c).astype(np.float64) for c in "xyz"], axis=1)
    return xyz, cols, {"format": fmt, "comments": comments, "properties": props}
