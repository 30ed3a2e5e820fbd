"""The compiled inner loop of projection and fusion (numba). No bpy.

``fuse_faces`` does, for a range of faces and every texel of them, what addon.texturing.projection's
module docstring describes (angle, lens, border, occlusion, depth edge, sampling, weight),
for all views at once, texel by texel: each texel's samples are accumulated in registers,
so threads never share a texel and memory is a few arrays per texel. Views are culled per
face first (front-facing within the angle limit, inside the view's cone, both with slack
for the face's extent).

Per-view data come flattened: ``maps`` (P, 2) float32 holds, per pixel, each view's image (°C, NaN =
unusable) and depth map (metres along the pixel-centre ray, inf = miss) side by side (one cache line
serves both), ``emap`` (P,) uint16 the squared depth-edge distance (px², exact: cv2's exact
Euclidean transform gives square roots of integers; clipped at 65535, i.e. 255.998 px), row-major,
view k's pixels from ``pix_off[k]``. Lens models are tables (addon.cameras.lens), or closed forms
for the radial-tangential pinhole models (``cam_poly``: reading a 4 MB table for every sample cost
40 % of the kernel's time). Pixel convention: COLMAP (pixel (j, i) has its centre at (j + 0.5, i +
0.5)).

Accumulators (float64, updated in place, so a survey can be fused in groups of views):
``acc`` (K, 4) = sum w, sum w T, sum w T², n; ``best`` (K, 5) float32 = best w, T, angle (deg),
gsd (m/px of surface), distance (m); ``best_view`` (K,) int32. ``med`` (K,) receives the
median of the samples when ``want_median`` (then all views must be in one call).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from ..cameras.lens import lens_table, poly_params
from ..cameras.network import unique_cameras
from ..compute import parallel
from ..compute.cache import disk_cache

# counters per (block, view): candidates, used, then addon.texturing.projection.REASONS in order
C_CAND, C_USED, C_ANGLE, C_OUTSIDE, C_BORDER, C_OCCLUDED, C_EDGE, C_MASKED, C_SURPLUS = range(9)
N_COUNTERS = 9
EDGE_CLIP = 65535     # squared edge distances (px²) are clipped here (uint16)
# floating-point liberties that keep NaN/inf semantics (the kernel tests for them)
_FAST = {"contract", "arcp", "nsz", "afn"}


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _bilinear_weights(fx, fy):
    """Weights of the four neighbours (top-left, top-right, bottom-left, bottom-right) at
    fractional offsets fx, fy in [0, 1)."""
    return (1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _lens(kind, meta, table, c, x, y, z):
    """Pixel (u, v) of camera-frame point (x, y, z) through camera c's table (meta from
    kernel_meta); (nan, nan) if it does not project. (Whole arrays + index: slicing per sample would
    cost a view
    object and its reference counting.)"""
    if not z > 1e-12:
        return math.nan, math.nan
    if kind == 2:
        u = (math.atan2(x, z) / (2.0 * math.pi) + 0.5) * meta[c, 0]
        v = (0.5 - math.atan2(-y, math.sqrt(x * x + z * z)) / math.pi) * meta[c, 1]
        return u, v
    if kind == 0:
        iz = 1.0 / z
        a = x * iz
        b = y * iz
    else:
        rho = math.sqrt(x * x + y * y)
        if rho > 1e-15:
            s = math.atan2(rho, z) / rho
        else:
            s = 1.0 / z
        a = x * s
        b = y * s
    n = table.shape[1]
    fx = (a - meta[c, 0]) * meta[c, 5]
    fy = (b - meta[c, 1]) * meta[c, 6]
    if not (fx >= 0.0 and fy >= 0.0 and fx < n - 1 and fy < n - 1):
        return math.nan, math.nan
    j = int(fx)
    i = int(fy)
    ax = fx - j
    ay = fy - i
    w00, w01, w10, w11 = _bilinear_weights(ax, ay)
    u = (table[c, i, j, 0] * w00 + table[c, i, j + 1, 0] * w01
         + table[c, i + 1, j, 0] * w10 + table[c, i + 1, j + 1, 0] * w11)
    v = (table[c, i, j, 1] * w00 + table[c, i, j + 1, 1] * w01
         + table[c, i + 1, j, 1] * w10 + table[c, i + 1, j + 1, 1] * w11)
    return u, v


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _poly_consts(poly, meta, table_n, c):
    """Camera c's closed-form lens constants as a tuple of floats (loaded once per view,
    not per sample): grid box x0, y0, 1/step x, 1/step y, last node, then fx, fy, cx, cy,
    k1..k6, p1, p2 (addon.cameras.lens.poly_params) and 1.0 if k4..k6 are not all zero."""
    rational = 1.0 if (poly[c, 8] != 0.0 or poly[c, 9] != 0.0 or poly[c, 10] != 0.0) else 0.0
    return (meta[c, 0], meta[c, 1], meta[c, 5], meta[c, 6], float(table_n - 1),
            poly[c, 1], poly[c, 2], poly[c, 3], poly[c, 4], poly[c, 5], poly[c, 6],
            poly[c, 7], poly[c, 8], poly[c, 9], poly[c, 10], poly[c, 11], poly[c, 12],
            rational)


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _lens_closed(lc, x, y, z):
    """Pixel (u, v) of camera-frame point (x, y, z) by a closed-form model (constants lc
    from _poly_consts), over the same domain as its table (the grid box); (nan, nan)
    outside."""
    if not z > 1e-12:
        return math.nan, math.nan
    iz = 1.0 / z
    a = x * iz
    b = y * iz
    gx = (a - lc[0]) * lc[2]
    gy = (b - lc[1]) * lc[3]
    if not (gx >= 0.0 and gy >= 0.0 and gx < lc[4] and gy < lc[4]):
        return math.nan, math.nan
    s = a * a + b * b
    rad = s * (lc[9] + s * (lc[10] + s * lc[11]))
    if lc[17] != 0.0:                                  # FULL_OPENCV's rational model
        den = 1.0 + s * (lc[12] + s * (lc[13] + s * lc[14]))
        rad = (1.0 + rad) / den - 1.0
    p1 = lc[15]
    p2 = lc[16]
    ab = a * b
    du = a * rad + 2.0 * p1 * ab + p2 * (s + 2.0 * a * a)
    dv = b * rad + 2.0 * p2 * ab + p1 * (s + 2.0 * b * b)
    return lc[5] * (a + du) + lc[7], lc[6] * (b + dv) + lc[8]


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _lens_poly(poly, meta, table_n, c, x, y, z):
    """Pixel (u, v) of camera-frame point (x, y, z) by camera c's closed-form model
    (addon.cameras.lens.poly_params; no memory reads but the 13 coefficients), over the same
    domain as its table (the grid box of meta, nodes 0..table_n-1); (nan, nan) outside."""
    return _lens_closed(_poly_consts(poly, meta, table_n, c), x, y, z)


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _bilinear(m, ch, off, W, H, u, v):
    """Bilinear sample of channel ch of the maps at (u, v); NaN if outside or any of the 4
    is NaN."""
    x = u - 0.5
    y = v - 0.5
    if not (x >= 0.0 and y >= 0.0):
        return math.nan
    x0 = int(x)           # = floor(x) for x >= 0
    y0 = int(y)
    if x0 + 1 >= W or y0 + 1 >= H:
        return math.nan
    fx = x - x0
    fy = y - y0
    p = off + y0 * W + x0
    a = np.float64(m[p, ch])
    b = np.float64(m[p + 1, ch])
    c = np.float64(m[p + W, ch])
    d = np.float64(m[p + W + 1, ch])
    return (a * (1 - fx) * (1 - fy) + b * fx * (1 - fy) + c * (1 - fx) * fy + d * fx * fy)


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _bilinear_at(m, ch, p, W, w00, w01, w10, w11):
    """Channel ch of the maps bilinearly at pixel p (its top-left neighbour) with weights
    given. p, W unsigned: numba adds negative-index wrap-around code to signed indices,
    which cost ~15 % of the kernel."""
    one = np.uint64(1)
    return (np.float64(m[p, ch]) * w00 + np.float64(m[p + one, ch]) * w01
            + np.float64(m[p + W, ch]) * w10 + np.float64(m[p + W + one, ch]) * w11)


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _pixel_at(off, W, H, u, v):
    """Index (from off, row-major) of the pixel containing (u, v); -1 outside."""
    if not (u >= 0.0 and v >= 0.0):
        return -1
    j = int(u)
    i = int(v)
    if j >= W or i >= H:
        return -1
    return off + i * W + j


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _nearest(m, ch, off, W, H, u, v):
    p = _pixel_at(off, W, H, u, v)
    return math.nan if p < 0 else np.float64(m[np.uint64(p), ch])


@njit(inline="always", error_model="numpy", fastmath=_FAST)
def _nearest_edge(emap, off, W, H, u, v):
    """Depth-edge distance (px) of the pixel containing (u, v) from the squared map: the
    float32 square root, i.e. exactly cv2's float32 distance; NaN outside."""
    p = _pixel_at(off, W, H, u, v)
    return math.nan if p < 0 else \
        np.float64(np.float32(math.sqrt(np.float64(emap[np.uint64(p)]))))


@njit(inline="always", error_model="numpy")
def _better(k1, v1, k2, v2):
    """The ranking's order: larger key first; equal keys: smaller view index first."""
    return k1 > k2 or (k1 == k2 and v1 < v2)


@njit(nogil=True, error_model="numpy")
def _rank_more(cand, key, nr, nc, take, tk, tc, rk, rc):
    """Moves the ``take`` best of cand[nr:nc] (largest key; equal keys: smaller view index
    first) into cand[nr:nr + take] in that order, the others after them; returns the new
    ranked length. One pass keeps the best so far in tk/tc (insertion; few insertions once
    it is full), a second moves the others to rk/rc: O(nc + insertions · take), where a
    selection took take · nc comparisons (2 s of the benchmark's kernel)."""
    T = min(take, nc - nr)
    if T <= 0:
        return nr
    t = 0
    for c in range(nr, nc):
        k = key[c]
        v = cand[c]
        if t == T:
            if not _better(k, v, tk[T - 1], tc[T - 1]):
                continue
            j = T - 1
        else:
            j = t
            t += 1
        while j > 0 and _better(k, v, tk[j - 1], tc[j - 1]):
            tk[j] = tk[j - 1]
            tc[j] = tc[j - 1]
            j -= 1
        tk[j] = k
        tc[j] = v
    kT = tk[T - 1]
    vT = tc[T - 1]
    w = 0
    for c in range(nr, nc):
        k = key[c]
        v = cand[c]
        if not (k > kT or (k == kT and v <= vT)):
            rk[w] = k
            rc[w] = v
            w += 1
    for i in range(T):
        cand[nr + i] = tc[i]
        key[nr + i] = tk[i]
    for i in range(w):
        cand[nr + T + i] = rc[i]
        key[nr + T + i] = rk[i]
    return nr + T


@njit(nogil=True, error_model="numpy")
def group_texels(face, n_faces):
    """Texels grouped by face, a counting sort (stable: a face's texels keep their order):
    (order, start, count) with texels order[start[g]:start[g] + count[g]] on the g-th face
    that has texels, faces in index order. ``face`` (K,) face index of each texel."""
    per = np.zeros(n_faces + 1, np.int64)
    for i in range(face.shape[0]):
        per[face[i] + 1] += 1
    n_groups = 0
    for f in range(n_faces):
        if per[f + 1] > 0:
            n_groups += 1
        per[f + 1] += per[f]
    start = np.empty(n_groups, np.int64)
    count = np.empty(n_groups, np.int64)
    g = 0
    for f in range(n_faces):
        c = per[f + 1] - per[f]
        if c > 0:
            start[g] = per[f]
            count[g] = c
            g += 1
    order = np.empty(face.shape[0], np.int64)
    for i in range(face.shape[0]):
        f = face[i]
        order[per[f]] = i
        per[f] += 1
    return order, start, count


@njit(nogil=True, error_model="numpy")
def visit_order(order, start, count):
    """Texel indices face group by face group (groups in the order given): the texels of
    group g at positions cstart[g]:cstart[g] + count[g]; returns (texel index per
    position, cstart)."""
    cstart = np.empty(start.shape[0], np.int64)
    out = np.empty(order.shape[0], np.int64)
    q = 0
    for g in range(start.shape[0]):
        cstart[g] = q
        for t in range(start[g], start[g] + count[g]):
            out[q] = order[t]
            q += 1
    return out[:q], cstart


@njit(nogil=True, error_model="numpy")
def interleave_bits(q, bits):
    """Z-curve codes of (N, 3) non-negative int64 cell coordinates: bit b of axis a goes to
    bit 3 b + a."""
    code = np.zeros(q.shape[0], np.int64)
    for i in range(q.shape[0]):
        c = 0
        for b in range(bits):
            for a in range(3):
                c |= ((q[i, a] >> b) & 1) << (3 * b + a)
        code[i] = c
    return code


def face_spheres(xyz, order, start, count):
    """Per face group (texels order[start[f]:start[f]+count[f]]): centre = mean of its
    texel positions, radius = largest texel distance from it + 1 mm (metres)."""
    nf = start.shape[0]
    fc = np.empty((nf, 3))
    fr = np.empty(nf)
    parallel.run_ranges(_face_spheres_range, nf, xyz, order, start, count, fc, fr,
                        min_items=4096)
    return fc, fr


@njit(nogil=True, error_model="numpy")
def _face_spheres_range(xyz, order, start, count, fc, fr, lo, hi):
    for f in range(lo, hi):
        a, b = start[f], start[f] + count[f]
        cx = cy = cz = 0.0
        for q in range(a, b):
            i = order[q]
            cx += xyz[i, 0]
            cy += xyz[i, 1]
            cz += xyz[i, 2]
        n = b - a
        cx /= n
        cy /= n
        cz /= n
        r2 = 0.0
        for q in range(a, b):
            i = order[q]
            d = (xyz[i, 0] - cx) ** 2 + (xyz[i, 1] - cy) ** 2 + (xyz[i, 2] - cz) ** 2
            r2 = max(r2, d)
        fc[f, 0] = cx
        fc[f, 1] = cy
        fc[f, 2] = cz
        fr[f] = math.sqrt(r2) + 1e-3


@njit(nogil=True, error_model="numpy")
def kernel_meta(cam_meta, n):
    """lens_table meta (C, 5) -> (C, 9): + inverse grid steps and the grid's far corner
    (x0 + (n-1) step_x, y0 + (n-1) step_y), as _lens and the face culling use them."""
    meta = np.empty((cam_meta.shape[0], 9))
    for c in range(cam_meta.shape[0]):
        for e in range(5):          # (a slice assignment compiled for 2 s)
            meta[c, e] = cam_meta[c, e]
        meta[c, 5] = 1.0 / cam_meta[c, 2] if cam_meta[c, 2] != 0 else 0.0
        meta[c, 6] = 1.0 / cam_meta[c, 3] if cam_meta[c, 3] != 0 else 0.0
        meta[c, 7] = cam_meta[c, 0] + cam_meta[c, 2] * (n - 1)
        meta[c, 8] = cam_meta[c, 1] + cam_meta[c, 3] * (n - 1)
    return meta


@njit(nogil=True, error_model="numpy", fastmath=_FAST)
def _cull(cx, cy, cz, r, n0, n1, n2, max_angle_cos, vt, okv, keyv):
    """Which views may see some of a face (centre c, radius r, normal n): okv[k] = 1 when
    view k is front-facing within the angle limit and the face within its cone and (for
    pinholes) near its normalised-coordinate box, with slack for the face's extent;
    keyv[k] = the face centre's weight cos θ · (g_ref / g)² for ranking. No branches: the
    loop over the views (rows of vt, see fuse_faces) vectorises, 4.4 instead of 20 ns a
    view here (not when inlined into the kernel: hence a function of its own)."""
    for k in range(vt.shape[1]):
        dx = vt[0, k] - cx
        dy = vt[1, k] - cy
        dz = vt[2, k] - cz
        d2 = dx * dx + dy * dy + dz * dz
        dist = math.sqrt(d2)
        slack = min(r / dist, 1.0)
        cosf = (dx * n0 + dy * n1 + dz * n2) / dist
        # off-axis angle th of the face centre within the view's widest pixel's angle a
        # plus asin(slack): cos th >= cos a sqrt(1 - slack²) - sin a slack
        zc = -(vt[9, k] * dx + vt[10, k] * dy + vt[11, k] * dz)
        ok = ((dist > 1e-12) & (cosf > max_angle_cos - slack - 1e-6)
              & (not (zc < dist * (vt[12, k] * math.sqrt(1.0 - slack * slack)
                                   - vt[13, k] * slack) - 1e-6 * dist)))
        # pinholes: the face's normalised coordinates lie within sl of the centre's,
        # |x/z - xc/zc| <= r (1 + |xc/zc|) / (zc - r), when zc > 2 r
        xc = -(vt[3, k] * dx + vt[4, k] * dy + vt[5, k] * dz)
        yc = -(vt[6, k] * dx + vt[7, k] * dy + vt[8, k] * dz)
        a = xc / zc
        b = yc / zc
        sl = r * (1.0 + max(abs(a), abs(b))) / (zc - r) + 1e-9
        out = ((a + sl < vt[15, k]) | (a - sl > vt[17, k]) | (b + sl < vt[16, k])
               | (b - sl > vt[18, k]))
        ok = ok & (not (out & (vt[14, k] > 0.0) & (zc > 2.0 * r)))
        okv[k] = 1 if ok else 0
        keyv[k] = cosf * vt[19, k] / (dist * dist)


CHUNK = 64   # texels of a face processed together, view by view (their samples of one
#              view read the same few cache lines of that view's maps)

#: The texels to fuse, per face f: texels start[f] .. + count[f] of ``xyz`` (K, 3) (visiting
#: order), the face's bounding sphere (centre (F, 3), radius (F,)) and unit normal (F, 3).
FaceTexels = namedtuple("FaceTexels", "start count centre radius normal xyz")
#: The views (rotation (V, 3, 3), centre (V, 3), focal length sqrt(fx fy) (V,), size (V, 2),
#: camera index (V,)) and their maps (``maps``, ``emap`` from ``pix_off``: module docstring).
ViewMaps = namedtuple("ViewMaps", "R C f wh cam pix_off maps emap")
#: The views' cameras as addon.cameras.lens describes them: lens kind, table meta, tables,
#: closed-form coefficients.
Lenses = namedtuple("Lenses", "kind meta table poly")
#: The tests and weights of the projection (addon.texturing.projection.ProjectionParams):
#: cos of the angle limit, border and depth-edge margins and ramps (px), depth tolerance
#: (relative), bilinear sampling, g_ref (m/px), view_base (added to stored view indices),
#: max_views (0 = all), want_median.
FusionTests = namedtuple("FusionTests", "max_angle_cos border_margin border_ramp edge_margin "
                                        "edge_ramp depth_tol_rel bilinear g_ref view_base "
                                        "max_views want_median")
_TEST_TYPES = (float, float, float, float, float, float, bool, float, int, int, bool)
#: What fusion accumulates, per texel (acc, best, best_view, med: module docstring) and per
#: (block, view) (counters).
Accumulators = namedtuple("Accumulators", "acc best best_view med counters")


def fuse_faces(texels: FaceTexels, views: ViewMaps, lenses: Lenses, tests: FusionTests,
               out: Accumulators):
    """Fuse the texels of every face of ``texels`` (texel arrays xyz and the accumulators in
    visiting order: a face's texels are contiguous and consecutive faces' texels follow
    each other, so texels are read and written as streams) over all views given; every
    texel of face f has its unit normal ``texels.normal[f]`` (geometric, per face).

    ``maps`` (P, 2) float32: per pixel the image (°C) and depth (m); ``emap`` (P,) uint16
    the squared depth-edge distance (px²); view k's pixels (row-major) from ``pix_off[k]``.

    ``max_views`` > 0: each texel takes the samples of at most that many views of this
    call, the first that pass every test in the face's ranking (face-centre weight
    cos θ · (g_ref / g)², largest first; equal weights: smaller view index first). The
    views a texel no longer needs count as C_SURPLUS. 0: every view, in view order.
    ``counters`` (n_blocks, n_views, N_COUNTERS) int64 (C_CAND is left for the caller: the
    sum of the others, as every candidate sample is used or rejected once); faces are split
    into n_blocks contiguous blocks, one per parallel task. ``view_base`` is added to view
    indices stored in ``best_view`` (views fused in groups).

    A face's texels go in chunks of CHUNK; within a chunk the views are the outer loop, so
    one view's maps stay in the L1 cache for the chunk, while each texel still sums its
    samples in view order, or in rank order with ``max_views``.

    The blocks run on addon.compute.parallel's threads, a free thread taking the next block."""
    tests = FusionTests(*(kind(value) for kind, value in zip(_TEST_TYPES, tests)))
    n_blocks = out.counters.shape[0]
    parallel.run_ranges(_fuse_blocks, n_blocks, FaceTexels(*texels), ViewMaps(*views),
                        Lenses(*lenses), tests, Accumulators(*out), parts=n_blocks)


@njit(nogil=True, error_model="numpy", fastmath=_FAST)
def _view_rows(views, kind, meta, g_ref):
    """The culling's per-view numbers as rows (contiguous over views: that loop
    vectorises): centre x y z, rotation rows 0-2, cone cos/sin, pinhole flag, box x0 y0 x1
    y1, gf2 = (g_ref f)² (so that (g_ref / g)² = gf2 / dist²); and 1 / f, gf2 per view."""
    n_views = views.R.shape[0]
    vt = np.empty((20, n_views))
    inv_f = np.empty(n_views)
    gf2 = np.empty(n_views)
    for k in range(n_views):
        cam = views.cam[k]
        a = min(meta[cam, 4], math.pi)
        inv_f[k] = 1.0 / views.f[k]
        gf2[k] = (g_ref * views.f[k]) ** 2
        for e in range(3):
            vt[e, k] = views.C[k, e]
            for d in range(3):
                vt[3 + 3 * e + d, k] = views.R[k, e, d]
        vt[12, k] = math.cos(a)
        vt[13, k] = math.sin(a)
        vt[14, k] = 1.0 if kind[cam] == 0 else 0.0
        vt[15, k] = meta[cam, 0]
        vt[16, k] = meta[cam, 1]
        vt[17, k] = meta[cam, 7]
        vt[18, k] = meta[cam, 8]
        vt[19, k] = gf2[k]
    return vt, inv_f, gf2


@njit(nogil=True, error_model="numpy", fastmath=_FAST)
def _fuse_blocks(texels, views, lenses, tests, out, b0, b1):
    """Blocks b0 <= blk < b1 of fuse_faces (the faces of block blk: blk * per ..)."""
    face_start, face_count, face_c, face_r, face_n, xyz = texels
    acc, best, best_view, med, counters = out
    max_angle_cos = tests.max_angle_cos
    max_views = tests.max_views
    want_median = tests.want_median
    view_base = tests.view_base
    n_faces = face_start.shape[0]
    n_views = views.R.shape[0]
    meta = kernel_meta(lenses.meta, lenses.table.shape[1])
    klens = Lenses(lenses.kind, meta, lenses.table, lenses.poly)
    vt, inv_f, gf2 = _view_rows(views, lenses.kind, meta, tests.g_ref)
    derived = (inv_f, gf2, 1.0 / tests.border_ramp, 1.0 / tests.edge_ramp)
    n_blocks = counters.shape[0]
    per = (n_faces + n_blocks - 1) // n_blocks
    for blk in range(b0, b1):
        cand = np.empty(n_views, np.int64)
        key = np.empty(n_views)            # ranking weight of cand[c] for this face
        # the views in the previous face's ranking order (max_views): a neighbour's views
        # rank nearly alike, so the candidates come nearly sorted and _rank_more's
        # insertions are few; the order found is the same whatever the input order
        prev = np.arange(n_views)
        nprev = np.empty(n_views, np.int64)
        stamp = np.full(n_views, -1, np.int64)
        okv = np.empty(n_views, np.int64)
        keyv = np.empty(n_views)
        tk = np.empty(n_views)             # _rank_more's work arrays
        tc = np.empty(n_views, np.int64)
        rk = np.empty(n_views)
        rc = np.empty(n_views, np.int64)
        samples = np.empty((CHUNK, n_views if want_median else 1), np.float64)
        X = np.empty((CHUNK, 3))
        la = np.empty((CHUNK, 4))          # sum w, sum w T, sum w T², n
        lb = np.empty((CHUNK, 5))          # best w, T, cos, distance of this call
        lk = np.empty(CHUNK, np.int64)     # best view of this call, -1 if none
        lns = np.empty(CHUNK, np.int64)
        chunk = (X, la, lb, lk, lns, samples)
        cnt = counters[blk]
        for f in range(blk * per, min((blk + 1) * per, n_faces)):
            # --- views that may see some of this face
            _cull(face_c[f, 0], face_c[f, 1], face_c[f, 2], face_r[f], face_n[f, 0],
                  face_n[f, 1], face_n[f, 2], max_angle_cos, vt, okv, keyv)
            nc = np.int64(0)       # (a literal 0 here compiled _rank_more twice)
            if max_views > 0:
                for i in range(n_views):      # compaction without branches
                    k = prev[i]
                    cand[nc] = k
                    key[nc] = keyv[k]
                    nc += okv[k]
            else:
                for k in range(n_views):
                    cand[nc] = k
                    key[nc] = keyv[k]
                    nc += okv[k]
            nr = np.int64(0)                # cand[:nr] ranked (with max_views)
            t0 = face_start[f]
            t1 = t0 + face_count[f]
            normal = (face_n[f, 0], face_n[f, 1], face_n[f, 2])
            for q0 in range(t0, t1, CHUNK):
                m = min(CHUNK, t1 - q0)
                for j in range(m):
                    i = q0 + j
                    for e in range(3):
                        X[j, e] = xyz[i, e]
                    for e in range(4):
                        la[j, e] = acc[i, e]
                    lb[j, 0] = best[i, 0]
                    lk[j] = -1
                    lns[j] = 0
                # --- the chunk's texels against each view (with max_views: in rank
                # order, a batch at a time, until every texel has its views)
                need = m
                pos = 0
                while pos < nc and need > 0:
                    end = nc
                    if max_views > 0:
                        if pos == nr:
                            nr = _rank_more(cand, key, nr, nc, max_views, tk, tc, rk, rc)
                        end = nr
                    need = _chunk_views(cand, pos, end, m, need, chunk, normal, views,
                                        klens, tests, derived, cnt)
                    pos = end
                for c in range(pos, nc):     # views no texel of the chunk needed
                    cnt[cand[c], C_SURPLUS] += m
                # --- back to the texels
                for j in range(m):
                    i = q0 + j
                    for e in range(4):
                        acc[i, e] = la[j, e]
                    best[i, 0] = lb[j, 0]
                    bk = lk[j]
                    if bk >= 0:
                        bcs = lb[j, 2]
                        bd = lb[j, 3]
                        best[i, 1] = lb[j, 1]
                        best[i, 2] = math.degrees(math.acos(min(max(bcs, -1.0), 1.0)))
                        best[i, 3] = bd * inv_f[bk] / bcs
                        best[i, 4] = bd
                        best_view[i] = view_base + bk
                    ns = lns[j]
                    if want_median and ns > 0:
                        s = samples[j, :ns]
                        _heapsort(s)
                        med[i] = 0.5 * (s[(ns - 1) // 2] + s[ns // 2])
            if nr > 0:      # this face's ranking first, then the others in their order
                prev, nprev = _ranked_first(cand, nr, prev, nprev, stamp, f)


@njit(inline="always", error_model="numpy")
def _ranked_first(cand, nr, prev, nprev, stamp, f):
    """The view order for the next face: this face's ranking cand[:nr], then the other
    views in their order in ``prev``; returns (the new order, the spare array)."""
    for i in range(nr):
        stamp[cand[i]] = f
        nprev[i] = cand[i]
    w = nr
    for i in range(prev.shape[0]):
        k = prev[i]
        if stamp[k] != f:
            nprev[w] = k
            w += 1
    return nprev, prev


@njit(nogil=True, error_model="numpy")
def _heapsort(a):
    """Sorts the finite float64 values of the 1-D array a in place, ascending (the same
    values as np.sort, which compiled for 1.6 s)."""
    n = a.shape[0]
    for i in range(n // 2 - 1, -1, -1):
        _sift(a, i, n)
    for end in range(n - 1, 0, -1):
        t = a[0]
        a[0] = a[end]
        a[end] = t
        _sift(a, 0, end)


@njit(inline="always", error_model="numpy")
def _sift(a, i, n):
    """Moves a[i] down the max-heap a[:n]."""
    while True:
        c = 2 * i + 1
        if c >= n:
            return
        if c + 1 < n and a[c + 1] > a[c]:
            c += 1
        if not a[c] > a[i]:
            return
        t = a[i]
        a[i] = a[c]
        a[c] = t
        i = c


@njit(nogil=True, error_model="numpy", fastmath=_FAST)
def _chunk_views(cand, c0, c1, m, need, chunk, normal, views, lenses, tests, derived, cnt):
    """The m texels of a chunk (``chunk``: positions X, accumulators la, lb, lk, lns and
    samples; face normal ``normal``) against views cand[c0:c1] (see fuse_faces), into the
    chunk's accumulators; ``derived`` = (1 / f, gf2 per view, 1 / border ramp, 1 / edge
    ramp). Returns how many texels still need views (``need`` less those that reached
    max_views)."""
    X, la, lb, lk, lns, samples = chunk
    N0, N1, N2 = normal
    view_R, view_C, _, view_wh, view_cam, pix_off, maps, emap = views
    cam_kind, meta, cam_table, cam_poly = lenses
    inv_f, gf2, inv_br, inv_er = derived
    max_angle_cos, border_margin, edge_margin = (tests.max_angle_cos, tests.border_margin,
                                                 tests.edge_margin)
    depth_tol_rel, bilinear, max_views, want_median = (tests.depth_tol_rel, tests.bilinear,
                                                       tests.max_views, tests.want_median)
    for c in range(c0, c1):
        k = cand[c]
        Cx, Cy, Cz = view_C[k, 0], view_C[k, 1], view_C[k, 2]
        R00, R01, R02 = view_R[k, 0, 0], view_R[k, 0, 1], view_R[k, 0, 2]
        R10, R11, R12 = view_R[k, 1, 0], view_R[k, 1, 1], view_R[k, 1, 2]
        R20, R21, R22 = view_R[k, 2, 0], view_R[k, 2, 1], view_R[k, 2, 2]
        cam = view_cam[k]
        kind = cam_kind[cam]
        closed = cam_poly[cam, 0] > 0.0
        lc = _poly_consts(cam_poly, meta, cam_table.shape[1], cam)
        W = view_wh[k, 0]
        H = view_wh[k, 1]
        Wu = np.uint64(W)
        off = pix_off[k]
        ifk = inv_f[k]
        gk = gf2[k]
        n_ang = n_out = n_bor = n_occ = n_edg = n_msk = n_use = n_sur = 0
        for j in range(m):
            if max_views > 0 and lns[j] >= max_views:
                n_sur += 1
                continue
            dx = Cx - X[j, 0]
            dy = Cy - X[j, 1]
            dz = Cz - X[j, 2]
            d2 = dx * dx + dy * dy + dz * dz
            dist = math.sqrt(d2)
            dn = dx * N0 + dy * N1 + dz * N2
            if not (dn > max_angle_cos * dist and dist > 1e-12):
                n_ang += 1
                continue
            inv_d = 1.0 / dist
            cs = dn * inv_d
            # camera frame: R (X - C) = R X + t
            pcx = -(R00 * dx + R01 * dy + R02 * dz)
            pcy = -(R10 * dx + R11 * dy + R12 * dz)
            pcz = -(R20 * dx + R21 * dy + R22 * dz)
            if closed:
                u, v = _lens_closed(lc, pcx, pcy, pcz)
            else:
                u, v = _lens(kind, meta, cam_table, cam, pcx, pcy, pcz)
            if not (u >= 0.0 and v >= 0.0 and u < W and v < H):
                n_out += 1
                continue
            b = min(min(u, W - u), min(v, H - v))
            if not b >= border_margin:
                n_bor += 1
                continue
            g = dist * ifk
            # bilinear weights once for depth and image (= _bilinear's)
            x = u - 0.5
            y = v - 0.5
            x0 = int(x)
            y0 = int(y)
            inb = x >= 0.0 and y >= 0.0 and x0 + 1 < W and y0 + 1 < H
            p = off + y0 * W + x0
            fx = x - x0
            fy = y - y0
            w00, w01, w10, w11 = _bilinear_weights(fx, fy)
            Dp = _bilinear_at(maps, 1, np.uint64(p), Wu, w00, w01, w10, w11) if inb else math.nan
            if not math.isfinite(Dp):
                Dp = _nearest(maps, 1, off, W, H, u, v)
            # dist <= Dp + depth_tol_rel dist + 2 g / max(cs, 0.05), no division
            # (a miss, Dp = inf, or NaN: not visible)
            if not (math.isfinite(Dp) and
                    (dist - Dp - depth_tol_rel * dist) * max(cs, 0.05) <= 2.0 * g):
                n_occ += 1
                continue
            e = _nearest_edge(emap, off, W, H, u, v)
            if not e >= edge_margin:
                n_edg += 1
                continue
            if bilinear:
                T = _bilinear_at(maps, 0, np.uint64(p), Wu, w00, w01, w10, w11) if inb \
                    else math.nan
            else:
                T = _nearest(maps, 0, off, W, H, u, v)
            if not math.isfinite(T):
                n_msk += 1
                continue
            n_use += 1
            rb = min((b - border_margin) * inv_br, 1.0)
            re = min((e - edge_margin) * inv_er, 1.0)
            w = cs * gk * inv_d * inv_d * max(rb, 1e-3) * max(re, 1e-3)
            la[j, 0] += w
            la[j, 1] += w * T
            la[j, 2] += w * T * T
            la[j, 3] += 1.0
            if want_median:
                samples[j, lns[j]] = T
            lns[j] += 1
            if lns[j] == max_views:
                need -= 1
            if w > lb[j, 0]:
                lb[j, 0] = w
                lk[j] = k
                lb[j, 1] = T
                lb[j, 2] = cs
                lb[j, 3] = dist
        _add_counts(cnt, k, m, (n_use, n_sur, n_ang, n_out, n_bor, n_occ, n_edg, n_msk))
    return need


@njit(inline="always", error_model="numpy")
def _add_counts(cnt, k, m, counts):
    """View k's counts over the m texels of a chunk (used, surplus, angle, outside, border,
    occluded, edge, masked) into cnt: every sample lands in one counter, candidates are
    their sum (later)."""
    n_use, n_sur, n_ang, n_out, n_bor, n_occ, n_edg, n_msk = counts
    cnt[k, C_USED] += n_use
    cnt[k, C_SURPLUS] += n_sur
    if n_use != m:
        cnt[k, C_ANGLE] += n_ang
        cnt[k, C_OUTSIDE] += n_out
        cnt[k, C_BORDER] += n_bor
        cnt[k, C_OCCLUDED] += n_occ
        cnt[k, C_EDGE] += n_edg
        cnt[k, C_MASKED] += n_msk


def finish(acc, best, best_view, med, mode):
    """The Fusion's float32 arrays from the accumulators (see the module docstring), one
    parallel pass (numpy took ~2.5 s for these few lines on 9.5 M texels): T (mode 0
    weighted mean, 1 the best view's T, 2 the median; NaN unseen), n, std (weighted, about
    the mean; 0 for one view, NaN unseen), best view, angle, gsd, distance. The same
    float64 operations, in the same order, as the numpy expressions they replace."""
    out = np.empty((7, acc.shape[0]), np.float32)
    parallel.run_ranges(_finish_range, acc.shape[0], acc, best, best_view, med, int(mode),
                        out, min_items=1 << 16)
    return out


@njit(nogil=True, error_model="numpy")
def _finish_range(acc, best, best_view, med, mode, out, lo, hi):
    for i in range(lo, hi):
        nn = acc[i, 3]
        if nn > 0:
            mean = acc[i, 1] / acc[i, 0]
            var = max(acc[i, 2] / acc[i, 0] - mean * mean, 0.0)
            if mode == 0:
                out[0, i] = mean
            elif mode == 1:
                out[0, i] = best[i, 1]
            else:
                out[0, i] = med[i]
            out[2, i] = 0.0 if nn == 1 else math.sqrt(var)
        else:
            out[0, i] = math.nan
            out[2, i] = math.nan
        out[1, i] = nn
        out[3, i] = best_view[i]
        out[4, i] = best[i, 2]
        out[5, i] = best[i, 3]
        out[6, i] = best[i, 4]


@njit(nogil=True, error_model="numpy")
def pack_depth(maps, emap, start, depth, edge):
    """maps[start + p, 1] = depth[p] (float32) and emap[start + p] = edge[p]² rounded
    (uint16, at most EDGE_CLIP) for the pixels p of one view (row-major, any float dtype
    in). ``edge``: cv2's exact Euclidean distances (px), whose squares are integers."""
    dep = depth.reshape(-1)
    edg = edge.reshape(-1)
    for p in range(dep.shape[0]):
        maps[start + p, 1] = dep[p]
        e = np.float64(edg[p])
        q = e * e
        emap[start + p] = EDGE_CLIP if not q < EDGE_CLIP else np.uint16(round(q))


@njit(nogil=True, error_model="numpy")
def pack_image(maps, start, image):
    """maps[start + p, 0] = image[p] (float32, °C) for the pixels p of one view."""
    img = image.reshape(-1)
    for p in range(img.shape[0]):
        maps[start + p, 0] = img[p]


disk_cache(_fuse_blocks)
disk_cache(_rank_more)
disk_cache(_face_spheres_range)
disk_cache(group_texels)
disk_cache(_finish_range)
disk_cache(interleave_bits)
disk_cache(visit_order)
disk_cache(pack_depth)
disk_cache(pack_image)


def view_arrays(views):
    """What fuse_faces takes of the views (rotations, translations, centres, focal lengths,
    sizes, camera index) and of their cameras (lens kind, table meta, tables, closed-form
    coefficients: addon.cameras.lens), as a dict of contiguous arrays."""
    cams, view_cam = unique_cameras(views)
    tables = [lens_table(c) for c in cams]
    n = max(t[2].shape[0] for t in tables)
    cam_table = np.full((len(cams), n, n, 2), np.nan)
    for ci, (_, _, tab) in enumerate(tables):
        cam_table[ci, :tab.shape[0], :tab.shape[1]] = tab
    return dict(
        view_R=np.ascontiguousarray([v.R for v in views], dtype=np.float64).reshape(-1, 3, 3),
        view_t=np.ascontiguousarray([v.t for v in views], dtype=np.float64).reshape(-1, 3),
        view_C=np.ascontiguousarray([v.center for v in views], dtype=np.float64).reshape(-1, 3),
        view_f=np.array([np.sqrt(v.camera.fx * v.camera.fy) for v in views], np.float64),
        view_wh=np.array([(v.camera.width, v.camera.height) for v in views],
                         np.int64).reshape(-1, 2),
        view_cam=np.array(view_cam, np.int64),
        cam_kind=np.array([t[0] for t in tables], np.int64),
        cam_meta=np.ascontiguousarray([t[1] for t in tables], dtype=np.float64),
        cam_table=cam_table,
        cam_poly=np.ascontiguousarray([poly_params(c) for c in cams], dtype=np.float64))
