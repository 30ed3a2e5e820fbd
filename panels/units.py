"""Draw helpers for temperatures: a °C property is drawn as its kelvin companion (unit
'TEMPERATURE', shown in the scene's temperature unit) where the scene has a unit system, and
as itself, with its °C label, where it has none (Blender would show the companion's raw
kelvin). The companions: operators.properties.kelvin_companion. Used by the panels and by the
operators' own draw()."""

from __future__ import annotations

from ..operators.properties import kelvin_name


def temperature_prop(scene, data, prop: str) -> str:
    """The property of `data` to draw for `prop`: its kelvin companion when the scene has a
    unit system and `data` has one, else `prop` (also for a property that is no temperature,
    so any property may be passed)."""
    if scene.unit_settings.system != "NONE":
        companion = kelvin_name(prop)
        if hasattr(data, companion):
            return companion
    return prop


def prop_temperature(layout, context, data, prop: str, **kw) -> None:
    """layout.prop() of `prop`, or of its companion (temperature_prop)."""
    layout.prop(data, temperature_prop(context.scene, data, prop), **kw)
