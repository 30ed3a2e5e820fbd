"""Thermograms in the Image Editor: a survey camera's radiometric image as temperatures, with
spot, box, ellipse and line measurements on it, linked to the model.

- Open Thermogram: the camera's image (operators.thermogram_scene.thermogram_source) as a
  float image of °C and a colour image in the Display settings, shown in an Image Editor.
- Add Measurement (scriptable: explicit pixel positions) and Place Measurement (modal, in
  the Image Editor: click for a spot, drag for a box, an ellipse or a line, again for the
  next; Esc or right-click ends): each placement one undo step; Remove Measurement (X or
  Delete over the Image Editor), Export Measurements (CSV, and the lines' profiles).
- Measurement Point in Images: where a 3D measurement point falls in every image that sees
  it (pixel, T_2D), kept on the point and drawn on those cameras' thermograms.
- Point to 3D Cursor: the 3D cursor to the surface point a measurement links to.
"""

from __future__ import annotations

import math
import os

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..addon.errors import SurveyError
from ..addon.inspection import measurements as ms
from ..addon.outputs import check_new
from . import survey_scene, thermal_scene, thermogram_scene
from .project import UNIT_ITEMS
from .properties import (
    Thermal3DAlarm,
    Thermal3DDisplaySettings,
    Thermal3DIsothermBand,
    dji_sdk_folder,
)

_KINDS = [("SPOT", "Spot", "Click: the temperature at a pixel"),
          ("BOX", "Box", "Drag: the statistics of the pixels in a rectangle"),
          ("ELLIPSE", "Ellipse", "Drag: the statistics of the pixels in an ellipse"),
          ("LINE", "Line", "Drag: a temperature profile")]
#: what the modal placement shows while dragging (the overlay draws it)
PREVIEW: dict = {}


def camera_property(description: str = "Survey camera (default: the Image Editor's "
                                        "thermogram, else the active object)"):
    """The operators' ``camera`` option: a survey camera's name, empty for the default."""
    return StringProperty(name="Camera", default="", description=description)


class THERMAL3D_OT_open_thermogram(bpy.types.Operator):
    """Open the survey camera's radiometric image as temperatures in the Image Editor: a
    float image of °C (Non-Color, kept in the .blend) and its colours in the Display
    settings' palette and range, for spot, box, ellipse and line measurements"""

    bl_idname = "thermal3d.open_thermogram"
    bl_label = "Open Thermogram"
    bl_options = {"REGISTER", "UNDO"}

    camera: camera_property("Survey camera (default: the active object)")
    filepath: StringProperty(name="Image File", subtype="FILE_PATH", default="",
                             description="The radiometric image to read (default: found from "
                                         "the projection's report, the camera's background "
                                         "or the survey's image folder)")
    units: EnumProperty(name="Units", items=UNIT_ITEMS, default="AUTO",
                        description="Units of the image's values (default: as recorded by the "
                                    "projection, else detected)")
    scale: FloatProperty(name="Scale", default=1.0, description="°C = raw · scale + offset")
    offset: FloatProperty(name="Offset", default=0.0, description="°C = raw · scale + offset")
    range_mode: EnumProperty(name="Range", default="DISPLAY", items=[
        ("DISPLAY", "Display Settings", "The palette range of Thermal > Display"),
        ("IMAGE", "This Image", "2-98 % of this image's temperatures")],
        description="The temperatures the palette spans")

    @classmethod
    def poll(cls, context):
        return any(thermogram_scene.is_survey_camera(o) for o in bpy.data.objects)

    def execute(self, context):
        try:
            obj = thermogram_scene.context_camera(context, self.camera)
            view = survey_scene.camera_from_blender(obj)
            if self.filepath:
                path, kw, how = bpy.path.abspath(self.filepath), {}, "the file chosen"
            else:
                path, kw, how = thermogram_scene.thermogram_source(obj)
            if self.units == "LINEAR":
                kw = {"scale": self.scale, "offset": self.offset}
            elif self.units != "AUTO":
                kw = {"units": self.units}
            T, units = thermogram_scene.read_temperatures(
                path, view.camera.width, view.camera.height, kw, dji_sdk_folder(context))
            thermogram_scene.set_thermogram(context.scene, obj, T, path, units,
                                            self.range_mode)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        rec = obj.thermal3d_thermogram
        thermogram_scene.show_image(context, rec.display)
        self.report({"INFO"}, f"{obj.name}: {os.path.basename(path)} ({how}), hottest "
                              f"{thermogram_scene.fmt(rec.hot[2], context.scene)}, coldest "
                              f"{thermogram_scene.fmt(rec.cold[2], context.scene)}")
        return {"FINISHED"}


class THERMAL3D_OT_thermogram_recolour(bpy.types.Operator):
    """Colour the thermogram again with the current Display settings (palette, range, bands,
    alarms); its temperatures and measurements stay"""

    bl_idname = "thermal3d.thermogram_recolour"
    bl_label = "Update Colours"
    bl_options = {"REGISTER", "UNDO"}

    camera: camera_property()

    def execute(self, context):
        try:
            obj = thermogram_scene.context_camera(context, self.camera)
            thermogram_scene.recolour(context.scene, obj)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class THERMAL3D_OT_thermogram_add(bpy.types.Operator):
    """Add a measurement to a camera's thermogram at given pixel positions (pixels from the
    top-left corner, pixel centres at +0.5): its readouts and its link to the model"""

    bl_idname = "thermal3d.thermogram_add"
    bl_label = "Add Measurement"
    bl_options = {"REGISTER", "UNDO"}

    camera: camera_property("Survey camera (default: the Image Editor's thermogram)")
    kind: EnumProperty(name="Kind", items=_KINDS, default="SPOT",
                       description="Spot, box, ellipse or line")
    u0: FloatProperty(name="u0", description="First position, pixels from the left edge")
    v0: FloatProperty(name="v0", description="First position, pixels from the top edge")
    u1: FloatProperty(name="u1", description="Second position (box, ellipse, line)")
    v1: FloatProperty(name="v1", description="Second position (box, ellipse, line)")
    name: StringProperty(name="Name", default="",
                         description="Name (default: Sp1, Bx1, El1, Li1, ...)")
    snap: BoolProperty(name="Snap to Pixel Centre", default=False,
                       description="Move a spot to the centre of the pixel under it")
    link: BoolProperty(name="Link to Model", default=True,
                       description="Cast the position's ray onto the model (T_3D, angle, "
                                   "distance)")

    def execute(self, context):
        try:
            obj = thermogram_scene.context_camera(context, self.camera)
            T = thermogram_scene.temperatures(obj)
            u0, v0 = self.u0, self.v0
            if self.kind == "SPOT" and self.snap:
                u0, v0 = ms.snap_to_centre(u0, v0)
            u1, v1 = (u0, v0) if self.kind == "SPOT" else (self.u1, self.v1)
            rec = obj.thermal3d_thermogram
            m = ms.Measurement(self.kind.lower(), u0, v0, u1, v1)
            readout = ms.measure(T, m)
            item = rec.measurements.add()
            item.name = self.name or thermogram_scene.next_name(rec, self.kind)
            item.kind = self.kind
            thermogram_scene.set_position(item, u0, v0, u1, v1)
            thermogram_scene.store_readout(item, readout)
            rec.index = len(rec.measurements) - 1
            link = thermogram_scene.link_measurement(obj, item) if self.link else None
            item.link_json = ms.to_json(link) if link else ""
        except (SurveyError, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        sc = context.scene
        text = (thermogram_scene.fmt(item.T, sc) if self.kind == "SPOT" else
                f"mean {thermogram_scene.fmt(item.mean, sc)}, max "
                f"{thermogram_scene.fmt(item.max, sc)}")
        if link and link["status"] == "ok":
            text += f"; model {thermogram_scene.fmt(link['T_3D'], sc)}"
        self.report({"INFO"}, f"{item.name}: {text}")
        return {"FINISHED"}


class THERMAL3D_OT_thermogram_remove(bpy.types.Operator):
    """Remove the active measurement of the thermogram"""

    bl_idname = "thermal3d.thermogram_remove"
    bl_label = "Remove Measurement"
    bl_options = {"REGISTER", "UNDO"}

    camera: camera_property()
    index: IntProperty(name="Index", default=-1, min=-1,
                       description="The measurement to remove (default: the active one)")

    @classmethod
    def poll(cls, context):
        try:
            obj = thermogram_scene.context_camera(context)
        except SurveyError:
            return False
        return len(obj.thermal3d_thermogram.measurements) > 0

    def execute(self, context):
        try:
            obj = thermogram_scene.context_camera(context, self.camera)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        rec = obj.thermal3d_thermogram
        k = self.index if self.index >= 0 else rec.index
        if not 0 <= k < len(rec.measurements):
            self.report({"ERROR"}, "No measurement to remove.")
            return {"CANCELLED"}
        rec.measurements.remove(k)
        rec.index = min(k, len(rec.measurements) - 1) if len(rec.measurements) else 0
        if context.area is not None:
            context.area.tag_redraw()
        return {"FINISHED"}


def _window_region(area):
    return next((r for r in area.regions if r.type == "WINDOW"), None)


def mouse_pixel(area, event, width: int, height: int):
    """(u, v) pixel position of the mouse over an Image Editor's image, or None when the
    mouse is not over its main region."""
    region = _window_region(area)
    if region is None:
        return None
    rx, ry = event.mouse_x - region.x, event.mouse_y - region.y
    if not (0 <= rx < region.width and 0 <= ry < region.height):
        return None
    x, y = region.view2d.region_to_view(rx, ry)
    return ms.pixel_of_image_uv(x, y, width, height)


class THERMAL3D_OT_thermogram_place(bpy.types.Operator):
    """Place measurements on the thermogram: click for a spot, drag for a box, ellipse or
    line; again for the next one; Esc or right-click to finish"""

    bl_idname = "thermal3d.thermogram_place"
    bl_label = "Place Measurement"
    bl_options = {"REGISTER"}

    kind: EnumProperty(name="Kind", items=_KINDS, default="SPOT",
                       description="Spot, box, ellipse or line")

    @classmethod
    def poll(cls, context):
        space = context.space_data
        return (context.area is not None and context.area.type == "IMAGE_EDITOR"
                and thermogram_scene.camera_of_image(space.image) is not None)

    def _end(self, context):
        PREVIEW.clear()
        context.area.header_text_set(None)
        context.area.tag_redraw()

    def _hover(self, context, px):
        sc = context.scene
        T = thermogram_scene.temperatures(self._obj)
        if self._start is None or self.kind == "SPOT":
            t = float(ms.spot_value(T, *px))
            return f"{self.kind.title()}: {thermogram_scene.fmt(t, sc)} at ({px[0]:.1f}, " \
                   f"{px[1]:.1f}) px · click{'' if self.kind == 'SPOT' else ' and drag'} to " \
                   "place, Esc or right-click: done"
        m = ms.Measurement(self.kind.lower(), *self._start, *px)
        r = ms.measure(T, m)
        return f"{self.kind.title()}: mean {thermogram_scene.fmt(r['mean'], sc)}, min " \
               f"{thermogram_scene.fmt(r['min'], sc)}, max {thermogram_scene.fmt(r['max'], sc)}" \
               f" ({r['n']} {'samples' if self.kind == 'LINE' else 'pixels'})"

    def modal(self, context, event):
        if event.type in {"ESC", "RIGHTMOUSE"} and event.value == "PRESS":
            self._end(context)
            return {"FINISHED"}
        W, H = self._size
        px = mouse_pixel(context.area, event, W, H)
        if event.type == "MOUSEMOVE":
            if px is None:
                return {"PASS_THROUGH"}
            if self._start is not None:
                PREVIEW.update(camera=self._obj.name, kind=self.kind.lower(),
                               u0=self._start[0], v0=self._start[1], u1=px[0], v1=px[1])
                context.area.tag_redraw()
            context.area.header_text_set(self._hover(context, px))
            return {"RUNNING_MODAL"}
        if event.type == "LEFTMOUSE" and event.value == "PRESS" and px is not None:
            self._start = (min(max(px[0], 0.0), W), min(max(px[1], 0.0), H))
            return {"RUNNING_MODAL"}
        if event.type == "LEFTMOUSE" and event.value == "RELEASE" and self._start is not None:
            end = self._start if px is None else (min(max(px[0], 0.0), W),
                                                  min(max(px[1], 0.0), H))
            u0, v0 = self._start
            self._start = None
            PREVIEW.clear()
            if self.kind != "SPOT" and math.hypot(end[0] - u0, end[1] - v0) < 0.5:
                return {"RUNNING_MODAL"}            # a click, not a drag: nothing to place
            if self.kind == "SPOT":
                u0, v0 = end
            try:            # its own undo step (undo=True: as a button press would)
                bpy.ops.thermal3d.thermogram_add("EXEC_DEFAULT", True, camera=self._obj.name,
                                                 kind=self.kind, u0=u0, v0=v0, u1=end[0],
                                                 v1=end[1], snap=self.kind == "SPOT")
            except RuntimeError as e:       # its error, reported; placing goes on
                self.report({"ERROR"}, str(e))
            context.area.tag_redraw()
            return {"RUNNING_MODAL"}
        return {"PASS_THROUGH"}

    def invoke(self, context, event):
        self._obj = thermogram_scene.camera_of_image(context.space_data.image)
        rec = self._obj.thermal3d_thermogram
        img = rec.image or rec.display
        self._size = tuple(img.size)
        self._start = None
        if event.type == "LEFTMOUSE" and event.value == "PRESS":     # from a tool's keymap
            px = mouse_pixel(context.area, event, *self._size)
            self._start = px
        context.window_manager.modal_handler_add(self)
        context.area.header_text_set(f"{self.kind.title()}: click"
                                     f"{'' if self.kind == 'SPOT' else ' and drag'} on the "
                                     "thermogram, Esc or right-click: done")
        return {"RUNNING_MODAL"}


class THERMAL3D_OT_thermogram_export(bpy.types.Operator, ExportHelper):
    """Export the thermograms' measurements as CSV (one row per measurement: camera, kind,
    pixel positions, temperatures, the link to the model) and the lines' profiles beside it
    (<name>_profiles.csv)"""

    bl_idname = "thermal3d.thermogram_export"
    bl_label = "Export Measurements"
    filename_ext = ".csv"
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"})
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace existing files of these names")
    all_cameras: BoolProperty(name="All Cameras", default=True,
                              description="The measurements of every camera (else only the "
                                          "shown thermogram's)")
    camera: camera_property()

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self.filepath = "measurements.csv"
        return super().invoke(context, event)

    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        try:
            if not path:
                raise SurveyError("no file chosen.", hint="Give the CSV file to write.")
            if self.all_cameras and not self.camera:
                cams = [o for o in sorted(bpy.data.objects, key=lambda o: o.name)
                        if thermogram_scene.is_survey_camera(o)
                        and len(o.thermal3d_thermogram.measurements)]
            else:
                cams = [thermogram_scene.context_camera(context, self.camera)]
            rows, profiles = thermogram_scene.measurement_rows(cams)
            if not rows:
                raise SurveyError("there are no measurements to export.",
                                  hint="Place some on a thermogram first.")
            ppath = os.path.splitext(path)[0] + "_profiles.csv"
            hint = thermal_scene.OVERWRITE_FILE_HINT
            for p in ([path] + ([ppath] if profiles else [])):       # asked first
                check_new(p, self.overwrite, "the file", hint=hint)
            ms.write_csv(path, rows, overwrite=self.overwrite, hint=hint)
            if profiles:
                ms.write_profiles_csv(ppath, profiles, overwrite=self.overwrite, hint=hint)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"{len(rows)} measurements written to {path}"
                              + (f" (profiles: {ppath})" if profiles else ""))
        return {"FINISHED"}


class THERMAL3D_OT_point_in_images(bpy.types.Operator):
    """Where the active measurement point falls in every image that sees it: each camera's
    pixel and temperature (T_2D), marked on their thermograms"""

    bl_idname = "thermal3d.point_in_images"
    bl_label = "Find in Images"
    bl_options = {"REGISTER", "UNDO"}

    point: StringProperty(name="Point", default="",
                          description="The measurement point (default: the active object)")

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and "thermal3d_probe" in context.active_object

    def execute(self, context):
        obj = bpy.data.objects.get(self.point) if self.point else context.active_object
        try:
            if obj is None or "thermal3d_probe" not in obj:
                raise SurveyError("no measurement point is chosen.",
                                  hint="Select a point made by the Thermal Probe or Point at "
                                       "Cursor.")
            res = thermogram_scene.point_sightings(obj, dji_sdk_folder(context))
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"{obj.name}: seen in {len(res['views'])} of "
                              f"{res['n_images']} images")
        return {"FINISHED"}


class THERMAL3D_OT_thermogram_to_cursor(bpy.types.Operator):
    """Put the 3D cursor on the surface point the active measurement links to"""

    bl_idname = "thermal3d.thermogram_to_cursor"
    bl_label = "3D Cursor to Point"
    bl_options = {"REGISTER", "UNDO"}

    camera: camera_property()

    def execute(self, context):
        try:
            obj = thermogram_scene.context_camera(context, self.camera)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        rec = obj.thermal3d_thermogram
        link = thermogram_scene.link_of(rec.measurements[rec.index]) \
            if 0 <= rec.index < len(rec.measurements) else None
        if not link or link.get("xyz") is None:
            self.report({"ERROR"}, "The active measurement has no surface point.")
            return {"CANCELLED"}
        context.scene.cursor.location = link["xyz"]
        return {"FINISHED"}


def camera_menu(self, context):
    """The Open Thermogram entry of the 3D viewport's object context menu (survey cameras)."""
    if thermogram_scene.is_survey_camera(context.active_object):
        self.layout.separator()
        self.layout.operator(THERMAL3D_OT_open_thermogram.bl_idname, icon="IMAGE_DATA")


_owner = object()


def _display_changed(*_args):
    """The Display settings (palette, range, bands, alarms) changed: the thermograms shown in
    an Image Editor take them, as the model's material does."""
    context = bpy.context
    for obj in thermogram_scene.shown_cameras(context):
        try:
            thermogram_scene.recolour(context.scene, obj)
        except SurveyError:
            continue


def _subscribe():
    bpy.msgbus.clear_by_owner(_owner)
    for struct in (Thermal3DDisplaySettings, Thermal3DIsothermBand, Thermal3DAlarm):
        bpy.msgbus.subscribe_rna(key=struct, owner=_owner, args=(), notify=_display_changed)


@bpy.app.handlers.persistent
def _loaded(*_args):
    thermogram_scene.clear_cache()
    _subscribe()


classes = (THERMAL3D_OT_open_thermogram, THERMAL3D_OT_thermogram_recolour,
           THERMAL3D_OT_thermogram_add, THERMAL3D_OT_thermogram_remove,
           THERMAL3D_OT_thermogram_place, THERMAL3D_OT_thermogram_export,
           THERMAL3D_OT_point_in_images, THERMAL3D_OT_thermogram_to_cursor)
_keymaps: list = []


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.VIEW3D_MT_object_context_menu.append(camera_menu)
    if _loaded not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(_loaded)
    _subscribe()
    kc = bpy.context.window_manager.keyconfigs.addon
    if kc is not None:          # X and Delete over the Image Editor remove the active one
        km = kc.keymaps.new(name="Image Generic", space_type="IMAGE_EDITOR")
        for key in ("X", "DEL"):
            _keymaps.append((km, km.keymap_items.new(THERMAL3D_OT_thermogram_remove.bl_idname,
                                                     key, "PRESS")))


def unregister():
    for km, kmi in _keymaps:
        km.keymap_items.remove(kmi)
    _keymaps.clear()
    if _loaded in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_loaded)
    bpy.msgbus.clear_by_owner(_owner)
    bpy.types.VIEW3D_MT_object_context_menu.remove(camera_menu)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
