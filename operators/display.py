"""Display operators: set the range automatically, export the legend, preview image masks."""

from __future__ import annotations

import json
import os

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..addon.display import colorbar, palettes
from ..addon.errors import SurveyError
from ..addon.images import masks
from ..addon.outputs import check_new
from ..addon.pipeline import images_range
from . import thermal_scene
from .display_scene import thermal_materials, use_thermal_view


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
    """Write the colour-bar legend (palette, ticks, °C) as a PNG of the chosen size"""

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

    def execute(self, context):
        s = context.scene.thermal3d_display
        path = bpy.path.abspath(self.filepath)
        try:
            check_new(path, self.overwrite, "the legend file", folder=False,
                      hint=thermal_scene.OVERWRITE_FILE_HINT)
            colorbar.write_legend_png(path, s.range_min, s.range_max, s.palette,
                                      width=self.width, height=self.height, reverse=s.reverse,
                                      overwrite=self.overwrite)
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


classes = (THERMAL3D_OT_set_range, THERMAL3D_OT_export_legend, THERMAL3D_OT_mask_preview,
           THERMAL3D_OT_range_save, THERMAL3D_OT_range_load, THERMAL3D_OT_use_thermal_view)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
