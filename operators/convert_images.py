"""'Convert Thermal Images': radiometric images -> °C TIFFs and alignment JPEGs, as
scripts/thermal_images.py does (the engine: addon.radiometry.convert). Changes files only,
not the scene."""

from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, \
    StringProperty

from ..addon.errors import SurveyError
from ..addon.radiometry.convert import FOLDER_EXTS, convert_many
from .project import UNIT_ITEMS

OVERWRITE_HINT = "Tick Overwrite or choose another output folder."
DEFAULT_FOLDER = "converted"


class THERMAL3D_OT_convert_images(bpy.types.Operator):
    """Convert radiometric images (TIFFs, FLIR R-JPEGs; DJI R-JPEGs with DJI's Thermal SDK)
    into float32 °C TIFFs and/or 8-bit contrast-enhanced JPEGs with their EXIF, for COLMAP or
    Metashape to align; the same stems, so the aligned cameras find their °C TIFFs"""

    bl_idname = "thermal3d.convert_images"
    bl_label = "Convert Thermal Images"
    bl_options = {"REGISTER"}

    directory: StringProperty(name="Folder", subtype="DIR_PATH",
                              description="Folder of the images (all of its images when none "
                                          "is selected)")
    files: CollectionProperty(type=bpy.types.OperatorFileListElement,
                              options={"HIDDEN", "SKIP_SAVE"})
    filter_glob: StringProperty(default=";".join("*" + e for e in FOLDER_EXTS),
                                options={"HIDDEN"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN"})
    output_dir: StringProperty(
        name="Output Folder", subtype="DIR_PATH", default="",
        description=f"Where <stem>.tiff and sfm/<stem>.jpg are written (empty: a folder "
                    f"'{DEFAULT_FOLDER}' in the images' folder)")
    tiff: BoolProperty(name="°C TIFFs", default=True,
                       description="<stem>.tiff: float32 °C, NaN = unusable, units and source "
                                   "in the GDAL metadata, the original EXIF")
    sfm: BoolProperty(name="Alignment JPEGs", default=False,
                      description="sfm/<stem>.jpg: 8-bit, locally contrast-enhanced (CLAHE), "
                                  "with the original EXIF, for COLMAP or Metashape")
    units: EnumProperty(name="Units", items=UNIT_ITEMS, default="AUTO",
                        description="How the raw values become °C")
    scale: FloatProperty(name="Scale", default=1.0, description="°C = raw · scale + offset")
    offset: FloatProperty(name="Offset", default=0.0, description="°C = raw · scale + offset")
    dji_sdk: StringProperty(name="DJI Thermal SDK", subtype="DIR_PATH", default="",
                            description="Folder of DJI's Thermal SDK, for DJI R-JPEGs")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace existing outputs")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        for p in ("output_dir", "tiff", "sfm", "units"):
            layout.prop(self, p)
        if self.units == "LINEAR":
            layout.prop(self, "scale")
            layout.prop(self, "offset")
        layout.prop(self, "dji_sdk")
        layout.prop(self, "overwrite")

    def execute(self, context):
        folder = bpy.path.abspath(self.directory) if self.directory else ""
        inputs = [os.path.join(folder, f.name) for f in self.files if f.name]
        if not inputs and folder:
            inputs = [folder]
        if not inputs:
            self.report({"ERROR"}, "Choose the images or their folder.")
            return {"CANCELLED"}
        out = bpy.path.abspath(self.output_dir) if self.output_dir else \
            os.path.join(folder or os.path.dirname(inputs[0]), DEFAULT_FOLDER)
        if out.startswith("//") or not os.path.isabs(out):
            self.report({"ERROR"}, "The output folder is relative to an unsaved .blend file: "
                                   "save the .blend first or choose an absolute folder.")
            return {"CANCELLED"}
        linear = self.units == "LINEAR"
        try:
            result = convert_many(
                inputs, out, tiff=self.tiff, sfm=self.sfm,
                units=None if self.units in ("AUTO", "LINEAR") else self.units,
                scale=self.scale if linear else None, offset=self.offset if linear else None,
                dji_sdk=bpy.path.abspath(self.dji_sdk) if self.dji_sdk else None,
                overwrite=self.overwrite, hint=OVERWRITE_HINT)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        for e in result.failed:
            self.report({"WARNING"}, str(e))
        summary = result.summary()
        if not result.records:
            self.report({"ERROR"}, summary[0].upper() + summary[1:])
            return {"CANCELLED"}
        self.report({"WARNING" if result.failed else "INFO"},
                    summary[0].upper() + summary[1:])
        return {"FINISHED"}


classes = (THERMAL3D_OT_convert_images,)

register, unregister = bpy.utils.register_classes_factory(classes)
