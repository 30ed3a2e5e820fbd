"""'Project Thermal Images': the active mesh textured from a survey's radiometric images.

The interactive operator runs addon.texturing.job's steps on a worker thread
(addon.background) and polls it from a timer: progress in the status bar, Esc cancels at
the next step, and the interface never waits for a step. From Python or in background mode
it runs straight through. Writes temperature.exr (and report.json) into the output folder,
loads the EXR as a Non-Color float image, and adds a new object "<mesh> thermal" with the
atlas UVs and a palette material; the user's object and its materials are left as they
were.

When the extension is enabled in an interactive session and its kernels are not compiled
yet, they are compiled at once in a child process (addon.texturing.warmup.prepare_elsewhere_steps),
so that the first projection need not wait for them and the interface's process never
hosts the compiler; a projection started before that has ended waits for it, saying so in
the status bar, then loads the compiled code from numba's cache.
"""

from __future__ import annotations

import os
import sys

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..addon import background, pipeline
from ..addon.errors import SurveyError
from ..addon.images.masks import MaskSpec
from ..addon.outputs import SET_NAMES, StagedOutputs, check_new
from ..addon.texturing import warmup as kernels
from ..addon.texturing.harmonise import HarmoniseOptions
from ..addon.texturing.job import TexturingOptions
from ..addon.texturing.projection import ProjectionParams
from . import survey_scene, thermal_scene
from .display_scene import scene_rules
from .properties import dji_sdk_folder, kelvin_companion, prefer_celsius, prop_temperature

OVERWRITE_HINT = "Tick Overwrite or choose another output folder."

UNIT_ITEMS = [("AUTO", "Detect", "From the TIFF metadata, else the data type and value range"),
              ("celsius", "°C", ""), ("kelvin", "K", ""), ("decikelvin", "0.1 K", ""),
              ("centikelvin", "0.01 K", ""), ("decicelsius", "0.1 °C", ""),
              ("tlinear", "TLinear 0.04 K", ""),
              ("LINEAR", "Scale and Offset", "°C = raw · scale + offset")]


def _survey_items(self, context):
    items = [(c.name, c.name, "") for c in bpy.data.collections
             if survey_scene.SURVEY_PROP in c]
    return items or [("NONE", "No survey", "Import a survey first")]


#: The label of each checked setting (addon.limits keys), for the messages.
LABELS = {"scale": "Scale", "offset": "Offset", "valid_min": "Valid Range Min °C",
          "valid_max": "Valid Range Max °C", "texture_size": "Texture Size",
          "texel_size": "Texel Size", "max_angle": "Max View Angle", "max_views": "Max Views",
          "mask_threshold": "Mask Threshold"}


class _ProjectSettings:
    """Settings and steps shared by the two projection operators (a mixin: Blender does not
    allow subclassing a registered operator)."""

    survey: EnumProperty(name="Survey", items=_survey_items,
                         description="Survey whose cameras see the mesh")
    image_dir: StringProperty(name="Radiometric Images", subtype="DIR_PATH",
                              description="Folder with the radiometric TIFFs")
    output_dir: StringProperty(name="Output Folder", subtype="DIR_PATH", default="//thermal3d",
                               description="Where temperature.exr and report.json are written")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace an existing temperature.exr / report.json")
    units: EnumProperty(name="Units", items=UNIT_ITEMS, default="AUTO",
                        description="How the TIFF values become °C")
    scale: FloatProperty(name="Scale", default=1.0, description="°C = raw · scale + offset")
    offset: FloatProperty(name="Offset", default=0.0, description="°C = raw · scale + offset")
    use_valid_range: BoolProperty(name="Valid Range", default=False,
                                  description="Use only pixels within a temperature range")
    valid_min: FloatProperty(name="Min °C", default=-30.0, min=-273.15, max=3000.0,
                             description="Pixels below this temperature are not used (°C)")
    valid_max: FloatProperty(name="Max °C", default=200.0, min=-273.15, max=3000.0,
                             description="Pixels above this temperature are not used (°C)")
    # shown in the redo panel in the scene's temperature unit; keyword arguments stay in °C
    valid_min_K: kelvin_companion("valid_min", "Min °C",
                                  "Pixels below this temperature are not used (°C)",
                                  min=-273.15, max=3000.0)
    valid_max_K: kelvin_companion("valid_max", "Max °C",
                                  "Pixels above this temperature are not used (°C)",
                                  min=-273.15, max=3000.0)
    texture_size: IntProperty(name="Texture Size", default=0, min=0, max=16384,
                              description="Atlas size in texels (0: from the texel size)")
    texel_size: FloatProperty(name="Texel Size", default=0.0, min=0.0, unit="LENGTH",
                              description="Texel size (0: the survey's median ground "
                                          "sampling distance)")
    blend: EnumProperty(name="Fusion", default="weighted",
                        items=[("weighted", "Weighted", "Weighted mean (view angle, GSD, "
                                                        "border and depth-edge distance)"),
                               ("best", "Best View", "The single best view per texel"),
                               ("median", "Median", "Median of the views")],
                        description="How overlapping views are fused (see docs/fusion.md)")
    max_angle: FloatProperty(name="Max View Angle", default=75.0, min=1.0, max=89.0,
                             description="Largest angle between view and surface normal (°)")
    max_views: IntProperty(name="Max Views", default=16, min=0, max=10000,
                           description="Per texel, fuse at most this many views: the "
                                       "best-ranked for its face that pass every test "
                                       "(0: every view)")
    harmonise: EnumProperty(
        name="Harmonise", default="NONE",
        items=[("NONE", "None", "Use the images' values as measured"),
               ("OFFSETS", "Offsets", "One offset per image from where the images overlap "
                                      "(camera drift between shutter calibrations)"),
               ("GAINS", "Gains and Offsets", "A gain and an offset per image")],
        description="Per-image corrections estimated from the overlaps and applied before "
                    "fusion; recorded in report.json and the EXR (docs/fusion.md)")
    harmonise_reference: StringProperty(
        name="Reference Image", default="",
        description="Keep this image's level (name or file stem); empty: the weighted mean "
                    "of the offsets is zero")
    use_image_mask: BoolProperty(name="Image Mask", default=False,
                                 description="Per image: keep pixels at or above the threshold "
                                             "of its normalised range, largest component only")
    mask_threshold: FloatProperty(name="Mask Threshold", default=0.8, min=0.0, max=1.0,
                                  description="Share of each image's normalised range kept")

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "MESH" and not projecting()

    # ------------------------------------------------------------------ set-up
    def _prepare(self, context):
        coll = bpy.data.collections.get(self.survey)
        if coll is None or survey_scene.SURVEY_PROP not in coll:
            raise SurveyError("no survey is chosen.", hint="Import a COLMAP or Bundler survey "
                                                           "first (File > Import > Thermal 3D).")
        network = survey_scene.network_from_scene(coll)
        if not len(network.views):
            raise SurveyError(f"the survey '{coll.name}' has no cameras.")
        image_dir = bpy.path.abspath(self.image_dir) if self.image_dir else \
            str(coll[survey_scene.SURVEY_PROP].get("image_dir", ""))
        if not image_dir or not os.path.isdir(image_dir):
            raise SurveyError("the radiometric image folder does not exist.", image_dir or None,
                              hint="Choose the folder with the survey's radiometric TIFFs.")
        out = bpy.path.abspath(self.output_dir)
        if out.startswith("//") or not os.path.isabs(out):
            raise SurveyError("the output folder is relative to an unsaved .blend file.",
                              hint="Save the .blend first or choose an absolute folder.")
        V, F = thermal_scene.mesh_arrays([context.active_object])
        units = None if self.units in ("AUTO", "LINEAR") else self.units
        opts = TexturingOptions(
            units=units, scale=self.scale if self.units == "LINEAR" else None,
            offset=self.offset if self.units == "LINEAR" else None,
            valid_range=(self.valid_min, self.valid_max) if self.use_valid_range
            else (None, None),
            texture_size=self.texture_size or None, texel_size=self.texel_size or None,
            params=ProjectionParams(max_angle=self.max_angle, blend=self.blend,
                                    max_views=self.max_views),
            image_mask=MaskSpec(mode="threshold", threshold=self.mask_threshold)
            if self.use_image_mask else None,
            harmonise=None if self.harmonise == "NONE" else HarmoniseOptions(
                mode=self.harmonise.lower(), reference=self.harmonise_reference or None),
            dji_sdk=dji_sdk_folder(context))
        display = context.scene.thermal3d_display
        prefer_celsius(context.scene)    # a scene's first thermal set-up shows °C
        rules = scene_rules(display)     # bands, alarms, unit: into report.json as the batch's
        self._options = pipeline.JobOptions(texturing=opts, display=pipeline.Display(
            palette=display.palette, reverse=display.reverse, bands=rules.bands,
            rest=rules.rest, alarms=rules.alarms, units=rules.units))
        self._options.check(LABELS)         # every value in its range before any work
        self._exr = os.path.join(out, "temperature.exr")
        # the job's files replace a last run's set as a whole (the batch's too): none of it
        # without Overwrite
        for name in SET_NAMES:
            check_new(os.path.join(out, name), self.overwrite, hint=OVERWRITE_HINT,
                      folder=False)
        # names, not references: the scene may change (undo, deletions) while a job runs
        self._source_name = context.active_object.name
        self._coll_name = coll.name
        # written into a staging folder beside the output, moved in whole by _finish
        self._stage = StagedOutputs(out)
        self._steps = pipeline.job_steps(network, V, F, image_dir, self._options,
                                         exr_path=os.path.join(self._stage.path,
                                                               "temperature.exr"),
                                         overwrite=False)

    def _discard(self) -> None:
        """A job that did not finish leaves nothing: its staging folder goes."""
        stage = getattr(self, "_stage", None)
        if stage is not None:
            stage.discard()
            self._stage = None

    def _finish(self, context, job):
        """The report beside the EXR, the set moved into the output folder, the object."""
        stage, self._stage = self._stage, None
        try:
            pipeline.write_report(os.path.join(stage.path, "report.json"), pipeline.report(
                job, self._options, {"outputs": {"exr": self._exr}}), overwrite=False)
            stage.commit()
        finally:
            stage.discard()                 # (nothing left there after a commit)
        result = job.texturing
        source = bpy.data.objects.get(self._source_name)
        coll = bpy.data.collections.get(self._coll_name)
        if source is None or coll is None:
            raise SurveyError(f"the mesh '{self._source_name}' or the survey "
                              f"'{self._coll_name}' is gone from the scene (deleted or "
                              "undone while projecting); the texture was written but not "
                              "applied.", self._exr,
                              hint="Project again onto the mesh you want textured.")
        d = self._options.display
        thermal_scene.add_thermal_object(job, [source], coll, context.scene, self._exr,
                                         d.palette, d.reverse)
        cov = result.report["coverage"]
        self.report({"INFO"}, f"Projected {len(result.view_keys)} images: "
                              f"{cov['fraction'] * 100:.1f} % of the surface seen, "
                              f"{cov['temperature_min_C']:.2f} to "
                              f"{cov['temperature_max_C']:.2f} °C; {self._exr}")

    # ------------------------------------------------------------------ running
    def _run_all(self, context):
        prep = kernel_preparation()
        if prep is not None:            # the child compiling the kernels: let it finish
            prep.wait()
        try:
            self._prepare(context)
            self._finish(context, background.drain(self._steps))
            return {"FINISHED"}
        except SurveyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        finally:
            self._discard()

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        for p in ("survey", "image_dir", "output_dir", "overwrite", "units"):
            layout.prop(self, p)
        if self.units == "LINEAR":
            layout.prop(self, "scale")
            layout.prop(self, "offset")
        layout.prop(self, "use_valid_range")
        if self.use_valid_range:
            prop_temperature(layout, context, self, "valid_min")
            prop_temperature(layout, context, self, "valid_max")
        for p in ("texture_size", "texel_size", "blend", "max_angle", "max_views",
                  "harmonise"):
            layout.prop(self, p)
        if self.harmonise != "NONE":
            layout.prop(self, "harmonise_reference")
        layout.prop(self, "use_image_mask")
        if self.use_image_mask:
            layout.prop(self, "mask_threshold")

    def check(self, context):
        return True


class THERMAL3D_OT_project(bpy.types.Operator, _ProjectSettings):
    """Project the survey's radiometric images onto the active mesh: a temperature texture
    (°C per texel, EXR) with provenance, and a palette material on a textured copy"""

    bl_idname = "thermal3d.project"
    bl_label = "Project Thermal Images (Blocking)"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return self._run_all(context)

    def invoke(self, context, event):
        if context.window is None or bpy.app.background:
            return self.execute(context)
        return context.window_manager.invoke_props_dialog(self, width=420)


class THERMAL3D_OT_project_modal(bpy.types.Operator, _ProjectSettings):
    """Project the survey's radiometric images onto the active mesh, with progress in the
    status bar; Esc cancels and writes nothing"""

    bl_idname = "thermal3d.project_interactive"
    bl_label = "Project Thermal Images"
    bl_options = {"REGISTER", "UNDO"}

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self, width=420)

    def execute(self, context):
        if context.window is None or bpy.app.background:
            return self._run_all(context)
        try:
            self._prepare(context)
        except SurveyError as e:
            self._discard()
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self._job = background.BackgroundJob(self._steps, name="thermal3d-projection",
                                             after=kernel_preparation(start=True))
        _PROJECTING.append(self._job)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _end(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        if self._job in _PROJECTING:
            _PROJECTING.remove(self._job)

    def cancel(self, context):
        """Blender ends the operator (a file is loaded, the window closes): the job stops at
        its next step boundary and writes nothing after it."""
        self._job.cancel()
        self._end(context)
        self._discard()

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC":
            job.cancel()
        elif event.type != "TIMER":
            return {"PASS_THROUGH"}
        state, text = job_outcome(job)
        if state == background.RUNNING:
            stage, k, n = job.status
            context.window_manager.progress_update(int(100 * k / max(n, 1)))
            context.workspace.status_text_set(text)
            return {"RUNNING_MODAL"}
        self._end(context)
        if state == background.DONE:
            try:
                self._finish(context, job.result())
            except SurveyError as e:
                self.report({"ERROR"}, str(e))
                return {"CANCELLED"}
            finally:
                self._discard()
            return {"FINISHED"}
        self._discard()
        self.report({"WARNING"} if state == background.CANCELLED else {"ERROR"}, text)
        return {"CANCELLED"}


def status_line(stage: str, k: int, n: int, elapsed: float) -> str:
    """The status bar's text for a projection step."""
    if stage == kernels.PREPARING:
        return f"Thermal 3D: {stage} ({elapsed:.0f} s; Esc cancels)"
    return f"Thermal 3D: {stage} {k}/{n} (Esc cancels)"


def job_outcome(job: "background.BackgroundJob") -> tuple[str, str]:
    """(state, text) of a projection job for the interface: while it runs, RUNNING and the
    status bar's text; once it has ended, its state and the message to report ("" when
    DONE)."""
    state = job.state
    if state == background.RUNNING:
        if job.cancelling:
            return state, "Thermal 3D: cancelling at the end of this step ..."
        stage, k, n = job.status
        return state, status_line(stage, k, n, job.elapsed)
    if state == background.DONE:
        return state, ""
    if state == background.CANCELLED:
        return state, "Projection cancelled; nothing was written."
    try:
        job.result()
    except SurveyError as e:
        return state, str(e)
    except BaseException as e:       # an engine bug: say so rather than fail silently
        return state, f"Projection failed ({type(e).__name__}: {e}); nothing was written."
    return state, "Projection failed; nothing was written."


_PROJECTING: list = []


def projecting() -> bool:
    """Whether an interactive projection runs (one at a time: jobs share caches)."""
    return any(j.state == background.RUNNING for j in _PROJECTING)


_PREPARATION: list = []


def kernel_preparation(start: bool = False) -> "background.BackgroundJob | None":
    """The kernels' preparation job (addon.texturing.warmup) while it runs, else None; ``start``:
    start one first if none has run in this session."""
    if start and not _PREPARATION:
        _PREPARATION.append(background.BackgroundJob(
            kernels.prepare_elsewhere_steps(log=lambda msg: print(msg, file=sys.stderr)),
            name="thermal3d-kernels"))
    job = _PREPARATION[-1] if _PREPARATION else None
    return job if job is not None and job.state == background.RUNNING else None


classes = (THERMAL3D_OT_project, THERMAL3D_OT_project_modal)

# Blender's own helper: registers in order, unregisters in reverse
_register, _unregister = bpy.utils.register_classes_factory(classes)


@bpy.app.handlers.persistent
def _exr_paths_relative(*args):
    """Before a .blend is saved: the projections' temperature.exr recorded relative to it."""
    path = next((a for a in args if isinstance(a, str) and a), "")
    if path and bpy.context.preferences.filepaths.use_relative_paths:
        thermal_scene.relative_exr_paths(path)


def register():
    _register()
    if _exr_paths_relative not in bpy.app.handlers.save_pre:
        bpy.app.handlers.save_pre.append(_exr_paths_relative)
    if not bpy.app.background:      # an interactive session: compile while the user works
        kernel_preparation(start=True)


def unregister():
    for job in _PROJECTING + _PREPARATION:
        job.cancel()
    kernels.stop_children()
    if _exr_paths_relative in bpy.app.handlers.save_pre:
        bpy.app.handlers.save_pre.remove(_exr_paths_relative)
    _unregister()
