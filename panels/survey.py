"""Thermal > Survey panel: import, the surveys in the scene, the camera to look through."""

import json

import bpy

from ..operators import survey_scene


def _norm(v) -> float:
    return sum(float(x) ** 2 for x in v) ** 0.5


class THERMAL3D_PT_survey(bpy.types.Panel):
    bl_idname = "THERMAL3D_PT_survey"
    bl_label = "Survey"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Thermal"

    def draw(self, context):
        layout = self.layout
        col = layout.column(align=True)
        col.operator("thermal3d.import_colmap", text="Import COLMAP", icon="IMPORT")
        col.operator("thermal3d.import_bundler", text="Import Bundler", icon="IMPORT")
        col.operator("thermal3d.import_metashape", text="Import Metashape", icon="IMPORT")
        col.operator("thermal3d.import_mesh", text="Import Mesh", icon="MESH_DATA")
        col.operator("thermal3d.derive_rig_cameras", text="Thermal Cameras from Rig",
                     icon="CON_CHILDOF")
        col.operator("thermal3d.convert_images", text="Convert Thermal Images",
                     icon="IMAGE_DATA")
        surveys = [c for c in bpy.data.collections if survey_scene.SURVEY_PROP in c]
        if not surveys:
            layout.label(text="No survey in this file yet.", icon="INFO")
        for c in surveys:
            meta = c[survey_scene.SURVEY_PROP]
            box = layout.box()
            box.label(text=c.name, icon="OUTLINER_COLLECTION")
            box.label(text=f"{meta.get('views', 0)} cameras · {meta.get('format', '')}")
            if "thermal3d_rig" in c:
                rig = json.loads(c["thermal3d_rig"])
                box.label(text=f"rig: {rig['n_pairs']} pairs, lever "
                               f"{_norm(rig['lever_arm_m']) * 1000:.0f} mm; unpaired "
                               f"{len(rig['unpaired_visible'])} visible, "
                               f"{len(rig['unpaired_thermal'])} thermal", icon="CON_CHILDOF")
            if "markers_rms_px" in meta:
                box.label(text=f"markers: {meta['markers_rms_px']:.2f} px RMS "
                               f"({meta['markers_count']} measurements)", icon="EMPTY_AXIS")
        obj = context.active_object
        row = layout.row()
        row.enabled = bool(surveys)
        row.operator("thermal3d.set_scene_camera", icon="VIEW_CAMERA")
        row = layout.row()
        row.enabled = bool(surveys) and obj is not None and obj.type == "MESH"
        row.operator("thermal3d.project_interactive", icon="TEXTURE")
        if obj is not None and obj.type == "CAMERA" and survey_scene.PROP in obj.data:
            d = obj.data[survey_scene.PROP]
            box = layout.box()
            box.label(text=str(d.get("image_name", obj.name)), icon="IMAGE_DATA")
            box.label(text=f"{d['model']} · {d['width']} x {d['height']} px")
            box.operator("thermal3d.open_thermogram", icon="IMAGE_DATA")


classes = (THERMAL3D_PT_survey,)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
