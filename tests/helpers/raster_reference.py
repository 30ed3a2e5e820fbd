"""A texel rasteriser in plain numpy, the reference that tests/test_atlas_raster.py compares
the compiled one (addon.texturing.atlas.rasterize, addon.texturing.raster) against bit for
bit: the same fixed-point edge functions and top-left rule, written as whole-array steps.
Keep it simple rather than fast."""

from __future__ import annotations

import numpy as np

from addon.texturing.atlas import Atlas, TexelSurface
from addon.texturing.raster import SUBPIXEL


def rasterize_reference(atlas: Atlas, small_faces: bool = True, chunk: int = 1 << 18,
                        faces: np.ndarray | None = None) -> TexelSurface:
    """Every texel whose centre lies inside a face's UV triangle: what
    addon.texturing.atlas.rasterize returns (its docstring states the contract: fixed point,
    top-left rule, ``faces`` subsets, overlaps, the ``small_faces`` extras), computed in
    whole-array steps of about ``chunk`` texels."""
    if faces is not None:
        sub = np.asarray(faces, dtype=np.int64)
        part = Atlas(atlas.width, atlas.height, atlas.texel_size, atlas.vertices,
                     np.asarray(atlas.faces)[sub], atlas.uv, atlas.vertex_map,
                     np.asarray(atlas.chart)[sub], atlas.padding)
        s = rasterize_reference(part, small_faces, chunk)
        s.face = sub[s.face]
        return s
    W, H = int(atlas.width), int(atlas.height)
    Fc = np.asarray(atlas.faces, dtype=np.int64)
    uv = np.asarray(atlas.uv, dtype=np.float64)
    Vt = np.asarray(atlas.vertices, dtype=np.float64)
    nF = len(Fc)
    txy = uv * (W, H)                                       # texel coordinates
    area2, i0, nr, edges = _edge_functions(txy, Fc, H)
    R = int(nr.sum())
    rface = np.repeat(np.arange(nF, dtype=np.int64), nr)
    rstart = np.cumsum(nr) - nr
    rrow = np.take(i0, rface) + (np.arange(R, dtype=np.int64) - np.take(rstart, rface))
    jlo, cnt = _column_spans(edges, rface, rrow, W)
    maps = _FaceMaps(txy, Fc, Vt)
    t = _texels(maps, rface, rrow, jlo, cnt, chunk)
    overlaps = _one_face_per_texel(t, W, H)
    extra = 0
    if small_faces:
        per_face = np.bincount(rface, weights=cnt, minlength=nF) if R else np.zeros(nF)
        cand = np.nonzero((per_face == 0) & (area2 != 0) & (maps.ln > 0))[0]
        extra = _small_face_texels(t, cand, txy, Fc, Vt, maps.nrm, W, H)
    return TexelSurface(W, H, t["rows"], t["cols"], t["xyz"], t["normal"], t["face"],
                        t["bary"], maps.mesh_area, overlaps, extra)


def _edge_functions(txy, Fc, H):
    """UVs in fixed point, each triangle oriented positively: (twice the signed area, first
    texel row, row count per face, per edge (dx, c, m, sign(dy))).

    Edge a->b of a positive triangle: inside iff E = dx (py - ay) - dy (px - ax) >= tie,
    tie = 0 on top-left edges (dy < 0, or dy == 0 and dx > 0), else 1. At the centre of
    row py, column j (px = j S + S/2): num = dx py - c >= dy S j, c = dx ay +
    dy (S/2 - ax) + tie; dy < 0: j >= -floor(num / m), dy > 0: j <= floor(num / m),
    m = |dy| S; dy == 0: the whole row iff num >= 0."""
    S = SUBPIXEL
    half = S // 2
    P = np.rint(txy * S).astype(np.int64)[Fc]              # (F, 3, 2) fixed point
    x0, y0 = P[:, 0, 0], P[:, 0, 1]
    area2 = ((P[:, 1, 0] - x0) * (P[:, 2, 1] - y0) - (P[:, 1, 1] - y0) * (P[:, 2, 0] - x0))
    # orient every triangle positively (swap corners 1 and 2 for the edge tests only)
    neg = area2 < 0
    Q = P.copy()
    Q[neg, 1], Q[neg, 2] = P[neg, 2], P[neg, 1]
    ymin = Q[:, :, 1].min(axis=1)
    ymax = Q[:, :, 1].max(axis=1)
    i0 = np.maximum(-((half - ymin) // S), 0)               # ceil((ymin - half) / S)
    i1 = np.minimum((ymax - half) // S, H - 1)
    nr = np.where(area2 != 0, np.maximum(i1 - i0 + 1, 0), 0)
    edges = []
    for e in range(3):
        a, b = Q[:, e], Q[:, (e + 1) % 3]
        dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        tie = np.where((dy < 0) | ((dy == 0) & (dx > 0)), 0, 1)
        c = dx * a[:, 1] + dy * (half - a[:, 0]) + tie
        m = np.where(dy == 0, 1, np.abs(dy) * S)
        edges.append((dx, c, m, np.sign(dy).astype(np.int8)))
    return area2, i0, nr, edges


def _column_spans(edges, rface, rrow, W):
    """Per (face, row): the first covered column and the count of covered texels."""
    R = len(rface)
    py = rrow * SUBPIXEL + SUBPIXEL // 2
    jlo = np.zeros(R, np.int64)
    jhi = np.full(R, W - 1, np.int64)
    for dx, c, m, sg in edges:
        num = np.take(dx, rface) * py - np.take(c, rface)
        fl = num // np.take(m, rface)
        s = np.take(sg, rface)
        np.maximum(jlo, np.where(s < 0, -fl, 0), out=jlo)
        np.minimum(jhi, np.where(s > 0, fl, W - 1), out=jhi)
        jhi[(s == 0) & (num < 0)] = -1
    return jlo, np.maximum(jhi - jlo + 1, 0)


class _FaceMaps:
    """Per-face affine maps (float64, original corner order): barycentric gradients in texel
    coordinates (g1x, g1y, g2x, g2y), the first corner (tx0, ty0), the 3D corner and edges
    (P0, E1, E2 per axis), d(xyz)/d(column) DX; unit normals, their lengths, the mesh area."""

    def __init__(self, txy, Fc, Vt):
        t = txy[Fc]                                        # (F, 3, 2)
        e1 = t[:, 1] - t[:, 0]
        e2 = t[:, 2] - t[:, 0]
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        det = np.where(det == 0, 1.0, det)
        # l1 = ((x-x0) e2y - (y-y0) e2x) / det ; l2 = ((y-y0) e1x - (x-x0) e1y) / det
        self.g1x, self.g1y = e2[:, 1] / det, -e2[:, 0] / det
        self.g2x, self.g2y = -e1[:, 1] / det, e1[:, 0] / det
        self.tx0, self.ty0 = t[:, 0, 0].copy(), t[:, 0, 1].copy()
        tri = Vt[Fc]
        E1 = tri[:, 1] - tri[:, 0]
        E2 = tri[:, 2] - tri[:, 0]
        nrm = np.cross(E1, E2)
        self.ln = np.linalg.norm(nrm, axis=1)
        self.nrm = nrm / np.where(self.ln > 0, self.ln, 1.0)[:, None]
        self.mesh_area = float(0.5 * self.ln.sum())
        self.P0 = [tri[:, 0, d].copy() for d in range(3)]
        self.E1 = [E1[:, d].copy() for d in range(3)]
        self.E2 = [E2[:, d].copy() for d in range(3)]
        self.DX = [self.g1x * self.E1[d] + self.g2x * self.E2[d] for d in range(3)]


def _texels(maps, rface, rrow, jlo, cnt, chunk):
    """The covered texels of every (face, row) span, ordered by face: {rows, cols, face,
    bary, xyz, normal}, computed in chunks of about ``chunk`` texels (temporaries stay
    small)."""
    K = int(cnt.sum())
    R = len(rface)
    t = {"rows": np.empty(K, np.int32), "cols": np.empty(K, np.int32),
         "face": np.empty(K, np.int64), "bary": np.empty((K, 3), np.float32),
         "xyz": np.empty((K, 3), np.float64), "normal": np.empty((K, 3), np.float64)}
    cstart = np.cumsum(cnt) - cnt
    bounds = np.searchsorted(cstart, np.arange(0, K, chunk), side="right") - 1
    bounds = list(np.unique(np.maximum(bounds, 0))) + [R]
    for r0, r1 in zip(bounds[:-1], bounds[1:]):
        c = cnt[r0:r1]
        n = int(c.sum())
        if n == 0:
            continue
        k0 = int(cstart[r0])
        sl = slice(k0, k0 + n)
        f = rface[r0:r1]
        # values at the first covered column of each span, and steps per column
        px = jlo[r0:r1] + 0.5 - np.take(maps.tx0, f)
        py_ = rrow[r0:r1] + 0.5 - np.take(maps.ty0, f)
        a1, a2 = np.take(maps.g1x, f), np.take(maps.g2x, f)
        l1r = a1 * px + np.take(maps.g1y, f) * py_
        l2r = a2 * px + np.take(maps.g2y, f) * py_
        rid = np.repeat(np.arange(r1 - r0, dtype=np.int64), c)
        off = np.arange(n, dtype=np.int64) - np.take(cstart[r0:r1] - k0, rid)
        t["rows"][sl] = np.take(rrow[r0:r1], rid)
        t["cols"][sl] = np.take(jlo[r0:r1], rid) + off
        fr = np.take(f, rid)
        t["face"][sl] = fr
        offf = off.astype(np.float64)
        l1 = np.take(l1r, rid) + offf * np.take(a1, rid)
        l2 = np.take(l2r, rid) + offf * np.take(a2, rid)
        t["bary"][sl, 1] = l1
        t["bary"][sl, 2] = l2
        t["bary"][sl, 0] = 1.0 - l1 - l2
        for d in range(3):
            base = (np.take(maps.P0[d], f) + l1r * np.take(maps.E1[d], f)
                    + l2r * np.take(maps.E2[d], f))
            t["xyz"][sl, d] = np.take(base, rid) + offf * np.take(np.take(maps.DX[d], f), rid)
        t["normal"][sl] = np.take(maps.nrm, fr, axis=0)
    return t


def _one_face_per_texel(t, W, H) -> int:
    """Keeps the first face of a texel claimed twice (only overlapping UVs do); returns how
    many were dropped."""
    K = len(t["rows"])
    if not K:
        return 0
    if W * H < 2 ** 31:
        lin = t["rows"] * np.int32(W) + t["cols"]
        owner = np.empty(W * H, np.int32)
        order = np.arange(K, dtype=np.int32)
    else:
        lin = t["rows"].astype(np.int64) * W + t["cols"]
        owner = np.empty(W * H, np.int64)
        order = np.arange(K, dtype=np.int64)
    owner[lin] = order
    keep = owner[lin] == order
    if keep.all():
        return 0
    for k in t:
        t[k] = t[k][keep]
    return int(K - keep.sum())


def _small_face_texels(t, cand, txy, Fc, Vt, nrm, W, H) -> int:
    """Appends, for each face of ``cand`` (no texel centre inside), the texel under its UV
    centroid when no other face has it (the first such face wins); returns how many."""
    if not len(cand):
        return 0
    cu = txy[Fc[cand]].mean(axis=1)
    cj = np.clip(np.floor(cu[:, 0]), 0, W - 1).astype(np.int64)
    ci = np.clip(np.floor(cu[:, 1]), 0, H - 1).astype(np.int64)
    clin = ci * W + cj
    taken = np.zeros(W * H, bool)
    taken[t["rows"].astype(np.int64) * W + t["cols"]] = True
    free = ~taken[clin]
    _, first = np.unique(clin[free], return_index=True)
    pick = np.nonzero(free)[0][np.sort(first)]
    extra = len(pick)
    if extra:
        fe = cand[pick]
        t["rows"] = np.concatenate([t["rows"], ci[pick].astype(np.int32)])
        t["cols"] = np.concatenate([t["cols"], cj[pick].astype(np.int32)])
        t["face"] = np.concatenate([t["face"], fe])
        t["bary"] = np.concatenate([t["bary"], np.full((extra, 3), 1.0 / 3.0, np.float32)])
        t["xyz"] = np.concatenate([t["xyz"], Vt[Fc[fe]].mean(axis=1)])
        t["normal"] = np.concatenate([t["normal"], nrm[fe]])
    return extra
