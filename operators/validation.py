"""'Validation Report': the radiometric validation of a thermal texture object.

Control points (CSV: id, x, y, z[, accuracy, T_obs]) and optionally their T_obs from a second CSV
keyed by id give, per point, T_2D (the most perpendicular image that sees it), T_3D (the texture at
the closest surface point) and the residuals, with bias, RMSE and R²; written as
validation.json/.csv/.png/.html into a folder (addon.inspection.validation_job). The images are the
TIFFs that the projection's report.json (beside temperature.exr) lists, read with the units it
recorded; the texture is the one the object shows (apparent, or corrected after *Apply Correction*,
which the report states).
"""

from __future__ import annotations

import json
import os

import bpy
from bpy.props import BoolProperty, FloatProperty, StringProperty

from ..addon.errors import SurveyError
from . import survey_scene, thermal_scene

VALIDATION_PROP = "thermal3d_validation"


def _material(obj):
    return next((m for m in obj.data.materials if m and "thermal3d_palette" in m), None)


def object_survey(obj):
    """The survey collection that holds a thermal texture object."""
    return next((c for c in obj.users_collection if survey_scene.SURVEY_PROP in c), None)


def projection_images(mat, network) -> tuple[dict, str, dict]:
    """({view key: (H, W) °C}, report.json path, report) from the projection's report.json."""
    from ..addon.radiometry.rasters import UNITS, read_radiometric

    exr = bpy.path.abspath(mat.get("thermal3d_exr", "")) if mat is not None else ""
    report_path = os.path.join(os.path.dirname(exr), "report.json") if exr else ""
    if not report_path or not os.path.isfile(report_path):
        raise SurveyError("the projection's report.json (images and their units) is not "
                          "beside temperature.exr.", report_path or exr or None,
                          hint="Project the thermal images again (Thermal > Survey > Project "
                               "Thermal Images) and keep its output folder.")
    with open(report_path, encoding="utf-8") as f:
        report = json.load(f)
    entries = report.get("images", {})
    images = {}
    for view in network.views:
        e = entries.get(view.key)
        if not e or not e.get("file"):
            continue
        units = e.get("units") if e.get("units") in UNITS else None
        img = read_radiometric(e["file"], units=units,
                               scale=None if units else e.get("scale"),
                               offset=None if units else e.get("offset"),
                               expected_size=(view.camera.width, view.camera.height))
        images[view.key] = img.celsius
    if not images:
        raise SurveyError("none of the survey's cameras has an image in the projection's "
                          "report.", report_path,
                          hint="Choose the survey the texture was projected from.")
    return images, report_path, report


class THERMAL3D_OT_validation_report(bpy.types.Operator):
    """Radiometric validation of the active thermal object against control points with
    observed temperatures: T_2D (image), T_3D (texture), bias, RMSE, R², written as
    validation.json/.csv/.png/.html"""

    bl_idname = "thermal3d.validation_report"
    bl_label = "Validation Report"
    bl_options = {"REGISTER"}

    control_path: StringProperty(name="Control Points", subtype="FILE_PATH", default="",
                                 description="CSV: id, x, y, z[, accuracy, T_obs] in the "
                                             "survey frame (metres), T_obs in °C")
    observations_path: StringProperty(name="Observations", subtype="FILE_PATH", default="",
                                      description="Optional CSV of T_obs by point id (id, "
                                                  "T_obs (degC)), when the temperatures are "
                                                  "kept apart from the coordinates")
    output_dir: StringProperty(name="Output Folder", subtype="DIR_PATH",
                               default="//validation",
                               description="Where validation.json/.csv/.png/.html go")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace an existing validation report")
    max_distance: FloatProperty(name="Max Distance", default=0.05, min=0.0, unit="LENGTH",
                                description="Largest distance of a control point from the "
                                            "surface (farther: off mesh)")
    max_angle: FloatProperty(name="Max View Angle", default=75.0, min=1.0, max=90.0,
                             description="Largest angle between a view and the surface "
                                         "normal for T_2D (°; default: the projection's)")

    @classmethod
    def poll(cls, context):
        return thermal_scene.active_thermal_object(context) is not None

    def invoke(self, context, event):
        if context.window is None or bpy.app.background:
            return self.execute(context)
        return context.window_manager.invoke_props_dialog(self, width=420)

    def execute(self, context):
        from ..addon.inspection import validation_job
        from ..addon.inspection.validation import ValidationParams

        try:
            obj = thermal_scene.require_thermal_object(context)
            control = bpy.path.abspath(self.control_path) if self.control_path else ""
            if not control:
                raise SurveyError("no control point file is chosen.",
                                  hint="Choose a CSV of id, x, y, z[, T_obs].")
            obs = bpy.path.abspath(self.observations_path) if self.observations_path else None
            points = validation_job.load_points(control, obs)
            if not validation_job.has_observations(points):
                raise SurveyError("no control point has an observed temperature (T_obs).",
                                  obs or control, hint="Add a T_obs column, or choose the "
                                                       "observations CSV (id, T_obs).")
            out = bpy.path.abspath(self.output_dir)
            if out.startswith("//") or not os.path.isabs(out):
                raise SurveyError("the output folder is relative to an unsaved .blend file.",
                                  hint="Save the .blend first or choose an absolute folder.")
            coll = object_survey(obj)
            if coll is None:
                raise SurveyError(f"'{obj.name}' is not in a survey collection.",
                                  hint="Validate the object made by Project Thermal Images.")
            network = survey_scene.network_from_scene(coll)
            mat = _material(obj)
            images, report_path, proj = projection_images(mat, network)
            max_angle = self.max_angle
            if not self.properties.is_property_set("max_angle"):
                max_angle = float(proj.get("fusion", {}).get("parameters", {}).get(
                    "max_angle", max_angle))
            atlas = thermal_scene.atlas_from_object(obj)
            texture = thermal_scene.texture_of(obj)
            correction = mat.get("thermal3d_correction", "") if mat is not None else ""
            name = ("the corrected temperature (Apply Correction: "
                    f"{correction})" if correction else
                    "the apparent temperature as projected (no emissivity correction)")
            parameters = {"T_3D texture": name,
                          "T_2D images": "apparent temperatures of the TIFFs in "
                                         f"{report_path}, read with their recorded units "
                                         "(masks and valid range not re-applied)",
                          "radiometric_correction": json.loads(correction) if correction
                          else None,
                          "object": obj.name, "survey": coll.name, "control": control,
                          "observations": obs}
            entry = validation_job.run(
                points, network, images, atlas.vertices, atlas.faces, atlas, texture, out,
                parameters, overwrite=self.overwrite,
                params=ValidationParams(max_mesh_distance=self.max_distance,
                                        max_angle=max_angle),
                texture_name="corrected" if correction else "apparent",
                hint="Tick Overwrite or choose another output folder.")
        except (SurveyError, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        obj[VALIDATION_PROP] = json.dumps({
            "folder": out, "html": entry["files"]["html"], "texture": entry["texture"],
            "summary": entry["summary"], "stats": validation_job.brief(entry["statistics"])})
        st = entry["statistics"]
        self.report({"INFO"}, "Validation: " + "; ".join(
            f"{k}: RMSE {s['rmse']:.3f} °C" if s["rmse"] is not None else f"{k}: n/a"
            for k, s in st.items()) + f"; {entry['files']['html']}")
        return {"FINISHED"}


classes = (THERMAL3D_OT_validation_report,)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
