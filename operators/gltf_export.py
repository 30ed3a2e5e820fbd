"""glTF/GLB export of a thermal object: Blender's own glTF exporter plus an export hook.

``export_thermal_glb(obj, path)`` writes the '... thermal' object made by the projection as a
GLB with

* the mesh, TEXCOORD_0 = the 'Thermal' UV layout (addresses temperature.exr like any glTF
  texture);
* the colour-mapped base-colour texture for the material's palette, direction and range
  (KHR_materials_unlit: the colours are data, every viewer shows them as they are);
* the temperature data texture (lossless RGB PNG, 24-bit integer per texel, NEAREST sampler;
  ``addon/formats/gltf.py``, ``docs/gltf.md``) and the colour-bar legend PNG;
* the metadata in ``asset.extras.thermal3d`` (and a pointer to the data texture in the
  material's ``extras.thermal3d``).

The data texture, legend and metadata enter through ``glTF2ExportUserExtension``: Blender's
glTF exporter (4.2 and later; same mechanism in 5.0) instantiates a class of that name found
on every enabled add-on module (``sys.modules[name]`` for each ``preferences.addons`` key, so
the extension's package ``__init__`` exposes it) and calls its hooks:

* ``gather_asset_hook(asset, export_settings)``: right after the exporter makes the asset and
  before it flattens it, so images (whose ``bufferView`` is exporter BinaryData) and textures
  placed in ``asset.extras`` become GLB buffer views and indices;
* ``gather_material_hook(material, blender_material, export_settings)``;
* ``gather_gltf_extensions_hook(gltf, export_settings)``: after flattening, where indices of
  the base-colour texture and of the material are known.

Two ways in, one deliverable:

* ``export_thermal_glb`` (the batch, *Export Thermal glTF*, the viewer): a pending export of
  this module copy; it exports a copy of the object with an unlit material on the palette
  texture and checks the written file afterwards (the exporter logs and swallows hook
  exceptions). When the package is not an enabled add-on (the batch script running from a
  checkout), it is listed in the add-on preferences for the duration of the export only, so
  the exporter finds the hook.
* Blender's own *File > Export > glTF 2.0* of a scene holding thermal objects: no pending
  export; ``gather_material_hook`` rewrites each Thermal 3D material the exporter gathered
  (whatever it made of the node tree: an emissive texture baked from the temperature image)
  into what ``export_thermal_glb`` writes: KHR_materials_unlit on the palette texture of the
  material's current palette and range, the temperature data texture and the metadata
  (``asset.extras.thermal3d`` for the first thermal material, inline in the material's
  ``extras.thermal3d.metadata`` for further ones). Other materials are left alone.
"""

from __future__ import annotations

import importlib
import json
import os
import sys

from ..addon.errors import SurveyError
from ..addon.formats import gltf as gltf_data
from ..addon.formats.png import encode_png

#: The export in progress in this module copy (set only around bpy.ops.export_scene.gltf).
_PENDING = None

_NEAREST, _CLAMP = 9728, 33071
_PACKAGE = __name__.rsplit(".", 2)[0]  # "<package>.operators.gltf_export" -> "<package>"


class _Export:
    def __init__(self, meta, data_png, legend_png, material_name):
        self.meta = meta
        self.data_png = data_png
        self.legend_png = legend_png
        self.material_name = material_name
        self.errors: list[str] = []
        self.asset_done = False
        self.material_done = False
        self.final_done = False


def _io_modules(obj):
    """(gltf2_io module, BinaryData class) of the running exporter, found from one of its
    objects: ``io/exp/binary_data.py`` since 4.3, ``io/exp/gltf2_io_binary_data.py`` in 4.2."""
    modname = type(obj).__module__
    io = sys.modules[modname]
    root = modname.rsplit(".io.com.", 1)[0]
    for sub in (".io.exp.binary_data", ".io.exp.gltf2_io_binary_data"):
        try:
            return io, importlib.import_module(root + sub).BinaryData
        except ImportError:
            continue
    raise ImportError(f"no BinaryData module in the glTF exporter '{root}'")


class glTF2ExportUserExtension:  # noqa: N801 - the name Blender's glTF exporter looks up
    """Export hook of Thermal 3D: the pending export_thermal_glb, or each Thermal 3D material
    of any other glTF export (the exporter makes one instance per export)."""

    def __init__(self):
        self.pending = _PENDING
        self.own = 0  # Thermal 3D materials rewritten in this export (no pending export)

    def _job(self):
        return self.pending if self.pending is not None else _PENDING

    def gather_asset_hook(self, asset, export_settings):
        job = self._job()
        if job is None:
            return
        try:
            _attach_metadata(asset, job, asset)
            job.asset_done = True
        except Exception as e:  # the exporter would swallow it: keep it for the caller
            job.errors.append(f"gather_asset_hook: {type(e).__name__}: {e}")
            raise

    def gather_material_hook(self, gltf2_material, blender_material, export_settings):
        job = self._job()
        if job is None:
            if blender_material is not None and "thermal3d_palette" in blender_material:
                try:
                    self._rewrite(gltf2_material, blender_material)
                except Exception as e:
                    print(f"Thermal 3D: the glTF material of '{blender_material.name}' "
                          f"keeps no temperatures: {type(e).__name__}: {e}")
                    raise
            return
        if getattr(blender_material, "name", None) != job.material_name:
            return
        extras = gltf2_material.extras if isinstance(gltf2_material.extras, dict) else {}
        extras[gltf_data.EXTRAS_KEY] = {
            "temperatureTexture": job.meta["temperature"]["texture"],
            "metadata": "asset.extras." + gltf_data.EXTRAS_KEY,
        }
        gltf2_material.extras = extras
        job.material_done = True

    def _rewrite(self, gltf2_material, blender_material):
        """Blender's own export of a Thermal 3D material -> the deliverable's material."""
        from . import thermal_scene

        img = blender_material.node_tree.nodes["Temperature"].image
        job, rgb = prepare_export(blender_material, thermal_scene.image_temperatures(img))
        io, BinaryData = _io_modules(gltf2_material)
        ext = importlib.import_module(type(gltf2_material).__module__.rsplit(".", 1)[0]
                                      + ".gltf2_io_extensions")
        _attach_metadata(None, job, gltf2_material)
        colour = io.Image(buffer_view=BinaryData(encode_png(rgb)), extensions=None,
                          extras=None, mime_type="image/png", name=f"{img.name} colour",
                          uri=None)
        sampler = io.Sampler(extensions=None, extras=None, mag_filter=None, min_filter=None,
                             name=None, wrap_s=_CLAMP, wrap_t=_CLAMP)
        texture = io.Texture(extensions=None, extras=None, name=None, sampler=sampler,
                             source=colour)
        gltf2_material.pbr_metallic_roughness = io.MaterialPBRMetallicRoughness(
            base_color_factor=None, metallic_factor=0.0, roughness_factor=0.9,
            metallic_roughness_texture=None, extensions=None, extras=None,
            base_color_texture=io.TextureInfo(extensions=None, extras=None, index=texture,
                                              tex_coord=0))
        gltf2_material.extensions = {"KHR_materials_unlit": ext.Extension(
            "KHR_materials_unlit", {}, required=False)}
        gltf2_material.emissive_factor = gltf2_material.emissive_texture = None
        gltf2_material.normal_texture = gltf2_material.occlusion_texture = None
        gltf2_material.alpha_mode = gltf2_material.alpha_cutoff = None
        extras = gltf2_material.extras if isinstance(gltf2_material.extras, dict) else {}
        # the whole metadata rides with the material, whose traversal (after this hook)
        # makes its images buffer views; the asset was traversed before any material, so the
        # first thermal material's metadata moves to asset.extras in the last hook
        extras[gltf_data.EXTRAS_KEY] = {
            "temperatureTexture": job.meta["temperature"]["texture"], "metadata": job.meta}
        gltf2_material.extras = extras
        self.own += 1

    def gather_gltf_extensions_hook(self, gltf, export_settings):
        job = self._job()
        if job is None and not self.own:
            return
        try:
            top = (gltf.asset.extras or {}).get(gltf_data.EXTRAS_KEY) \
                if isinstance(gltf.asset.extras, dict) else None
            for i, mat in enumerate(gltf.materials or []):
                mine = mat.extras.get(gltf_data.EXTRAS_KEY) if isinstance(mat.extras, dict) \
                    else None
                if not isinstance(mine, dict):
                    continue
                meta = mine["metadata"] if isinstance(mine.get("metadata"), dict) else top
                if meta is None:
                    continue
                if top is None:  # Blender's own export: the first thermal material's metadata
                    top = meta
                    extras = gltf.asset.extras if isinstance(gltf.asset.extras, dict) else {}
                    extras[gltf_data.EXTRAS_KEY] = meta
                    gltf.asset.extras = extras
                    mine["metadata"] = "asset.extras." + gltf_data.EXTRAS_KEY
                meta["material"] = i
                pbr = mat.pbr_metallic_roughness
                tex = getattr(pbr, "base_color_texture", None) if pbr else None
                if tex is not None and isinstance(tex.index, int):
                    meta["display"]["baseColorTexture"] = tex.index
            if job is not None:
                job.final_done = True
        except Exception as e:
            if job is not None:
                job.errors.append(f"gather_gltf_extensions_hook: {type(e).__name__}: {e}")
            raise


def _attach_metadata(asset, job, owner) -> None:
    """Turn the job's PNGs into exporter images and textures inside its metadata (the
    exporter makes them buffer views when it traverses what holds them), and place the
    metadata in ``asset.extras`` (when an asset is given). ``owner``: any exporter object,
    to find the exporter's classes."""
    if job.meta["temperature"]["image"] is not None:
        return
    io, BinaryData = _io_modules(owner)
    sampler = io.Sampler(extensions=None, extras=None, mag_filter=_NEAREST,
                         min_filter=_NEAREST, name="thermal3d nearest",
                         wrap_s=_CLAMP, wrap_t=_CLAMP)
    data_img = io.Image(buffer_view=BinaryData(job.data_png), extensions=None,
                        extras=None, mime_type="image/png",
                        name="thermal3d temperature", uri=None)
    data_tex = io.Texture(extensions=None, extras=None, name="thermal3d temperature",
                          sampler=sampler, source=data_img)
    meta = job.meta
    meta["temperature"]["texture"] = data_tex
    meta["temperature"]["image"] = data_img
    if meta.get("legend") is not None and job.legend_png:
        meta["legend"]["image"] = io.Image(
            buffer_view=BinaryData(job.legend_png), extensions=None, extras=None,
            mime_type="image/png", name="thermal3d legend", uri=None)
    if asset is not None:
        extras = asset.extras if isinstance(asset.extras, dict) else {}
        extras[gltf_data.EXTRAS_KEY] = meta
        asset.extras = extras


# --------------------------------------------------------------------------- export

def _thermal_material(obj):
    mat = next((m for m in obj.data.materials if m and "thermal3d_palette" in m), None)
    if mat is None:
        raise SurveyError(f"'{obj.name}' has no Thermal 3D material.",
                          hint="Project the thermal images first.")
    return mat


def _exr_header(path: str) -> dict:
    """The ``thermal3d:*`` header attributes of temperature.exr ({} when unreadable)."""
    if not path or not os.path.isfile(path):
        return {}
    try:
        import OpenEXR

        header = dict(OpenEXR.File(path, header_only=True).header())
        if not any(str(k).startswith("thermal3d:") for k in header):
            raise ValueError("no thermal3d attributes")
    except Exception:
        try:
            from ..addon.formats.exr import read_exr

            header = read_exr(path)[1]
        except Exception:
            return {}
    out = {}
    for k, v in header.items():
        if str(k).startswith("thermal3d:"):
            out[str(k)] = v.decode("utf-8") if isinstance(v, bytes) else v
    return out


def _json_attr(attrs, key):
    try:
        return json.loads(attrs[key]) if attrs.get(key) else None
    except (TypeError, ValueError):
        return attrs.get(key)


def _unlit_material(name, image):
    """Image Texture colour straight into the material output: Blender's glTF exporter writes
    this as KHR_materials_unlit with the image as base-colour texture."""
    import bpy

    from .thermal_scene import UV_NAME, use_nodes

    mat = bpy.data.materials.new(name)
    use_nodes(mat)
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    uvn = nt.nodes.new("ShaderNodeUVMap")
    uvn.uv_map = UV_NAME
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.extension = "EXTEND"
    nt.links.new(uvn.outputs["UV"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], out.inputs["Surface"])
    return mat


def _ensure_hook_visible(prefs):
    """Make Blender's glTF exporter find this package's hook: an add-on entry for it while
    the export runs when the package is not an enabled add-on. Returns the entry to remove
    afterwards (or None)."""
    mod = sys.modules.get(_PACKAGE)
    if mod is None or not hasattr(mod, "glTF2ExportUserExtension"):
        raise SurveyError(f"the Thermal 3D package '{_PACKAGE}' does not expose its glTF "
                          "export hook.", hint="Reinstall the extension.")
    if _PACKAGE in prefs.addons.keys():
        return None
    entry = prefs.addons.new()
    entry.module = _PACKAGE
    return entry


def prepare_export(mat, T, *, palette: str | None = None, reverse: bool | None = None,
                   vrange=None, legend_size=(120, 600), survey_date: str | None = None,
                   extra: dict | None = None):
    """(_Export, rgb (H, W, 3) uint8 palette texture) of a Thermal 3D material and its
    temperatures T (°C, rows top-down): the metadata, data texture and legend both export
    paths write. Defaults from the material: palette / reverse / range = its display
    settings (``thermal3d_palette``, ``thermal3d_reverse``, ``thermal3d_range``); fusion,
    parameters, correction and survey images from the header of its temperature.exr."""
    import bpy

    from ..addon.display.colorbar import legend_image
    from ..addon.display.palettes import colorize_ex, percentile_range
    from .display_scene import display_unit, rules_of

    palette = palette or str(mat.get("thermal3d_palette", "iron"))
    reverse = bool(mat.get("thermal3d_reverse", False)) if reverse is None else bool(reverse)
    if vrange is None:
        vrange = tuple(mat["thermal3d_range"]) if "thermal3d_range" in mat else \
            percentile_range(T)
    lo, hi = (float(v) for v in vrange)
    exr = bpy.path.abspath(mat.get("thermal3d_exr", "")) if mat.get("thermal3d_exr") else ""
    attrs = _exr_header(exr)
    if "thermal3d_correction" in mat:  # set by Apply Correction ('' after Revert)
        correction = _json_attr({"c": mat["thermal3d_correction"]}, "c")
        channel = None if correction else "T"
    else:
        correction = _json_attr(attrs, "thermal3d:correction")
        channel = "T_corrected" if correction else "T"
    fusion = None
    if attrs.get("thermal3d:fusion"):
        fusion = {"mode": attrs.get("thermal3d:fusion"),
                  "formula": attrs.get("thermal3d:formula"),
                  "parameters": _json_attr(attrs, "thermal3d:parameters"),
                  "computedWith": attrs.get("thermal3d:software")}
    images = _json_attr(attrs, "thermal3d:images")
    date = survey_date or attrs.get("thermal3d:survey_date") or attrs.get("thermal3d:date")
    # what the model shows over the palette (isotherm bands, alarms, out-of-range colours),
    # in the legend's unit the scene shows now
    rules = rules_of(mat)
    kw = rules.colorize_kwargs()
    unit = display_unit(bpy.context.scene)
    legend = legend_image(lo, hi, palette, int(legend_size[0]), int(legend_size[1]),
                          reverse=reverse, units=unit, **kw) if legend_size else None
    meta = gltf_data.build_metadata(
        T, palette=palette, reverse=reverse, vrange=(lo, hi),
        legend_size=(legend.shape[1], legend.shape[0]) if legend is not None else None,
        quantity="corrected" if correction else "apparent", exr_channel=channel,
        fusion=fusion, correction=correction, survey_date=date,
        images=images if isinstance(images, list) else None,
        exr=os.path.basename(exr) if exr else None,
        extra={**(extra or {}), "overlay": {**rules.record(), "units": unit}})
    job = _Export(meta, gltf_data.data_texture_png(T),
                  encode_png(legend) if legend is not None else None, "")
    return job, colorize_ex(T, lo, hi, palette, reverse, **kw)


def export_thermal_glb(obj, path: str, *, temperatures=None, palette: str | None = None,
                       reverse: bool | None = None, vrange=None, legend_size=(120, 600),
                       survey_date: str | None = None, extra: dict | None = None) -> dict:
    """Write ``obj`` (a thermal texture object) as GLB at ``path`` (replacing it: callers
    check for existing outputs) and return the metadata as written (``asset.extras.thermal3d``
    with the glTF indices filled in). Temperatures default to the object's material's
    temperature image (the corrected one after *Apply Correction*); the other defaults as
    prepare_export.
    """
    import bpy

    from . import thermal_scene

    global _PENDING
    mat = _thermal_material(obj)
    T = thermal_scene.texture_of(obj) if temperatures is None else temperatures
    job, rgb = prepare_export(mat, T, palette=palette, reverse=reverse, vrange=vrange,
                              legend_size=legend_size, survey_date=survey_date, extra=extra)
    colour = thermal_scene.color_image("thermal3d colour", rgb)
    tmp_mat = _unlit_material("Thermal 3D (glTF)", colour)
    job.material_name = tmp_mat.name
    dup = obj.copy()
    dup.data = obj.data.copy()
    dup.data.materials.clear()
    dup.data.materials.append(tmp_mat)
    scene = bpy.context.scene
    layer = bpy.context.view_layer
    # the user's selection, taken before the copy joins the scene (a copy of a selected
    # object comes in selected, and is gone when the selection is given back)
    active, selected = layer.objects.active, [o.name for o in layer.objects if o.select_get()]
    scene.collection.objects.link(dup)
    names = (obj.name, obj.data.name)
    tmp = path + ".tmp.glb"
    prefs = bpy.context.preferences
    entry = None
    try:
        # the GLB's node and mesh carry the object's own names
        obj.name, obj.data.name = names[0] + " (exporting)", names[1] + " (exporting)"
        dup.name, dup.data.name = names
        for o in layer.objects:
            o.select_set(False)
        dup.select_set(True)
        layer.objects.active = dup
        entry = _ensure_hook_visible(prefs)
        _PENDING = job
        bpy.ops.export_scene.gltf(filepath=tmp, export_format="GLB", use_selection=True,
                                  export_apply=False, export_texcoords=True,
                                  export_normals=True, export_materials="EXPORT")
        _PENDING = None
        written = _check_written(tmp, job)
        os.replace(tmp, path)
        return written
    finally:
        _PENDING = None
        if entry is not None:
            prefs.addons.remove(entry)
        if os.path.exists(tmp):
            os.remove(tmp)
        me = dup.data
        bpy.data.objects.remove(dup)
        bpy.data.meshes.remove(me)
        obj.name, obj.data.name = names
        bpy.data.materials.remove(tmp_mat)
        bpy.data.images.remove(colour)
        for name in selected:
            o = layer.objects.get(name)
            if o is not None:
                o.select_set(True)
        layer.objects.active = active


def _check_written(path: str, job: _Export) -> dict:
    """The metadata of the GLB just written; SurveyError when the hook did not run fully."""
    with open(path, "rb") as f:
        gltf, _ = gltf_data.parse_glb(f.read())
    problem = "; ".join(job.errors)
    if not problem and not (job.asset_done and job.material_done and job.final_done):
        problem = "the Thermal 3D export hook was not called by Blender's glTF exporter"
    meta = (gltf.get("asset", {}).get("extras") or {}).get(gltf_data.EXTRAS_KEY)
    if not problem and meta is None:
        problem = "asset.extras.thermal3d is missing"
    if not problem:
        refs = [meta["temperature"]["texture"], meta["temperature"]["image"],
                meta["display"]["baseColorTexture"], meta["material"]]
        if meta.get("legend") is not None:
            refs.append(meta["legend"]["image"])
        if not all(isinstance(r, int) for r in refs):
            problem = f"unresolved glTF references in the metadata: {refs}"
    if problem:
        raise SurveyError(f"the glTF export is incomplete: {problem}.", path,
                          hint="Report this with your Blender version; the glTF exporter's "
                               "hook interface may have changed.")
    return meta
