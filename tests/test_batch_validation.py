"""The radiometric validation report in the product: the batch script (--control with a
T_obs column, --observations as the DUNR data splits them) and the 'Validation Report'
operator, on the synthetic survey whose temperature field is known (helpers.synthetic_thermal).

Control points lie on smooth parts of the building (test_validation.smooth_points: >= 0.3 m
from every hard-edged feature), T_obs = the analytic field (+ known offsets), so T_2D and
T_3D must agree with T_obs to the accuracy of the images and texture, and the offsets must
come back as the residuals.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess

import numpy as np
import pytest

from addon.radiometry.emissivity import correct
from helpers.env import ROOT, dunr, python_script_cmd
from helpers.meshes import facade_plane
from helpers.synthetic_thermal import smooth_points, write_survey

BATCH = os.path.join(ROOT, "scripts", "thermal_batch.py")
FILES = ("validation.json", "validation.csv", "validation.png", "validation.html")


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("valsurvey")
    return write_survey(str(out), n_views=12, width=192, height=160, supersample=2, seed=1,
                        ground=False)


@pytest.fixture(scope="module")
def points(survey):
    """{id: (xyz, analytic T)}: 15 points on the walls and roof, away from features and
    edges."""

    scene = survey["scene"]
    return {f"P{n + 1}": (p, float(scene.temperature(p[None])[0]))      # ids as in DUNR
            for n, (p, _) in enumerate(smooth_points(n_per_side=3, seed=4).values())}


def batch(*args):
    return subprocess.run(python_script_cmd(BATCH, *map(str, args)), capture_output=True,
                          text=True, timeout=900)


def _write_control(path, rows, header="id,x,y,z,T_obs"):
    with open(path, "w", encoding="utf-8") as f:
        f.write(header + "\n")
        for r in rows:
            f.write(",".join(str(x) for x in r) + "\n")
    return path


@pytest.mark.blender  # the batch script runs with bpy
def test_batch_validation_report_from_a_control_csv_with_t_obs(survey, points, tmp_path):
    """T_obs = the analytic field at 15 points; one point 1 m off the facade (off mesh) and
    one without T_obs: validation.* written, report.json validation has the statistics
    (measured: RMSE 0.0023 / 0.0020 degC for T_2D / T_3D vs T_obs), never overwritten."""
    rows = [(k, *np.round(p, 4), round(t, 4)) for k, (p, t) in points.items()]
    rows.append(("far", 0.0, -5.0, 2.0, 17.0))              # 1 m in front of the -y facade
    p0 = next(iter(points.values()))[0]
    rows.append(("no_T", *np.round(p0 + [0.1, 0, 0], 4), ""))
    control = _write_control(tmp_path / "control.csv", rows)
    out = tmp_path / "out"
    r = batch("--cameras", survey["sparse"], "--images", survey["colmap_ck"], "--mesh",
              survey["mesh"], "--out", out, "--control", control)
    assert r.returncode == 0, r.stderr[-3000:]
    for name in FILES:
        assert (out / name).exists(), name
    rep = json.loads((out / "report.json").read_text())["validation"]
    assert rep["summary"] == {"points": 17, "ok": 15, "incomplete": 1, "not seen": 0,
                              "off mesh": 1}
    st = rep["statistics"]
    for key in ("T_2D vs T_obs", "T_3D vs T_obs"):
        assert st[key]["n"] == 15
        assert st[key]["rmse"] < 0.02 and abs(st[key]["bias"]) < 0.01, (key, st[key])
        assert st[key]["r2"] > 0.999, (key, st[key])
    assert st["T_3D vs T_2D"]["n"] == 16 and st["T_3D vs T_2D"]["rmse"] < 0.02
    by_id = {p["id"]: p for p in rep["points"]}
    for k, (_, t) in points.items():
        assert abs(by_id[k]["T_2D"] - t) < 0.05 and abs(by_id[k]["T_3D"] - t) < 0.05, k
        assert by_id[k]["n_views"] >= 1 and by_id[k]["status"] == "ok"
    assert by_id["far"]["status"] == "off mesh" and by_id["far"]["T_3D"] is None
    assert by_id["no_T"]["reason"] == "no T_obs"
    assert rep["texture"] == "T (apparent temperature)" and "corrected" not in rep
    assert rep["files"]["html"] == str(out / "validation.html")
    assert rep["validation_parameters"]["max_angle"] == 75.0   # the projection's cut-off
    doc = json.loads((out / "validation.json").read_text())
    assert doc["statistics"]["T_2D vs T_obs"]["rmse"] == pytest.approx(
        st["T_2D vs T_obs"]["rmse"])
    assert "apparent temperature" in doc["parameters"]["T_3D texture"]
    assert doc["parameters"]["control"] == str(control)
    with open(out / "validation.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 17
    assert "T_3D vs T_obs" in (out / "validation.html").read_text(encoding="utf-8")
    assert "validation: 15 of 17 control points complete" in r.stderr
    # the validation files are part of the overwrite check made before any work
    for n in os.listdir(out):
        if n != "validation.html":
            os.remove(out / n)
    before = (out / "validation.html").read_bytes()
    r = batch("--cameras", survey["sparse"], "--images", survey["colmap_ck"], "--mesh",
              survey["mesh"], "--out", out, "--control", control)
    assert r.returncode == 2 and f"{out / 'validation.html'}: the output already exists" \
        in r.stderr
    assert (out / "validation.html").read_bytes() == before
    assert sorted(os.listdir(out)) == ["validation.html"]


@pytest.mark.blender  # the batch script runs with bpy
def test_batch_validation_dunr_style_split_and_emissivity(survey, points, tmp_path):
    """Coordinates (DUNR-GeomControl headers, no T_obs) and temperatures in a second file
    keyed 'P_rubber' (DUNR-RadiomControl style) for 8 of the 15 points, T_obs 0.3 degC above
    the field; with an emissivity correction: validation.* holds the apparent texture (bias
    -0.3), report.json validation.corrected the corrected one, whose T_3D is the correction
    of the apparent T_3D."""
    ids = list(points)
    rows = [(k, *np.round(p, 4), 0.003) for k, (p, _) in points.items()]
    control = _write_control(tmp_path / "GeomControl.csv", rows,
                             "Point ID,Easting (X)(m),Northing (Y)(m),Height (Z)(m),"
                             "Accuracy (m)")
    obs = tmp_path / "RadiomControl.csv"
    with_t = ids[::2]
    obs.write_text("Point ID,T_obs (degC),T_2D (degC)\n" + "".join(
        f"{k}_rubber,{points[k][1] + 0.3:.4f},1.0\n" for k in with_t))
    out = tmp_path / "out"
    r = batch("--cameras", survey["sparse"], "--images", survey["colmap_ck"], "--mesh",
              survey["mesh"], "--out", out, "--control", control, "--observations", obs,
              "--emissivity", "0.95", "--reflected-temperature", "5")
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())["validation"]
    st = rep["statistics"]
    assert st["T_2D vs T_obs"]["n"] == len(with_t) == 8
    assert st["T_2D vs T_obs"]["bias"] == pytest.approx(-0.3, abs=0.01)
    assert st["T_3D vs T_obs"]["bias"] == pytest.approx(-0.3, abs=0.01)
    assert st["T_2D vs T_obs"]["sd"] < 0.01
    assert st["T_3D vs T_2D"]["n"] == 15 and abs(st["T_3D vs T_2D"]["bias"]) < 0.01
    assert rep["summary"]["ok"] == 8 and rep["summary"]["incomplete"] == 7
    doc = json.loads((out / "validation.json").read_text())
    pts = {p["id"]: p for p in doc["points"]}
    assert pts[with_t[0]]["obs_id"] == f"{with_t[0]}_rubber"
    assert pts[with_t[0]]["observed"] == {"T_2D": 1.0}          # the file's other column
    # the corrected texture, validated beside the apparent one and named in the report
    c = rep["corrected"]
    assert c["texture"].startswith("T_corrected")
    cpts = {p["id"]: p for p in c["points"]}
    for k in ids:
        t3 = {p["id"]: p for p in rep["points"]}[k]["T_3D"]
        want = float(correct(np.array([t3]), 0.95, 5.0, model="band")[0])
        assert cpts[k]["T_3D"] == pytest.approx(want, abs=0.01), k
        assert cpts[k]["T_3D"] > t3 + 0.3                       # eps < 1, T_refl below T
    expect = np.mean([cpts[k]["T_3D"] - (points[k][1] + 0.3) for k in with_t])
    assert c["statistics"]["T_3D vs T_obs"]["n"] == 8
    assert c["statistics"]["T_3D vs T_obs"]["bias"] == pytest.approx(expect, abs=1e-4)  # .4f
    assert c["statistics"]["T_3D vs T_obs"]["bias"] > st["T_3D vs T_obs"]["bias"] + 0.3
    par = doc["parameters"]
    assert "no emissivity correction" in par["T_3D texture"]
    assert par["radiometric_correction"]["emissivity"] == 0.95
    line = par["corrected texture (T_corrected (emissivity-corrected)): T_3D vs T_obs"]
    assert line.startswith("n = 8, bias = ")
    assert "T_corrected" in (out / "validation.html").read_text(encoding="utf-8")


@pytest.mark.blender  # the batch script runs with bpy
def test_batch_validation_input_errors(survey, points, tmp_path):
    k, (p, t) = next(iter(points.items()))
    control = _write_control(tmp_path / "c.csv", [(k, *p, t)], "id,x,y,z")
    obs = tmp_path / "obs.csv"
    obs.write_text(f"Point ID,T_obs (degC)\n{k},10\nQ9_rubber,3\n")
    latin1 = tmp_path / "latin1.csv"
    latin1.write_bytes(f"Point ID,T_obs (degC)\n{k}_caf\xe9,10\n".encode("latin-1"))
    dup = _write_control(tmp_path / "dup.csv", [("P1", *p, t), ("P1", *p, t)], "id,x,y,z")
    out = tmp_path / "out"
    base = ["--cameras", survey["sparse"], "--mesh", survey["mesh"], "--out", out]
    cases = [
        (["--images", survey["colmap_ck"], "--observations", obs],
         f"{obs}: temperature observations need the control points' coordinates"),
        (["--control", control, "--observations", obs, "--images", survey["colmap_ck"]],
         f"{obs}:3: the observation 'Q9_rubber' matches no control point id"),
        (["--control", control, "--observations", tmp_path / "missing.csv", "--images",
          survey["colmap_ck"]], "missing.csv: the temperature observation file does not exist"),
        (["--control", control, "--observations", latin1, "--images", survey["colmap_ck"]],
         f"{latin1}:2: the temperature observation file is not UTF-8 text"),
        (["--control", dup, "--images", survey["colmap_ck"]],
         f"{dup}:3: the point id 'P1' appears twice (lines 2 and 3)"),
    ]
    for extra, words in cases:
        r = batch(*base, *extra)
        assert r.returncode == 2 and words in r.stderr, (extra, r.stderr[-1500:])
    obs.write_text(f"Point ID,T_obs (degC)\n{k},10\n")
    r = batch(*base, "--control", control, "--observations", obs)
    assert r.returncode == 2 and "the validation report needs a projection" in r.stderr
    assert not out.exists()


@pytest.mark.blender  # the batch script runs with bpy
def test_batch_validation_on_the_real_dunr_survey(tmp_path):
    """Thermitage DUNR as published: Metashape XML, the coordinates file and the T_obs file
    (P4_rubber, P5_rubber) on a facade plane fitted to P1-P6, textured from the 45 TIFFs
    as they come (no scale: the WIRIS rule). The markers' image temperatures agree with the
    ones the survey's authors read (T_2D 2.0 / 1.9 °C) within the rule's ±1 K and the
    sequence's drift."""

    from addon.cameras.control import read_control
    from addon.cameras.metashape import read_metashape
    from helpers import synthetic

    xml = dunr("DUNR-ImgCoords-TIR.xml")
    geom = dunr("DUNR-GeomControl.csv")
    cp = read_control(geom)
    P = np.array([v["xyz"] for k, v in cp.items() if k.startswith("P")])
    V, F, n, _ = facade_plane(P)
    net = read_metashape(xml)
    if (np.mean([v.center for v in net.views], axis=0) - P.mean(0)) @ n < 0:
        F = F[:, ::-1]
    mesh = synthetic.write_ply(str(tmp_path / "facade.ply"), V, F)
    out = tmp_path / "out"
    r = batch("--cameras", xml, "--control", geom, "--observations",
              dunr("DUNR-RadiomControl.csv"), "--images",
              dunr("tir"), "--texel-size", "0.05", "--max-control-distance", "0.25", "--mesh", mesh,
              "--out", out)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())
    val = rep["validation"]
    pts = {p["id"]: p for p in val["points"]}
    for k, published in (("P4", 2.0), ("P5", 1.9)):
        assert pts[k]["status"] == "ok" and pts[k]["n_views"] >= 5, pts[k]
        # the rule's level (±1 K) and the camera's drift over the sequence (4.6 K at P4 in
        # 4.5 minutes; see --harmonise) both separate one image's reading from the authors'
        assert abs(pts[k]["T_2D"] - published) < 2.5 and abs(pts[k]["dT_3D_2D"]) < 1.0, pts[k]
    assert all(e["units"] == "workswell-wiris" for e in rep["images"].values())
    assert val["statistics"]["T_2D vs T_obs"]["n"] == 2
    assert rep["markers"]["count"] == 60          # the XML's marker residuals stay
    assert (out / "validation.html").exists()


# ------------------------------------------------------------------------------ operator

def test_operator_validation_report_on_the_thermal_object(blank, survey, points, tmp_path):
    """Project through the operators, then Validation Report on the thermal object: the
    files, bias/RMSE/R² on the object and in the Inspect panel; after Apply Correction the
    report says it validated the corrected texture; an existing report is kept."""
    from helpers.recording_layout import FakePanel

    bpy = blank
    rows = [(k, *np.round(p, 4), round(t + 0.2, 4)) for k, (p, t) in points.items()]
    control = str(_write_control(tmp_path / "control.csv", rows))
    bpy.ops.thermal3d.import_colmap(directory=survey["sparse"], import_points=False)
    bpy.ops.thermal3d.import_mesh(filepath=survey["mesh"])
    mesh = next(o for o in bpy.data.objects if o.type == "MESH")
    bpy.context.view_layer.objects.active = mesh
    coll = next(c.name for c in bpy.data.collections if "thermal3d_survey" in c)
    assert bpy.ops.thermal3d.project(survey=coll, image_dir=survey["colmap_ck"],
                                     output_dir=str(tmp_path / "proj")) == {"FINISHED"}
    thermal = bpy.data.objects[mesh.name + " thermal"]
    bpy.context.view_layer.objects.active = thermal
    out = tmp_path / "val"
    assert bpy.ops.thermal3d.validation_report(control_path=control,
                                               output_dir=str(out)) == {"FINISHED"}
    for name in FILES:
        assert (out / name).exists(), name
    v = json.loads(thermal["thermal3d_validation"])
    assert v["texture"] == "apparent" and v["summary"]["ok"] == 15
    doc = json.loads((out / "validation.json").read_text())
    assert doc["validation_parameters"]["max_angle"] == 75.0     # the projection's cut-off
    assert doc["parameters"]["radiometric_correction"] is None
    for key in ("T_2D vs T_obs", "T_3D vs T_obs"):
        s = v["stats"][key]
        assert s["n"] == 15 and s["bias"] == pytest.approx(-0.2, abs=0.01), (key, s)
        assert s["rmse"] == pytest.approx(0.2, abs=0.01) and s["r2"] > 0.999, (key, s)
    assert v["stats"]["T_3D vs T_2D"]["rmse"] < 0.02
    panel = FakePanel()
    bpy.types.THERMAL3D_PT_inspect.draw(panel, bpy.context)
    assert "thermal3d.validation_report" in panel.layout.operators()
    labels = panel.layout.labels()
    assert "Validation (apparent texture): 15 of 15 points complete" in labels
    line = next(t for t in labels if t.startswith("T_2D vs T_obs: bias -0.2"))
    assert "RMSE 0.20 °C, R² 1.000 (n 15)" in line, line
    with pytest.raises(RuntimeError, match="already exists. Tick Overwrite"):
        bpy.ops.thermal3d.validation_report(control_path=control, output_dir=str(out))
    rs = bpy.context.scene.thermal3d_radiometry
    rs.emissivity, rs.reflected_C = 0.9, 0.0
    assert bpy.ops.thermal3d.correction_apply() == {"FINISHED"}
    assert bpy.ops.thermal3d.validation_report(control_path=control, output_dir=str(out),
                                               overwrite=True) == {"FINISHED"}
    v2 = json.loads(thermal["thermal3d_validation"])
    assert v2["texture"] == "corrected"
    assert v2["stats"]["T_3D vs T_obs"]["bias"] > 0.3          # corrected upwards
    assert v2["stats"]["T_2D vs T_obs"]["bias"] == pytest.approx(-0.2, abs=0.01)
    doc = json.loads((out / "validation.json").read_text())
    assert "corrected temperature" in doc["parameters"]["T_3D texture"]
    assert doc["parameters"]["radiometric_correction"]["emissivity"] == pytest.approx(0.9)
