"""The batch's command-line flags (scripts/thermal_batch.py): the parser, and what they become
before any work: the job's options (addon.pipeline.JobOptions) and the checks the batch makes
before it reads the survey. The batch, the campaign checker (addon.compute.campaign) and the
campaign's workers share them, so that a flag means one thing everywhere. No bpy.

Units as the flags say: temperatures in degC, distances in metres (--ortho-pixel in mm),
angles in degrees, times in seconds.
"""

from __future__ import annotations

import argparse
import os

from . import limits
from .errors import SurveyError
from .images.masks import MaskSpec
from .inspection import validation_job
from .inspection.alarms import parse_alarm, parse_isotherm
from .inspection.tasks import load_material_map, load_rois
from .pipeline import Correction, Deliverables, Display, JobOptions
from .texturing.harmonise import HarmoniseOptions
from .texturing.job import TexturingOptions
from .texturing.projection import ProjectionParams

#: The flag of each checked option (addon.limits keys), for the messages.
FLAGS = {"scale": "--scale", "offset": "--offset", "valid_min": "--valid-range MIN",
         "valid_max": "--valid-range MAX", "mask_threshold": "--mask-threshold",
         "texture_size": "--texture-size", "texel_size": "--texel-size",
         "max_angle": "--max-angle", "max_views": "--max-views", "emissivity": "--emissivity",
         "image_emissivity": "--image-emissivity", "reflected_C": "--reflected-temperature",
         "image_reflected_C": "--image-reflected-temperature", "humidity_percent": "--humidity",
         "atmosphere_C": "--atmosphere-temperature", "range_min": "--range MIN",
         "range_max": "--range MAX", "ortho_pixel_mm": "--ortho-pixel",
         "ortho_depth": "--ortho-depth", "ortho_plane": "--ortho-plane",
         "points_max_distance": "--points-max-distance",
         "max_control_distance": "--max-control-distance", "max_dt": "--max-dt",
         "time_offset": "--time-offset", "rig_scale": "--rig-scale"}


def size_arg(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
        return w, h
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not WIDTHxHEIGHT, e.g. 640x512") from None


def views_arg(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number of views >= 0 "
                                         "(0 = every view)")
    return n


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="thermal_batch.py",
        description="Import a thermal survey (cameras + mesh) and write DIR/model.blend.")
    ap.add_argument("--cameras", required=True,
                    help="COLMAP model (folder, sparse/0, sparse/ or workspace), bundle.out, "
                         "or a Metashape camera XML")
    ap.add_argument("--image-list", help="Bundler list.txt (default: found beside bundle.out)")
    ap.add_argument("--images", help="image folder (camera backgrounds, Bundler image sizes)")
    ap.add_argument("--image-size", type=size_arg,
                    help="WIDTHxHEIGHT of every image, for Bundler when images are not at hand")
    ap.add_argument("--mesh", required=True, help="mesh in the cameras' frame: PLY, OBJ, glTF")
    ap.add_argument("--gltf-axes", choices=["spec", "as-stored"], default="spec",
                    help="glTF coordinates: +Y up per spec (default) or as stored")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--no-points", action="store_true", help="skip the sparse point cloud")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace existing outputs in --out")
    ap.add_argument("--control", help="control points CSV (id, x, y, z[, accuracy, T_obs]): "
                                      "marker residuals into report.json; with T_obs (or "
                                      "--observations) the radiometric validation report")
    for add in (_rig_args, _validation_args, _projection_args, _display_args,
                _deliverable_args):
        add(ap)
    return ap


def _rig_args(ap: argparse.ArgumentParser) -> None:
    r = ap.add_argument_group("tandem thermal/visible rig (--cameras is then the VISIBLE "
                              "network)")
    r.add_argument("--rig", metavar="RIG.json",
                   help="rig file (lever arm, boresight, thermal intrinsics): thermal cameras "
                        "derived from the visible cameras, paired with the TIFFs in --images")
    r.add_argument("--estimate-rig", metavar="OUT.json",
                   help="estimate the rig offset from --thermal-cameras, write it to OUT.json "
                        "and derive the thermal cameras with it")
    r.add_argument("--thermal-cameras", metavar="FILE",
                   help="a second network (COLMAP, bundle.out, Metashape XML) in the same "
                        "frame with thermal poses for some pairs (for --estimate-rig)")
    r.add_argument("--pair", choices=["name", "time"],
                   help="pair visible and thermal images by name (default) or capture time")
    r.add_argument("--times", metavar="CSV",
                   help="capture times (name,time rows; seconds or date-times) for --pair "
                        "time (default: the images' EXIF)")
    r.add_argument("--visible-images", metavar="DIR",
                   help="folder of the visible images (EXIF times for --pair time; Bundler "
                        "image sizes)")
    r.add_argument("--max-dt", type=float, metavar="S",
                   help="largest capture-time difference of a pair, seconds (default 0.5)")
    r.add_argument("--time-offset", type=float, metavar="S",
                   help="thermal clock minus visible clock, seconds (default 0)")
    r.add_argument("--rig-scale", type=float, metavar="S",
                   help="world units per metre of the visible network (default 1)")


def _validation_args(ap: argparse.ArgumentParser) -> None:
    v = ap.add_argument_group("radiometric validation (with --control and a projection)")
    v.add_argument("--observations", metavar="CSV",
                   help="T_obs by control point id (id, T_obs (degC)[, ...]), merged with "
                        "--control: DIR/validation.json/.csv/.png/.html")
    v.add_argument("--max-control-distance", type=float, default=0.05, metavar="M",
                   help="largest distance of a control point from the mesh, metres "
                        "(default 0.05; farther: 'off mesh')")


def _projection_args(ap: argparse.ArgumentParser) -> None:
    t = ap.add_argument_group("thermal projection (runs when --images holds radiometric TIFFs)")
    t.add_argument("--no-project", action="store_true",
                   help="only import: no temperature.exr / model.glb / report.json")
    t.add_argument("--texture-size", type=int, help="atlas size in texels (square)")
    t.add_argument("--keep-uvs", action="store_true",
                   help="use the mesh's own UV map (needs --texture-size) instead of unwrapping")
    t.add_argument("--texel-size", type=float,
                   help="texel size in metres (default: the survey's median GSD)")
    t.add_argument("--units", choices=["celsius", "kelvin", "decikelvin", "centikelvin",
                                       "decicelsius", "tlinear"],
                   help="units of the radiometric TIFFs (default: detected)")
    t.add_argument("--scale", type=float, help="degC = raw * scale + offset (with --offset)")
    t.add_argument("--offset", type=float, help="see --scale")
    t.add_argument("--valid-range", type=float, nargs=2, metavar=("MIN", "MAX"),
                   help="use only pixels within [MIN, MAX] degC (e.g. -30 200 drops a night sky)")
    t.add_argument("--masks", help="folder of per-image masks (white = use), named like the images")
    t.add_argument("--image-mask", choices=["none", "threshold"], default="none",
                   help="threshold: per image, keep pixels >= --mask-threshold of the image's "
                        "normalised range, largest connected component only")
    t.add_argument("--mask-threshold", type=float, default=0.8)
    t.add_argument("--blend", choices=["weighted", "best", "median"], default="weighted",
                   help="fusion of overlapping views (default weighted; formula in docs/fusion.md)")
    t.add_argument("--max-angle", type=float, default=75.0,
                   help="largest view angle from the surface normal, degrees (default 75)")
    t.add_argument("--sampling", choices=["bilinear", "nearest"], default="bilinear")
    t.add_argument("--max-views", type=views_arg, default=16,
                   help="per texel, fuse at most this many views: the best-ranked for its "
                        "face that pass every test (default 16; 0 = every view)")
    t.add_argument("--dji-sdk", metavar="DIR",
                   help="DJI Thermal SDK folder (dji_thermal_sdk_..., with utility/bin): reads "
                        "DJI R-JPEGs (H20T, M30T, M3T, H30T) through its dji_irp")
    t.add_argument("--harmonise", choices=["none", "offsets", "gains"], default="none",
                   help="estimate one offset per image (gains: and a gain) from where the "
                        "images overlap and apply it before fusion (camera drift); recorded "
                        "in report.json and the EXR header. Never on by default")
    t.add_argument("--harmonise-reference", metavar="NAME",
                   help="keep this image's level (its name or file stem) instead of the "
                        "weighted mean of the offsets")


def _display_args(ap: argparse.ArgumentParser) -> None:
    d = ap.add_argument_group("display and inspection")
    d.add_argument("--palette", default="iron",
                   help="iron, rainbow, white-hot, black-hot, arctic, lava, inferno, magma, "
                        "turbo, viridis")
    d.add_argument("--reverse-palette", action="store_true")
    d.add_argument("--range", type=float, nargs=2, metavar=("MIN", "MAX"),
                   help="display range in degC (implies --range-mode manual)")
    d.add_argument("--range-mode", choices=["percentile", "images", "manual"],
                   help="percentile (2-98 %%, default), images (mean of per-image minima and "
                        "maxima), manual (--range)")
    d.add_argument("--emissivity", type=float,
                   help="emissivity of the surface (default 1: no correction)")
    d.add_argument("--materials", help="JSON/CSV: mesh material -> emissivity (or preset name)")
    d.add_argument("--reflected-temperature", type=float, help="reflected temperature, degC")
    d.add_argument("--image-emissivity", type=float, default=1.0,
                   help="emissivity the images were computed with (default 1)")
    d.add_argument("--image-reflected-temperature", type=float,
                   help="reflected temperature the images were computed with (default: "
                        "--reflected-temperature)")
    d.add_argument("--correction", choices=["band", "broadband"], default="band",
                   help="8-14 um band (default) or Stefan-Boltzmann")
    d.add_argument("--humidity", type=float,
                   help="relative humidity %% (with --atmosphere-temperature: atmospheric "
                        "transmission over each texel's camera distance)")
    d.add_argument("--atmosphere-temperature", type=float, help="air temperature, degC")
    d.add_argument("--view-angle-correction", action="store_true",
                   help="emissivity at each texel's view angle (--view-angle-model)")
    d.add_argument("--view-angle-model", choices=["fresnel", "glass-table"], default="fresnel",
                   help="Fresnel from the normal emissivity (default), or the IEC TS 62446-3 "
                        "table of glass by angle")
    d.add_argument("--roi", help="JSON regions of interest -> rois.csv, rois.json")
    d.add_argument("--isotherm", action="append", default=[], metavar="LOW:HIGH:COLOUR",
                   help="an isotherm band (repeatable, at most 8; a later one over an earlier "
                        "one): LOW..HIGH degC, LOW only for above (25::red), HIGH only for "
                        "below (:10:blue); COLOUR a name or #RRGGBB. A negative LOW needs "
                        "--isotherm=-5:0:blue")
    d.add_argument("--alarm", action="append", default=[], metavar="KIND:...",
                   help="a building-audit alarm (repeatable, at most 4): "
                        "dewpoint:AIR_C:RH[:MARGIN] marks surfaces at or below the dew point "
                        "plus MARGIN K (default 0; 3 for mould risk); "
                        "frsi:IN_C:OUT_C[:THRESHOLD] marks f_Rsi below THRESHOLD (default "
                        "0.7). Areas in report.json")
    d.add_argument("--display-units", type=str.upper, choices=["C", "K", "F"], default="C",
                   help="unit of the legend's labels and of model.blend's display (default C); "
                        "temperatures in report.json and the files stay degC")


def _deliverable_args(ap: argparse.ArgumentParser) -> None:
    o = ap.add_argument_group("deliverables (with a projection)")
    o.add_argument("--viewer", action="store_true",
                   help="viewer.html: self-contained browser viewer of model.glb (°C readout)")
    o.add_argument("--ortho", action="store_true",
                   help="ortho.tif (float32 degC, NaN = no data) + ortho.png (scale bar, "
                        "legend): orthophoto of a facade plane")
    o.add_argument("--ortho-pixel", type=float, default=10.0, metavar="MM",
                   help="orthophoto pixel size in millimetres (default 10)")
    o.add_argument("--ortho-plane", type=float, nargs=6, metavar=("X", "Y", "Z", "NX", "NY",
                                                                   "NZ"),
                   help="the plane: a point and the normal toward the viewer (default: fitted "
                        "to the faces of --ortho-material, or to the largest façade the "
                        "cameras see)")
    o.add_argument("--ortho-material", metavar="NAME",
                   help="fit the plane to the faces with this mesh material")
    o.add_argument("--ortho-depth", type=float, default=0.5, metavar="M",
                   help="only surface within this distance of the plane (default 0.5 m; 0 = "
                        "all in front of it)")
    o.add_argument("--points", nargs="?", const="", metavar="CLOUD.ply",
                   help="points.ply: temperature, views, spread at the mesh's vertices, or at "
                        "the points of CLOUD.ply")
    o.add_argument("--points-max-distance", type=float, default=0.25, metavar="M",
                   help="points of CLOUD.ply farther from the mesh get no value (default 0.25)")
    o.add_argument("--report", action="store_true",
                   help="report.html (self-contained, offline) and report.pdf: the survey, "
                        "parameters, coverage, rendered views with the legend, regions, "
                        "alarms, validation (docs/report.md)")
    o.add_argument("--report-page", choices=["a4", "letter"], default="a4",
                   help="page size of report.pdf (default a4)")


RIG_DEFAULTS = {"pair": "name", "max_dt": 0.5, "time_offset": 0.0, "rig_scale": 1.0}


def check_rig_args(args) -> None:
    """Rig options that go together (SurveyError); fills in their defaults (RIG_DEFAULTS)."""
    rigged = args.rig or args.estimate_rig
    if args.rig and args.estimate_rig:
        raise SurveyError("--rig and --estimate-rig were both given.", args.rig,
                          hint="Give --rig RIG.json to use a known offset, or --estimate-rig "
                               "OUT.json with --thermal-cameras to compute one.")
    if args.estimate_rig and not args.thermal_cameras:
        raise SurveyError("--estimate-rig needs --thermal-cameras FILE.", args.estimate_rig,
                          hint="Give a network (COLMAP, bundle.out, Metashape XML) with the "
                               "thermal poses of some pairs, in the frame of --cameras.")
    if args.thermal_cameras and not args.estimate_rig:
        raise SurveyError("--thermal-cameras is only used to estimate a rig offset.",
                          args.thermal_cameras,
                          hint="Add --estimate-rig OUT.json, or leave --thermal-cameras out.")
    if args.rig and not args.images:
        raise SurveyError("--rig needs --images DIR with the thermal TIFFs.", args.rig,
                          hint="Their names (or capture times) pair them with the visible "
                               "cameras of --cameras.")
    if not rigged:
        given = [f"--{k.replace('_', '-')}" for k in (*RIG_DEFAULTS, "times", "visible_images")
                 if getattr(args, k) is not None]
        if given:
            raise SurveyError(f"{', '.join(given)} only apply to a tandem rig.",
                              hint="Add --rig RIG.json (or --estimate-rig OUT.json), or leave "
                                   "them out.")
    for k, v in RIG_DEFAULTS.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    if args.times and args.pair != "time":
        raise SurveyError("--times is for pairing by capture time.", args.times,
                          hint="Add --pair time, or leave --times out.")


def job_options(args) -> JobOptions:
    """The job's options (addon.pipeline.JobOptions) from the command line; the files they
    name (materials, regions) read, so that a bad one fails before the run."""
    params = ProjectionParams(max_angle=args.max_angle, blend=args.blend,
                                             sampling=args.sampling, max_views=args.max_views)
    limits.check("mask_threshold", args.mask_threshold, FLAGS)
    spec = MaskSpec(mode="threshold", threshold=args.mask_threshold) \
        if args.image_mask == "threshold" else None
    if args.harmonise_reference and args.harmonise == "none":
        raise SurveyError("--harmonise-reference needs --harmonise offsets or "
                                     "gains.", hint="Add --harmonise offsets.")
    harmonise = None if args.harmonise == "none" else HarmoniseOptions(
        mode=args.harmonise, reference=args.harmonise_reference)
    tex = TexturingOptions(
        image_mask=spec, units=args.units, scale=args.scale, offset=args.offset,
        valid_range=tuple(args.valid_range) if args.valid_range else (None, None),
        mask_dir=args.masks, texture_size=args.texture_size, texel_size=args.texel_size,
        params=params, harmonise=harmonise, dji_sdk=args.dji_sdk)
    correction = None
    if args.emissivity is not None or args.materials is not None:
        correction = Correction(
            reflected_C=args.reflected_temperature, emissivity=args.emissivity,
            materials=load_material_map(args.materials) if args.materials else None,
            model=args.correction, image_emissivity=args.image_emissivity,
            image_reflected_C=args.image_reflected_temperature,
            view_angle=bool(args.view_angle_correction),
            view_angle_model=args.view_angle_model, humidity_percent=args.humidity,
            atmosphere_C=args.atmosphere_temperature)
    display = Display(palette=args.palette, reverse=bool(args.reverse_palette),
                                   range_mode=args.range_mode,
                                   range=tuple(args.range) if args.range else None,
                                   bands=_specs("--isotherm", args.isotherm,
                                                parse_isotherm),
                                   alarms=_specs("--alarm", args.alarm,
                                                 parse_alarm),
                                   units=args.display_units)
    deliver = Deliverables(
        viewer=bool(args.viewer), ortho=bool(args.ortho), ortho_pixel_mm=args.ortho_pixel,
        ortho_plane=tuple(args.ortho_plane) if args.ortho_plane else None,
        ortho_material=args.ortho_material, ortho_depth=args.ortho_depth,
        points=args.points, points_max_distance=args.points_max_distance,
        report=bool(args.report), report_page=args.report_page)
    return JobOptions(texturing=tex, correction=correction, display=display,
                                   rois=load_rois(args.roi) if args.roi else None,
                                   rois_source=args.roi or "", deliverables=deliver)


def _specs(flag: str, texts, parse) -> list:
    """Each of a repeated flag's values parsed (alarms.parse_isotherm, parse_alarm);
    SurveyError naming the flag and the value it refuses."""
    out = []
    for text in texts:
        try:
            out.append(parse(text))
        except ValueError as e:
            raise SurveyError(f"{flag} {text}: {e}.",
                                         hint=f"See thermal_batch.py --help for {flag}.") \
                from None
    return out


#: Rig options checked by addon.limits (their flags in FLAGS).
RIG_LIMITS = ("max_control_distance", "max_dt", "time_offset", "rig_scale")


def checked(args, log=None) -> tuple[JobOptions | None, list, bool]:
    """Every option of parsed ``args`` checked, and the files they name read, before any work,
    in the batch's order: (the job's options, None without a projection; the control points
    (addon.inspection.validation_job.load_points); whether they carry T_obs, so that the
    validation report is made). SurveyError naming the flag and the fix. ``log`` (a
    function of one message) is told what is given but has no effect."""
    check_rig_args(args)
    for key in RIG_LIMITS:
        limits.check(key, getattr(args, key), FLAGS)
    project = bool(args.images) and not args.no_project
    options = job_options(args) if project else None
    if args.report and not project:
        raise SurveyError("the survey report needs a projection.", hint="Give --images "
                          "with the radiometric images (and leave out --no-project).")
    if options is not None:
        options.check(FLAGS)
    points = validation_job.load_points(args.control, args.observations)
    validating = validation_job.has_observations(points)
    if validating and not project:
        if args.observations:
            raise SurveyError("the validation report needs a projection.", args.observations,
                              hint="Give --images with the radiometric TIFFs (and leave out "
                                   "--no-project).")
        if log is not None:
            log("--control: the control points carry T_obs, but without a projection "
                "(--images with radiometric TIFFs) there is no validation report")
    if validating and project:
        options.anchor_points = points          # the harmonised level is theirs
        options.anchor_max_distance = args.max_control_distance
    if (args.scale is None) != (args.offset is None):
        raise SurveyError("--scale and --offset go together (degC = raw * scale + offset).",
                          hint="Give both, or --units.")
    if args.images and not os.path.isdir(args.images):
        raise SurveyError("the image folder does not exist.", args.images,
                          hint="Give the folder that holds the survey's images.")
    return options, points, validating
