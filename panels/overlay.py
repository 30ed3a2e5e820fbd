"""Viewport colour bar: a POST_PIXEL draw handler in the 3D viewport.

Geometry and labels come from addon.display.colorbar.colorbar_geometry (tested without Blender);
this module only draws them. Labels are in the scene's temperature unit (°C, K or °F); the bar
shows the isotherm bands and alarms the model shows. Background mode has no GPU drawing:
nothing is registered then.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..addon.display.colorbar import colorbar_geometry
from ..addon.display.palettes import apply_rules, palette_lut
from ..addon.display.units import from_celsius, unit_label
from ..operators.display_scene import scene_rules, thermal_materials

_handle = None
#: Quads along the bar: one per entry of the palette's table.
SEGMENTS = 256


def overlay_spec(scene, region_w: int, region_h: int) -> dict | None:
    """What the overlay draws for a scene in a region: the geometry dict (ticks in the
    scene's temperature unit) plus the colours along the bar (the palette's, with the bands
    and alarms); None when hidden or when there is no thermal material."""
    s = scene.thermal3d_display
    if not s.show_colorbar or not thermal_materials():
        return None
    rules = scene_rules(s)
    geo = colorbar_geometry(region_w, region_h, position=s.colorbar_position,
                            vmin=from_celsius(s.range_min, rules.units),
                            vmax=from_celsius(s.range_max, rules.units))
    lut = palette_lut(s.palette, SEGMENTS, s.reverse)
    if rules.bands or rules.alarms:
        x = (np.arange(SEGMENTS) + 0.5) / SEGMENTS
        apply_rules(lut, s.range_min + x * (s.range_max - s.range_min), s.range_min,
                    s.range_max, bands=rules.bands, rest=rules.rest, alarms=rules.alarms)
    geo["colors"] = lut / 255.0
    geo["title_text"] = unit_label(rules.units)
    return geo


def _draw():
    import blf
    import gpu
    from gpu_extras.batch import batch_for_shader

    context = bpy.context
    region = context.region
    if region is None:
        return
    geo = overlay_spec(context.scene, region.width, region.height)
    if geo is None:
        return
    x0, y0, x1, y1 = geo["bar"]
    cols = geo["colors"]
    n = len(cols)
    pos, col, idx = [], [], []
    vertical = geo["orientation"] == "vertical"
    for k in range(n):
        a = k / n
        b = (k + 1) / n
        if vertical:
            quad = [(x0, y0 + a * (y1 - y0)), (x1, y0 + a * (y1 - y0)),
                    (x1, y0 + b * (y1 - y0)), (x0, y0 + b * (y1 - y0))]
        else:
            quad = [(x0 + a * (x1 - x0), y0), (x0 + b * (x1 - x0), y0),
                    (x0 + b * (x1 - x0), y1), (x0 + a * (x1 - x0), y1)]
        base = len(pos)
        c = (*cols[k], 1.0)
        pos += quad
        col += [c] * 4
        idx += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    shader = gpu.shader.from_builtin("SMOOTH_COLOR")
    batch_for_shader(shader, "TRIS", {"pos": pos, "color": col}, indices=idx).draw(shader)
    lines = []
    for tx0, ty0, tx1, ty1 in geo["ticks"]:
        lines += [(tx0, ty0), (tx1, ty1)]
    if lines:
        ushader = gpu.shader.from_builtin("UNIFORM_COLOR")
        ushader.uniform_float("color", (1.0, 1.0, 1.0, 1.0))
        batch_for_shader(ushader, "LINES", {"pos": lines}).draw(ushader)
    font = 0
    blf.size(font, 12)
    blf.color(font, 1.0, 1.0, 1.0, 1.0)
    for (lx, ly), text in zip(geo["labels"], geo["texts"]):
        w, h = blf.dimensions(font, text)
        dx = {"left": 0.0, "center": -w / 2, "right": -w}[geo["align"]]
        dy = {"bottom": 0.0, "center": -h / 2, "top": -h}[geo["valign"]]
        blf.position(font, lx + dx, ly + dy, 0)
        blf.draw(font, text)
    tx, ty = geo["title"]
    blf.position(font, tx, ty, 0)
    blf.draw(font, geo["title_text"])


def register():
    global _handle
    if bpy.app.background or _handle is not None:
        return
    _handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (), "WINDOW", "POST_PIXEL")


def unregister():
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None
