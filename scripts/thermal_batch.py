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


def load_extension(init: bool = True):
    """The Thermal 3D package this script belongs to (its folder is the extension root);
    with ``init`` its __init__ run (it imports bpy), else only its package for the engine's
    modules (a later call with ``init`` runs it)."""
    for name, mod in list(sys.modules.items()):
        f = getattr(mod, "__file__", None)
        if name.endswith("thermal3d") and f and os.path.dirname(os.path.abspath(f)) == ROOT:
            if init and not hasattr(mod, "register"):
                mod.__spec__.loader.exec_module(mod)
            return mod
    spec = importlib.util.spec_from_file_location(
        "thermal3d", os.path.join(ROOT, "__init__.py"), submodule_search_locations=[ROOT])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["thermal3d"] = mod
    if init:
        spec.loader.exec_module(mod)
    return mod


def batch_flags():
    """addon.batch_flags of this script's package: the parser, the flags' checks and the job's
    options (no bpy)."""
    return import_module(f"{load_extension(init=False).__name__}.addon.batch_flags")


#: The extension's modules the batch uses, by the name it uses for them.
ENGINE = ("addon.batch_flags", "addon.errors", "addon.outputs", "addon.pipeline",
          "addon.background", "addon.cameras.bundler", "addon.cameras.colmap",
          "addon.cameras.control", "addon.cameras.metashape", "addon.cameras.rig",
          "addon.cameras.tandem", "addon.delivery.pointcloud", "addon.inspection.tasks",
          "addon.inspection.validation", "addon.inspection.validation_job",
          "operators.gltf_export", "operators.survey_scene", "operators.thermal_scene",
          "operators.display_scene")


def engine(ext) -> SimpleNamespace:
    """The modules of ENGINE from the package ``ext`` (a checkout loaded as ``thermal3d``, or
    the installed extension, ``bl_ext.<repository>.thermal3d``: its name is known only at run
    time)."""
    mods = {name.rsplit(".", 1)[1]: import_module(f"{ext.__name__}.{name}") for name in ENGINE}
    return SimpleNamespace(**mods)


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
        # every option checked, and the files they name read, before any work
        options, points, validating = t3d.batch_flags.checked(args, log)
        if validating and project:
            outputs += [os.path.join(out, n) for n in t3d.validation_job.FILES]
        if args.estimate_rig:
            outputs.append(os.path.abspath(args.estimate_rig))
        for path in outputs:
            if os.path.exists(path) and not args.overwrite:
                raise SurveyError("the output already exists.", path,
                                  hint="Choose another --out folder or pass --overwrite.")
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
    _ensure_dependencies()
    args = batch_flags().parser().parse_args(_script_args() if argv is None else argv)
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
