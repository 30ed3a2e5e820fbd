"""Thermal > Radiometry: emissivity / reflected-temperature correction of a thermal texture.

Non-destructive: the apparent temperatures (the projected EXR) are never changed. "Apply
Correction" derives a corrected temperature image from them with the scene's Radiometry
settings (emissivity per material of the source mesh, reflected temperature, the values the
images were computed with, band or broadband model, optional Fresnel view angle) and points
the material at it; "Revert" points it back. What was applied is recorded on the material.
"""

from __future__ import annotations

import json

import bpy
import numpy as np

from ..addon import pipeline
from ..addon.errors import SurveyError
from ..addon.formats.exr import read_exr
from ..addon.texturing.atlas import rasterize
from . import thermal_scene

_thermal_object = thermal_scene.active_thermal_object


def _material(obj):
    return next((m for m in obj.data.materials if m and "thermal3d_palette" in m), None)


def _apparent_image(mat):
    """The projected (apparent) temperature image of a Thermal 3D material."""
    name = mat.get("thermal3d_apparent")
    img = bpy.data.images.get(name) if name else None
    return img or mat.node_tree.nodes["Temperature"].image


def _image_array(img) -> np.ndarray:
    return thermal_scene.image_temperatures(img)


def corrected_texture(obj, settings) -> tuple[np.ndarray, dict]:
    """(H, W) corrected °C texture of a thermal object and the record of what was applied."""
    mat = _material(obj)
    if mat is None:
        raise SurveyError(f"'{obj.name}' has no Thermal 3D material.",
                          hint="Project the thermal images first.")
    apparent = _image_array(_apparent_image(mat))
    atlas = thermal_scene.atlas_from_object(obj)
    surface = rasterize(atlas)
    T = apparent[surface.rows, surface.cols].astype(np.float64)
    src = bpy.data.objects.get(obj.get("thermal3d_source", ""))
    mats = thermal_scene.triangle_materials([src]) if src is not None else None
    correction = correction_of(settings)
    angle = distance = None
    if settings.view_angle or settings.use_atmosphere:
        path = thermal_scene.exr_path(mat)      # the view angles and distances
        ch = read_exr(path)[0]
        angle = ch["angle"][surface.rows, surface.cols]
        if settings.use_atmosphere:
            if "distance" not in ch:
                raise SurveyError("this temperature.exr has no distance channel.", path,
                                  hint="Project again with this version.")
            distance = ch["distance"][surface.rows, surface.cols]
    Tc = correction.apply(T, surface.face, angle, distance, mats, len(atlas.faces))
    out = np.full(apparent.shape, np.nan, np.float32)
    out[surface.rows, surface.cols] = Tc
    return out, correction.record()


#: The label of each checked setting (addon.limits keys), for the messages.
LABELS = {"emissivity": "Emissivity", "image_emissivity": "Image ε",
          "reflected_C": "Reflected T (°C)", "image_reflected_C": "Image Reflected T (°C)",
          "humidity_percent": "Humidity (%)", "atmosphere_C": "Air T (°C)"}


def correction_of(settings) -> pipeline.Correction:
    """The scene's Radiometry settings as the pipeline's correction: the one the batch's flags
    give for the same values (Blender keeps float properties in single precision: 0.9 is
    0.8999999762 there, and is taken back as the 0.9 typed)."""
    def typed(v):
        return float(np.format_float_positional(np.float32(v), unique=True, trim="-"))

    c = pipeline.Correction(
        reflected_C=typed(settings.reflected_C), emissivity=typed(settings.emissivity),
        materials={e.material: typed(e.emissivity) for e in settings.materials if e.material},
        model=settings.model.lower(), image_emissivity=typed(settings.image_emissivity),
        image_reflected_C=typed(settings.image_reflected_C) if settings.use_image_reflected
        else None,
        view_angle=bool(settings.view_angle),
        view_angle_model="glass-table" if settings.view_angle_model == "GLASS_TABLE"
        else "fresnel",
        humidity_percent=typed(settings.humidity) if settings.use_atmosphere else None,
        atmosphere_C=typed(settings.atmosphere_C) if settings.use_atmosphere else None)
    c.check(LABELS)
    return c


class THERMAL3D_OT_correction_apply(bpy.types.Operator):
    """Derive object temperatures from the apparent ones with the Radiometry settings
    (emissivity, reflected temperature); the projected values are kept"""

    bl_idname = "thermal3d.correction_apply"
    bl_label = "Apply Correction"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _thermal_object(context) is not None

    def execute(self, context):
        obj = _thermal_object(context)
        try:
            T, record = corrected_texture(obj, context.scene.thermal3d_radiometry)
        except (SurveyError, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        mat = _material(obj)
        tex = mat.node_tree.nodes["Temperature"]
        if "thermal3d_apparent" not in mat:
            mat["thermal3d_apparent"] = tex.image.name
        old = bpy.data.images.get(mat.get("thermal3d_corrected", ""))
        img = thermal_scene.float_image(f"{obj.name} corrected", T)
        tex.image = img
        if old is not None and old.users == 0:
            bpy.data.images.remove(old)
        mat["thermal3d_corrected"] = img.name
        mat["thermal3d_correction"] = json.dumps(record)
        f = np.isfinite(T)
        self.report({"INFO"}, f"Corrected: {np.nanmin(T):.2f} to {np.nanmax(T):.2f} °C over "
                              f"{int(f.sum())} texels")
        return {"FINISHED"}


class THERMAL3D_OT_correction_revert(bpy.types.Operator):
    """Show the apparent (projected) temperatures again"""

    bl_idname = "thermal3d.correction_revert"
    bl_label = "Revert Correction"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = _thermal_object(context)
        mat = _material(obj) if obj else None
        return mat is not None and "thermal3d_apparent" in mat

    def execute(self, context):
        mat = _material(_thermal_object(context))
        mat.node_tree.nodes["Temperature"].image = _apparent_image(mat)
        mat["thermal3d_correction"] = ""
        return {"FINISHED"}


class THERMAL3D_OT_material_emissivity_sync(bpy.types.Operator):
    """List the source mesh's materials so each can get its own emissivity"""

    bl_idname = "thermal3d.material_emissivity_sync"
    bl_label = "List Materials"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s = context.scene.thermal3d_radiometry
        have = {e.material for e in s.materials}
        names = sorted({m.name for o in context.scene.objects if o.type == "MESH"
                        for m in o.data.materials if m and "thermal3d_palette" not in m})
        for n in names:
            if n not in have:
                e = s.materials.add()
                e.material = n
                e.emissivity = s.emissivity
        return {"FINISHED"}


classes = (THERMAL3D_OT_correction_apply, THERMAL3D_OT_correction_revert,
           THERMAL3D_OT_material_emissivity_sync)

# Blender's own helper: registers in order, unregisters in reverse
register, unregister = bpy.utils.register_classes_factory(classes)
