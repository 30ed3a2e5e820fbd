"""The display settings (Scene.thermal3d_display) written into the Thermal 3D materials' nodes:
"Range" (Map Range: From Min/Max in °C onto the palette's texel centres), "Palette" (the
palette's 256-entry lookup table as a 256 x 1 sRGB image, sampled Closest) and the
out-of-range and isotherm rules (operators.thermal_scene builds them). Changing a setting
updates the viewport at once; nothing is re-baked.

The lookup is the one addon.display.palettes.colorize makes (entry round(255 x) for
x = (T - Min) / (Max - Min)): the Map Range node maps [Min, Max] onto u in
[0.5/256, 255.5/256], so the texel floor(256 u) = round(255 x). With the Standard view
transform (use_thermal_view), what the viewport and renders show is then the legend's colour
for the same temperature, to the 8-bit level (docs/radiometry.md#palettes).
"""

from __future__ import annotations

import bpy
import numpy as np

from ..addon.display.palettes import palette_lut

#: Stops of the Color Ramp palette of materials made by earlier versions (still updated).
RAMP_STOPS = 9
#: Entries of the palette lookup image (as colorize and the legend).
LUT_SIZE = 256
#: The view transform that shows emitted palette colours unchanged (sRGB bytes in, out).
THERMAL_VIEW = "Standard"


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


def apply_display(settings, materials=None) -> None:
    """Write the display settings (a Thermal3DDisplaySettings) into the Range and Palette
    nodes of the materials (default: every Thermal 3D material)."""
    lut = palette_lut(settings.palette, LUT_SIZE, settings.reverse)
    lo, hi = settings.range_min, settings.range_max
    if hi <= lo:
        hi = lo + 1e-3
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
        elif pal is not None and pal.type == "VALTORGB":
            _write_ramp(pal, palette_lut(settings.palette, RAMP_STOPS, settings.reverse))
        _apply_rules(nodes, settings, lo, hi)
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


def _colour_socket(node):
    return [i for i in node.inputs if i.type == "RGBA"][1]


def _apply_rules(nodes, s, lo, hi) -> None:
    """Out-of-range and isotherm node values from the settings (see thermal_scene)."""
    if "Below test" not in nodes:
        return
    lin = lambda c: (*srgb_to_linear(np.asarray(c[:3])), 1.0)  # noqa: E731
    nodes["Below test"].inputs[1].default_value = lo
    nodes["Above test"].inputs[1].default_value = hi
    nodes["Below on"].inputs[1].default_value = 1.0 if s.use_below else 0.0
    nodes["Above on"].inputs[1].default_value = 1.0 if s.use_above else 0.0
    _colour_socket(nodes["Below colour"]).default_value = lin(s.below_color)
    _colour_socket(nodes["Above colour"]).default_value = lin(s.above_color)
    nodes["Isotherm low"].inputs[1].default_value = s.isotherm_min
    nodes["Isotherm high"].inputs[1].default_value = s.isotherm_max
    nodes["Isotherm on"].inputs[1].default_value = 1.0 if s.use_isotherm else 0.0
    _colour_socket(nodes["Isotherm colour"]).default_value = lin(s.isotherm_color)
    nodes["Isotherm rest"].outputs[0].default_value = 1.0 if s.isotherm_rest == "GREY" else 0.0
    nodes["Isotherm rest gate"].inputs[1].default_value = 1.0 if s.use_isotherm else 0.0
