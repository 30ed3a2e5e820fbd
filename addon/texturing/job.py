"""The thermal texturing job: radiometric images + cameras + mesh -> temperature.exr + report.

Stages (each timed in the report): match images, read rasters, atlas, harmonisation (opt-in:
per-image offsets from the overlaps, addon.texturing.harmonise), texel rasterisation,
projection and fusion (visibility, sampling, fusion), gutter fill, EXR writing. No bpy; the
Blender operator and the batch script call ``run`` and build the scene from its result.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .. import __version__
from ..background import drain, relay
from ..cameras.network import CameraNetwork
from ..cameras.rig import exif_time
from ..compute.parallel import thread_count
from ..errors import SurveyError
from ..formats.exr import write_exr
from ..geometry import face_areas
from ..images.files import find_image, match_radiometric
from ..images.masks import apply_mask
from ..outputs import check_new
from ..radiometry import rjpeg
from ..radiometry.rasters import read_radiometric
from ..raycast import RayCaster
from . import view_maps
from . import warmup as kernels
from .atlas import (
    TexelSurface,
    available_memory,
    gutter_fill,
    median_gsd,
    plan_tiles,
    rasterize,
    tile_faces,
    unwrap,
)
from .harmonise import (
    HarmoniseOptions,
    disagreement_warning,
    estimate,
    image_noise,
)
from .projection import (
    FORMULA,
    ProjectionParams,
    ViewStats,
    depth_map,
    fuse_steps,
    in_visit_order,
    reference_gsd,
    refresh_images,
    view_samples_steps,
)
from .raster import fill, put, scatter, scatter_take, viewer_channels
from .view_maps import MapPrefetch

CHANNELS = ("T", "n", "std", "best", "angle", "gsd", "distance")  # plus the viewer "Y", "A"
NO_DATA_Y = -273.15  # degC in the viewer channel Y where T is NaN (and A = 0)


@dataclass
class TexturingOptions:
    """What the user chose (units: metres, °C, degrees)."""

    units: str | None = None
    scale: float | None = None
    offset: float | None = None
    valid_range: tuple = (None, None)
    mask_dir: str | None = None
    image_mask: object | None = None    # addon.images.masks.MaskSpec, applied before projection
    texture_size: int | None = None
    texel_size: float | None = None
    padding: int = 2
    existing_uv: np.ndarray | None = None   # (F, 3, 2) per-corner UVs, glTF convention
    params: ProjectionParams = field(default_factory=ProjectionParams)
    tile_rows: int | None = None   # fuse in tiles of this many atlas rows (default: when the
    #                                atlas does not fit in memory whole,
    # addon.texturing.atlas.plan_tiles)
    harmonise: HarmoniseOptions | None = None   # per-image offsets before fusion (opt-in)
    dji_sdk: str | None = None          # DJI Thermal SDK folder (DJI R-JPEGs)
    model_distance: bool = True         # FLIR R-JPEGs: the air path per pixel from the mesh


@dataclass
class TexturingResult:
    """``surface`` / ``fusion``: the texels and their per-texel results; None when the atlas
    was fused in tiles (too large to hold whole): then only the images in ``channels``."""

    atlas: object
    surface: object
    fusion: object
    channels: dict
    report: dict
    view_keys: list
    attributes: dict = field(default_factory=dict)
    images: dict = field(default_factory=dict)   # view key -> (H, W) °C the projection used


def _project(surface, views, images, caster, params, g_ref=None, cache=None, tile=(0, 1),
             prefetch=None):
    steps = fuse_steps(surface, views, images, caster, params, g_ref=g_ref, map_cache=cache,
                       prefetch=prefetch)
    ti, nt = tile
    if nt == 1:
        return (yield from relay(steps, lambda kn: ("project", *kn)))
    # progress over all tiles, in thousandths
    return (yield from relay(steps, lambda kn: ("project", int(1000 * (ti + kn[0] / max(kn[1], 1))),
                                                1000 * nt)))


def _mask_for(mask_dir, view):
    if not mask_dir:
        return None

    return find_image(mask_dir, view.name)


def run(network: CameraNetwork, V: np.ndarray, F: np.ndarray, image_dir: str,
        options: TexturingOptions | None = None, exr_path: str | None = None,
        overwrite: bool = False, log=None, progress=None,
        prepare: bool = True) -> TexturingResult:
    """Texture mesh (V, F) (survey frame, metres) from the survey's radiometric images in
    image_dir; write exr_path when given. Raises SurveyError for bad input. ``progress(k, n)``
    after each projected view; returning True cancels (KeyboardInterrupt). ``prepare``: see
    run_steps."""
    steps = run_steps(network, V, F, image_dir, options, exr_path, overwrite, log, prepare)
    return drain(steps, None if progress is None else
                 lambda s: s[0] == "project" and progress(s[1], s[2]))


@contextlib.contextmanager
def _no_huge_page_stalls():
    """numpy asks Linux for transparent huge pages on large arrays (madvise). Where the
    kernel then compacts memory synchronously (THP defrag "madvise", the common default)
    and the page cache is full, first touches of fresh arrays stalled for 1-3 ms per MB
    here (a 393 MB map buffer: 2.4 s); with normal pages 0.4 ms/MB, and the fusion kernel
    ran no slower. Off while a job runs, restored after (numpy's private switch; nothing
    happens where it is missing)."""
    try:
        from numpy.core import multiarray as ma
    except ImportError:             # numpy 2
        from numpy._core import multiarray as ma
    switch = getattr(ma, "_set_madvise_hugepage", None)
    old = switch(False) if switch is not None else None
    try:
        yield
    finally:
        if switch is not None:
            switch(old)


def memory_for_texels(views, params, available: int | None = None) -> int | None:
    """Memory (bytes) left for the atlas's texels once the views' maps are held: the
    available memory (addon.texturing.atlas.available_memory by default; None: unknown) less one
    group of maps, addon.texturing.view_maps.MAP_BUDGET at most (median fusion: all of them)."""
    if available is None:
        available = available_memory()
        if available is None:
            return None
    maps = sum(v.camera.width * v.camera.height for v in views) * view_maps.MAP_PIXEL_BYTES
    if params.blend != "median":
        maps = min(maps, view_maps.MAP_BUDGET)
    return max(int(available) - int(maps), 0)


def _texture_images(H, W, fills, spare=()):
    """The (H, W) output images: float32 channels (CHANNELS, filled with ``fills``),
    ``covered`` (bool, False) and ``chart`` (int32, -1). Carved from ``spare`` (arrays
    whose memory fusion no longer needs, Fusion.spare) when they hold them all: that memory
    is paged in already, while the first touch of a fresh 4096² image costs 0.1-1.7 s for
    the seven channels (docs/benchmarks.md's machine). Otherwise new arrays, filled in parallel."""
    specs = [(name, np.float32, fills[name]) for name in CHANNELS]
    specs += [("covered", np.bool_, False), ("chart", np.int32, -1)]
    pools = [np.ascontiguousarray(b).reshape(-1).view(np.uint8) for b in spare
             if isinstance(b, np.ndarray) and b.flags.c_contiguous and b.flags.writeable]
    out, used = {}, [0] * len(pools)
    for name, dtype, _ in specs:
        nbytes = H * W * np.dtype(dtype).itemsize
        for i, pool in enumerate(pools):
            at = -(-used[i] // 64) * 64          # 64-byte aligned, as numpy allocates
            if at + nbytes <= pool.size:
                out[name] = pool[at:at + nbytes].view(dtype).reshape(H, W)
                used[i] = at + nbytes
                break
        else:
            out = None
            break
    if out is None:
        out = {name: np.empty((H, W), dtype) for name, dtype, _ in specs}
    for name, dtype, value in specs:
        fill(out[name].reshape(-1), dtype(value))
    return {name: out[name] for name in CHANNELS}, out["covered"], out["chart"]


def _trim_heap() -> None:
    """Hands freed heap memory back to the system (glibc's malloc_trim; nothing elsewhere).
    Between stages, glibc kept ~200 MB of freed medium-sized arrays here (numba's and
    numpy's temporaries), which then added to the next stage's peak."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):      # not glibc (musl)
        pass


def run_steps(network: CameraNetwork, V: np.ndarray, F: np.ndarray, image_dir: str,
              options: TexturingOptions | None = None, exr_path: str | None = None,
              overwrite: bool = False, log=None, prepare: bool = True):
    """Generator form of run: yields (stage, done, total) and returns the TexturingResult.
    The first job of an installation starts by compiling the kernels (prepare_kernels;
    stage addon.texturing.warmup.PREPARING), once its input has been checked; ``prepare=False``
    leaves them to compile where they are first used."""
    with _no_huge_page_stalls():
        jobs: list = []             # background work to stop if the job ends early
        try:
            return (yield from _run_steps(network, V, F, image_dir, options, exr_path,
                                          overwrite, log, jobs, prepare))
        finally:
            for job in jobs:
                job.stop()


def prepare_kernels(log=None) -> float:
    """Compiles (or loads from numba's disk cache) every kernel the pipeline uses, by
    projecting addon.texturing.warmup.tiny_survey; returns the seconds it took. See
    addon.texturing.warmup."""
    t = time.perf_counter()
    for _ in prepare_kernels_steps(log):
        pass
    return time.perf_counter() - t


def prepare_kernels_steps(log=None, helper: bool = True):
    """prepare_kernels as a generator of (addon.texturing.warmup.PREPARING, done, total) steps.

    This process projects the tiny pinhole survey (addon.texturing.warmup.tiny_survey), which
    compiles every kernel. With ``helper`` a child process projects the fisheye one at the
    same time, which compiles the same kernels but the depth-map rasteriser's: numba's
    compiler runs on one core, so on two cores the child's kernels are usually in the disk
    cache by the time this process reaches them, and it loads them instead (about a third
    less time). This process does not depend on the child: whatever the child has not
    cached yet, it compiles."""
    log = log or (lambda msg: None)
    t = time.perf_counter()
    log(f"{kernels.PREPARING} (about half a minute) ...")
    yield kernels.PREPARING, 0, 1
    child = None
    if helper and _cores() > 1:
        try:
            child = kernels.start_child(lens="fisheye")
        except OSError:               # no interpreter to start: this process does it all
            child = None
    try:
        for _ in _tiny_job_steps("pinhole"):
            yield kernels.PREPARING, 0, 1
    finally:
        if child is not None:         # (what it compiled this process has compiled too)
            kernels.end_child(child, kill=True)
    kernels.mark_ready()
    log(f"compiled kernels ready ({time.perf_counter() - t:.1f} s)")
    yield kernels.PREPARING, 1, 1


def prepare_lens_kernels(lens: str) -> float:
    """Projects addon.texturing.warmup.tiny_survey with this lens (compiling what it uses), without
    marking the kernels ready: the helper of prepare_kernels_steps. Returns seconds."""
    t = time.perf_counter()
    for _ in _tiny_job_steps(lens):
        pass
    return time.perf_counter() - t


def _tiny_job_steps(lens: str):

    with tempfile.TemporaryDirectory(prefix="thermal3d-kernels-") as d:
        net, V, F = kernels.tiny_survey(d, lens)
        yield from run_steps(net, V, F, d, TexturingOptions(),
                             exr_path=os.path.join(d, "temperature.exr"), prepare=False)


def _cores() -> int:
    return thread_count()


def _start_depth_maps(views, V, F, params):
    """addon.texturing.view_maps.MapPrefetch for these views, or None where the mesh is not one it
    can safely rasterise yet (its checks come later, with their messages)."""
    if not views or V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 \
            or len(V) == 0 or F.min() < 0 or F.max() >= len(V) or not np.isfinite(V).all():
        return None
    return MapPrefetch(views, V, F, params)


@dataclass
class _Job:
    """The state one texturing job passes from stage to stage (see _run_steps)."""

    network: CameraNetwork
    V: np.ndarray
    F: np.ndarray
    image_dir: str
    opt: TexturingOptions
    log: object
    match: object = None
    prefetch: object = None           # MapPrefetch: the depth maps on background threads
    views: list = field(default_factory=list)
    images: list = field(default_factory=list)
    per_image: dict = field(default_factory=dict)
    caster: object = None
    gsd_median: float = 0.0
    atlas: object = None
    tile_rows: int | None = None
    tiles: list = field(default_factory=list)
    channels: dict | None = None
    covered: np.ndarray | None = None
    chart: np.ndarray | None = None
    stats: list = field(default_factory=list)
    g_ref: float | None = None
    surface: object = None
    fusion: object = None
    timings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    survey_date: str | None = None
    map_cache: dict | None = None      # the views' maps, kept for fusion by harmonisation
    harmonisation: object = None       # addon.texturing.harmonise.Harmonisation


def _run_steps(network, V, F, image_dir, options, exr_path, overwrite, log, jobs, prepare):
    job = _Job(network, np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64),
               image_dir, options or TexturingOptions(), log or (lambda msg: None))
    t0 = time.perf_counter()
    _check_input(job, exr_path, overwrite)
    if prepare and not kernels.ready():
        t = time.perf_counter()
        yield from prepare_kernels_steps(job.log)
        job.timings["prepare kernels"] = time.perf_counter() - t
        t0 += job.timings["prepare kernels"]        # (the job's own stages start now)
    # the depth maps need only mesh and cameras: they are computed on a background thread
    # while the images are read and the atlas is made (single-threaded work, mostly)
    job.prefetch = _start_depth_maps([v for v in network.views if v.name in job.match.paths],
                                     job.V, job.F, job.opt.params)
    if job.prefetch is not None:
        jobs.append(job.prefetch)
    yield from _read_images(job, t0)
    _make_atlas(job)
    if job.opt.model_distance:
        _model_distances(job)
    if job.opt.harmonise is not None:
        yield from _harmonise(job)
    yield from _fuse_tiles(job)
    figures = _finish_channels(job)
    result = TexturingResult(job.atlas, job.surface, job.fusion, job.channels,
                             _report(job, figures), [v.key for v in job.views],
                             _exr_attributes(job.opt.params, job.views, job.survey_date,
                                             job.harmonisation),
                             images={v.key: img for v, img in zip(job.views, job.images)})
    if exr_path:
        t = time.perf_counter()
        write_temperature_exr(exr_path, result, overwrite=overwrite)
        job.timings["write exr"] = time.perf_counter() - t
    job.timings["total"] = time.perf_counter() - t0
    return result


def _check_input(job: _Job, exr_path, overwrite) -> None:
    """Refuses an empty mesh, an existing EXR and an image folder that matches no camera
    (SurveyError); job.match and the warnings on cameras or TIFFs left unmatched."""
    if job.F.size == 0:
        raise SurveyError("the mesh has no faces.", hint="Texture a surface mesh, not points.")
    if exr_path:
        check_new(exr_path, overwrite, folder=False)
    network = job.network
    match = job.match = match_radiometric(network, job.image_dir,
                                          jpeg=lambda p: rjpeg.probe(p).kind is not None)
    if not match.paths:
        raise SurveyError("no radiometric TIFF or JPEG in this folder matches a camera of the "
                          "survey "
                          f"({len(network.views)} cameras, e.g. '{network.views[0].name}').",
                          job.image_dir, hint="Give the folder with the survey's radiometric "
                                              "TIFFs (named like the images the survey used), "
                                              "or pass --no-project to import without "
                                              "projecting.")
    if match.missing:
        job.warnings.append(f"{len(match.missing)} cameras have no radiometric TIFF: "
                            + ", ".join(match.missing[:10])
                            + (" ..." if len(match.missing) > 10 else ""))
    if match.unused:
        job.warnings.append(f"{len(match.unused)} TIFFs match no camera: "
                            + ", ".join(os.path.basename(p) for p in match.unused[:10]))


def _finite_range(celsius) -> list:
    """[min, max] °C of an image's usable (finite) pixels, [None, None] when none is."""
    f = np.isfinite(celsius)
    return [float(celsius[f].min()), float(celsius[f].max())] if f.any() else [None, None]


def _read_images(job: _Job, t0: float):
    """Reads the matched rasters as °C (units, valid range, masks): job.views, job.images,
    job.per_image (the report's entry of each image); yields ("read", k, n)."""
    opt = job.opt
    for view in job.network.views:
        path = job.match.paths.get(view.name)
        if path is None:
            continue
        img = read_radiometric(path, units=opt.units, scale=opt.scale, offset=opt.offset,
                               valid_range=opt.valid_range,
                               mask_path=_mask_for(opt.mask_dir, view),
                               expected_size=(view.camera.width, view.camera.height),
                               dji_sdk=opt.dji_sdk)
        celsius, n_cut = (apply_mask(img.celsius, opt.image_mask)
                          if opt.image_mask is not None else (img.celsius, 0))
        job.views.append(view)
        job.images.append(celsius)
        it = img.interpretation
        job.per_image[view.key] = {
            "file": path, "units": it.units, "scale": it.scale, "offset": it.offset,
            "units_source": it.source, "units_detail": it.detail, "units_rule": it.rule,
            "units_parameters": getattr(it, "parameters", None),
            "masked_pixels": dict(img.n_masked),
            "image_mask": None if opt.image_mask is None
            else {**opt.image_mask.as_dict(), "removed_pixels": int(n_cut)},
            "valid_range_C": _finite_range(celsius) if n_cut else
            list(img.range_c() or (None, None)),
        }
        yield "read", len(job.views), len(job.network.views)
    job.survey_date = survey_date(job.per_image[v.key]["file"] for v in job.views)
    job.timings["read images"] = time.perf_counter() - t0
    job.log(f"read {len(job.views)} radiometric images ({job.timings['read images']:.1f} s)")


def _make_atlas(job: _Job) -> None:
    """The median GSD, the atlas at the chosen texel (or texture) size and its tiles:
    job.caster, job.gsd_median, job.atlas, job.tile_rows, job.tiles."""
    opt = job.opt
    t = time.perf_counter()
    n_hold = len(job.views) if opt.params.blend == "median" else 1
    avail = memory_for_texels(job.views, opt.params)
    if opt.texture_size:  # refuse before any long computation (tiles when only too big
        plan_tiles(opt.texture_size, opt.texture_size, n_views=n_hold,     # to fuse whole)
                   available=avail)
    # Embree's scene is built only if some view's depth map needs rays (its lens cannot
    # be rasterised): the median GSD comes from rasterised depths then too
    job.caster = RayCaster(job.V, job.F)
    if job.prefetch is not None:
        job.prefetch.wait_ready()   # it has made the face clusters median_gsd shares
    job.gsd_median, _ = median_gsd(CameraNetwork(job.views), job.V, job.F, caster=job.caster)
    texel = opt.texel_size if opt.texel_size else (None if opt.texture_size else job.gsd_median)
    atlas = job.atlas = unwrap(job.V, job.F,
                               texel_size=None if opt.existing_uv is not None else texel,
                               texture_size=opt.texture_size, padding=opt.padding,
                               existing_uv=opt.existing_uv)
    job.tile_rows = opt.tile_rows or plan_tiles(atlas.width, atlas.height, n_views=n_hold,
                                                available=avail)
    job.timings["atlas"] = time.perf_counter() - t
    job.log(f"atlas {atlas.width} x {atlas.height} texels, {atlas.texel_size * 1000:.1f} "
            f"mm/texel (median GSD {job.gsd_median * 1000:.1f} mm/px) "
            f"({job.timings['atlas']:.1f} s)")
    job.tiles = tile_faces(atlas, job.tile_rows) if job.tile_rows else [None]
    if len(job.tiles) > 1:
        job.log(f"fusing in {len(job.tiles)} tiles of {job.tile_rows} atlas rows")


#: Model distances (m) taken for a FLIR image's air path: a median outside is not a metric
#: survey frame (or not this image's scene), and the file's object distance is kept.
MODEL_DISTANCE_M = (0.05, 2000.0)


def _model_distances(job: _Job) -> None:
    """FLIR R-JPEGs converted again with each pixel's own camera-to-surface distance (the
    ray to the mesh, metres) for the atmospheric transmission, instead of the one object
    distance typed into the camera; pixels that see no surface keep the file's. The pixels
    left out at reading stay out. Recorded per image ("air_path")."""
    for k, view in enumerate(job.views):
        entry = job.per_image[view.key]
        if entry["units"] != "flir-rjpeg":
            continue
        img = rjpeg.read_flir(entry["file"])
        D = depth_map(view, job.caster)
        hit = np.isfinite(D)
        file_d = float(img.params.object_distance_m)
        med = float(np.median(D[hit])) if hit.any() else float("nan")
        record = {"source": "file", "file_object_distance_m": file_d,
                  "model_median_m": med if hit.any() else None,
                  "pixels_from_model": 0}
        if hit.any() and MODEL_DISTANCE_M[0] <= med <= MODEL_DISTANCE_M[1]:
            dist = np.where(hit, D, file_d)
            new = rjpeg.raw_to_celsius(img.raw, img.params, distance_m=dist)
            old = job.images[k]
            new = np.where(np.isnan(old), np.nan, new).astype(np.float32)
            change = np.abs(new - old)
            record.update(source="model", pixels_from_model=int(hit.sum()),
                          max_change_K=float(np.nanmax(change)) if np.isfinite(change).any()
                          else 0.0)
            job.images[k] = new
        entry["air_path"] = record


def _sample_surface(job: _Job, limit: int) -> tuple[TexelSurface, int]:
    """(about ``limit`` covered texels spread evenly over the atlas: every s-th texel of each
    tile, s from the mesh area in texels; the number of covered texels), for harmonisation.
    One tile's texels are held at a time."""
    area = float(face_areas(job.atlas.vertices, job.atlas.faces).sum())
    step = max(1, int(area / job.atlas.texel_size ** 2 // max(limit, 1)))
    picked, total = [], 0
    for faces in job.tiles:
        surf = rasterize(job.atlas, faces=faces)
        total += len(surf)
        picked.append(_Picked(surf, np.arange(0, len(surf), step)))
        del surf
    first = picked[0]

    def cat(name):
        arrays = [getattr(p, name) for p in picked]
        return None if any(a is None for a in arrays) else np.concatenate(arrays)
    return TexelSurface(first.width, first.height, cat("rows"), cat("cols"), cat("xyz"),
                        cat("texel_normal"), cat("face"), cat("bary"), first.area, 0, 0,
                        first.face_normals), total


class _Picked:
    """The per-texel arrays of a TexelSurface at texels ``idx`` (the rest let go)."""

    def __init__(self, surf, idx):
        self.width, self.height, self.area = surf.width, surf.height, surf.area
        self.face_normals = surf.face_normals
        for name in ("rows", "cols", "xyz", "texel_normal", "face", "bary"):
            a = getattr(surf, name)
            setattr(self, name, None if a is None else a[idx])


def _harmonise(job: _Job):
    """Per-image corrections from the overlaps (addon.texturing.harmonise) applied to
    job.images before fusion; the views' maps are kept (job.map_cache) for the fusion, with
    the harmonised images in them. Yields ("harmonise", k, n)."""
    t = time.perf_counter()
    opt = job.opt.harmonise
    names = [v.name for v in job.views]
    if opt.reference is not None:     # an image's name, key or file stem
        ref = next((v.name for v in job.views if opt.reference in (
            v.name, v.key, os.path.splitext(os.path.basename(v.name))[0])), opt.reference)
        opt = replace(opt, reference=ref)
        if ref not in names:
            raise SurveyError(f"the harmonisation reference '{opt.reference}' is not an "
                              "image of the survey.",
                              hint=f"Give an image name or file stem such as '{job.views[0].key}'.")
    surface, total = _sample_surface(job, opt.max_texels)
    job.map_cache = {}
    samples = yield from relay(
        view_samples_steps(surface, job.views, job.images, job.caster, job.opt.params,
                           map_cache=job.map_cache, prefetch=job.prefetch),
        lambda kn: ("harmonise", *kn))
    job.prefetch = None                       # its maps are in the cache now
    per_pixel = (job.gsd_median / job.atlas.texel_size) ** 2 * len(surface) / max(total, 1)
    h = job.harmonisation = estimate(samples, len(job.views), opt, names,
                                     texels_per_pixel=per_pixel)
    h.extra["texels_sampled"] = int(len(surface))
    job.images = [h.apply(k, img) for k, img in enumerate(job.images)]
    refresh_images(job.map_cache, job.views, job.images)
    for k, view in enumerate(job.views):
        e = {"offset_K": float(h.offsets[k]), "offset_std_K": float(h.offset_std[k])}
        if h.mode == "gains":
            e["gain"] = float(h.gains[k])
        job.per_image[view.key]["harmonisation"] = e
    job.timings["harmonisation"] = time.perf_counter() - t
    job.log(f"harmonised {len(job.views)} images ({h.mode}, {h.anchor}): views' spread "
            f"{h.rms_before:.2f} -> {h.rms_after:.2f} K rms over {h.texels} texels "
            f"({job.timings['harmonisation']:.1f} s)")


_FILLS = {"T": np.nan, "n": 0.0, "std": np.nan, "best": -1.0, "angle": np.nan,
          "gsd": np.nan, "distance": np.nan}     # each channel where no texel is


def _fuse_tiles(job: _Job):
    """Texels, projection and fusion of the whole atlas or tile by tile, into full-size
    images (job.channels, job.covered, job.chart, allocated after the first tile's fusion,
    at the peak); per-view statistics into job.stats. Yields the projection's steps."""
    tiles = job.tiles
    job.stats = [ViewStats() for _ in job.views]
    job.g_ref = None if len(tiles) == 1 else reference_gsd(job.views, job.atlas.vertices)
    cache = job.map_cache if job.map_cache is not None else ({} if len(tiles) > 1 else None)
    t_rast = t_proj = 0.0
    parts: dict = {}
    for ti, faces in enumerate(tiles):
        t = time.perf_counter()
        if job.prefetch is not None and ti == 0:
            job.prefetch.yield_cores()         # the rasteriser and fusion run in parallel
        # in the order fusion visits the texels: its work arrays are then streams, and no
        # copy of the positions is made
        surface = in_visit_order(rasterize(job.atlas, faces=faces))
        _trim_heap()
        t_rast += time.perf_counter() - t
        t = time.perf_counter()
        fusion = yield from _project(surface, job.views, job.images, job.caster, job.opt.params,
                                     job.g_ref, cache, (ti, len(tiles)),
                                     job.prefetch if ti == 0 else None)
        t_proj += time.perf_counter() - t
        for k, v in fusion.timings.items():
            parts[k] = parts.get(k, 0.0) + v
        _add_tile(job, surface, fusion)
        if fusion.view_groups > 1 and job.opt.params.max_views and ti == 0:
            job.warnings.append(f"the views were fused in {fusion.view_groups} groups "
                                f"(memory): each group contributed up to "
                                f"{job.opt.params.max_views} views per texel (--max-views), "
                                "so a texel may use more in all")
        job.surface, job.fusion = (None, None) if len(tiles) > 1 else (surface, fusion)
        del surface, fusion
    del cache
    job.map_cache = None
    job.timings["texel rasterisation"] = t_rast
    job.timings["projection and fusion"] = t_proj
    for k, v in parts.items():      # its parts
        job.timings["projection: " + k] = v
    job.log(f"projected {len(job.views)} views ({job.timings['projection and fusion']:.1f} s)")


def _add_tile(job: _Job, surface, fusion) -> None:
    """One tile's fusion scattered into the output images, its view statistics summed."""
    for st, fs in zip(job.stats, fusion.stats):
        st.candidates += fs.candidates
        st.used += fs.used
        for r, c in fs.rejected.items():
            st.rejected[r] += c
    H, W = job.atlas.height, job.atlas.width
    # linear texel indices: a 1-D scatter is twice as fast as a (rows, cols) one
    lin = surface.rows.astype(np.int64) * W + surface.cols
    if job.channels is None:
        job.channels, job.covered, job.chart = _texture_images(H, W, _FILLS, fusion.spare)
    fusion.spare = ()
    for name in CHANNELS:
        scatter(lin, getattr(fusion, name), job.channels[name].reshape(-1))
    put(lin, True, job.covered.reshape(-1))
    scatter_take(lin, surface.face, job.atlas.chart.astype(np.int32, copy=False),
                 job.chart.reshape(-1))
    job.g_ref = fusion.g_ref


def _finish_channels(job: _Job) -> dict:
    """The report's figures from the images (the same whole or tiled), then the gutter fill
    of T and the viewer channels Y, A; returns the figures."""
    t = time.perf_counter()
    channels = job.channels
    seen = channels["n"] > 0
    n_seen = int(seen.sum())
    figures = {
        "texels": int(job.covered.sum()), "seen": n_seen,
        "t_min": float(np.min(channels["T"], where=seen, initial=np.inf)) if n_seen else None,
        "t_max": float(np.max(channels["T"], where=seen, initial=-np.inf)) if n_seen else None,
        "mean_n": float(channels["n"].sum(dtype=np.float64) / n_seen) if n_seen else 0.0,
    }
    angles = channels["angle"][seen]
    angles = angles[np.isfinite(angles)]
    figures["median_angle"] = float(np.median(angles, overwrite_input=True)) if len(angles) \
        else None
    del seen, angles
    figures["area"] = float(face_areas(job.atlas.vertices, job.atlas.faces).sum())
    # gutter texels (outside every face) take their chart's nearest value, so that filtering
    # never reads NaN at chart borders; covered texels keep exactly what fusion computed
    channels["T"] = gutter_fill(channels["T"], job.covered, job.chart)
    job.chart = None
    # Y, A: what image viewers (Blender, OpenCV) read as a grey image with alpha: T where it
    # is known (A = 1), NO_DATA_Y with A = 0 elsewhere, so that shaders never meet NaN
    T = np.ascontiguousarray(channels["T"], dtype=np.float32)
    Y, A = np.empty_like(T), np.empty_like(T)
    viewer_channels(T.reshape(-1), np.float32(NO_DATA_Y), Y.reshape(-1), A.reshape(-1))
    channels["Y"], channels["A"] = Y, A
    job.timings["gutter"] = time.perf_counter() - t
    return figures


def _report(job: _Job, figures: dict) -> dict:
    """report.json's texturing part; SurveyError when no image sees the mesh."""
    opt, atlas, n_seen = job.opt, job.atlas, figures["seen"]
    report = {
        "software": f"Thermal 3D {__version__}",
        "units": "degC",
        "fusion": {"mode": opt.params.blend, "formula": FORMULA,
                   "parameters": opt.params.as_dict(), "g_ref_m_per_px": job.g_ref},
        "atlas": {"width": atlas.width, "height": atlas.height,
                  "texel_size_m": atlas.texel_size, "median_gsd_m": job.gsd_median,
                  "padding": atlas.padding, "tiles": len(job.tiles),
                  "tile_rows": job.tile_rows},
        "coverage": {"texels": figures["texels"], "texels_seen": n_seen,
                     "fraction": n_seen / max(figures["texels"], 1),
                     "area_m2": figures["area"],
                     "temperature_min_C": figures["t_min"],
                     "temperature_max_C": figures["t_max"],
                     "mean_views_per_texel": figures["mean_n"]},
        "images": {},
        "survey_date": job.survey_date,
        "warnings": job.warnings,
        "timings_s": job.timings,
    }
    for k, (view, st) in enumerate(zip(job.views, job.stats)):
        entry = job.per_image[view.key]
        entry.update(index=k, candidates=st.candidates, used=st.used, rejected=st.rejected)
        report["images"][view.key] = entry
    for name in job.match.missing:
        report["images"][job.network.view(name).key] = {
            "file": None, "used": 0, "rejected": {"no radiometric TIFF": 1}}
    if n_seen == 0:
        raise SurveyError("no image sees the mesh: the cameras and the mesh do not overlap "
                          "(check that they are in the same frame and units).", job.image_dir,
                          hint="Import the mesh the survey was computed with, in the cameras' "
                               "frame; nothing was written.")
    if figures["median_angle"] is not None:
        report["coverage"]["median_best_angle_deg"] = figures["median_angle"]
    report["harmonisation"] = None if job.harmonisation is None else \
        job.harmonisation.report([v.key for v in job.views])
    if job.harmonisation is None and len(job.views) > 1:
        noise = float(np.nanmedian([image_noise(img) for img in job.images]))
        warning = disagreement_warning(job.channels["std"], job.channels["n"], noise)
        if warning:
            job.warnings.append(warning)
    return report


def survey_date(paths) -> str | None:
    """The survey's date: the earliest capture time (EXIF DateTimeOriginal, else DateTime;
    ISO 8601, with the UTC offset where the file records one) of the images at ``paths``;
    None when none records one. Offset-aware and naive times are not compared with each
    other: the aware ones win."""
    times = []
    for path in paths:
        try:
            times.append(exif_time(path))
        except SurveyError:      # no (readable) capture time in this file
            continue
    aware = [t for t in times if t.tzinfo is not None]
    times = aware or times
    return min(times).isoformat() if times else None


def _exr_attributes(params: ProjectionParams, views, date: str | None = None,
                    harmonisation=None) -> dict:
    """temperature.exr's header: units, fusion, parameters, source images, channels, the
    survey date (thermal3d:survey_date) where the images record one, and whether and how the
    images were harmonised (thermal3d:harmonisation: "none", or the mode, anchor, pivot and
    per-image corrections as JSON)."""
    extra = {"thermal3d:survey_date": date} if date else {}
    h = harmonisation
    extra["thermal3d:harmonisation"] = "none" if h is None else json.dumps({
        "mode": h.mode, "anchor": h.anchor, "pivot_C": h.pivot_C,
        "model": h.report([])["model"],
        "offsets_K": {v.key: float(o) for v, o in zip(views, h.offsets)},
        **({"gains": {v.key: float(g) for v, g in zip(views, h.gains)}}
           if h.mode == "gains" else {})})
    return {
        "thermal3d:units": "degC",
        "thermal3d:fusion": params.blend,
        "thermal3d:formula": FORMULA,
        "thermal3d:parameters": json.dumps(params.as_dict()),
        "thermal3d:images": json.dumps([v.key for v in views]),
        "thermal3d:channels": "T degC (NaN = unseen); n views used; std degC; best = index "
                              "into thermal3d:images (-1 = none); angle deg of best view; "
                              "gsd m/px of best view; distance m from best view; Y = T for "
                              "image viewers with -273.15 and A = 0 where T is NaN",
        "thermal3d:rows": "top-down, as glTF TEXCOORD addresses the image",
        "thermal3d:software": f"Thermal 3D {__version__}",
        **extra,
    }


def texel_image(result: TexturingResult, values: np.ndarray, gutter: bool = True) -> np.ndarray:
    """(H, W) float32 image of per-texel values (K,) in the atlas layout, NaN elsewhere; with
    ``gutter`` the chart gutters are filled as for T."""
    a, s = result.atlas, result.surface
    img = np.full((a.height, a.width), np.nan, np.float32)
    img[s.rows, s.cols] = values
    if gutter:
        covered = np.zeros(img.shape, bool)
        covered[s.rows, s.cols] = True
        chart = np.full(img.shape, -1, np.int64)
        chart[s.rows, s.cols] = a.chart[s.face]
        img = gutter_fill(img, covered, chart)
    return img


def write_temperature_exr(path: str, result: TexturingResult, extra_channels=None,
                          extra_attributes=None, overwrite: bool = False) -> str:
    """temperature.exr: the result's channels (plus e.g. T_corrected) and header."""
    channels = dict(result.channels)
    channels.update(extra_channels or {})
    attrs = dict(result.attributes)
    attrs.update(extra_attributes or {})
    return write_exr(path, channels, attrs, overwrite=overwrite)
