"""Integration: projection through the installed extension (operator and batch script).

Checks what a user relies on: the EXR holds the analytic temperatures where the GLB's
TEXCOORD_0 points, the Blender material reads the EXR as Non-Color data through Map Range and
a palette ramp, and nothing of the user's is changed or overwritten.
"""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

from addon.formats.exr import read_exr
from helpers.blender_scene import import_survey
from helpers.env import ROOT, python_script_cmd
from helpers.glb import read_glb
from helpers.synthetic_thermal import write_survey

pytestmark = pytest.mark.blender  # operators and the batch script


@pytest.fixture(scope="module")
def small_survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("thermal")
    return write_survey(str(out), n_views=12, width=192, height=160, supersample=2, seed=1,
                        ground=False)


def _glb_texel_check(glb, exr, scene):
    """Triangle centroids through TEXCOORD_0 into the EXR: the temperature found there is
    the analytic field at the centroid (glTF +Y up converted back to the survey's +Z up)."""
    gltf, acc = read_glb(glb)
    prim = gltf["meshes"][0]["primitives"][0]
    assert "TEXCOORD_0" in prim["attributes"]
    P = acc(prim["attributes"]["POSITION"]).astype(np.float64)
    UV = acc(prim["attributes"]["TEXCOORD_0"]).astype(np.float64)
    I = acc(prim["indices"]).astype(np.int64).reshape(-1, 3)
    node = next(n for n in gltf["nodes"] if n.get("mesh") == 0)
    assert "matrix" not in node and not node.get("rotation") and not node.get("translation")
    P = np.stack([P[:, 0], -P[:, 2], P[:, 1]], 1)  # glTF (x, y, z) -> survey (x, -z, y)
    ch, attrs = read_exr(exr)
    T = ch["T"]
    H, W = T.shape
    c = P[I].mean(1)
    uv = UV[I].mean(1)
    col = np.clip((uv[:, 0] * W).astype(int), 0, W - 1)
    row = np.clip((uv[:, 1] * H).astype(int), 0, H - 1)
    got = T[row, col]
    truth = scene.temperature(c)
    ok = np.isfinite(got)
    assert ok.mean() > 0.8
    err = np.abs(got[ok] - truth[ok])
    assert np.median(err) < 0.1, np.median(err)
    return attrs


def test_operator_projects_active_mesh(blank, small_survey, tmp_path):
    bpy = blank
    assert bpy.ops.thermal3d.import_colmap(directory=small_survey["sparse"],
                                           import_points=False) == {"FINISHED"}
    assert bpy.ops.thermal3d.import_mesh(filepath=small_survey["mesh"]) == {"FINISHED"}
    mesh = next(o for o in bpy.data.objects if o.type == "MESH")
    user_mat = bpy.data.materials.new("user's own")
    mesh.data.materials.append(user_mat)
    bpy.context.view_layer.objects.active = mesh
    survey = next(c.name for c in bpy.data.collections if "thermal3d_survey" in c)
    out = tmp_path / "out"
    res = bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                                    output_dir=str(out))
    assert res == {"FINISHED"}
    exr = out / "temperature.exr"
    assert exr.exists() and (out / "report.json").exists()
    # the user's object keeps its material; a new textured object carries ours
    assert list(mesh.data.materials) == [user_mat]
    thermal = bpy.data.objects[mesh.name + " thermal"]
    assert "Thermal" in thermal.data.uv_layers
    sel = np.ones(len(thermal.data.polygons), bool)     # no face starts selected
    thermal.data.polygons.foreach_get("select", sel)
    assert len(sel) > 100 and not sel.any()
    mat = thermal.data.materials[0]
    nodes = mat.node_tree.nodes
    tex = nodes["Temperature"]
    assert tex.image.colorspace_settings.name == "Non-Color"
    assert tex.image.packed_file is not None                  # the .blend holds them
    assert mat["thermal3d_exr"] == str(exr)                   # and names its EXR
    ch, _ = read_exr(str(exr))
    T = ch["T"]
    lo, hi = mat["thermal3d_range"]
    assert nodes["Range"].inputs["From Min"].default_value == pytest.approx(lo)
    assert nodes["Range"].inputs["From Max"].default_value == pytest.approx(hi)
    assert np.nanmin(T) <= lo < hi <= np.nanmax(T)
    # Blender reads the EXR's temperatures unchanged (Y = T; rows bottom-up in Blender)
    px = np.empty(tex.image.size[0] * tex.image.size[1] * tex.image.channels, np.float32)
    tex.image.pixels.foreach_get(px)
    blender_T = px.reshape(T.shape[0], T.shape[1], -1)[::-1, :, 0]
    f = np.isfinite(T)
    assert np.array_equal(blender_T[f].view(np.uint32), T[f].view(np.uint32))
    # asking again without Overwrite refuses and keeps the file
    before = exr.read_bytes()
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                                  output_dir=str(out))
    assert exr.read_bytes() == before
    # the interactive variant (status-bar progress, Esc) runs straight through headless
    bpy.context.view_layer.objects.active = mesh
    assert bpy.ops.thermal3d.project_interactive(
        survey=survey, image_dir=small_survey["colmap_celsius"], output_dir=str(out),
        overwrite=True) == {"FINISHED"}
    again = read_exr(str(exr))[0]["T"]
    assert np.array_equal(again.view(np.uint32), T.view(np.uint32))  # deterministic


def test_settings_outside_their_range_are_refused_before_any_work(blank, small_survey,
                                                                  tmp_path):
    """What a property's own limits cannot catch (a valid range upside down) is refused by
    name before any work: nothing written, not even the output folder."""
    bpy = blank
    bpy.ops.thermal3d.import_colmap(directory=small_survey["sparse"], import_points=False)
    bpy.ops.thermal3d.import_mesh(filepath=small_survey["mesh"])
    mesh = next(o for o in bpy.data.objects if o.type == "MESH")
    bpy.context.view_layer.objects.active = mesh
    survey = next(c.name for c in bpy.data.collections if "thermal3d_survey" in c)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match=r"Valid Range Min °C \(50\) must be below"):
        bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                                  output_dir=str(out), use_valid_range=True, valid_min=50.0,
                                  valid_max=-20.0)
    assert not out.exists()


def test_projection_outputs_are_one_set(blank, small_survey, tmp_path):
    """Project Thermal Images writes its set (temperature.exr, report.json) into a staging
    folder and moves it in whole: a job that fails late leaves the folder as it was, with no
    staging folder beside it; a last run's set (the batch's model.glb included) is refused
    without Overwrite and replaced whole with it; the user's own files stay."""
    import shutil

    bpy = blank
    mesh, survey = import_survey(bpy, small_survey)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "model.glb").write_bytes(b"last run")
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                                  output_dir=str(out))
    # a job that fails after reading images: one TIFF cut short
    bad = tmp_path / "bad"
    shutil.copytree(small_survey["colmap_celsius"], bad)
    last = sorted(p for p in bad.iterdir() if p.suffix.lower() in (".tif", ".tiff"))[-1]
    last.write_bytes(last.read_bytes()[:len(last.read_bytes()) // 2])
    with pytest.raises(RuntimeError, match=last.name):
        bpy.ops.thermal3d.project(survey=survey, image_dir=str(bad), output_dir=str(out),
                                  overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["model.glb", "notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad", "out"]
    assert bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                                     output_dir=str(out), overwrite=True) == {"FINISHED"}
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "report.json",
                                                     "temperature.exr"]
    assert (out / "notes.txt").read_text() == "mine"
    rep = json.loads((out / "report.json").read_text())
    assert rep["outputs"]["exr"] == str(out / "temperature.exr")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad", "out"]


def test_interactive_projection_runs_on_a_worker_thread(blank, ext, small_survey, tmp_path):
    """What the interactive operator does, step by step, from the installed extension: the
    kernels' preparation job (started at enable in an interactive session), a projection
    job that waits for it, and the status texts shown meanwhile."""
    import importlib
    import time

    bpy = blank
    proj = importlib.import_module(ext.__name__ + ".operators.project")
    bg = importlib.import_module(ext.__name__ + ".addon.background")
    kernels = importlib.import_module(ext.__name__ + ".addon.texturing.warmup")
    texturing = importlib.import_module(ext.__name__ + ".addon.texturing.job")
    scene = importlib.import_module(ext.__name__ + ".operators.thermal_scene")
    survey_scene = importlib.import_module(ext.__name__ + ".operators.survey_scene")
    assert proj.status_line(kernels.PREPARING, 0, 1, 12.3) == (
        "Thermal 3D: preparing compiled kernels, first start only (12 s; Esc cancels)")
    assert proj.status_line("project", 3, 12, 1.0) == "Thermal 3D: project 3/12 (Esc cancels)"
    mesh, survey = import_survey(bpy, small_survey)
    prep = proj.kernel_preparation(start=True)     # None once it has ended already
    steps = texturing.run_steps(
        survey_scene.network_from_scene(bpy.data.collections[survey]),
        *scene.mesh_arrays([mesh]), small_survey["colmap_celsius"],
        texturing.TexturingOptions(), exr_path=str(tmp_path / "temperature.exr"))
    job = bg.BackgroundJob(steps, after=prep)
    stages, polls = set(), 0
    while job.state == bg.RUNNING:            # this thread keeps polling, as Blender's timer
        stages.add(job.status[0])
        polls += 1
        time.sleep(0.01)
    assert job.state == bg.DONE, job.result()
    assert proj.kernel_preparation() is None and kernels.ready()
    assert {"read", "project"} <= stages and polls > 0
    assert job.result().report["coverage"]["fraction"] > 0.9
    assert (tmp_path / "temperature.exr").exists()
    assert proj.job_outcome(job) == (bg.DONE, "")
    # what the operator reports for the other endings
    errors = importlib.import_module(ext.__name__ + ".addon.errors")

    def failing(exc):
        raise exc
        yield

    bad = bg.BackgroundJob(failing(errors.SurveyError("no image sees the mesh.")))
    assert bad.wait(30)
    assert proj.job_outcome(bad) == (bg.FAILED, "no image sees the mesh.")
    bug = bg.BackgroundJob(failing(ZeroDivisionError("x")))
    assert bug.wait(30)
    assert proj.job_outcome(bug) == (bg.FAILED, "Projection failed (ZeroDivisionError: x); "
                                                "nothing was written.")

    def endless():
        while True:
            yield "project", 1, 2
            time.sleep(0.01)

    running = bg.BackgroundJob(endless())
    assert proj.job_outcome(running)[1] in ("Thermal 3D: starting 0/1 (Esc cancels)",
                                            "Thermal 3D: project 1/2 (Esc cancels)")
    running.cancel()
    assert running.wait(30)
    assert proj.job_outcome(running) == (bg.CANCELLED,
                                         "Projection cancelled; nothing was written.")


def test_batch_writes_exr_glb_blend_report(small_survey, tmp_path):
    out = tmp_path / "job"
    cmd = python_script_cmd(os.path.join(ROOT, "scripts", "thermal_batch.py"),
                            "--cameras", small_survey["sparse"], "--images",
                            small_survey["colmap_ck"], "--mesh", small_survey["mesh"],
                            "--out", str(out), "--blend", "weighted", "--max-angle", "75")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "projection 100 %" in r.stderr and r.stderr.count("] projection ") >= 3
    for name in ("temperature.exr", "model.glb", "model.blend", "report.json"):
        assert (out / name).exists(), name
    report = json.loads((out / "report.json").read_text())
    assert report["coverage"]["fraction"] > 0.9
    assert all(e["units"] == "centikelvin" for e in report["images"].values())
    assert {"read images", "atlas", "texel rasterisation", "projection and fusion",
            "write exr"} <= set(report["timings_s"])
    attrs = _glb_texel_check(str(out / "model.glb"), str(out / "temperature.exr"),
                             small_survey["scene"])
    assert attrs["thermal3d:units"] == "degC" and "sum(w_k T_k)" in attrs["thermal3d:formula"]
    assert len(json.loads(attrs["thermal3d:images"])) == 12


def test_batch_inspection_outputs(small_survey, tmp_path):
    """--emissivity/--reflected-temperature give a T_corrected channel equal to the engine's
    correction of T; --roi writes rois.csv/json; colourbar.png; palette and range recorded."""
    import cv2

    from addon.radiometry.emissivity import correct

    scene = small_survey["scene"]
    roof = [int(f) for f in np.flatnonzero(scene.side == 4)]
    rois = tmp_path / "rois.json"
    rois.write_text(json.dumps({"regions": [{"name": "roof", "faces": roof}],
                                "above": [15.0], "below": [10.0]}))
    out = tmp_path / "insp"
    cmd = python_script_cmd(os.path.join(ROOT, "scripts", "thermal_batch.py"),
                            "--cameras", small_survey["sparse"], "--images",
                            small_survey["colmap_celsius"], "--mesh", small_survey["mesh"],
                            "--out", str(out), "--emissivity", "0.93",
                            "--reflected-temperature", "5", "--palette", "viridis",
                            "--range", "8", "26", "--roi", str(rois), "--humidity", "80",
                            "--atmosphere-temperature", "5")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    from addon.radiometry.emissivity import atmospheric_transmission

    ch, attrs = read_exr(str(out / "temperature.exr"))
    # covered texels (gutters copy T but carry no distance)
    f = np.isfinite(ch["T"]) & np.isfinite(ch["T_corrected"]) & np.isfinite(ch["distance"])
    tau = atmospheric_transmission(ch["distance"][f].astype(np.float64), 80.0, 5.0)
    assert np.all((tau > 0.9) & (tau < 1.0))
    expect = correct(ch["T"][f].astype(np.float64), 0.93, 5.0, model="band", tau=tau,
                     atmosphere_C=5.0)
    assert np.abs(ch["T_corrected"][f] - expect).max() < 1e-4
    assert np.all(ch["T_corrected"][f] > ch["T"][f])  # eps < 1, T_refl below the surface
    assert json.loads(attrs["thermal3d:correction"])["emissivity"] == 0.93
    report = json.loads((out / "report.json").read_text())
    assert report["display"] == {"palette": "viridis", "reverse": False,
                                 "range_C": [8.0, 26.0], "range_mode": "manual",
                                 "units": "C", "units_label": "°C",
                                 "range_in_units": [8.0, 26.0]}
    assert "isotherms" not in report and "alarms" not in report     # none asked for
    (roof_stats,) = report["rois"]
    assert roof_stats["name"] == "roof"
    assert abs(roof_stats["area_m2"] - 12.0 * 8.0) < 1e-6  # the roof's true area
    lines = (out / "rois.csv").read_text().splitlines()
    assert lines[0].startswith("name,") and lines[1].startswith("roof,")
    legend = cv2.imread(str(out / "colourbar.png"))
    assert legend is not None and legend.shape[0] > legend.shape[1]


def test_regions_of_interest_in_blender(blank, small_survey, tmp_path):
    """Add a region from selected faces of the thermal object: its area is the faces' true 3D
    area, its mean the analytic field's area-weighted mean (within the texture's accuracy);
    the list is kept in the scene and exported as CSV + JSON, never overwriting."""
    bpy = blank
    mesh, survey = import_survey(bpy, small_survey)
    bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                              output_dir=str(tmp_path / "out"))
    thermal = bpy.data.objects[mesh.name + " thermal"]
    scene = small_survey["scene"]
    roof = np.flatnonzero(scene.side == 4)
    sel = np.zeros(len(thermal.data.polygons), bool)
    sel[roof] = True
    thermal.data.polygons.foreach_set("select", sel)
    bpy.context.view_layer.objects.active = thermal
    assert bpy.ops.thermal3d.roi_add(source="SELECTED", name="roof", above=18.0) == {"FINISHED"}
    (reg,) = bpy.context.scene.thermal3d_regions
    assert reg.name == "roof" and abs(reg.area_m2 - 96.0) < 1e-6  # 12 m x 8 m
    # the analytic field's area-weighted mean over the roof, by dense sampling
    V, F = scene.vertices, scene.faces[roof]
    from helpers.synthetic import surface_points

    P = surface_points(V, F, 20000, seed=3)
    truth = float(np.mean(scene.temperature(P)))
    assert abs(reg.mean - truth) < 0.05
    assert reg.min <= reg.median <= reg.max
    # the same roof from a vertex group of the source mesh
    co = np.empty(len(mesh.data.vertices) * 3, np.float32)
    mesh.data.vertices.foreach_get("co", co)
    top = [int(i) for i in np.flatnonzero(np.abs(co.reshape(-1, 3)[:, 2] - 6.0) < 1e-5)]
    vg = mesh.vertex_groups.new(name="roof")
    vg.add(top, 1.0, "REPLACE")
    assert bpy.ops.thermal3d.roi_add(source="VERTEX_GROUP", vertex_group="roof",
                                     name="roof vg") == {"FINISHED"}
    reg2 = bpy.context.scene.thermal3d_regions[1]
    assert abs(reg2.area_m2 - 96.0) < 1e-6 and abs(reg2.mean - reg.mean) < 1e-9
    # a region grown from a seed over a temperature range stays within it
    seed = (0.0, 0.0, 6.0)
    t_seed = float(scene.temperature(np.array([seed]))[0])
    lo, hi = t_seed - 0.5, t_seed + 0.5
    assert bpy.ops.thermal3d.roi_add(source="GROW", seed=seed, low=lo, high=hi,
                                     name="grown") == {"FINISHED"}
    reg3 = bpy.context.scene.thermal3d_regions[2]
    assert lo <= reg3.min and reg3.max <= hi and 0 < reg3.area_m2
    csv_path = tmp_path / "rois.csv"
    assert bpy.ops.thermal3d.roi_export(filepath=str(csv_path)) == {"FINISHED"}
    assert csv_path.read_text().splitlines()[1].startswith("roof,")
    doc = json.loads((tmp_path / "rois.json").read_text())
    assert doc["regions"][0]["share_above"]["18"] is not None
    d = doc["delta_t"][0]
    assert d["a"] == "roof" and d["b"] == "roof vg" and abs(d["mean"]) < 1e-9
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.thermal3d.roi_export(filepath=str(csv_path))


def test_radiometric_correction_is_non_destructive(blank, small_survey, tmp_path):
    """Apply Correction derives object temperatures from the projected ones with the scene's
    Radiometry settings (reference formula in addon.radiometry.emissivity); Revert shows the
    projected
    values again; the EXR is never touched."""
    from addon.radiometry.emissivity import correct

    bpy = blank
    mesh, survey = import_survey(bpy, small_survey)
    out = tmp_path / "out"
    bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                              output_dir=str(out))
    exr_before = (out / "temperature.exr").read_bytes()
    thermal = bpy.data.objects[mesh.name + " thermal"]
    bpy.context.view_layer.objects.active = thermal
    rs = bpy.context.scene.thermal3d_radiometry
    rs.emissivity, rs.reflected_C, rs.model = 0.9, 0.0, "BROADBAND"
    assert bpy.ops.thermal3d.correction_apply() == {"FINISHED"}
    mat = thermal.data.materials[0]
    tex = mat.node_tree.nodes["Temperature"]

    def pixels(img):  # degC, NaN where the image's alpha marks no data
        W, H = img.size
        px = np.empty(W * H * img.channels, np.float32)
        img.pixels.foreach_get(px)
        px = px.reshape(H, W, img.channels)[::-1]
        return np.where(px[..., 3] > 0.5, px[..., 0], np.nan)

    Tc = pixels(tex.image)
    T0 = pixels(bpy.data.images[mat["thermal3d_apparent"]])
    f = np.isfinite(Tc) & np.isfinite(T0)
    assert f.sum() > 1000
    np.testing.assert_allclose(Tc[f], correct(T0[f].astype(np.float64), 0.9, 0.0,
                                              model="broadband"), atol=2e-4)
    assert json.loads(mat["thermal3d_correction"])["emissivity"] == pytest.approx(0.9)
    assert bpy.ops.thermal3d.correction_revert() == {"FINISHED"}
    assert tex.image.name == mat["thermal3d_apparent"]
    assert (out / "temperature.exr").read_bytes() == exr_before
    # view-angle (Fresnel) emissivity lowers eps at grazing texels: larger corrections there
    rs.view_angle = True
    rs.model = "BAND"
    assert bpy.ops.thermal3d.correction_apply() == {"FINISHED"}
    assert np.nanmean(pixels(tex.image)[f] - T0[f]) > 0
    rs.view_angle_model = "GLASS_TABLE"
    assert bpy.ops.thermal3d.correction_apply() == {"FINISHED"}
    assert json.loads(mat["thermal3d_correction"])["view_angle_model"] == "glass_table"
    rs.view_angle_model = "FRESNEL"
    # atmospheric transmission over each texel's distance (EXR channel) is recorded and used
    rs.view_angle, rs.use_atmosphere, rs.humidity, rs.atmosphere_C = False, True, 90.0, 0.0
    assert bpy.ops.thermal3d.correction_apply() == {"FINISHED"}
    rec = json.loads(mat["thermal3d_correction"])
    assert rec["atmosphere"] == {"humidity_percent": 90.0, "atmosphere_C": 0.0}
    with_atm = pixels(tex.image)
    rs.use_atmosphere = False
    bpy.ops.thermal3d.correction_apply()
    assert np.nanmean(with_atm[f] - pixels(tex.image)[f]) > 0  # a colder air path: warmer


def test_measurement_points_and_line_profile(blank, small_survey, tmp_path):
    bpy = blank
    mesh, survey = import_survey(bpy, small_survey)
    bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                              output_dir=str(tmp_path / "out"))
    thermal = bpy.data.objects[mesh.name + " thermal"]
    bpy.context.view_layer.objects.active = thermal
    scene = small_survey["scene"]
    a, b = (-3.0, -4.0, 2.0), (3.5, -4.0, 5.5)  # -y facade, away from windows and bridges
    assert bpy.ops.thermal3d.measure_point(location=a, name="A") == {"FINISHED"}
    assert bpy.ops.thermal3d.measure_point(location=b, name="B") == {"FINISHED"}
    pts = sorted((o for o in bpy.data.objects if "thermal3d_probe" in o), key=lambda o: o.name)
    assert [p.name.split()[0] for p in pts] == ["A", "B"]
    for p, xyz in zip(pts, (a, b)):
        v = p["thermal3d_probe"]
        truth = float(scene.temperature(np.array([xyz]))[0])
        assert abs(v["T"] - truth) < 0.3 and v["n"] >= 1 and v["best_image"].startswith("TIR_")
        assert p.name.endswith("°C")
    for o in bpy.context.view_layer.objects:
        o.select_set(o in pts)
    csv_path = tmp_path / "profile.csv"
    assert bpy.ops.thermal3d.profile(filepath=str(csv_path)) == {"FINISHED"}
    rows = csv_path.read_text().splitlines()
    assert rows[0].startswith("s_m") and len(rows) > 50
    last = float(rows[-1].split(",")[0])
    assert abs(last - np.linalg.norm(np.subtract(b, a))) < 0.05  # a straight facade path
    assert (tmp_path / "profile.png").exists()
    before = csv_path.read_bytes()
    with pytest.raises(RuntimeError, match="already exists. Tick Overwrite"):
        bpy.ops.thermal3d.profile(filepath=str(csv_path))
    assert csv_path.read_bytes() == before
    assert bpy.ops.thermal3d.profile(filepath=str(csv_path), overwrite=True) == {"FINISHED"}


def test_range_modes_legend_and_mask_preview(blank, small_survey, tmp_path):
    bpy = blank
    mesh, survey = import_survey(bpy, small_survey)
    out = tmp_path / "out"
    bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                              output_dir=str(out))
    s = bpy.context.scene.thermal3d_display
    ch, _ = read_exr(str(out / "temperature.exr"))
    T = ch["T"]
    # percentiles of the texture (texels of the atlas, gutters included as in Blender's image)
    assert bpy.ops.thermal3d.set_range(mode="PERCENTILE", low=5, high=95) == {"FINISHED"}
    f = T[np.isfinite(T)]
    assert (s.range_min, s.range_max) == pytest.approx(tuple(np.percentile(f, [5, 95])),
                                                       abs=1e-4)
    mat = next(m for m in bpy.data.materials if "thermal3d_palette" in m)
    assert mat.node_tree.nodes["Range"].inputs["From Min"].default_value == \
        pytest.approx(s.range_min)
    report = json.loads((out / "report.json").read_text())
    lims = [e["valid_range_C"] for e in report["images"].values()]
    assert bpy.ops.thermal3d.set_range(mode="IMAGES") == {"FINISHED"}
    assert s.range_min == pytest.approx(np.mean([a for a, _ in lims]), abs=1e-4)
    s.lock = True
    with pytest.raises(RuntimeError, match="locked"):
        bpy.ops.thermal3d.set_range(mode="PERCENTILE")
    legend = tmp_path / "legend.png"
    assert bpy.ops.thermal3d.export_legend(filepath=str(legend), width=90, height=400) == \
        {"FINISHED"}
    import cv2

    assert cv2.imread(str(legend)).shape[:2] == (400, 90)
    before = legend.read_bytes()
    with pytest.raises(RuntimeError, match="already exists. Tick Overwrite"):
        bpy.ops.thermal3d.export_legend(filepath=str(legend), width=60, height=300)
    assert legend.read_bytes() == before
    assert bpy.ops.thermal3d.export_legend(filepath=str(legend), width=60, height=300,
                                           overwrite=True) == {"FINISHED"}
    assert cv2.imread(str(legend)).shape[:2] == (300, 60)
    thermal = next(o for o in bpy.data.objects if o.name.endswith(" thermal"))
    bpy.context.view_layer.objects.active = thermal
    for low, high, words in ((float("nan"), 20.0, r"Low °C must be \(-273.15, 3000\]"),
                             (25.0, 10.0, r"Low °C \(25\) must be below High °C \(10\)")):
        with pytest.raises(RuntimeError, match=words):
            bpy.ops.thermal3d.roi_add(source="GROW", low=low, high=high,
                                      seed=tuple(thermal.data.vertices[0].co))
    assert len(bpy.context.scene.thermal3d_regions) == 0
    tif = sorted(os.listdir(small_survey["colmap_celsius"]))[0]
    assert bpy.ops.thermal3d.mask_preview(
        filepath=os.path.join(small_survey["colmap_celsius"], tif)) == {"FINISHED"}
    prev = next(i for i in bpy.data.images if i.name.startswith("Mask preview"))
    assert json.loads(prev["thermal3d_mask"])["kept"] > 0


def test_a_saved_blend_travels_with_its_output_folder(blank, small_survey, tmp_path):
    """Project Thermal Images packs the temperatures and, on save, records temperature.exr
    relative to the .blend: copied elsewhere with its output folder, the .blend reads the
    copy; without the folder, what needs the EXR (the correction's view angles) names the
    missing file, and the rest works from the packed temperatures."""
    import importlib
    import shutil

    bpy = blank
    ts = importlib.import_module("bl_ext.user_default.thermal3d.operators.thermal_scene")
    mesh, survey = import_survey(bpy, small_survey)
    a = tmp_path / "a"
    bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                              output_dir=str(a / "out"))
    (a / "blends").mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(a / "blends" / "scene.blend"))
    mat = next(m for m in bpy.data.materials if "thermal3d_exr" in m)
    assert mat["thermal3d_exr"] == "//../out/temperature.exr"
    shutil.copytree(a, tmp_path / "b")
    shutil.rmtree(a)
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "b" / "blends" / "scene.blend"))
    mat = next(m for m in bpy.data.materials if "thermal3d_exr" in m)
    assert ts.exr_path(mat) == str(tmp_path / "b" / "out" / "temperature.exr")
    thermal = next(o for o in bpy.data.objects if o.name.endswith(" thermal"))
    bpy.context.view_layer.objects.active = thermal
    bpy.context.scene.thermal3d_radiometry.view_angle = True   # reads the EXR's angles
    assert bpy.ops.thermal3d.correction_apply() == {"FINISHED"}
    assert bpy.ops.thermal3d.correction_revert() == {"FINISHED"}
    shutil.rmtree(tmp_path / "b" / "out")
    with pytest.raises(RuntimeError, match="temperature.exr is not found"):
        bpy.ops.thermal3d.correction_apply()
    T = ts.texture_of(thermal)                     # packed: still there
    assert np.isfinite(T).mean() > 0.3
    assert bpy.ops.thermal3d.set_range(mode="PERCENTILE") == {"FINISHED"}
    s = bpy.context.scene.thermal3d_display
    assert s.range_min == pytest.approx(np.nanpercentile(T, 2), abs=0.01)


def test_dji_sdk_folder_from_the_preferences(blank, ext, tmp_path):
    """Edit > Preferences > Thermal 3D holds the DJI Thermal SDK folder the projection passes
    on (DJI R-JPEGs); unset, none is passed and a DJI R-JPEG is refused naming the setting."""
    import importlib

    from addon.errors import SurveyError
    from addon.radiometry.rasters import read_radiometric
    from helpers.env import SHARED

    bpy = blank
    props = importlib.import_module(ext.__name__ + ".operators.properties")
    prefs = bpy.context.preferences.addons[ext.__name__].preferences
    assert props.dji_sdk_folder(bpy.context) is None
    prefs.dji_sdk = str(tmp_path)
    assert props.dji_sdk_folder(bpy.context) == str(tmp_path)
    prefs.dji_sdk = ""
    with pytest.raises(SurveyError) as e:
        read_radiometric(os.path.join(SHARED, "data", "rjpeg-samples", "DJI_H20T.jpg"))
    assert "--dji-sdk" in str(e.value) and "preferences" in str(e.value).lower()
