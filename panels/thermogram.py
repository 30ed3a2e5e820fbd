"""The Image Editor's sidebar tab "Thermal" (N) for a survey camera's thermogram: the
measurement tools, the list of measurements with their readouts (in the scene's temperature
unit) and their link to the model; the header's tool buttons; and, in the 3D viewport's
Inspect panel, where the active measurement point falls in the images."""

from __future__ import annotations

import math

import bpy

from ..operators import thermogram_scene as tg

TOOLS = (("SPOT", "LAYER_ACTIVE"), ("BOX", "MESH_PLANE"), ("ELLIPSE", "MESH_CIRCLE"),
         ("LINE", "IPO_LINEAR"))


def _camera(context):
    space = context.space_data
    return tg.camera_of_image(getattr(space, "image", None))


def _tools(layout, text: bool = True) -> None:
    row = layout.row(align=True)
    for kind, icon in TOOLS:
        op = row.operator("thermal3d.thermogram_place", text=kind.title() if text else "",
                          icon=icon)
        op.kind = kind


def draw_header(self, context):
    """The tool buttons in the Image Editor's header, when it shows a thermogram."""
    if _camera(context) is not None:
        _tools(self.layout, text=False)


class THERMAL3D_UL_measurements(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property,
                  index=0, flt_flag=0):
        row = layout.row(align=True)
        icon = dict(TOOLS).get(item.kind, "DOT")
        row.label(text=item.name, icon=icon)
        sc = context.scene
        row.label(text=tg.fmt(item.T, sc) if item.kind == "SPOT" else
                  f"{tg.fmt(item.mean, sc)} (max {tg.fmt(item.max, sc)})")


def _num(v, f=".2f", unit=""):
    return "–" if v is None or not math.isfinite(v) else f"{v:{f}}{unit}"


def draw_link(layout, link, scene) -> None:
    """The model's side of a measurement: T_2D and T_3D side by side, the point, distance,
    view angle, occlusion and views."""
    if link is None:
        layout.label(text="No link to the model (the survey has no mesh)", icon="INFO")
        return
    if link["status"] != "ok":
        layout.label(text=f"Model: {link['reason']}", icon="INFO")
        return
    col = layout.column(align=True)
    col.label(text=f"T_2D {tg.fmt(link['T_2D'], scene)}   T_3D {tg.fmt(link['T_3D'], scene)}",
              icon="LINKED")
    col.label(text=f"ΔT (3D − 2D) {_num(link['dT_3D_2D'], '+.2f', ' K')}")
    x, y, z = link["xyz"]
    col.label(text=f"point {x:.3f}, {y:.3f}, {z:.3f} m")
    col.label(text=f"distance {_num(link['distance_m'], '.2f', ' m')}, angle "
                   f"{_num(link['angle_deg'], '.1f', '°')}")
    seen = "seen by this camera" if link["seen"] else f"not used: {link['reason']}"
    n = link.get("n_views")
    col.label(text=f"first surface, {seen}; fused from "
                   f"{'–' if n is None else int(n)} views")


class THERMAL3D_PT_thermogram(bpy.types.Panel):
    bl_idname = "THERMAL3D_PT_thermogram"
    bl_label = "Thermogram"
    bl_space_type = "IMAGE_EDITOR"
    bl_region_type = "UI"
    bl_category = "Thermal"

    @classmethod
    def poll(cls, context):
        return _camera(context) is not None

    def draw(self, context):
        layout = self.layout
        obj = _camera(context)
        rec = obj.thermal3d_thermogram
        sc = context.scene
        layout.label(text=obj.name, icon="CAMERA_DATA")
        col = layout.column(align=True)
        col.label(text=f"{rec.units}")
        col.label(text=f"range {tg.fmt(rec.range_min, sc)} – {tg.fmt(rec.range_max, sc)}")
        col.label(text=f"hottest {tg.fmt(rec.hot[2], sc)} at ({rec.hot[0]:.1f}, "
                       f"{rec.hot[1]:.1f}) px")
        col.label(text=f"coldest {tg.fmt(rec.cold[2], sc)} at ({rec.cold[0]:.1f}, "
                       f"{rec.cold[1]:.1f}) px")
        row = layout.row(align=True)
        row.operator("thermal3d.open_thermogram", text="Reload", icon="FILE_REFRESH").camera = \
            obj.name
        row.operator("thermal3d.thermogram_recolour", icon="COLOR").camera = obj.name
        _tools(layout)
        row = layout.row(align=True)
        row.prop(rec, "show_extremes")
        row.prop(rec, "show_points")
        row = layout.row()
        row.template_list("THERMAL3D_UL_measurements", "", rec, "measurements", rec, "index",
                          rows=4)
        col = row.column(align=True)
        col.operator("thermal3d.thermogram_remove", text="", icon="REMOVE")
        layout.operator("thermal3d.thermogram_export", icon="EXPORT")
        if not 0 <= rec.index < len(rec.measurements):
            return
        m = rec.measurements[rec.index]
        box = layout.box()
        box.label(text=f"{m.name} ({m.kind.title()})")
        if m.kind == "SPOT":
            box.label(text=f"T {tg.fmt(m.T, sc)} at ({m.u0:.2f}, {m.v0:.2f}) px")
        else:
            box.label(text=f"({m.u0:.1f}, {m.v0:.1f}) – ({m.u1:.1f}, {m.v1:.1f}) px"
                           + (f", {m.length_px:.1f} px" if m.kind == "LINE" else ""))
            box.label(text=f"min {tg.fmt(m.min, sc)}  max {tg.fmt(m.max, sc)}")
            box.label(text=f"mean {tg.fmt(m.mean, sc)}  std {_num(m.std, '.2f', ' K')}")
            box.label(text=f"median {tg.fmt(m.median, sc)}; {m.n} "
                           f"{'samples' if m.kind == 'LINE' else 'pixels'}"
                           + (f", {m.n_nan} without data" if m.n_nan else ""))
            box.label(text=f"hot {tg.fmt(m.hot[2], sc)} at ({m.hot[0]:.1f}, {m.hot[1]:.1f}), "
                           f"cold {tg.fmt(m.cold[2], sc)} at ({m.cold[0]:.1f}, "
                           f"{m.cold[1]:.1f}) px")
        link = tg.link_of(m)
        draw_link(box, link, sc)
        if link is not None and link.get("xyz") is not None:
            box.operator("thermal3d.thermogram_to_cursor", icon="PIVOT_CURSOR").camera = \
                obj.name


class THERMAL3D_PT_point_images(bpy.types.Panel):
    bl_idname = "THERMAL3D_PT_point_images"
    bl_label = "Point in Images"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Thermal"
    bl_parent_id = "THERMAL3D_PT_inspect"

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and "thermal3d_probe" in obj

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        layout.operator("thermal3d.point_in_images", icon="IMAGE_DATA")
        s = tg.sightings_of(obj)
        if s is None:
            return
        sc = context.scene
        layout.label(text=f"T_3D {tg.fmt(s.get('T_3D'), sc)}; seen in {len(s['views'])} of "
                          f"{s.get('n_images', 0)} images")
        for e in s["views"]:
            row = layout.row(align=True)
            row.label(text=f"{e['camera']}: ({e['u']:.2f}, {e['v']:.2f}) px, "
                           f"{tg.fmt(e['T'], sc)}, {e['angle_deg']:.0f}°")
            op = row.operator("thermal3d.open_thermogram", text="", icon="IMAGE_DATA")
            op.camera = e["camera"]
        for why, keys in s.get("rejected", {}).items():
            layout.label(text=f"{why}: {len(keys)}")


classes = (THERMAL3D_UL_measurements, THERMAL3D_PT_thermogram, THERMAL3D_PT_point_images)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.IMAGE_HT_header.append(draw_header)


def unregister():
    bpy.types.IMAGE_HT_header.remove(draw_header)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
