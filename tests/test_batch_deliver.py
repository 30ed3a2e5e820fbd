"""Batch deliverables (--viewer, --ortho, --points) against the synthetic survey's analytic
temperature field."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest
import tifffile

from addon.delivery.pointcloud import read_ply, write_ply
from helpers.env import ROOT, python_script_cmd
from helpers.synthetic import surface_points
from helpers.synthetic_thermal import BUILDING_BOX, write_survey

pytestmark = pytest.mark.blender  # the batch script runs with bpy


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    base = tmp_path_factory.mktemp("batch_deliver")
    paths = write_survey(str(base / "survey"), n_views=12, width=192, height=160,
                         supersample=2, seed=1, ground=False)
    scene = paths["scene"]
    facade = np.flatnonzero(scene.side == 0)             # the -y wall
    cloud = surface_points(scene.vertices, scene.faces[facade], 500, seed=2)
    cloud[:, 1] -= 0.05                                  # 5 cm in front of it
    write_ply(str(base / "cloud.ply"), cloud, {})
    y0 = BUILDING_BOX[1][0]
    out = base / "job"
    cmd = python_script_cmd(
        os.path.join(ROOT, "scripts", "thermal_batch.py"), "--cameras", paths["sparse"],
        "--images", paths["colmap_celsius"], "--mesh", paths["mesh"], "--out", str(out),
        "--viewer", "--ortho", "--ortho-pixel", "40", "--ortho-plane", "0", str(y0), "2",
        "0", "-1", "0", "--ortho-depth", "0.3", "--points", str(base / "cloud.ply"),
        "--max-views", "3")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return paths, out, cloud, json.loads((out / "report.json").read_text()), cmd


def test_orthophoto_matches_the_field(job):
    paths, out, _, report, _ = job
    scene = paths["scene"]
    T = tifffile.imread(str(out / "ortho.tif"))
    g = report["orthophoto"]["grid"]
    assert report["orthophoto"]["pixel_mm"] == 40 and T.shape == (report["orthophoto"][
        "height"], report["orthophoto"]["width"])
    rows, cols = np.nonzero(np.isfinite(T))
    assert len(rows) > 0.5 * T.size
    P = (np.array(g["corner_world"]) + (cols[:, None] + 0.5) * g["col_step_world"]
         + (rows[:, None] + 0.5) * g["row_step_world"])
    err = np.abs(T[rows, cols] - scene.temperature(P))
    # the field has sharp edges on this wall: only pixels next to them are off
    assert np.median(err) < 0.05 and np.mean(err < 0.2) > 0.8, np.mean(err < 0.2)
    assert (out / "ortho.png").stat().st_size > 1000
    assert report["outputs"]["orthophoto"] == str(out / "ortho.tif")


def test_point_cloud_at_given_points(job):
    paths, out, cloud, report, _ = job
    xyz, props, _ = read_ply(str(out / "points.ply"))
    assert np.allclose(xyz, cloud, atol=1e-5)
    assert np.allclose(props["distance"], 0.05, atol=1e-4)
    ok = np.isfinite(props["temperature"])
    assert ok.mean() > 0.9 and report["points"]["with_temperature"] == int(ok.sum())
    on_wall = xyz[ok].astype(np.float64) + [0, 0.05, 0]
    err = np.abs(props["temperature"][ok] - paths["scene"].temperature(on_wall))
    assert np.median(err) < 0.1


def test_viewer_and_survey_date(job):
    _, out, _, report, cmd = job
    assert (out / "viewer.html").stat().st_size > 500_000
    assert report["outputs"]["viewer"] == str(out / "viewer.html")
    assert report["survey_date"] is None       # the synthetic TIFFs carry no EXIF time
    # a second run refuses before writing anything
    before = (out / "ortho.tif").read_bytes()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 2 and "already exists" in r.stderr
    assert (out / "ortho.tif").read_bytes() == before


def _refused(paths, out, *extra):
    """The batch job on the survey into out with extra arguments (expected to refuse)."""
    cmd = python_script_cmd(
        os.path.join(ROOT, "scripts", "thermal_batch.py"), "--cameras", paths["sparse"],
        "--images", paths["colmap_celsius"], "--mesh", paths["mesh"], "--out", str(out),
        *extra)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=900)


def test_bad_points_cloud_fails_before_the_run(job, tmp_path):
    out = tmp_path / "job2"
    r = _refused(job[0], out, "--points", str(tmp_path / "missing.ply"))
    assert r.returncode == 2 and "missing.ply" in r.stderr and "point cloud" in r.stderr
    assert "Traceback" not in r.stderr and "projection" not in r.stderr
    assert not (out / "temperature.exr").exists()


def test_max_views_reaches_the_fusion(job):
    """--max-views 3 of 12 views: the report states it, no texel fuses more, and the views
    ranked out are counted per image."""
    rep = job[3]
    assert rep["fusion"]["parameters"]["max_views"] == 3
    assert 1.0 < rep["coverage"]["mean_views_per_texel"] <= 3.0
    beyond = [e["rejected"]["beyond max views"] for e in rep["images"].values()]
    assert sum(beyond) > 0


def test_bad_max_views_is_refused(job, tmp_path):
    out = tmp_path / "job3"
    r = _refused(job[0], out, "--max-views", "-1")
    assert r.returncode == 2 and "--max-views" in r.stderr and "every view" in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("flags, named", [
    (("--max-angle", "120"), "--max-angle"), (("--max-angle", "0"), "--max-angle"),
    (("--max-angle", "nan"), "--max-angle"),
    (("--emissivity", "0", "--reflected-temperature", "20"), "--emissivity"),
    (("--emissivity", "-0.5", "--reflected-temperature", "20"), "--emissivity"),
    (("--emissivity", "2", "--reflected-temperature", "20"), "--emissivity"),
    (("--emissivity", "0.9", "--reflected-temperature", "-300"), "--reflected-temperature"),
    (("--emissivity", "0.9", "--reflected-temperature", "20", "--humidity", "140",
      "--atmosphere-temperature", "10"), "--humidity"),
    (("--range", "30", "10"), "--range"), (("--range-mode", "manual"), "--range"),
    (("--texel-size", "0"), "--texel-size"), (("--ortho", "--ortho-pixel", "-5"),
                                               "--ortho-pixel"),
    (("--image-mask", "threshold", "--mask-threshold", "1.5"), "--mask-threshold"),
    (("--valid-range", "50", "-20"), "--valid-range"), (("--max-control-distance", "0"),
                                                        "--max-control-distance"),
])
def test_values_outside_their_physical_range_are_refused_before_any_work(job, tmp_path, flags,
                                                                        named):
    """Exit 2, one message naming the flag, no traceback, nothing written (not even the
    output folder), before the survey is read."""
    out = tmp_path / "refused"
    r = _refused(job[0], out, *flags)
    assert r.returncode == 2, r.stderr[-2000:]
    assert named in r.stderr and "Traceback" not in r.stderr
    assert "read " not in r.stderr and "projection" not in r.stderr
    assert not out.exists()


def test_an_orthophoto_material_the_mesh_lacks_is_refused_before_the_projection(job, tmp_path):
    out = tmp_path / "nope"
    r = _refused(job[0], out, "--ortho", "--ortho-material", "NOPE")
    assert r.returncode == 2 and "NOPE" in r.stderr and "Traceback" not in r.stderr
    assert "()" not in r.stderr and "material" in r.stderr
    assert "projection 10 %" not in r.stderr and not out.exists()   # not even an empty folder
    out.mkdir()
    r = _refused(job[0], out, "--ortho", "--ortho-material", "NOPE")
    assert r.returncode == 2 and out.is_dir()            # a folder the user had stays


def test_a_mesh_with_a_nan_vertex_is_refused_not_flattened_to_the_origin(job, tmp_path):
    """Blender's PLY reader would make the vertex (0, 0, 0) and the job would succeed."""
    paths = dict(job[0])
    data = open(paths["mesh"], "rb").read()
    start = data.index(b"end_header\n") + len(b"end_header\n")
    assert b"property double x" in data[:start]
    bad = bytearray(data)
    bad[start + 5 * 24:start + 5 * 24 + 8] = np.float64(np.nan).tobytes()   # vertex 5, x
    paths["mesh"] = str(tmp_path / "nan.ply")
    open(paths["mesh"], "wb").write(bytes(bad))
    out = tmp_path / "out"
    r = _refused(paths, out)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{paths['mesh']}: vertex 5 has a non-finite coordinate" in r.stderr
    assert not (out / "temperature.exr").exists() and not (out / "model.blend").exists()


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.mark.parametrize("user_file", [False, True])
def test_a_job_replaces_the_last_run_as_one_set(job, tmp_path, user_file):
    """A run that fails late (the orthophoto, after the EXR and the GLB) leaves the last
    complete set as it was, with --overwrite too, and no staging folder behind; a run that
    completes replaces the whole set: the old run's viewer.html does not stay beside the new
    files. A file of the user's in the folder stays."""
    import shutil

    paths, done = job[0], job[1]
    out = tmp_path / "job"
    shutil.copytree(done, out)
    if user_file:
        (out / "notes.txt").write_text("mine")
    before = _files(out)
    assert {"viewer.html", "temperature.exr", "model.glb", "ortho.tif"} <= set(before)
    r = _refused(paths, out, "--overwrite", "--ortho", "--ortho-plane", "0", "-100", "2", "0",
                 "-1", "0", "--ortho-depth", "0.3")
    assert r.returncode == 2 and "orthophoto has no extent" in r.stderr, r.stderr[-1500:]
    assert "wrote" in r.stderr                          # it got as far as writing
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job"]     # no staging left
    r = _refused(paths, out, "--overwrite")
    assert r.returncode == 0, r.stderr[-1500:]
    after = _files(out)
    assert "viewer.html" not in after and "ortho.tif" not in after     # the old set is gone
    assert json.loads(before["report.json"])["fusion"]["parameters"]["max_views"] == 3
    assert json.loads(after["report.json"])["fusion"]["parameters"]["max_views"] == 16
    assert json.loads(after["report.json"])["outputs"]["exr"] == str(out / "temperature.exr")
    assert ("notes.txt" in after) == user_file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job"]
