"""Depth maps by rasterisation (numba), exact where ray casting is exact. No bpy.

A view's depth map holds, for every pixel centre, the distance from the camera centre along
that pixel's ray (lens model undone: ``CameraModel.rays``) to the first surface, inf where the
ray hits nothing - what addon.projection.depth_map computes with one Embree ray per pixel.

Here the mesh is rasterised instead, for cameras whose model is a pinhole with distortion
(addon.lens_table.PLANE: every COLMAP model but the fisheye ones, FOV, EUCM and panoramas).
Undistorting a pixel gives its ray's normalised coordinates (X/Z, Y/Z); in those
coordinates a triangle's projection is exactly a triangle (perspective maps lines to
lines), after clipping it to the half-space in front of the camera. So every pixel whose
normalised point lies inside a triangle's projection sees that triangle's plane at distance
``t = (n · P0) / (n · r)`` (camera frame, r = the pixel's unit ray), and the smallest such t
is the first hit: the same number as the ray cast, with no interpolation. Both sides of a
triangle count, as for Embree. Pixel points are binned in a grid of cells so that a triangle
visits only the pixels under its bounding box. Views run in parallel, one per thread.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .lens_table import PLANE, kind_of

Z_NEAR = 1e-9   # camera-frame z of the clipping plane (world units)


class PixelBins:
    """The pixel rays of one camera, binned by their normalised coordinates.

    Pixel p = i*W + j (row-major) has the unit camera-frame ray of its centre and that ray's
    normalised coordinates (a, b) = (x/z, y/z); cells of size (hx, hy) from (x0, y0), nx * ny
    of them, row-major; pix (P, 5) = (a, b, ray x, y, z) of the pixels sorted by cell, pixel
    order[q] at row q, cell c's pixels at rows start[c]:start[c+1] (zero rows for pixels
    without a ray, after the last cell). ``grid`` = (x0, y0, hx, hy, nx, ny, 1/hx, 1/hy)."""

    def __init__(self, camera):
        from .projection import pixel_rays

        self.width, self.height = camera.width, camera.height
        rays = pixel_rays(camera)
        ok = np.all(np.isfinite(rays), axis=1) & (rays[:, 2] > 1e-12)
        ab = np.full((len(rays), 2), np.nan)
        ab[ok] = rays[ok, :2] / rays[ok, 2:3]
        lo = np.nanmin(ab[ok], axis=0) if ok.any() else np.zeros(2)
        hi = np.nanmax(ab[ok], axis=0) if ok.any() else np.ones(2)
        nx, ny = max(camera.width, 1), max(camera.height, 1)
        h = np.maximum((hi - lo) / (nx, ny), 1e-12) * (1 + 1e-9)
        cx = np.clip(((ab[:, 0] - lo[0]) / h[0]).astype(np.int64), 0, nx - 1)
        cy = np.clip(((ab[:, 1] - lo[1]) / h[1]).astype(np.int64), 0, ny - 1)
        cell = np.where(ok, cy * nx + cx, nx * ny)        # no-ray pixels: a cell past the end
        order = np.argsort(cell, kind="stable")
        start = np.searchsorted(cell[order], np.arange(nx * ny + 1))
        rays = np.where(ok[:, None], rays, 0.0)
        ab = np.where(ok[:, None], ab, 0.0)
        # per pixel in cell order: a, b, ray x, y, z (a row of cells is one run of rows)
        self.pix = np.ascontiguousarray(np.concatenate([ab, rays], axis=1)[order])
        self.order = order.astype(np.int64)
        self.start = start.astype(np.int64)
        self.grid = np.array([lo[0], lo[1], h[0], h[1], nx, ny, 1.0 / h[0], 1.0 / h[1]],
                             np.float64)


_BINS: dict = {}


def pixel_bins(camera) -> PixelBins:
    key = hash(camera)
    hit = _BINS.get(key)
    if hit is not None and hit[0] == camera:
        return hit[1]
    if len(_BINS) > 16:
        _BINS.clear()
    bins = PixelBins(camera)
    _BINS[key] = (camera, bins)
    return bins


def can_rasterise(camera) -> bool:
    return kind_of(camera) == PLANE


@njit(inline="always", error_model="numpy")
def _plane(P, a, bb, c):
    """Plane n · X = dc of camera-frame triangle P[a], P[bb], P[c] (n = (b - a) x (c - a))."""
    ux = P[bb, 0] - P[a, 0]
    uy = P[bb, 1] - P[a, 1]
    uz = P[bb, 2] - P[a, 2]
    wx = P[c, 0] - P[a, 0]
    wy = P[c, 1] - P[a, 1]
    wz = P[c, 2] - P[a, 2]
    nx_ = uy * wz - uz * wy
    ny_ = uz * wx - ux * wz
    nz_ = ux * wy - uy * wx
    return nx_, ny_, nz_, nx_ * P[a, 0] + ny_ * P[a, 1] + nz_ * P[a, 2]


@njit(inline="always", error_model="numpy")
def _raster_tri(ax, ay, bx, by, cx, cy, nx_, ny_, nz_, dc, grid, start, pix, Dl, P, ia, ib,
                ic, lazy):
    """Rasterise one projected triangle (a, b, c in normalised coordinates) whose plane in
    the camera frame is n · P = dc into the cell-ordered depth buffer Dl. With ``lazy`` the
    plane is not given but computed, at the first pixel inside, from camera-frame vertices
    P[ia], P[ib], P[ic] (most small triangles cover no pixel centre). Indices are unsigned
    where they can be (numba adds negative-index wrap-around code to signed ones)."""
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if area == 0.0:
        return
    s = 1.0 if area > 0 else -1.0
    x0, y0, ihx, ihy = grid[0], grid[1], grid[6], grid[7]
    gnx, gny = int(grid[4]), int(grid[5])
    # cells by multiplying with the inverse cell size, widened by 1e-7 cell: never fewer
    # than the pixels' own binning (a division) gives; an extra cell only costs tests
    i0 = int(math.floor((min(ax, bx, cx) - x0) * ihx - 1e-7))
    i1 = int(math.floor((max(ax, bx, cx) - x0) * ihx + 1e-7))
    j0 = int(math.floor((min(ay, by, cy) - y0) * ihy - 1e-7))
    j1 = int(math.floor((max(ay, by, cy) - y0) * ihy + 1e-7))
    if i1 < 0 or j1 < 0 or i0 >= gnx or j0 >= gny:
        return
    i0 = max(i0, 0)
    j0 = max(j0, 0)
    i1 = min(i1, gnx - 1)
    j1 = min(j1, gny - 1)
    for j in range(j0, j1 + 1):
        # the pixels of cells i0..i1 of cell row j are one run
        for qs in range(start[np.uint64(j * gnx + i0)], start[np.uint64(j * gnx + i1 + 1)]):
            q = np.uint64(qs)
            px = pix[q, 0]
            py = pix[q, 1]
            # inclusive edge tests (both triangles of a shared edge claim it: no cracks)
            e0 = s * ((bx - ax) * (py - ay) - (by - ay) * (px - ax))
            e1 = s * ((cx - bx) * (py - by) - (cy - by) * (px - bx))
            e2 = s * ((ax - cx) * (py - cy) - (ay - cy) * (px - cx))
            if e0 < 0.0 or e1 < 0.0 or e2 < 0.0:
                continue
            if lazy:
                nx_, ny_, nz_, dc = _plane(P, ia, ib, ic)
                lazy = False
            den = nx_ * pix[q, 2] + ny_ * pix[q, 3] + nz_ * pix[q, 4]
            if den == 0.0:
                continue
            t = dc / den
            if t > 0.0 and t < Dl[q]:
                Dl[q] = t


@njit(parallel=True, error_model="numpy")
def depth_maps(V, F, view_R, view_C, view_bins, pix_off, grids, starts, orders, pixs,
               bin_start, D, n_blocks):
    """Depth maps of several views into D (float64, inf-initialised, view k at pix_off[k]).

    ``view_bins[k]`` selects the view's camera bins; the bins of camera b are
    grids[b], starts[bin_start[b, 0]:...], orders/pixs[bin_start[b, 1]:...]. Views go in
    ``n_blocks`` parallel blocks (one per thread)."""
    nv = view_R.shape[0]
    nvert = V.shape[0]
    # a block of views per thread, whose work arrays are allocated once (first touches of
    # fresh memory are slow), not per view
    nblk = max(1, min(nv, n_blocks))
    per = (nv + nblk - 1) // nblk
    for blk in prange(nblk):
        P = np.empty((nvert, 3))
        A = np.empty((nvert, 2))          # normalised coordinates (z > Z_NEAR only)
        Dl = np.empty(np.int64(bin_start[:, 2].max()) if bin_start.shape[0] else 0)
        for k in range(blk * per, min(nv, (blk + 1) * per)):
            _depth_map(V, F, view_R[k], view_C[k], view_bins[k], pix_off[k], grids, starts,
                       orders, pixs, bin_start, D, P, A, Dl)


@njit(error_model="numpy")
def _depth_map(V, F, R, C, b, off, grids, starts, orders, pixs, bin_start, D, P, A, Dl_all):
    """One view's depth map into D[off:] (see depth_maps); P, A, Dl_all: work arrays."""
    nvert = V.shape[0]
    grid = grids[b]
    ncell = int(grid[4]) * int(grid[5]) + 1
    start = starts[bin_start[b, 0]:bin_start[b, 0] + ncell]
    npx = bin_start[b, 2]
    order = orders[bin_start[b, 1]:bin_start[b, 1] + npx]
    pix = pixs[bin_start[b, 1]:bin_start[b, 1] + npx]
    Dl = Dl_all[:npx]
    Dl[:] = np.inf
    gx0, gy0 = grid[0], grid[1]
    gx1 = gx0 + grid[2] * grid[4]
    gy1 = gy0 + grid[3] * grid[5]
    for v in range(nvert):
        dx = V[v, 0] - C[0]
        dy = V[v, 1] - C[1]
        dz = V[v, 2] - C[2]
        P[v, 0] = R[0, 0] * dx + R[0, 1] * dy + R[0, 2] * dz
        P[v, 1] = R[1, 0] * dx + R[1, 1] * dy + R[1, 2] * dz
        z = R[2, 0] * dx + R[2, 1] * dy + R[2, 2] * dz
        P[v, 2] = z
        if z > Z_NEAR:
            A[v, 0] = P[v, 0] / z
            A[v, 1] = P[v, 1] / z
    poly = np.empty((4, 3))
    for f in range(F.shape[0]):
        a = np.uint64(F[f, 0])
        bb = np.uint64(F[f, 1])
        c = np.uint64(F[f, 2])
        za, zb, zc = P[a, 2], P[bb, 2], P[c, 2]
        front = za > Z_NEAR and zb > Z_NEAR and zc > Z_NEAR
        if front:
            # outside the pixels' box: nothing to do (the common case, cheaply)
            if (max(A[a, 0], A[bb, 0], A[c, 0]) < gx0 or min(A[a, 0], A[bb, 0], A[c, 0]) > gx1
                    or max(A[a, 1], A[bb, 1], A[c, 1]) < gy0
                    or min(A[a, 1], A[bb, 1], A[c, 1]) > gy1):
                continue
        elif za <= Z_NEAR and zb <= Z_NEAR and zc <= Z_NEAR:
            continue
        if front:    # the plane is computed only if a pixel centre is inside
            _raster_tri(A[a, 0], A[a, 1], A[bb, 0], A[bb, 1], A[c, 0], A[c, 1],
                        0.0, 0.0, 0.0, 0.0, grid, start, pix, Dl, P, a, bb, c, True)
            continue
        nx_, ny_, nz_, dc = _plane(P, a, bb, c)     # of the triangle, camera frame
        # clip against z = Z_NEAR (Sutherland-Hodgman), then fan
        m = 0
        idx = (a, bb, c)
        for e in range(3):
            p0 = idx[e]
            p1 = idx[(e + 1) % 3]
            z0 = P[p0, 2]
            z1 = P[p1, 2]
            if z0 > Z_NEAR:
                poly[m, 0] = P[p0, 0]
                poly[m, 1] = P[p0, 1]
                poly[m, 2] = z0
                m += 1
            if (z0 > Z_NEAR) != (z1 > Z_NEAR):
                tt = (Z_NEAR - z0) / (z1 - z0)
                poly[m, 0] = P[p0, 0] + tt * (P[p1, 0] - P[p0, 0])
                poly[m, 1] = P[p0, 1] + tt * (P[p1, 1] - P[p0, 1])
                poly[m, 2] = Z_NEAR
                m += 1
        for q in range(1, m - 1):
            _raster_tri(poly[0, 0] / poly[0, 2], poly[0, 1] / poly[0, 2],
                        poly[q, 0] / poly[q, 2], poly[q, 1] / poly[q, 2],
                        poly[q + 1, 0] / poly[q + 1, 2], poly[q + 1, 1] / poly[q + 1, 2],
                        nx_, ny_, nz_, dc, grid, start, pix, Dl, P, a, bb, c, False)
    for q in range(npx):
        D[off + order[q]] = Dl[q]


@njit(nogil=True, error_model="numpy")
def edge_source(D, rel):
    """uint8 (H, W) image for cv2.distanceTransform: 0 at depth-edge pixels, 255 elsewhere.

    The same pixels as addon.projection.depth_edges: misses (inf/NaN), and both pixels of
    every 4-neighbour pair with a hit next to a miss or a relative jump > rel
    (|a - b| > rel min(a, b))."""
    H, W = D.shape
    out = np.full((H, W), 255, np.uint8)
    for i in range(H):
        for j in range(W):
            a = D[i, j]
            ma = not math.isfinite(a)
            if ma:
                out[i, j] = 0
            if j + 1 < W:
                b = D[i, j + 1]
                mb = not math.isfinite(b)
                if ma != mb or (not ma and not mb and abs(a - b) > rel * min(a, b)):
                    out[i, j] = 0
                    out[i, j + 1] = 0
            if i + 1 < H:
                b = D[i + 1, j]
                mb = not math.isfinite(b)
                if ma != mb or (not ma and not mb and abs(a - b) > rel * min(a, b)):
                    out[i, j] = 0
                    out[i + 1, j] = 0
    return out


def edge_distances(Ds, rel: float) -> list[np.ndarray]:
    """addon.projection.edge_distance(depth_edges(D, rel)) of each depth map, the maps in
    parallel threads (numba and OpenCV release the GIL)."""
    import cv2
    from concurrent.futures import ThreadPoolExecutor
    from numba import get_num_threads

    def one(D):
        src = edge_source(np.ascontiguousarray(D, dtype=np.float64), float(rel))
        if src.all():
            return np.full(src.shape, 1e6, np.float32)
        return cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)

    if len(Ds) <= 1:
        return [one(D) for D in Ds]
    with ThreadPoolExecutor(max(1, min(get_num_threads(), len(Ds)))) as ex:
        return list(ex.map(one, Ds))


_PACKED: dict = {}


def _packed_bins(cams):
    """The bins of several cameras concatenated for the kernel (cached: batches of views
    of one survey share them): (bin_start, grids, starts, orders, pixs)."""
    key = tuple(hash(c) for c in cams)
    hit = _PACKED.get(key)
    if hit is not None and hit[0] == cams:
        return hit[1]
    bins = [pixel_bins(c) for c in cams]
    bin_start = np.zeros((len(bins), 3), np.int64)
    s0 = s1 = 0
    for i, b in enumerate(bins):
        bin_start[i] = (s0, s1, len(b.order))
        s0 += len(b.start)
        s1 += len(b.order)
    packed = (bin_start, np.stack([b.grid for b in bins]),
              np.concatenate([b.start for b in bins]), np.concatenate([b.order for b in bins]),
              np.concatenate([b.pix for b in bins]))
    if len(_PACKED) > 4:
        _PACKED.clear()
    _PACKED[key] = (list(cams), packed)
    return packed


def rasterised_depth_maps(views, V, F) -> list[np.ndarray]:
    """(H, W) float64 depth maps of views (all rasterisable), computed in parallel."""
    from numba import get_num_threads

    from .network import unique_cameras

    cams, view_bins = unique_cameras(views)
    packed = _packed_bins(cams)
    bin_start = packed[0]
    sizes = [v.camera.width * v.camera.height for v in views]
    off = np.zeros(len(views), np.int64)
    off[1:] = np.cumsum(sizes)[:-1]
    D = np.full(int(sum(sizes)), np.inf)
    depth_maps(np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, np.int64),
               np.ascontiguousarray([v.R for v in views], dtype=np.float64).reshape(-1, 3, 3),
               np.ascontiguousarray([v.center for v in views], dtype=np.float64).reshape(-1, 3),
               np.array(view_bins, np.int64), off, *packed[1:], bin_start, D,
               get_num_threads())
    return [D[o:o + n].reshape(v.camera.height, v.camera.width)
            for o, n, v in zip(off, sizes, views)]


def _cached():
    from .fusion_kernel import _cache_per_module

    for fn in (depth_maps, _depth_map, edge_source):
        _cache_per_module(fn)


_cached()
