"""Thermal > Inspect: regions of interest (kept in the .blend) with their statistics."""

from __future__ import annotations

import json

import bpy


class THERMAL3D_UL_regions(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property,
                  index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=item.name, icon="SELECT_SET")
        row.label(text=f"{item.mean:.2f} °C")
        row.label(text=f"{item.area_m2:.2f} m²")


def _num(v, f=".2f", sign=False):
    if v is None:
        return "n/a"
    return format(v, ("+" if sign else "") + f)


def _draw_validation(box, v) -> None:
    """Bias, RMSE and R² of the last validation report of the object."""
    sm = v.get("summary", {})
    box.label(text=f"Validation ({v.get('texture', '')} texture): {sm.get('ok', 0)} of "
                   f"{sm.get('points', 0)} points complete", icon="CHECKMARK")
    for pair, s in v.get("stats", {}).items():
        box.label(text=f"{pair}: bias {_num(s.get('bias'), sign=True)}, RMSE "
                       f"{_num(s.get('rmse'))} °C, R² {_num(s.get('r2'), '.3f')} "
                       f"(n {s.get('n', 0)})")


class THERMAL3D_PT_inspect(bpy.types.Panel):
    bl_idname = "THERMAL3D_PT_inspect"
    bl_label = "Inspect"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Thermal"

    def draw(self, context):
        layout = self.layout
        sc = context.scene
        row = layout.row(align=True)
        row.operator("thermal3d.probe", icon="EYEDROPPER")
        row.operator("thermal3d.measure_point", text="Point at Cursor", icon="EMPTY_AXIS")
        layout.operator("thermal3d.profile", icon="GRAPH")
        row = layout.row()
        row.template_list("THERMAL3D_UL_regions", "", sc, "thermal3d_regions", sc,
                          "thermal3d_regions_index")
        col = row.column(align=True)
        col.operator("thermal3d.roi_add", text="", icon="ADD")
        col.operator("thermal3d.roi_remove", text="", icon="REMOVE")
        layout.operator("thermal3d.roi_export", icon="EXPORT")
        layout.operator("thermal3d.validation_report", icon="CHECKMARK")
        box = layout.box()
        box.label(text="Deliver", icon="EXPORT")
        col = box.column(align=True)
        col.operator("thermal3d.export_orthophoto", icon="IMAGE_DATA")
        col.operator("thermal3d.export_points", icon="POINTCLOUD_DATA")
        col.operator("thermal3d.export_viewer", icon="WORLD")
        col.operator("thermal3d.survey_report", icon="DOCUMENTS")
        obj = context.active_object
        if obj is not None and "thermal3d_validation" in obj:
            _draw_validation(layout.box(), json.loads(obj["thermal3d_validation"]))
        if sc.thermal3d_regions and 0 <= sc.thermal3d_regions_index < len(sc.thermal3d_regions):
            r = sc.thermal3d_regions[sc.thermal3d_regions_index]
            box = layout.box()
            box.label(text=f"{r.name} ({r.source})")
            box.label(text=f"min {r.min:.2f}  max {r.max:.2f}  median {r.median:.2f} °C")
            box.label(text=f"std {r.std:.2f} °C  area {r.area_m2:.2f} m²")
            st = json.loads(r.stats_json) if r.stats_json else {}
            for kind in ("isotherms", "alarms"):
                for name, e in (st.get(kind) or {}).items():
                    share = "" if e.get("share") is None else f" ({e['share'] * 100:.1f} %)"
                    box.label(text=f"{name}: {e.get('area_m2') or 0.0:.2f} m²{share}")
            if len(sc.thermal3d_regions) > 1:
                ref = sc.thermal3d_regions[0 if sc.thermal3d_regions_index else 1]
                box.label(text=f"ΔT to {ref.name}: {r.mean - ref.mean:+.2f} °C (means)")


classes = (THERMAL3D_UL_regions, THERMAL3D_PT_inspect)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
