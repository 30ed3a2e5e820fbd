"""The survey report's Blender part, shared by the batch (--report) and *Survey Report*:
views of a thermal object rendered headless with Blender itself (Cycles on the CPU, a few
samples, the Standard view transform, so the unlit palette reaches the PNG as the legend
draws it: display_scene.use_thermal_view), from the survey cameras that saw most of the
surface and from an overall camera framing the model; then the report written from them by
the engine (addon.delivery.report). The scene is left as it was: its camera, render settings,
colour management and what is hidden from rendering are restored afterwards.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import time

import bpy
import mathutils
import numpy as np

from ..addon.outputs import check_new
from .display_scene import use_thermal_view
from .survey_scene import PROP, apply_camera_resolution, survey_cameras

#: the renders' width in pixels and Cycles samples per pixel (the palette is unlit: a few
#: samples only smooth the edges)
RENDER_WIDTH = 960
SAMPLES = 8
#: the overall camera's field of view across its wider side (degrees) and its tilt toward
#: the survey cameras' up direction
OVERALL_FOV_DEG = 50.0
OVERALL_TILT_DEG = 20.0
RENDERED_TYPES = {"MESH", "CURVE", "CURVES", "SURFACE", "META", "FONT", "VOLUME",
                  "POINTCLOUD", "GPENCIL", "GREASEPENCIL"}


def cameras_of(obj) -> list:
    """The survey cameras of the collections a thermal object is in."""
    seen, out = set(), []
    for coll in obj.users_collection:
        for cam in survey_cameras(coll):
            if cam.name not in seen:
                seen.add(cam.name)
                out.append(cam)
    return out


def camera_key(cam) -> str:
    """The report's name of a survey camera's image (its object's name, as imported)."""
    return cam.name


def _forward(cam) -> np.ndarray:
    m = np.array(cam.matrix_world, np.float64)
    f = -m[:3, 2]
    return f / (np.linalg.norm(f) or 1.0)


def pick_cameras(cameras, report_images: dict | None, n: int = 2,
                 min_angle_deg: float = 45.0) -> list:
    """Up to ``n`` survey cameras: the one whose image was used at the most texels
    (report.json "images" ... "used"), then the next best looking at least
    ``min_angle_deg`` away from those picked (other sides of the model), then any."""
    images = report_images or {}

    def used(cam):
        e = images.get(camera_key(cam)) or images.get(
            os.path.splitext(str(cam.data[PROP].get("image_name", "")))[0]) or {}
        return int(e.get("used") or 0)

    ranked = sorted(cameras, key=lambda c: (-used(c), c.name))
    if images:
        ranked = [c for c in ranked if used(c) > 0] or ranked
    picked = []
    cos_min = math.cos(math.radians(min_angle_deg))
    for c in ranked:
        if len(picked) >= n:
            break
        if all(float(_forward(c) @ _forward(p)) < cos_min for p in picked):
            picked.append(c)
    for c in ranked:
        if len(picked) >= n:
            break
        if c not in picked:
            picked.append(c)
    return picked


def overall_pose(obj, cameras, aspect: float, fov_deg: float = OVERALL_FOV_DEG):
    """(4 x 4 world matrix, clip start, clip end) of a camera that frames the whole object
    from the side the survey cameras stood on (their mean position), tilted toward their
    mean up direction; the frame's up is theirs too (a survey's frame need not have +Z up)."""
    M = np.array(obj.matrix_world, np.float64)
    box = np.array([M[:3, :3] @ np.array(c) + M[:3, 3] for c in obj.bound_box])
    centre = (box.min(0) + box.max(0)) / 2
    radius = max(float(np.linalg.norm(box.max(0) - box.min(0))) / 2, 1e-3)
    up = np.array([0.0, 0.0, 1.0])
    back = np.array([0.3, -1.0, 0.5])
    if cameras:
        ups = np.array([np.array(c.matrix_world, np.float64)[:3, 1] for c in cameras])
        up = ups.mean(0)
        eyes = np.array([np.array(c.matrix_world.translation) for c in cameras])
        back = eyes.mean(0) - centre
        if np.linalg.norm(back) < 0.2 * radius:    # cameras all around: the first one's side
            back = eyes[0] - centre
    up = up / (np.linalg.norm(up) or 1.0)
    back = back - up * float(back @ up)             # level, then tilted up
    if np.linalg.norm(back) < 1e-9:
        back = np.cross(up, [1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.cross(up, [0, 1.0, 0])
    back = back / np.linalg.norm(back)
    t = math.radians(OVERALL_TILT_DEG)
    back = math.cos(t) * back + math.sin(t) * up
    f = -back
    right = np.cross(f, up)
    right /= np.linalg.norm(right) or 1.0
    true_up = np.cross(right, f)
    # the nearest distance from the centre at which every corner of the box is in the frame
    th = math.tan(math.radians(fov_deg) / 2)
    tv = th / aspect
    rel = box - centre
    x, y, z = rel @ right, rel @ true_up, rel @ f          # z: toward the model
    dist = float(max(np.max(np.abs(x) / th - z), np.max(np.abs(y) / tv - z))) * 1.08
    dist = max(dist, radius * 1.05)
    eye = centre + back * dist
    W = np.eye(4)
    W[:3, 0], W[:3, 1], W[:3, 2], W[:3, 3] = right, true_up, -f, eye
    return W, max(dist - 2 * radius, dist * 1e-3), dist + 2 * radius


@contextlib.contextmanager
def _kept(scene, keep):
    """Every render setting changed inside, and what is hidden from rendering (everything
    but ``keep``), restored afterwards."""
    r, cy, vs = scene.render, scene.cycles, scene.view_settings
    saved = []
    for owner, names in ((r, ("engine", "resolution_x", "resolution_y",
                              "resolution_percentage", "pixel_aspect_x", "pixel_aspect_y",
                              "film_transparent", "filepath", "use_border",
                              "use_compositing", "use_sequencer")),
                         (r.image_settings, ("file_format", "color_mode", "color_depth")),
                         (cy, ("device", "samples", "use_denoising", "use_adaptive_sampling")),
                         (vs, ("view_transform", "look", "exposure", "gamma",
                               "use_curve_mapping")), (scene, ("camera",))):
        for n in names:
            if hasattr(owner, n):
                saved.append((owner, n, getattr(owner, n)))
    was = scene.get("thermal3d_view_was")
    hidden = [(o, o.hide_render) for o in scene.objects
              if o.type in RENDERED_TYPES and o not in keep]
    try:
        for o, _ in hidden:
            o.hide_render = True
        yield
    finally:
        for o, h in hidden:
            with contextlib.suppress(ReferenceError):
                o.hide_render = h
        for owner, n, v in saved:
            with contextlib.suppress(AttributeError, TypeError, ReferenceError):
                setattr(owner, n, v)
        if was is None:
            scene.pop("thermal3d_view_was", None)
        else:
            scene["thermal3d_view_was"] = was


def _render_to(scene, path: str, samples: int) -> None:
    r = scene.render
    r.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(samples)
    scene.cycles.use_denoising = False
    if hasattr(scene.cycles, "use_adaptive_sampling"):
        scene.cycles.use_adaptive_sampling = False
    r.film_transparent = True
    for n in ("use_border", "use_compositing", "use_sequencer"):
        if hasattr(r, n):
            setattr(r, n, False)
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGBA"
    r.image_settings.color_depth = "8"
    r.filepath = path
    use_thermal_view(scene)
    bpy.ops.render.render(write_still=True, scene=scene.name)


def render_views(scene, obj, folder: str, report: dict | None = None, n_cameras: int = 2,
                 overall: bool = True, width: int = RENDER_WIDTH,
                 samples: int = SAMPLES) -> list:
    """PNG renders of the thermal object ``obj`` into ``folder``: the overall view (when
    ``overall``) and ``n_cameras`` survey cameras (pick_cameras); [report.View]."""
    from ..addon.delivery import report as report_engine  # ReportLab: only when asked for

    cams = cameras_of(obj)
    views = []
    with _kept(scene, {obj}):
        if overall:
            aspect = 4 / 3
            data = bpy.data.cameras.new("thermal3d report camera")
            data.sensor_fit = "HORIZONTAL"
            data.angle = math.radians(OVERALL_FOV_DEG)
            cam = bpy.data.objects.new("thermal3d report camera", data)
            scene.collection.objects.link(cam)
            try:
                W, data.clip_start, data.clip_end = overall_pose(obj, cams, aspect)
                cam.matrix_world = mathutils.Matrix(W.tolist())
                scene.camera = cam
                r = scene.render
                r.resolution_x, r.resolution_y = int(width), int(round(width / aspect))
                r.resolution_percentage = 100
                r.pixel_aspect_x = r.pixel_aspect_y = 1.0
                path = os.path.join(folder, "view_overall.png")
                _render_to(scene, path, samples)
                views.append(report_engine.View(path, "overall", "", samples, _engine_note(
                    samples)))
            finally:
                bpy.data.objects.remove(cam)
                bpy.data.cameras.remove(data)
        for i, cam in enumerate(pick_cameras(cams, (report or {}).get("images"), n_cameras)):
            scene.camera = cam
            if not apply_camera_resolution(scene, cam):
                continue
            r = scene.render
            r.resolution_percentage = max(1, int(round(100 * width / r.resolution_x)))
            path = os.path.join(folder, f"view_camera_{i + 1}.png")
            _render_to(scene, path, samples)
            views.append(report_engine.View(path, "camera", camera_key(cam), samples,
                                            _engine_note(samples)))
    return views


def _engine_note(samples: int) -> str:
    return f"Blender {bpy.app.version_string} Cycles, {samples} samples"


def write_survey_report(scene, obj, report: dict, files: dict, network, out_dir: str,
                        name: str = "", page: str = "a4", overwrite: bool = False,
                        hint: str | None = None, n_cameras: int = 2, overall: bool = True,
                        width: int = RENDER_WIDTH, samples: int = SAMPLES,
                        rules=None) -> dict:
    """report.html and report.pdf of ``report`` (report.json as a dict) in ``out_dir``, with
    views of ``obj`` rendered for it and the legend of ``rules`` (the ColourRules the model
    shows); refused before any rendering when one exists and not ``overwrite``. Returns the
    record report.json keeps ("survey_report"): the files, the page, the views, their sizes
    and the time taken."""
    from ..addon.delivery import report as report_engine  # ReportLab: only when asked for

    for f in report_engine.FILES:
        check_new(os.path.join(out_dir, f), overwrite, "the report",
                  **({"hint": hint} if hint else {}))
    if page not in report_engine.PAGES:
        raise ValueError(f"page {page!r}: a4 or letter")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="thermal3d-report-") as tmp:
        views = render_views(scene, obj, tmp, report, n_cameras, overall, width, samples)
        t1 = time.perf_counter()
        doc = report_engine.compose(report, files, views, network, name=name,
                                    legend=rules.legend_kwargs() if rules is not None else None)
        out = report_engine.write_report(out_dir, doc, page, overwrite, hint)
    t2 = time.perf_counter()
    return {"html": out["html"], "pdf": out["pdf"], "page": page,
            "views": [{"kind": v.kind, "camera": v.camera or None} for v in views],
            "render": {"engine": "CYCLES", "device": "CPU", "samples": int(samples),
                       "width": int(width), "view_transform": "Standard"},
            "pdf_bytes": out["pdf_bytes"], "html_bytes": out["html_bytes"],
            "timings_s": {"render views": t1 - t0, "compose and write": t2 - t1}}
