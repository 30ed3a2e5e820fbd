"""Probe, measurement points and line profiles on a thermal texture object.

- ``probe_values``: what the texture holds at a surface point (°C, views used, spread, best
  image, view angle), read from the texel under the point's UV in temperature.exr.
- Probe (modal): hover to read, click to drop a labelled measurement point (an empty kept
  in the scene with its values), Esc/right-click to stop.
- Measurement Point (scriptable) and Line Profile (CSV + PNG along the surface, between two
  measurement points).
"""

from __future__ import annotations

import json
import os

import bpy
import numpy as np
from bpy.props import BoolProperty, FloatVectorProperty, StringProperty

from ..addon.errors import SurveyError
from ..addon.inspection import roi
from ..addon.outputs import check_new
from ..addon.texturing.atlas import rasterize
from . import thermal_scene

POINTS_COLLECTION = "Thermal measurements"
#: the scene's record of the line profiles written (JSON list of {"name", "object", "csv",
#: "png", "length_m"}), which the survey report shows (operators.report)
PROFILES_PROP = "thermal3d_profiles"
_cache: dict = {}


def _channels(mat):
    from ..addon.formats.exr import read_exr

    path = thermal_scene.exr_path(mat)
    key = (path, os.path.getmtime(path))
    if _cache.get("key") != key:
        _cache["key"] = key
        _cache["data"] = read_exr(path)
    return _cache["data"]


def _thermal(obj):
    if obj is None or obj.type != "MESH" or "thermal3d_atlas" not in obj.data:
        raise SurveyError("this is not a thermal texture object.",
                          hint="Use the '... thermal' object made by Project Thermal Images.")
    mat = next((m for m in obj.data.materials if m and "thermal3d_palette" in m), None)
    if mat is None:
        raise SurveyError(f"'{obj.name}' has no Thermal 3D material.")
    return mat


def probe_values(obj, point, face: int) -> dict:
    """Texture values at world ``point`` on face ``face`` of a thermal object."""
    mat = _thermal(obj)
    channels, attrs = _channels(mat)
    key = (obj.name, obj.data.name, len(obj.data.polygons))
    if _cache.get("atlas_key") != key:  # hovering must not rebuild the atlas every event
        _cache["atlas_key"] = key
        _cache["atlas"] = thermal_scene.atlas_from_object(obj)
    atlas = _cache["atlas"]
    tri = atlas.vertices[atlas.faces[face]]
    a, b, c = tri
    v0, v1, v2 = b - a, c - a, np.asarray(point, float) - a
    d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
    d20, d21 = v2 @ v0, v2 @ v1
    den = d00 * d11 - d01 * d01
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    uv = (1 - w1 - w2) * atlas.uv[atlas.faces[face, 0]] + w1 * atlas.uv[atlas.faces[face, 1]] \
        + w2 * atlas.uv[atlas.faces[face, 2]]
    H, W = channels["T"].shape
    j = int(np.clip(np.floor(uv[0] * W), 0, W - 1))
    i = int(np.clip(np.floor(uv[1] * H), 0, H - 1))
    images = json.loads(attrs.get("thermal3d:images", "[]"))
    best = int(channels["best"][i, j])
    T = float(channels["T"][i, j])
    corrected = None
    if mat.get("thermal3d_correction") and mat.get("thermal3d_corrected") in bpy.data.images:
        img = bpy.data.images[mat["thermal3d_corrected"]]
        px = np.empty(img.size[0] * img.size[1] * img.channels, np.float32)
        img.pixels.foreach_get(px)
        corrected = float(px.reshape(img.size[1], img.size[0], -1)[H - 1 - i, j, 0])
    return {"T": T, "T_corrected": corrected, "n": int(channels["n"][i, j]),
            "std": float(channels["std"][i, j]),
            "best_image": images[best] if 0 <= best < len(images) else None,
            "angle": float(channels["angle"][i, j]), "texel": (i, j)}


def _label(v: dict) -> str:
    t = v["T_corrected"] if v["T_corrected"] is not None else v["T"]
    return "no data" if not np.isfinite(t) else f"{t:.2f} °C"


def add_measurement_point(context, obj, point, face, name: str = "") -> bpy.types.Object:
    """An empty at ``point`` named with its temperature, holding the probe values."""
    v = probe_values(obj, point, face)
    coll = bpy.data.collections.get(POINTS_COLLECTION)
    if coll is None:
        coll = bpy.data.collections.new(POINTS_COLLECTION)
        context.scene.collection.children.link(coll)
    n = sum(1 for o in coll.objects) + 1
    empty = bpy.data.objects.new(f"{name or f'P{n}'} {_label(v)}", None)
    empty.empty_display_type = "SPHERE"
    empty.empty_display_size = 0.05
    empty.location = tuple(point)
    empty.show_name = True
    empty["thermal3d_probe"] = {k: (list(val) if isinstance(val, tuple) else val)
                                for k, val in v.items() if val is not None}
    empty["thermal3d_face"] = int(face)
    empty["thermal3d_object"] = obj.name
    coll.objects.link(empty)
    return empty


def _nearest_face(obj, point):
    """(face index, point on it) nearest to a world point (Blender's BVH on the mesh)."""
    from mathutils import Vector
    from mathutils.bvhtree import BVHTree

    mw = obj.matrix_world
    bvh = BVHTree.FromObject(obj, bpy.context.evaluated_depsgraph_get())
    local = mw.inverted() @ Vector(point)
    loc, _n, face, _d = bvh.find_nearest(local)
    if face is None:
        raise SurveyError("no surface near that point.")
    return face, tuple(mw @ loc)


def record_profile(scene, entry: dict) -> None:
    """Keep a written profile in the scene's record (one entry per CSV file, the last)."""
    old = json.loads(scene.get(PROFILES_PROP, "[]") or "[]")
    scene[PROFILES_PROP] = json.dumps([e for e in old if e.get("csv") != entry["csv"]]
                                      + [entry])


class THERMAL3D_OT_measure_point(bpy.types.Operator):
    """Drop a labelled measurement point on the thermal surface nearest a location (default:
    the 3D cursor), keeping its temperature, views, spread, best image and angle"""

    bl_idname = "thermal3d.measure_point"
    bl_label = "Add Measurement Point"
    bl_options = {"REGISTER", "UNDO"}

    location: FloatVectorProperty(name="Location", subtype="XYZ", size=3,
                                  description="Position of the measurement point (survey frame)")
    name: StringProperty(name="Name", default="",
                         description="Name of the measurement point")

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "MESH" and "thermal3d_atlas" in obj.data

    def invoke(self, context, event):
        self.location = context.scene.cursor.location
        return self.execute(context)

    def execute(self, context):
        obj = context.active_object
        try:
            face, p = _nearest_face(obj, self.location)
            empty = add_measurement_point(context, obj, p, face, self.name)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, empty.name)
        return {"FINISHED"}


class THERMAL3D_OT_probe(bpy.types.Operator):
    """Read temperatures under the mouse on the thermal surface; click to drop a measurement
    point, Esc or right-click to finish"""

    bl_idname = "thermal3d.probe"
    bl_label = "Thermal Probe"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.area is not None and context.area.type == "VIEW_3D"

    def _hit(self, context, event):
        from bpy_extras import view3d_utils

        region, rv3d = context.region, context.region_data
        co = (event.mouse_region_x, event.mouse_region_y)
        origin = view3d_utils.region_2d_to_origin_3d(region, rv3d, co)
        direction = view3d_utils.region_2d_to_vector_3d(region, rv3d, co)
        hit, loc, _n, face, obj, _m = context.scene.ray_cast(
            context.evaluated_depsgraph_get(), origin, direction)
        if hit and obj is not None and "thermal3d_atlas" in obj.data:
            return bpy.data.objects[obj.name], tuple(loc), face
        return None

    def modal(self, context, event):
        if event.type in {"ESC", "RIGHTMOUSE"}:
            context.area.header_text_set(None)
            return {"FINISHED"}
        if event.type in {"MOUSEMOVE", "LEFTMOUSE"}:
            hit = self._hit(context, event)
            if hit is None:
                context.area.header_text_set("Thermal probe: move over the thermal surface "
                                             "(click: measurement point, Esc: done)")
            else:
                obj, loc, face = hit
                try:
                    v = probe_values(obj, loc, face)
                except SurveyError as e:
                    self.report({"ERROR"}, str(e))
                    context.area.header_text_set(None)
                    return {"CANCELLED"}
                context.area.header_text_set(
                    f"{_label(v)} · {v['n']} views · spread {v['std']:.2f} °C · best "
                    f"{v['best_image']} at {v['angle']:.0f}°")
                if event.type == "LEFTMOUSE" and event.value == "PRESS":
                    add_measurement_point(context, obj, loc, face)
            return {"RUNNING_MODAL"}
        return {"PASS_THROUGH"}

    def invoke(self, context, event):
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}


class THERMAL3D_OT_profile(bpy.types.Operator):
    """Temperature profile along the surface between the two selected measurement points:
    a CSV and a PNG plot"""

    bl_idname = "thermal3d.profile"
    bl_label = "Line Profile"
    bl_options = {"REGISTER"}

    filepath: StringProperty(name="CSV File", subtype="FILE_PATH",
                             description="profile.csv (the PNG goes beside it)")
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"})
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace an existing CSV and PNG of this name")

    @classmethod
    def poll(cls, context):
        pts = [o for o in context.selected_objects if "thermal3d_probe" in o]
        return len(pts) == 2

    def invoke(self, context, event):
        if self.filepath or context.window is None or bpy.app.background:
            return self.execute(context)
        self.filepath = "profile.csv"
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        pts = sorted((o for o in context.selected_objects if "thermal3d_probe" in o),
                     key=lambda o: o.name)
        obj = bpy.data.objects.get(pts[0]["thermal3d_object"])
        path = bpy.path.abspath(self.filepath)
        try:
            if not path:
                raise SurveyError("no file chosen.", hint="Give the CSV file to write.")
            png = os.path.splitext(path)[0] + ".png"
            for p in (path, png):      # asked first: nothing is computed for nothing
                check_new(p, self.overwrite, "the file",
                          hint=thermal_scene.OVERWRITE_FILE_HINT, folder=True)
            _thermal(obj)
            atlas = thermal_scene.atlas_from_object(obj)
            surface = rasterize(atlas)
            T = thermal_scene.texture_of(obj)[surface.rows, surface.cols].astype(np.float64)
            look = roi.texture_lookup(atlas, surface, T)
            prof = roi.line_profile(atlas.vertices, atlas.faces, look,
                                    np.array(pts[0].location), np.array(pts[1].location),
                                    faces=[pts[0]["thermal3d_face"], pts[1]["thermal3d_face"]])
            roi.write_profile_csv(path, prof, overwrite=self.overwrite)
            roi.profile_png(png, prof, title=f"{pts[0].name} - {pts[1].name}",
                            overwrite=self.overwrite)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        record_profile(context.scene, {"name": f"{pts[0].name} - {pts[1].name}",
                                       "object": obj.name, "csv": path, "png": png,
                                       "length_m": float(prof["length_m"])})
        self.report({"INFO"}, f"Profile of {prof['length_m']:.2f} m written to {path}")
        return {"FINISHED"}


classes = (THERMAL3D_OT_measure_point, THERMAL3D_OT_probe, THERMAL3D_OT_profile)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
