"""The display settings (Scene.thermal3d_display) written into the Thermal 3D materials' nodes:
"Range" (Map Range: From Min/Max in °C onto the palette's texel centres), "Palette" (the
palette's 256-entry lookup table as a 256 x 1 sRGB image, sampled Closest; "Palette grey" its
grey version), the out-of-range colours, up to MAX_BANDS isotherm bands and MAX_ALARMS alarms
(operators.thermal_scene builds their node chains; a band or alarm is an interval of
temperatures [lo, hi] with a colour). Changing a setting updates the viewport at once;
nothing is re-baked. The material records the rules it shows (``thermal3d_rules``, the JSON
of addon.inspection.alarms.ColourRules) for exports.

The lookup is the one addon.display.palettes.colorize makes (entry round(255 x) for
x = (T - Min) / (Max - Min)): the Map Range node maps [Min, Max] onto u in
[0.5/256, 255.5/256], so the texel floor(256 u) = round(255 x). With the Standard view
transform (use_thermal_view), what the viewport and renders show is then the legend's colour
for the same temperature, to the 8-bit level (docs/radiometry.md#palettes).
"""

from __future__ import annotations

import json
import math

import bpy
import numpy as np

from ..addon.display.palettes import MAX_BANDS, IsothermBand, grey_of, palette_lut
from ..addon.display.units import blender_unit, unit_key
from ..addon.inspection.alarms import (
    MAX_ALARMS,
    MOULD_MARGIN_K,
    ColourRules,
    DewPointAlarm,
    FrsiAlarm,
)

#: Stops of the Color Ramp palette of materials made by earlier versions (still updated).
RAMP_STOPS = 9
#: Entries of the palette lookup image (as colorize and the legend).
LUT_SIZE = 256
#: The view transform that shows emitted palette colours unchanged (sRGB bytes in, out).
THERMAL_VIEW = "Standard"
#: An open end of a band in the material's compare nodes (°C; float32 holds it).
OPEN_END = 1.0e30
#: The single isotherm of earlier versions (raw ID properties of a loaded .blend) and its
#: defaults then.
LEGACY_ISOTHERM = {"use_isotherm": False, "isotherm_min": 15.0, "isotherm_max": 20.0,
                   "isotherm_color": (0.0, 1.0, 1.0)}


def thermal_materials():
    """Materials made by Thermal 3D (they carry the 'thermal3d_palette' property)."""
    return [m for m in bpy.data.materials if "thermal3d_palette" in m and m.node_tree]


def srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def palette_image(name: str, lut: np.ndarray):
    """A packed LUT_SIZE x 1 sRGB byte image holding ``lut`` ((LUT_SIZE, 3) uint8 sRGB)."""
    img = bpy.data.images.new(name, LUT_SIZE, 1, alpha=False)
    img.colorspace_settings.name = "sRGB"
    write_palette(img, lut)
    return img


def write_palette(img, lut: np.ndarray) -> None:
    """Store ``lut`` ((LUT_SIZE, 3) uint8 sRGB) in the palette image (and pack it, so it is
    saved with the .blend); unchanged pixels are not rewritten."""
    px = np.ones((1, LUT_SIZE, 4), np.float32)
    px[0, :, :3] = np.asarray(lut, np.float32) / 255.0
    old = np.empty(LUT_SIZE * 4, np.float32)
    img.pixels.foreach_get(old)
    if img.packed_file is not None and np.array_equal(np.round(old * 255), np.round(
            px.ravel() * 255)):
        return
    img.pixels.foreach_set(px.ravel())
    img.pack()


def lut_coordinates() -> tuple[float, float]:
    """(u at Min, u at Max): the centres of the lookup image's first and last texels."""
    return 0.5 / LUT_SIZE, (LUT_SIZE - 0.5) / LUT_SIZE


def use_thermal_view(scene) -> str | None:
    """Set the scene's view transform to Standard (no look, exposure 0, gamma 1, no curves),
    so the palette's colours reach the screen and renders as they are; AgX or Filmic would
    tone-map them. Returns the view transform it replaced (None when nothing changed) and
    records it in scene["thermal3d_view_was"] for the Display panel."""
    v = scene.view_settings
    before = (v.view_transform, v.look, v.exposure, v.gamma, v.use_curve_mapping)
    if before == (THERMAL_VIEW, "None", 0.0, 1.0, False):
        return None
    if v.view_transform != THERMAL_VIEW:
        scene["thermal3d_view_was"] = v.view_transform
    v.view_transform = THERMAL_VIEW
    v.look = "None"
    v.exposure, v.gamma, v.use_curve_mapping = 0.0, 1.0, False
    return before[0]


def display_unit(scene) -> str:
    """"C", "K" or "F": the unit the scene shows temperatures in (its unit settings), which
    the colour bar and the legend follow."""
    u = scene.unit_settings
    return blender_unit(u.system, u.temperature_unit)


def rgb255(color) -> tuple[int, int, int]:
    """A colour property (sRGB 0..1) as 0..255."""
    return tuple(int(round(min(max(float(c), 0.0), 1.0) * 255)) for c in color[:3])


def _v(x: float) -> float:
    """A float property's value without its float32 tail (0.699999988 -> 0.7)."""
    return round(float(x), 6)


def band_of(item) -> IsothermBand:
    """The engine's IsothermBand of a Thermal3DIsothermBand."""
    kind = item.kind.lower()
    return IsothermBand(kind, _v(item.low) if kind != "below" else None,
                        _v(item.high) if kind != "above" else None, rgb255(item.color),
                        item.name)


def alarm_of(item):
    """The engine's alarm of a Thermal3DAlarm (ValueError for values it refuses, such as
    equal inside and outside temperatures)."""
    if item.kind == "DEWPOINT":
        return DewPointAlarm(_v(item.air_C), _v(item.humidity), _v(item.margin),
                             rgb255(item.color), item.name)
    return FrsiAlarm(_v(item.inside_C), _v(item.outside_C), _v(item.threshold),
                     rgb255(item.color), item.name)


def alarm_error(item) -> str:
    """Why an alarm shows nothing ('' when it is fine)."""
    try:
        alarm_of(item)
    except ValueError as e:
        return str(e)
    return ""


def definition_key(item) -> str:
    """What a band's or alarm's area depends on (not its colour or name), as text: '' for an
    alarm whose values are refused. Compute Alarm Areas records it with the area, so the
    panel can tell an area that no longer fits its band."""
    try:
        if hasattr(item, "margin"):
            a = alarm_of(item)
            return json.dumps([a.kind, a.record()["parameters"]], sort_keys=True)
        b = band_of(item)
        return json.dumps([b.kind, b.low, b.high])
    except ValueError:
        return ""


def scene_rules(settings, shown_only: bool = True) -> ColourRules:
    """The ColourRules of the Display settings: out-of-range colours, the bands (when
    Isotherms is on) and the alarms that are shown (``shown_only``; else every band and
    every valid alarm, for their areas), the scene's display unit."""
    bands = [band_of(b) for b in settings.isotherms[:MAX_BANDS]
             if not shown_only or (settings.use_isotherms and b.enabled)]
    alarms = []
    for a in settings.alarms[:MAX_ALARMS]:
        if shown_only and not a.enabled:
            continue
        try:
            alarms.append(alarm_of(a))
        except ValueError:
            continue
    return ColourRules(below=rgb255(settings.below_color) if settings.use_below else None,
                       above=rgb255(settings.above_color) if settings.use_above else None,
                       bands=bands, rest=settings.isotherm_rest.lower(), alarms=alarms,
                       units=display_unit(settings.id_data))


def set_rules(settings, rules: ColourRules) -> None:
    """Give the Display settings these bands, rest and alarms (the batch's --isotherm and
    --alarm), replacing theirs; Isotherms is switched on when there are bands."""
    settings.isotherms.clear()
    for b in rules.bands[:MAX_BANDS]:
        item = settings.isotherms.add()
        item.name, item.kind, item.color = b.name, b.kind.upper(), [c / 255.0 for c in b.colour]
        item.low = b.low if b.low is not None else item.low
        item.high = b.high if b.high is not None else item.high
    settings.alarms.clear()
    for a in rules.alarms[:MAX_ALARMS]:
        item = settings.alarms.add()
        item.name, item.color = a.name, [c / 255.0 for c in a.colour]
        if a.kind == "dewpoint":
            item.kind = "DEWPOINT"
            item.margin_preset = {0.0: "CONDENSATION", MOULD_MARGIN_K: "MOULD"}.get(
                a.margin_K, "CUSTOM")
            item.air_C, item.humidity, item.margin = a.air_C, a.humidity_percent, a.margin_K
        else:
            item.kind = "FRSI"
            item.inside_C, item.outside_C = a.inside_C, a.outside_C
            item.threshold = a.threshold
    settings.isotherm_rest = "GREY" if rules.rest == "grey" else "PALETTE"
    settings.use_isotherms = bool(rules.bands)
    apply_display(settings)


def set_display_unit(scene, units: str) -> None:
    """Show the scene's temperatures in ``units`` ("C", "K", "F"): metric Celsius or Kelvin,
    or imperial Fahrenheit (Blender offers °F only with the imperial system, whose lengths
    are then feet)."""
    u = scene.unit_settings
    key = unit_key(units)
    if display_unit(scene) == key:
        return
    if key == "F":
        u.system, u.temperature_unit = "IMPERIAL", "FAHRENHEIT"
    else:
        u.system, u.temperature_unit = "METRIC", "CELSIUS" if key == "C" else "KELVIN"


def migrate_isotherm(settings) -> bool:
    """The single isotherm of a .blend saved by an earlier version (its raw ID properties
    use_isotherm, isotherm_min, isotherm_max, isotherm_color) becomes the first isotherm
    band, Isotherms on as the isotherm was; the old properties are removed. True when it
    migrated."""
    found = {k: settings.get(k) for k in LEGACY_ISOTHERM if settings.get(k) is not None}
    if not found:
        return False
    old = {**LEGACY_ISOTHERM, **found}
    for k in found:                    # first: the band's own updates come back here
        del settings[k]
    band = settings.isotherms.add()
    lo, hi = sorted((float(old["isotherm_min"]), float(old["isotherm_max"])))
    band["name"], band["low"], band["high"] = "Isotherm", lo, hi
    band["color"] = [float(c) for c in old["isotherm_color"]][:3]
    settings.isotherms.move(len(settings.isotherms) - 1, 0)
    settings["use_isotherms"] = bool(old["use_isotherm"])
    return True


def apply_display(settings, materials=None) -> None:
    """Write the display settings (a Thermal3DDisplaySettings) into the Range, Palette,
    out-of-range, band and alarm nodes of the materials (default: every Thermal 3D
    material)."""
    migrate_isotherm(settings)
    lut = palette_lut(settings.palette, LUT_SIZE, settings.reverse)
    lo, hi = settings.range_min, settings.range_max
    if hi <= lo:
        hi = lo + 1e-3
    rules = scene_rules(settings)
    for mat in materials if materials is not None else thermal_materials():
        nodes = mat.node_tree.nodes
        pal = nodes.get("Palette")
        rng = nodes.get("Range")
        if rng is not None:
            rng.inputs["From Min"].default_value = lo
            rng.inputs["From Max"].default_value = hi
            if pal is not None and pal.type == "TEX_IMAGE":
                u0, u1 = lut_coordinates()
                rng.inputs["To Min"].default_value = u0
                rng.inputs["To Max"].default_value = u1
        if pal is not None and pal.type == "TEX_IMAGE" and pal.image is not None:
            write_palette(pal.image, lut)
            grey = nodes.get("Palette grey")
            if grey is not None and grey.image is not None:
                write_palette(grey.image, grey_of(lut))
        elif pal is not None and pal.type == "VALTORGB":
            _write_ramp(pal, palette_lut(settings.palette, RAMP_STOPS, settings.reverse))
        _apply_rules(nodes, rules, lo, hi)
        mat["thermal3d_rules"] = rules.to_json()
        mat["thermal3d_range"] = [lo, hi]
        mat["thermal3d_palette"] = settings.palette
        mat["thermal3d_reverse"] = bool(settings.reverse)


def _write_ramp(ramp, lut) -> None:
    """The Color Ramp palette of materials made by earlier versions: RAMP_STOPS stops."""
    els = ramp.color_ramp.elements
    while len(els) > RAMP_STOPS:
        els.remove(els[-1])
    while len(els) < RAMP_STOPS:
        els.new(1.0)
    for k, c in enumerate(lut):
        els[k].position = k / (RAMP_STOPS - 1)
        els[k].color = (*srgb_to_linear(c / 255.0), 1.0)


def colour_socket(node):
    """The second colour input of a colour Mix node (its B, what fac 1 shows)."""
    return [i for i in node.inputs if i.type == "RGBA"][1]


def _lin(rgb) -> tuple:
    """An sRGB 0..255 colour as the linear RGBA a node socket takes."""
    return (*srgb_to_linear(np.asarray(rgb[:3], np.float64) / 255.0), 1.0)


def _finite(v: float) -> float:
    return max(min(v, OPEN_END), -OPEN_END) if not math.isnan(v) else 0.0


def _set_chain(nodes, prefix: str, interval, rgb) -> None:
    """The node chain ``prefix`` (thermal_scene._band_chain) marks [lo, hi] in ``rgb``; off
    when ``interval`` is None."""
    if interval is None:
        nodes[f"{prefix} on"].inputs[1].default_value = 0.0
        return
    nodes[f"{prefix} low"].inputs[1].default_value = _finite(interval[0])
    nodes[f"{prefix} high"].inputs[1].default_value = _finite(interval[1])
    nodes[f"{prefix} on"].inputs[1].default_value = 1.0
    colour_socket(nodes[f"{prefix} colour"]).default_value = _lin(rgb)


def _apply_rules(nodes, rules: ColourRules, lo, hi) -> None:
    """Out-of-range, isotherm band and alarm node values from the rules (see
    thermal_scene._colour_rules). A material of an earlier version (no "Band 1" chain) is
    left as it is: its rules are rebuilt when its .blend loads (operators.display)."""
    if "Below test" not in nodes or "Band 1 on" not in nodes:
        return
    nodes["Below test"].inputs[1].default_value = lo
    nodes["Above test"].inputs[1].default_value = hi
    nodes["Below on"].inputs[1].default_value = 1.0 if rules.below is not None else 0.0
    nodes["Above on"].inputs[1].default_value = 1.0 if rules.above is not None else 0.0
    if rules.below is not None:
        colour_socket(nodes["Below colour"]).default_value = _lin(rules.below)
    if rules.above is not None:
        colour_socket(nodes["Above colour"]).default_value = _lin(rules.above)
    grey = 1.0 if rules.bands and rules.rest == "grey" else 0.0
    nodes["Isotherm rest"].outputs[0].default_value = grey
    for k in range(MAX_BANDS):
        b = rules.bands[k] if k < len(rules.bands) else None
        _set_chain(nodes, f"Band {k + 1}", b.interval() if b else None, b.colour if b else None)
    for k in range(MAX_ALARMS):
        a = rules.alarms[k] if k < len(rules.alarms) else None
        _set_chain(nodes, f"Alarm {k + 1}", a.interval() if a else None,
                   a.colour if a else None)


def rules_of(mat) -> ColourRules:
    """The ColourRules a Thermal 3D material shows (its ``thermal3d_rules``; none for a
    material of an earlier version not yet displayed)."""
    try:
        return ColourRules.from_json(mat.get("thermal3d_rules", ""))
    except (ValueError, TypeError, KeyError, json.JSONDecodeError):
        return ColourRules()
