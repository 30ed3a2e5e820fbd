"""Thermal 3D batch job: survey cameras + mesh -> DIR/model.blend.

    blender -b --python scripts/thermal_batch.py -- --cameras PATH --mesh PATH --out DIR [...]
    python scripts/thermal_batch.py --cameras PATH --mesh PATH --out DIR [...]   (bpy wheel)

--cameras is a COLMAP model (folder, sparse/0, sparse/ or workspace root) or a Bundler
bundle.out (with --image-list, else list.txt beside it). Errors are printed as one message
naming the file and the fix, with exit status 2; nothing existing is overwritten unless
--overwrite is given. Progress goes to stderr.

With --rig RIG.json (or --estimate-rig OUT.json --thermal-cameras FILE) --cameras is the VISIBLE
network of a tandem rig: thermal cameras are derived from it for the thermal TIFFs in --images
(paired by name or capture time; addon/cameras/tandem.py, addon/cameras/rig.py). --control with a
T_obs column (or --observations) adds the radiometric validation report (validation.*).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from importlib import import_module
from types import SimpleNamespace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXIT_BAD_INPUT = 2


def _script_args() -> list[str]:
    """Arguments meant for this script, under `blender -b --python` or plain python."""
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1:]
    try:
        import bpy

        if bpy.app.binary_path and not getattr(bpy.app, "module", False):
            return []  # inside Blender without '--': Blender's own arguments only
    except ImportError:
        pass
    return sys.argv[1:]


def _ensure_dependencies() -> None:
    """Make pycolmap & co. importable: an installed extension or a Blender that already has
    them needs nothing; a plain checkout inside Blender borrows the checkout's .venv."""
    if importlib.util.find_spec("pycolmap") is not None:
        return
    venv = os.path.join(ROOT, ".venv", "lib", f"python{sys.version_info[0]}."
                        f"{sys.version_info[1]}", "site-packages")
    if os.path.isdir(venv):
        sys.path.append(venv)  # appended: Blender's own numpy keeps precedence
    if importlib.util.find_spec("pycolmap") is None:
        raise SystemExit("thermal_batch: error: pycolmap is not importable. Install the "
                         "Thermal 3D extension in this Blender, or run the README's setup "
                         "command so that .venv exists.")


def load_extension():
    """The Thermal 3D package this script belongs to (its folder is the extension root)."""
    for name, mod in list(sys.modules.items()):
        f = getattr(mod, "__file__", None)
        if name.endswith("thermal3d") and f and os.path.dirname(os.path.abspath(f)) == ROOT:
            return mod
    spec = importlib.util.spec_from_file_location(
        "thermal3d", os.path.join(ROOT, "__init__.py"), submodule_search_locations=[ROOT])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["thermal3d"] = mod
    spec.loader.exec_module(mod)
    return mod


#: The extension's modules the batch uses, by the name it uses for them.
ENGINE = ("addon.errors", "addon.limits", "addon.outputs", "addon.pipeline", "addon.background",
          "addon.cameras.bundler", "addon.cameras.colmap", "addon.cameras.control",
          "addon.cameras.metashape", "addon.cameras.rig", "addon.cameras.tandem",
          "addon.delivery.pointcloud", "addon.images.masks", "addon.inspection.tasks",
          "addon.inspection.validation", "addon.inspection.validation_job",
          "addon.texturing.harmonise", "addon.texturing.projection", "operators.gltf_export",
          "operators.survey_scene", "operators.thermal_scene", "addon.inspection.alarms",
          "operators.display_scene")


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


def engine(ext) -> SimpleNamespace:
    """The modules of ENGINE (and addon.texturing.job as ``texturing``) from the package
    ``ext`` (a checkout loaded as ``thermal3d``, or the installed extension,
    ``bl_ext.<repository>.thermal3d``: its name is known only at run time)."""
    mods = {name.rsplit(".", 1)[1]: import_module(f"{ext.__name__}.{name}") for name in ENGINE}
    mods["texturing"] = import_module(f"{ext.__name__}.addon.texturing.job")
    return SimpleNamespace(**mods)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
        return w, h
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not WIDTHxHEIGHT, e.g. 640x512") from None


def _views(text: str) -> int:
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
    ap.add_argument("--image-size", type=_size,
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
    t.add_argument("--max-views", type=_views, default=16,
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


def log(msg: str) -> None:
    print(f"[thermal3d] {msg}", file=sys.stderr, flush=True)


def run(args) -> int:
    import bpy

    ext = load_extension()
    if not hasattr(bpy.types.Scene, "thermal3d_display"):
        ext.register()  # a checkout, not an enabled extension: its settings and operators
    t3d = engine(ext)
    SurveyError = t3d.errors.SurveyError
    t0 = time.perf_counter()
    out = os.path.abspath(args.out)
    blend = os.path.join(out, "model.blend")
    project = bool(args.images) and not args.no_project
    outputs = [blend] + ([os.path.join(out, n) for n in ("temperature.exr", "model.glb",
                                                         "report.json")] if project else [])
    try:
        _check_rig_args(args, SurveyError)
        for key in ("max_control_distance", "max_dt", "time_offset", "rig_scale"):
            t3d.limits.check(key, getattr(args, key), FLAGS)
        # every option checked, and the files they name read, before any work
        options = _job_options(t3d, args) if project else None
        if args.report and not project:
            raise SurveyError("the survey report needs a projection.", hint="Give --images "
                              "with the radiometric images (and leave out --no-project).")
        if options is not None:
            options.check(FLAGS)
        points = t3d.validation_job.load_points(args.control, args.observations)
        validating = t3d.validation_job.has_observations(points)
        if validating and not project:
            if args.observations:
                raise SurveyError("the validation report needs a projection.",
                                  args.observations,
                                  hint="Give --images with the radiometric TIFFs (and leave "
                                       "out --no-project).")
            log("--control: the control points carry T_obs, but without a projection "
                "(--images with radiometric TIFFs) there is no validation report")
        if validating and project:
            outputs += [os.path.join(out, n) for n in t3d.validation_job.FILES]
            options.anchor_points = points          # the harmonised level is theirs
            options.anchor_max_distance = args.max_control_distance
        if args.estimate_rig:
            outputs.append(os.path.abspath(args.estimate_rig))
        for path in outputs:
            if os.path.exists(path) and not args.overwrite:
                raise SurveyError("the output already exists.", path,
                                  hint="Choose another --out folder or pass --overwrite.")
        if (args.scale is None) != (args.offset is None):
            raise SurveyError("--scale and --offset go together (degC = raw * scale + offset).",
                              hint="Give both, or --units.")
        if args.images and not os.path.isdir(args.images):
            raise SurveyError("the image folder does not exist.", args.images,
                              hint="Give the folder that holds the survey's images.")
        cams = os.path.abspath(args.cameras)
        rigged = bool(args.rig or args.estimate_rig)
        network = _read_network(t3d, cams, args, args.visible_images if rigged else args.images,
                                with_points=not args.no_points)
        log(f"read {len(network.views)} cameras, {len(network.points)} points from "
            f"{network.source} ({time.perf_counter() - t0:.1f} s)")
        markers_report = _markers(t3d, cams, args.control, network)
        if markers_report:
            log(f"markers: {markers_report['rms_px']:.2f} px RMS over "
                f"{markers_report['count']} image measurements")
        for msg in network.messages:
            log(msg)
        rig_report, pending_rig = None, None
        if rigged:
            network, rig_report, pending_rig = _rig(t3d, args, network)
        # An empty factory scene that keeps preferences (and so an installed extension).
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        scene = bpy.context.scene
        objs = t3d.survey_scene.import_mesh(
            os.path.abspath(args.mesh), "AS_STORED" if args.gltf_axes == "as-stored" else "SPEC")
        coll = t3d.survey_scene.build_survey(scene, network, image_dir=args.images,
                                             with_points=not args.no_points)
        for o in objs:
            for c in list(o.users_collection):
                c.objects.unlink(o)
            coll.objects.link(o)
        if rig_report:
            import json

            coll["thermal3d_rig"] = json.dumps(rig_report)   # shown in Thermal > Survey
        log(f"scene built ({time.perf_counter() - t0:.1f} s)")
        extra_report = {k: v for k, v in (("markers", markers_report), ("rig", rig_report))
                        if v}
        # every output into a staging folder, moved in as one set once all are written
        stage = t3d.outputs.StagedOutputs(out)
        try:
            if project:
                _project(t3d, args, options, network, objs, coll, stage, extra_report,
                         points if validating else None)
            elif extra_report:
                t3d.tasks.write_json(os.path.join(stage.path, "report.json"), extra_report)
            for mat in bpy.data.materials:       # the .blend finds the EXR beside itself
                if "thermal3d_exr" in mat and os.path.dirname(mat["thermal3d_exr"]) == \
                        stage.path:
                    mat["thermal3d_exr"] = "//" + os.path.basename(mat["thermal3d_exr"])
            bpy.ops.wm.save_as_mainfile(filepath=os.path.join(stage.path, "model.blend"),
                                        compress=True, copy=True)
            stage.commit()
        finally:
            stage.discard()                      # (nothing left there after a commit)
        log(f"wrote {blend} ({time.perf_counter() - t0:.1f} s)")
        if pending_rig is not None:
            path, rig = pending_rig
            t3d.rig.write_rig(path, rig.offset, rig.thermal_camera)
            log(f"wrote the estimated rig offset to {path}")
    except SurveyError as e:
        print(f"thermal_batch: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as e:  # e.g. an output folder that cannot be written
        where = f"{e.filename}: " if e.filename else ""
        print(f"thermal_batch: error: {where}{e.strerror or e}. Check the path and that you "
              "may write there.", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


def _read_network(t3d, path, args, image_dir, with_points=True):
    """A camera network from a COLMAP model, a Bundler bundle.out or a Metashape XML."""

    if path.lower().endswith(".xml"):
        return t3d.metashape.read_metashape(path)
    if path.lower().endswith(".out"):
        return t3d.bundler.read_bundler(
            path, list_path=args.image_list, image_dir=image_dir, image_size=args.image_size)
    return t3d.colmap.read_colmap(path, with_points=with_points)


RIG_DEFAULTS = {"pair": "name", "max_dt": 0.5, "time_offset": 0.0, "rig_scale": 1.0}


def _check_rig_args(args, SurveyError) -> None:
    """Rig options that go together; fills in their defaults."""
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


def _rig(t3d, args, visible):
    """(thermal network, report.json's "rig", (path, Rig) to write or None) from the visible
    network and --rig, or --estimate-rig with --thermal-cameras."""
    vis_names = [v.name for v in visible.views]
    kw = dict(mode=args.pair, times_csv=args.times, visible_dir=args.visible_images,
              thermal_dir=args.images, max_dt=args.max_dt, time_offset=args.time_offset)
    estimation, pending = None, None
    if args.estimate_rig:
        tpath = os.path.abspath(args.thermal_cameras)
        observed = _read_network(t3d, tpath, args, args.images, with_points=False)
        pairing = t3d.tandem.pair(vis_names, [v.name for v in observed.views], **kw,
                                  source=tpath)
        rig, estimation = t3d.tandem.estimate(visible, observed, pairing, args.rig_scale)
        rig.source = os.path.abspath(args.estimate_rig)
        estimation = dict(estimation, thermal_cameras=tpath, n_pairs=len(pairing.pairs),
                          unpaired_visible=pairing.unpaired_visible,
                          unpaired_thermal=pairing.unpaired_thermal,
                          pairing_messages=pairing.messages)
        roll, pitch, yaw = rig.offset.boresight()
        log(f"rig offset estimated from {estimation['n_used']} of {len(pairing.pairs)} pairs: "
            f"lever arm {', '.join(f'{x:.4f}' for x in rig.offset.lever)} m, boresight roll "
            f"{roll:.3f}, pitch {pitch:.3f}, yaw {yaw:.3f} deg; residuals "
            f"{estimation['rms_rotation_deg']:.3f} deg, {estimation['rms_position_m']:.4f} m "
            f"RMS; rejected: {', '.join(estimation['rejected']) or 'none'}")
        pending = (rig.source, rig)
    else:
        rig = t3d.rig.read_rig(os.path.abspath(args.rig))
    if args.images:
        pairing = t3d.tandem.pair(vis_names, t3d.tandem.thermal_image_names(args.images), **kw)
    thermal = t3d.tandem.derive(visible, rig, pairing, args.rig_scale)
    times = None
    if args.pair == "time":
        times = os.path.abspath(args.times) if args.times else "exif"
    report = t3d.tandem.rig_report(rig, pairing, thermal, args.rig_scale, args.pair, times,
                                   args.max_dt, args.time_offset)
    report["estimated"] = estimation is not None
    if estimation is not None:
        report["estimation"] = estimation
    log(f"rig: {report['n_pairs']} thermal cameras from {rig.source}; unpaired: "
        f"{len(pairing.unpaired_visible)} visible, {len(pairing.unpaired_thermal)} thermal")
    for msg in report["messages"]:
        log(msg)
    return thermal, report, pending


def bpy_scene():
    import bpy

    return bpy.context.scene


def _markers(t3d, cams, control, network):
    """report.json's "markers": per-marker RMS (px) and count, overall RMS, from the survey
    file's markers (Metashape XML) measured in the images, their 3-D positions from the
    control CSV (else the file's references)."""

    if not cams.lower().endswith(".xml"):
        if control:
            log("--control: image measurements of markers come from a Metashape XML; "
                "this survey format has none, so no residuals")
        return None
    markers = t3d.metashape.read_markers(cams)
    if not markers:
        return None
    cps = None
    if control:
        cps = {k: v["xyz"] for k, v in
               t3d.control.read_control(control).items()}
    res = t3d.metashape.marker_residuals(network, markers, cps)
    return {"rms_px": res["rms_px"], "count": res["count"],
            "per_marker": {k: {"rms_px": v["rms_px"], "count": v["count"]}
                           for k, v in res["markers"].items()},
            "control": control}


def _job_options(t3d, args):
    """The job's options (addon.pipeline.JobOptions) from the command line; the files they
    name (materials, regions) read, so that a bad one fails before the run."""
    params = t3d.projection.ProjectionParams(max_angle=args.max_angle, blend=args.blend,
                                             sampling=args.sampling, max_views=args.max_views)
    t3d.limits.check("mask_threshold", args.mask_threshold, FLAGS)
    spec = t3d.masks.MaskSpec(mode="threshold", threshold=args.mask_threshold) \
        if args.image_mask == "threshold" else None
    if args.harmonise_reference and args.harmonise == "none":
        raise t3d.errors.SurveyError("--harmonise-reference needs --harmonise offsets or "
                                     "gains.", hint="Add --harmonise offsets.")
    harmonise = None if args.harmonise == "none" else t3d.harmonise.HarmoniseOptions(
        mode=args.harmonise, reference=args.harmonise_reference)
    tex = t3d.texturing.TexturingOptions(
        image_mask=spec, units=args.units, scale=args.scale, offset=args.offset,
        valid_range=tuple(args.valid_range) if args.valid_range else (None, None),
        mask_dir=args.masks, texture_size=args.texture_size, texel_size=args.texel_size,
        params=params, harmonise=harmonise, dji_sdk=args.dji_sdk)
    correction = None
    if args.emissivity is not None or args.materials is not None:
        correction = t3d.pipeline.Correction(
            reflected_C=args.reflected_temperature, emissivity=args.emissivity,
            materials=t3d.tasks.load_material_map(args.materials) if args.materials else None,
            model=args.correction, image_emissivity=args.image_emissivity,
            image_reflected_C=args.image_reflected_temperature,
            view_angle=bool(args.view_angle_correction),
            view_angle_model=args.view_angle_model, humidity_percent=args.humidity,
            atmosphere_C=args.atmosphere_temperature)
    display = t3d.pipeline.Display(palette=args.palette, reverse=bool(args.reverse_palette),
                                   range_mode=args.range_mode,
                                   range=tuple(args.range) if args.range else None,
                                   bands=_specs(t3d, "--isotherm", args.isotherm,
                                                t3d.alarms.parse_isotherm),
                                   alarms=_specs(t3d, "--alarm", args.alarm,
                                                 t3d.alarms.parse_alarm),
                                   units=args.display_units)
    deliver = t3d.pipeline.Deliverables(
        viewer=bool(args.viewer), ortho=bool(args.ortho), ortho_pixel_mm=args.ortho_pixel,
        ortho_plane=tuple(args.ortho_plane) if args.ortho_plane else None,
        ortho_material=args.ortho_material, ortho_depth=args.ortho_depth,
        points=args.points, points_max_distance=args.points_max_distance,
        report=bool(args.report), report_page=args.report_page)
    return t3d.pipeline.JobOptions(texturing=tex, correction=correction, display=display,
                                   rois=t3d.tasks.load_rois(args.roi) if args.roi else None,
                                   rois_source=args.roi or "", deliverables=deliver)


def _specs(t3d, flag: str, texts, parse) -> list:
    """Each of a repeated flag's values parsed (alarms.parse_isotherm, parse_alarm);
    SurveyError naming the flag and the value it refuses."""
    out = []
    for text in texts:
        try:
            out.append(parse(text))
        except ValueError as e:
            raise t3d.errors.SurveyError(f"{flag} {text}: {e}.",
                                         hint=f"See thermal_batch.py --help for {flag}.") \
                from None
    return out


def _project(t3d, args, options, network, objs, coll, stage, extra_report=None,
             points=None) -> None:
    """Project the radiometric images (addon.pipeline): temperature.exr, model.glb,
    report.json and the rest into ``stage`` (addon.outputs.StagedOutputs: the paths they
    are reported under are their final ones), and the textured object in the scene (saved
    with model.blend afterwards). ``extra_report`` (markers, rig) goes into report.json;
    with control ``points`` carrying T_obs, the validation report (validation.*) too."""
    SurveyError = t3d.errors.SurveyError
    out = stage.path

    def slog(msg):                           # messages name the files' final places
        log(msg.replace(stage.path, stage.out))

    V, F, uv = t3d.thermal_scene.mesh_arrays(objs, with_uv=True)
    if args.keep_uvs and uv is None:
        raise SurveyError("the mesh has no UV map to keep.", args.mesh,
                          hint="Leave out --keep-uvs to unwrap it.")
    options.texturing.existing_uv = uv if args.keep_uvs else None
    if args.points:
        t3d.pointcloud.read_ply(args.points)
    t3d.pipeline.refuse_existing(stage.out, options, args.overwrite)
    mats = t3d.thermal_scene.triangle_materials(objs) if (
        options.correction or options.rois or args.ortho_material) else None
    step = {"last": -1}

    def progress(item):
        stage, k, n = item
        if stage == "project" and int(10 * k / n) != step["last"]:
            step["last"] = int(10 * k / n)
            log(f"projection {int(100 * k / n)} % (depth maps, then texels; step {k}/{n})")
        return False

    exr = os.path.join(out, "temperature.exr")
    job = t3d.background.drain(t3d.pipeline.job_steps(
        network, V, F, os.path.abspath(args.images), options, mats, exr_path=exr,
        log=slog), progress)
    obj = t3d.thermal_scene.add_thermal_object(job, objs, coll, bpy_scene(), exr, args.palette,
                                               args.reverse_palette)
    d = options.display                      # model.blend shows the bands, alarms and unit
    t3d.display_scene.set_display_unit(bpy_scene(), d.units)
    t3d.display_scene.set_rules(bpy_scene().thermal3d_display, d.rules())
    glb = os.path.join(out, "model.glb")
    t3d.gltf_export.export_thermal_glb(obj, glb)
    slog(f"wrote {glb}")
    delivered = t3d.pipeline.deliver(job, V, F, network, out, options, glb, obj.name, mats,
                                     log=slog)
    files = t3d.pipeline.write_files(job, out, options, log=slog)
    extra = dict(extra_report or {})
    if points is not None:
        extra["validation"] = _validation(t3d, args, network, points, job.texturing, V, F,
                                          out, job.shown if job.correction else None,
                                          job.correction, log=slog)
    extra["outputs"] = {"exr": exr, "glb": glb, "blend": os.path.join(out, "model.blend"),
                        "colourbar": files["colourbar"]}
    for key, entry in delivered.items():
        extra["outputs"][key] = entry.pop("path")
        extra[key] = entry
    report = stage.final(t3d.pipeline.report(job, options, extra))
    if options.deliverables.report:          # report.html, report.pdf (from report.json's data)
        _survey_report(t3d, options, report, obj, coll, network, stage, slog)
    t3d.pipeline.write_report(os.path.join(out, "report.json"), report)
    cov = report["coverage"]
    log(f"coverage {cov['fraction'] * 100:.1f} % of {cov['texels']} texels, "
        f"{cov['temperature_min_C']:.2f} .. {cov['temperature_max_C']:.2f} degC")


def _validation(t3d, args, network, points, result, V, F, out, corrected, correction,
                log=log):
    """validation.json/.csv/.png/.html in ``out`` and report.json's "validation": T_2D from
    the degC images the projection used, T_3D from the texture T (apparent temperature);
    with an emissivity correction, the corrected texture is validated too."""
    t = time.perf_counter()
    params = t3d.validation.ValidationParams(max_mesh_distance=args.max_control_distance,
                                             max_angle=args.max_angle)
    parameters = {
        "T_3D texture": "T: the apparent temperature as projected (temperature.exr channel "
                        "T), no emissivity correction",
        "T_2D images": "the degC images the projection used (units, valid range and masks "
                       "applied): apparent temperatures",
        "fusion": result.report["fusion"]["mode"], "max_angle_deg": args.max_angle,
        "cameras": os.path.abspath(args.cameras),
        "rig": os.path.abspath(args.rig or args.estimate_rig) if (args.rig or
                                                                  args.estimate_rig) else None,
        "images": os.path.abspath(args.images), "control": os.path.abspath(args.control),
        "observations": os.path.abspath(args.observations) if args.observations else None,
        "radiometric_correction": correction,
    }
    entry = t3d.validation_job.run(points, network, result.images, V, F, result.atlas,
                                   result.channels["T"], out, parameters, overwrite=args.overwrite,
                                   params=params, texture_name="T (apparent temperature)",
                                   corrected_texture=corrected,
                                   corrected_name="T_corrected (emissivity-corrected)")
    result.report["timings_s"]["validation"] = time.perf_counter() - t
    st = entry["statistics"]
    line = "; ".join(f"{k}: n {s['n']}, bias {_num(s['bias'])}, RMSE {_num(s['rmse'])} degC"
                     for k, s in st.items())
    log(f"validation: {entry['summary']['ok']} of {entry['summary']['points']} control "
        f"points complete; {line}; wrote {entry['files']['html']}")
    return entry


def _num(v):
    return "n/a" if v is None else f"{v:.3f}"


def _survey_report(t3d, options, report, obj, coll, network, stage, log=log) -> None:
    """report.html and report.pdf into the staging folder, from ``report`` (report.json's
    content, which then records them as "survey_report") and views of ``obj`` rendered with
    Cycles (operators.report_render)."""
    pkg = t3d.pipeline.__name__.rsplit(".addon.", 1)[0]     # imported only when asked for
    render = import_module(f"{pkg}.operators.report_render")
    files_in = import_module(f"{pkg}.addon.delivery.report").files_in
    names = {"report_html": "report.html", "report_pdf": "report.pdf"}
    report["outputs"].update({k: os.path.join(stage.out, n) for k, n in names.items()})
    entry = render.write_survey_report(bpy_scene(), obj, report, files_in(stage.path), network,
                                       stage.path, name=coll.name,
                                       page=options.deliverables.report_page,
                                       rules=options.display.rules())
    report["survey_report"] = stage.final(entry)
    report["timings_s"]["survey report"] = sum(entry["timings_s"].values())
    log(f"wrote {entry['html']} and {entry['pdf']} ({len(entry['views'])} rendered views, "
        f"{entry['pdf_bytes'] / 1e6:.1f} MB PDF, {sum(entry['timings_s'].values()):.1f} s)")


def main(argv=None) -> int:
    args = parser().parse_args(_script_args() if argv is None else argv)
    _ensure_dependencies()
    return run(args)


def _exit(code: int) -> None:
    """sys.exit(code); but the bpy 4.2 module (plain Python, not the Blender executable)
    crashes while exiting after a glTF export (Blender frees the exporter's registered
    classes after Python has finalised: exit status -11 after a successful job), so there
    the process ends at once, its output flushed."""
    import bpy

    if bpy.app.version < (4, 3) and not bpy.app.binary_path:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    _exit(main())
