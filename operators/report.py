"""Thermal > Inspect > Deliver > *Survey Report*: report.html and report.pdf of the active
thermal object into a chosen folder (never replacing them without Overwrite).

Thin glue: the projection's report.json (beside its temperature.exr) is the survey's record;
what the scene has added or changed since is put in its place (the Display settings, with
the isotherm bands and alarms shown and their areas on this object; Apply Correction's record;
the regions of interest; the last validation report; the measurement points; the line
profiles written), then operators.report_render renders the views and the engine
(addon.delivery.report) writes the report, as the batch's --report does.
"""

from __future__ import annotations

import json
import os

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from ..addon import pipeline
from ..addon.display.palettes import colour_hex
from ..addon.display.units import unit_key, unit_label
from ..addon.errors import SurveyError
from ..addon.inspection import alarms
from . import report_render, survey_scene, thermal_scene, thermogram_scene
from .display_scene import display_unit, rgb255, scene_rules
from .inspect import region_texels
from .probe import PROFILES_PROP

OVERWRITE_HINT = "Tick Overwrite or choose another output folder; nothing was overwritten."


def _material(obj):
    return next((m for m in obj.data.materials if m and "thermal3d_palette" in m), None)


def projection_report(obj) -> tuple[dict, str, str]:
    """(report.json as a dict, its folder, temperature.exr) of the object's projection."""
    exr = thermal_scene.exr_path(_material(obj))
    folder = os.path.dirname(exr)
    path = os.path.join(folder, "report.json")
    if not os.path.isfile(path):
        raise SurveyError("the projection's report.json is not beside its temperature.exr.",
                          path, hint=thermal_scene.MOVED_HINT)
    with open(path, encoding="utf-8") as f:
        return json.load(f), folder, exr


def scene_report(context, obj, rep: dict, files: dict) -> dict:
    """``rep`` (report.json) with the scene's state in place of the projection's: display,
    isotherms and alarms (their areas on ``obj``), correction, regions, validation,
    measurement points, profiles; ``files`` gets the validation plot of the last validation."""
    rep = dict(rep)
    scene = context.scene
    s = scene.thermal3d_display
    u = unit_key(display_unit(scene))
    d = dict(rep.get("display") or {})
    old = tuple(d.get("range_C") or ())
    rng = [float(s.range_min), float(s.range_max)]
    d.update(palette=s.palette, reverse=bool(s.reverse), range_C=rng, units=u,
             units_label=unit_label(u),
             range_mode=d.get("range_mode") if old and np.allclose(old, rng, atol=1e-4)
             else "set in Blender (Display)",
             below=colour_hex(rgb255(s.below_color)) if s.use_below else None,
             above=colour_hex(rgb255(s.above_color)) if s.use_above else None)
    rep["display"], rep["display_range_C"] = d, rng
    rules = scene_rules(s, shown_only=True)
    rep.pop("isotherms", None)
    rep.pop("alarms", None)
    if rules.bands or rules.alarms:
        _, _, T, A = region_texels(obj)
        areas = alarms.rule_areas(T, A, rules.bands, rules.alarms)
        rep.update(pipeline.rule_report(pipeline.Display(bands=rules.bands, rest=rules.rest,
                                                         alarms=rules.alarms, units=u),
                                        areas))
    mat = _material(obj)
    if mat is not None and "thermal3d_correction" in mat:      # Apply Correction / Revert
        rec = mat["thermal3d_correction"]
        rep["radiometric_correction"] = json.loads(rec) if rec else None
    if len(scene.thermal3d_regions):
        rep["rois"] = [json.loads(r.stats_json) for r in scene.thermal3d_regions
                       if r.stats_json]
    val = obj.get("thermal3d_validation")
    if val:
        folder = json.loads(val).get("folder", "")
        vj = os.path.join(folder, "validation.json")
        if os.path.isfile(vj):
            with open(vj, encoding="utf-8") as f:
                doc = json.load(f)
            rep["validation"] = {"texture": json.loads(val).get("texture"),
                                 "summary": doc.get("summary"),
                                 "statistics": doc.get("statistics"),
                                 "points": doc.get("points"),
                                 "files": {"json": vj, "png": os.path.join(folder,
                                                                           "validation.png")}}
            files["validation_png"] = os.path.join(folder, "validation.png")
    pts = [o for o in scene.objects if "thermal3d_probe" in o
           and o.get("thermal3d_object") == obj.name]
    if pts:
        rep["measurements"] = [_measurement(o) for o in sorted(pts, key=lambda o: o.name)]
    cams = [o for o in sorted(bpy.data.objects, key=lambda o: o.name)
            if thermogram_scene.is_survey_camera(o) and len(o.thermal3d_thermogram.measurements)]
    if cams:                    # the measurements on the thermograms, linked to the model
        rows, _ = thermogram_scene.measurement_rows(cams)
        rep["image_measurements"] = rows
    profs = [p for p in json.loads(scene.get(PROFILES_PROP, "[]") or "[]")
             if p.get("object") == obj.name and os.path.isfile(p.get("csv", ""))]
    if profs:
        rep["profiles"] = profs
    return rep


def _measurement(o) -> dict:
    v = o["thermal3d_probe"].to_dict() if hasattr(o["thermal3d_probe"], "to_dict") \
        else dict(o["thermal3d_probe"])
    t = v.get("T_corrected") if v.get("T_corrected") is not None else v.get("T")
    return {"name": o.name, "T": t, "views": v.get("n"), "spread": v.get("std"),
            "best": v.get("best_image"), "angle": v.get("angle"),
            "xyz": [float(x) for x in o.matrix_world.translation]}


class THERMAL3D_OT_survey_report(bpy.types.Operator):
    """Write the survey report of the active thermal object: report.html (self-contained,
    opens offline) and report.pdf, with views of the model rendered in the palette and the
    legend, the survey, parameters and corrections, coverage, regions, alarms and
    validation"""

    bl_idname = "thermal3d.survey_report"
    bl_label = "Survey Report"
    bl_options = {"REGISTER"}

    output_dir: StringProperty(name="Output Folder", subtype="DIR_PATH", default="//report",
                               description="Where report.html and report.pdf go")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace an existing report.html / report.pdf")
    page: EnumProperty(name="Page", default="a4",
                       items=[("a4", "A4", "210 x 297 mm"),
                              ("letter", "Letter", "US Letter, 8.5 x 11 in")],
                       description="Page size of report.pdf")
    cameras: IntProperty(name="Camera Views", default=2, min=0, max=6,
                         description="Views rendered from the survey cameras that saw most "
                                     "of the surface")
    overall: BoolProperty(name="Overall View", default=True,
                          description="Also a view framing the whole model")
    width: IntProperty(name="Render Width", default=report_render.RENDER_WIDTH, min=200,
                       max=4000, description="Width of each rendered view (pixels)")
    samples: IntProperty(name="Samples", default=report_render.SAMPLES, min=1, max=256,
                         description="Cycles samples per pixel of the views")

    @classmethod
    def poll(cls, context):
        return thermal_scene.active_thermal_object(context) is not None

    def invoke(self, context, event):
        if context.window is None or bpy.app.background:
            return self.execute(context)
        return context.window_manager.invoke_props_dialog(self, width=420)

    def execute(self, context):
        from ..addon.delivery import report as report_engine  # ReportLab, when asked for

        try:
            obj = thermal_scene.require_thermal_object(context)
            out = bpy.path.abspath(self.output_dir)
            if out.startswith("//") or not os.path.isabs(out):
                raise SurveyError("the output folder is relative to an unsaved .blend file.",
                                  hint="Save the .blend first or choose an absolute folder.")
            rep, folder, exr = projection_report(obj)
            files = {k: v for k, v in report_engine.files_in(folder).items()
                     if k in ("ortho_png", "validation_png", "rois_csv")}
            files["exr"] = exr
            rep = scene_report(context, obj, rep, files)
            coll = next((c for c in obj.users_collection
                         if survey_scene.SURVEY_PROP in c), None)
            network = survey_scene.network_from_scene(coll) if coll is not None else None
            os.makedirs(out, exist_ok=True)
            entry = report_render.write_survey_report(
                context.scene, obj, rep, files, network, out,
                name=coll.name if coll is not None else obj.name, page=self.page,
                overwrite=self.overwrite, hint=OVERWRITE_HINT, n_cameras=self.cameras,
                overall=self.overall, width=self.width, samples=self.samples,
                rules=scene_rules(context.scene.thermal3d_display, shown_only=True))
        except (SurveyError, OSError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Survey report: {entry['html']} and {entry['pdf']} "
                              f"({len(entry['views'])} views)")
        return {"FINISHED"}


classes = (THERMAL3D_OT_survey_report,)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
