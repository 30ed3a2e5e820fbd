"""Scene <-> engine for thermal texturing: mesh arrays out, textured object, material, GLB.

The textured result is a new object ("<mesh> thermal") built from the atlas (vertices split
at UV seams, triangles in the input order) with the UV map "Thermal" holding the EXR's layout;
the user's own object and materials are left as they were (the source object is hidden).
UVs: the engine's glTF convention (v down) becomes Blender's (u, 1 - v); Blender's glTF
exporter flips it back, so TEXCOORD_0 addresses temperature.exr like any glTF texture.
"""

from __future__ import annotations

import os

import bpy
import numpy as np

from ..addon.display.palettes import (
    MAX_BANDS,
    NO_DATA_RGB,
    PALETTES,
    grey_of,
    palette_lut,
    palette_name,
)
from ..addon.inspection.alarms import MAX_ALARMS
from .display_scene import (
    LUT_SIZE,
    colour_socket,
    apply_display,
    lut_coordinates,
    palette_image,
    srgb_to_linear,
    use_thermal_view,
)
from .properties import prefer_celsius

UV_NAME = "Thermal"
MATERIAL_NAME = "Thermal 3D"


def _evaluated_meshes(objects):
    """(object, evaluated triangulated mesh) of each mesh object; the temporary mesh is freed
    when the loop moves on."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    for obj in objects:
        if obj.type != "MESH":
            continue
        ev = obj.evaluated_get(depsgraph)
        me = ev.to_mesh()
        try:
            me.calc_loop_triangles()
            yield obj, me
        finally:
            ev.to_mesh_clear()


def mesh_arrays(objects, with_uv: bool = False):
    """World-space vertices (N,3) float64 and triangles (M,3) int64 of mesh objects (their
    evaluated geometry, triangulated as Blender draws it). With ``with_uv`` also the active
    UV map per triangle corner, (M, 3, 2) in glTF convention (v down), or None when an object
    has no UV map."""
    Vs, Fs, UVs, off = [], [], [], 0
    for obj, me in _evaluated_meshes(objects):
        co = np.empty(len(me.vertices) * 3, np.float32)
        me.vertices.foreach_get("co", co)
        tri = np.empty(len(me.loop_triangles) * 3, np.int32)
        me.loop_triangles.foreach_get("vertices", tri)
        if with_uv:
            layer = me.uv_layers.active
            if layer is None:
                UVs = None
            elif UVs is not None:
                loops = np.empty(len(me.loop_triangles) * 3, np.int32)
                me.loop_triangles.foreach_get("loops", loops)
                uv = np.empty(len(me.loops) * 2, np.float32)
                layer.data.foreach_get("uv", uv)
                uv = uv.reshape(-1, 2)[loops].astype(np.float64)
                uv[:, 1] = 1.0 - uv[:, 1]
                UVs.append(uv.reshape(-1, 3, 2))
        M = np.array(obj.matrix_world, dtype=np.float64)
        co = co.reshape(-1, 3).astype(np.float64) @ M[:3, :3].T + M[:3, 3]
        Vs.append(co)
        Fs.append(tri.reshape(-1, 3).astype(np.int64) + off)
        off += len(co)
    if not Vs:
        V, F = np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    else:
        V, F = np.concatenate(Vs), np.concatenate(Fs)
    if with_uv:
        return V, F, (np.concatenate(UVs) if UVs else None)
    return V, F


def triangle_materials(objects) -> list[str] | None:
    """Material name per triangle, in mesh_arrays' triangle order ('' for an empty slot);
    None when no object has materials."""
    names, any_mat = [], False
    for obj, me in _evaluated_meshes(objects):
        idx = np.empty(len(me.loop_triangles), np.int32)
        me.loop_triangles.foreach_get("material_index", idx)
        slots = [s.material.name if s.material else "" for s in obj.material_slots] or [""]
        any_mat |= any(slots)
        names.extend(slots[min(i, len(slots) - 1)] for i in idx)
    return names if any_mat else None


def build_thermal_object(atlas, name: str, collection) -> bpy.types.Object:
    """A mesh object of the atlas geometry with the 'Thermal' UV map (world coordinates)."""
    me = bpy.data.meshes.new(name)
    V = np.asarray(atlas.vertices, dtype=np.float64)
    F = np.asarray(atlas.faces, dtype=np.int64)
    me.vertices.add(len(V))
    me.vertices.foreach_set("co", V.astype(np.float32).ravel())
    me.loops.add(F.size)
    me.loops.foreach_set("vertex_index", F.astype(np.int32).ravel())
    me.polygons.add(len(F))
    me.polygons.foreach_set("loop_start", (np.arange(len(F)) * 3).astype(np.int32))
    uv = me.uv_layers.new(name=UV_NAME)
    corner = atlas.uv[F.ravel()]
    uv.data.foreach_set("uv", np.stack([corner[:, 0], 1.0 - corner[:, 1]], 1)
                        .astype(np.float32).ravel())
    me.update(calc_edges=True)
    # nothing selected: "Selected Faces" (regions, orthophoto) means what the user picks.
    # (The selection lives in these attributes; foreach_set("select") on edges crashes
    # Blender 5.0.)
    for flags in (".select_vert", ".select_edge", ".select_poly"):
        attr = me.attributes.get(flags)
        if attr is not None:
            me.attributes.remove(attr)
    me.validate(clean_customdata=False)
    # what atlas_from_object needs to rebuild the engine's Atlas exactly
    a = me.attributes.new("thermal3d_chart", "INT", "FACE")
    a.data.foreach_set("value", np.asarray(atlas.chart, np.int32))
    a = me.attributes.new("thermal3d_vmap", "INT", "POINT")
    a.data.foreach_set("value", np.asarray(atlas.vertex_map, np.int32))
    me["thermal3d_atlas"] = {"width": int(atlas.width), "height": int(atlas.height),
                             "texel_size": float(atlas.texel_size),
                             "padding": int(atlas.padding)}
    obj = bpy.data.objects.new(name, me)
    collection.objects.link(obj)
    return obj


def active_thermal_object(context):
    """The active object when it is a thermal texture object (built by build_thermal_object),
    else None."""
    obj = context.active_object
    if obj is not None and obj.type == "MESH" and "thermal3d_atlas" in obj.data:
        return obj
    return None


def require_thermal_object(context):
    """The active thermal texture object (active_thermal_object); SurveyError saying which
    object to select when there is none."""
    from ..addon.errors import SurveyError

    obj = active_thermal_object(context)
    if obj is None:
        raise SurveyError("no thermal texture object is active.",
                          hint="Select the '... thermal' object made by Project Thermal "
                               "Images.")
    return obj


def atlas_from_object(obj):
    """The engine's Atlas of a textured object made by build_thermal_object (world space)."""
    from ..addon.errors import SurveyError
    from ..addon.texturing.atlas import Atlas

    me = obj.data if obj is not None else None
    if me is None or not hasattr(me, "get") or "thermal3d_atlas" not in me:
        raise SurveyError(f"'{getattr(obj, 'name', obj)}' is not a thermal texture object.",
                          hint="Select the '... thermal' object made by Project Thermal "
                               "Images.")
    info = me["thermal3d_atlas"]
    n, f = len(me.vertices), len(me.polygons)
    co = np.empty(n * 3, np.float32)
    me.vertices.foreach_get("co", co)
    M = np.array(obj.matrix_world, dtype=np.float64)
    V = co.reshape(-1, 3).astype(np.float64) @ M[:3, :3].T + M[:3, 3]
    F = np.empty(f * 3, np.int32)
    me.polygons.foreach_get("vertices", F)
    F = F.reshape(-1, 3).astype(np.int64)
    uvl = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers[UV_NAME].data.foreach_get("uv", uvl)
    uvl = uvl.reshape(-1, 2).astype(np.float64)
    uv = np.zeros((n, 2))
    uv[F.ravel()] = np.stack([uvl[:, 0], 1.0 - uvl[:, 1]], 1)
    chart = np.empty(f, np.int32)
    me.attributes["thermal3d_chart"].data.foreach_get("value", chart)
    vmap = np.empty(n, np.int32)
    me.attributes["thermal3d_vmap"].data.foreach_get("value", vmap)
    return Atlas(int(info["width"]), int(info["height"]), float(info["texel_size"]), V, F, uv,
                 vmap.astype(np.int64), chart.astype(np.int64), int(info["padding"]))


#: The refusal's hint of an operator with an Overwrite option (one file of the user's own
#: choosing, never replaced unless ticked).
OVERWRITE_FILE_HINT = "Tick Overwrite or choose another name; nothing was overwritten."
#: What to do when a .blend's output files are not where it expects them.
MOVED_HINT = ("Put the projection's output folder back where it was (or beside the .blend, "
              "as it was when projected), or project again.")


def exr_path(mat) -> str:
    """The file path of the material's temperature.exr (relative paths resolved against the
    .blend); SurveyError naming it when it is not there."""
    from ..addon.errors import SurveyError

    stored = mat.get("thermal3d_exr", "") if mat is not None else ""
    path = os.path.normpath(bpy.path.abspath(stored)) if stored else ""
    if not path or not os.path.isfile(path):
        raise SurveyError("the projection's temperature.exr is not found.", path or None,
                          hint=MOVED_HINT)
    return path


def relative_exr_paths(blend_path: str) -> int:
    """Record each thermal material's temperature.exr relative to the .blend about to be
    saved at ``blend_path`` ("//../out/temperature.exr"), as Blender records its own file
    paths, so a folder copied or moved with its .blend finds its files; a path on another
    drive stays absolute. Returns how many changed."""
    base = os.path.dirname(os.path.abspath(blend_path))
    changed = 0
    for mat in bpy.data.materials:
        stored = mat.get("thermal3d_exr")
        if not stored or (stored.startswith("//") and not bpy.data.filepath):
            continue            # relative to a .blend not saved yet: set for the new one
        try:
            rel = os.path.relpath(bpy.path.abspath(stored), base)
        except ValueError:          # another drive (Windows)
            continue
        new = "//" + rel.replace(os.sep, "/")
        if new != stored:
            mat["thermal3d_exr"] = new
            changed += 1
    return changed


def texture_of(obj) -> np.ndarray:
    """(H, W) float32 °C (rows top-down) of the object's Thermal 3D material's temperature
    image (the corrected one when a correction was applied)."""
    mat = next((m for m in obj.data.materials if m and "thermal3d_palette" in m), None)
    img = mat.node_tree.nodes["Temperature"].image if mat else None
    if img is None:
        from ..addon.errors import SurveyError

        raise SurveyError(f"'{obj.name}' has no Thermal 3D material.",
                          hint="Project the thermal images first.")
    return image_temperatures(img)


def image_temperatures(img) -> np.ndarray:
    """(H, W) float32 °C, rows top-down, NaN where the image's alpha marks no data;
    SurveyError naming the file when the image holds no pixels (an unpacked EXR that is not
    where the .blend expects it: the .blend moved without its output folder)."""
    W, H = img.size
    if W == 0 or H == 0 or not img.has_data:
        from ..addon.errors import SurveyError

        path = bpy.path.abspath(img.filepath) if img.filepath else None
        raise SurveyError(f"the temperatures of '{img.name}' are not in this .blend and their "
                          "file is not found.", path, hint=MOVED_HINT)
    px = np.empty(W * H * img.channels, np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(H, W, img.channels)[::-1]
    T = px[..., 0].copy()
    if img.channels == 4:
        T[px[..., 3] < 0.5] = np.nan
    return T


def float_image(name: str, T: np.ndarray) -> bpy.types.Image:
    """A packed Non-Color float image of T (°C; rows top-down as in the EXR), laid out like
    temperature.exr's Y/A channels: no-data texels hold -273.15 with alpha 0 (no NaN reaches
    a shader)."""
    H, W = T.shape
    img = bpy.data.images.new(name, W, H, alpha=True, float_buffer=True, is_data=True)
    img.colorspace_settings.name = "Non-Color"
    img.alpha_mode = "CHANNEL_PACKED"
    known = np.isfinite(T)
    Y = np.where(known, T, np.float32(-273.15)).astype(np.float32)
    rgba = np.zeros((H, W, 4), np.float32)
    rgba[..., 0] = Y
    rgba[..., 1] = Y
    rgba[..., 2] = Y
    rgba[..., 3] = known
    img.pixels.foreach_set(rgba[::-1].ravel())  # Blender rows start at the bottom
    img.pack()
    return img


def color_image(name: str, rgb: np.ndarray) -> bpy.types.Image:
    """A packed sRGB byte image from (H, W, 3) uint8 rows top-down."""
    H, W = rgb.shape[:2]
    img = bpy.data.images.new(name, W, H, alpha=False)
    rgba = np.ones((H, W, 4), np.float32)
    rgba[..., :3] = rgb / 255.0
    img.pixels.foreach_set(rgba[::-1].ravel())
    img.pack()
    return img


def use_nodes(mat) -> None:
    """Node materials: opt-in before Blender 5.0, always on (and deprecated to set) after."""
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True


def _mix(nt, name, fac, a, b):
    """A colour Mix node (ShaderNodeMix, RGBA): result = a (fac 0) .. b (fac 1)."""
    m = nt.nodes.new("ShaderNodeMix")
    m.data_type = "RGBA"
    m.name = m.label = name
    ins = [i for i in m.inputs if i.type == "RGBA"]
    nt.links.new(fac, m.inputs[0])
    for sock, src in zip(ins[:2], (a, b)):
        if hasattr(src, "links"):  # a socket
            nt.links.new(src, sock)
        else:
            sock.default_value = src
    return m, next(o for o in m.outputs if o.type == "RGBA")


def _compare(nt, name, op, value_socket, threshold):
    n = nt.nodes.new("ShaderNodeMath")
    n.operation = op
    n.name = n.label = name
    nt.links.new(value_socket, n.inputs[0])
    n.inputs[1].default_value = threshold
    return n


def _scaled(nt, name, a, factor):
    n = nt.nodes.new("ShaderNodeMath")
    n.operation = "MULTIPLY"
    n.name = n.label = name
    nt.links.new(a, n.inputs[0])
    n.inputs[1].default_value = factor
    return n


def _band_chain(nt, prefix: str, T, colour_in):
    """Nodes "<prefix> low/high/outside/inside/on/colour": ``colour_in``, or the chain's
    colour where low <= T <= high (inclusive) while "<prefix> on" multiplies by 1; off (0)
    by default. operators.display_scene sets the limits, the colour and "on"."""
    under = _compare(nt, f"{prefix} low", "LESS_THAN", T, 0.0)        # 1 where T < low
    over = _compare(nt, f"{prefix} high", "GREATER_THAN", T, 0.0)     # 1 where T > high
    outside = nt.nodes.new("ShaderNodeMath")
    outside.operation = "ADD"
    outside.name = outside.label = f"{prefix} outside"
    nt.links.new(under.outputs[0], outside.inputs[0])
    nt.links.new(over.outputs[0], outside.inputs[1])
    inside = _compare(nt, f"{prefix} inside", "LESS_THAN", outside.outputs[0], 0.5)
    on = _scaled(nt, f"{prefix} on", inside.outputs[0], 0.0)
    _, out = _mix(nt, f"{prefix} colour", on.outputs[0], colour_in, (0.0, 1.0, 1.0, 1.0))
    return out


#: Prefixes of the nodes _colour_rules makes (and earlier versions' rules had).
RULE_PREFIXES = ("Below ", "Above ", "Isotherm ", "Band ", "Alarm ")


def _colour_rules(nt, T, palette_colour, grey_colour=None):
    """Isotherm rest, out-of-range colours, isotherm bands and alarms on top of the palette
    colour, as nodes whose values operators.display_scene.apply_display sets (all off by
    default), in palettes.colorize_ex's order:

    the palette colour, or its grey ("Isotherm rest" 1: ``grey_colour``, the "Palette grey"
    table, else an RGB to BW of it); below (T < Min) -> 'Below colour', above (T > Max) ->
    'Above colour'; bands "Band 1" .. "Band MAX_BANDS" (a later one over an earlier one),
    then alarms "Alarm 1" .. "Alarm MAX_ALARMS", each an interval [low, high] of T with its
    colour (_band_chain)."""
    if grey_colour is None:
        grey = nt.nodes.new("ShaderNodeRGBToBW")
        grey.name = grey.label = "Isotherm grey"
        nt.links.new(palette_colour, grey.inputs[0])
        grey_colour = grey.outputs[0]
    rest_on = nt.nodes.new("ShaderNodeValue")
    rest_on.name = rest_on.label = "Isotherm rest"
    rest_on.outputs[0].default_value = 0.0
    _, shown = _mix(nt, "Isotherm rest mix", rest_on.outputs[0], palette_colour, grey_colour)
    lt = _compare(nt, "Below test", "LESS_THAN", T, 0.0)
    lt_on = _scaled(nt, "Below on", lt.outputs[0], 0.0)
    _, shown = _mix(nt, "Below colour", lt_on.outputs[0], shown, (0.0, 0.0, 0.0, 1.0))
    gt = _compare(nt, "Above test", "GREATER_THAN", T, 0.0)
    gt_on = _scaled(nt, "Above on", gt.outputs[0], 0.0)
    _, shown = _mix(nt, "Above colour", gt_on.outputs[0], shown, (1.0, 1.0, 1.0, 1.0))
    for k in range(1, MAX_BANDS + 1):
        shown = _band_chain(nt, f"Band {k}", T, shown)
    for k in range(1, MAX_ALARMS + 1):
        shown = _band_chain(nt, f"Alarm {k}", T, shown)
    return shown


def _grey_palette(nt, mat, palette_node, coordinate):
    """The "Palette grey" table beside the palette's (the grey of each entry, as
    palettes.colorize_ex draws the rest of isotherm bands), sampled at the same place."""
    lut = np.empty((LUT_SIZE, 4), np.float32)
    palette_node.image.pixels.foreach_get(lut.ravel())
    grey = nt.nodes.new("ShaderNodeTexImage")
    grey.name = grey.label = "Palette grey"
    grey.image = palette_image(f"{mat.name} palette grey",
                               grey_of(np.round(lut[:, :3] * 255).astype(np.uint8)))
    grey.interpolation = "Closest"
    grey.extension = "EXTEND"
    nt.links.new(coordinate, grey.inputs["Vector"])
    return grey


def rebuild_rules(mat) -> None:
    """Replace a material's colour rules by this version's (_colour_rules): a material made
    by an earlier version (one isotherm, no bands or alarms) shows the Display settings'
    bands and alarms after this. Its temperature, palette and output nodes are kept."""
    nt = mat.node_tree
    nodes = nt.nodes
    for n in [n for n in nodes if n.name.startswith(RULE_PREFIXES)]:
        nodes.remove(n)
    pal = nodes["Palette"]
    grey = nodes.get("Palette grey")
    if grey is None and pal.type == "TEX_IMAGE" and pal.image is not None \
            and pal.inputs["Vector"].links:
        grey = _grey_palette(nt, mat, pal, pal.inputs["Vector"].links[0].from_socket)
    shown = _colour_rules(nt, nodes["Temperature"].outputs["Color"], pal.outputs["Color"],
                          grey.outputs["Color"] if grey is not None else None)
    nt.links.new(shown, colour_socket(nodes["No data"]))


def thermal_material(temperature: bpy.types.Image, vmin: float, vmax: float,
                     palette: str = "iron", reverse: bool = False):
    """Material: temperature image (Non-Color, Closest) -> Map Range [vmin, vmax] onto the
    palette image's texel centres -> palette lookup (256 x 1 sRGB image, Closest: the colour
    colorize and the legend give the same temperature) -> out-of-range / isotherm rules ->
    Emission (what the viewport shows, live with the range; operators.display_scene). glTF
    exports get the palette as a base-colour texture from the export hook
    (operators.gltf_export), not from these nodes."""
    mat = bpy.data.materials.new(MATERIAL_NAME)
    use_nodes(mat)
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    uvn = nt.nodes.new("ShaderNodeUVMap")
    uvn.uv_map = UV_NAME
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.name = tex.label = "Temperature"
    tex.image = temperature
    tex.interpolation = "Closest"
    tex.extension = "EXTEND"
    rng = nt.nodes.new("ShaderNodeMapRange")
    rng.name = rng.label = "Range"
    rng.clamp = True
    rng.inputs["From Min"].default_value = vmin
    rng.inputs["From Max"].default_value = vmax
    rng.inputs["To Min"].default_value, rng.inputs["To Max"].default_value = lut_coordinates()
    uv = nt.nodes.new("ShaderNodeCombineXYZ")
    uv.name = uv.label = "Palette coordinate"
    uv.inputs["Y"].default_value = 0.5
    lut = nt.nodes.new("ShaderNodeTexImage")
    lut.name = lut.label = "Palette"
    lut.image = palette_image(f"{mat.name} palette", palette_lut(palette, LUT_SIZE, reverse))
    lut.interpolation = "Closest"
    lut.extension = "EXTEND"
    emit = nt.nodes.new("ShaderNodeEmission")
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    add = nt.nodes.new("ShaderNodeMixShader")
    add.inputs["Fac"].default_value = 0.0  # 0: emission (palette, unlit) only
    links = nt.links
    links.new(uvn.outputs["UV"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], rng.inputs["Value"])
    links.new(rng.outputs["Result"], uv.inputs["X"])
    links.new(uv.outputs["Vector"], lut.inputs["Vector"])
    grey_lut = _grey_palette(nt, mat, lut, uv.outputs["Vector"])
    colour = _colour_rules(nt, tex.outputs["Color"], lut.outputs["Color"],
                           grey_lut.outputs["Color"])
    grey = (*srgb_to_linear(np.asarray(NO_DATA_RGB) / 255.0), 1.0)  # as colorize's no data
    nodata, shown = _mix(nt, "No data", tex.outputs["Alpha"], grey, colour)
    links.new(shown, emit.inputs["Color"])
    links.new(emit.outputs["Emission"], add.inputs[1])
    links.new(bsdf.outputs["BSDF"], add.inputs[2])
    links.new(add.outputs["Shader"], out.inputs["Surface"])
    mat["thermal3d_range"] = [vmin, vmax]
    mat["thermal3d_palette"] = palette
    mat["thermal3d_reverse"] = bool(reverse)
    return mat


def sync_display(scene, material, vmin: float, vmax: float) -> tuple[float, float]:
    """Tie a new thermal material to the scene's Display settings: a locked range is kept
    (and applied to the material), otherwise the settings take the new data range."""
    s = scene.thermal3d_display
    if not s.lock:
        s["range_min"], s["range_max"] = float(vmin), float(vmax)  # no update storm
    apply_display(s, [material])
    return s.range_min, s.range_max


def add_thermal_object(job, sources, collection, scene, exr: str, palette: str = "iron",
                       reverse: bool = False) -> bpy.types.Object:
    """The textured object of a job (addon.pipeline.JobResult) in ``collection``: the atlas
    mesh "<source> thermal" with a palette material on the shown temperatures, the sources
    hidden, the scene's Display settings taking the palette and the job's range (unless the
    range is locked), the view transform set to Standard (use_thermal_view), temperatures
    shown in °C on a scene's first thermal object (properties.prefer_celsius). The shown
    temperatures are packed into the .blend (a self-contained file: it opens anywhere, and
    Cycles renders them; Cycles reading temperature.exr itself would take its first
    channels, not Y). ``exr`` is kept as the material's record of its file. Both front ends
    build it so."""
    name = (sources[0].name if sources else "mesh") + " thermal"
    obj = build_thermal_object(job.texturing.atlas, name, collection)
    if sources:
        obj["thermal3d_source"] = sources[0].name
    for o in sources:
        o.hide_set(True)
        o.hide_render = True
    temperature = float_image(f"{name} temperature", job.shown)
    mat = thermal_material(temperature, job.vmin, job.vmax, palette=palette, reverse=reverse)
    mat["thermal3d_exr"] = exr
    obj.data.materials.append(mat)
    s = scene.thermal3d_display
    s["palette"] = list(PALETTES).index(palette_name(palette))
    s["reverse"] = bool(reverse)
    sync_display(scene, mat, job.vmin, job.vmax)
    use_thermal_view(scene)
    prefer_celsius(scene)
    return obj
