"""One pipeline, two front ends: the demo survey projected by the batch and by the operators
gives the same EXR channels, bit for bit, and the same report sections; an emissivity
correction through the batch's flags and through Blender's Radiometry settings gives the
same record and the same corrected temperatures."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

from addon.formats.exr import read_exr
from helpers.env import ROOT, python_script_cmd

pytestmark = pytest.mark.blender  # operators and the batch script

DEMO = os.path.join(ROOT, "demo")
SECTIONS = ("coverage", "atlas", "fusion", "display", "display_range_C",
            "radiometric_correction", "units", "survey_date")


def _batch(out, *flags):
    r = subprocess.run(python_script_cmd(
        os.path.join(ROOT, "scripts", "thermal_batch.py"), "--cameras",
        os.path.join(DEMO, "sparse", "0"), "--images", os.path.join(DEMO, "tir"), "--mesh",
        os.path.join(DEMO, "mesh.ply"), "--out", str(out), *flags), capture_output=True,
        text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return read_exr(str(out / "temperature.exr"))[0], \
        json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    return _batch(tmp_path_factory.mktemp("batch") / "demo")


def _operators(bpy, out):
    bpy.ops.thermal3d.import_colmap(directory=os.path.join(DEMO, "sparse", "0"),
                                    import_points=False)
    bpy.ops.thermal3d.import_mesh(filepath=os.path.join(DEMO, "mesh.ply"))
    mesh = next(o for o in bpy.data.objects if o.type == "MESH")
    bpy.context.view_layer.objects.active = mesh
    survey = next(c.name for c in bpy.data.collections if "thermal3d_survey" in c)
    assert bpy.ops.thermal3d.project(survey=survey, image_dir=os.path.join(DEMO, "tir"),
                                     output_dir=str(out)) == {"FINISHED"}
    return bpy.data.objects[mesh.name + " thermal"]


def test_batch_and_operators_give_the_same_texture_and_report(blank, batch, tmp_path):
    bpy = blank
    _operators(bpy, tmp_path / "ops")
    ch, rep = read_exr(str(tmp_path / "ops" / "temperature.exr"))[0], \
        json.loads((tmp_path / "ops" / "report.json").read_text())
    bch, brep = batch
    assert set(ch) == set(bch)
    for name in ch:
        assert np.array_equal(ch[name].view(np.uint32), bch[name].view(np.uint32)), name
    for key in SECTIONS:
        assert rep[key] == brep[key], key
    assert rep["images"].keys() == brep["images"].keys()
    for k, e in rep["images"].items():
        assert e == brep["images"][k], k
    assert rep["outputs"]["exr"] == str(tmp_path / "ops" / "temperature.exr")


def test_the_same_correction_from_both_front_ends(blank, tmp_path):
    bpy = blank
    bch, brep = _batch(tmp_path / "batch", "--emissivity", "0.9", "--reflected-temperature",
                       "5", "--view-angle-correction", "--view-angle-model", "glass-table",
                       "--humidity", "80", "--atmosphere-temperature", "2")
    obj = _operators(bpy, tmp_path / "ops")
    rs = bpy.context.scene.thermal3d_radiometry
    rs.emissivity, rs.reflected_C = 0.9, 5.0
    rs.view_angle, rs.view_angle_model = True, "GLASS_TABLE"
    rs.use_atmosphere, rs.humidity, rs.atmosphere_C = True, 80.0, 2.0
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.thermal3d.correction_apply() == {"FINISHED"}
    mat = next(m for m in obj.data.materials if m and "thermal3d_palette" in m)
    record = json.loads(mat["thermal3d_correction"])
    want = dict(brep["radiometric_correction"])
    assert want["materials"] is None and record["materials"] == {}   # (no material table)
    want["materials"] = record["materials"] = None
    assert record == want
    assert want["view_angle_model"] == "glass_table" and want["atmosphere"] == {
        "humidity_percent": 80.0, "atmosphere_C": 2.0}
    # the corrected texture Blender shows equals the batch's T_corrected channel
    img = bpy.data.images[mat["thermal3d_corrected"]]
    px = np.empty(img.size[0] * img.size[1] * img.channels, np.float32)
    img.pixels.foreach_get(px)
    shown = px.reshape(img.size[1], img.size[0], -1)[::-1, :, 0]
    Tc = bch["T_corrected"]
    known = np.isfinite(Tc) & (shown > -273.0)
    assert known.sum() > 0.5 * np.isfinite(Tc).sum()
    assert np.abs(shown[known] - Tc[known]).max() < 1e-4
