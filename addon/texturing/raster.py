"""The texel rasteriser of addon.texturing.atlas.rasterize, compiled (numba) and parallel. No bpy.

``rasterize_fast`` is what ``addon.texturing.atlas.rasterize`` runs for a whole atlas. It returns
what the numpy rasteriser it replaced (kept as tests/helpers/raster_reference.py) computes, bit for
bit and in the same order: the same fixed-point snapping (``np.rint``, 1/1024 texel), integer edge
functions with the top-left rule, per (face, row) column spans, and the same float64 arithmetic,
operation by operation, for barycentrics, positions and normals (no fastmath: contracting into FMAs
would change the last bits). See that function's docstring for the semantics (it is the API).

Two passes over the faces: the first counts each face's texels (and its normal's length, and
whether it is a small face without any texel centre), a prefix sum gives each face's place in
the output, the second writes the texels of blocks of faces of about equal texel counts in
parallel. A texel claimed by several faces (overlapping UVs) is kept for the last of them in
texel order, as the numpy code's ``owner[lin] = order`` does; the per-texel owner image also
tells which texels are taken when small faces get their extra texel.

Also the parallel helpers that assemble the texture images from per-texel results (fill,
scatter, put, scatter_take, gutter_apply, viewer_channels) and reorder texels (gather_rows).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..compute import parallel
from ..compute.cache import disk_cache
from ..geometry import triangle_normal

__all__ = ["SUBPIXEL", "rasterize_fast", "uv_areas", "gutter_sources", "fill", "scatter",
           "put", "scatter_take", "gutter_apply", "viewer_channels", "gather_rows"]

SUBPIXEL = 1 << 10        # fixed point of the texel rasteriser: 1/1024 texel
_BLOCKS = 512             # pass 2 work blocks (of about equal texel counts)


def uv_areas(uv, F):
    """(M,) areas of triangles F (M, 3) in the plane of uv (N, 2), in uv's units squared:
    0.5 |(b - a) x (c - a)|, numpy's operations in numpy's order (the same bits)."""
    out = np.empty(len(F), np.float64)
    parallel.run_ranges(_uv_areas_range, len(F), uv, F, out, min_items=4096)
    return out


@njit(nogil=True, error_model="numpy")
def _uv_areas_range(uv, F, out, lo, hi):
    for f in range(lo, hi):
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        out[f] = 0.5 * abs((uv[b, 0] - uv[a, 0]) * (uv[c, 1] - uv[a, 1])
                           - (uv[c, 0] - uv[a, 0]) * (uv[b, 1] - uv[a, 1]))


def _row_counts(covered, r):
    """(H, W) int32: how many texels of row y within columns x - r .. x + r are covered (a
    sliding window per row)."""
    out = np.empty(covered.shape, np.int32)
    parallel.run_ranges(_row_counts_range, covered.shape[0], covered, int(r), out,
                        min_items=64)
    return out


@njit(nogil=True, error_model="numpy")
def _row_counts_range(covered, r, out, lo, hi):
    W = covered.shape[1]
    for y in range(lo, hi):
        c = 0
        for x in range(min(r, W - 1) + 1):
            c += 1 if covered[y, x] else 0
        for x in range(W):
            out[y, x] = c
            if x + r + 1 < W and covered[y, x + r + 1]:
                c += 1
            if x - r >= 0 and covered[y, x - r]:
                c -= 1


def gutter_sources(covered, chart, use_chart, r, src):
    """For addon.texturing.atlas.gutter_fill: src[y, x] = y' * W + x' of the covered texel whose
    value the uncovered texel (y, x) takes, -1 where it keeps its own; int32 (H, W).

    An uncovered texel with a covered texel within Chebyshev distance r takes the nearest
    covered texel (Euclidean; ties: the first in row-major order of the search window).
    With ``use_chart`` and chart[y, x] >= 0 only covered texels of that chart count, and
    one of them must lie within Chebyshev distance r. The nearest is then within
    r·sqrt(2), so a window of that radius is searched: exact, where a distance transform
    (cv2's 5x5 mask) approximates."""
    rc = _row_counts(covered, int(r))
    parallel.run_ranges(_gutter_rows, covered.shape[0], covered, chart, bool(use_chart),
                        int(r), rc, src, parts=4 * parallel.thread_count(), min_items=16)


@njit(nogil=True, error_model="numpy")
def _gutter_rows(covered, chart, use_chart, r, rc, src, lo, hi):
    """gutter_sources for rows lo..hi."""
    H, W = covered.shape
    R = int(math.floor(r * math.sqrt(2.0)))
    for y in range(lo, hi):
        for x in range(W):
            src[y, x] = -1
            if covered[y, x]:
                continue
            # no covered texel within Chebyshev distance r (most of the empty atlas): -1
            k = 0
            for yy in range(max(y - int(r), 0), min(y + int(r) + 1, H)):
                k += rc[yy, x]
            if k == 0:
                continue
            own = chart[y, x] if use_chart else -1
            best = np.int64(-1)
            bd = np.int64(1) << 62
            near = False
            for yy in range(max(y - R, 0), min(y + R + 1, H)):
                dy = yy - y
                for xx in range(max(x - R, 0), min(x + R + 1, W)):
                    if not covered[yy, xx]:
                        continue
                    if own >= 0 and chart[yy, xx] != own:
                        continue
                    dx = xx - x
                    if abs(dy) <= r and abs(dx) <= r:
                        near = True
                    d2 = dy * dy + dx * dx
                    if d2 < bd:
                        bd = d2
                        best = yy * W + xx
            if near:
                src[y, x] = best


# ----------------------------------------------------------------------------- per face

@njit(inline="always", error_model="numpy")
def _corners(Pv, Fc, f):
    """Fixed-point corners, positively oriented (1 and 2 swapped if the area is negative),
    and the signed doubled area of the original order."""
    a, b, c = Fc[f, 0], Fc[f, 1], Fc[f, 2]
    x0, y0 = Pv[a, 0], Pv[a, 1]
    x1, y1 = Pv[b, 0], Pv[b, 1]
    x2, y2 = Pv[c, 0], Pv[c, 1]
    area2 = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    if area2 < 0:
        x1, y1, x2, y2 = x2, y2, x1, y1
    return area2, x0, y0, x1, y1, x2, y2


@njit(inline="always", error_model="numpy")
def _row_range(y0, y1, y2, H, S, half):
    ymin = min(y0, min(y1, y2))
    ymax = max(y0, max(y1, y2))
    i0 = max(-((-(ymin - half)) // S), 0)
    i1 = min((ymax - half) // S, H - 1)
    return i0, i1


@njit(inline="always", error_model="numpy")
def _edge(ax, ay, bx, by, S, half):
    """Edge a->b: (dx, c, m, sign(dy)); inside iff dx py - c >= dy S j (see rasterize)."""
    dx = bx - ax
    dy = by - ay
    tie = 0 if (dy < 0 or (dy == 0 and dx > 0)) else 1
    c = dx * ay + dy * (half - ax) + tie
    if dy == 0:
        m = 1
        sg = 0
    elif dy < 0:
        m = -dy * S
        sg = -1
    else:
        m = dy * S
        sg = 1
    return dx, c, m, sg


@njit(inline="always", error_model="numpy")
def _clip(py, dx, c, m, sg, jlo, jhi):
    num = dx * py - c
    fl = num // m
    if sg < 0:
        jlo = max(jlo, -fl)
    elif sg > 0:
        jhi = min(jhi, fl)
    elif num < 0:
        jhi = -1
    return jlo, jhi


# ------------------------------------------------------------------------------- passes

def _count(Pv, Fc, Vt, W, H):
    """Texels per face, |cross(E1, E2)| per face, and faces without a texel centre (with a
    nonzero UV and 3D area: candidates for an extra texel)."""
    nF = Fc.shape[0]
    cnt = np.zeros(nF, np.int64)
    ln = np.empty(nF, np.float64)
    cand = np.zeros(nF, np.bool_)
    parallel.run_ranges(_count_range, nF, Pv, Fc, Vt, int(W), int(H), cnt, ln, cand,
                        parts=4 * parallel.thread_count(), min_items=4096)
    return cnt, ln, cand


@njit(nogil=True, error_model="numpy")
def _count_range(Pv, Fc, Vt, W, H, cnt, ln, cand, lo, hi):
    S = SUBPIXEL
    half = S // 2
    for f in range(lo, hi):
        area2, x0, y0, x1, y1, x2, y2 = _corners(Pv, Fc, f)
        n = 0
        if area2 != 0:
            i0, i1 = _row_range(y0, y1, y2, H, S, half)
            dxa, ca, ma, sa = _edge(x0, y0, x1, y1, S, half)
            dxb, cb, mb, sb = _edge(x1, y1, x2, y2, S, half)
            dxc, cc, mc, sc = _edge(x2, y2, x0, y0, S, half)
            for i in range(i0, i1 + 1):
                py = i * S + half
                jlo, jhi = _clip(py, dxa, ca, ma, sa, 0, W - 1)
                jlo, jhi = _clip(py, dxb, cb, mb, sb, jlo, jhi)
                jlo, jhi = _clip(py, dxc, cc, mc, sc, jlo, jhi)
                if jhi >= jlo:
                    n += jhi - jlo + 1
        cnt[f] = n
        l = triangle_normal(Vt, Fc, f)[0]
        ln[f] = l
        cand[f] = n == 0 and area2 != 0 and l > 0


def _fill(mesh, size, work, out, per_texel):
    """Write every face's texels from start[f] on (faces fb[b]..fb[b+1] per work block).

    ``mesh`` = (Pv fixed-point UVs, faces Fc, texel-coordinate UVs txy, vertices Vt),
    ``size`` = (W, H) texels, ``work`` = (start, fb), ``out`` = (rows, cols, face, bary,
    xyz, normal); ``normal`` per texel if per_texel, else per face (F, 3)."""
    W, H = size
    parallel.run_ranges(_fill_blocks, len(work[1]) - 1, tuple(mesh), (int(W), int(H)),
                        tuple(work), tuple(out), bool(per_texel),
                        parts=4 * parallel.thread_count())


@njit(nogil=True, error_model="numpy")
def _fill_blocks(mesh, size, work, out, per_texel, b0, b1):
    """_fill's work blocks b0..b1."""
    Pv, Fc, txy, Vt = mesh
    W, H = size
    start, fb = work
    rows, cols, face, bary, xyz, normal = out
    S = SUBPIXEL
    half = S // 2
    for b in range(b0, b1):
        for f in range(fb[b], fb[b + 1]):
            k = start[f]
            if start[f + 1] == k:
                continue
            area2, x0, y0, x1, y1, x2, y2 = _corners(Pv, Fc, f)
            i0, i1 = _row_range(y0, y1, y2, H, S, half)
            dxa, ca, ma, sa = _edge(x0, y0, x1, y1, S, half)
            dxb, cb, mb, sb = _edge(x1, y1, x2, y2, S, half)
            dxc, cc, mc, sc = _edge(x2, y2, x0, y0, S, half)
            # affine maps (float64, original corner order)
            a, bb, c = Fc[f, 0], Fc[f, 1], Fc[f, 2]
            tx0 = txy[a, 0]
            ty0 = txy[a, 1]
            e1x = txy[bb, 0] - tx0
            e1y = txy[bb, 1] - ty0
            e2x = txy[c, 0] - tx0
            e2y = txy[c, 1] - ty0
            det = e1x * e2y - e1y * e2x
            if det == 0:
                det = 1.0
            g1x = e2y / det
            g1y = (-e2x) / det
            g2x = (-e1y) / det
            g2y = e1x / det
            _, nx, ny, nz, E1x, E1y, E1z, E2x, E2y, E2z = triangle_normal(Vt, Fc, f)
            p0x, p0y, p0z = Vt[a, 0], Vt[a, 1], Vt[a, 2]
            dXx = g1x * E1x + g2x * E2x
            dXy = g1x * E1y + g2x * E2y
            dXz = g1x * E1z + g2x * E2z
            for i in range(i0, i1 + 1):
                py = i * S + half
                jlo, jhi = _clip(py, dxa, ca, ma, sa, 0, W - 1)
                jlo, jhi = _clip(py, dxb, cb, mb, sb, jlo, jhi)
                jlo, jhi = _clip(py, dxc, cc, mc, sc, jlo, jhi)
                if jhi < jlo:
                    continue
                px = (float(jlo) + 0.5) - tx0
                pyf = (float(i) + 0.5) - ty0
                l1r = g1x * px + g1y * pyf
                l2r = g2x * px + g2y * pyf
                bx = (p0x + l1r * E1x) + l2r * E2x
                by = (p0y + l1r * E1y) + l2r * E2y
                bz = (p0z + l1r * E1z) + l2r * E2z
                for j in range(jlo, jhi + 1):
                    off = float(j - jlo)
                    l1 = l1r + off * g1x
                    l2 = l2r + off * g2x
                    rows[k] = i
                    cols[k] = j
                    face[k] = f
                    bary[k, 0] = (1.0 - l1) - l2
                    bary[k, 1] = l1
                    bary[k, 2] = l2
                    xyz[k, 0] = bx + off * dXx
                    xyz[k, 1] = by + off * dXy
                    xyz[k, 2] = bz + off * dXz
                    if per_texel:
                        normal[k, 0] = nx
                        normal[k, 1] = ny
                        normal[k, 2] = nz
                    k += 1
            if not per_texel:
                normal[f, 0] = nx
                normal[f, 1] = ny
                normal[f, 2] = nz


def _clear(owner):
    fill(owner, owner.dtype.type(-1))


@njit(nogil=True, error_model="numpy")
def _claim(rows, cols, K, W, owner):
    """owner[texel] = the last k that claims it (numpy's ``owner[lin] = order``)."""
    for k in range(K):
        owner[rows[k] * W + cols[k]] = k


def _lost(rows, cols, K, W, owner):
    """How many of the K texels lost their texel to a later claim (owner)."""
    return sum(parallel.run_ranges(_lost_range, int(K), rows, cols, int(W), owner,
                                   min_items=65536))


@njit(nogil=True, error_model="numpy")
def _lost_range(rows, cols, W, owner, lo, hi):
    n = 0
    for k in range(lo, hi):
        if owner[rows[k] * W + cols[k]] != k:
            n += 1
    return n


@njit(nogil=True, error_model="numpy")
def _compact(rows, cols, face, bary, xyz, normal, K, W, owner, per_texel):
    """Keep, in place and in order, the texels k that own their texel; returns their count."""
    n = 0
    for k in range(K):
        if owner[rows[k] * W + cols[k]] == k:
            if n != k:
                rows[n] = rows[k]
                cols[n] = cols[k]
                face[n] = face[k]
                for d in range(3):
                    bary[n, d] = bary[k, d]
                    xyz[n, d] = xyz[k, d]
                    if per_texel:
                        normal[n, d] = normal[k, d]
            n += 1
    return n


@njit(nogil=True, error_model="numpy")
def _normals(Vt, Fc, fe, out):
    for q in range(len(fe)):
        _, nx, ny, nz, _a, _b, _c, _d, _e, _f = triangle_normal(Vt, Fc, fe[q])
        out[q, 0] = nx
        out[q, 1] = ny
        out[q, 2] = nz


_STREAM = 1 << 16         # elementwise loops: no range shorter than this


def fill(dst, value):
    """dst[:] = value for a 1-D array, in parallel (fresh memory is paged in by both
    cores: a new 4096² image's first touch is what it costs)."""
    parallel.run_ranges(_fill_range, dst.shape[0], dst, value, min_items=_STREAM)


@njit(nogil=True, error_model="numpy")
def _fill_range(dst, value, lo, hi):
    for i in range(lo, hi):
        dst[i] = value


def scatter(lin, src, dst):
    """dst[lin[k]] = src[k] in parallel (1-D arrays; ``lin`` without repeats, as texel
    indices row * W + col are)."""
    parallel.run_ranges(_scatter_range, lin.shape[0], lin, src, dst, min_items=_STREAM)


@njit(nogil=True, error_model="numpy")
def _scatter_range(lin, src, dst, lo, hi):
    for k in range(lo, hi):
        dst[lin[k]] = src[k]


def gutter_apply(src, img, out):
    """out[i] = img[src[i]] where src[i] >= 0, else img[i], for (N, C) arrays (rows =
    texels, row-major) in parallel: addon.texturing.atlas.gutter_fill's copy (values are copied,
    not converted: NaN payloads are kept)."""
    parallel.run_ranges(_gutter_apply_range, src.shape[0], src, img, out, min_items=_STREAM)


@njit(nogil=True, error_model="numpy")
def _gutter_apply_range(src, img, out, lo, hi):
    for i in range(lo, hi):
        j = np.int64(src[i]) if src[i] >= 0 else np.int64(i)
        for c in range(img.shape[1]):
            out[i, c] = img[j, c]


def viewer_channels(T, no_data, Y, A):
    """Y[i] = T[i] where T[i] is finite, else no_data; A[i] = 1.0 there, else 0.0 (the
    viewer channels of temperature.exr, addon.texturing.job), in parallel."""
    parallel.run_ranges(_viewer_channels_range, T.shape[0], T, no_data, Y, A,
                        min_items=_STREAM)


@njit(nogil=True, error_model="numpy")
def _viewer_channels_range(T, no_data, Y, A, lo, hi):
    for i in range(lo, hi):
        t = T[i]
        if math.isfinite(t):
            Y[i] = t
            A[i] = 1.0
        else:
            Y[i] = no_data
            A[i] = 0.0


def gather_rows(src, idx, out):
    """out[k] = src[idx[k]] for the rows of (N, C) arrays, in parallel (numpy's take along
    axis 0, values copied as they are)."""
    parallel.run_ranges(_gather_rows_range, idx.shape[0], src, idx, out, min_items=_STREAM)


@njit(nogil=True, error_model="numpy")
def _gather_rows_range(src, idx, out, lo, hi):
    for k in range(lo, hi):
        i = idx[k]
        for c in range(src.shape[1]):
            out[k, c] = src[i, c]


def put(lin, value, dst):
    """dst[lin[k]] = value in parallel."""
    parallel.run_ranges(_put_range, lin.shape[0], lin, value, dst, min_items=_STREAM)


@njit(nogil=True, error_model="numpy")
def _put_range(lin, value, dst, lo, hi):
    for k in range(lo, hi):
        dst[lin[k]] = value


def scatter_take(lin, idx, table, dst):
    """dst[lin[k]] = table[idx[k]] in parallel (e.g. each texel's chart from its face)."""
    parallel.run_ranges(_scatter_take_range, lin.shape[0], lin, idx, table, dst,
                        min_items=_STREAM)


@njit(nogil=True, error_model="numpy")
def _scatter_take_range(lin, idx, table, dst, lo, hi):
    for k in range(lo, hi):
        dst[lin[k]] = table[idx[k]]


for _fn in (_row_counts_range, _count_range, _fill_blocks, _claim, _lost_range, _compact,
            _normals, _uv_areas_range, _gutter_rows, _fill_range,
            _scatter_range, _put_range, _scatter_take_range, _gutter_apply_range,
            _viewer_channels_range, _gather_rows_range):
    disk_cache(_fn)
del _fn


# --------------------------------------------------------------------------------- entry

def rasterize_fast(W, H, Fc, uv, Vt, small_faces=True, per_texel_normals=True) -> tuple:
    """addon.texturing.atlas.rasterize for a whole atlas (W x H texels, faces Fc (F, 3), UVs uv (M,
    2) glTF, vertices Vt (M, 3)), bit-identical and in the same order. Returns (rows int32, cols
    int32, xyz (K, 3) float64, normal (K, 3) float64, face int64, bary (K, 3) float32, mesh_area,
    overlaps, extra); with ``per_texel_normals=False`` normal is (F, 3), the unit normal of every
    face (zero for faces with no texel), texel k's being normal[face[k]]."""
    W, H = int(W), int(H)
    Fc = np.ascontiguousarray(Fc, dtype=np.int64).reshape(-1, 3)
    uv = np.asarray(uv, dtype=np.float64)
    Vt = np.ascontiguousarray(Vt, dtype=np.float64)
    nF = len(Fc)
    txy = np.ascontiguousarray(uv * (W, H))                 # texel coordinates
    Pv = np.ascontiguousarray(np.rint(txy * SUBPIXEL).astype(np.int64))

    cnt, ln, cflag = _count(Pv, Fc, Vt, W, H)
    mesh_area = float(0.5 * ln.sum())
    del ln
    start = np.zeros(nF + 1, np.int64)
    np.cumsum(cnt, out=start[1:])
    del cnt
    K = int(start[-1])
    cand = np.nonzero(cflag)[0] if small_faces else np.zeros(0, np.int64)
    del cflag
    n_alloc = K + len(cand)                                  # room for the extras

    rows = np.empty(n_alloc, np.int32)
    cols = np.empty(n_alloc, np.int32)
    face = np.empty(n_alloc, np.int64)
    bary = np.empty((n_alloc, 3), np.float32)
    xyz = np.empty((n_alloc, 3), np.float64)
    if per_texel_normals:
        normal = np.empty((n_alloc, 3), np.float64)
    else:
        normal = np.zeros((nF, 3), np.float64)
    if K:
        nb = min(_BLOCKS, nF)
        fb = np.searchsorted(start, (np.arange(nb + 1, dtype=np.int64) * K) // nb, "left")
        fb[0], fb[-1] = 0, nF
        fb = np.unique(fb)
        _fill((Pv, Fc, txy, Vt), (W, H), (start, fb), (rows, cols, face, bary, xyz, normal),
              per_texel_normals)
    del start, Pv

    # ---- one face per texel (only overlapping UVs can claim a texel twice)
    n = K
    overlaps = 0
    extra = 0
    if K or len(cand):
        big = W * H >= 2 ** 31 or n_alloc >= 2 ** 31
        owner = np.empty(W * H, np.int64 if big else np.int32)
        if len(cand):
            _clear(owner)                                    # -1: no face
        if K:
            _claim(rows, cols, K, W, owner)
            overlaps = int(_lost(rows, cols, K, W, owner))
        if len(cand):
            cu = txy[Fc[cand]].mean(axis=1)
            cj = np.clip(np.floor(cu[:, 0]), 0, W - 1).astype(np.int64)
            ci = np.clip(np.floor(cu[:, 1]), 0, H - 1).astype(np.int64)
            clin = ci * W + cj
            free = owner[clin] < 0
            _, first = np.unique(clin[free], return_index=True)
            pick = np.nonzero(free)[0][np.sort(first)]
            extra = len(pick)
        if overlaps:
            n = int(_compact(rows, cols, face, bary, xyz, normal, K, W, owner,
                             per_texel_normals))
        del owner
        if extra:
            fe = cand[pick]
            sl = slice(n, n + extra)
            rows[sl] = ci[pick]
            cols[sl] = cj[pick]
            face[sl] = fe
            bary[sl] = np.float32(1.0 / 3.0)
            xyz[sl] = Vt[Fc[fe]].mean(axis=1)
            if per_texel_normals:
                _normals(Vt, Fc, fe, normal[sl])
            else:
                _normals(Vt, Fc, fe, fe_n := np.empty((extra, 3)))
                normal[fe] = fe_n
    total = n + extra
    out = [rows, cols, xyz, normal, face, bary]
    if not per_texel_normals:
        out = [rows, cols, xyz, face, bary]
    if total < n_alloc:
        # views when little is wasted; copies (and the big buffers freed) otherwise
        keep_view = n_alloc - total <= n_alloc // 16
        out = [a[:total] if keep_view else a[:total].copy() for a in out]
    if per_texel_normals:
        rows, cols, xyz, normal, face, bary = out
    else:
        rows, cols, xyz, face, bary = out
    return rows, cols, xyz, normal, face, bary, mesh_area, overlaps, extra
