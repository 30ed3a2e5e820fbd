"""The bundled demo survey is what scripts/make_demo_survey.py writes, and it reads."""

from __future__ import annotations

import filecmp
import os
import sys

import pytest

from addon.cameras.colmap import read_colmap
from addon.images.files import match_radiometric
from addon.radiometry.rasters import read_radiometric
from helpers.env import ROOT


#: How far a regenerated demo may differ from the bundled one: floating point in the last
#: digits (another CPU's libm and SIMD paths round trigonometry and sums differently: a
#: quaternion's 15th digit), never in what a user sees.
REL_TOL = 1e-9           # survey numbers (poses, intrinsics, points, mesh vertices)
COUNT_TOL = 1            # radiometric TIFF counts (0.01 K)


def _same_text(a: str, b: str) -> bool:
    """The same tokens; numbers within REL_TOL (relative, or absolute near zero)."""
    ta, tb = a.split(), b.split()
    if len(ta) != len(tb):
        return False
    for x, y in zip(ta, tb):
        if x == y:
            continue
        try:
            fx, fy = float(x), float(y)
        except ValueError:
            return False
        if abs(fx - fy) > REL_TOL * max(1.0, abs(fx), abs(fy)):
            return False
    return True


def _same_file(got: str, want: str) -> bool:
    import numpy as np
    import tifffile

    if filecmp.cmp(got, want, shallow=False):
        return True
    if want.endswith(".txt"):
        return _same_text(open(got).read(), open(want).read())
    if want.endswith(".ply"):
        ga, wa = open(got, "rb").read(), open(want, "rb").read()
        end = wa.index(b"end_header\n") + len(b"end_header\n")
        if ga[:end] != wa[:end] or len(ga) != len(wa):
            return False
        n = int(wa[:end].split(b"element vertex ")[1].split()[0])
        gv = np.frombuffer(ga, "<f8", 3 * n, end)
        wv = np.frombuffer(wa, "<f8", 3 * n, end)
        return bool(np.allclose(gv, wv, rtol=REL_TOL, atol=REL_TOL)) and \
            ga[end + 24 * n:] == wa[end + 24 * n:]
    if want.endswith((".tif", ".tiff")):
        g, w = tifffile.imread(got).astype(np.int64), tifffile.imread(want).astype(np.int64)
        return g.shape == w.shape and int(np.abs(g - w).max()) <= COUNT_TOL
    return False


def test_demo_is_regenerated_identically(tmp_path):
    """What make_demo_survey.py writes is the bundled demo: byte for byte on the machine that
    made it, and elsewhere within REL_TOL and COUNT_TOL (see there)."""
    sys.path.insert(0, os.path.join(ROOT, "scripts"))
    import make_demo_survey

    make_demo_survey.write_demo(str(tmp_path))
    demo = os.path.join(ROOT, "demo")
    rels = ["mesh.ply"] + [f"sparse/0/{n}.txt" for n in
                           ("cameras", "images", "points3D", "rigs", "frames")]
    rels += [f"tir/{n}" for n in sorted(os.listdir(os.path.join(demo, "tir")))]
    assert len(rels) == 6 + 12
    for rel in rels:
        assert _same_file(str(tmp_path / rel), os.path.join(demo, rel)), rel
    net = read_colmap(demo)
    assert len(net) == 12
    cam = net.views[0].camera
    assert cam.model == "OPENCV" and cam.fx != cam.fy and cam.cx != cam.width / 2
    match = match_radiometric(net, os.path.join(demo, "tir"))
    assert len(match.paths) == 12 and not match.missing and not match.unused
    img = read_radiometric(next(iter(match.paths.values())))
    assert img.interpretation.units == "centikelvin"


def test_the_demo_comparison_can_fail(tmp_path):
    """A change beyond the tolerances is caught: a quaternion's 8th digit, a TIFF count off
    by 2, a mesh vertex moved by a micrometre."""
    import numpy as np
    import tifffile

    demo = os.path.join(ROOT, "demo")
    text = open(os.path.join(demo, "sparse", "0", "images.txt")).read()
    line = next(ln for ln in text.splitlines() if ln and not ln.startswith("#"))
    q = line.split()[1]
    moved = text.replace(line, line.replace(q, repr(float(q) + 1e-8), 1), 1)
    assert not _same_text(moved, text)
    assert _same_text(text.replace(line, line.replace(q, repr(float(q) * (1 + 1e-13)), 1), 1),
                      text)
    tif = os.path.join(demo, "tir", sorted(os.listdir(os.path.join(demo, "tir")))[0])
    a = tifffile.imread(tif)
    b = a.copy()
    b[3, 4] += 2
    tifffile.imwrite(tmp_path / "b.tif", b)
    assert not _same_file(str(tmp_path / "b.tif"), tif)
    b[3, 4] -= 1
    tifffile.imwrite(tmp_path / "c.tif", b)
    assert _same_file(str(tmp_path / "c.tif"), tif)
    ply = open(os.path.join(demo, "mesh.ply"), "rb").read()
    end = ply.index(b"end_header\n") + len(b"end_header\n")
    v = np.frombuffer(ply, "<f8", 1, end)[0]
    (tmp_path / "m.ply").write_bytes(ply[:end] + np.float64(v + 1e-6).tobytes() + ply[end + 8:])
    assert not _same_file(str(tmp_path / "m.ply"), os.path.join(demo, "mesh.ply"))


@pytest.mark.blender  # the batch script runs with bpy
def test_readme_demo_command_runs(tmp_path):
    """The batch part of the README's first command, as written (output folder moved)."""
    import json
    import re
    import subprocess

    from helpers.env import python_script_cmd

    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    line = next(ln for ln in text.splitlines()
                if ln.startswith("python3.11 -m venv .venv") and "thermal_batch.py" in ln)
    batch = line.split("&& ")[-1].split()
    assert batch[:2] == [".venv/bin/python", "scripts/thermal_batch.py"]
    args = [str(tmp_path / "demo") if a == "out/demo" else a for a in batch[2:]]
    assert str(tmp_path / "demo") in args
    r = subprocess.run(python_script_cmd(os.path.join(ROOT, "scripts", "thermal_batch.py"),
                                         *args), cwd=ROOT, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    out = tmp_path / "demo"
    named = re.findall(r"`([a-z_]+\.(?:exr|glb|html|json|blend))`",
                       text.split("It writes into `out/demo/`:")[1].split("\n\n")[0])
    assert {"temperature.exr", "model.glb", "viewer.html", "report.json", "model.blend"} <= \
        set(named)
    for name in named:
        assert (out / name).exists(), name
    report = json.loads((out / "report.json").read_text())
    assert report["coverage"]["fraction"] > 0.9


def test_ci_runs_the_readme_test_command():
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    cmd = next(ln for ln in text.splitlines()
               if ln.startswith("python3.11 -m venv .venv") and "pytest tests" in ln)
    ci = open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8").read().splitlines()
    assert cmd in ci
    for script in ("scripts/setup_web_tests.sh", "scripts/setup_blender_tests.sh"):
        assert script in cmd and os.access(os.path.join(ROOT, script), os.X_OK)
