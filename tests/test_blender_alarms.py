"""Isotherm bands and building-audit alarms in Blender: the Display settings' lists and their
operators, the material's nodes following them live, an earlier version's single isotherm
migrated into the first band, Compute Alarm Areas and the regions' statistics on a 2 m x 3 m
plane whose band areas are analytic, the legend's units."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from addon.display.colorbar import legend_image
from addon.display.palettes import IsothermBand
from addon.inspection import alarms as A
from addon.texturing import atlas as atlas_mod
from helpers.recording_layout import FakePanel


def _module(ext, name):
    return importlib.import_module(f"{ext.__name__}.{name}")


def _material(bpy, ext, lo=10.0, hi=30.0):
    ts = _module(ext, "operators.thermal_scene")
    img = ts.float_image("T", np.full((4, 4), 20.0, np.float32))
    mat = ts.thermal_material(img, lo, hi)
    ts.sync_display(bpy.context.scene, mat, lo, hi)
    return mat


def _plane_object(bpy, ext):
    """A thermal texture object of the 2 m x 3 m plane (x across, y up), T = 10 + 5 x °C."""
    ts = _module(ext, "operators.thermal_scene")
    V = np.array([[0, 0, 0], [2, 0, 0], [2, 3, 0], [0, 3, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    at = atlas_mod.unwrap(V, F, texel_size=0.01)
    surf = atlas_mod.rasterize(at)
    img = np.full((at.height, at.width), np.nan, np.float32)
    img[surf.rows, surf.cols] = 10.0 + 5.0 * surf.xyz[:, 0]
    obj = ts.build_thermal_object(at, "plane thermal", bpy.context.scene.collection)
    mat = ts.thermal_material(ts.float_image("plane T", img), 10.0, 20.0)
    obj.data.materials.append(mat)
    ts.sync_display(bpy.context.scene, mat, 10.0, 20.0)
    return obj, mat


def test_band_list_operators_and_live_nodes(blank, ext):
    bpy = blank
    mat = _material(bpy, ext)
    n = mat.node_tree.nodes
    s = bpy.context.scene.thermal3d_display
    for _ in range(3):
        assert bpy.ops.thermal3d.isotherm_add() == {"FINISHED"}
    assert [b.name for b in s.isotherms] == ["Band 1", "Band 2", "Band 3"]
    assert s.use_isotherms and s.isotherms_index == 2
    assert [(b.low, b.high) for b in s.isotherms] == [(15, 20), (20, 25), (25, 30)]
    s.isotherms[1].kind = "ABOVE"
    s.isotherms[2].kind = "BELOW"
    s.isotherms[2].high = 12.5
    s.isotherms[0].color = (1.0, 0.0, 0.0)
    assert [n[f"Band {k} on"].inputs[1].default_value for k in range(1, 5)] == [1, 1, 1, 0]
    assert (n["Band 2 low"].inputs[1].default_value, n["Band 2 high"].inputs[1].default_value) \
        == (20.0, pytest.approx(1e30, rel=1e-6))
    assert n["Band 3 low"].inputs[1].default_value == pytest.approx(-1e30, rel=1e-6)
    assert n["Band 3 high"].inputs[1].default_value == 12.5
    red = [i for i in n["Band 1 colour"].inputs if i.type == "RGBA"][1].default_value
    assert tuple(red) == pytest.approx((1, 0, 0, 1))
    # a hidden band, then Isotherms off: their chains off
    s.isotherms[1].enabled = False             # the shown bands take the chains in order
    assert n["Band 2 high"].inputs[1].default_value == 12.5
    assert n["Band 3 on"].inputs[1].default_value == 0.0
    s.use_isotherms = False
    assert all(n[f"Band {k} on"].inputs[1].default_value == 0 for k in range(1, 9))
    s.use_isotherms = True
    # move: the order is the drawing order
    s.isotherms_index = 2
    assert bpy.ops.thermal3d.display_item_move(which="isotherms", direction="UP") == {
        "FINISHED"}
    assert [b.name for b in s.isotherms] == ["Band 1", "Band 3", "Band 2"]
    assert n["Band 2 high"].inputs[1].default_value == 12.5
    assert bpy.ops.thermal3d.display_item_remove(which="isotherms") == {"FINISHED"}
    assert [b.name for b in s.isotherms] == ["Band 1", "Band 2"]
    for _ in range(6):
        bpy.ops.thermal3d.isotherm_add()
    assert len(s.isotherms) == 8
    with pytest.raises(RuntimeError, match="at most 8"):
        bpy.ops.thermal3d.isotherm_add()
    rules = A.ColourRules.from_json(mat["thermal3d_rules"])
    assert len(rules.bands) == 7 and rules.bands[0].colour == (255, 0, 0)   # one hidden


def test_alarms_in_the_material_and_the_panel(blank, ext):
    bpy = blank
    mat = _material(bpy, ext)
    n = mat.node_tree.nodes
    s = bpy.context.scene.thermal3d_display
    assert bpy.ops.thermal3d.alarm_add(kind="DEWPOINT") == {"FINISHED"}
    assert bpy.ops.thermal3d.alarm_add(kind="FRSI") == {"FINISHED"}
    dew, fr = s.alarms
    assert (dew.name, fr.name) == ("Dew point", "f_Rsi")
    assert n["Alarm 1 high"].inputs[1].default_value == pytest.approx(9.255, abs=1e-3)
    dew.margin_preset = "MOULD"
    assert dew.margin == 3.0
    assert n["Alarm 1 high"].inputs[1].default_value == pytest.approx(12.255, abs=1e-3)
    assert n["Alarm 2 high"].inputs[1].default_value == pytest.approx(12.5, abs=1e-4)
    fr.outside_C = 20.0                                    # refused: equal temperatures
    assert n["Alarm 2 on"].inputs[1].default_value == 0.0
    s.alarms_index = 1
    p = FakePanel()
    bpy.types.THERMAL3D_PT_display.draw(p, bpy.context)
    assert any("different inside and outside" in t for t in p.layout.labels())
    ops = p.layout.operators()
    assert {"thermal3d.isotherm_add", "thermal3d.alarm_add", "thermal3d.display_item_remove",
            "thermal3d.display_item_move", "thermal3d.alarm_areas"} <= set(ops)
    lists = [e for e in p.layout.log if e[0] == "template_list"]
    assert {e[1] for e in lists} == {"THERMAL3D_UL_isotherms", "THERMAL3D_UL_alarms"}
    fr.outside_C = 0.0                                     # f = 0.7 at 14 °C; only 20 K
    assert n["Alarm 2 on"].inputs[1].default_value == 1.0
    assert n["Alarm 2 high"].inputs[1].default_value == pytest.approx(14.0, abs=1e-4)
    s.alarms_index = 0
    p = FakePanel()
    bpy.types.THERMAL3D_PT_display.draw(p, bpy.context)
    assert any("Dew point 9.3 °C" in t and "12.6 °C" in t for t in p.layout.labels())


def test_an_earlier_versions_isotherm_becomes_the_first_band(blank, ext, tmp_path):
    """A .blend of an earlier version: its single isotherm (stored as the raw properties of
    the settings) becomes band 1 on load; its material, with the old rule nodes, gets this
    version's chains."""
    bpy = blank
    mat = _material(bpy, ext)
    ts = _module(ext, "operators.thermal_scene")
    nt = mat.node_tree
    # the material of an earlier version: rules without bands or alarms
    for node in [x for x in nt.nodes if x.name.startswith(ts.RULE_PREFIXES)
                 or x.name == "Palette grey"]:
        nt.nodes.remove(node)
    old = nt.nodes.new("ShaderNodeMath")
    old.name = "Below test"
    nt.links.new(nt.nodes["Palette"].outputs["Color"],
                 [i for i in nt.nodes["No data"].inputs if i.type == "RGBA"][1])
    s = bpy.context.scene.thermal3d_display
    s["use_isotherm"] = True
    s["isotherm_min"], s["isotherm_max"] = 21.0, 18.0
    s["isotherm_color"] = [1.0, 0.5, 0.0]
    mat.use_fake_user = True                    # (no object uses it here)
    path, name = str(tmp_path / "old.blend"), mat.name
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    s = bpy.context.scene.thermal3d_display
    assert [(b.name, b.kind, b.low, b.high) for b in s.isotherms] == [
        ("Isotherm", "BETWEEN", 18.0, 21.0)]
    assert tuple(s.isotherms[0].color) == pytest.approx((1.0, 0.5, 0.0))
    assert s.use_isotherms and s.get("use_isotherm") is None
    assert s.get("isotherm_min") is None and s.get("isotherm_color") is None
    n = bpy.data.materials[name].node_tree.nodes
    assert n["Band 1 on"].inputs[1].default_value == 1.0
    assert n["Band 1 low"].inputs[1].default_value == 18.0 and "Palette grey" in n
    last = [i for i in n["No data"].inputs if i.type == "RGBA"][1].links[0].from_node
    assert last.name == "Alarm 4 colour"
    # nothing to migrate a second time
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=path)
    assert len(bpy.context.scene.thermal3d_display.isotherms) == 1


def test_compute_alarm_areas_and_region_statistics(blank, ext):
    bpy = blank
    obj, mat = _plane_object(bpy, ext)
    s = bpy.context.scene.thermal3d_display
    bpy.ops.thermal3d.isotherm_add()
    s.isotherms[0].low, s.isotherms[0].high = 12.0, 16.0            # x 0.4..1.2: 2.4 m²
    bpy.ops.thermal3d.isotherm_add()
    s.isotherms[1].kind = "ABOVE"
    s.isotherms[1].low = 18.0                                       # x >= 1.6: 1.2 m²
    bpy.ops.thermal3d.alarm_add(kind="FRSI")                        # T < 12.5: 1.5 m²
    bpy.ops.thermal3d.alarm_add(kind="DEWPOINT")
    s.alarms[1].humidity = 65.0                                     # T <= 13.22: 1.93 m²
    bpy.ops.thermal3d.alarm_add(kind="FRSI")
    s.alarms[2].outside_C = s.alarms[2].inside_C                    # refused: no area
    assert np.isnan(s.isotherms[0].area_m2)
    assert bpy.ops.thermal3d.alarm_areas() == {"FINISHED"}
    assert s.areas_seen_m2 == pytest.approx(6.0, rel=1e-6)
    tol = 0.09                                                      # 3 texel columns
    assert s.isotherms[0].area_m2 == pytest.approx(2.4, abs=tol)
    assert s.isotherms[0].share == pytest.approx(0.4, abs=tol / 6)
    assert s.isotherms[1].area_m2 == pytest.approx(1.2, abs=tol)
    assert s.alarms[0].area_m2 == pytest.approx(1.5, abs=tol)
    xd = (A.dew_point(20, 65) - 10) / 5
    assert s.alarms[1].area_m2 == pytest.approx(3 * xd, abs=tol)
    assert np.isnan(s.alarms[2].area_m2)
    s.isotherms_index = 0
    p = FakePanel()
    bpy.types.THERMAL3D_PT_display.draw(p, bpy.context)
    assert any(t.startswith("2.4") and "m²" in t and "%" in t for t in p.layout.labels())
    s.isotherms[0].high = 17.0                                      # the area is stale now
    p = FakePanel()
    bpy.types.THERMAL3D_PT_display.draw(p, bpy.context)
    assert any("compute again" in t for t in p.layout.labels())
    # a region: the lower triangle; its band and alarm areas
    me = obj.data
    me.polygons.foreach_set("select", np.array([True, False]))
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.thermal3d.roi_add(source="SELECTED", name="lower") == {"FINISHED"}
    r = bpy.context.scene.thermal3d_regions[-1]
    import json

    st = json.loads(r.stats_json)
    # triangle (0,0)-(2,0)-(2,3): height 1.5 x; 12..17 °C is x in [0.4, 1.4]: 1.35 m²
    assert st["isotherms"]["Band 1"]["area_m2"] == pytest.approx(1.35, abs=0.05)
    assert st["isotherms"]["Band 1"]["share"] == pytest.approx(0.45, abs=0.02)
    assert st["alarms"]["f_Rsi"]["area_m2"] == pytest.approx(0.1875, abs=0.02)
    assert set(st["alarms"]) == {"f_Rsi", "Dew point"}     # the refused one has none
    p = FakePanel()
    bpy.types.THERMAL3D_PT_inspect.draw(p, bpy.context)
    assert any(t.startswith("Band 1: 1.3") for t in p.layout.labels())


@pytest.mark.parametrize("system,unit,key", [("METRIC", "CELSIUS", "C"),
                                             ("METRIC", "KELVIN", "K"),
                                             ("IMPERIAL", "FAHRENHEIT", "F")])
def test_legend_follows_the_scene_unit(blank, ext, tmp_path, system, unit, key):
    import cv2

    bpy = blank
    _material(bpy, ext)
    sc = bpy.context.scene
    sc.unit_settings.system, sc.unit_settings.temperature_unit = system, unit
    s = sc.thermal3d_display
    bpy.ops.thermal3d.isotherm_add()
    path = tmp_path / f"legend_{key}.png"
    assert bpy.ops.thermal3d.export_legend(filepath=str(path), width=120, height=400) == {
        "FINISHED"}
    got = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), cv2.COLOR_BGRA2RGBA)
    band = IsothermBand("between", 15.0, 20.0, (0, 255, 255), "Band 1")
    want = legend_image(s.range_min, s.range_max, s.palette, 120, 400, units=key,
                        bands=[band], rest="grey")
    assert np.array_equal(got, want)
    # a unit chosen for the export
    other = tmp_path / "legend_F.png"
    bpy.ops.thermal3d.export_legend(filepath=str(other), width=120, height=400, units="F",
                                    overwrite=True)
    got = cv2.cvtColor(cv2.imread(str(other), cv2.IMREAD_UNCHANGED), cv2.COLOR_BGRA2RGBA)
    assert np.array_equal(got, legend_image(s.range_min, s.range_max, s.palette, 120, 400,
                                            units="F", bands=[band], rest="grey"))
