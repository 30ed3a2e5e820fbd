"""Regions of interest on a thermal texture object: add (selected faces, a material of the
source mesh), remove, export CSV/JSON. Statistics from addon.inspection.roi (area from the 3D
surface; the area and share of each isotherm band and alarm of the Display settings)."""

from __future__ import annotations

import json
import os

import bpy
from bpy.props import EnumProperty, FloatProperty, FloatVectorProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..addon import limits
from ..addon.errors import SurveyError
from ..addon.inspection import roi
from ..addon.texturing.atlas import rasterize
from . import thermal_scene
from .display_scene import scene_rules
from .properties import kelvin_companion, prop_temperature

_thermal_object = thermal_scene.active_thermal_object


def region_texels(obj):
    """(atlas, surface, T (K,), areas (K,)) of a thermal texture object."""
    atlas = thermal_scene.atlas_from_object(obj)
    surface = rasterize(atlas)
    img = thermal_scene.texture_of(obj)
    T = img[surface.rows, surface.cols].astype("float64")
    return atlas, surface, T, roi.texel_areas(atlas, surface)


def _material_items(self, context):
    names = sorted({m.name for o in context.scene.objects if o.type == "MESH"
                    for m in o.data.materials if m and "thermal3d_palette" not in m})
    return [(n, n, "") for n in names] or [("NONE", "No materials", "")]


class THERMAL3D_OT_roi_add(bpy.types.Operator):
    """Add a region of interest on the active thermal texture object and compute its
    statistics (area from the 3D surface, area-weighted temperatures)"""

    bl_idname = "thermal3d.roi_add"
    bl_label = "Add Region"
    bl_options = {"REGISTER", "UNDO"}

    source: EnumProperty(name="From", default="SELECTED",
                         items=[("SELECTED", "Selected Faces", "Faces selected in Edit Mode"),
                                ("MATERIAL", "Material", "Faces of a material of the source "
                                                         "mesh"),
                                ("VERTEX_GROUP", "Vertex Group", "Faces whose vertices are all "
                                                                 "in a vertex group of the "
                                                                 "source mesh"),
                                ("GROW", "Temperature Range", "Texels within [Low, High] °C "
                                                              "connected over the surface to "
                                                              "the point nearest the 3D "
                                                              "cursor")],
                         description="What the region is made of")
    material: EnumProperty(name="Material", items=_material_items,
                           description="The mesh material whose faces form the region")
    vertex_group: StringProperty(name="Vertex Group", default="",
                                 description="The vertex group whose faces form the region")
    low: FloatProperty(name="Low °C", default=15.0,
                       description="Lowest temperature of a region grown from the 3D cursor (°C)")
    high: FloatProperty(name="High °C", default=20.0,
                        description="Highest temperature of a region grown from the 3D cursor (°C)")
    # shown in the dialog in the scene's temperature unit; keyword arguments stay in °C
    low_K: kelvin_companion("low", "Low °C",
                            "Lowest temperature of a region grown from the 3D cursor (°C)")
    high_K: kelvin_companion("high", "High °C",
                             "Highest temperature of a region grown from the 3D cursor (°C)")
    seed: FloatVectorProperty(name="Seed", subtype="XYZ", size=3,
                              description="Surface point the range grows from (3D cursor)")
    name: StringProperty(name="Name", default="Region",
                         description="Name of the new region")
    above: FloatProperty(name="Share Above", default=float("nan"),
                         description="Also report the area share above this temperature (°C)")
    below: FloatProperty(name="Share Below", default=float("nan"),
                         description="Also report the area share below this temperature (°C)")
    above_K: kelvin_companion("above", "Share Above",
                              "Also report the area share above this temperature (°C)")
    below_K: kelvin_companion("below", "Share Below",
                              "Also report the area share below this temperature (°C)")

    @classmethod
    def poll(cls, context):
        return _thermal_object(context) is not None

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        for p in ("source", "material", "vertex_group", "low", "high", "seed", "name", "above",
                  "below"):
            prop_temperature(layout, context, self, p)

    def invoke(self, context, event):
        if not self.properties.is_property_set("seed"):
            self.seed = context.scene.cursor.location
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        import numpy as np

        obj = _thermal_object(context)
        if obj.mode == "EDIT":
            obj.update_from_editmode()
        try:
            atlas, surface, T, areas = region_texels(obj)
            if self.source == "SELECTED":
                sel = np.empty(len(obj.data.polygons), bool)
                obj.data.polygons.foreach_get("select", sel)
                faces = np.flatnonzero(sel)
                if not len(faces):
                    raise SurveyError("no faces are selected.",
                                      hint="Select faces of the thermal object in Edit Mode.")
            elif self.source == "MATERIAL":
                src = bpy.data.objects.get(obj.get("thermal3d_source", ""))
                mats = thermal_scene.triangle_materials([src]) if src else None
                if not mats:
                    raise SurveyError("the source mesh has no materials.",
                                      hint="Use Selected Faces instead.")
                faces = np.flatnonzero(np.asarray(mats, dtype=object) == self.material)
            elif self.source == "VERTEX_GROUP":
                src = bpy.data.objects.get(obj.get("thermal3d_source", ""))
                faces = _vertex_group_faces(src, self.vertex_group)
            else:
                faces = None
                limits.check_range("region_low", "region_high", self.low, self.high,
                                   {"region_low": "Low °C", "region_high": "High °C"})
            for key, v in (("region_above", self.above), ("region_below", self.below)):
                if not np.isnan(v):            # NaN: not asked for
                    limits.check(key, v)
            if faces is not None:
                mask = roi.region_from_faces(surface, faces)
            else:
                k = roi.seed_texel(surface, self.seed)
                mask = roi.grow_region(atlas, surface, T, k, self.low, self.high)
                faces = np.unique(surface.face[mask])
            above = () if np.isnan(self.above) else (self.above,)
            below = () if np.isnan(self.below) else (self.below,)
            rules = scene_rules(context.scene.thermal3d_display, shown_only=False)
            st = roi.region_stats(self.name, T, areas, mask, above=above, below=below,
                                  bands=rules.bands, alarms=rules.alarms)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        item = context.scene.thermal3d_regions.add()
        item.name = self.name
        item.source = {"SELECTED": "selected faces", "MATERIAL": f"material {self.material}",
                       "VERTEX_GROUP": f"vertex group {self.vertex_group}",
                       "GROW": f"{self.low:g}-{self.high:g} °C from a seed"}[self.source]
        item.faces_json = json.dumps([int(f) for f in faces])
        item.stats_json = json.dumps(st.as_dict())
        for k in ("area_m2", "mean", "median", "min", "max", "std"):
            v = getattr(st, k)
            setattr(item, k, float(v) if v is not None and np.isfinite(v) else float("nan"))
        context.scene.thermal3d_regions_index = len(context.scene.thermal3d_regions) - 1
        self.report({"INFO"}, f"{self.name}: {st.area_m2:.2f} m², mean {st.mean:.2f} °C")
        return {"FINISHED"}


def _vertex_group_faces(src, name):
    """Triangles (mesh_arrays order) of the source mesh whose three vertices are all in the
    vertex group."""
    import numpy as np

    if src is None or name not in src.vertex_groups:
        raise SurveyError(f"the source mesh has no vertex group '{name}'.",
                          hint="Choose one of its vertex groups.")
    gi = src.vertex_groups[name].index
    me = src.data
    inside = np.array([any(g.group == gi and g.weight > 0 for g in v.groups)
                       for v in me.vertices], bool)
    me.calc_loop_triangles()
    tri = np.empty(len(me.loop_triangles) * 3, np.int32)
    me.loop_triangles.foreach_get("vertices", tri)
    return np.flatnonzero(inside[tri.reshape(-1, 3)].all(axis=1))


class THERMAL3D_OT_roi_remove(bpy.types.Operator):
    """Remove the active region of interest"""

    bl_idname = "thermal3d.roi_remove"
    bl_label = "Remove Region"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return len(context.scene.thermal3d_regions) > 0

    def execute(self, context):
        sc = context.scene
        sc.thermal3d_regions.remove(sc.thermal3d_regions_index)
        sc.thermal3d_regions_index = max(0, min(sc.thermal3d_regions_index,
                                                len(sc.thermal3d_regions) - 1))
        return {"FINISHED"}


class THERMAL3D_OT_roi_export(bpy.types.Operator, ExportHelper):
    """Export the regions of interest and their statistics as CSV (and JSON beside it)"""

    bl_idname = "thermal3d.roi_export"
    bl_label = "Export Regions"
    filename_ext = ".csv"
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return len(context.scene.thermal3d_regions) > 0

    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        rows = [json.loads(r.stats_json) for r in context.scene.thermal3d_regions]
        try:
            for p in (path, os.path.splitext(path)[0] + ".json"):
                if os.path.exists(p):
                    raise SurveyError("the file already exists.", p,
                                      hint="Choose another name; nothing was overwritten.")
            roi.write_regions_csv(path, [_Stats(r) for r in rows])
            stats = [_Stats(r) for r in rows]
            deltas = [roi.delta_t(a, b) for i, a in enumerate(stats) for b in stats[i + 1:]]
            s = context.scene.thermal3d_display
            roi.write_regions_json(os.path.splitext(path)[0] + ".json", stats,
                                   {"display": {"palette": s.palette,
                                                "reverse": bool(s.reverse),
                                                "range_C": [s.range_min, s.range_max],
                                                **scene_rules(s, shown_only=False).record()}},
                                   deltas=deltas)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote {len(rows)} regions to {path}")
        return {"FINISHED"}


class _Stats:
    """A RegionStats look-alike rebuilt from its as_dict() (what the scene stores)."""

    def __init__(self, d):
        self._d = d
        nan = float("nan")
        for k, v in d.items():
            if isinstance(v, dict):
                v = {kk: (nan if vv is None else vv) for kk, vv in v.items()}
            setattr(self, k, nan if v is None else v)

    def as_dict(self):
        return dict(self._d)


classes = (THERMAL3D_OT_roi_add, THERMAL3D_OT_roi_remove, THERMAL3D_OT_roi_export)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
