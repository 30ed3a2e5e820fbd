"""Scene <-> engine for thermograms: a survey camera's radiometric image as temperatures, the
measurements on it (Object.thermal3d_thermogram, operators.properties) and their link to the
model (addon.inspection.measurements).

Where a camera's radiometric image is found (``thermogram_source``), first that wins:

1. the projection's report.json beside the temperature.exr of a thermal object of the
   camera's survey: the file that camera's view was projected from, read with the units
   recorded for it (as the Validation Report reads them);
2. the camera's background image: the file found in the image folder when the survey was
   imported (its ``thermal3d_source``);
3. the survey's image folder (the import's), by the view's image name.

The temperatures are kept in the .blend as a packed Non-Color float image (°C, no-data
pixels with alpha 0, thermal_scene.float_image), so readouts are exact after a reload; the
shown image is their colours in the Display settings' palette, range, bands and alarms
(display_scene.scene_rules, read only). The 3D link uses the survey's thermal object (its
atlas mesh, the temperatures it shows, temperature.exr's ``n``), else the survey's other
meshes for the geometry alone.
"""

from __future__ import annotations

import json
import math
import os
import uuid

import bpy
import numpy as np

from ..addon.display.palettes import colorize_ex, percentile_range
from ..addon.display.units import from_celsius, unit_label
from ..addon.errors import SurveyError
from ..addon.images.files import find_image
from ..addon.inspection import measurements as ms
from ..addon.inspection.validation import ValidationParams
from ..addon.raycast import RayCaster
from . import survey_scene, thermal_scene
from .display_scene import display_unit, scene_rules, thermal_materials

#: the measurement point empties' record of the cameras that see them (JSON)
SIGHTINGS_PROP = "thermal3d_sightings"
KEY_PROP = "thermal3d_key"
CAMERA_PROP = "thermal3d_thermogram_of"
PREFIX = {"SPOT": "Sp", "BOX": "Bx", "ELLIPSE": "El", "LINE": "Li"}
_cache: dict = {}


# --------------------------------------------------------------------------- cameras

def is_survey_camera(obj) -> bool:
    return obj is not None and obj.type == "CAMERA" and survey_scene.PROP in obj.data


def survey_of(obj):
    """The survey collection that holds an object (a camera or a thermal object)."""
    for c in bpy.data.collections:
        if survey_scene.SURVEY_PROP in c and obj.name in c.all_objects:
            return c
    return None


def thermal_object_of(survey, prefer=None):
    """The survey's thermal texture object (``prefer`` when it is one of them), or None."""
    if survey is None:
        return None
    objs = [o for o in survey.all_objects if o.type == "MESH" and "thermal3d_atlas" in o.data]
    if prefer is not None and prefer in objs:
        return prefer
    return objs[0] if objs else None


def camera_of_image(image):
    """The survey camera whose thermogram (shown or temperatures) ``image`` is, or None."""
    if image is None:
        return None
    obj = bpy.data.objects.get(image.get(CAMERA_PROP, ""))
    if obj is not None and is_survey_camera(obj):
        rec = obj.thermal3d_thermogram
        if rec.display == image or rec.image == image:
            return obj
    for obj in bpy.data.objects:
        if is_survey_camera(obj):
            rec = obj.thermal3d_thermogram
            if rec.display == image or rec.image == image:
                return obj
    return None


def context_camera(context, name: str = ""):
    """The camera an operator works on: ``name``, else in an Image Editor the camera of its
    image, elsewhere the active object when it is a survey camera."""
    if name:
        obj = bpy.data.objects.get(name)
        if not is_survey_camera(obj):
            raise SurveyError(f"'{name}' is not a survey camera.",
                              hint="Name a camera imported with File > Import > Thermal 3D.")
        return obj
    space = getattr(context, "space_data", None)
    if space is not None and getattr(space, "type", "") == "IMAGE_EDITOR":
        obj = camera_of_image(space.image)      # there, only the thermogram shown counts
        if obj is not None:
            return obj
        raise SurveyError("the Image Editor shows no thermogram.",
                          hint="Open one with Open Thermogram (Thermal > Survey).")
    obj = context.active_object
    if is_survey_camera(obj):
        return obj
    raise SurveyError("no survey camera is chosen.",
                      hint="Select a camera of a survey (File > Import > Thermal 3D), or show "
                           "its thermogram in the Image Editor.")


# --------------------------------------------------------------------------- sources

def _report_entry(survey, view):
    """(file, read_radiometric keyword arguments, report.json) of the view in the report of
    a projection of the survey, or None."""
    from ..addon.radiometry.interpretation import UNITS

    for obj in survey.all_objects if survey is not None else ():
        if obj.type != "MESH" or "thermal3d_atlas" not in obj.data:
            continue
        mat = next((m for m in obj.data.materials if m and "thermal3d_exr" in m), None)
        exr = bpy.path.abspath(mat["thermal3d_exr"]) if mat is not None else ""
        report = os.path.join(os.path.dirname(exr), "report.json") if exr else ""
        if not report or not os.path.isfile(report):
            continue
        try:
            with open(report, encoding="utf-8") as f:
                e = json.load(f).get("images", {}).get(view.key) or {}
        except (OSError, ValueError):
            continue
        if not e.get("file") or not os.path.isfile(e["file"]):
            continue
        units = e.get("units")
        if units in UNITS:
            kw = {"units": units}
        elif isinstance(units, str) and (units.startswith("flir") or "dji" in units):
            kw = {}
        elif all(isinstance(e.get(k), (int, float)) for k in ("scale", "offset")):
            kw = {"scale": float(e["scale"]), "offset": float(e["offset"])}
        else:
            kw = {}
        return e["file"], kw, report
    return None


def thermogram_source(obj) -> tuple[str, dict, str]:
    """(path, read_radiometric keyword arguments, how it was found) of a survey camera's
    radiometric image (module docstring); SurveyError when none is found."""
    view = survey_scene.camera_from_blender(obj)
    survey = survey_of(obj)
    hit = _report_entry(survey, view)
    if hit is not None:
        return hit[0], hit[1], f"the projection's report ({hit[2]})"
    for bg in obj.data.background_images:
        src = bg.image.get("thermal3d_source", "") if bg.image is not None else ""
        if src and os.path.isfile(src):
            return src, {}, "the camera's background image"
    image_dir = str(survey[survey_scene.SURVEY_PROP].get("image_dir", "")) if survey else ""
    path = find_image(image_dir, view.name) if image_dir else None
    if path:
        return path, {}, "the survey's image folder"
    raise SurveyError(f"no radiometric image of '{obj.name}' ({view.name}) is found.",
                      image_dir or None,
                      hint="Choose its file in Open Thermogram, import the survey with its "
                           "image folder, or project the survey's images first.")


def read_temperatures(path: str, width: int, height: int, kw: dict, dji_sdk=None):
    """(T (H, W) float32 °C, units text) of a radiometric image, cached by file and time."""
    from ..addon.radiometry.rasters import read_radiometric

    key = ("read", os.path.abspath(path), os.path.getmtime(path), tuple(sorted(kw.items())))
    hit = _cache.get(key)
    if hit is None:
        img = read_radiometric(path, expected_size=(width, height), dji_sdk=dji_sdk, **kw)
        it = img.interpretation
        hit = (img.celsius, f"{it.units} ({it.source})" if it.source else str(it.units))
        if len([k for k in _cache if k[0] == "read"]) > 64:
            for k in [k for k in _cache if k[0] == "read"]:
                del _cache[k]
        _cache[key] = hit
    return hit


# --------------------------------------------------------------------------- images

def _pixels_rgba(T: np.ndarray, rgb: np.ndarray | None = None) -> np.ndarray:
    """RGBA float32 rows bottom-up (Blender's) of a temperature or colour image."""
    H, W = T.shape if rgb is None else rgb.shape[:2]
    px = np.zeros((H, W, 4), np.float32)
    if rgb is None:
        known = np.isfinite(T)
        Y = np.where(known, T, np.float32(-273.15)).astype(np.float32)
        px[..., 0] = px[..., 1] = px[..., 2] = Y
        px[..., 3] = known
    else:
        px[..., :3] = rgb / 255.0
        px[..., 3] = 1.0
    return px[::-1].ravel()


def _write(img, flat) -> None:
    img.pixels.foreach_set(flat)
    img.pack()
    img[KEY_PROP] = uuid.uuid4().hex


def display_range(scene, T, mode: str = "DISPLAY") -> tuple[float, float]:
    """The palette range of a thermogram: the Display settings' (DISPLAY) or the image's
    2-98 % (IMAGE, and DISPLAY in a file with no thermal material yet, whose Display range
    was never set from temperatures)."""
    if mode == "IMAGE" or not thermal_materials():
        return percentile_range(T)
    s = scene.thermal3d_display
    lo, hi = float(s.range_min), float(s.range_max)
    return (lo, hi) if hi > lo else (lo, lo + 1e-3)


def colours(scene, T, lo: float, hi: float) -> np.ndarray:
    """(H, W, 3) uint8 sRGB of T in the Display settings' palette, its out-of-range
    colours, the isotherm bands and alarms shown (palettes.colorize_ex)."""
    s = scene.thermal3d_display
    rules = scene_rules(s)
    return colorize_ex(T, lo, hi, s.palette, s.reverse, below=rules.below, above=rules.above,
                       bands=rules.bands, rest=rules.rest, alarms=rules.alarms)


def set_thermogram(scene, obj, T: np.ndarray, source: str, units: str,
                   range_mode: str = "DISPLAY") -> None:
    """Give camera ``obj`` the thermogram T (°C, rows top-down): its float image and colour
    image (replaced in place when the size is the same, so an Image Editor showing them
    keeps them), source, units, range, hot and cold pixels; the readouts of the
    measurements already there are computed again on the new temperatures."""
    rec = obj.thermal3d_thermogram
    H, W = T.shape
    lo, hi = display_range(scene, T, range_mode)
    rgb = colours(scene, T, lo, hi)
    for attr, name, flat, is_float in (
            ("image", f"{obj.name} thermogram °C", _pixels_rgba(T), True),
            ("display", f"{obj.name} thermogram", _pixels_rgba(T, rgb), False)):
        img = getattr(rec, attr)
        if img is None or tuple(img.size) != (W, H) or img.is_float != is_float:
            if is_float:
                img = bpy.data.images.new(name, W, H, alpha=True, float_buffer=True,
                                          is_data=True)
                img.colorspace_settings.name = "Non-Color"
                img.alpha_mode = "CHANNEL_PACKED"
            else:
                img = bpy.data.images.new(name, W, H, alpha=False)
            setattr(rec, attr, img)
        img[CAMERA_PROP] = obj.name
        _write(img, flat)
    rec.source, rec.units = source, units
    rec.range_min, rec.range_max = lo, hi
    hc = ms.hot_cold(T)
    rec.hot = (hc["hot"]["u"], hc["hot"]["v"], hc["hot"]["T"])
    rec.cold = (hc["cold"]["u"], hc["cold"]["v"], hc["cold"]["T"])
    for item in rec.measurements:
        store_readout(item, ms.measure(T, measurement_of(item)))


def recolour(scene, obj) -> None:
    """The shown image again in the current Display settings (the same temperatures)."""
    rec = obj.thermal3d_thermogram
    T = temperatures(obj)
    lo, hi = display_range(scene, T)
    rec.range_min, rec.range_max = lo, hi
    _write(rec.display, _pixels_rgba(T, colours(scene, T, lo, hi)))


def shown_cameras(context) -> list:
    """The cameras whose thermogram an Image Editor of the window manager shows."""
    out = []
    wm = context.window_manager
    for win in (wm.windows if wm is not None else ()):
        for area in win.screen.areas:
            if area.type == "IMAGE_EDITOR":
                obj = camera_of_image(area.spaces.active.image)
                if obj is not None and obj not in out:
                    out.append(obj)
    return out


def temperatures(obj) -> np.ndarray:
    """(H, W) float32 °C of the camera's thermogram (from its float image, exact)."""
    img = obj.thermal3d_thermogram.image
    if img is None:
        raise SurveyError(f"'{obj.name}' has no thermogram open.",
                          hint="Open it first (Thermal > Survey > Open Thermogram).")
    key = ("T", img.name, img.get(KEY_PROP, ""), tuple(img.size))
    hit = _cache.get(key)
    if hit is None:
        for k in [k for k in _cache if k[0] == "T" and k[1] == img.name]:
            del _cache[k]
        hit = thermal_scene.image_temperatures(img)
        _cache[key] = hit
    return hit


def show_image(context, image) -> bool:
    """Show ``image`` in an Image Editor: the first one open, else a new window with one.
    Nothing in background mode (no screen). True when shown."""
    if bpy.app.background or context.window_manager is None:
        return False
    for win in context.window_manager.windows:
        for area in win.screen.areas:
            if area.type == "IMAGE_EDITOR":
                area.spaces.active.image = image
                area.tag_redraw()
                return True
    try:
        before = set(context.window_manager.windows)
        bpy.ops.wm.window_new()
        win = next(w for w in context.window_manager.windows if w not in before)
        area = max(win.screen.areas, key=lambda a: a.width * a.height)
        area.type = "IMAGE_EDITOR"
        area.spaces.active.image = image
        area.spaces.active.show_region_ui = True
        return True
    except (RuntimeError, StopIteration, AttributeError):
        return False


# --------------------------------------------------------------------------- readouts

POS_PROP = "thermal3d_position"


def set_position(item, u0, v0, u1, v1) -> None:
    """A measurement's positions: its float properties (what the panel shows) and, in full
    precision, the ID property POS_PROP."""
    item.u0, item.v0, item.u1, item.v1 = u0, v0, u1, v1
    item[POS_PROP] = [float(u0), float(v0), float(u1), float(v1)]


def position_of(item) -> tuple[float, float, float, float]:
    """The positions in full precision, unless the properties were changed since."""
    props = (item.u0, item.v0, item.u1, item.v1)
    full = item.get(POS_PROP)
    if full is not None and len(full) == 4 and all(
            abs(float(a) - b) <= 1e-4 * max(1.0, abs(b)) for a, b in zip(full, props)):
        return tuple(float(a) for a in full)
    return props


def measurement_of(item) -> ms.Measurement:
    return ms.Measurement(item.kind.lower(), *position_of(item), name=item.name)


def _nan(v) -> float:
    return float("nan") if v is None else float(v)


def store_readout(item, r: dict) -> None:
    """Keep a readout (measurements.measure) on the measurement's properties."""
    item.T = _nan(r.get("T"))
    for k in ("n", "n_nan"):
        setattr(item, k, int(r.get(k) or 0))
    for k in ("min", "max", "mean", "std", "median", "length_px"):
        setattr(item, k, _nan(r.get(k)))
    for k in ("hot", "cold"):
        e = r.get(k) or {}
        setattr(item, k, (_nan(e.get("u")), _nan(e.get("v")), _nan(e.get("T"))))
    item.readout_json = ms.to_json({k: v for k, v in r.items() if k != "profile"})
    prof = r.get("profile")
    item.profile_json = ms.to_json({c: prof[c] for c in ("distance_px", "u", "v", "T")}) \
        if prof else ""


def readout_of(item) -> dict:
    """The readout dict (measurements.measure's keys) of a stored measurement."""
    if item.readout_json:
        return json.loads(item.readout_json)
    r = {k: getattr(item, k) for k in ("T", "n", "n_nan", "min", "max", "mean", "std",
                                        "median", "length_px")}
    for k in ("hot", "cold"):
        u, v, t = getattr(item, k)
        r[k] = {"u": u, "v": v, "T": t}
    if item.kind == "SPOT":
        r.update(n=None, n_nan=None)
    return r


def profile_of(item) -> dict | None:
    if not item.profile_json:
        return None
    d = json.loads(item.profile_json)
    return {k: np.array([np.nan if x is None else x for x in d[k]], np.float64)
            for k in ("distance_px", "u", "v", "T")} | {"length_px": item.length_px}


def link_of(item) -> dict | None:
    return json.loads(item.link_json) if item.link_json else None


def next_name(rec, kind: str) -> str:
    prefix = PREFIX[kind]
    used = {m.name for m in rec.measurements}
    k = 1
    while f"{prefix}{k}" in used:
        k += 1
    return f"{prefix}{k}"


# --------------------------------------------------------------------------- model

def model_of(survey, prefer=None) -> dict | None:
    """What the 3D link needs of a survey's model: {"object", "V", "F", "caster", "atlas",
    "texture", "n", "params"} from its thermal object (None where unknown), else the
    geometry of its other meshes; None when it has no mesh."""
    thermal = thermal_object_of(survey, prefer)
    if thermal is not None:
        mat = next((m for m in thermal.data.materials if m and "thermal3d_palette" in m), None)
        key = ("model", thermal.name, len(thermal.data.polygons),
               mat.get("thermal3d_exr", "") if mat else "",
               mat.get("thermal3d_correction", "") if mat else "")
        hit = _cache.get(key)
        if hit is not None:
            return hit
        atlas = thermal_scene.atlas_from_object(thermal)
        texture = thermal_scene.texture_of(thermal)
        n, params = None, ValidationParams()
        try:
            from ..addon.formats.exr import read_exr

            path = thermal_scene.exr_path(mat)
            channels, _ = read_exr(path)
            n = channels.get("n")
            with open(os.path.join(os.path.dirname(path), "report.json"),
                      encoding="utf-8") as f:
                fusion = json.load(f).get("fusion", {}).get("parameters", {})
            params = ValidationParams(max_angle=float(fusion.get("max_angle", 90.0)))
        except (SurveyError, OSError, ValueError):
            pass
        hit = {"object": thermal.name, "V": atlas.vertices, "F": atlas.faces,
               "caster": RayCaster(atlas.vertices, atlas.faces), "atlas": atlas,
               "texture": texture, "n": n, "params": params}
    else:
        meshes = [o for o in survey.all_objects if o.type == "MESH" and len(o.data.polygons)] \
            if survey is not None else []
        if not meshes:
            return None
        key = ("model", tuple(o.name for o in meshes),
               sum(len(o.data.polygons) for o in meshes))
        hit = _cache.get(key)
        if hit is not None:
            return hit
        V, F = thermal_scene.mesh_arrays(meshes)
        hit = {"object": "", "V": V, "F": F, "caster": RayCaster(V, F), "atlas": None,
               "texture": None, "n": None, "params": ValidationParams()}
    for k in [k for k in _cache if k[0] == "model"]:
        del _cache[k]
    _cache[key] = hit
    return hit


def link_measurement(obj, item) -> dict | None:
    """The 3D link of a measurement's anchor (measurements.link_pixel), or None when the
    camera's survey has no mesh."""
    model = model_of(survey_of(obj), bpy.context.active_object)
    if model is None:
        return None
    view = survey_scene.camera_from_blender(obj)
    u, v = ms.anchor(measurement_of(item))
    link = ms.link_pixel(view, u, v, temperatures(obj), model["V"], model["F"],
                         model["caster"], model["atlas"], model["texture"], model["n"],
                         model["params"])
    link["object"] = model["object"]
    return link


def survey_images(survey, dji_sdk=None) -> tuple[dict, dict]:
    """({view key: (H, W) °C}, {view key: camera object name}) of a survey's cameras: an
    open thermogram's temperatures, else the camera's radiometric image where one is found
    (thermogram_source)."""
    images, names = {}, {}
    for obj in survey_scene.survey_cameras(survey):
        view = survey_scene.camera_from_blender(obj)
        names[view.key] = obj.name
        if obj.thermal3d_thermogram.image is not None:
            images[view.key] = temperatures(obj)
            continue
        try:
            path, kw, _ = thermogram_source(obj)
            images[view.key] = read_temperatures(path, view.camera.width, view.camera.height,
                                                 kw, dji_sdk)[0]
        except SurveyError:
            continue
    return images, names


def point_sightings(point_obj, dji_sdk=None) -> dict:
    """The cameras that see a measurement point (an empty of the probe): its survey (that
    of the thermal object it was measured on), measurements.link_point over every camera
    with an image, each sighting naming its camera object. Kept on the empty
    (SIGHTINGS_PROP) and returned."""
    thermal = bpy.data.objects.get(point_obj.get("thermal3d_object", ""))
    survey = survey_of(thermal) if thermal is not None else None
    if survey is None:
        survey = next((c for c in bpy.data.collections if survey_scene.SURVEY_PROP in c), None)
    if survey is None:
        raise SurveyError("no survey in this file.", hint="Import the survey first.")
    model = model_of(survey, thermal)
    if model is None:
        raise SurveyError(f"the survey '{survey.name}' has no mesh.",
                          hint="Import the survey's mesh (File > Import > Thermal 3D).")
    network = survey_scene.network_from_scene(survey)
    images, names = survey_images(survey, dji_sdk)
    res = ms.link_point(np.array(point_obj.matrix_world.translation), network, images,
                        model["V"], model["F"], model["caster"], model["atlas"],
                        model["texture"], model["params"])
    for e in res["views"]:
        e["camera"] = names.get(e["view"], e["view"])
    res["survey"] = survey.name
    res["n_images"] = len(images)
    point_obj[SIGHTINGS_PROP] = ms.to_json(res)
    return res


def sightings_of(point_obj) -> dict | None:
    raw = point_obj.get(SIGHTINGS_PROP)
    return json.loads(raw) if raw else None


# --------------------------------------------------------------------------- drawing

def overlay_items(scene, obj) -> list[dict]:
    """The items the Image Editor overlay draws for a camera's thermogram
    (measurements.overlay_shapes' input): its measurements (the active one marked), the hot
    and cold pixels of the image and of each area (show_extremes), and the measurement
    points whose sightings include this camera (show_points)."""
    rec = obj.thermal3d_thermogram
    items = []
    for k, m in enumerate(rec.measurements):
        items.append({"kind": m.kind.lower(), "u0": m.u0, "v0": m.v0, "u1": m.u1,
                      "v1": m.v1, "name": m.name, "T": m.T, "mean": m.mean, "max": m.max,
                      "active": k == rec.index})
        if rec.show_extremes and m.kind != "SPOT":
            for kind in ("hot", "cold"):
                u, v, t = getattr(m, kind)
                items.append({"kind": kind, "u0": u, "v0": v, "T": t, "name": ""})
    if rec.show_extremes:
        for kind in ("hot", "cold"):
            u, v, t = getattr(rec, kind)
            items.append({"kind": kind, "u0": u, "v0": v, "T": t, "name": kind.title()})
    if rec.show_points:
        for o in scene.objects:
            if SIGHTINGS_PROP not in o:
                continue
            s = sightings_of(o) or {}
            for e in s.get("views", []):
                if e.get("camera") == obj.name:
                    items.append({"kind": "point", "u0": e["u"], "v0": e["v"], "T": e["T"],
                                  "name": o.name.split(" ")[0]})
    return items


def overlay_spec(scene, obj) -> dict:
    """{"shapes": measurements.overlay_shapes in the scene's temperature unit, "profile":
    the active line's profile (None otherwise), "unit"}: what the overlay draws."""
    rec = obj.thermal3d_thermogram
    img = rec.display or rec.image
    W, H = tuple(img.size) if img is not None else (1, 1)
    units = display_unit(scene)
    label = unit_label(units)

    def conv(t):
        return from_celsius(t, units)

    shapes = ms.overlay_shapes(overlay_items(scene, obj), W, H, to_unit=conv, unit=label)
    prof = None
    if 0 <= rec.index < len(rec.measurements) and rec.measurements[rec.index].kind == "LINE":
        prof = profile_of(rec.measurements[rec.index])
    return {"shapes": shapes, "profile": prof, "unit": label, "convert": conv}


def fmt(t, scene) -> str:
    """A temperature (°C) as text in the scene's unit."""
    if t is None or not math.isfinite(t):
        return "–"
    units = display_unit(scene)
    return f"{from_celsius(t, units):.2f} {unit_label(units)}"


def clear_cache() -> None:
    _cache.clear()


def measurement_rows(cameras) -> tuple[list[dict], list]:
    """The CSV rows (addon.inspection.measurements.csv_row) of the thermogram measurements
    of ``cameras`` (survey camera objects), and their line profiles as (camera, name,
    profile): what Export Measurements writes and the survey report lists."""
    rows, profiles = [], []
    for obj in cameras:
        image = survey_scene.camera_from_blender(obj).name
        for item in obj.thermal3d_thermogram.measurements:
            m = measurement_of(item)
            rows.append(ms.csv_row(obj.name, image, m, readout_of(item), link_of(item)))
            prof = profile_of(item)
            if prof is not None:
                profiles.append((obj.name, item.name, prof))
    return rows, profiles
