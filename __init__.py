"""Thermal 3D: thermal (infrared) texturing and inspection of 3D models in Blender.

register()/unregister() only; the engine is in addon/, Blender glue in operators/ and panels/.
"""

from .operators.gltf_export import glTF2ExportUserExtension  # noqa: F401 - glTF export hook


def register():
    from . import operators, panels

    operators.register()
    panels.register()


def unregister():
    from . import operators, panels

    panels.unregister()
    operators.unregister()
