"""Depth maps by rasterisation (numba), exact where ray casting is exact. No bpy.

A view's depth map holds, for every pixel centre, the distance from the camera centre along
that pixel's ray (lens model undone: ``CameraModel.rays``) to the first surface, inf where the
ray hits nothing - what addon.texturing.projection.depth_map computes with one Embree ray per pixel.

Here the mesh is rasterised instead, for cameras whose model is a pinhole with distortion
(addon.cameras.lens.PLANE: every COLMAP model but the fisheye ones, FOV, EUCM and panoramas).
Undistorting a pixel gives its ray's normalised coordinates (X/Z, Y/Z); in those
coordinates a triangle's projection is exactly a triangle (perspective maps lines to
lines), after clipping it to the half-space in front of the camera. So every pixel whose
normalised point lies inside a triangle's projection sees that triangle's plane at distance
``t = (n · P0) / (n · r)`` (camera frame, r = the pixel's unit ray), and the smallest such t
is the first hit: the same number as the ray cast, with no interpolation. Both sides of a
triangle count, as for Embree. Pixel points are binned in a grid of cells so that a triangle
visits only the pixels under its bounding box. Views run in parallel, one per thread.

Faces go in clusters of 64 along a Z-curve (face_clusters, vertices renumbered in order of
use so that their reads are nearly a stream). A cluster whose bounding sphere is nearer to
no pixel it may cover than what those pixels already hold is skipped (occlusion culling on
tiles of 8 x 8 cells): the map stays exactly the same, and a building's far side costs
almost nothing. Clusters facing the camera go first.

``view_maps_claimed`` does a view's whole map work (depth map, depth edges, their exact
squared Euclidean distances, packing) in compiled code without the GIL, views claimed from a
counter shared by threads (an atomic fetch-add), so that background threads never wait for
the interpreter while the job's thread runs GIL-holding libraries (xatlas, Embree's build).
"""

from __future__ import annotations

import math
from collections import namedtuple
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from ..cameras.lens import PLANE, kind_of, pixel_rays
from ..cameras.network import unique_cameras
from ..compute import parallel
from ..compute.cache import disk_cache
from ..geometry import box, face_centroids
from .fusion import interleave_bits

EDGE_CLIP = 65535   # = addon.texturing.fusion.EDGE_CLIP (squared edge distances, uint16)
_FAR = np.int64(1) << 40    # "no edge in reach" in the squared distance transform

Z_NEAR = 1e-9   # camera-frame z of the clipping plane (world units)


class PixelBins:
    """The pixel rays of one camera, binned by their normalised coordinates.

    Pixel p = i*W + j (row-major; with ``pixels``, the p-th of those pixel indices only, as
    sample_depths uses them, the cells still W x H: occlusion tiles stay small) has the unit
    camera-frame ray of its centre and that ray's
    normalised coordinates (a, b) = (x/z, y/z); cells of size (hx, hy) from (x0, y0), nx * ny
    of them, row-major; pix (P, 5) = (a, b, ray x, y, z) of the pixels sorted by cell, pixel
    order[q] at row q, cell c's pixels at rows start[c]:start[c+1] (zero rows for pixels
    without a ray, after the last cell). ``grid`` = (x0, y0, hx, hy, nx, ny, 1/hx, 1/hy,
    1 if only some pixels else 0)."""

    def __init__(self, camera, pixels=None):
        self.width, self.height = camera.width, camera.height
        rays = pixel_rays(camera)
        if pixels is not None:      # only these (row-major indices); p then counts them
            rays = rays[np.asarray(pixels, dtype=np.int64)]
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
        self.grid = np.array([lo[0], lo[1], h[0], h[1], nx, ny, 1.0 / h[0], 1.0 / h[1],
                              0.0 if pixels is None else 1.0], np.float64)


_BINS: dict = {}


def pixel_bins(camera, pixels=None) -> PixelBins:
    """PixelBins of the camera (all pixels, or the row-major indices ``pixels``), cached."""
    sub = None if pixels is None else tuple(int(p) for p in np.asarray(pixels).ravel())
    key = (hash(camera), sub)
    hit = _BINS.get(key)
    if hit is not None and hit[0] == camera:
        return hit[1]
    if len(_BINS) > 16:
        _BINS.clear()
    bins = PixelBins(camera, sub)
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
def _tri_cells(ax, ay, bx, by, cx, cy, grid):
    """The cells (i0, i1, j0, j1, inclusive, not clipped to the grid) under the bounding box
    of projected triangle a, b, c: by multiplying with the inverse cell size, widened by
    1e-7 cell, never fewer than the pixels' own binning (a division) gives; an extra cell
    only costs tests."""
    x0, y0, ihx, ihy = grid[0], grid[1], grid[6], grid[7]
    i0 = int(math.floor((min(ax, bx, cx) - x0) * ihx - 1e-7))
    i1 = int(math.floor((max(ax, bx, cx) - x0) * ihx + 1e-7))
    j0 = int(math.floor((min(ay, by, cy) - y0) * ihy - 1e-7))
    j1 = int(math.floor((max(ay, by, cy) - y0) * ihy + 1e-7))
    return i0, i1, j0, j1


@njit(inline="always", error_model="numpy")
def _inside(ax, ay, bx, by, cx, cy, s, px, py):
    """Whether point (px, py) is inside triangle a, b, c of orientation s (+-1): inclusive
    edge tests (both triangles of a shared edge claim it: no cracks). One branch, not
    three: LLVM splits a branch on ``(e0 < 0) | (e1 < 0) | (e2 < 0)`` into three, each
    unpredictable (most tested pixels lie just outside a small triangle), which cost ~13 %
    of the depth maps. The sum of the negative parts is < 0 exactly when one is negative
    (no cancellation; a NaN counts as not negative, as in the comparisons)."""
    e0 = s * ((bx - ax) * (py - ay) - (by - ay) * (px - ax))
    e1 = s * ((cx - bx) * (py - by) - (cy - by) * (px - bx))
    e2 = s * ((ax - cx) * (py - cy) - (ay - cy) * (px - cx))
    neg = (e0 if e0 < 0.0 else 0.0) + (e1 if e1 < 0.0 else 0.0) + (e2 if e2 < 0.0 else 0.0)
    return not neg < 0.0


@njit(inline="always", error_model="numpy")
def _raster_tri(tri, plane, grid, start, pix, Dl, P, corners, lazy):
    """Rasterise one projected triangle (``tri`` = ax, ay, bx, by, cx, cy in normalised
    coordinates) whose plane in the camera frame is n · P = dc (``plane`` = nx, ny, nz, dc)
    into the cell-ordered depth buffer Dl. With ``lazy`` the plane is not given but
    computed, at the first pixel inside, from camera-frame vertices P[ia], P[ib], P[ic]
    (``corners``; most small triangles cover no pixel centre). Indices are unsigned where
    they can be (numba adds negative-index wrap-around code to signed ones)."""
    ax, ay, bx, by, cx, cy = tri
    nx_, ny_, nz_, dc = plane
    ia, ib, ic = corners
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if area == 0.0:
        return
    s = 1.0 if area > 0 else -1.0
    gnx, gny = int(grid[4]), int(grid[5])
    i0, i1, j0, j1 = _tri_cells(ax, ay, bx, by, cx, cy, grid)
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
            if not _inside(ax, ay, bx, by, cx, cy, s, pix[q, 0], pix[q, 1]):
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


@njit(inline="always", error_model="numpy")
def _raster_few(tri, plane, grid, cand, nc, pix, Dl, P, corners, lazy):
    """_raster_tri over the pixels listed in cand[:nc] (rows: pixel q, its cell column and
    row) instead of the cell runs: the same pixels are tested (those whose cell is under the
    triangle's box) with the same arithmetic, so Dl gets the same values. For a few
    scattered pixels (sample_depths), where each cell run would be a cache miss."""
    ax, ay, bx, by, cx, cy = tri
    nx_, ny_, nz_, dc = plane
    ia, ib, ic = corners
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if area == 0.0:
        return
    s = 1.0 if area > 0 else -1.0
    i0, i1, j0, j1 = _tri_cells(ax, ay, bx, by, cx, cy, grid)
    for n in range(nc):
        if cand[n, 1] < i0 or cand[n, 1] > i1 or cand[n, 2] < j0 or cand[n, 2] > j1:
            continue
        q = np.uint64(cand[n, 0])
        if not _inside(ax, ay, bx, by, cx, cy, s, pix[q, 0], pix[q, 1]):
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


#: The mesh as the depth-map kernels take it (face_clusters): vertices in order of first use
#: (N, 3) float64, faces by cluster (F, 3) int64, cluster starts (G + 1,), bounding-sphere
#: centres (G, 3) and radii (G,), normal sums (G, 3), vertex ranges (cluster_vertices).
Clusters = namedtuple("Clusters", "V F start centre radius normal vert")
#: The cameras' pixel bins concatenated (_packed_bins): per camera b, bin_start[b] = (start
#: of its cells in ``starts``, of its pixels in ``orders``/``pixs``, pixel count); grids[b].
CameraBins = namedtuple("CameraBins", "bin_start grids starts orders pixs")
#: The views: rotations (n, 3, 3), centres (n, 3), camera-bin index (n,), and where each
#: view's pixels start in the output (n,).
ViewPoses = namedtuple("ViewPoses", "R C bins off")


def depth_maps(mesh: Clusters, views: ViewPoses, bins: CameraBins, D, n_blocks, hidden):
    """Depth maps of several views into D (float64, inf-initialised, view k at views.off[k]).

    ``mesh.F`` lists the faces by cluster (see face_clusters): cluster g is
    F[start[g]:start[g + 1]], within the sphere (centre[g], radius[g]), mean normal
    normal[g] (only the order of work depends on it), its vertex ranges in ``vert``
    (cluster_vertices). ``views.bins[k]`` selects the view's camera bins; the bins of camera
    b are grids[b], starts[bin_start[b, 0]:...], orders/pixs[bin_start[b, 1]:...]. Views go
    in ``n_blocks`` blocks of consecutive views on addon.compute.parallel's threads. ``hidden[k]``
    receives the number of clusters view k skipped as hidden."""
    parallel.run_ranges(_depth_range, views.R.shape[0], Clusters(*mesh), ViewPoses(*views),
                        CameraBins(*bins), D, hidden, parts=max(1, int(n_blocks)))


@njit(nogil=True, error_model="numpy")
def depth_maps_serial(mesh, views, bins, D, n_blocks, hidden):
    """depth_maps on the calling thread only (``n_blocks`` is ignored), without the GIL:
    for a background thread beside the parallel kernels. The same maps bit for bit."""
    _depth_range(mesh, views, bins, D, hidden, 0, views.R.shape[0])


@njit(inline="always", error_model="numpy")
def _raster_work(V, cl_r, bin_start):
    """_depth_map's work arrays, allocated once for many views (first touches of fresh
    memory are slow): camera-frame vertices P, their normalised coordinates A (z > Z_NEAR
    only), the cell-ordered depth buffer Dl (the largest camera's pixels), each cluster's
    nearest possible hit ckey and tile box cbox."""
    nvert = V.shape[0]
    ncl = cl_r.shape[0]
    return (np.empty((nvert, 3)), np.empty((nvert, 2)),
            np.empty(np.int64(bin_start[:, 2].max()) if bin_start.shape[0] else 0),
            np.empty(ncl), np.empty((ncl, 4), np.int64))


@njit(nogil=True, error_model="numpy")
def _depth_range(mesh, views, bins, D, hidden, k0, k1):
    """Views k0 <= k < k1 of depth_maps, one after the other; their work arrays are
    allocated once (first touches of fresh memory are slow), not per view."""
    work = _raster_work(mesh.V, mesh.radius, bins.bin_start)
    for k in range(k0, k1):
        hidden[k] = _depth_map(mesh, views.R[k], views.C[k], views.bins[k], views.off[k], bins,
                               D, work)


TILE = 8        # cells per side of the occlusion tiles


@njit(inline="always", error_model="numpy")
def _tile_max(Dl, start, gnx, gny, ti, tj):
    """Largest depth of the pixels of tile (ti, tj) (TILE x TILE cells)."""
    mx = -np.inf
    for j in range(tj * TILE, min((tj + 1) * TILE, gny)):
        i0 = ti * TILE
        i1 = min((ti + 1) * TILE, gnx)
        for q in range(start[np.uint64(j * gnx + i0)], start[np.uint64(j * gnx + i1)]):
            d = Dl[np.uint64(q)]
            if not d <= mx:          # NaN-safe: inf and NaN win
                mx = d
    return mx


@njit(inline="always", error_model="numpy")
def _to_camera(V, R, C, P, A, v):
    """Vertex v in the camera frame into P[v], its normalised coordinates into A[v] (when
    in front of the clipping plane)."""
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


@njit(nogil=True, error_model="numpy")
def _project_cluster(V, R, C, P, A, g, vstart, dstart, dep, vdone):
    """The vertices of cluster g into the camera frame (_to_camera), unless done in this
    view: its own range (the vertices it uses first, see face_clusters) and those of the
    clusters whose ranges hold its others."""
    for i in range(dstart[g] - 1, dstart[g + 1]):
        c = g if i < dstart[g] else dep[i]
        if not vdone[c]:
            vdone[c] = True
            for v in range(vstart[c], vstart[c + 1]):
                _to_camera(V, R, C, P, A, v)


@njit(nogil=True, error_model="numpy")
def cluster_vertices(Fs, cl_start, n_vert):
    """Per cluster of face_clusters (faces Fs, vertices numbered in order of first use),
    one int64 array [vstart (G + 1), dstart (G + 1), dep]: cluster g uses first the
    vertices vstart[g]:vstart[g + 1]; its others lie in the ranges of the (earlier)
    clusters dep[dstart[g]:dstart[g + 1]], each listed once."""
    G = cl_start.shape[0] - 1
    vstart = np.zeros(G + 1, np.int64)
    for g in range(G):
        top = vstart[g]
        for f in range(cl_start[g], cl_start[g + 1]):
            for e in range(3):
                top = max(top, Fs[f, e] + 1)
        vstart[g + 1] = top
    owner = np.empty(n_vert, np.int64)
    for g in range(G):
        for v in range(vstart[g], vstart[g + 1]):
            owner[v] = g
    stamp = np.full(G, -1, np.int64)
    dstart = np.zeros(G + 1, np.int64)
    dep = np.empty(3 * Fs.shape[0], np.int64)
    n = 0
    for g in range(G):
        for f in range(cl_start[g], cl_start[g + 1]):
            for e in range(3):
                v = Fs[f, e]
                if v < vstart[g]:
                    c = owner[v]
                    if stamp[c] != g:
                        stamp[c] = g
                        dep[n] = c
                        n += 1
        dstart[g + 1] = n
    out = np.empty(2 * G + 2 + n, np.int64)
    out[:G + 1] = vstart
    out[G + 1:2 * G + 2] = dstart
    out[2 * G + 2:] = dep[:n]
    return out


@njit(inline="always", error_model="numpy")
def _faces_box(F, P, A, cl_start, g, grid):
    """(ok, i0, i1, j0, j1, zmin): the cells under the box of cluster g's projected vertices
    (widened as _tri_cells', not clipped) and their smallest z; ok False (and the rest
    meaningless) when a vertex is not in front of the clipping plane."""
    amin = bmin = zmin = np.inf
    amax = bmax = -np.inf
    for f in range(cl_start[g], cl_start[g + 1]):
        for e in range(3):
            v = np.uint64(F[f, e])
            z = P[v, 2]
            if not z > Z_NEAR:
                return False, 0, 0, 0, 0, 0.0
            zmin = min(zmin, z)
            amin = min(amin, A[v, 0])
            amax = max(amax, A[v, 0])
            bmin = min(bmin, A[v, 1])
            bmax = max(bmax, A[v, 1])
    return (True, int(math.floor((amin - grid[0]) * grid[6] - 1e-7)),
            int(math.floor((amax - grid[0]) * grid[6] + 1e-7)),
            int(math.floor((bmin - grid[1]) * grid[7] - 1e-7)),
            int(math.floor((bmax - grid[1]) * grid[7] + 1e-7)), zmin)


@njit(nogil=True, error_model="numpy")
def _in_faces_box(F, P, A, cl_start, g, grid, cand, nc):
    """sample_depths' candidate pixels cand[:nc] (pixel, cell i, j) kept in place when their
    cell lies under the box of cluster g's projected vertices (all of them when a vertex is
    not in front); returns how many are kept. A face's cells lie in that box, so the others
    are never tested by any of its faces."""
    ok, i0, i1, j0, j1, _ = _faces_box(F, P, A, cl_start, g, grid)
    if not ok:
        return nc
    m = 0
    for n in range(nc):
        if i0 <= cand[n, 1] <= i1 and j0 <= cand[n, 2] <= j1:
            for e in range(3):
                cand[m, e] = cand[n, e]
            m += 1
    return m


@njit(nogil=True, error_model="numpy")
def _hidden_by_faces(faces, g, grid, key, tiles, cbox):
    """The occlusion test of cluster g again with its faces' own box (their projected
    vertices, when all are in front: a sphere's box is several times larger, and near a
    silhouette it reaches tiles of sky that nothing hides) and their nearest possible hit
    (the smallest vertex z: a hit's distance along its unit ray is at least its z). True
    when every tile under that box already holds depths at most that near, so that no face
    of the cluster can lower one. Otherwise cbox[g] becomes that box's tiles (fewer tiles
    to mark for recomputation after drawing). ``faces`` = (F, P, A, cl_start) as _draw's;
    ``tiles`` = (tmax, dirty, Dl, start, gnx, gny, ntx) as _depth_map's."""
    F, P, A, cl_start = faces
    tmax, dirty, Dl, start, gnx, gny, ntx = tiles
    ok, i0, i1, j0, j1, zmin = _faces_box(F, P, A, cl_start, g, grid)
    if not ok:
        return False
    if i1 < 0 or j1 < 0 or i0 >= gnx or j0 >= gny:
        return True                       # every face projects outside the pixels
    t0, t1 = max(i0, 0) // TILE, min(i1, gnx - 1) // TILE
    s0, s1 = max(j0, 0) // TILE, min(j1, gny - 1) // TILE
    key = max(key, zmin * (1.0 - 1e-9))
    hidden = True
    for tj in range(s0, s1 + 1):
        for ti in range(t0, t1 + 1):
            t = tj * ntx + ti
            if dirty[t]:
                tmax[t] = _tile_max(Dl, start, gnx, gny, ti, tj)
                dirty[t] = False
            if not tmax[t] <= key:
                hidden = False
                break
        if not hidden:
            break
    if not hidden:
        cbox[g, 0] = t0
        cbox[g, 1] = t1
        cbox[g, 2] = s0
        cbox[g, 3] = s1
    return hidden


@njit(inline="always", error_model="numpy")
def _clip_near(P, a, bb, c, poly):
    """Camera-frame triangle P[a], P[bb], P[c] clipped against z = Z_NEAR (Sutherland-
    Hodgman) into poly (4, 3); returns the polygon's vertex count (0, 3 or 4)."""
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
    return m


@njit(inline="always", error_model="numpy")
def _face_in_view(F, P, A, f, gx0, gx1, gy0, gy1):
    """(a, b, c, front, skip) of face f: its vertices (unsigned), whether all three are in
    front of the clipping plane, and whether it cannot touch a pixel (in front but outside
    the pixels' box, the common case, tested cheaply; or wholly behind the plane)."""
    a = np.uint64(F[f, 0])
    bb = np.uint64(F[f, 1])
    c = np.uint64(F[f, 2])
    za, zb, zc = P[a, 2], P[bb, 2], P[c, 2]
    front = za > Z_NEAR and zb > Z_NEAR and zc > Z_NEAR
    if front:
        skip = (max(A[a, 0], A[bb, 0], A[c, 0]) < gx0
                or min(A[a, 0], A[bb, 0], A[c, 0]) > gx1
                or max(A[a, 1], A[bb, 1], A[c, 1]) < gy0
                or min(A[a, 1], A[bb, 1], A[c, 1]) > gy1)
    else:
        skip = za <= Z_NEAR and zb <= Z_NEAR and zc <= Z_NEAR
    return a, bb, c, front, skip


@njit(inline="always", error_model="numpy")
def _fan_triangle(P, A, a, bb, c, front, poly, q):
    """Triangle q of what face (a, b, c) draws, in normalised coordinates: the face itself
    (q = 1) when it is in front of the clipping plane, else triangle q of the fan of its
    clipped polygon (poly, from _clip_near)."""
    if front:
        return A[a, 0], A[a, 1], A[bb, 0], A[bb, 1], A[c, 0], A[c, 1]
    return (poly[0, 0] / poly[0, 2], poly[0, 1] / poly[0, 2],
            poly[q, 0] / poly[q, 2], poly[q, 1] / poly[q, 2],
            poly[q + 1, 0] / poly[q + 1, 2], poly[q + 1, 1] / poly[q + 1, 2])


@njit(nogil=True, error_model="numpy")
def _draw(F, P, A, f0, f1, grid, start, pix, Dl, poly):
    """Faces f0 <= f < f1 (one cluster, vertices in P/A: _project_cluster) into the
    cell-ordered depth buffer Dl. A function per cluster, not per face: a call costs an
    atomic incref/decref pair per array argument (per face, that was 45 % of the time).
    One call site of the inlined rasteriser (each site is compiled anew): a face in front
    of the clipping plane is one triangle, whose plane is computed only if a pixel centre
    is inside; one crossing it is clipped (its plane first) and drawn as a fan."""
    gx0, gy0 = grid[0], grid[1]
    gx1 = gx0 + grid[2] * grid[4]
    gy1 = gy0 + grid[3] * grid[5]
    for f in range(f0, f1):
        a, bb, c, front, skip = _face_in_view(F, P, A, f, gx0, gx1, gy0, gy1)
        if skip:
            continue
        nx_ = ny_ = nz_ = dc = 0.0
        m = 3
        if not front:
            nx_, ny_, nz_, dc = _plane(P, a, bb, c)     # of the triangle, camera frame
            m = _clip_near(P, a, bb, c, poly)
        for q in range(1, m - 1):
            _raster_tri(_fan_triangle(P, A, a, bb, c, front, poly, q), (nx_, ny_, nz_, dc),
                        grid, start, pix, Dl, P, (a, bb, c), front)


@njit(nogil=True, error_model="numpy")
def _draw_few(F, P, A, f0, f1, grid, cand, nc, pix, Dl, poly):
    """_draw over the sample pixels cand[:nc] only (sample_depths; _raster_few)."""
    gx0, gy0 = grid[0], grid[1]
    gx1 = gx0 + grid[2] * grid[4]
    gy1 = gy0 + grid[3] * grid[5]
    for f in range(f0, f1):
        a, bb, c, front, skip = _face_in_view(F, P, A, f, gx0, gx1, gy0, gy1)
        if skip:
            continue
        nx_ = ny_ = nz_ = dc = 0.0
        m = 3
        if not front:
            nx_, ny_, nz_, dc = _plane(P, a, bb, c)
            m = _clip_near(P, a, bb, c, poly)
        for q in range(1, m - 1):
            _raster_few(_fan_triangle(P, A, a, bb, c, front, poly, q), (nx_, ny_, nz_, dc),
                        grid, cand, nc, pix, Dl, P, (a, bb, c), front)

@njit(nogil=True, error_model="numpy")
def _depth_map(mesh, R, C, b, off, bins, D, work):
    """One view's depth map into D[off:] (see depth_maps); ``work`` = (P, A, Dl, ckey, cbox):
    _raster_work's arrays. Returns the number of clusters skipped as hidden.

    Clusters facing the camera (their mean normal) go first. A cluster whose bounding
    sphere projects onto tiles whose pixels all already hold a depth <= its nearest
    distance (|centre - C| - radius) cannot lower any of them (a face's hit lies in the
    sphere): it is skipped, which gives the same map exactly (a building's far side,
    mostly). So does a cluster outside the pixels' box."""
    V, F, cl_start, cl_c, cl_r, cl_n, cl_vert = mesh
    bin_start, grids, starts, orders, pixs = bins
    P, A, Dl_all, ckey, cbox = work
    grid = grids[b]
    gnx, gny = int(grid[4]), int(grid[5])
    ncell = gnx * gny + 1
    start = starts[bin_start[b, 0]:bin_start[b, 0] + ncell]
    npx = bin_start[b, 2]
    order = orders[bin_start[b, 1]:bin_start[b, 1] + npx]
    pix = pixs[bin_start[b, 1]:bin_start[b, 1] + npx]
    Dl = Dl_all[:npx]
    Dl[:] = np.inf
    # a few pixels (sample_depths' bins): each face tests the few pixels under its
    # cluster's box (the same numbers)
    sparse = grid[8] != 0.0
    # vertices are projected only for the clusters reached (drawn, or tested with their
    # faces' box), each range once: vdone[g] = cluster g's own range done in this view
    ncl = cl_r.shape[0]
    vdone = np.zeros(ncl, np.bool_)
    vstart = cl_vert[:ncl + 1]
    dstart = cl_vert[ncl + 1:2 * ncl + 2]
    dep = cl_vert[2 * ncl + 2:]
    poly = np.empty((4, 3))
    ntx = (gnx + TILE - 1) // TILE
    nty = (gny + TILE - 1) // TILE
    tmax = np.full(ntx * nty, np.inf)        # per tile: an upper bound of its depths
    dirty = np.zeros(ntx * nty, np.bool_)    # tmax to be recomputed
    tiles = (tmax, dirty, Dl, start, gnx, gny, ntx)
    faces = (F, P, A, cl_start)
    cand = np.empty((npx if sparse else 0, 3), np.int64)      # sparse: pixel, cell i, j
    nc = np.int64(0)     # (a literal 0 compiled its callees twice)
    pcell, rstart, byrow = _pixel_rows(pix, grid, sparse)
    ccell = _cluster_boxes(cl_c, cl_r, R, C, grid, ckey, cbox, sparse)
    n_hidden = 0
    # two sweeps in storage order (a sort by distance scattered the vertex reads and cost
    # more than it saved): clusters facing the camera first, then the others, mostly
    # hidden behind them
    for gi in range(2 * ncl):
        g = gi if gi < ncl else gi - ncl
        facing = ((C[0] - cl_c[g, 0]) * cl_n[g, 0] + (C[1] - cl_c[g, 1]) * cl_n[g, 1]
                  + (C[2] - cl_c[g, 2]) * cl_n[g, 2]) > 0.0
        if cbox[g, 0] == -2 or facing != (gi < ncl):
            continue
        if cbox[g, 0] >= 0 and ckey[g] > 0.0 and not sparse:
            hidden = True
            for tj in range(cbox[g, 2], cbox[g, 3] + 1):
                for ti in range(cbox[g, 0], cbox[g, 1] + 1):
                    t = tj * ntx + ti
                    if dirty[t]:
                        tmax[t] = _tile_max(Dl, start, gnx, gny, ti, tj)
                        dirty[t] = False
                    if not tmax[t] <= ckey[g]:
                        hidden = False
                        break
                if not hidden:
                    break
            if not hidden and gi >= ncl:    # facing away: mostly hidden but for the box
                _project_cluster(V, R, C, P, A, g, vstart, dstart, dep, vdone)
                hidden = _hidden_by_faces(faces, g, grid, ckey[g], tiles, cbox)
            if hidden:
                n_hidden += 1
                continue
        if sparse:
            # the pixels under the sphere's box (all of them when it has none: faces near
            # or behind the camera), and none: nothing to draw
            ci0, ci1, cj0, cj1 = (ccell[g, 0], ccell[g, 1], ccell[g, 2], ccell[g, 3]) \
                if cbox[g, 0] >= 0 else (0, gnx - 1, 0, gny - 1)
            nc = np.int64(0)
            hidden = True       # (occlusion culling per pixel instead of per tile)
            for r in range(rstart[max(cj0, 0)], rstart[min(cj1, gny - 1) + 1]):
                q = byrow[r]
                if ci0 <= pcell[q, 0] <= ci1:
                    cand[nc, 0] = q
                    cand[nc, 1] = pcell[q, 0]
                    cand[nc, 2] = pcell[q, 1]
                    nc += 1
                    if not (cbox[g, 0] >= 0 and ckey[g] > 0.0 and Dl[q] <= ckey[g]):
                        hidden = False
            if hidden:
                n_hidden += 1
                continue
            _project_cluster(V, R, C, P, A, g, vstart, dstart, dep, vdone)
            # only the pixels under the faces' own box (vertices all in front), if any
            nc = _in_faces_box(F, P, A, cl_start, g, grid, cand, nc)
            if nc == 0:
                n_hidden += 1
                continue
        _project_cluster(V, R, C, P, A, g, vstart, dstart, dep, vdone)
        if sparse:
            _draw_few(F, P, A, cl_start[g], cl_start[g + 1], grid, cand, nc, pix, Dl, poly)
            continue
        _draw(F, P, A, cl_start[g], cl_start[g + 1], grid, start, pix, Dl, poly)
        if cbox[g, 0] >= 0:
            for tj in range(cbox[g, 2], cbox[g, 3] + 1):
                for ti in range(cbox[g, 0], cbox[g, 1] + 1):
                    dirty[tj * ntx + ti] = True
        else:                # faces anywhere (near or behind the camera): all tiles
            dirty[:] = True
    for q in range(npx):
        D[off + order[q]] = Dl[q]
    return n_hidden


@njit(nogil=True, error_model="numpy")
def _pixel_rows(pix, grid, sparse):
    """sparse (a few pixels, sample_depths' bins): each pixel's cell (pcell (npx, 2), as
    PixelBins bins them, the same operations) and the pixels by cell row (byrow[rstart[j]:
    rstart[j + 1]] in row j), so that a cluster looks only at the pixels of its box's rows
    (most boxes hold none). Empty arrays otherwise."""
    gnx, gny = int(grid[4]), int(grid[5])
    npx = pix.shape[0]
    pcell = np.empty((npx if sparse else 0, 2), np.int64)
    for q in range(pcell.shape[0]):
        pcell[q, 0] = min(max(int((pix[q, 0] - grid[0]) / grid[2]), 0), gnx - 1)
        pcell[q, 1] = min(max(int((pix[q, 1] - grid[1]) / grid[3]), 0), gny - 1)
    rstart = np.zeros(gny + 1 if sparse else 1, np.int64)
    for q in range(pcell.shape[0]):
        rstart[pcell[q, 1] + 1] += 1
    for j in range(rstart.shape[0] - 1):
        rstart[j + 1] += rstart[j]
    byrow = np.empty(pcell.shape[0], np.int64)
    fill = rstart[:-1].copy()
    for q in range(pcell.shape[0]):
        byrow[fill[pcell[q, 1]]] = q
        fill[pcell[q, 1]] += 1
    return pcell, rstart, byrow


@njit(nogil=True, error_model="numpy")
def _cluster_boxes(cl_c, cl_r, R, C, grid, ckey, cbox, sparse):
    """Per cluster g in this view (camera R, C): ckey[g] = its nearest possible hit
    (|centre - C| - radius; inf when it projects outside the pixels), cbox[g] = the pixel
    tiles its sphere may cover (i0, i1, j0, j1; -1 in cbox[g, 0]: no culling, the sphere
    reaches behind the clipping plane; -2: outside the pixels, skipped). Returns the same
    boxes in cells (sparse only; else an empty array)."""
    gnx, gny = int(grid[4]), int(grid[5])
    gx0, gy0 = grid[0], grid[1]
    ihx, ihy = grid[6], grid[7]
    ncl = cl_r.shape[0]
    ccell = np.empty((ncl if sparse else 0, 4), np.int64)
    for g in range(ncl):
        dx = cl_c[g, 0] - C[0]
        dy = cl_c[g, 1] - C[1]
        dz = cl_c[g, 2] - C[2]
        r = cl_r[g]
        ckey[g] = math.sqrt(dx * dx + dy * dy + dz * dz) - r     # nearest possible hit
        zc = R[2, 0] * dx + R[2, 1] * dy + R[2, 2] * dz
        cbox[g, 0] = -1
        if zc - r > max(Z_NEAR, 1e-6 * r):
            xc = R[0, 0] * dx + R[0, 1] * dy + R[0, 2] * dz
            yc = R[1, 0] * dx + R[1, 1] * dy + R[1, 2] * dz
            a = xc / zc
            bn = yc / zc
            # |x/z - xc/zc| <= r (1 + |xc/zc|) / (zc - r) for every point of the sphere
            sl = r * (1.0 + max(abs(a), abs(bn))) / (zc - r)
            i0 = int(math.floor((a - sl - gx0) * ihx - 1e-7))
            i1 = int(math.floor((a + sl - gx0) * ihx + 1e-7))
            j0 = int(math.floor((bn - sl - gy0) * ihy - 1e-7))
            j1 = int(math.floor((bn + sl - gy0) * ihy + 1e-7))
            if i1 < 0 or j1 < 0 or i0 >= gnx or j0 >= gny:
                ckey[g] = np.inf                  # projects outside the pixels: skip
                cbox[g, 0] = -2
                continue
            cbox[g, 0] = max(i0, 0) // TILE
            cbox[g, 1] = min(i1, gnx - 1) // TILE
            cbox[g, 2] = max(j0, 0) // TILE
            cbox[g, 3] = min(j1, gny - 1) // TILE
            if sparse:
                ccell[g, 0] = max(i0, 0)
                ccell[g, 1] = min(i1, gnx - 1)
                ccell[g, 2] = max(j0, 0)
                ccell[g, 3] = min(j1, gny - 1)
    return ccell


@njit(nogil=True, error_model="numpy")
def edge_source(D, rel):
    """uint8 (H, W) image for cv2.distanceTransform: 0 at depth-edge pixels, 255 elsewhere.

    The same pixels as addon.texturing.projection.depth_edges: misses (inf/NaN), and both pixels of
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


def _fetch_add_intrinsic():
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def fetch_add(typingctx, arr, val):
        """Atomically arr[0] += val; returns the value before (sequentially consistent)."""
        if not (isinstance(arr, types.Array) and arr.dtype == types.int64
                and isinstance(val, types.Integer)):
            return None
        sig = types.int64(arr, types.int64)

        def codegen(context, builder, sig, args):
            aryty = sig.args[0]
            ary = context.make_array(aryty)(context, builder, args[0])
            ptr = cgutils.get_item_pointer(context, builder, aryty, ary,
                                           [context.get_constant(types.intp, 0)])
            return builder.atomic_rmw("add", ptr, args[1], "seq_cst")
        return sig, codegen
    return fetch_add


fetch_add = _fetch_add_intrinsic()


@njit(nogil=True, error_model="numpy")
def claim_all(counter, n):
    """Makes every later claim on ``counter`` fail (adds n atomically): stops the threads
    of view_maps_claimed after the views they are on."""
    fetch_add(counter, n)


@njit(nogil=True, error_model="numpy")
def sq_edge_distances(src, out, g, v, z, f):
    """Exact squared Euclidean distance (px², int64) from every pixel of ``src`` (H, W)
    uint8 to the nearest pixel that is 0 (edge_source: 0 at depth edges), into ``out``
    (H, W) int64; _FAR or more where ``src`` has no 0. What cv2.distanceTransform(src,
    DIST_L2, DIST_MASK_PRECISE) computes (Felzenszwalb & Huttenlocher's exact transform),
    squared; tests hold the two equal. Work arrays: g (H, W) int64, v (W,) int64, z (W + 1,)
    float64, f (W,) int64."""
    H, W = src.shape
    # columns: distance to the nearest 0 of the same column, by row sweeps (down, then up)
    for j in range(W):
        g[0, j] = 0 if src[0, j] == 0 else _FAR
    for i in range(1, H):
        for j in range(W):
            g[i, j] = 0 if src[i, j] == 0 else min(g[i - 1, j] + 1, _FAR)
    for i in range(H - 2, -1, -1):
        for j in range(W):
            g[i, j] = min(g[i, j], g[i + 1, j] + 1)
    # rows: lower envelope of the parabolas (j - q)² + g[i, q]²
    for i in range(H):
        k = -1
        for q in range(W):
            gq = g[i, q]
            if gq >= _FAR:
                continue
            fq = gq * gq + q * q
            while k >= 0:
                if (fq - f[k]) / (2.0 * (q - v[k])) <= z[k]:
                    k -= 1
                else:
                    break
            k += 1
            v[k] = q
            f[k] = fq
            z[k] = -np.inf if k == 0 else (fq - f[k - 1]) / (2.0 * (q - v[k - 1]))
        if k < 0:
            for j in range(W):
                out[i, j] = _FAR
            continue
        kk = 0
        for j in range(W):
            while kk < k and z[kk + 1] < j:
                kk += 1
            dq = j - v[kk]
            out[i, j] = dq * dq + f[kk] - v[kk] * v[kk]


@njit(nogil=True, error_model="numpy")
def view_maps_claimed(mesh, views, bins, sizes, rel, out, claim):
    """Claims views j (fetch_add on ``counter``, shared by the threads that call this) until
    none is left or ``max_count`` were done here, and for each computes what depth_maps,
    edge_distances and addon.texturing.fusion.pack_depth give, bit for bit.

    ``mesh``, ``views``, ``bins``: as depth_maps (views.off[j]: where view j starts in
    ``out``); ``sizes`` = (widths, heights) per view; ``out`` = (maps, emap): maps[off[j] + p,
    1] = the depth (float32 m), emap[off[j] + p] = the squared depth-edge distance (px²,
    uint16, clipped at EDGE_CLIP), p row-major in the view's W x H pixels; ``claim`` =
    (counter, max_count, done, hidden): done[j] = 1 once view j is written, hidden[j] as
    depth_maps. Returns how many views it did. No GIL, no threading layer."""
    widths, heights = sizes
    maps, emap = out
    counter, max_count, done, hidden = claim
    nv = views.R.shape[0]
    work = _raster_work(mesh.V, mesh.radius, bins.bin_start)
    npx_max = work[2].shape[0]
    Wm = max(widths.max(), 1) if nv else 1
    Hm = max(heights.max(), 1) if nv else 1
    D = np.empty(max(Wm * Hm, npx_max))
    sq = np.empty(Wm * Hm, np.int64)
    g = np.empty(Wm * Hm, np.int64)
    v = np.empty(Wm, np.int64)
    z = np.empty(Wm + 1)
    f = np.empty(Wm, np.int64)
    n = 0
    while n < max_count:
        j = fetch_add(counter, 1)
        if j >= nv:
            break
        W = widths[j]
        H = heights[j]
        D[:] = np.inf
        hidden[j] = _depth_map(mesh, views.R[j], views.C[j], views.bins[j], np.int64(0), bins,
                               D, work)
        Dv = D[:W * H].reshape((H, W))
        src = edge_source(Dv, rel)
        o2 = sq[:W * H].reshape((H, W))
        sq_edge_distances(src, o2, g[:W * H].reshape((H, W)), v, z, f)
        base = views.off[j]
        for p in range(W * H):
            maps[base + p, 1] = D[p]
            q = sq[p]
            emap[base + p] = EDGE_CLIP if q >= EDGE_CLIP else q
        done[j] = 1
        n += 1
    return n


def edge_distances(Ds, rel: float, threads: int | None = None) -> list[np.ndarray]:
    """addon.texturing.projection.edge_distance(depth_edges(D, rel)) of each depth map, the maps in
    ``threads`` parallel threads (default: addon.compute.parallel's count; the kernels and OpenCV
    release the GIL)."""
    import cv2

    def one(D):
        src = edge_source(np.ascontiguousarray(D, dtype=np.float64), float(rel))
        if src.all():
            return np.full(src.shape, 1e6, np.float32)
        return cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)

    n = parallel.thread_count() if threads is None else int(threads)
    if len(Ds) <= 1 or n <= 1:
        return [one(D) for D in Ds]
    with ThreadPoolExecutor(max(1, min(n, len(Ds)))) as ex:
        return list(ex.map(one, Ds))


_PACKED: dict = {}


def _packed_bins(cams, pixels=None):
    """The bins of several cameras concatenated for the kernel (cached: batches of views
    of one survey share them): CameraBins. ``pixels``: per
    camera, the row-major indices of the only pixels to bin (sample_depths)."""
    subs = None if pixels is None else tuple(tuple(int(p) for p in np.asarray(px).ravel())
                                             for px in pixels)
    key = (tuple(hash(c) for c in cams), subs)
    hit = _PACKED.get(key)
    if hit is not None and hit[0] == cams:
        return hit[1]
    bins = [pixel_bins(c, None if subs is None else subs[i]) for i, c in enumerate(cams)]
    bin_start = np.zeros((len(bins), 3), np.int64)
    s0 = s1 = 0
    for i, b in enumerate(bins):
        bin_start[i] = (s0, s1, len(b.order))
        s0 += len(b.start)
        s1 += len(b.order)
    packed = CameraBins(bin_start, np.stack([b.grid for b in bins]),
                        np.concatenate([b.start for b in bins]),
                        np.concatenate([b.order for b in bins]),
                        np.concatenate([b.pix for b in bins]))
    if len(_PACKED) > 4:
        _PACKED.clear()
    _PACKED[key] = (list(cams), packed)
    return packed


CLUSTER = 64    # faces per occlusion-culling cluster


def _spheres(V, Fs, cl_start, serial: bool = False):
    """Bounding spheres of the face clusters (centre: their vertices' box centre; radius
    widened by 1e-9 relative so that rounding never puts a hit outside) and their
    area-weighted normal sums. ``serial``: on the calling thread only (the same bits)."""
    n = cl_start.shape[0] - 1
    cc = np.empty((n, 3))
    cr = np.empty(n)
    cn = np.zeros((n, 3))
    parallel.run_ranges(_spheres_range, n, V, Fs, cl_start, cc, cr, cn, min_items=1024,
                        threads=1 if serial else None)
    return cc, cr, cn


@njit(nogil=True, error_model="numpy")
def _spheres_range(V, Fs, cl_start, cc, cr, cn, lo, hi):
    for g in range(lo, hi):
        _sphere(V, Fs, cl_start, g, cc, cr, cn)


@njit(inline="always", error_model="numpy")
def _sphere(V, Fs, cl_start, g, cc, cr, cn):
    """Cluster g of _spheres into cc[g], cr[g], cn[g]."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for f in range(cl_start[g], cl_start[g + 1]):
        for e in range(3):
            v = Fs[f, e]
            for d in range(3):
                lo[d] = min(lo[d], V[v, d])
                hi[d] = max(hi[d], V[v, d])
    r2 = 0.0
    for d in range(3):
        cc[g, d] = 0.5 * (lo[d] + hi[d])
    for f in range(cl_start[g], cl_start[g + 1]):     # area-weighted normal sum
        a, b, c = Fs[f, 0], Fs[f, 1], Fs[f, 2]
        ux, uy, uz = V[b, 0] - V[a, 0], V[b, 1] - V[a, 1], V[b, 2] - V[a, 2]
        wx, wy, wz = V[c, 0] - V[a, 0], V[c, 1] - V[a, 1], V[c, 2] - V[a, 2]
        cn[g, 0] += uy * wz - uz * wy
        cn[g, 1] += uz * wx - ux * wz
        cn[g, 2] += ux * wy - uy * wx
    for f in range(cl_start[g], cl_start[g + 1]):
        for e in range(3):
            v = Fs[f, e]
            q = 0.0
            for d in range(3):
                q += (V[v, d] - cc[g, d]) ** 2
            r2 = max(r2, q)
    cr[g] = math.sqrt(r2) * (1.0 + 1e-9) + 1e-12 * (1.0 + abs(cc[g, 0]) + abs(cc[g, 1])
                                                     + abs(cc[g, 2]))


_CLUSTERS: list = []


@njit(nogil=True, error_model="numpy")
def _first_use(idx, n):
    """Vertices in order of first use in ``idx`` (flat vertex indices < n): (rank (n,) int64,
    the new number of each vertex, -1 if unused; the used vertices in that order). One pass
    (np.unique with return_index, then argsort of the first uses, costs 0.35 s on 3.2 M
    indices)."""
    rank = np.full(n, -1, np.int64)
    order = np.empty(n, np.int64)
    m = 0
    for i in range(idx.shape[0]):
        v = idx[i]
        if rank[v] < 0:
            rank[v] = m
            order[m] = v
            m += 1
    return rank, order[:m]


def face_clusters(V, F, serial: bool = False):
    """Faces in clusters of CLUSTER, consecutive along a Z-curve of their centroids, as
    Clusters: (vertices in order of first use by those faces (N', 3) float64, the faces in that
    order and numbering (F', 3) int64, cluster starts (G + 1,), centres (G, 3), radii
    (G,), normal sums (G, 3), each cluster's vertex ranges (cluster_vertices)).
    Cached for the last meshes (a survey's batches of views share them). ``serial``: see
    rasterised_depth_maps."""
    for key, val in _CLUSTERS:
        if key[0] is V and key[1] is F:
            return val

    Vd = np.ascontiguousarray(V, dtype=np.float64)
    Fd = np.ascontiguousarray(F, dtype=np.int64)
    if len(Fd):
        cen = face_centroids(Vd, Fd)
        lo, hi = box(cen)
        span = np.maximum(hi - lo, 1e-12)
        q = np.minimum(((cen - lo) / span * 1024).astype(np.int64), 1023)
        Fs = np.ascontiguousarray(Fd[np.argsort(interleave_bits(q, 10), kind="stable")])
    else:
        Fs = Fd.reshape(0, 3)
    # vertices renumbered in order of first use: the faces' vertex reads, a random gather
    # that cost as much as all the rasterising, become nearly a stream
    rank, by_use = _first_use(Fs.reshape(-1), len(Vd))
    Vs = np.ascontiguousarray(Vd[by_use])
    Fs = np.ascontiguousarray(rank[Fs])
    cl_start = np.r_[np.arange(0, len(Fs), CLUSTER), len(Fs)].astype(np.int64)
    cc, cr, cn = _spheres(Vs, Fs, cl_start, serial)
    val = Clusters(Vs, Fs, cl_start, cc, cr, cn, cluster_vertices(Fs, cl_start, len(Vs)))
    _CLUSTERS[:] = _CLUSTERS[-1:] + [((V, F), val)]
    return val


def kernel_views(views, V, F, serial: bool = False):
    """What the depth-map kernels take for these views of mesh (V, F): the face clusters
    (Clusters), the views' rotations (n, 3, 3) and centres (n, 3), each view's camera-bin
    index, and the cameras' packed bins (CameraBins)."""
    cams, view_bins = unique_cameras(views)
    return (face_clusters(V, F, serial),
            np.ascontiguousarray([v.R for v in views], dtype=np.float64).reshape(-1, 3, 3),
            np.ascontiguousarray([v.center for v in views], dtype=np.float64).reshape(-1, 3),
            np.array(view_bins, np.int64), _packed_bins(cams))


def rasterised_depth_maps(views, V, F, stats: dict | None = None,
                          serial: bool = False) -> list[np.ndarray]:
    """(H, W) float64 depth maps of views (all rasterisable), computed in parallel.
    ``stats``: receives "clusters" (how many) and "hidden" (per view, clusters skipped).
    ``serial``: on the calling thread only, without the GIL and without numba's threading
    layer (for a background thread beside parallel kernels); the same maps bit for bit
    (see ``prepare``)."""
    mesh, R, C, view_bins, packed = kernel_views(views, V, F, serial)
    sizes = [v.camera.width * v.camera.height for v in views]
    off = np.zeros(len(views), np.int64)
    off[1:] = np.cumsum(sizes)[:-1]
    D = np.full(int(sum(sizes)), np.inf)
    hidden = np.zeros(len(views), np.int64)
    kernel = depth_maps_serial if serial else depth_maps
    kernel(mesh, ViewPoses(R, C, view_bins, off), packed, D,
           1 if serial else parallel.thread_count(), hidden)
    if stats is not None:
        stats["clusters"] = len(mesh.radius)
        stats["hidden"] = hidden
    return [D[o:o + n].reshape(v.camera.height, v.camera.width)
            for o, n, v in zip(off, sizes, views)]


def sample_depths(views, V, F, pixels_of, serial: bool = False) -> list[np.ndarray]:
    """Depths at a few pixels of each view: for view k, (S,) float64 metres along the
    pixel-centre rays of ``pixels_of(camera)`` (row-major pixel indices, p = row * W + col,
    the centre at (col + 0.5, row + 0.5)) to the first surface, inf = miss; exactly the
    values rasterised_depth_maps gives at those pixels (the same tests, arithmetic and
    exact occlusion culling, over only those pixels' bins, so most clusters are skipped).
    ``serial``: as rasterised_depth_maps."""
    cams, view_bins = unique_cameras(views)
    pix = [np.asarray(pixels_of(c), dtype=np.int64).ravel() for c in cams]
    for c, p in zip(cams, pix):
        if len(p) and (p.min() < 0 or p.max() >= c.width * c.height):
            raise ValueError(f"pixel indices outside the {c.width} x {c.height} image")
    packed = _packed_bins(cams, pix)
    mesh = face_clusters(V, F, serial)
    R = np.ascontiguousarray([v.R for v in views], dtype=np.float64).reshape(-1, 3, 3)
    C = np.ascontiguousarray([v.center for v in views], dtype=np.float64).reshape(-1, 3)
    sizes = [len(pix[b]) for b in view_bins]
    off = np.zeros(len(views), np.int64)
    off[1:] = np.cumsum(sizes)[:-1]
    D = np.full(int(sum(sizes)), np.inf)
    hidden = np.zeros(len(views), np.int64)
    kernel = depth_maps_serial if serial else depth_maps
    kernel(mesh, ViewPoses(R, C, np.array(view_bins, np.int64), off), packed, D,
           1 if serial else parallel.thread_count(), hidden)
    return [D[o:o + n] for o, n in zip(off, sizes)]


def prepare(views, V, F, serial: bool = False) -> None:
    """Fills the caches rasterised_depth_maps reads (face clusters of (V, F), the cameras'
    pixel bins). A background thread that calls it and then rasterised_depth_maps with
    ``serial`` must be the only user of this module until it ends: the caches are not
    locked."""
    face_clusters(V, F, serial)
    _packed_bins(unique_cameras(views)[0])


def _cached():
    for fn in (depth_maps_serial, _depth_range, _depth_map, _draw, _draw_few, _project_cluster,
               _in_faces_box, _hidden_by_faces, edge_source, _spheres_range, _pixel_rows,
               _cluster_boxes,
               cluster_vertices, _tile_max, claim_all, sq_edge_distances, _first_use,
               view_maps_claimed):
        disk_cache(fn)


_cached()
