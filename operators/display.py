"""Display operators: set the range automatically, export the legend, preview image masks,
the isotherm bands and alarms (add, remove, move, their areas)."""

from __future__ import annotations

import json
import os

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..addon.display import colorbar, palettes
from ..addon.display.units import UNITS
from ..addon.errors import SurveyError
from ..addon.images import masks
from ..addon.inspection import alarms
from ..addon.outputs import check_new
from ..addon.pipeline import images_range
from . import thermal_scene
from .display_scene import (
    alarm_of,
    apply_display,
    band_of,
    definition_key,
    migrate_isotherm,
    scene_rules,
    thermal_materials,
    use_thermal_view,
)
from .inspect import region_texels


def _texture_values(context) -> np.ndarray:
    vals = []
    for o in context.scene.objects:
        if o.type == "MESH" and "thermal3d_atlas" in o.data:
            T = thermal_scene.texture_of(o)
            vals.append(T[np.isfinite(T)])
    if not vals:
        raise SurveyError("there is no thermal texture in the scene.",
                          hint="Project the thermal images first.")
    return np.concatenate(vals)


class THERMAL3D_OT_set_range(bpy.types.Operator):
    """Set the display range automatically: texture percentiles, the active region of
    interest, or the average of the per-image minima and maxima"""

    bl_idname = "thermal3d.set_range"
    bl_label = "Set Range"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(name="From", default="PERCENTILE", items=[
        ("PERCENTILE", "Percentiles", "Low and high percentiles of the texture"),
        ("ROI", "Region of Interest", "Minimum and maximum of the active region"),
        ("IMAGES", "Images", "Average of the per-image minima and maxima (report.json)")],
                       description="How the display range is chosen")
    low: FloatProperty(name="Low %", default=2.0, min=0.0, max=100.0,
                       description="Lower end of the range (°C)")
    high: FloatProperty(name="High %", default=98.0, min=0.0, max=100.0,
                        description="Upper end of the range (°C)")

    def execute(self, context):
        s = context.scene.thermal3d_display
        try:
            if s.lock:
                raise SurveyError("the range is locked.", hint="Untick Lock Range first.")
            if self.mode == "PERCENTILE":
                lo, hi = palettes.percentile_range(_texture_values(context), self.low,
                                                   self.high)
            elif self.mode == "ROI":
                regs = context.scene.thermal3d_regions
                if not regs:
                    raise SurveyError("there is no region of interest.",
                                      hint="Add one in Thermal > Inspect.")
                r = regs[context.scene.thermal3d_regions_index]
                lo, hi = r.min, r.max
            else:
                lo, hi = self._from_report(context)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        s.range_min, s.range_max = float(lo), float(max(hi, lo + 1e-3))
        return {"FINISHED"}

    @staticmethod
    def _from_report(context):
        for m in thermal_materials():
            exr = bpy.path.abspath(m.get("thermal3d_exr", ""))
            rep = os.path.join(os.path.dirname(exr), "report.json") if exr else ""
            if rep and os.path.isfile(rep):
                with open(rep, encoding="utf-8") as f:
                    images = json.load(f).get("images", {})
                try:
                    return images_range(images)
                except SurveyError:
                    continue
        raise SurveyError("no report.json with per-image ranges was found beside the "
                          "texture.", hint="Use Percentiles, or project again.")


class THERMAL3D_OT_export_legend(bpy.types.Operator, ExportHelper):
    """Write the colour-bar legend (palette with the isotherm bands and alarms, ticks in the
    scene's temperature unit or the one chosen) as a PNG of the chosen size"""

    bl_idname = "thermal3d.export_legend"
    bl_label = "Export Legend"
    filename_ext = ".png"
    filter_glob: StringProperty(default="*.png", options={"HIDDEN"})
    width: IntProperty(name="Width", default=120, min=40, max=4000,
                       description="Width of the legend image (px)")
    height: IntProperty(name="Height", default=600, min=80, max=8000,
                        description="Height of the legend image (px)")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace an existing file of this name")
    units: EnumProperty(name="Units", default="SCENE", items=[
        ("SCENE", "Scene", "The scene's temperature unit")] + [
        (k, label, f"Labels in {label}") for k, (label, _, _) in UNITS.items()],
                        description="Unit of the legend's labels (the range is the same)")

    def execute(self, context):
        s = context.scene.thermal3d_display
        path = bpy.path.abspath(self.filepath)
        kw = scene_rules(s).legend_kwargs()
        if self.units != "SCENE":
            kw["units"] = self.units
        try:
            check_new(path, self.overwrite, "the legend file", folder=False,
                      hint=thermal_scene.OVERWRITE_FILE_HINT)
            colorbar.write_legend_png(path, s.range_min, s.range_max, s.palette,
                                      width=self.width, height=self.height, reverse=s.reverse,
                                      overwrite=self.overwrite, **kw)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class THERMAL3D_OT_mask_preview(bpy.types.Operator):
    """Preview the image mask (normalised threshold, largest warm component) on one
    radiometric image: removed pixels darkened, the kept area outlined"""

    bl_idname = "thermal3d.mask_preview"
    bl_label = "Preview Image Mask"
    bl_options = {"REGISTER"}

    filepath: StringProperty(name="Radiometric Image", subtype="FILE_PATH")
    filter_glob: StringProperty(default="*.tif;*.tiff", options={"HIDDEN"})
    threshold: FloatProperty(name="Threshold", default=0.8, min=0.0, max=1.0,
                             description="Share of the image's normalised range the mask keeps")
    units: StringProperty(name="Units", default="",
                          description="Units if they cannot be detected (e.g. centikelvin)")

    def invoke(self, context, event):
        if self.filepath or context.window is None or bpy.app.background:
            return self.execute(context)
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ..addon.radiometry.rasters import read_radiometric

        try:
            img = read_radiometric(bpy.path.abspath(self.filepath), units=self.units or None)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        spec = masks.MaskSpec(mode="threshold", threshold=self.threshold)
        rgb = masks.preview(img.celsius, spec)
        keep = masks.image_mask(img.celsius, spec)
        name = f"Mask preview {os.path.basename(self.filepath)}"
        old = bpy.data.images.get(name)
        if old is not None:
            bpy.data.images.remove(old)
        out = thermal_scene.color_image(name, rgb)
        out["thermal3d_mask"] = json.dumps({**spec.as_dict(), "kept": int(keep.sum())})
        for area in (context.screen.areas if context.screen else []):
            if area.type == "IMAGE_EDITOR":
                area.spaces.active.image = out
        self.report({"INFO"}, f"{int(keep.sum())} of {keep.size} pixels kept")
        return {"FINISHED"}


class THERMAL3D_OT_range_save(bpy.types.Operator, ExportHelper):
    """Save the palette and range to a small JSON file, to give other models and sessions
    exactly the same colours (Load Range)"""

    bl_idname = "thermal3d.range_save"
    bl_label = "Save Range"
    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def execute(self, context):
        s = context.scene.thermal3d_display
        path = bpy.path.abspath(self.filepath)
        if os.path.exists(path):
            self.report({"ERROR"}, f"{path}: the file already exists. Choose another name; "
                                   "nothing was overwritten.")
            return {"CANCELLED"}
        palettes.RangeLock(s.range_min, s.range_max, s.palette, bool(s.reverse)).save(path)
        return {"FINISHED"}


class THERMAL3D_OT_range_load(bpy.types.Operator):
    """Load a saved palette and range and lock it, so this model is shown exactly like the
    one it was saved from"""

    bl_idname = "thermal3d.range_load"
    bl_label = "Load Range"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="File", subtype="FILE_PATH")
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        try:
            lock = palettes.RangeLock.load(bpy.path.abspath(self.filepath))
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        s = context.scene.thermal3d_display
        s.lock = False
        s.palette = palettes.palette_name(lock.palette)
        s.reverse = lock.reverse
        s.range_min, s.range_max = lock.vmin, lock.vmax
        s.lock = True
        return {"FINISHED"}


class THERMAL3D_OT_use_thermal_view(bpy.types.Operator):
    """Set the scene's view transform to Standard (no look, exposure 0, gamma 1), so the
    model shows the palette's colours as the colour bar and the legend do; AgX and Filmic
    tone-map them"""

    bl_idname = "thermal3d.use_thermal_view"
    bl_label = "Use Standard View Transform"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        was = use_thermal_view(context.scene)
        if was:
            self.report({"INFO"}, f"View transform: Standard (was {was}).")
        return {"FINISHED"}


#: Colours given to new isotherm bands in turn (sRGB 0..1).
BAND_COLOURS = [(0.0, 1.0, 1.0), (0.0, 1.0, 0.0), (1.0, 1.0, 0.0), (1.0, 0.5, 0.0),
                (0.5, 0.0, 1.0), (1.0, 0.41, 0.71), (0.5, 1.0, 0.0), (1.0, 1.0, 1.0)]


def _lists(context, which: str):
    """(collection, index property name, most items) of the Display settings' bands or
    alarms."""
    s = context.scene.thermal3d_display
    if which == "alarms":
        return s, s.alarms, "alarms_index", alarms.MAX_ALARMS
    return s, s.isotherms, "isotherms_index", palettes.MAX_BANDS


def _unique(name: str, items) -> str:
    taken = {i.name for i in items}
    if name not in taken:
        return name
    return next(f"{name} {k}" for k in range(2, len(taken) + 3) if f"{name} {k}" not in taken)


class THERMAL3D_OT_isotherm_add(bpy.types.Operator):
    """Add an isotherm band (at most 8: the material shows that many); later bands are
    drawn over earlier ones"""

    bl_idname = "thermal3d.isotherm_add"
    bl_label = "Add Isotherm Band"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s, items, index, most = _lists(context, "isotherms")
        if len(items) >= most:
            self.report({"ERROR"}, f"The model shows at most {most} isotherm bands: remove "
                                   "one first.")
            return {"CANCELLED"}
        prev = items[-1] if len(items) else None
        item = items.add()
        item["name"] = _unique(f"Band {len(items)}", items)
        if prev is not None:                    # the next 5 K above the last band
            item["low"], item["high"] = prev.high, prev.high + 5.0
        item["color"] = BAND_COLOURS[(len(items) - 1) % len(BAND_COLOURS)]
        setattr(s, index, len(items) - 1)
        s.use_isotherms = True                  # (its update applies the band)
        apply_display(s)
        return {"FINISHED"}


class THERMAL3D_OT_alarm_add(bpy.types.Operator):
    """Add a building-audit alarm: dew point (condensation or mould risk) or f_Rsi
    (insulation); alarms are drawn over the isotherm bands"""

    bl_idname = "thermal3d.alarm_add"
    bl_label = "Add Alarm"
    bl_options = {"REGISTER", "UNDO"}

    kind: EnumProperty(name="Kind", default="DEWPOINT", items=[
        ("DEWPOINT", "Dew Point", "Surfaces at or below the room air's dew point (plus a "
                                  "margin)"),
        ("FRSI", "f_Rsi", "Surfaces whose temperature factor is below a threshold")],
                       description="What the alarm marks")

    def execute(self, context):
        s, items, index, most = _lists(context, "alarms")
        if len(items) >= most:
            self.report({"ERROR"}, f"The model shows at most {most} alarms: remove one first.")
            return {"CANCELLED"}
        item = items.add()
        item["kind"] = 0 if self.kind == "DEWPOINT" else 1
        dew = self.kind == "DEWPOINT"
        item["name"] = _unique("Dew point" if dew else "f_Rsi", items)
        colour = alarms.DEW_COLOUR if dew else alarms.FRSI_COLOUR
        item["color"] = [c / 255.0 for c in colour]
        setattr(s, index, len(items) - 1)
        apply_display(s)
        return {"FINISHED"}


def _which():
    return EnumProperty(name="List", default="isotherms", items=[
        ("isotherms", "Isotherm Bands", "The isotherm bands"),
        ("alarms", "Alarms", "The building-audit alarms")], description="Which list")


class THERMAL3D_OT_display_item_remove(bpy.types.Operator):
    """Remove the active isotherm band or alarm"""

    bl_idname = "thermal3d.display_item_remove"
    bl_label = "Remove Band or Alarm"
    bl_options = {"REGISTER", "UNDO"}

    which: _which()

    def execute(self, context):
        s, items, index, _ = _lists(context, self.which)
        i = getattr(s, index)
        if not 0 <= i < len(items):
            return {"CANCELLED"}
        items.remove(i)
        setattr(s, index, max(0, min(i, len(items) - 1)))
        apply_display(s)
        return {"FINISHED"}


class THERMAL3D_OT_display_item_move(bpy.types.Operator):
    """Move the active isotherm band or alarm up or down the list: a later one is drawn over
    an earlier one"""

    bl_idname = "thermal3d.display_item_move"
    bl_label = "Move Band or Alarm"
    bl_options = {"REGISTER", "UNDO"}

    which: _which()
    direction: EnumProperty(name="Direction", default="UP", items=[
        ("UP", "Up", "Earlier: drawn under the next ones"),
        ("DOWN", "Down", "Later: drawn over the earlier ones")],
                            description="Where to move it")

    def execute(self, context):
        s, items, index, _ = _lists(context, self.which)
        i = getattr(s, index)
        j = i - 1 if self.direction == "UP" else i + 1
        if not (0 <= i < len(items) and 0 <= j < len(items)):
            return {"CANCELLED"}
        items.move(i, j)
        setattr(s, index, j)
        apply_display(s)
        return {"FINISHED"}


def _thermal_objects(scene):
    return [o for o in scene.objects if o.type == "MESH" and "thermal3d_atlas" in o.data]


class THERMAL3D_OT_alarm_areas(bpy.types.Operator):
    """Compute the surface area (m², on the 3D surface) and share of every isotherm band and
    alarm on the scene's thermal textures"""

    bl_idname = "thermal3d.alarm_areas"
    bl_label = "Compute Alarm Areas"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        s = context.scene.thermal3d_display
        return bool(len(s.isotherms) or len(s.alarms)) and bool(_thermal_objects(context.scene))

    def execute(self, context):
        s = context.scene.thermal3d_display
        Ts, As = [], []
        try:
            for obj in _thermal_objects(context.scene):
                _, _, T, areas = region_texels(obj)
                Ts.append(T)
                As.append(areas)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        T, A = np.concatenate(Ts), np.concatenate(As)
        bands = list(s.isotherms)
        valid = [a for a in s.alarms if definition_key(a)]
        got = alarms.rule_areas(T, A, [band_of(b) for b in bands],
                                [alarm_of(a) for a in valid])
        nan = float("nan")
        for key, items in (("isotherms", bands), ("alarms", valid)):
            names = alarms.unique_names(i.name for i in items)
            for item, name in zip(items, names):
                e = got[key][name]
                item.area_m2 = e["area_m2"]
                item.share = nan if e["share"] is None else e["share"]
                item.computed_for = definition_key(item)
        for a in s.alarms:
            if not definition_key(a):
                a.area_m2 = a.share = nan
                a.computed_for = ""
        s.areas_seen_m2 = got["area_seen_m2"]
        self.report({"INFO"}, f"Areas of {len(bands)} bands and {len(valid)} alarms on "
                              f"{got['area_seen_m2']:.2f} m² with a temperature")
        return {"FINISHED"}


@bpy.app.handlers.persistent
def migrate_on_load(_file=None) -> None:
    """After a .blend loads: an earlier version's single isotherm becomes the first band, and
    its materials get this version's colour rules (display_scene.apply_display)."""
    stale = False
    for m in thermal_materials():
        if "Below test" in m.node_tree.nodes and "Band 1 on" not in m.node_tree.nodes:
            thermal_scene.rebuild_rules(m)
            stale = True
    for sc in bpy.data.scenes:
        if migrate_isotherm(sc.thermal3d_display) or stale:
            apply_display(sc.thermal3d_display)
            stale = False


classes = (THERMAL3D_OT_set_range, THERMAL3D_OT_export_legend, THERMAL3D_OT_mask_preview,
           THERMAL3D_OT_range_save, THERMAL3D_OT_range_load, THERMAL3D_OT_use_thermal_view,
           THERMAL3D_OT_isotherm_add, THERMAL3D_OT_alarm_add, THERMAL3D_OT_display_item_remove,
           THERMAL3D_OT_display_item_move, THERMAL3D_OT_alarm_areas)

# Blender's own helper: registers in order, unregisters in reverse
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    if migrate_on_load not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(migrate_on_load)


def unregister():
    if migrate_on_load in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(migrate_on_load)
    _unregister_classes()
