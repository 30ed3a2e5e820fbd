"""Sidebar panels ("Thermal" tab in the 3D viewport and in the Image Editor) and overlays."""

from . import display, inspect, overlay, radiometry, survey, thermogram, thermogram_overlay

_modules = (survey, display, radiometry, inspect, overlay, thermogram, thermogram_overlay)


def register():
    for m in _modules:
        m.register()


def unregister():
    for m in reversed(_modules):
        m.unregister()
