"""The batch's isotherm bands, alarms and display units (--isotherm, --alarm,
--display-units) on the synthetic survey whose temperature field is known: each flag checked
before any work, recorded in report.json with areas that match the field's, the legend in
the unit, model.blend showing them."""

from __future__ import annotations

import json
import os
import subprocess

import cv2
import numpy as np
import pytest

from addon.display.colorbar import legend_image
from addon.inspection import alarms as A
from helpers.env import ROOT, python_script_cmd
from helpers.synthetic import surface_points
from helpers.synthetic_thermal import write_survey

pytestmark = pytest.mark.blender  # the batch script runs with bpy

BATCH = os.path.join(ROOT, "scripts", "thermal_batch.py")
FLAGS = ("--isotherm", "15:18:cyan", "--isotherm", "22::#ff8000", "--isotherm=:10:blue",
         "--alarm", "dewpoint:20:60:3", "--alarm", "frsi:20:-5", "--display-units", "k",
         "--range", "5", "30")


def _batch(survey, out, *extra):
    cmd = python_script_cmd(BATCH, "--cameras", survey["sparse"], "--images",
                            survey["colmap_celsius"], "--mesh", survey["mesh"], "--out",
                            str(out), "--max-views", "3", *extra)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    return write_survey(str(tmp_path_factory.mktemp("alarm_survey")), n_views=8, width=160,
                        height=128, supersample=1, seed=3, ground=False)


@pytest.fixture(scope="module")
def job(survey, tmp_path_factory):
    out = tmp_path_factory.mktemp("alarm_job") / "out"
    r = _batch(survey, out, *FLAGS)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads((out / "report.json").read_text(encoding="utf-8"))


def test_report_records_bands_alarms_and_units(job, survey):
    out, rep = job
    d = rep["display"]
    assert (d["units"], d["units_label"]) == ("K", "K")
    assert d["range_C"] == [5.0, 30.0]                          # temperatures stay °C
    assert d["range_in_units"] == pytest.approx([278.15, 303.15])
    bands = rep["isotherms"]["bands"]
    assert [(b["kind"], b["low_C"], b["high_C"], b["colour"]) for b in bands] == [
        ("between", 15.0, 18.0, "#00ffff"), ("above", 22.0, None, "#ff8000"),
        ("below", None, 10.0, "#0000ff")]
    assert rep["isotherms"]["rest"] == "palette"
    dew, fr = rep["alarms"]
    assert dew["kind"] == "dewpoint" and dew["parameters"] == {
        "air_C": 20.0, "humidity_percent": 60.0, "margin_K": 3.0}
    assert dew["dew_point_C"] == pytest.approx(A.dew_point(20, 60), abs=1e-9)
    assert dew["limit_C"] == pytest.approx(A.dew_point(20, 60) + 3.0, abs=1e-9)
    assert dew["constants"]["A"] == 17.62
    assert fr["kind"] == "frsi" and fr["limit_C"] == pytest.approx(12.5)
    assert fr["parameters"] == {"inside_C": 20.0, "outside_C": -5.0, "threshold": 0.7}
    # areas: the field's own shares (the surface sampled uniformly, where the texture sees it)
    scene = survey["scene"]
    P = surface_points(scene.vertices, scene.faces, 40000, seed=5)
    T = scene.temperature(P)
    seen = bands[0]["share_of_m2"]
    assert seen == pytest.approx(rep["coverage"]["fraction"] * scene_area(scene), rel=0.05)
    truth = {0: (T >= 15) & (T <= 18), 1: T >= 22, 2: T <= 10}
    for k, b in enumerate(bands):
        assert b["area_m2"] == pytest.approx(b["share"] * seen, rel=1e-9)
        assert b["share"] == pytest.approx(truth[k].mean(), abs=0.05), b["name"]
    assert dew["share"] == pytest.approx((T <= dew["limit_C"]).mean(), abs=0.05)
    assert fr["share"] == pytest.approx((T < 12.5).mean(), abs=0.05)
    assert min(b["share"] for b in bands) > 0.01 and dew["share"] > 0.01


def scene_area(scene) -> float:
    tri = scene.vertices[scene.faces]
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                      axis=1).sum())


def test_legend_in_kelvin_with_the_bands(job):
    out, rep = job
    got = cv2.cvtColor(cv2.imread(str(out / "colourbar.png"), cv2.IMREAD_UNCHANGED),
                       cv2.COLOR_BGRA2RGBA)
    rules = A.ColourRules.from_record({"units": "K", "isotherms": rep["isotherms"],
                                       "alarms": rep["alarms"]})
    assert np.array_equal(got, legend_image(5.0, 30.0, "iron", **rules.legend_kwargs()))
    assert not np.array_equal(got, legend_image(5.0, 30.0, "iron"))


def test_model_blend_shows_them(job, blank):
    """model.blend has the bands, alarms and unit, and its Compute Alarm Areas gives the
    report's areas (the same texels)."""
    bpy = blank
    out, rep = job
    bpy.ops.wm.open_mainfile(filepath=str(out / "model.blend"))
    sc = bpy.context.scene
    s = sc.thermal3d_display
    mat = next(m for m in bpy.data.materials if "thermal3d_palette" in m)
    assert sc.unit_settings.temperature_unit == "KELVIN"
    assert s.use_isotherms and [(b.kind, b.low) for b in s.isotherms][:2] == [
        ("BETWEEN", 15.0), ("ABOVE", 22.0)]
    assert [(a.kind, a.margin_preset) for a in s.alarms] == [("DEWPOINT", "MOULD"),
                                                            ("FRSI", "CONDENSATION")]
    n = mat.node_tree.nodes
    assert n["Band 3 high"].inputs[1].default_value == 10.0
    assert n["Alarm 2 high"].inputs[1].default_value == pytest.approx(12.5, abs=1e-4)
    rules = A.ColourRules.from_json(mat["thermal3d_rules"])
    assert len(rules.bands) == 3 and len(rules.alarms) == 2 and rules.units == "K"
    assert bpy.ops.thermal3d.alarm_areas() == {"FINISHED"}
    for item, e in zip(list(s.isotherms) + list(s.alarms),
                       rep["isotherms"]["bands"] + rep["alarms"]):
        assert item.area_m2 == pytest.approx(e["area_m2"], rel=1e-4), e["name"]
        assert item.share == pytest.approx(e["share"], rel=1e-4), e["name"]
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


@pytest.mark.parametrize("flags, words", [
    (("--isotherm", "20:15:red"), "--isotherm 20:15:red"),
    (("--isotherm", "15:20:reddish"), "--isotherm 15:20:reddish"),
    (("--isotherm", "15:20"), "--isotherm 15:20"),
    (("--isotherm", "::red"), "--isotherm ::red"),
    (("--alarm", "frsi:20:20"), "--alarm frsi:20:20"),
    (("--alarm", "frsi:20:-5:1.5"), "--alarm frsi:20:-5:1.5"),
    (("--alarm", "dewpoint:20:120"), "--alarm dewpoint:20:120"),
    (("--alarm", "dewpoint:80:50"), "--alarm dewpoint:80:50"),
    (("--alarm", "mould:20:50"), "--alarm mould:20:50"),
    (("--display-units", "R"), "--display-units"),
    (tuple(x for k in range(9) for x in ("--isotherm", f"{k}:{k + 1}:red")), "--isotherm"),
])
def test_bad_flags_are_refused_before_any_work(survey, tmp_path, flags, words):
    out = tmp_path / "refused"
    r = _batch(survey, out, *flags)
    assert r.returncode == 2, r.stderr[-2000:]
    assert words in r.stderr and "Traceback" not in r.stderr
    assert "read " not in r.stderr and "projection" not in r.stderr
    assert not out.exists()
