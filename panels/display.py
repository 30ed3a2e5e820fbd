"""Thermal > Display: palette and temperature range of the Thermal 3D materials, live (the
settings: operators.properties; their effect on the nodes: operators.display_scene)."""

from __future__ import annotations

import bpy

from ..operators.display_scene import THERMAL_VIEW, thermal_materials
from ..operators.properties import prop_temperature


class THERMAL3D_PT_display(bpy.types.Panel):
    bl_idname = "THERMAL3D_PT_display"
    bl_label = "Display"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Thermal"

    def draw(self, context):
        layout = self.layout
        s = context.scene.thermal3d_display
        layout.use_property_split = True
        layout.prop(s, "palette")
        layout.prop(s, "reverse")
        col = layout.column(align=True)
        prop_temperature(col, context, s, "range_min")
        prop_temperature(col, context, s, "range_max")
        layout.prop(s, "lock")
        for use, col in (("use_below", "below_color"), ("use_above", "above_color")):
            row = layout.row()
            row.prop(s, use)
            row.prop(s, col, text="")
        layout.prop(s, "use_isotherm")
        if s.use_isotherm:
            col = layout.column(align=True)
            prop_temperature(col, context, s, "isotherm_min")
            prop_temperature(col, context, s, "isotherm_max")
            col.prop(s, "isotherm_color")
            col.prop(s, "isotherm_rest")
        row = layout.row(align=True)
        row.operator("thermal3d.set_range", text="2-98 %").mode = "PERCENTILE"
        row.operator("thermal3d.set_range", text="Region").mode = "ROI"
        row.operator("thermal3d.set_range", text="Images").mode = "IMAGES"
        row = layout.row(align=True)
        row.operator("thermal3d.range_save", icon="FILE_TICK")
        row.operator("thermal3d.range_load", icon="FILE_FOLDER")
        layout.operator("thermal3d.export_legend", icon="IMAGE_DATA")
        layout.operator("thermal3d.mask_preview", icon="MOD_MASK")
        row = layout.row()
        row.prop(s, "show_colorbar")
        row.prop(s, "colorbar_position", text="")
        if not thermal_materials():
            layout.label(text="No thermal texture yet: project the images first.",
                         icon="INFO")
            return
        view = context.scene.view_settings
        if view.view_transform != THERMAL_VIEW or view.look != "None":
            box = layout.box()
            box.label(text=f"View transform '{view.view_transform}' alters the palette's "
                           "colours", icon="ERROR")
            box.operator("thermal3d.use_thermal_view", icon="COLOR")
        elif context.scene.get("thermal3d_view_was"):
            layout.label(text=f"View transform set to Standard for thermal display (was "
                              f"{context.scene['thermal3d_view_was']})", icon="INFO")


classes = (THERMAL3D_PT_display,)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
