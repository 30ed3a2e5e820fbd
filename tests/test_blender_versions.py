"""The built zip in the oldest and the newest supported Blender, installed and used as a user
would: bpy 4.2 LTS (Python 3.11, numpy 1.26.4) and bpy 5.3 (Python 3.13, numpy 2.x).

Each runs in its own environment (scripts/setup_blender_tests.sh: .venv-blender-4.2,
.venv-blender-5.3) holding nothing but bpy and numpy, so every other import must come from the
wheels the extension bundles for that Python. In a fresh profile (BLENDER_USER_RESOURCES)
the child installs the zip with package_install_files, imports the demo survey and its mesh,
projects it with the operator, changes the display (palette, range) and exports the web
viewer's GLB with Blender's glTF exporter, and the object through File > Export > glTF 2.0.
The texture must equal the main environment's (the batch on the demo, bpy 5.0.1 here) within
0.001 °C at every texel, and the GLB must hold those temperatures (within its encoding's
error) and the display chosen.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from helpers.env import ROOT

pytestmark = pytest.mark.blender  # the zip installed into bpy 4.2 and 5.3

CHILD = r"""
import importlib, json, os, sys, time
t0 = time.perf_counter()
import bpy
import numpy
res = bpy.ops.extensions.package_install_files(
    filepath=os.environ["T3D_ZIP"], repo="user_default", enable_on_install=True)
t_install = time.perf_counter()
out = {"install": sorted(res), "python": list(sys.version_info[:2]),
       "blender": list(bpy.app.version), "numpy": numpy.__version__,
       "enabled": "bl_ext.user_default.thermal3d" in bpy.context.preferences.addons}
import numba, cv2, pycolmap, OpenEXR, xatlas, tifffile, reportlab, PIL
out["modules"] = {m.__name__: [m.__version__, m.__file__] for m in
                  (numba, cv2, pycolmap, OpenEXR, xatlas, tifffile, reportlab, PIL)}
# what enabling starts in an interactive session: the kernels compiled by a child process
# of this Blender's Python (and its helper), under the extension's module names
kernels = importlib.import_module("bl_ext.user_default.thermal3d.addon.texturing.warmup")
steps = kernels.prepare_elsewhere_steps()
while True:
    try:
        next(steps)
    except StopIteration as done:
        out["prepared"] = [done.value, kernels.ready(), kernels.last_error]
        break
demo, job = os.environ["T3D_DEMO"], os.environ["T3D_OUT"]
out["import"] = sorted(bpy.ops.thermal3d.import_colmap(
    directory=os.path.join(demo, "sparse", "0"), import_points=False))
out["mesh"] = sorted(bpy.ops.thermal3d.import_mesh(filepath=os.path.join(demo, "mesh.ply")))
mesh = next(o for o in bpy.data.objects if o.type == "MESH" and o.name != "Cube")
bpy.context.view_layer.objects.active = mesh
survey = next(c.name for c in bpy.data.collections if "thermal3d_survey" in c)
out["project"] = sorted(bpy.ops.thermal3d.project(
    survey=survey, image_dir=os.path.join(demo, "tir"), output_dir=job))
out["first_result_s"] = time.perf_counter() - t_install
obj = bpy.data.objects[mesh.name + " thermal"]
s = bpy.context.scene.thermal3d_display
s.palette = "rainbow"
s.range_min, s.range_max = 10.0, 20.0
out["display"] = [s.palette, s.range_min, s.range_max]
bpy.context.view_layer.objects.active = obj
out["viewer"] = sorted(bpy.ops.thermal3d.export_viewer(
    filepath=os.path.join(job, "viewer.html"), glb=True))
out["survey_report"] = sorted(bpy.ops.thermal3d.survey_report(     # Cycles, ReportLab
    output_dir=os.path.join(job, "report"), cameras=1, width=320, samples=2))
for o in bpy.context.view_layer.objects:
    o.select_set(o == obj)
out["own_gltf"] = sorted(bpy.ops.export_scene.gltf(         # File > Export > glTF 2.0
    filepath=os.path.join(job, "own.glb"), export_format="GLB", use_selection=True))
bpy.ops.preferences.addon_disable(module="bl_ext.user_default.thermal3d")     # unregisters
out["disabled"] = "bl_ext.user_default.thermal3d" not in bpy.context.preferences.addons
print("RESULT=" + json.dumps(out), flush=True)
# the bpy 4.2 module crashes while exiting after any glTF export (Blender frees the
# exporter's classes after Python has finalised), with or without this extension
os._exit(0)
"""

VERSIONS = {
    "4.2": {"python": (3, 11), "blender": (4, 2), "numpy": "1.26.4"},
    "5.3": {"python": (3, 13), "blender": (5, 3), "numpy": "2."},
}


def _env_python(version: str) -> str:
    exe = os.path.join(ROOT, f".venv-blender-{version}", "bin", "python")
    if not os.path.exists(exe):
        pytest.fail(f"{exe} is missing: run scripts/setup_blender_tests.sh (the README's "
                    "test command does)")
    return exe


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The main environment's texture of the demo survey: the batch's temperature.exr."""
    from addon.formats.exr import read_exr
    from helpers.env import python_script_cmd

    out = tmp_path_factory.mktemp("main") / "demo"
    demo = os.path.join(ROOT, "demo")
    r = subprocess.run(python_script_cmd(
        os.path.join(ROOT, "scripts", "thermal_batch.py"), "--cameras",
        os.path.join(demo, "sparse", "0"), "--images", os.path.join(demo, "tir"), "--mesh",
        os.path.join(demo, "mesh.ply"), "--out", str(out)), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    return read_exr(str(out / "temperature.exr"))[0]["T"]


@pytest.mark.parametrize("version", sorted(VERSIONS))
def test_zip_installs_and_works_in_blender(version, extension_zip, reference, tmp_path):
    from addon.formats.exr import read_exr
    from addon.formats.gltf import MAX_ERROR, read_glb_temperatures

    want = VERSIONS[version]
    user = tmp_path / "user"
    user.mkdir()
    job = tmp_path / "job"
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PYTHON", "NUMBA_", "BLENDER_"))}
    env.update(BLENDER_USER_RESOURCES=str(user), T3D_ZIP=extension_zip,
               T3D_DEMO=os.path.join(ROOT, "demo"), T3D_OUT=str(job))
    r = subprocess.run([_env_python(version), "-c", CHILD], env=env, capture_output=True,
                       text=True, cwd=str(tmp_path), timeout=1200)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT=")]
    assert r.returncode == 0 and line, (r.stdout[-3000:], r.stderr[-5000:])
    out = json.loads(line[0][7:])
    print(f"Blender {version}: first projected result {out['first_result_s']:.1f} s after "
          f"package_install_files (compiling included)", file=sys.stderr)
    assert tuple(out["python"]) == want["python"]
    assert tuple(out["blender"][:2]) == want["blender"]
    assert out["numpy"].startswith(want["numpy"])
    assert out["install"] == ["FINISHED"] and out["enabled"]
    assert out["prepared"][:2] == [0, True], out["prepared"]
    # every dependency from the extension's own wheels, not from the environment
    for name, (_ver, path) in out["modules"].items():
        assert str(user) in path, (name, path)
    assert out["import"] == out["mesh"] == out["project"] == out["viewer"] == ["FINISHED"]
    assert out["own_gltf"] == ["FINISHED"]
    assert out["survey_report"] == ["FINISHED"]
    assert (job / "report" / "report.pdf").read_bytes()[:5] == b"%PDF-"
    assert (job / "report" / "report.html").stat().st_size > 100_000     # 2 views inline
    assert out["display"] == ["rainbow", 10.0, 20.0]
    assert out["disabled"]

    T = read_exr(str(job / "temperature.exr"))[0]["T"]
    assert T.shape == reference.shape
    known = np.isfinite(reference)
    assert np.array_equal(np.isfinite(T), known)
    assert known.sum() > 0.5 * known.size
    assert np.abs(T[known] - reference[known]).max() <= 0.001

    D, meta = read_glb_temperatures((job / "viewer.glb").read_bytes())
    assert meta["display"]["palette"] == "rainbow"
    assert meta["display"]["range_degC"] == pytest.approx([10.0, 20.0])
    assert D.shape == T.shape
    assert np.array_equal(np.isfinite(D), known)
    assert np.abs(D[known] - T[known]).max() <= MAX_ERROR
    assert (job / "viewer.html").stat().st_size > (job / "viewer.glb").stat().st_size
    # Blender's own glTF export of the thermal object: the same temperatures and display
    O, own = read_glb_temperatures((job / "own.glb").read_bytes())
    assert np.array_equal(np.isfinite(O), known) and np.array_equal(O[known], D[known])
    assert own["display"] == meta["display"] and own["legend"] == meta["legend"]
