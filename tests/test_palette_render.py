"""The model shows the legend's colours: a thermal object rendered (Cycles, from a survey
camera) has the colours of the colour bar for its temperatures, under the Standard view
transform the projection sets; under Blender's default AgX it would not. With isotherm bands
and an alarm, their colours are where the texture's temperatures are in them, and still the
legend's."""

from __future__ import annotations

import numpy as np
import pytest

from addon.display.colorbar import legend_image, legend_layout
from addon.display.palettes import NO_DATA_RGB, palette_lut
from helpers.blender_scene import import_survey
from helpers.synthetic_thermal import write_survey

pytestmark = pytest.mark.blender  # operators


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("palette")
    return write_survey(str(out), n_views=8, width=160, height=128, supersample=1, seed=3,
                        ground=False)


def _render(bpy, scene, camera, path):
    """8-bit PNG render (RGBA, transparent background) of ``scene`` from ``camera``;
    (H, W, 4) uint8. One sample per pixel: each pixel is the colour of one surface point."""
    scene.camera = camera
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.render.film_transparent = True
    scene.render.resolution_x, scene.render.resolution_y = 200, 160
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.image_settings.color_depth = "8"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(path))
    W, H = img.size
    px = np.empty(W * H * 4, np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    return np.round(px.reshape(H, W, 4)[::-1] * 255).astype(np.uint8)


def _legend_colours(s) -> np.ndarray:
    """(256, 3) the colours of the legend's bar (colourbar.png) for the Display settings: the
    palette's lookup table, every entry of which the bar shows (checked here)."""
    lut = palette_lut(s.palette, 256, s.reverse).astype(np.int64)
    leg = legend_image(s.range_min, s.range_max, s.palette, 120, 600, reverse=s.reverse)
    x0, y0, x1, y1 = legend_layout(120, 600, None, "°C", None, None)["bar"]
    bar = {tuple(c) for c in leg[y0 + 2:y1 - 2, (x0 + x1) // 2, :3].tolist()}
    assert bar <= {tuple(c) for c in lut.tolist()} and len(bar) > 200
    return lut


def _off_gradient(rgba, colours) -> np.ndarray:
    """Per smooth object pixel, the largest channel difference (0..255) to the nearest legend
    colour. Smooth: opaque, not the no-data grey, with its 3 x 3 neighbours opaque and within
    12 levels of it (away from silhouettes and texel edges of steep gradients)."""
    rgb = rgba[..., :3].astype(np.int64)
    opaque = rgba[..., 3] == 255
    H, W = opaque.shape
    smooth = opaque.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            sh = np.zeros_like(opaque)
            sh[1:-1, 1:-1] = opaque[1 + dy:H - 1 + dy, 1 + dx:W - 1 + dx]
            diff = np.zeros((H, W), np.int64)
            diff[1:-1, 1:-1] = np.abs(rgb[1 + dy:H - 1 + dy, 1 + dx:W - 1 + dx]
                                      - rgb[1:-1, 1:-1]).max(-1)
            smooth &= sh & (diff <= 12)
    smooth &= ~np.all(rgb == NO_DATA_RGB, axis=-1)
    px = rgb[smooth]
    assert len(px) > 2000, f"only {len(px)} smooth object pixels in the render"
    return np.abs(px[:, None, :] - colours[None, :, :]).max(-1).min(1)


def test_rendered_model_has_the_legend_colours(blank, survey, tmp_path):
    bpy = blank
    scene = bpy.context.scene
    assert scene.view_settings.view_transform == "AgX"  # Blender's default
    mesh, coll = import_survey(bpy, survey)
    assert bpy.ops.thermal3d.project(survey=coll, image_dir=survey["colmap_celsius"],
                                     output_dir=str(tmp_path / "job")) == {"FINISHED"}
    # the projection set the view transform for thermal display, and says what it replaced
    assert scene.view_settings.view_transform == "Standard"
    assert scene.view_settings.look == "None"
    assert scene["thermal3d_view_was"] == "AgX"
    assert scene.unit_settings.temperature_unit == "CELSIUS"  # the factory scene shows K
    camera = next(o for o in bpy.data.collections[coll].all_objects if o.type == "CAMERA")
    s = scene.thermal3d_display
    for palette in ("iron", "rainbow"):
        s.palette = palette
        d = _off_gradient(_render(bpy, scene, camera, tmp_path / f"{palette}.png"),
                          _legend_colours(s))
        assert np.mean(d <= 3) >= 0.95, (palette, np.percentile(d, [50, 95, 99]))
    _check_bands_and_alarm(bpy, scene, camera, tmp_path)
    # the same render under AgX is off the legend: the check can tell
    scene.view_settings.view_transform = "AgX"
    d = _off_gradient(_render(bpy, scene, camera, tmp_path / "agx.png"), _legend_colours(s))
    assert np.percentile(d, 95) > 10, np.percentile(d, [50, 95])
    assert np.mean(d <= 3) < 0.5



def _smooth(rgba) -> np.ndarray:
    """Opaque pixels whose 3 x 3 neighbours are opaque and within 12 levels (see
    _off_gradient)."""
    rgb = rgba[..., :3].astype(np.int64)
    opaque = rgba[..., 3] == 255
    H, W = opaque.shape
    smooth = np.zeros_like(opaque)
    smooth[1:-1, 1:-1] = opaque[1:-1, 1:-1]
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            sl = (slice(1 + dy, H - 1 + dy), slice(1 + dx, W - 1 + dx))
            smooth[1:-1, 1:-1] &= opaque[sl] & (np.abs(rgb[sl] - rgb[1:-1, 1:-1]).max(-1)
                                                <= 12)
    return smooth & ~np.all(rgb == NO_DATA_RGB, axis=-1)


def _check_bands_and_alarm(bpy, scene, camera, tmp_path):
    """Two bands and an f_Rsi alarm: a pixel whose palette colour (render without them)
    stands for temperatures inside a band shows the band's colour, inside the alarm the
    alarm's, elsewhere its palette colour; every colour is one of the legend's (which draws
    the bands and the alarm on its bar)."""
    s = scene.thermal3d_display
    s.palette, s.reverse = "iron", False
    lo, hi = s.range_min, s.range_max
    span = hi - lo
    plain = _render(bpy, scene, camera, tmp_path / "plain.png")
    green, yellow, blue = (0, 255, 0), (255, 255, 0), (0, 0, 255)
    b1 = (lo + 0.40 * span, lo + 0.55 * span)
    b2 = (lo + 0.50 * span, lo + 0.70 * span)         # overlaps b1: drawn over it
    limit = lo + 0.20 * span                          # f_Rsi 0.5 halfway between in and out
    assert bpy.ops.thermal3d.isotherm_add() == {"FINISHED"}
    assert bpy.ops.thermal3d.isotherm_add() == {"FINISHED"}
    for band, (a, b), c in zip(s.isotherms, (b1, b2), (green, yellow)):
        band.low, band.high, band.color = a, b, [v / 255 for v in c]
    s.isotherm_rest = "PALETTE"
    assert bpy.ops.thermal3d.alarm_add(kind="FRSI") == {"FINISHED"}
    al = s.alarms[0]
    al.inside_C, al.outside_C, al.threshold = limit + 10.0, limit - 10.0, 0.5
    al.color = [v / 255 for v in blue]
    ruled = _render(bpy, scene, camera, tmp_path / "bands.png")
    lut = palette_lut("iron", 256).astype(np.int64)
    ok = _smooth(plain)
    px0, px1 = plain[ok][:, :3].astype(np.int64), ruled[ok][:, :3].astype(np.int64)
    near = np.abs(px0[:, None, :] - lut[None]).max(-1) <= 3          # (n, 256)
    known = near.any(1)
    idx = np.arange(256)
    i0 = np.where(near, idx, 999).min(1)
    i1 = np.where(near, idx, -1).max(1)
    t0 = lo + (i0 - 0.5) / 255 * span                  # the temperatures the colour stands for
    t1 = lo + (i1 + 0.5) / 255 * span
    in_b1 = known & (t0 > b1[0]) & (t1 < b1[1])
    in_b2 = known & (t0 > b2[0]) & (t1 < b2[1])
    in_al = known & (t1 < limit)
    out = known & ((t1 < b1[0]) | (t0 > b2[1])) & (t0 > limit)
    close = lambda px, c: np.abs(px - np.asarray(c)).max(-1) <= 3  # noqa: E731
    for mask, colour, what in ((in_b1 & (t1 < b2[0]), green, "band 1"), (in_b2, yellow, "band 2"),
                               (in_al, blue, "alarm")):
        assert mask.sum() > 100, (what, mask.sum())
        assert np.mean(close(px1[mask], colour)) >= 0.95, what
    assert out.sum() > 200
    assert np.mean(np.abs(px1[out] - px0[out]).max(-1) <= 3) >= 0.95
    # the model still has the legend's colours: the legend's bar shows the bands and alarm
    mat = next(m for m in bpy.data.materials if "thermal3d_rules" in m)
    assert "Band 2 on" in mat.node_tree.nodes
    from addon.inspection.alarms import ColourRules

    rules = ColourRules.from_json(mat["thermal3d_rules"])
    assert len(rules.bands) == 2 and len(rules.alarms) == 1
    leg = legend_image(lo, hi, "iron", 120, 600, **rules.colorize_kwargs())
    x0, y0, x1, y1 = legend_layout(120, 600, None, "°C", None, None)["bar"]
    bar = np.array(sorted({tuple(c) for c in leg[y0 + 2:y1 - 2, (x0 + x1) // 2, :3].tolist()}))
    assert {green, yellow, blue} <= {tuple(c) for c in bar.tolist()}
    d = _off_gradient(ruled, bar.astype(np.int64))
    assert np.mean(d <= 3) >= 0.95, np.percentile(d, [50, 95, 99])
    # back to the palette alone for what follows
    s.isotherms.clear()
    s.alarms.clear()
    s.use_isotherms = False
