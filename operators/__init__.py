"""Blender operators: thin glue between the scene and the engine in addon/. Besides the
operators: the scene's settings (properties), and the scene code the operators and the batch
share (survey_scene: surveys and cameras; thermal_scene: thermal objects, images, materials;
display_scene: the display settings in the materials' nodes; gltf_export: the glTF hook)."""

from . import (
    convert_images,
    deliver,
    display,
    import_survey,
    inspect,
    probe,
    project,
    properties,
    radiometry,
    report,
    rig,
    thermogram,
    validation,
)

# the settings first: the panels (registered after the operators) draw them
_modules = (properties, import_survey, rig, project, inspect, validation, radiometry, probe,
            display, deliver, report, convert_images, thermogram)


def register():
    for m in _modules:
        m.register()


def unregister():
    for m in reversed(_modules):
        m.unregister()
