"""Delivery to clients: the batch job's model.glb and the self-contained viewer.html.

* the GLB (Blender's own exporter + the Thermal 3D hook) holds the mesh, the palette texture,
  the temperature data texture (decodes to temperature.exr within 0.0005 °C), the legend and
  ``asset.extras.thermal3d``;
* the Khronos glTF-Validator reports no errors and no warnings;
* three.js's GLTFLoader loads and renders it in headless Chromium (palette colours on
  screen) and a JavaScript client decodes the data texture to the EXR values within 0.01 °C;
* the viewer's temperature readout at known surface points matches the EXR within 0.05 °C.

The browser and validator tests need node, Chromium and tests/web/node_modules: run
``scripts/setup_web_tests.sh``. Without them these tests FAIL (saying so) unless
``THERMAL3D_SKIP_WEB_TESTS=1`` is set to skip them on purpose.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from addon.delivery import viewer
from addon.display.colorbar import legend_image
from addon.display.palettes import NO_DATA_RGB, colorize, palette_lut
from addon.formats import gltf as g
from addon.formats.exr import read_exr
from addon.formats.png import decode_png
from helpers.env import ROOT, python_script_cmd
from helpers.synthetic_thermal import write_survey

WEB = os.path.join(ROOT, "tests", "web")
SETUP = "scripts/setup_web_tests.sh"
SKIP_ENV = "THERMAL3D_SKIP_WEB_TESTS"


def _web_problem() -> str | None:
    """Why the browser/validator tests cannot run here (None when they can)."""
    node = shutil.which("node")
    if node is None:
        return "node is not on PATH"
    try:
        major = int(subprocess.run([node, "-p", "process.versions.node.split('.')[0]"],
                                   capture_output=True, text=True, timeout=30).stdout)
    except (ValueError, OSError, subprocess.SubprocessError):
        return "node does not run"
    if major < 20:
        return f"node {major} is too old (playwright-core needs 20+)"
    chromium = os.environ.get("THERMAL3D_CHROMIUM", "/usr/bin/chromium")
    if not os.access(chromium, os.X_OK):
        return f"{chromium} is missing"
    pins = json.load(open(os.path.join(WEB, "package.json")))["dependencies"]
    for name, version in pins.items():
        pj = os.path.join(WEB, "node_modules", name, "package.json")
        if not os.path.isfile(pj):
            return f"tests/web/node_modules/{name} is missing"
        if json.load(open(pj))["version"] != version:
            return f"tests/web/node_modules/{name} is not the pinned {version}"
    return None


@pytest.fixture(scope="session")
def web_tools():
    problem = _web_problem()
    if problem:
        if os.environ.get(SKIP_ENV) == "1":
            pytest.skip(f"browser/validator tools missing ({problem}); skipped because "
                        f"{SKIP_ENV}=1")
        pytest.fail(f"browser/validator tests cannot run: {problem}. Run {SETUP} first "
                    f"(idempotent), or set {SKIP_ENV}=1 to skip these tests explicitly.",
                    pytrace=False)
    return shutil.which("node")


def run_node(node, script, *args, timeout=300) -> str:
    r = subprocess.run([node, script, *args], cwd=WEB, capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-4000:])
    return r.stdout


def run_browser(node, task, **args):
    out = run_node(node, "browser.mjs", os.path.join("tasks", task), json.dumps(args))
    line = next(ln for ln in out.splitlines() if ln.startswith("RESULT "))
    data = json.loads(line[len("RESULT "):])
    assert data["pageErrors"] == [], data["pageErrors"]
    return data["result"]


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    """The batch job on a small synthetic survey: its output folder, EXR channel T, GLB."""
    base = tmp_path_factory.mktemp("delivery")
    survey = write_survey(str(base / "survey"), n_views=12, width=192, height=160,
                          supersample=2, seed=1, ground=False)
    out = base / "job"
    cmd = python_script_cmd(os.path.join(ROOT, "scripts", "thermal_batch.py"),
                            "--cameras", survey["sparse"], "--images", survey["colmap_ck"],
                            "--mesh", survey["mesh"], "--out", str(out),
                            "--palette", "inferno", "--range", "10", "24")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    glb = (out / "model.glb").read_bytes()
    T = read_exr(str(out / "temperature.exr"))[0]["T"]
    return {"out": out, "glb": glb, "glb_path": str(out / "model.glb"), "T": T,
            "report": json.loads((out / "report.json").read_text())}


def _accessor(gltf, blob, i):
    a = gltf["accessors"][i]
    bv = gltf["bufferViews"][a["bufferView"]]
    comp = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}[
        a["componentType"]]
    n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[a["type"]]
    off = bv.get("byteOffset", 0) + a.get("byteOffset", 0)
    arr = np.frombuffer(blob, comp, a["count"] * n, off)
    return arr.reshape(a["count"], n) if n > 1 else arr


@pytest.mark.blender  # the batch script runs with bpy
def test_glb_carries_data_texture_palette_legend_and_metadata(job):
    gltf, blob = g.parse_glb(job["glb"])
    meta = g.glb_metadata(gltf)
    T = job["T"]
    # the data texture is the EXR's T within half a millikelvin, NaN where the EXR has NaN
    D, _ = g.read_glb_temperatures(job["glb"])
    known = np.isfinite(T)
    assert D.shape == T.shape and np.array_equal(np.isnan(D), ~known)
    assert np.abs(D[known] - T[known]).max() <= g.MAX_ERROR
    info = meta["temperature"]
    tex = gltf["textures"][info["texture"]]
    assert tex["source"] == info["image"]
    smp = gltf["samplers"][tex["sampler"]]
    assert smp["magFilter"] == 9728 and smp["minFilter"] == 9728          # NEAREST
    assert gltf["images"][info["image"]]["mimeType"] == "image/png"
    assert (info["scale"], info["offset"], info["noData"]) == (g.SCALE, g.OFFSET, g.NO_DATA)
    assert info["exrChannel"] == "T" and meta["units"] == "degC"
    # display: the batch's palette and range; the base colour texture is exactly that
    disp = meta["display"]
    assert disp["palette"] == "inferno" and disp["range_degC"] == [10.0, 24.0]
    assert disp["range_degC"] == job["report"]["display"]["range_C"]
    mat = gltf["materials"][meta["material"]]
    assert "KHR_materials_unlit" in mat["extensions"]
    assert "KHR_materials_unlit" in gltf["extensionsUsed"]
    assert mat["pbrMetallicRoughness"]["baseColorTexture"]["index"] == disp["baseColorTexture"]
    assert mat["extras"]["thermal3d"]["temperatureTexture"] == info["texture"]
    src = gltf["textures"][disp["baseColorTexture"]]["source"]
    base = decode_png(g.glb_image_bytes(gltf, blob, src))[..., :3]
    assert np.array_equal(base, colorize(T, 10.0, 24.0, "inferno"))
    # the legend image is the colour bar of that palette and range
    leg = meta["legend"]
    img = decode_png(g.glb_image_bytes(gltf, blob, leg["image"]))
    assert np.array_equal(img, legend_image(10.0, 24.0, "inferno", leg["width"], leg["height"]))
    # provenance from the EXR header
    assert meta["fusion"]["mode"] == "weighted" and "sum(w_k T_k)" in meta["fusion"]["formula"]
    assert len(meta["survey"]["images"]) == 12 and meta["survey"]["exr"] == "temperature.exr"
    assert meta["radiometry"]["correction"] is None
    assert meta["software"].startswith("Thermal 3D ")
    assert gltf["nodes"][0]["name"] == "mesh thermal"
    json.dumps(meta, allow_nan=False)


def test_export_hook_of_the_installed_extension(blank, ext, job, tmp_path):
    """Inside Blender with the extension installed and enabled (what users have): the
    exporter finds the hook on the extension module itself; any other glTF export is left
    alone; the scene is as before."""
    bpy = blank
    assert hasattr(ext, "glTF2ExportUserExtension")
    bpy.ops.wm.open_mainfile(filepath=str(job["out"] / "model.blend"))
    obj = bpy.data.objects["mesh thermal"]
    addons = list(bpy.context.preferences.addons.keys())
    before = (sorted(o.name for o in bpy.data.objects), sorted(m.name for m in bpy.data.materials),
              sorted(i.name for i in bpy.data.images))
    path = tmp_path / "again.glb"
    meta = ext.operators.gltf_export.export_thermal_glb(obj, str(path))
    assert list(bpy.context.preferences.addons.keys()) == addons   # no temporary entry
    D, written = g.read_glb_temperatures(path.read_bytes())
    assert written == meta and meta["display"]["palette"] == "inferno"
    known = np.isfinite(job["T"])
    assert np.array_equal(np.isnan(D), ~known)
    assert np.abs(D[known] - job["T"][known]).max() <= g.MAX_ERROR
    after = (sorted(o.name for o in bpy.data.objects), sorted(m.name for m in bpy.data.materials),
             sorted(i.name for i in bpy.data.images))
    assert after == before and obj.name == "mesh thermal"
    # the user's own glTF export of the scene (File > Export > glTF 2.0) is the same
    # deliverable: the hook rewrites the thermal material (tests/test_blender_deliver.py)
    plain = tmp_path / "plain.glb"
    assert bpy.ops.export_scene.gltf(filepath=str(plain), export_format="GLB") == {"FINISHED"}
    D2, meta2 = g.read_glb_temperatures(plain.read_bytes())
    assert np.array_equal(np.isnan(D2), np.isnan(D)) and np.array_equal(D2[known], D[known])
    after = (sorted(o.name for o in bpy.data.objects), sorted(m.name for m in bpy.data.materials),
             sorted(i.name for i in bpy.data.images))
    assert after == before                                  # nothing left in the scene


@pytest.mark.blender  # the batch script runs with bpy
def test_glb_passes_khronos_validator(web_tools, job):
    report = json.loads(run_node(web_tools, "validate.mjs", job["glb_path"]))
    issues = report["issues"]
    bad = [m for m in issues["messages"] if m["severity"] <= 1]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, bad
    assert report["validatorVersion"] == json.load(
        open(os.path.join(WEB, "package.json")))["dependencies"]["gltf-validator"]


def _known_texels(T, n=40, seed=0):
    rng = np.random.default_rng(seed)
    rows, cols = np.nonzero(np.isfinite(T))
    pick = rng.choice(len(rows), n, replace=False)
    nrow, ncol = np.nonzero(~np.isfinite(T))
    extra = rng.choice(len(nrow), 5, replace=False)
    return ([[int(rows[k]), int(cols[k])] for k in pick]
            + [[int(nrow[k]), int(ncol[k])] for k in extra])


@pytest.mark.blender  # the batch script runs with bpy
def test_threejs_loads_renders_and_decodes_in_chromium(web_tools, job, tmp_path):
    T = job["T"]
    probes = _known_texels(T)
    shot = tmp_path / "render.png"
    bg = [0, 255, 0]  # no palette has pure green
    res = run_browser(web_tools, "render_glb.mjs", bundle=viewer.BUNDLE,
                      glb=job["glb_path"], shot=str(shot), probes=probes, width=640,
                      height=480, background=bg)
    # the unlit material with the palette texture; the data texture samples NEAREST
    assert res["materialType"] == "MeshBasicMaterial" and res["hasMap"]
    assert res["mapColorSpace"] == "srgb"
    assert res["dataMagNearest"] and res["dataMinNearest"]
    assert (res["height"], res["width"]) == T.shape
    assert res["noData"] == int((~np.isfinite(T)).sum())
    for (r, c), got in zip(probes, res["probes"]):
        if np.isfinite(T[r, c]):
            assert got is not None and abs(got - float(T[r, c])) <= 0.01, (r, c, got)
        else:
            assert got is None
    # the screenshot shows the model in palette colours
    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)[..., ::-1].astype(np.int32)
    model = np.any(np.abs(img - bg) > 8, axis=2)
    assert model.mean() > 0.10, model.mean()
    colours = np.concatenate([palette_lut("inferno", 256), [NO_DATA_RGB]]).astype(np.int32)
    px = img[model][:: max(1, model.sum() // 20000)]
    dist = np.abs(px[:, None, :] - colours[None]).max(axis=2).min(axis=1)
    assert np.mean(dist <= 12) > 0.9, np.mean(dist <= 12)
    # many palette entries show, not one flat colour
    near = np.abs(px[:, None, :] - colours[None, :256]).max(axis=2).argmin(axis=1)
    assert len(np.unique(near // 16)) >= 8


def _surface_points(glb, T, n=12):
    """Points inside big triangles at the centre of a texel with data (glTF frame), with the
    outward normal, the texel and its EXR temperature."""
    gltf, blob = g.parse_glb(glb)
    prim = gltf["meshes"][0]["primitives"][0]
    P = _accessor(gltf, blob, prim["attributes"]["POSITION"]).astype(np.float64)
    UV = _accessor(gltf, blob, prim["attributes"]["TEXCOORD_0"]).astype(np.float64)
    tri = _accessor(gltf, blob, prim["indices"]).astype(np.int64).reshape(-1, 3)
    H, W = T.shape
    area = 0.5 * np.linalg.norm(np.cross(P[tri[:, 1]] - P[tri[:, 0]],
                                         P[tri[:, 2]] - P[tri[:, 0]]), axis=1)
    out = []
    for f in np.argsort(-area):
        a, b, c = tri[f]
        normal = np.cross(P[b] - P[a], P[c] - P[a])
        normal /= np.linalg.norm(normal)
        if abs(normal[1]) > 0.9:   # skip roof/floor: a camera straight above is degenerate
            continue
        centroid_uv = UV[[a, b, c]].mean(0)
        row, col = (int(x[0]) for x in g.texel_of_uv([centroid_uv[0]], [centroid_uv[1]], W, H))
        if not np.isfinite(T[row, col]):
            continue
        target = np.array([(col + 0.5) / W, (row + 0.5) / H])
        # barycentric coordinates of the texel centre in the triangle's uv
        M = np.stack([UV[b] - UV[a], UV[c] - UV[a]], 1)
        try:
            l1, l2 = np.linalg.solve(M, target - UV[a])
        except np.linalg.LinAlgError:
            continue
        if min(l1, l2, 1 - l1 - l2) < 0.05:
            continue
        p = P[a] + l1 * (P[b] - P[a]) + l2 * (P[c] - P[a])
        out.append({"p": p.tolist(), "n": normal.tolist(), "row": row, "col": col,
                    "T": float(T[row, col])})
        if len(out) == n:
            break
    return out


@pytest.mark.blender  # the batch script runs with bpy
def test_viewer_readout_matches_exr_in_chromium(web_tools, job, tmp_path):
    html = tmp_path / "viewer.html"
    viewer.write_viewer(html, job["glb"], {"title": "delivery test"})
    points = _surface_points(job["glb"], job["T"])
    assert len(points) >= 6
    shots = {"default": str(tmp_path / "viewer.png"), "whiteHot": str(tmp_path / "white.png")}
    res = run_browser(web_tools, "viewer_probe.mjs", url=html.as_uri(), points=points,
                      distance=2.0, shots=shots, width=900, height=600)
    assert "error" not in res, res.get("error")
    assert res["initial"]["palette"] == "inferno" and res["initial"]["range"] == [10.0, 24.0]
    matched = 0
    for pt, pr in zip(points, res["probes"]):
        probe = pr["probe"]
        assert probe is not None, pt
        if np.linalg.norm(np.array(probe["point"]) - pt["p"]) > 0.01:
            continue  # something (the occluding wall) stands in front of this point
        matched += 1
        assert (probe["row"], probe["col"]) == (pt["row"], pt["col"])
        shown = float(pr["text"].replace("°C", "").strip())
        assert abs(shown - pt["T"]) <= 0.05, (pr["text"], pt["T"])
        assert abs(float(pr["value"]) - pt["T"]) <= 0.001
    assert matched >= 4, res["probes"]
    # palette and range controls recolour the model: white-hot over 10..20 °C is grey
    assert res["after"] == {"palette": "white-hot", "range": [10.0, 20.0]}
    a = cv2.imread(shots["default"])[..., ::-1].astype(np.int32)
    b = cv2.imread(shots["whiteHot"])[..., ::-1].astype(np.int32)
    view = np.s_[:, :600]  # the 3D view (the side panel is on the right)
    bg = np.array([242, 242, 242])
    model = np.any(np.abs(b[view] - bg) > 6, axis=2) & np.any(np.abs(a[view] - bg) > 6, axis=2)
    assert model.mean() > 0.1
    grey = np.ptp(b[view][model], axis=1) <= 3
    assert grey.mean() > 0.95
    assert np.ptp(a[view][model], axis=1).mean() > 40   # inferno is colourful


def test_vendored_three_bundle_is_reproducible(web_tools, tmp_path):
    out = tmp_path / "bundle.js"
    run_node(web_tools, "build_bundle.mjs", str(out))
    assert out.read_bytes() == open(viewer.BUNDLE, "rb").read(), \
        "addon/delivery/viewer/three-bundle.min.js differs from tests/web's pinned build: run " \
        "`npm run build-viewer-bundle` in tests/web"


@pytest.mark.blender
def test_a_moved_model_blend_finds_its_files_or_says_what_is_missing(blank, ext, job, tmp_path):
    """The batch's model.blend names its EXR relative to itself: copied with its folder it
    reads the copy (not the old path); copied alone, the operators that need the EXR say
    which file is missing and what to do, instead of an IndexError or the old run's data."""
    bpy = blank
    moved = tmp_path / "moved"
    shutil.copytree(job["out"], moved)
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(job["out"] / "model.blend", alone / "model.blend")
    ts = ext.operators.thermal_scene
    bpy.ops.wm.open_mainfile(filepath=str(moved / "model.blend"))
    mat = next(m for m in bpy.data.materials if "thermal3d_exr" in m)
    assert mat["thermal3d_exr"] == "//temperature.exr"
    assert ts.exr_path(mat) == str(moved / "temperature.exr")
    obj = bpy.data.objects["mesh thermal"]
    T = ts.texture_of(obj)                               # packed: travels with the .blend
    bpy.ops.wm.open_mainfile(filepath=str(alone / "model.blend"))
    mat = next(m for m in bpy.data.materials if "thermal3d_exr" in m)
    with pytest.raises(ext.addon.errors.SurveyError) as e:
        ts.exr_path(mat)
    assert e.value.path == str(alone / "temperature.exr") and "output folder" in e.value.hint
    obj = bpy.data.objects["mesh thermal"]
    assert np.array_equal(ts.texture_of(obj), T, equal_nan=True)
    bpy.context.view_layer.objects.active = obj
    s = bpy.context.scene.thermal3d_radiometry
    s.use_atmosphere = True
    with pytest.raises(RuntimeError, match="temperature.exr is not found. Put the "
                                           "projection's output folder back"):
        bpy.ops.thermal3d.correction_apply()
