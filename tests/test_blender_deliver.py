"""Deliverables from Blender: orthophoto, attributed point cloud and web viewer of a thermal
object, checked against the synthetic survey's analytic temperature field."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tifffile

from addon.delivery.pointcloud import read_ply
from addon.formats.gltf import read_glb_temperatures
from helpers.blender_scene import import_survey
from helpers.synthetic_thermal import write_survey

pytestmark = pytest.mark.blender  # operators


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("deliver")
    return write_survey(str(out), n_views=12, width=192, height=160, supersample=2, seed=1,
                        ground=False)


@pytest.fixture()
def thermal(blank, survey, tmp_path):
    bpy = blank
    mesh, coll = import_survey(bpy, survey)
    assert bpy.ops.thermal3d.project(survey=coll, image_dir=survey["colmap_celsius"],
                                     output_dir=str(tmp_path / "job")) == {"FINISHED"}
    obj = bpy.data.objects[mesh.name + " thermal"]
    bpy.context.view_layer.objects.active = obj
    return bpy, obj


def test_orthophoto_of_selected_facade(thermal, survey, tmp_path):
    bpy, obj = thermal
    scene = survey["scene"]
    sel = scene.side == 0                        # the -y facade
    obj.data.polygons.foreach_set("select", sel)
    path = tmp_path / "facade.tif"
    assert bpy.ops.thermal3d.export_orthophoto(filepath=str(path), pixel_mm=50.0,
                                               max_depth=0.3) == {"FINISHED"}
    T = tifffile.imread(str(path))
    meta = json.loads(tifffile.TiffFile(str(path)).pages[0].description)
    g = meta["grid"]
    assert meta["units"] == "degC" and meta["pixel_size_m"] == pytest.approx(0.05)
    rows, cols = np.nonzero(np.isfinite(T))
    assert len(rows) > 0.6 * T.size
    P = (np.array(g["corner_world"]) + (cols[:, None] + 0.5) * g["col_step_world"]
         + (rows[:, None] + 0.5) * g["row_step_world"])
    # pixel centres lie on the facade plane y = min(y), facing -y
    assert np.allclose(P[:, 1], scene.vertices[scene.faces[sel]][..., 1].mean(), atol=0.05)
    truth = scene.temperature(P)
    err = np.abs(T[rows, cols] - truth)
    assert np.median(err) < 0.1, np.median(err)
    assert (tmp_path / "facade.png").exists()
    # never overwrites
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.thermal3d.export_orthophoto(filepath=str(path))
    assert path.read_bytes() == before


def test_point_cloud_at_vertices(thermal, survey, tmp_path):
    bpy, obj = thermal
    scene = survey["scene"]
    path = tmp_path / "points.ply"
    assert bpy.ops.thermal3d.export_points(filepath=str(path)) == {"FINISHED"}
    xyz, props, header = read_ply(str(path))
    assert {"temperature", "views", "spread"} <= set(props)
    assert len(xyz) == len(obj.data.vertices)     # the atlas splits vertices at seams
    ok = np.isfinite(props["temperature"])
    assert ok.mean() > 0.7 and (props["views"][ok] >= 1).all()   # the base is unseen
    truth = scene.temperature(xyz[ok].astype(np.float64))
    assert np.median(np.abs(props["temperature"][ok] - truth)) < 0.15


def test_web_viewer_and_glb(thermal, tmp_path):
    bpy, obj = thermal
    path = tmp_path / "site" / "viewer.html"
    path.parent.mkdir()
    for o in bpy.context.view_layer.objects:            # as a user would have it:
        o.select_set(o == obj)                           # the thermal object selected
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.thermal3d.export_viewer(filepath=str(path)) == {"FINISHED"}
    html = path.read_text(encoding="utf-8")
    assert "<html" in html.lower() and len(html) > 500_000     # three.js and the GLB inline
    T, meta = read_glb_temperatures((tmp_path / "site" / "viewer.glb").read_bytes())
    import importlib

    ts = importlib.import_module("bl_ext.user_default.thermal3d.operators.thermal_scene")
    want = ts.texture_of(obj)
    f = np.isfinite(want)
    assert np.array_equal(np.isfinite(T), f)
    assert np.max(np.abs(T[f] - want[f])) <= 0.0006
    assert [o.name for o in bpy.context.view_layer.objects if o.select_get()] == [obj.name]
    assert bpy.context.view_layer.objects.active == obj   # the selection given back
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.thermal3d.export_viewer(filepath=str(path))


def test_file_export_offers_the_thermal_deliverables(thermal, tmp_path):
    """File > Export > Thermal 3D: the thermal glTF (the batch's model.glb, temperatures
    recoverable), orthophoto, point cloud and web viewer."""
    from helpers.recording_layout import FakePanel

    bpy, obj = thermal
    menus = [f for f in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()
             if getattr(f, "__name__", "") == "menu_export"]
    assert len(menus) == 1
    top = FakePanel()
    menus[0](top, bpy.context)
    assert top.layout.log == [("menu", "TOPBAR_MT_thermal3d_export", None)]
    sub = FakePanel()
    bpy.types.TOPBAR_MT_thermal3d_export.draw(sub, bpy.context)
    assert sub.layout.operators() == ["thermal3d.export_glb", "thermal3d.export_orthophoto",
                                      "thermal3d.export_points", "thermal3d.export_viewer"]
    glb = tmp_path / "model.glb"
    assert bpy.ops.thermal3d.export_glb(filepath=str(glb)) == {"FINISHED"}
    T, meta = read_glb_temperatures(glb.read_bytes())
    import importlib

    ts = importlib.import_module("bl_ext.user_default.thermal3d.operators.thermal_scene")
    want = ts.texture_of(obj)
    f = np.isfinite(want)
    assert np.array_equal(np.isfinite(T), f) and np.max(np.abs(T[f] - want[f])) <= 0.0006
    before = glb.read_bytes()
    with pytest.raises(RuntimeError, match="already exists. Tick Overwrite"):
        bpy.ops.thermal3d.export_glb(filepath=str(glb))
    assert glb.read_bytes() == before
    assert bpy.ops.thermal3d.export_glb(filepath=str(glb), overwrite=True) == {"FINISHED"}


def _glb_parts(data: bytes):
    """(gltf, metadata, thermal material, base-colour RGB, legend RGBA) of a GLB."""
    from addon.formats.gltf import glb_image_bytes, glb_metadata, parse_glb
    from addon.formats.png import decode_png

    gltf, blob = parse_glb(data)
    meta = glb_metadata(gltf)
    mat = gltf["materials"][meta["material"]]
    tex = mat["pbrMetallicRoughness"]["baseColorTexture"]["index"]
    assert tex == meta["display"]["baseColorTexture"]
    colour = decode_png(glb_image_bytes(gltf, blob, gltf["textures"][tex]["source"]))
    legend = decode_png(glb_image_bytes(gltf, blob, meta["legend"]["image"]))
    return gltf, meta, mat, colour[..., :3], legend


def _without_indices(meta):
    out = json.loads(json.dumps(meta))
    out.pop("material")
    out["temperature"].pop("texture"), out["temperature"].pop("image")
    out["legend"].pop("image"), out["display"].pop("baseColorTexture")
    return out


def test_blender_own_gltf_export_is_the_deliverable(thermal, tmp_path):
    """File > Export > glTF 2.0 (Blender's own exporter, its defaults) on the thermal object
    writes what Export Thermal glTF writes: the palette texture of the current display range
    and palette (unlit), the temperature data texture, the legend and asset.extras."""
    import importlib

    from addon.display.palettes import colorize

    bpy, obj = thermal
    s = bpy.context.scene.thermal3d_display
    lo, hi = s.range_min + 1.0, s.range_max - 2.0   # the display changed after projecting
    s.range_min, s.range_max, s.palette = lo, hi, "rainbow"
    for o in bpy.context.view_layer.objects:
        o.select_set(o == obj)
    bpy.context.view_layer.objects.active = obj
    ours, own = tmp_path / "thermal.glb", tmp_path / "own.glb"
    assert bpy.ops.thermal3d.export_glb(filepath=str(ours)) == {"FINISHED"}
    assert bpy.ops.export_scene.gltf(filepath=str(own), export_format="GLB",
                                     use_selection=True) == {"FINISHED"}
    g1, m1, mat1, c1, l1 = _glb_parts(ours.read_bytes())
    g2, m2, mat2, c2, l2 = _glb_parts(own.read_bytes())
    assert _without_indices(m2) == _without_indices(m1)
    assert np.allclose(m2["display"]["range_degC"], [lo, hi])
    assert m2["display"]["palette"] == "rainbow"
    ts = importlib.import_module("bl_ext.user_default.thermal3d.operators.thermal_scene")
    T = ts.texture_of(obj)
    assert np.array_equal(c2, colorize(T, lo, hi, "rainbow")) and np.array_equal(c2, c1)
    assert np.array_equal(l2, l1)
    T1, _ = read_glb_temperatures(ours.read_bytes())
    T2, _ = read_glb_temperatures(own.read_bytes())
    assert np.array_equal(np.isnan(T1), np.isnan(T2)) and np.array_equal(
        T1[np.isfinite(T1)], T2[np.isfinite(T2)])
    for g, mat in ((g1, mat1), (g2, mat2)):
        assert "KHR_materials_unlit" in mat["extensions"] and "emissiveTexture" not in mat
        assert "KHR_materials_unlit" in g["extensionsUsed"]
        assert mat["extras"]["thermal3d"]["metadata"] == "asset.extras.thermal3d"
    # no stray baked image: the palette, the data texture and the legend
    assert len(g2["images"]) == len(g1["images"]) == 3
    # other materials are left alone
    plain = bpy.data.materials.new("plain")
    cube = bpy.data.objects.new("cube", bpy.data.meshes.new("cube"))
    bpy.context.scene.collection.objects.link(cube)
    cube.data.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    cube.data.materials.append(plain)
    for o in bpy.context.view_layer.objects:
        o.select_set(o == cube)
    other = tmp_path / "other.glb"
    assert bpy.ops.export_scene.gltf(filepath=str(other), export_format="GLB",
                                     use_selection=True) == {"FINISHED"}
    from addon.formats.gltf import parse_glb

    g3, _ = parse_glb(other.read_bytes())
    assert "thermal3d" not in (g3["asset"].get("extras") or {})
    assert "extensions" not in g3["materials"][0]
