"""'Derive Thermal Cameras from Rig': thermal cameras of a tandem (visible + thermal) survey.

A visible survey already in the scene (imported from COLMAP, Bundler or Metashape), a rig
file (lever arm, boresight, thermal intrinsics; format in addon/cameras/rig.py) and the folder of
thermal TIFFs give one thermal camera per TIFF paired with a visible camera (by name or
capture time), in a new survey collection built exactly like an import (build_survey), so
that *Project Thermal Images* can use it. The engine is addon.cameras.tandem / addon.cameras.rig.
"""

from __future__ import annotations

import json
import os

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..addon.errors import SurveyError
from . import survey_scene

RIG_PROP = "thermal3d_rig"


def _survey_items(self, context):
    items = [(c.name, c.name, f"{c[survey_scene.SURVEY_PROP].get('views', 0)} cameras")
             for c in bpy.data.collections if survey_scene.SURVEY_PROP in c]
    return items or [("NONE", "No survey", "Import the visible survey first")]


class THERMAL3D_OT_derive_rig_cameras(bpy.types.Operator, ImportHelper):
    """Derive thermal cameras from a visible survey in the scene and a rig file (lever arm,
    boresight, thermal intrinsics): one camera per thermal TIFF paired with a visible camera"""

    bl_idname = "thermal3d.derive_rig_cameras"
    bl_label = "Derive Thermal Cameras from Rig"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})
    survey: EnumProperty(name="Visible Survey", items=_survey_items,
                         description="The oriented visible survey whose cameras carry the "
                                     "thermal camera")
    image_dir: StringProperty(name="Thermal Images", subtype="DIR_PATH", default="",
                              description="Folder with the thermal TIFFs (named or timed to "
                                          "pair with the visible images)")
    pair_mode: EnumProperty(
        name="Pairing", default="NAME",
        items=[("NAME", "By Name", "DJI_0001_W.JPG pairs with DJI_0001_T.tiff (one role "
                                   "affix dropped: _W _V _Z _RGB _VIS DC_ VIS_ / _T _R _IR "
                                   "_TIR _THERMAL IR_)"),
               ("TIME", "By Capture Time", "Nearest capture times within Max Δt (EXIF, or "
                                           "a times CSV)")],
                            description="How visible and thermal images are paired")
    times_path: StringProperty(name="Times CSV", subtype="FILE_PATH", default="",
                               description="name,time rows (seconds or date-times); empty: "
                                           "the EXIF of the visible survey's image folder "
                                           "and of the thermal images")
    max_dt: FloatProperty(name="Max Δt (s)", default=0.5, min=0.0,
                          description="Largest capture-time difference of a pair")
    time_offset: FloatProperty(name="Clock Offset (s)", default=0.0,
                               description="Thermal clock minus visible clock")
    rig_scale: FloatProperty(name="Scale", default=1.0, min=1e-9, soft_max=1000.0,
                             description="World units per metre of the visible survey (1 for "
                                         "a survey in metres)")
    backgrounds: BoolProperty(name="Backgrounds", default=True,
                              description="Show each thermal image as its camera's "
                                          "background")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        for p in ("survey", "image_dir", "pair_mode"):
            layout.prop(self, p)
        if self.pair_mode == "TIME":
            for p in ("times_path", "max_dt", "time_offset"):
                layout.prop(self, p)
        layout.prop(self, "rig_scale")
        layout.prop(self, "backgrounds")

    def execute(self, context):
        from ..addon.cameras import tandem
        from ..addon.cameras.rig import read_rig

        try:
            coll = bpy.data.collections.get(self.survey)
            if coll is None or survey_scene.SURVEY_PROP not in coll:
                raise SurveyError("no visible survey is chosen.",
                                  hint="Import the visible survey first (File > Import > "
                                       "Thermal 3D), then derive its thermal cameras.")
            visible = survey_scene.network_from_scene(coll)
            if not len(visible.views):
                raise SurveyError(f"the survey '{coll.name}' has no cameras.")
            image_dir = bpy.path.abspath(self.image_dir) if self.image_dir else ""
            if not image_dir:
                raise SurveyError("no thermal image folder is chosen.",
                                  hint="Choose the folder with the thermal TIFFs.")
            rig_path = bpy.path.abspath(self.filepath)
            rig = read_rig(rig_path)
            mode = self.pair_mode.lower()
            times = bpy.path.abspath(self.times_path) if self.times_path else None
            vis_dir = str(coll[survey_scene.SURVEY_PROP].get("image_dir", "")) or None
            pairing = tandem.pair([v.name for v in visible.views],
                                  tandem.thermal_image_names(image_dir), mode,
                                  times_csv=times, visible_dir=vis_dir, thermal_dir=image_dir,
                                  max_dt=self.max_dt, time_offset=self.time_offset)
            thermal = tandem.derive(visible, rig, pairing, self.rig_scale)
            report = tandem.rig_report(rig, pairing, thermal, self.rig_scale, mode,
                                       (times or "exif") if mode == "time" else None,
                                       self.max_dt, self.time_offset)
            new = survey_scene.build_survey(context.scene, thermal, name=f"{coll.name} thermal",
                                            image_dir=image_dir if self.backgrounds else None,
                                            with_points=False)
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        meta = new[survey_scene.SURVEY_PROP]
        meta["image_dir"] = image_dir       # Project Thermal Images reads its TIFFs here
        meta["visible_survey"] = coll.name
        new[RIG_PROP] = json.dumps(report)
        for m in report["messages"]:
            self.report({"INFO"}, m)
        self.report({"INFO"}, f"{report['n_pairs']} thermal cameras from "
                              f"{os.path.basename(rig_path)} in '{new.name}'; unpaired: "
                              f"{len(pairing.unpaired_visible)} visible, "
                              f"{len(pairing.unpaired_thermal)} thermal")
        return {"FINISHED"}


classes = (THERMAL3D_OT_derive_rig_cameras,)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
