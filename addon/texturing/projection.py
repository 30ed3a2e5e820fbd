"""Projection of radiometric images onto atlas texels, and their fusion. No bpy.

For every covered texel (world position X, unit normal n; see addon.texturing.atlas.TexelSurface)
and every view (camera centre C, lens model, image of °C with NaN where unusable):

1. **View angle** θ between n and the direction to the camera; rejected when θ >= max_angle
   (back faces included).
2. **Lens**: X is projected with the full lens model (distortion included) to pixel p
   (COLMAP convention: pixel (j, i) has its centre at (j + 0.5, i + 0.5)).
3. **Image border**: rejected when p is closer than ``border_margin`` px to the image edge.
4. **Occlusion**: a depth map per view holds, for every pixel centre, the distance along its ray to
   the first surface hit (rasterised exactly for pinhole-type lenses, addon.texturing.zbuffer;
   Embree rays for fisheye lenses and panoramas). X is visible when its distance |X - C| does not
   exceed the depth interpolated at p by more than ``tol = depth_tol_rel·d + 2·gsd/cos θ``.
5. **Depth edges**: pixels whose depth differs from a neighbour's by more than
   ``depth_edge_rel`` (relative), or that border a miss (sky), are depth edges; texels whose
   pixel lies within ``edge_margin`` px of one are rejected, so mixed pixels on silhouettes are
   never used and bilinear sampling never reaches across a discontinuity.
6. **Sampling** bilinear (default: all four pixels must be usable) or nearest.

Views used (per texel): with ``max_views`` = M > 0 (default 16), the first M views that pass
every test above, in the order of the texel's face's ranking: the face-centre weight
cos θ_f · (g_ref / g_f)² (the weight below without its ramps, at the centre of the texel's
face), largest first, equal ones by view index. Views ranked below are not sampled (their
count is reported as "beyond max views"). M = 0: every view that passes. Views are fused in
groups whose maps fit in memory (MAP_BUDGET: 1 GB, ~330 views of 640 x 512); each group
selects its own M, so a survey of several groups can use up to M per group (reported).

Fusion (per texel, over the views used; the formula is also written into the EXR):

    weighted (default):  T = Σ w_k T_k / Σ w_k,  with
        w_k = cos θ_k · (g_ref / g_k)² · r(b_k / B) · r(e_k / E)
        g_k = d_k / f_k           line-of-sight ground sampling distance (m/px), f_k = sqrt(fx·fy)
        g_ref                     the survey's median g (keeps weights near 1)
        b_k, e_k                  distance of p to the image border / nearest depth edge (px),
                                  beyond the hard margins
        r(x) = min(x, 1)          a linear ramp over B = border_ramp, E = edge_ramp pixels
    best:    T = T_k of the view with the largest w_k
    median:  T = median of the T_k (each view counted once)

Provenance per texel: n (views used), std (weighted standard deviation of the T_k about T, °C;
0 for one view), best (index of the view with the largest w), angle (θ of that view, degrees),
gsd (g of that view / cos θ: metres of surface per pixel), distance (metres from that view's
camera, for atmospheric correction). No step changes a measured value's
level: there is no leveling, colour balancing or histogram matching.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..background import drain
from ..cameras.lens import pixel_rays
from ..cameras.network import View
from ..compute.parallel import thread_count
from ..geometry import box
from .fusion import (
    N_COUNTERS,
    Accumulators,
    FaceTexels,
    FusionTests,
    Lenses,
    ViewMaps,
    face_spheres,
    finish,
    fuse_faces,
    group_texels,
    interleave_bits,
    pack_image,
    visit_order,
)
from .view_maps import GroupMaps, view_groups
from .zbuffer import can_rasterise, rasterised_depth_maps

FORMULA = ("weighted: T = sum(w_k T_k) / sum(w_k), w_k = cos(theta_k) * (g_ref / g_k)^2 * "
           "min(b_k / B, 1) * min(e_k / E, 1), g_k = d_k / sqrt(fx fy) (m/px), b_k / e_k = "
           "pixel distance beyond the margins to the image border / nearest depth edge; "
           "best: T of the view with the largest w; median: median of T_k; k over the "
           "views that pass every test, at most max_views of them (0 = all): the first in "
           "the ranking of the texel's face by cos(theta) * (g_ref / g)^2 at its centre")

REASONS = ("angle", "outside image", "image border", "occluded", "depth edge", "masked pixel",
           "beyond max views")


@dataclass
class ProjectionParams:
    """Settings of projection and fusion (angles in degrees, margins in pixels)."""

    max_angle: float = 75.0
    border_margin: float = 2.0
    border_ramp: float = 16.0
    edge_margin: float = 2.0
    edge_ramp: float = 8.0
    depth_edge_rel: float = 0.03
    depth_tol_rel: float = 0.01
    sampling: str = "bilinear"      # or "nearest"
    blend: str = "weighted"         # or "best", "median"
    max_views: int = 16             # per texel, the best-ranked usable views; 0 = all

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class ViewStats:
    candidates: int = 0
    used: int = 0
    rejected: dict = field(default_factory=lambda: {r: 0 for r in REASONS})


@dataclass
class Fusion:
    """Per-texel results, arrays of length K (texels of the TexelSurface), float32."""

    T: np.ndarray
    n: np.ndarray
    std: np.ndarray
    best: np.ndarray
    angle: np.ndarray
    gsd: np.ndarray
    distance: np.ndarray   # metres from the best view's camera centre
    stats: list[ViewStats]
    g_ref: float
    timings: dict = field(default_factory=dict)   # seconds: depth maps, sampling and fusion
    view_groups: int = 1   # groups of views fused one after the other (memory)
    # memory fusion no longer needs (the last group's view maps when they are not cached),
    # already paged in: the caller may carve its texture images from it (addon.texturing.job)
    spare: tuple = field(default=(), repr=False, compare=False)


# --------------------------------------------------------------------------- per view maps

def depth_map(view: View, caster) -> np.ndarray:
    """(H, W) float64 distance (world units) from the camera centre along each pixel
    centre's ray to the first surface; inf where the ray hits nothing."""
    W, H = view.camera.width, view.camera.height
    d = pixel_rays(view.camera) @ view.R  # camera -> world (R.T applied to row vectors)
    ok = np.all(np.isfinite(d), axis=1)
    t = np.full(len(d), np.inf)
    if ok.any():
        t[ok] = caster.intersect(view.center[None, :], d[ok])[0]
    return t.reshape(H, W)


def depth_edges(D: np.ndarray, rel: float) -> np.ndarray:
    """Pixels next to a depth discontinuity (relative jump > rel to a 4-neighbour, or a
    hit next to a miss), and misses themselves."""
    miss = ~np.isfinite(D)
    Dz = np.where(miss, 0.0, D)
    edge = miss.copy()
    for axis in (0, 1):
        a = np.take(Dz, range(0, D.shape[axis] - 1), axis=axis)
        b = np.take(Dz, range(1, D.shape[axis]), axis=axis)
        ma = np.take(miss, range(0, D.shape[axis] - 1), axis=axis)
        mb = np.take(miss, range(1, D.shape[axis]), axis=axis)
        jump = (ma != mb) | ((~ma) & (~mb) & (np.abs(a - b) > rel * np.minimum(a, b)))
        sl_a = [slice(None)] * 2
        sl_b = [slice(None)] * 2
        sl_a[axis] = slice(0, D.shape[axis] - 1)
        sl_b[axis] = slice(1, D.shape[axis])
        edge[tuple(sl_a)] |= jump
        edge[tuple(sl_b)] |= jump
    return edge


def edge_distance(edge: np.ndarray) -> np.ndarray:
    """(H, W) float32 distance (px, from pixel centres) to the nearest depth-edge pixel;
    large where there is none."""
    import cv2

    if not edge.any():
        return np.full(edge.shape, 1e6, np.float32)
    src = np.where(edge, 0, 255).astype(np.uint8)
    return cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray):
    """Bilinear samples of img at COLMAP pixel coords (u, v); NaN if any of the four pixels
    is NaN or outside the image."""
    H, W = img.shape
    x = u - 0.5
    y = v - 0.5
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx = x - x0
    fy = y - y0
    inside = (x0 >= 0) & (y0 >= 0) & (x0 + 1 < W) & (y0 + 1 < H)
    x0 = np.clip(x0, 0, W - 2)
    y0 = np.clip(y0, 0, H - 2)
    a = img[y0, x0]
    b = img[y0, x0 + 1]
    c = img[y0 + 1, x0]
    d = img[y0 + 1, x0 + 1]
    out = (a * (1 - fx) * (1 - fy) + b * fx * (1 - fy) + c * (1 - fx) * fy + d * fx * fy)
    return np.where(inside, out, np.nan)


def _nearest(img: np.ndarray, u: np.ndarray, v: np.ndarray):
    H, W = img.shape
    j = np.floor(u).astype(np.int64)
    i = np.floor(v).astype(np.int64)
    inside = (j >= 0) & (i >= 0) & (j < W) & (i < H)
    return np.where(inside, img[np.clip(i, 0, H - 1), np.clip(j, 0, W - 1)], np.nan)


# --------------------------------------------------------------------------- fusion

def reference_gsd(views: list[View], xyz: np.ndarray) -> float:
    """Median line-of-sight gsd (m/px) from each view to the centre of the texels'
    bounding box; a normalisation constant for the weights only. It does not depend on
    the texels' order (a sample of them did, and so the fused sums' last bits)."""
    xyz = np.asarray(xyz)
    if len(xyz) == 0:
        return 1.0
    lo, hi = box(xyz)
    centre = 0.5 * (lo + hi)
    gs = [np.linalg.norm(v.center - centre) / np.sqrt(v.camera.fx * v.camera.fy)
          for v in views]
    return float(np.median(gs)) if gs else 1.0


def fuse(surface, views: list[View], images: list[np.ndarray], caster,
         params: ProjectionParams | None = None, progress=None) -> Fusion:
    """Project every view onto the texels of ``surface`` and fuse (see module docstring).

    ``images[k]`` is view k's (H, W) °C array (NaN = unusable). ``progress(k, n)`` is called
    after each view and may return True to cancel (raises KeyboardInterrupt)."""
    return drain(fuse_steps(surface, views, images, caster, params),
                 None if progress is None else lambda kn: progress(*kn))


def _face_groups(surface):
    """Texels grouped by face, in the order the kernel visits them: (texel index per
    visiting position (K,), start, count, centre (F', 3), radius (F',), normal (F', 3)) over
    the faces that have texels, whose texels are at positions start[g]:start[g] + count[g];
    radius = largest texel distance from the centre (+1 mm), for culling whole faces per
    view. Faces go in Morton (Z-curve) order of their centres: neighbouring faces read
    neighbouring pixels of each view's maps, so those stay in the CPU caches."""
    xyz, face = surface.xyz, surface.face
    n_faces = int(face.max()) + 1 if len(face) else 0
    order, start, count = group_texels(np.ascontiguousarray(face, dtype=np.int64), n_faces)
    fc, fr = face_spheres(np.ascontiguousarray(xyz, dtype=np.float64), order, start, count)
    fn = np.ascontiguousarray(surface.normals_of(order[start]), dtype=np.float64)
    perm = np.argsort(_morton(fc), kind="stable")
    texels, vstart = visit_order(order, start[perm], count[perm])
    return texels, vstart, count[perm], fc[perm], fr[perm], fn[perm]


def in_visit_order(surface):
    """The surface's texels in the order fusion visits them (see _face_groups), so that
    fuse_steps copies none of them and reads its work arrays as streams. The face groups
    go with it (``_face_groups`` attribute, in its own texel order), not to be computed
    twice."""
    groups = _face_groups(surface)
    out = surface.take(groups[0], check=False)    # every texel once, by construction
    out._face_groups = (None,) + groups[1:]       # None: in visiting order
    return out


def _morton(points: np.ndarray, bits: int = 10) -> np.ndarray:
    """Z-curve codes (int64) of points quantised to 2**bits cells per axis of their box."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    lo, hi = box(points)
    span = np.maximum(hi - lo, 1e-12)

    q = np.minimum(((points - lo) / span * (1 << bits)).astype(np.int64), (1 << bits) - 1)
    return interleave_bits(q, bits)


def _depth_batches(views, caster, batch):
    """Yields (indices into views, their depth maps) a batch at a time: rasterised in
    parallel (addon.texturing.zbuffer, the same distances as ray casting) for pinhole-type lenses,
    Embree rays (depth_map) for the others or when ``caster`` has no mesh arrays."""
    V = getattr(caster, "vertices", None)
    fast = [j for j, v in enumerate(views) if V is not None and can_rasterise(v.camera)]
    for b in range(0, len(fast), batch):
        js = fast[b:b + batch]
        yield js, rasterised_depth_maps([views[j] for j in js], V, caster.faces)
    rest = sorted(set(range(len(views))) - set(fast))
    for j in rest:
        yield [j], [depth_map(views[j], caster)]


EDGE_LIMIT = 255.0       # px: the edge distance maps are exact up to sqrt(65535) = 255.998
FACE_CHUNK = 1 << 16     # faces per kernel call (progress and cancel granularity)


def fuse_steps(surface, views: list[View], images: list[np.ndarray], caster,
               params: ProjectionParams | None = None, g_ref: float | None = None,
               map_cache: dict | None = None, prefetch=None):
    """Generator form of fuse: yields (steps done, steps) - one step per view's depth map
    and one per chunk of faces - and returns the Fusion, so that a Blender modal operator
    can run it step by step and cancel it.

    Views are fused in groups whose maps fit ``MAP_BUDGET`` (median: all at once); each group's maps
    are the view's image (float32 °C), depth map and depth-edge distance. ``map_cache`` (a dict the
    caller keeps) holds the maps between calls on parts of one atlas (tiles), so depth maps are
    computed once; ``prefetch``: an addon.texturing.view_maps.MapPrefetch started earlier for these
    views and the caster's mesh: this thread claims the views it has not done yet, then takes its
    maps (it is stopped here either way); ``g_ref`` (m/px) fixes the weights'
    normalisation (default: from this surface; it cancels in every fused value)."""
    params = params or ProjectionParams()
    _check_params(params)
    K, nv = len(surface.xyz), len(views)
    if g_ref is None:
        g_ref = reference_gsd(views, surface.xyz) if K else 1.0
    want_median = params.blend == "median"
    out = Accumulators(acc=np.zeros((K, 4)),
                       best=np.full((K, 5), np.nan, np.float32),  # w, T, angle, gsd, distance
                       best_view=np.full(K, -1, np.int32),
                       med=np.full(K if want_median else 1, np.nan), counters=None)
    out.best[:, 0] = -1.0
    counts = np.zeros((nv, N_COUNTERS), np.int64)
    run = _Run()
    spare, groups, texels = (), [], None
    if K and nv:
        # texel work arrays in visiting order (no copy if the surface is in it already)
        groups_of_faces = getattr(surface, "_face_groups", None)      # from in_visit_order
        texels, start, count, fc, fr, fn = groups_of_faces if groups_of_faces is not None \
            else _face_groups(surface)
        if texels is not None and np.array_equal(texels, np.arange(K)):
            texels = None
        xyz = np.ascontiguousarray(surface.xyz if texels is None else surface.xyz[texels],
                                   dtype=np.float64)
        faces = FaceTexels(start, count, fc, fr, fn, xyz)
        groups = view_groups(views, want_median)
        run.total = nv + len(groups) * -(-len(start) // FACE_CHUNK)
        for grp in groups:
            key = (tuple(grp), params.depth_edge_rel)
            maps = yield from _group_maps(grp, key, views, images, caster, params, map_cache,
                                          prefetch, run)
            prefetch = None
            tests = _tests(params, g_ref, int(grp[0]), want_median)
            yield from _fuse_group(faces, maps, tests, out, counts, grp, run)
            if map_cache is None and grp is groups[-1]:
                spare = (maps[2],)          # (the caller's images fit; the edge maps go)
            del maps
        del xyz, faces
    else:
        if prefetch is not None:
            prefetch.stop()
        for k in range(nv):
            yield k + 1, nv
    return _fusion(out, counts, texels, params, g_ref, run, len(groups) if K and nv else 1,
                   spare)


@dataclass
class ViewSamples:
    """What every view would contribute to the fusion at some texels, sparse: sample s is
    view ``view[s]`` at texel ``texel[s]`` (an index into the surface), with the fusion's
    weight ``w[s]`` (the module docstring's w_k) and value ``T[s]`` (°C). Every view that
    passes the tests is sampled (no max_views)."""

    texel: np.ndarray   # (S,) int64
    view: np.ndarray    # (S,) int32
    w: np.ndarray       # (S,) float64
    T: np.ndarray       # (S,) float64


def view_samples_steps(surface, views: list[View], images: list[np.ndarray], caster,
                       params: ProjectionParams | None = None, g_ref: float | None = None,
                       map_cache: dict | None = None, prefetch=None):
    """Generator (steps as fuse_steps) returning the ViewSamples of ``surface``'s texels:
    the same tests, weights and maps as the fusion (the maps from ``map_cache`` / ``prefetch``
    and kept there for it), each view fused on its own; for per-image harmonisation
    (addon.texturing.harmonise)."""
    params = ProjectionParams(**{**(params or ProjectionParams()).as_dict(),
                                 "max_views": 0, "blend": "weighted"})
    _check_params(params)
    K, nv = len(surface.xyz), len(views)
    if g_ref is None:
        g_ref = reference_gsd(views, surface.xyz) if K else 1.0
    run = _Run()
    parts: list = []
    if K and nv:
        texels, start, count, fc, fr, fn = _face_groups(surface)
        xyz = np.ascontiguousarray(surface.xyz[texels], dtype=np.float64)
        faces = FaceTexels(start, count, fc, fr, fn, xyz)
        groups = view_groups(views, False)
        run.total = nv + nv * -(-len(start) // FACE_CHUNK)
        for grp in groups:
            key = (tuple(grp), params.depth_edge_rel)
            maps = yield from _group_maps(grp, key, views, images, caster, params, map_cache,
                                          prefetch, run)
            prefetch = None
            va, off, pixels, emap = maps
            for j, k in enumerate(grp):
                one = ({n: va[n][j:j + 1] if n.startswith("view_") else va[n] for n in va},
                       off[j:j + 1], pixels, emap)
                out = Accumulators(acc=np.zeros((K, 4)),
                                   best=np.full((K, 5), np.nan, np.float32),
                                   best_view=np.full(K, -1, np.int32),
                                   med=np.full(1, np.nan), counters=None)
                out.best[:, 0] = -1.0
                counts = np.zeros((1, N_COUNTERS), np.int64)
                yield from _fuse_group(faces, one, _tests(params, g_ref, int(k), False), out,
                                       counts, [0], run)
                used = np.flatnonzero(out.acc[:, 0] > 0)
                w = out.acc[used, 0]
                parts.append((texels[used], np.full(len(used), k, np.int32), w,
                              out.acc[used, 1] / w))
            del maps
        del xyz, faces
    elif prefetch is not None:
        prefetch.stop()
    if not parts:
        return ViewSamples(np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros(0),
                           np.zeros(0))
    return ViewSamples(*(np.concatenate([p[i] for p in parts]) for i in range(4)))


def refresh_images(map_cache: dict, views: list[View], images: list[np.ndarray]) -> None:
    """Put ``images`` (°C, as their cameras) into the cached maps of ``map_cache`` (after
    they changed, e.g. harmonised), so a later fusion reads them."""
    for key, (va, off, pixels, emap) in map_cache.items():
        for j, k in enumerate(key[0]):
            pack_image(pixels, int(off[j]), np.ascontiguousarray(images[k], dtype=np.float32))


def _check_params(params: ProjectionParams) -> None:
    """ValueError for a blend, sampling, max_views or edge margin the kernels cannot do."""
    if params.blend not in ("weighted", "best", "median"):
        raise ValueError(f"unknown blend mode {params.blend!r}")
    if not 0.0 < float(params.max_angle) < 90.0:
        raise ValueError(f"max_angle must be between 0 and 90 degrees (exclusive), not "
                         f"{params.max_angle!r}")
    if params.sampling not in ("bilinear", "nearest"):
        raise ValueError(f"unknown sampling {params.sampling!r}")
    if int(params.max_views) != params.max_views or params.max_views < 0:
        raise ValueError(f"max_views must be a whole number >= 0 (0 = every view), not "
                         f"{params.max_views!r}")
    if params.edge_margin + params.edge_ramp > EDGE_LIMIT:
        raise ValueError(f"edge_margin + edge_ramp must be at most {EDGE_LIMIT} px (the edge "
                         f"distance maps hold distances up to {EDGE_LIMIT:.3f} px)")


def _tests(params: ProjectionParams, g_ref: float, view_base: int, want_median: bool):
    """The kernel's tests and weights (addon.texturing.fusion.FusionTests) for a view group."""
    return FusionTests(
        float(np.cos(np.radians(params.max_angle))), float(params.border_margin),
        float(params.border_ramp), float(params.edge_margin), float(params.edge_ramp),
        float(params.depth_tol_rel), params.sampling == "bilinear", float(g_ref), view_base,
        int(params.max_views), want_median)


@dataclass
class _Run:
    """Progress (steps done of total) and the time in depth maps and in the kernel."""

    done: int = 0
    total: int = 0
    t_maps: float = 0.0
    t_kernel: float = 0.0

    def step(self, n: int = 1):
        self.done += n
        return self.done, self.total


def _group_maps(grp, key, views, images, caster, params, map_cache, prefetch, run: _Run):
    """The maps of view group ``grp`` as (view arrays, pixel offsets, maps, edge map): from
    ``map_cache``, from ``prefetch`` (helping it with the views it has not done), or
    computed here; yields one step per view."""
    if map_cache is not None and key in map_cache:
        yield run.step(len(grp))
        return map_cache[key]
    t = time.perf_counter()
    gm = None
    if prefetch is not None:
        mesh = getattr(caster, "vertices", None), getattr(caster, "faces", None)
        helped = 0
        if prefetch.matches(key, *mesh):     # this thread claims views too
            for n in prefetch.help():
                helped += n
                run.t_maps += time.perf_counter() - t
                yield run.step(n)
                t = time.perf_counter()
        gm = prefetch.take(key, *mesh)
        if gm is not None:                   # done by the background threads
            run.t_maps += time.perf_counter() - t
            for _ in range(len(gm.done) - helped):   # one step each still
                yield run.step()
            t = time.perf_counter()
    gm = gm or GroupMaps(views, grp)
    gm.add_images(views, images)
    todo = [j for j in range(len(grp)) if j not in gm.done]
    for js, Ds in _depth_batches([views[grp[j]] for j in todo], caster, 4 * thread_count()):
        js = [todo[i] for i in js]
        gm.add_depths(js, Ds, params.depth_edge_rel)
        run.t_maps += time.perf_counter() - t
        yield run.step(len(js))
        t = time.perf_counter()
    run.t_maps += time.perf_counter() - t
    arrays = gm.arrays()
    del gm
    if map_cache is not None:
        map_cache[key] = arrays
    return arrays


def _fuse_group(faces: FaceTexels, maps, tests: FusionTests, out: Accumulators, counts, grp,
                run: _Run):
    """One view group's maps fused into the accumulators, FACE_CHUNK faces a kernel call
    (one step each); its counters summed into ``counts`` rows ``grp``."""
    va, off, pixels, emap = maps
    views = ViewMaps(va["view_R"], va["view_C"], va["view_f"], va["view_wh"], va["view_cam"],
                     off, pixels, emap)
    lenses = Lenses(va["cam_kind"], va["cam_meta"], va["cam_table"], va["cam_poly"])
    n_blocks = 4 * thread_count()
    t = time.perf_counter()
    for c0 in range(0, len(faces.start), FACE_CHUNK):
        cnt = np.zeros((n_blocks, len(grp), N_COUNTERS), np.int64)
        fuse_faces(FaceTexels(*(a[c0:c0 + FACE_CHUNK] for a in faces[:5]), faces.xyz),
                   views, lenses, tests, out._replace(counters=cnt))
        counts[grp] += cnt.sum(axis=0)
        counts[grp, 0] = counts[grp, 1:].sum(axis=1)   # candidates: all outcomes
        run.t_kernel += time.perf_counter() - t
        yield run.step()
        t = time.perf_counter()


def _fusion(out: Accumulators, counts, texels, params, g_ref, run: _Run, n_groups, spare):
    """The Fusion from the accumulators, in the surface's texel order (``texels``: the
    texel of each visiting position, None when they are the same)."""
    stats = [ViewStats() for _ in range(len(counts))]
    for k, st in enumerate(stats):
        st.candidates = int(counts[k, 0])
        st.used = int(counts[k, 1])
        st.rejected = {r: int(counts[k, 2 + j]) for j, r in enumerate(REASONS)}
    # float64 sums: the spread sum(w T^2)/sum(w) - mean^2 keeps ~1e-12 degC here
    res = finish(out.acc, out.best, out.best_view, out.med,
                 ("weighted", "best", "median").index(params.blend))
    del out
    if texels is not None:     # back to the surface's texel order
        res[:, texels] = res.copy()
    T_out, n, std, bv, angle, gsd, dist = res
    return Fusion(T=T_out, n=n, std=std, best=bv, angle=angle, gsd=gsd, distance=dist,
                  stats=stats, g_ref=g_ref,
                  timings={"visibility (depth maps)": run.t_maps,
                           "sampling and fusion": run.t_kernel},
                  view_groups=n_groups, spare=spare)
