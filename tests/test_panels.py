"""Panels' draw() against a recording layout in background mode."""

from __future__ import annotations

import pytest

from helpers import surveys, synthetic
from helpers.recording_layout import FakePanel


def test_survey_panel_offers_import_and_lists_surveys(blank, tmp_path):
    bpy = blank
    panel_cls = bpy.types.THERMAL3D_PT_survey
    assert panel_cls.bl_category == "Thermal" and panel_cls.bl_space_type == "VIEW_3D"
    empty = FakePanel()
    panel_cls.draw(empty, bpy.context)
    ops = empty.layout.operators()
    for op in ("thermal3d.import_colmap", "thermal3d.import_bundler", "thermal3d.import_mesh",
               "thermal3d.set_scene_camera"):
        assert op in ops
    assert any("No survey" in t for t in empty.layout.labels())

    net = surveys.pinhole_network()
    synthetic.write_colmap(net, str(tmp_path / "site" / "sparse" / "0"))
    bpy.ops.thermal3d.import_colmap(directory=str(tmp_path / "site"))
    cam = bpy.data.objects[net.views[0].stem]
    bpy.context.view_layer.objects.active = cam
    full = FakePanel()
    panel_cls.draw(full, bpy.context)
    labels = full.layout.labels()
    assert "Survey site" in labels
    assert "9 cameras · colmap-bin" in labels
    assert net.views[0].name in labels and "PINHOLE · 640 x 512 px" in labels


def test_display_settings_drive_the_material_live(blank, tmp_path):
    """Changing palette or range in Thermal > Display rewrites the material's Map Range and
    Color Ramp nodes at once (no re-bake)."""
    import numpy as np

    from addon.display.palettes import palette_lut

    bpy = blank
    import sys

    ext_name = next(n for n in sys.modules if n.endswith("thermal3d.operators.thermal_scene"))
    ts = sys.modules[ext_name]
    img = ts.float_image("T", np.full((4, 4), 20.0, np.float32))
    mat = ts.thermal_material(img, 10.0, 30.0)
    ts.sync_display(bpy.context.scene, mat, 10.0, 30.0)
    s = bpy.context.scene.thermal3d_display
    assert (s.range_min, s.range_max) == (10.0, 30.0)
    s.range_min = 12.5
    s.range_max = 27.25
    rng = mat.node_tree.nodes["Range"]
    assert rng.inputs["From Min"].default_value == 12.5
    assert rng.inputs["From Max"].default_value == 27.25
    s.reverse = True
    lut_img = mat.node_tree.nodes["Palette"].image
    px = np.empty(256 * 4, np.float32)
    lut_img.pixels.foreach_get(px)
    # reversed: the hot end comes first; the image holds the 256 sRGB bytes of the palette
    assert np.array_equal(np.round(px.reshape(256, 4)[:, :3] * 255).astype(np.uint8),
                          palette_lut("iron", 256, reverse=True))
    assert lut_img.packed_file is not None  # saved with the .blend
    # a locked range survives a new texture
    s.lock = True
    mat2 = ts.thermal_material(img, 0.0, 5.0)
    assert ts.sync_display(bpy.context.scene, mat2, 0.0, 5.0) == (12.5, 27.25)
    assert mat2.node_tree.nodes["Range"].inputs["From Min"].default_value == 12.5
    # the panel exposes the settings
    panel = FakePanel()
    bpy.types.THERMAL3D_PT_display.draw(panel, bpy.context)
    props = [e[2] for e in panel.layout.log if e[0] == "prop"]
    assert {"palette", "reverse", "range_min_K", "range_max_K", "lock"} <= set(props)


def test_viewport_colorbar_spec_and_background_guard(blank):
    """The overlay draws what colorbar_geometry computes from the Display settings; in
    background mode no draw handler is registered."""
    import sys

    import numpy as np

    from addon.display.palettes import palette_lut

    bpy = blank
    ov = sys.modules[next(n for n in sys.modules if n.endswith("thermal3d.panels.overlay"))]
    ts = sys.modules[next(n for n in sys.modules
                          if n.endswith("thermal3d.operators.thermal_scene"))]
    assert bpy.app.background and ov._handle is None
    assert ov.overlay_spec(bpy.context.scene, 800, 600) is None  # no thermal material yet
    img = ts.float_image("T", np.full((4, 4), 20.0, np.float32))
    ts.sync_display(bpy.context.scene, ts.thermal_material(img, 10.0, 30.0), 10.0, 30.0)
    units = bpy.context.scene.unit_settings
    units.system, units.temperature_unit = "METRIC", "CELSIUS"
    spec = ov.overlay_spec(bpy.context.scene, 800, 600)
    assert spec["orientation"] == "vertical" and spec["texts"][0] == "10"
    assert spec["title_text"] == "°C"
    # the labels follow the scene's temperature unit; the bar is the same
    units.temperature_unit = "KELVIN"
    k = ov.overlay_spec(bpy.context.scene, 800, 600)
    assert k["title_text"] == "K" and k["texts"][0] == "285" and k["bar"] == spec["bar"]
    units.system, units.temperature_unit = "IMPERIAL", "FAHRENHEIT"
    f = ov.overlay_spec(bpy.context.scene, 800, 600)
    assert f["title_text"] == "°F" and f["texts"][0] == "50" and f["texts"][-1] == "80"
    x0, y0, x1, y1 = spec["bar"]
    assert 0 < x0 < x1 <= 800 and 0 < y0 < y1 <= 600
    np.testing.assert_allclose(spec["colors"][-1], palette_lut("iron", 64)[-1] / 255.0)
    bpy.context.scene.thermal3d_display.show_colorbar = False
    assert ov.overlay_spec(bpy.context.scene, 800, 600) is None


def test_all_panels_draw_and_expose_their_settings(blank):
    """Every Thermal panel draws in background mode against a recording layout."""
    bpy = blank
    seen = {}
    for name in ("THERMAL3D_PT_survey", "THERMAL3D_PT_display", "THERMAL3D_PT_radiometry",
                 "THERMAL3D_PT_inspect"):
        cls = getattr(bpy.types, name)
        assert cls.bl_category == "Thermal"
        p = FakePanel()
        cls.draw(p, bpy.context)
        seen[name] = p.layout.log
    rad = {e[2] for e in seen["THERMAL3D_PT_radiometry"] if e[0] == "prop"}
    assert {"model", "emissivity", "reflected_K", "image_emissivity", "view_angle"} <= rad
    ops = {e[1] for e in seen["THERMAL3D_PT_radiometry"] if e[0] == "operator"}
    assert {"thermal3d.correction_apply", "thermal3d.correction_revert"} <= ops
    assert any(e[0] == "template_list" for e in seen["THERMAL3D_PT_inspect"])
    inspect_ops = {e[1] for e in seen["THERMAL3D_PT_inspect"] if e[0] == "operator"}
    assert {"thermal3d.export_orthophoto", "thermal3d.export_points",
            "thermal3d.export_viewer", "thermal3d.validation_report"} <= inspect_ops
    # every operator has a description (tooltip) and a label (F3 search)
    for op in ("import_colmap", "import_bundler", "import_metashape", "import_mesh",
               "set_scene_camera", "project",
               "project_interactive", "roi_add", "roi_remove", "roi_export",
               "correction_apply", "correction_revert", "material_emissivity_sync",
               "measure_point", "probe", "profile", "set_range", "export_legend",
               "mask_preview", "range_save", "range_load", "export_orthophoto",
               "export_points", "export_viewer", "derive_rig_cameras", "validation_report"):
        rna = getattr(bpy.ops.thermal3d, op).get_rna_type()
        assert rna.name and rna.description, op


def test_isotherm_and_out_of_range_nodes_follow_the_settings(blank):
    import sys

    import numpy as np

    bpy = blank
    ts = sys.modules[next(n for n in sys.modules
                          if n.endswith("thermal3d.operators.thermal_scene"))]
    img = ts.float_image("T", np.full((4, 4), 20.0, np.float32))
    mat = ts.thermal_material(img, 10.0, 30.0)
    ts.sync_display(bpy.context.scene, mat, 10.0, 30.0)
    n = mat.node_tree.nodes
    assert n["Band 1 on"].inputs[1].default_value == 0.0  # off by default
    assert n["Alarm 1 on"].inputs[1].default_value == 0.0
    assert n["Below on"].inputs[1].default_value == 0.0
    s = bpy.context.scene.thermal3d_display
    assert bpy.ops.thermal3d.isotherm_add() == {"FINISHED"}
    assert s.use_isotherms
    s.isotherms[0].low, s.isotherms[0].high = 18.0, 21.5
    s.use_below = True
    s.range_min = 12.0
    assert n["Band 1 on"].inputs[1].default_value == 1.0
    assert (n["Band 1 low"].inputs[1].default_value,
            n["Band 1 high"].inputs[1].default_value) == (18.0, 21.5)
    assert n["Isotherm rest"].outputs[0].default_value == 1.0      # the rest grey
    assert n["Below on"].inputs[1].default_value == 1.0
    assert n["Below test"].inputs[1].default_value == 12.0
    # the chain really reaches the emission shader
    emit = next(x for x in n if x.type == "EMISSION")
    assert emit.inputs["Color"].links[0].from_node.name == "No data"
    nodata = emit.inputs["Color"].links[0].from_node
    assert nodata.inputs[0].links[0].from_socket.name == "Alpha"
    last = [i for i in nodata.inputs if i.type == "RGBA"][1].links[0].from_node
    assert last.name == "Alarm 4 colour"


def test_range_lock_file_across_sessions_and_material_list(blank, tmp_path):
    """Save Range writes palette and range; Load Range in another (fresh) file applies and
    locks them. List Materials gives each source material its own emissivity entry."""
    import sys

    import numpy as np

    bpy = blank
    ts = sys.modules[next(n for n in sys.modules
                          if n.endswith("thermal3d.operators.thermal_scene"))]
    s = bpy.context.scene.thermal3d_display
    s.palette, s.reverse, s.range_min, s.range_max = "viridis", True, 3.5, 17.25
    path = tmp_path / "range.json"
    assert bpy.ops.thermal3d.range_save(filepath=str(path)) == {"FINISHED"}
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    img = ts.float_image("T", np.full((4, 4), 20.0, np.float32))
    mat = ts.thermal_material(img, 0.0, 40.0)
    ts.sync_display(bpy.context.scene, mat, 0.0, 40.0)
    assert bpy.ops.thermal3d.range_load(filepath=str(path)) == {"FINISHED"}
    s = bpy.context.scene.thermal3d_display
    assert (s.palette, s.reverse, s.range_min, s.range_max, s.lock) == \
        ("viridis", True, 3.5, 17.25, True)
    assert mat.node_tree.nodes["Range"].inputs["From Max"].default_value == 17.25
    me = bpy.data.meshes.new("wall")
    for name in ("Brick", "Glass"):
        me.materials.append(bpy.data.materials.new(name))
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("wall", me))
    assert bpy.ops.thermal3d.material_emissivity_sync() == {"FINISHED"}
    rs = bpy.context.scene.thermal3d_radiometry
    assert sorted(e.material for e in rs.materials) == ["Brick", "Glass"]
    rs.materials[0].preset = "red brick"
    assert rs.materials[0].emissivity == pytest.approx(0.90)


def test_every_setting_has_a_tooltip_and_every_operator_its_own_label(blank):
    """What a user hovers over says what it is (hidden file-browser filters aside), and F3
    search never shows two entries with the same name."""
    bpy = blank
    missing, labels = [], {}

    def visible(props, owner):
        for p in props:
            if p.identifier == "rna_type" or p.is_hidden or p.identifier.startswith("filter_"):
                continue
            if p.identifier in ("filepath", "directory", "files", "filename"):
                continue                       # the file browser's own fields
            if not p.description.strip():
                missing.append(f"{owner}.{p.identifier}")

    for name in dir(bpy.ops.thermal3d):
        rna = getattr(bpy.ops.thermal3d, name).get_rna_type()
        labels.setdefault(rna.name, []).append(name)
        visible(rna.properties, f"thermal3d.{name}")
    groups = {p.fixed_type.identifier: p.fixed_type for p in bpy.types.Scene.bl_rna.properties
              if p.identifier.startswith("thermal3d") and p.type == "POINTER"}
    seen = set()
    while groups:
        ident, rna = groups.popitem()
        seen.add(ident)
        visible(rna.properties, ident)
        for p in rna.properties:
            if p.type in ("POINTER", "COLLECTION") and p.fixed_type.identifier.startswith(
                    "Thermal3D") and p.fixed_type.identifier not in seen:
                groups[p.fixed_type.identifier] = p.fixed_type
    assert len(seen) >= 3 and len(labels) >= 20
    assert missing == []
    assert {k: v for k, v in labels.items() if len(v) > 1} == {}
