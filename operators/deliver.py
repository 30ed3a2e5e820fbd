"""Deliverables from a thermal texture object: orthophoto, attributed point cloud, viewer.

Thin glue: the engine (addon.delivery.orthophoto, addon.delivery.pointcloud, addon.delivery.viewer)
does the work on the object's atlas (world space) and temperatures (the corrected ones after Apply
Correction); views and spread come from the object's temperature.exr when it is on disk.
"""

from __future__ import annotations

import os
import tempfile

import bpy
import numpy as np
from bpy.props import BoolProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..addon.errors import SurveyError
from ..addon.outputs import check_new
from .thermal_scene import (
    OVERWRITE_FILE_HINT,
    active_thermal_object,
    atlas_from_object,
    exr_path,
    texture_of,
)


def channels_of(obj) -> dict:
    """{'T': °C (corrected if applied), 'n', 'std' (from temperature.exr when found)}."""
    from ..addon.formats.exr import read_exr

    chans = {"T": texture_of(obj)}
    mat = next((m for m in obj.data.materials if m and "thermal3d_palette" in m), None)
    try:
        exr = exr_path(mat)          # the projection's, recorded on the material
    except SurveyError:
        exr = None
    if exr:
        data, _ = read_exr(exr)
        if data["T"].shape == chans["T"].shape:
            for name in ("n", "std"):
                if name in data:
                    chans[name] = data[name]
    return chans


def _camera_centres(context) -> np.ndarray | None:
    cs = [np.array(o.matrix_world.translation) for o in context.scene.objects
          if o.type == "CAMERA" and "thermal3d" in o.data]
    return np.array(cs) if cs else None


def _display(context):
    s = context.scene.thermal3d_display
    return s.palette, s.reverse, (s.range_min, s.range_max)


class _ThermalObjectOperator:
    @classmethod
    def poll(cls, context):
        return active_thermal_object(context) is not None


class THERMAL3D_OT_export_orthophoto(_ThermalObjectOperator, bpy.types.Operator, ExportHelper):
    """Write a thermal orthophoto of a façade: a plane fitted to the selected faces (the
    largest façade the cameras see when none is selected), float32 °C TIFF (NaN = no data)
    and a colour PNG with scale bar and legend beside it"""

    bl_idname = "thermal3d.export_orthophoto"
    bl_label = "Export Orthophoto"
    filename_ext = ".tif"
    filter_glob: StringProperty(default="*.tif;*.tiff", options={"HIDDEN"})
    pixel_mm: FloatProperty(name="Pixel Size (mm)", default=10.0, min=0.1, max=10000.0,
                            description="Orthophoto pixel size (mm)")
    max_depth: FloatProperty(name="Depth Window (m)", default=0.5, min=0.0,
                             description="Only surface within this distance of the plane "
                                         "(0 = everything in front of it)")
    png: BoolProperty(name="Colour PNG", default=True,
                      description="Also write a colour PNG with scale bar and legend")

    def execute(self, context):
        from ..addon.delivery import orthophoto

        obj = active_thermal_object(context)
        path = bpy.path.abspath(self.filepath)
        png = os.path.splitext(path)[0] + ".png"
        try:
            for p in (path, png) if self.png else (path,):
                if os.path.exists(p):
                    raise SurveyError("the file already exists.", p,
                                      hint="Choose another file name; nothing was written.")
            atlas = atlas_from_object(obj)
            sel = np.zeros(len(obj.data.polygons), bool)
            obj.data.polygons.foreach_get("select", sel)
            faces = sel if sel.any() else None
            eyes = _camera_centres(context)
            fit = faces if faces is not None else \
                orthophoto.dominant_facade(atlas.vertices, atlas.faces, eyes)
            plane = orthophoto.plane_from_faces(atlas.vertices, atlas.faces, fit, toward=eyes)
            o = orthophoto.orthophoto(atlas.vertices, atlas.faces, atlas, channels_of(obj),
                                      plane, self.pixel_mm / 1000.0,
                                      max_depth=self.max_depth or None, faces=faces)
            orthophoto.write_ortho_tiff(path, o)
            if self.png:
                palette, reverse, (vmin, vmax) = _display(context)
                orthophoto.write_ortho_png(png, o, palette, vmin, vmax, reverse=reverse,
                                           title=obj.name)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        cov = float(np.isfinite(o.T).mean())
        self.report({"INFO"}, f"Orthophoto {o.T.shape[1]} x {o.T.shape[0]} px at "
                              f"{self.pixel_mm:g} mm ({cov:.0%} with data): {path}")
        return {"FINISHED"}


class THERMAL3D_OT_export_points(_ThermalObjectOperator, bpy.types.Operator, ExportHelper):
    """Write a PLY point cloud with float 'temperature', 'views' and 'spread' properties
    (CloudCompare scalar fields), at the mesh's vertices or at the points of a given PLY"""

    bl_idname = "thermal3d.export_points"
    bl_label = "Export Point Cloud"
    filename_ext = ".ply"
    filter_glob: StringProperty(default="*.ply", options={"HIDDEN"})
    cloud: StringProperty(name="Sample at Points of", subtype="FILE_PATH",
                          description="A PLY point cloud to attribute (empty: the mesh's "
                                      "vertices)")
    max_distance: FloatProperty(name="Max Distance (m)", default=0.25, min=0.0,
                                description="Points farther from the mesh get no value")
    drop_nan: BoolProperty(name="Drop Points Without Data", default=False,
                           description="Leave out the points without a temperature")

    def execute(self, context):
        from ..addon.delivery import pointcloud

        obj = active_thermal_object(context)
        path = bpy.path.abspath(self.filepath)
        try:
            atlas = atlas_from_object(obj)
            pts = None
            if self.cloud:
                pts, _, _ = pointcloud.read_ply(bpy.path.abspath(self.cloud))
            s = pointcloud.sample_texture_at(atlas.vertices, atlas.faces, atlas,
                                             channels_of(obj), points=pts,
                                             max_distance=self.max_distance or None)
            info = pointcloud.write_ply(path, s.xyz, s.fields(), drop_nan=self.drop_nan)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"{info['points']} points written: {path}")
        return {"FINISHED"}


class THERMAL3D_OT_export_viewer(_ThermalObjectOperator, bpy.types.Operator, ExportHelper):
    """Write a self-contained HTML viewer (orbit, palette, range, °C under the cursor) of the
    active thermal object, that opens offline in any browser"""

    bl_idname = "thermal3d.export_viewer"
    bl_label = "Export Web Viewer"
    filename_ext = ".html"
    filter_glob: StringProperty(default="*.html", options={"HIDDEN"})
    glb: BoolProperty(name="Also Write the GLB", default=True,
                      description="Also write the GLB next to the viewer")

    def execute(self, context):
        from ..addon.delivery import viewer
        from .gltf_export import export_thermal_glb

        obj = active_thermal_object(context)
        path = bpy.path.abspath(self.filepath)
        glb = os.path.splitext(path)[0] + ".glb"
        try:
            if os.path.exists(path):
                raise SurveyError("the viewer file already exists.", path,
                                  hint="Choose another file name.")
            if self.glb and os.path.exists(glb):
                raise SurveyError("the GLB beside the viewer already exists.", glb,
                                  hint="Choose another file name or untick 'Also Write "
                                       "the GLB'.")
            with tempfile.TemporaryDirectory() as tmp:
                tmp_glb = os.path.join(tmp, "model.glb")
                export_thermal_glb(obj, tmp_glb)
                with open(tmp_glb, "rb") as f:
                    data = f.read()
            viewer.write_viewer(path, data, {"title": f"{obj.name} – Thermal 3D"})
            if self.glb:
                with open(glb, "xb") as f:
                    f.write(data)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Viewer written: {path}")
        return {"FINISHED"}


class THERMAL3D_OT_export_glb(_ThermalObjectOperator, bpy.types.Operator, ExportHelper):
    """Write the active thermal object as the batch's model.glb: the palette texture over the
    display range, the lossless temperature data texture, the legend and the metadata"""

    bl_idname = "thermal3d.export_glb"
    bl_label = "Export Thermal glTF"
    filename_ext = ".glb"
    filter_glob: StringProperty(default="*.glb", options={"HIDDEN"})
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace an existing file of this name")

    def execute(self, context):
        from .gltf_export import export_thermal_glb

        obj = active_thermal_object(context)
        path = bpy.path.abspath(self.filepath)
        try:
            check_new(path, self.overwrite, "the GLB file", folder=True,
                      hint=OVERWRITE_FILE_HINT)
            export_thermal_glb(obj, path)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Thermal glTF written: {path}")
        return {"FINISHED"}


class TOPBAR_MT_thermal3d_export(bpy.types.Menu):
    """File > Export > Thermal 3D: the deliverables of the active thermal object."""

    bl_idname = "TOPBAR_MT_thermal3d_export"
    bl_label = "Thermal 3D"

    def draw(self, context):
        layout = self.layout
        layout.operator(THERMAL3D_OT_export_glb.bl_idname, text="Thermal glTF (.glb)")
        layout.operator(THERMAL3D_OT_export_orthophoto.bl_idname, text="Orthophoto (.tif)")
        layout.operator(THERMAL3D_OT_export_points.bl_idname, text="Point Cloud (.ply)")
        layout.operator(THERMAL3D_OT_export_viewer.bl_idname, text="Web Viewer (.html)")


def menu_export(self, context):
    self.layout.menu(TOPBAR_MT_thermal3d_export.bl_idname)


classes = (THERMAL3D_OT_export_orthophoto, THERMAL3D_OT_export_points,
           THERMAL3D_OT_export_viewer, THERMAL3D_OT_export_glb, TOPBAR_MT_thermal3d_export)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.TOPBAR_MT_file_export.append(menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(menu_export)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
