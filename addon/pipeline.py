"""The one pipeline both front ends run (scripts/thermal_batch.py and the Blender operators):
a survey's radiometric images projected onto its mesh (addon.texturing.job), the radiometric
correction, the display range, the regions of interest, the deliverables that need no Blender
(web viewer, orthophoto, attributed points) and the report, with the files they go to
(temperature.exr, colourbar.png, rois.csv, rois.json, viewer.html, ortho.tif/.png,
points.ply, report.json). What needs Blender (the textured object, model.glb, model.blend)
the front ends do with the operators' scene code. No bpy.

Temperatures are °C; ``T`` (EXR channel and texels) is the apparent temperature the images
give, ``T_corrected`` the emissivity-corrected one (addon.radiometry.emissivity); the display
shows the corrected one when there is one.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field

import numpy as np

from . import limits
from .delivery import orthophoto, pointcloud, viewer
from .display import colorbar, palettes, units
from .errors import SurveyError
from .inspection import alarms as alarm_rules
from .inspection import roi as roi_files
from .inspection import tasks, validation
from .outputs import OVERWRITE_HINT, check_new
from .texturing.job import TexturingOptions, run_steps, texel_image, write_temperature_exr

RANGE_MODES = ("percentile", "images", "manual")
ANGLE_MODELS = ("fresnel", "glass-table")


@dataclass
class Correction:
    """The emissivity / reflected-temperature correction (addon.radiometry.emissivity): per
    face its material's emissivity (``materials``, name -> ε), else ``emissivity``; the
    reflected apparent temperature (°C); what the images were computed with; the band
    (8-14 µm) or broadband model; optionally the emissivity at each texel's view angle
    (Fresnel, or the IEC TS 62446-3 glass table) and the atmosphere over its camera
    distance (FLIR's transmission model)."""

    reflected_C: float
    emissivity: float | None = None
    materials: dict | None = None
    model: str = "band"
    image_emissivity: float = 1.0
    image_reflected_C: float | None = None
    view_angle: bool = False
    view_angle_model: str = "fresnel"
    humidity_percent: float | None = None
    atmosphere_C: float | None = None

    def check(self, names: dict | None = None) -> None:
        """SurveyError for a value outside its physical range (addon.limits; ``names``: the
        front end's name of each option)."""
        if self.emissivity is not None:
            limits.check("emissivity", self.emissivity, names)
        for name, eps in (self.materials or {}).items():
            try:
                limits.check("material_emissivity", eps)
            except SurveyError as e:
                raise SurveyError(f"material '{name}': {e.message}", hint=e.hint) from None
        limits.check("image_emissivity", self.image_emissivity, names)
        for key in ("reflected_C", "image_reflected_C", "humidity_percent", "atmosphere_C"):
            if getattr(self, key) is not None:
                limits.check(key, getattr(self, key), names)

    def record(self) -> dict:
        """What was applied, with the same keys whatever front end applied it (report.json's
        "radiometric_correction", the EXR header's thermal3d:correction, the material's
        thermal3d_correction, the GLB's metadata). ``atmosphere`` groups the two atmosphere
        values again (None when not corrected for)."""
        atmos = self.humidity_percent is not None and self.atmosphere_C is not None
        return {"model": self.model, "emissivity": self.emissivity,
                "materials": self.materials, "reflected_C": self.reflected_C,
                "image_emissivity": self.image_emissivity,
                "image_reflected_C": self.image_reflected_C,
                "view_angle_fresnel": bool(self.view_angle),
                "view_angle_model": self.view_angle_model.replace("-", "_")
                if self.view_angle else None,
                "humidity_percent": self.humidity_percent, "atmosphere_C": self.atmosphere_C,
                "atmosphere": {"humidity_percent": self.humidity_percent,
                               "atmosphere_C": self.atmosphere_C} if atmos else None}

    def apply(self, T, face, angle_deg, distance_m, face_materials, n_faces) -> np.ndarray:
        """Object temperatures (°C, float64) of texels T (K,) on faces ``face`` (K,), with
        their best views' angles (degrees) and distances (m); ``face_materials``: the
        material name of each of the n_faces faces (or None)."""
        eps = tasks.face_emissivity(n_faces, face_materials, self.materials,
                                    self.emissivity if self.emissivity else 1.0)
        return tasks.correct_texels(
            T, face, angle_deg, eps, self.reflected_C, model=self.model,
            image_emissivity=self.image_emissivity, image_reflected_C=self.image_reflected_C,
            view_angle=self.view_angle, distance_m=distance_m,
            humidity_percent=self.humidity_percent, atmosphere_C=self.atmosphere_C,
            angle_model=self.view_angle_model)


@dataclass
class Display:
    """The palette and the display range: the 2-98 % percentiles of the shown temperatures
    ("percentile"), the mean of the images' own minima and maxima ("images"), or ``range``
    (°C) given ("manual"; the default when a range is given). Over the palette: isotherm
    ``bands`` (palettes.IsothermBand, the rest grey or in the palette) and building-audit
    ``alarms`` (inspection.alarms); ``units``: the legend's unit, "C", "K" or "F" (the
    temperatures stay °C)."""

    palette: str = "iron"
    reverse: bool = False
    range_mode: str | None = None
    range: tuple | None = None
    bands: list = field(default_factory=list)
    rest: str = "palette"
    alarms: list = field(default_factory=list)
    units: str = "C"

    @property
    def mode(self) -> str:
        return self.range_mode or ("manual" if self.range else "percentile")

    def rules(self) -> alarm_rules.ColourRules:
        """What is drawn over the palette (colorize_ex, the legend) and the labels' unit."""
        return alarm_rules.ColourRules(bands=list(self.bands), rest=self.rest,
                                       alarms=list(self.alarms), units=self.units)


@dataclass
class Deliverables:
    """Outputs beside the texture: the web viewer (viewer.html around model.glb), a façade's
    orthophoto (the plane given as point and normal, or fitted to the faces of a material or
    to the largest façade the cameras see, orthophoto.dominant_facade; pixel in mm; surface
    within ``ortho_depth`` m of the plane) and the
    attributed point cloud (at the mesh's vertices, or at a cloud's points within
    ``points_max_distance`` m)."""

    viewer: bool = False
    ortho: bool = False
    ortho_pixel_mm: float = 10.0
    ortho_plane: tuple | None = None
    ortho_material: str | None = None
    ortho_depth: float | None = 0.5
    points: str | None = None           # None: no points.ply; "": at the mesh's vertices
    points_max_distance: float = 0.25
    #: the survey report (report.html, report.pdf: addon.delivery.report, with views the
    #: front end renders) on "a4" or "letter" pages
    report: bool = False
    report_page: str = "a4"


@dataclass
class JobOptions:
    """Everything a job is asked to do (units: metres, °C, degrees)."""

    texturing: TexturingOptions = field(default_factory=TexturingOptions)
    correction: Correction | None = None
    display: Display = field(default_factory=Display)
    rois: dict | None = None             # a tasks.load_rois spec
    rois_source: str = ""                # its file (for messages)
    deliverables: Deliverables = field(default_factory=Deliverables)
    #: control points with T_obs ({id: {"xyz", "T_obs", ...}}): with harmonisation and no
    #: reference image, the level is anchored to them (anchor_level)
    anchor_points: dict | None = None
    anchor_max_distance: float = 0.05    # m: points farther from the mesh are not used

    def check(self, names: dict | None = None) -> None:
        """SurveyError for a value outside its physical range (addon.limits) or a
        combination no job can carry out, before any work starts. ``names``: how the front
        end calls each option (limits key -> flag or property label)."""
        self._check_numbers(names)
        try:
            palettes.palette_name(self.display.palette)
        except ValueError:
            raise SurveyError(f"unknown palette '{self.display.palette}'.", hint="Choose one "
                              "of " + ", ".join(palettes.PALETTES) + ".") from None
        if self.display.mode not in RANGE_MODES:
            raise SurveyError(f"unknown range mode '{self.display.mode}'.",
                              hint="Choose one of " + ", ".join(RANGE_MODES) + ".")
        if self.display.mode == "manual" and not self.display.range:
            raise SurveyError("--range-mode manual needs --range MIN MAX.")
        self._check_rules()
        c = self.correction
        if c is not None:
            if c.reflected_C is None:
                raise SurveyError("an emissivity correction needs the reflected "
                                  "temperature.", hint="Pass --reflected-temperature DEGC "
                                                       "(measured e.g. as in ASTM E1862).")
            if c.view_angle_model not in ANGLE_MODELS:
                raise SurveyError(f"unknown view-angle model '{c.view_angle_model}'.",
                                  hint="Choose fresnel or glass-table.")

    def _check_rules(self) -> None:
        """The isotherm bands and alarms the model's material can show, and the unit."""
        d = self.display
        if len(d.bands) > palettes.MAX_BANDS:
            raise SurveyError(f"{len(d.bands)} isotherm bands: the model shows at most "
                              f"{palettes.MAX_BANDS}.", hint="Give fewer --isotherm bands.")
        if len(d.alarms) > alarm_rules.MAX_ALARMS:
            raise SurveyError(f"{len(d.alarms)} alarms: the model shows at most "
                              f"{alarm_rules.MAX_ALARMS}.", hint="Give fewer --alarm flags.")
        try:
            units.unit_key(d.units)
        except ValueError as e:
            raise SurveyError(f"{e}.", hint="--display-units C, K or F.") from None

    def _check_numbers(self, names) -> None:
        """Every numeric option against its range (addon.limits)."""
        t = self.texturing
        if t.scale is not None or t.offset is not None:
            limits.check("scale", t.scale, names)
            limits.check("offset", t.offset, names)
            if t.scale == 0:
                raise SurveyError("a scale of 0 makes every pixel the same temperature.",
                                  hint="°C = raw · scale + offset: give the camera's scale.")
        lo, hi = t.valid_range
        if lo is not None:
            limits.check("valid_min", lo, names)
        if hi is not None:
            limits.check("valid_max", hi, names)
        if lo is not None and hi is not None:
            limits.check_range("valid_min", "valid_max", lo, hi, names)
        if t.image_mask is not None and getattr(t.image_mask, "mode", "") == "threshold":
            limits.check("mask_threshold", t.image_mask.threshold, names)
        if t.texture_size is not None:
            limits.check("texture_size", t.texture_size, names)
        if t.texel_size is not None:
            limits.check("texel_size", t.texel_size, names)
        limits.check("max_angle", t.params.max_angle, names)
        limits.check("max_views", t.params.max_views, names)
        if self.correction is not None:
            self.correction.check(names)
        if self.display.range:
            limits.check_range("range_min", "range_max", *self.display.range, names)
        d = self.deliverables
        if d.ortho:
            limits.check("ortho_pixel_mm", d.ortho_pixel_mm, names)
            if d.ortho_depth is not None:
                limits.check("ortho_depth", d.ortho_depth, names)
            if d.ortho_plane is not None:
                for v in d.ortho_plane:
                    limits.check("ortho_plane", v, names)
                if not any(d.ortho_plane[3:]):
                    raise SurveyError("the orthophoto plane's normal is (0, 0, 0).",
                                      hint="Give the normal toward the viewer, e.g. 0 -1 0.")
        if d.points is not None:
            limits.check("points_max_distance", d.points_max_distance, names)

    def output_names(self) -> list[str]:
        """The files a job writes into its output folder (Blender's model.glb included)."""
        d = self.deliverables
        return (["temperature.exr", "model.glb", "report.json", "colourbar.png"]
                + (["rois.csv", "rois.json"] if self.rois else [])
                + (["viewer.html"] if d.viewer else [])
                + (["ortho.tif", "ortho.png"] if d.ortho else [])
                + (["points.ply"] if d.points is not None else [])
                + (["report.html", "report.pdf"] if d.report else []))


@dataclass
class JobResult:
    """A job's results: the texturing's (``texturing``: atlas, texels, fusion, channels,
    report), the shown temperatures per texel (T_show: corrected, if any) and as an image
    (``shown``), the correction record, the display range, the regions' statistics."""

    texturing: object
    T_show: np.ndarray | None
    shown: np.ndarray
    correction: dict | None
    vmin: float
    vmax: float
    range_mode: str
    rois: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    #: alarm_rules.rule_areas of the shown temperatures (None: no bands or alarms, or the
    #: texels were not whole)
    areas: dict | None = None


def refuse_existing(out: str, options: JobOptions, overwrite: bool,
                    hint: str = OVERWRITE_HINT) -> None:
    """SurveyError naming the first of the job's files that exists in ``out`` (unless
    ``overwrite``): asked before any work, so that nothing is computed for nothing."""
    for name in options.output_names():
        check_new(os.path.join(out, name), overwrite, hint=hint, folder=False)


def job_steps(network, V, F, image_dir: str, options: JobOptions, face_materials=None,
              exr_path: str | None = None, overwrite: bool = False, log=None):
    """The job as a generator of (stage, done, total) steps (addon.background), returning a
    JobResult: the texturing (texturing.job.run_steps), then, with the texels whole, the
    correction, temperature.exr (``exr_path``, with T_corrected when corrected), the display
    range and the regions. ``face_materials``: the material of each face (correction by
    material, regions by material)."""
    log = log or (lambda msg: None)
    options.check()
    ortho_faces(options.deliverables, face_materials)     # a material the mesh lacks
    if options.rois:
        tasks.check_rois(options.rois, len(F), face_materials, options.rois_source)
    opt = options
    result = yield from run_steps(network, V, F, image_dir, opt.texturing, exr_path=None,
                                  overwrite=overwrite, log=log)
    h = opt.texturing.harmonise
    if h is not None and h.reference is None and opt.anchor_points:
        shift = anchor_level(result, opt.anchor_points, V, F, opt.anchor_max_distance)
        log(f"harmonisation anchored to {shift['points']} control points: level shifted by "
            f"{shift['shift_K']:+.2f} K")
    fusion = result.fusion
    if fusion is None and (opt.correction is not None or opt.rois):
        at = result.report["atlas"]
        raise SurveyError(
            f"the {at['width']} x {at['height']} atlas was fused in {at['tiles']} tiles (too "
            "large to hold whole), and emissivity correction and regions of interest need "
            "the texels whole.", hint="Use a smaller --texture-size or a larger --texel-size "
            "for those, or apply them in Blender to the saved model; nothing was written.")
    T_show = fusion.T if fusion is not None else None
    extra, attrs, record = {}, {}, None
    if opt.correction is not None:
        T_show = opt.correction.apply(fusion.T, result.surface.face, fusion.angle,
                                      fusion.distance, face_materials,
                                      len(F)).astype(np.float32)
        record = opt.correction.record()
        extra["T_corrected"] = texel_image(result, T_show)
        attrs["thermal3d:correction"] = json.dumps(record)
    timings = {}
    if exr_path:
        yield "write", 0, 1
        t = time.perf_counter()
        write_temperature_exr(exr_path, result, extra, attrs, overwrite=overwrite)
        result.report["timings_s"]["write exr"] = timings["write exr"] = \
            time.perf_counter() - t
        log(f"wrote {exr_path}")
    vmin, vmax = display_range(opt.display, T_show if T_show is not None
                               else result.channels["T"], result.report["images"],
                               shift=float(np.nanmedian(T_show - fusion.T))
                               if record is not None else 0.0)
    stats, areas = [], None
    d = opt.display
    if opt.rois:
        stats = tasks.compute_rois(opt.rois, result.atlas, result.surface, T_show,
                                   face_materials, opt.rois_source, bands=d.bands,
                                   alarms=d.alarms)
    if (d.bands or d.alarms) and T_show is not None:
        areas = alarm_rules.rule_areas(T_show, roi_files.texel_areas(result.atlas,
                                                                     result.surface),
                                       d.bands, d.alarms)
    return JobResult(result, T_show, extra.get("T_corrected", result.channels["T"]), record,
                     vmin, vmax, opt.display.mode, stats, timings, areas)


def anchor_level(result, points: dict, V, F, max_distance: float = 0.05) -> dict:
    """Anchor a harmonised texture's level to control points with T_obs: shift it, the
    images it was fused from and the recorded offsets by c = mean(T_obs - T_3D) over the
    points the texture sees (T_3D bilinear at the closest surface point). A common shift of
    every image moves each fused value by exactly c (weighted mean, best view and median
    alike) and leaves the spread, so nothing is fused again. Returns the record that goes
    into report.json's harmonisation "anchor_points"; SurveyError when no point is usable."""
    ids = [k for k, p in points.items() if p.get("T_obs") is not None]
    X = np.array([points[k]["xyz"] for k in ids], np.float64).reshape(-1, 3)
    Xs, face, bary, dmesh = validation.closest_points(np.asarray(V, np.float64),
                                                      np.asarray(F, np.int64), X)
    atlas = result.atlas
    uv = np.einsum("ij,ijk->ik", bary, atlas.uv[atlas.faces[face]])
    T3 = validation.sample_bilinear(np.asarray(result.channels["T"], np.float64),
                                    uv[:, 0] * atlas.width, uv[:, 1] * atlas.height,
                                    fallback_nearest=True)
    ok = np.isfinite(T3) & (dmesh <= max_distance)
    if not ok.any():
        raise SurveyError("no control point with T_obs lies on the textured surface, so the "
                          "harmonised level cannot be anchored to them.",
                          hint="Check --max-control-distance, or give --harmonise-reference.")
    T_obs = np.array([float(points[k]["T_obs"]) for k in ids])
    c = float(np.mean(T_obs[ok] - T3[ok]))
    ch = result.channels
    ch["T"] += np.float32(c)
    if "Y" in ch:
        ch["Y"] = np.where(ch["A"] > 0, ch["Y"] + np.float32(c), ch["Y"]).astype(np.float32)
    if result.fusion is not None:
        result.fusion.T += np.float32(c)
    for key in list(result.images):
        result.images[key] = (result.images[key] + np.float32(c)).astype(np.float32)
    rep = result.report
    cov = rep["coverage"]
    for k in ("temperature_min_C", "temperature_max_C"):
        if cov.get(k) is not None:
            cov[k] += c
    har = rep["harmonisation"]
    for key, e in har["images"].items():
        e["offset_K"] += c
        rep["images"][key]["harmonisation"]["offset_K"] = e["offset_K"]
    record = {"points": int(ok.sum()), "shift_K": c,
              "residuals_K": {ids[i]: float(T_obs[i] - T3[i] - c) if ok[i] else None
                              for i in range(len(ids))}}
    har["anchor"] = "control points " + ", ".join(ids[i] for i in np.flatnonzero(ok))
    har["anchor_points"] = record
    attrs = json.loads(result.attributes["thermal3d:harmonisation"])
    attrs["anchor"] = har["anchor"]
    attrs["offsets_K"] = {k: v + c for k, v in attrs["offsets_K"].items()}
    result.attributes["thermal3d:harmonisation"] = json.dumps(attrs)
    return record


def display_range(display: Display, T, report_images: dict, shift: float = 0.0):
    """(vmin, vmax) °C of ``display``'s mode: percentiles of the shown temperatures T, the
    mean of the images' own ranges (``report_images``: report.json's "images", their
    "valid_range_C"; ``shift``: what the correction moved the temperatures by, at the
    median), or the range given."""
    mode = display.mode
    if mode == "manual":
        lo, hi = display.range
        return float(lo), float(hi)
    if mode == "images":
        lo, hi = images_range(report_images)
        return lo + shift, hi + shift
    return palettes.percentile_range(T)


def images_range(report_images: dict) -> tuple[float, float]:
    """The mean of the images' own minima and of their maxima (report.json's "images" entries'
    "valid_range_C"); SurveyError when no image has one."""
    lims = [e["valid_range_C"] for e in report_images.values()
            if e.get("valid_range_C") and None not in e["valid_range_C"]]
    if not lims:
        raise SurveyError("no image has a range of valid temperatures.",
                          hint="Use the percentile range, or project again.")
    return palettes.range_mean_of_limits(lims)


def ortho_faces(d: Deliverables, face_materials) -> np.ndarray | None:
    """The faces the orthophoto's plane is fitted to: (F,) bool of those with
    ``d.ortho_material``, None for all; SurveyError when no face has that material (asked
    before the job: the hint lists the mesh's materials)."""
    if not (d.ortho and d.ortho_material):
        return None
    faces = np.array([m == d.ortho_material for m in (face_materials or [])], bool)
    if not faces.any():
        names = sorted({m for m in (face_materials or []) if m})
        hint = (f"The mesh's materials: {', '.join(names[:20])}"
                + (f" and {len(names) - 20} more" if len(names) > 20 else "") + "."
                if names else "The mesh has no materials: leave out the material to fit the "
                              "plane to all faces, or give the plane.")
        raise SurveyError(f"no face has the material '{d.ortho_material}'.", hint=hint)
    return faces


def deliver(job: JobResult, V, F, network, out: str, options: JobOptions, glb: str,
            name: str, face_materials=None, overwrite: bool = False, log=None) -> dict:
    """viewer.html (around ``glb``, the model Blender exported), ortho.tif / ortho.png and
    points.ply, as ``options.deliverables`` asks, from the shown temperatures; {key: report
    entry with its "path"}."""
    log = log or (lambda msg: None)
    d, disp = options.deliverables, options.display
    result = job.texturing
    done = {}
    channels = dict(result.channels, T=job.shown)
    if d.viewer:
        html = os.path.join(out, "viewer.html")
        with open(glb, "rb") as f:
            viewer.write_viewer(html, f.read(), {"title": f"{name} – Thermal 3D"},
                                overwrite=overwrite)
        log(f"wrote {html}")
        done["viewer"] = {"path": html}
    if d.ortho:
        faces = ortho_faces(d, face_materials)
        if d.ortho_plane:
            p = d.ortho_plane
            plane = orthophoto.Plane.from_normal(np.array(p[:3]), np.array(p[3:]))
        else:
            eyes = np.array([v.center for v in network.views])
            fit = faces if faces is not None else orthophoto.dominant_facade(V, F, eyes)
            plane = orthophoto.plane_from_faces(V, F, fit, toward=eyes)
        o = orthophoto.orthophoto(V, F, result.atlas, channels, plane, d.ortho_pixel_mm / 1000.0,
                                  max_depth=d.ortho_depth or None, faces=faces)
        tif, png = os.path.join(out, "ortho.tif"), os.path.join(out, "ortho.png")
        orthophoto.write_ortho_tiff(tif, o, overwrite=overwrite)
        orthophoto.write_ortho_png(png, o, disp.palette, job.vmin, job.vmax,
                                   overwrite=overwrite, reverse=disp.reverse, title=name)
        ok = np.isfinite(o.T)
        log(f"wrote {tif} ({o.T.shape[1]} x {o.T.shape[0]} px at {d.ortho_pixel_mm:g} mm, "
            f"{ok.mean() * 100:.1f} % with data) and {png}")
        done["orthophoto"] = {"path": tif, "png": png, "pixel_mm": d.ortho_pixel_mm,
                              "width": int(o.T.shape[1]), "height": int(o.T.shape[0]),
                              "coverage": float(ok.mean()), "plane": plane.as_dict(),
                              "grid": o.geo_dict(),
                              "temperature_min_C": float(o.T[ok].min()) if ok.any() else None,
                              "temperature_max_C": float(o.T[ok].max()) if ok.any() else None}
    if d.points is not None:
        pts = pointcloud.read_ply(d.points)[0] if d.points else None
        s = pointcloud.sample_texture_at(V, F, result.atlas, channels, points=pts,
                                         max_distance=d.points_max_distance
                                         if pts is not None else None)
        ply = os.path.join(out, "points.ply")
        info = pointcloud.write_ply(ply, s.xyz, s.fields(), overwrite=overwrite)
        n_ok = int(np.isfinite(s.temperature).sum())
        log(f"wrote {ply} ({info['points']} points, {n_ok} with a temperature)")
        done["points"] = {"path": ply, "source": d.points or "mesh vertices",
                          "points": int(info["points"]), "with_temperature": n_ok}
    return done


def write_files(job: JobResult, out: str, options: JobOptions, overwrite: bool = False,
                log=None) -> dict:
    """colourbar.png and, with regions, rois.csv and rois.json; {key: path}."""
    log = log or (lambda msg: None)
    d = options.display
    paths = {"colourbar": os.path.join(out, "colourbar.png")}
    colorbar.write_legend_png(paths["colourbar"], job.vmin, job.vmax, d.palette,
                              reverse=d.reverse, overwrite=overwrite,
                              **d.rules().legend_kwargs())
    if job.rois:
        paths["rois_csv"] = roi_files.write_regions_csv(os.path.join(out, "rois.csv"),
                                                        job.rois, overwrite=overwrite)
        paths["rois_json"] = roi_files.write_regions_json(
            os.path.join(out, "rois.json"), job.rois,
            {"temperature": "corrected" if job.correction else "apparent",
             "correction": job.correction, **(rule_report(d, job.areas) if (d.bands or d.alarms)
                                              else {})}, overwrite=overwrite)
        log(f"wrote {len(job.rois)} regions to rois.csv")
    return paths


def report(job: JobResult, options: JobOptions, extra: dict | None = None) -> dict:
    """report.json: the texturing's report (coverage, atlas, fusion, images, warnings,
    timings) with the display, the correction record and the regions, then ``extra`` (the
    front end's sections: outputs, survey date, markers, rig, validation, deliverables)."""
    d = options.display
    rep = dict(job.texturing.report)
    u = units.unit_key(d.units)
    rep["display"] = {"palette": d.palette, "reverse": bool(d.reverse),
                      "range_C": [job.vmin, job.vmax], "range_mode": job.range_mode,
                      "units": u, "units_label": units.unit_label(u),
                      "range_in_units": [units.from_celsius(job.vmin, u),
                                         units.from_celsius(job.vmax, u)]}
    rep["display_range_C"] = [job.vmin, job.vmax]
    if d.bands or d.alarms:
        rep.update(rule_report(d, job.areas))
    rep["radiometric_correction"] = job.correction
    if job.rois:
        rep["rois"] = [st.as_dict() for st in job.rois]
    rep.update(extra or {})
    return rep


def rule_report(d: Display, areas: dict | None) -> dict:
    """report.json's "isotherms" ({"rest", "bands": [...]}) and "alarms" ([...]): each
    band's and alarm's definition and parameters (alarms: the dew point or the f_Rsi limit
    temperature) with its area (m²) and share of the textured area with a temperature
    (``share_of_m2``; all None when the texels were fused in tiles, not held whole)."""
    rec = d.rules().record()
    seen = (areas or {}).get("area_seen_m2")
    for key, entries in (("isotherms", rec["isotherms"]["bands"]), ("alarms", rec["alarms"])):
        names = alarm_rules.unique_names(e["name"] for e in entries)
        for name, e in zip(names, entries):
            got = (areas or {}).get(key, {}).get(name, {})
            e.update(area_m2=got.get("area_m2"), share=got.get("share"), share_of_m2=seen)
    return {"isotherms": {**rec["isotherms"], "precedence": "later bands over earlier "
                          "ones; alarms over the bands"},
            "alarms": rec["alarms"]}


def write_report(path: str, rep: dict, overwrite: bool = False) -> str:
    return tasks.write_json(path, rep, overwrite=overwrite)
