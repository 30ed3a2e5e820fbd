"""Temperatures in the scene's temperature unit (issue 18): every absolute temperature stored in
°C has a kelvin companion with unit='TEMPERATURE' that reads and writes it (and so runs its
update); temperature differences have none; the panels and the operators' dialogs draw the
companion where the scene has a unit system and the °C property where it has none."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from helpers.recording_layout import FakePanel

#: (struct, °C property, companion) of the scene's settings
SCENE_TEMPERATURES = [
    ("Thermal3DDisplaySettings", "range_min", "range_min_K"),
    ("Thermal3DDisplaySettings", "range_max", "range_max_K"),
    ("Thermal3DIsothermBand", "low", "low_K"),
    ("Thermal3DIsothermBand", "high", "high_K"),
    ("Thermal3DAlarm", "air_C", "air_K"),
    ("Thermal3DAlarm", "inside_C", "inside_K"),
    ("Thermal3DAlarm", "outside_C", "outside_K"),
    ("Thermal3DRegion", "mean", "mean_K"),
    ("Thermal3DRegion", "median", "median_K"),
    ("Thermal3DRegion", "min", "min_K"),
    ("Thermal3DRegion", "max", "max_K"),
    ("Thermal3DRadiometrySettings", "reflected_C", "reflected_K"),
    ("Thermal3DRadiometrySettings", "image_reflected_C", "image_reflected_K"),
    ("Thermal3DRadiometrySettings", "atmosphere_C", "atmosphere_K"),
]
#: (operator, °C property, companion) of the operators' own settings
OPERATOR_TEMPERATURES = [
    ("roi_add", "low", "low_K"), ("roi_add", "high", "high_K"),
    ("roi_add", "above", "above_K"), ("roi_add", "below", "below_K"),
    ("project", "valid_min", "valid_min_K"), ("project", "valid_max", "valid_max_K"),
    ("project_interactive", "valid_min", "valid_min_K"),
    ("project_interactive", "valid_max", "valid_max_K"),
]
#: the unit settings tried: (system, temperature_unit)
UNITS = [("METRIC", "CELSIUS"), ("METRIC", "KELVIN"), ("IMPERIAL", "FAHRENHEIT")]


def _module(ext, name):
    return importlib.import_module(f"{ext.__name__}.{name}")


def _set_units(scene, system, unit):
    scene.unit_settings.system = system
    scene.unit_settings.temperature_unit = unit  # FAHRENHEIT is offered by IMPERIAL only


def _float_props(rna):
    return {p.identifier: p for p in rna.properties if p.type == "FLOAT"}


@pytest.mark.parametrize("system,unit", UNITS)
def test_companions_set_celsius_and_run_its_update(blank, ext, system, unit):
    """Whatever unit the scene shows, a companion reads and takes kelvin, sets the °C value
    and runs the °C property's update: the material's Range node follows."""
    bpy = blank
    ts = _module(ext, "operators.thermal_scene")
    sc = bpy.context.scene
    _set_units(sc, system, unit)
    img = ts.float_image("T", np.full((4, 4), 20.0, np.float32))
    mat = ts.thermal_material(img, 10.0, 30.0)
    ts.sync_display(sc, mat, 10.0, 30.0)
    s = sc.thermal3d_display
    assert s.range_min_K == pytest.approx(283.15, abs=1e-4)
    s.range_min_K = 300.0
    s.range_max_K = 313.15
    assert s.range_min == pytest.approx(26.85, abs=1e-4)
    assert s.range_max == pytest.approx(40.0, abs=1e-4)
    assert s.range_min_K == pytest.approx(300.0, abs=1e-4)
    rng = mat.node_tree.nodes["Range"]
    assert rng.inputs["From Min"].default_value == pytest.approx(26.85, abs=1e-4)
    assert rng.inputs["From Max"].default_value == pytest.approx(40.0, abs=1e-4)
    s.use_isotherms = True
    band = s.isotherms.add()
    band.low_K, band.high_K = 290.15, 295.15
    assert (band.low, band.high) == pytest.approx((17.0, 22.0), abs=1e-4)
    assert mat.node_tree.nodes["Band 1 low"].inputs[1].default_value == pytest.approx(17.0,
                                                                                      abs=1e-4)
    alarm = s.alarms.add()
    alarm.kind = "FRSI"
    alarm.inside_K, alarm.outside_K = 293.15, 268.15
    assert (alarm.inside_C, alarm.outside_C) == pytest.approx((20.0, -5.0), abs=1e-4)
    assert mat.node_tree.nodes["Alarm 1 high"].inputs[1].default_value == pytest.approx(
        12.5, abs=1e-3)

    rs = sc.thermal3d_radiometry
    rs.reflected_K, rs.image_reflected_K, rs.atmosphere_K = 253.15, 300.0, 278.15
    assert (rs.reflected_C, rs.image_reflected_C, rs.atmosphere_C) == \
        pytest.approx((-20.0, 26.85, 5.0), abs=1e-4)
    rs.atmosphere_K = 500.0  # above the °C property's 100 °C: clamped in kelvin
    assert rs.atmosphere_C == pytest.approx(100.0, abs=1e-4)

    r = sc.thermal3d_regions.add()
    r.mean, r.std = 20.0, 1.5
    assert r.mean_K == pytest.approx(293.15, abs=1e-4)
    r.min_K = 273.15
    assert r.min == pytest.approx(0.0, abs=1e-4)
    assert r.std == 1.5 and not hasattr(r, "std_K")  # a difference: 1.5 K, not 274.65


def test_each_companion_is_its_celsius_property_in_kelvin(blank, ext):
    """Name and description without °C (the description saying where it is shown), the limits
    plus 273.15, unit TEMPERATURE; no other Thermal 3D temperature has the unit (a difference
    such as the region's std is in K and stays a plain number)."""
    bpy = blank
    props = _module(ext, "operators.properties")
    pairs = [(getattr(props, s).bl_rna, c, k) for s, c, k in SCENE_TEMPERATURES]
    pairs += [(getattr(bpy.ops.thermal3d, op).get_rna_type(), c, k)
              for op, c, k in OPERATOR_TEMPERATURES]
    for rna, c, k in pairs:
        pc, pk = rna.properties[c], rna.properties[k]
        assert pk.unit == "TEMPERATURE" and pc.unit == "NONE", (rna.identifier, c)
        assert props.kelvin_name(c) == k
        assert "°C" not in pk.name and pk.name == pc.name.replace(" (°C)", "").replace(" °C", "")
        assert pk.description == pc.description.replace(" (°C)", "") + props.UNIT_NOTE
        for lim in ("hard_min", "hard_max", "soft_min", "soft_max"):
            vc, vk = getattr(pc, lim), getattr(pk, lim)
            if abs(vc) < 1e30:  # a limit was given (else ±FLT_MAX)
                assert vk == pytest.approx(vc + 273.15, abs=1e-3), (rna.identifier, c, lim)
            else:
                assert abs(vk) > 1e30, (rna.identifier, c, lim)
    companions = {(rna.identifier, k) for rna, _, k in pairs}
    for name in ("Thermal3DDisplaySettings", "Thermal3DIsothermBand", "Thermal3DAlarm",
                 "Thermal3DRegion", "Thermal3DRadiometrySettings"):
        rna = getattr(props, name).bl_rna
        for ident, p in _float_props(rna).items():
            if p.unit == "TEMPERATURE":
                assert (rna.identifier, ident) in companions
    std = props.Thermal3DRegion.bl_rna.properties["std"]
    assert std.unit == "NONE" and "(K)" in std.name and "°C" not in std.name


def test_operator_companions_read_and_write_the_celsius_keywords(blank):
    """The operators' keywords stay in °C (scripts pass low=, valid_min= in °C); the companion
    the dialog shows reads and writes them in kelvin."""
    bpy = blank
    wm = bpy.context.window_manager
    p = wm.operator_properties_last("thermal3d.roi_add")
    p.low, p.above = 15.0, float("nan")  # the last call's values otherwise
    assert p.low_K == pytest.approx(288.15, abs=1e-4)
    p.high_K = 300.0
    assert p.high == pytest.approx(26.85, abs=1e-4)
    assert np.isnan(p.above) and np.isnan(p.above_K)  # NaN: not asked for, in both
    q = wm.operator_properties_last("thermal3d.project")
    q.valid_min_K, q.valid_max = 0.0, 200.0
    assert q.valid_min == pytest.approx(-273.15, abs=1e-4)
    assert q.valid_max_K == pytest.approx(473.15, abs=1e-3)


def test_chooser_draws_the_companion_where_the_scene_has_units(blank, ext):
    bpy = blank
    units = _module(ext, "operators.properties")
    sc = bpy.context.scene
    s, rs = sc.thermal3d_display, sc.thermal3d_radiometry
    for system, unit in UNITS:
        _set_units(sc, system, unit)
        assert units.temperature_prop(sc, s, "range_min") == "range_min_K"
        assert units.temperature_prop(sc, rs, "reflected_C") == "reflected_K"
        assert units.temperature_prop(sc, rs, "emissivity") == "emissivity"  # no temperature
    sc.unit_settings.system = "NONE"  # Blender would show the companion's raw kelvin
    assert units.temperature_prop(sc, s, "range_min") == "range_min"
    assert units.temperature_prop(sc, rs, "reflected_C") == "reflected_C"


def _drawn(bpy, panel):
    p = FakePanel()
    getattr(bpy.types, panel).draw(p, bpy.context)
    return {e[2] for e in p.layout.log if e[0] == "prop"}


class _Dialog(FakePanel):
    """The `self` an operator's draw() sees: a layout, and the operator's properties."""

    def __init__(self, props):
        super().__init__()
        object.__setattr__(self, "_props", props)

    def __getattr__(self, name):
        return getattr(object.__getattribute__(self, "_props"), name)


def test_panels_and_dialogs_draw_through_the_chooser(blank):
    bpy = blank
    sc = bpy.context.scene
    sc.thermal3d_display.use_isotherms = True
    sc.thermal3d_display.isotherms.add()
    for kind in ("DEWPOINT", "FRSI"):
        sc.thermal3d_display.alarms.add().kind = kind
    rs = sc.thermal3d_radiometry
    rs.use_image_reflected = rs.use_atmosphere = True
    wm = bpy.context.window_manager
    dialogs = {"THERMAL3D_OT_roi_add": wm.operator_properties_last("thermal3d.roi_add"),
               "THERMAL3D_OT_project": wm.operator_properties_last("thermal3d.project")}
    dialogs["THERMAL3D_OT_project"].use_valid_range = True
    celsius = {"range_min", "range_max", "low", "high", "air_C", "reflected_C",
               "image_reflected_C", "atmosphere_C", "low", "high", "above", "below",
               "valid_min", "valid_max"}
    kelvin = {"range_min_K", "range_max_K", "low_K", "high_K", "air_K", "reflected_K",
              "image_reflected_K", "atmosphere_K", "low_K", "high_K", "above_K", "below_K",
              "valid_min_K", "valid_max_K"}
    for system, want, not_want in (("METRIC", kelvin, celsius), ("NONE", celsius, kelvin)):
        sc.unit_settings.system = system
        drawn = _drawn(bpy, "THERMAL3D_PT_display") | _drawn(bpy, "THERMAL3D_PT_radiometry")
        for op, props in dialogs.items():
            d = _Dialog(props)
            getattr(bpy.types, op).draw(d, bpy.context)
            drawn |= {e[2] for e in d.layout.log if e[0] == "prop"}
        assert want <= drawn and not drawn & not_want, system
        assert {"emissivity", "humidity", "seed", "name", "source"} <= drawn


def test_prefer_celsius_sets_up_a_scene_once(blank, ext):
    """A scene's first thermal set-up shows °C where the metric scene shows kelvin (Blender's
    default, or adaptive); a unit the user chooses afterwards stays."""
    bpy = blank
    props = _module(ext, "operators.properties")
    scene = bpy.context.scene
    u = scene.unit_settings
    for system, unit, changed, after in (("METRIC", "ADAPTIVE", True, "CELSIUS"),
                                         ("METRIC", "KELVIN", True, "CELSIUS"),
                                         ("METRIC", "CELSIUS", False, "CELSIUS"),
                                         ("IMPERIAL", "ADAPTIVE", False, "ADAPTIVE"),
                                         ("IMPERIAL", "FAHRENHEIT", False, "FAHRENHEIT"),
                                         ("NONE", "ADAPTIVE", False, "ADAPTIVE")):
        if "thermal3d_units" in scene:
            del scene["thermal3d_units"]
        _set_units(scene, system, unit)
        assert props.prefer_celsius(scene) is changed, (system, unit)
        assert (u.system, u.temperature_unit) == (system, after)
    # once set up, the user's later choice is kept
    _set_units(scene, "METRIC", "KELVIN")
    assert props.prefer_celsius(scene) is False and u.temperature_unit == "KELVIN"
