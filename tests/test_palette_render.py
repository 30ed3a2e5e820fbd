"""The model shows the legend's colours: a thermal object rendered (Cycles, from a survey
camera) has the colours of the colour bar for its temperatures, under the Standard view
transform the projection sets; under Blender's default AgX it would not."""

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
    # the same render under AgX is off the legend: the check can tell
    scene.view_settings.view_transform = "AgX"
    d = _off_gradient(_render(bpy, scene, camera, tmp_path / "agx.png"), _legend_colours(s))
    assert np.percentile(d, 95) > 10, np.percentile(d, [50, 95])
    assert np.mean(d <= 3) < 0.5

