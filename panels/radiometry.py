"""Thermal > Radiometry: the settings of the emissivity / reflected-temperature correction."""

from __future__ import annotations

import bpy

from ..operators.properties import prop_temperature


class THERMAL3D_UL_emissivity(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property,
                  index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=item.material, icon="MATERIAL")
        row.prop(item, "preset", text="")
        row.prop(item, "emissivity", text="")


class THERMAL3D_PT_radiometry(bpy.types.Panel):
    bl_idname = "THERMAL3D_PT_radiometry"
    bl_label = "Radiometry"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Thermal"

    def draw(self, context):
        layout = self.layout
        s = context.scene.thermal3d_radiometry
        layout.use_property_split = True
        for p in ("model", "emissivity", "reflected_C", "image_emissivity",
                  "use_image_reflected"):
            prop_temperature(layout, context, s, p)
        if s.use_image_reflected:
            prop_temperature(layout, context, s, "image_reflected_C")
        layout.prop(s, "view_angle")
        if s.view_angle:
            layout.prop(s, "view_angle_model")
        layout.prop(s, "use_atmosphere")
        if s.use_atmosphere:
            prop_temperature(layout, context, s, "atmosphere_C")
            layout.prop(s, "humidity")
        layout.operator("thermal3d.material_emissivity_sync", icon="MATERIAL")
        layout.template_list("THERMAL3D_UL_emissivity", "", s, "materials", s,
                             "materials_index", rows=3)
        row = layout.row(align=True)
        row.operator("thermal3d.correction_apply", icon="CHECKMARK")
        row.operator("thermal3d.correction_revert", icon="LOOP_BACK")


classes = (THERMAL3D_UL_emissivity, THERMAL3D_PT_radiometry)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
