"""Image Editor overlay of a thermogram: its measurements (the active one highlighted), the
hot and cold pixels, the 3D measurement points seen by the camera, the shape being placed,
and the active line's profile as a small plot; a POST_PIXEL draw handler.

Geometry and labels come from operators.thermogram_scene.overlay_spec and
addon.inspection.measurements (overlay_shapes, profile_plot: tested without a screen); this
module only maps image coordinates to the region (View2D) and draws. Background mode has no
GPU drawing: nothing is registered then.
"""

from __future__ import annotations

import bpy

from ..addon.inspection import measurements as ms
from ..operators import thermogram
from ..operators import thermogram_scene as tg

_handle = None
COLOURS = {"active": (1.0, 0.85, 0.1, 1.0), "shape": (1.0, 1.0, 1.0, 1.0),
           "hot": (1.0, 0.25, 0.2, 1.0), "cold": (0.3, 0.6, 1.0, 1.0),
           "point": (0.3, 1.0, 0.4, 1.0), "preview": (1.0, 1.0, 1.0, 0.6)}
MARKER_PX = 7
PLOT_BOX = (16, 16, 276, 126)


def region_spec(scene, obj, to_region) -> dict:
    """The overlay_spec of a camera's thermogram with its points in region pixels
    (``to_region(x, y)`` maps Blender image coordinates, as View2D.view_to_region), the
    shape being placed (thermogram.PREVIEW) among the shapes, the active line's plot
    (profile_plot in PLOT_BOX)."""
    spec = tg.overlay_spec(scene, obj)
    rec = obj.thermal3d_thermogram
    img = rec.display or rec.image
    W, H = tuple(img.size) if img is not None else (1, 1)
    shapes = list(spec["shapes"])
    pv = thermogram.PREVIEW
    if pv.get("camera") == obj.name:
        shapes += [dict(s, kind="preview", label="") for s in ms.overlay_shapes(
            [{"kind": pv["kind"], "u0": pv["u0"], "v0": pv["v0"], "u1": pv["u1"],
              "v1": pv["v1"]}], W, H)]
    for s in shapes:
        s["region"] = [to_region(x, y) for x, y in s["points"]]
        s["label_region"] = to_region(*s["label_at"])
    plot = None
    if spec["profile"] is not None:
        plot = ms.profile_plot(spec["profile"], PLOT_BOX, spec["convert"], spec["unit"])
    return {"shapes": shapes, "plot": plot}


def _colour(s):
    if s["kind"] in ("hot", "cold", "point", "preview"):
        return COLOURS[s["kind"]]
    return COLOURS["active"] if s.get("active") else COLOURS["shape"]


def _draw():
    import blf
    import gpu
    from gpu_extras.batch import batch_for_shader

    context = bpy.context
    space, region = context.space_data, context.region
    if space is None or region is None or getattr(space, "image", None) is None:
        return
    obj = tg.camera_of_image(space.image)
    if obj is None:
        return
    v2d = region.view2d
    spec = region_spec(context.scene, obj, lambda x, y: v2d.view_to_region(x, y, clip=False))
    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    gpu.state.blend_set("ALPHA")
    font = 0
    blf.size(font, 12)
    for s in spec["shapes"]:
        col = _colour(s)
        pts = s["region"]
        if len(pts) == 1:
            x, y = pts[0]
            r = MARKER_PX
            lines = [(x - r, y), (x + r, y), (x, y - r), (x, y + r)]
            if s["kind"] == "spot":
                lines += [(x - r, y - r), (x + r, y - r), (x + r, y - r), (x + r, y + r),
                          (x + r, y + r), (x - r, y + r), (x - r, y + r), (x - r, y - r)]
            shader.uniform_float("color", col)
            batch_for_shader(shader, "LINES", {"pos": lines}).draw(shader)
        else:
            shader.uniform_float("color", col)
            batch_for_shader(shader, "LINE_STRIP",
                             {"pos": pts + pts[:1] if s["closed"] else pts}).draw(shader)
        if s.get("label"):
            lx, ly = s["label_region"]
            blf.color(font, *col)
            blf.position(font, lx + MARKER_PX + 2, ly + 2, 0)
            blf.draw(font, s["label"])
    plot = spec["plot"]
    if plot is not None:
        x0, y0, x1, y1 = plot["frame"]
        shader.uniform_float("color", (0.0, 0.0, 0.0, 0.6))
        batch_for_shader(shader, "TRIS", {"pos": [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]},
                         indices=[(0, 1, 2), (0, 2, 3)]).draw(shader)
        shader.uniform_float("color", COLOURS["active"])
        for curve in plot["curves"]:
            if len(curve) > 1:
                batch_for_shader(shader, "LINE_STRIP", {"pos": curve}).draw(shader)
        blf.color(font, 1.0, 1.0, 1.0, 1.0)
        for (lx, ly), text in plot["labels"]:
            w, _ = blf.dimensions(font, text)
            blf.position(font, lx - w - 3 if lx >= x1 else lx + 3,
                         ly + (3 if ly <= y0 else -13), 0)
            blf.draw(font, text)
    gpu.state.blend_set("NONE")


def register():
    global _handle
    if bpy.app.background or _handle is not None:
        return
    _handle = bpy.types.SpaceImageEditor.draw_handler_add(_draw, (), "WINDOW", "POST_PIXEL")


def unregister():
    global _handle
    if _handle is not None:
        bpy.types.SpaceImageEditor.draw_handler_remove(_handle, "WINDOW")
        _handle = None
