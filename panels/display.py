"""Thermal > Display: palette and temperature range of the Thermal 3D materials, isotherm
bands and building-audit alarms, live (the settings: operators.properties; their effect on
the nodes: operators.display_scene)."""

from __future__ import annotations

import math

import bpy

from ..addon.inspection.alarms import dew_point, mould_limit
from ..operators.display_scene import (
    THERMAL_VIEW,
    alarm_error,
    alarm_of,
    definition_key,
    thermal_materials,
)
from ..operators.properties import prop_temperature


def _area_text(item) -> str:
    """The item's area and share, or what to do for them."""
    if not item.computed_for or math.isnan(item.area_m2):
        return "area: Compute Alarm Areas"
    stale = " (changed: compute again)" if item.computed_for != definition_key(item) else ""
    share = "" if math.isnan(item.share) else f", {item.share * 100:.1f} %"
    return f"{item.area_m2:.2f} m²{share}{stale}"


class THERMAL3D_UL_isotherms(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property,
                  index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "enabled", text="")
        row.prop(item, "color", text="")
        row.prop(item, "name", text="", emboss=False)
        row.label(text=item.kind.title())


class THERMAL3D_UL_alarms(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property,
                  index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "enabled", text="")
        row.prop(item, "color", text="")
        row.prop(item, "name", text="", emboss=False)
        row.label(text="Dew Point" if item.kind == "DEWPOINT" else "f_Rsi",
                  icon="ERROR" if alarm_error(item) else "NONE")


def _list(layout, s, kind: str, ul: str, add_op: str) -> None:
    """A UI list of the bands or alarms with add, remove, move buttons beside it."""
    row = layout.row()
    row.template_list(ul, "", s, kind, s, f"{kind}_index", rows=3)
    col = row.column(align=True)
    if kind == "alarms":
        col.operator_menu_enum(add_op, "kind", text="", icon="ADD")
    else:
        col.operator(add_op, text="", icon="ADD")
    col.operator("thermal3d.display_item_remove", text="", icon="REMOVE").which = kind
    col.separator()
    up = col.operator("thermal3d.display_item_move", text="", icon="TRIA_UP")
    up.which, up.direction = kind, "UP"
    down = col.operator("thermal3d.display_item_move", text="", icon="TRIA_DOWN")
    down.which, down.direction = kind, "DOWN"


def _draw_band(layout, context, b) -> None:
    col = layout.column(align=True)
    col.prop(b, "kind")
    if b.kind != "BELOW":
        prop_temperature(col, context, b, "low")
    if b.kind != "ABOVE":
        prop_temperature(col, context, b, "high")
    col.label(text=_area_text(b))


def _draw_alarm(layout, context, a) -> None:
    col = layout.column(align=True)
    col.prop(a, "kind")
    if a.kind == "DEWPOINT":
        prop_temperature(col, context, a, "air_C")
        col.prop(a, "humidity")
        col.prop(a, "margin_preset")
        col.prop(a, "margin")
    else:
        prop_temperature(col, context, a, "inside_C")
        prop_temperature(col, context, a, "outside_C")
        col.prop(a, "threshold")
    err = alarm_error(a)
    if err:
        col.label(text=err, icon="ERROR")
        return
    al = alarm_of(a)
    if a.kind == "DEWPOINT":
        col.label(text=f"Dew point {dew_point(al.air_C, al.humidity_percent):.1f} °C; 80 % "
                       f"surface humidity at {mould_limit(al.air_C, al.humidity_percent):.1f}"
                       " °C")
    else:
        col.label(text=f"f_Rsi {al.threshold:g} at {al.limit_C:.1f} °C")
        for w in al.warnings():
            col.label(text=w, icon="INFO")
    col.label(text=_area_text(a))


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
        box = layout.box()
        row = box.row()
        row.prop(s, "use_isotherms")
        row.prop(s, "isotherm_rest", text="")
        _list(box, s, "isotherms", "THERMAL3D_UL_isotherms", "thermal3d.isotherm_add")
        if 0 <= s.isotherms_index < len(s.isotherms):
            _draw_band(box, context, s.isotherms[s.isotherms_index])
        box = layout.box()
        box.label(text="Building-Audit Alarms", icon="ERROR")
        _list(box, s, "alarms", "THERMAL3D_UL_alarms", "thermal3d.alarm_add")
        if 0 <= s.alarms_index < len(s.alarms):
            _draw_alarm(box, context, s.alarms[s.alarms_index])
        box.operator("thermal3d.alarm_areas", icon="MOD_MASK")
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


classes = (THERMAL3D_UL_isotherms, THERMAL3D_UL_alarms, THERMAL3D_PT_display)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
