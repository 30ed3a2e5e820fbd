"""Display units of temperatures: °C, K or °F. No bpy.

Temperatures are stored and computed in °C everywhere (texels, files, report.json); only
what is shown (legend and colour-bar labels, the viewport colour bar) is converted:
shown = T_C · factor + offset, a linear map, so a colour bar's tick positions do not depend on
the unit. Keys: "C", "K", "F" (``unit_key`` also takes "°C", "degC", "kelvin", ...).
"""

from __future__ import annotations

import numpy as np

#: key -> (label, factor, offset): shown = °C · factor + offset
UNITS = {"C": ("°C", 1.0, 0.0), "K": ("K", 1.0, 273.15), "F": ("°F", 1.8, 32.0)}

_ALIASES = {"c": "C", "°c": "C", "degc": "C", "celsius": "C", "k": "K", "kelvin": "K",
            "f": "F", "°f": "F", "degf": "F", "fahrenheit": "F"}


def unit_key(units) -> str:
    """"C", "K" or "F" for a unit as a user or a caller may write it ("°C", "degF", "kelvin",
    Blender's "CELSIUS"); ValueError naming the choices otherwise."""
    key = _ALIASES.get(str(units).strip().lower())
    if key is None:
        raise ValueError(f"unknown temperature unit {units!r}: choose C, K or F")
    return key


def unit_label(units) -> str:
    """"°C", "K" or "°F"."""
    return UNITS[unit_key(units)][0]


def from_celsius(T_C, units):
    """Temperatures (°C, scalar or array) in the display unit."""
    _, k, d = UNITS[unit_key(units)]
    if np.ndim(T_C) == 0:
        return float(T_C) * k + d
    return np.asarray(T_C, dtype=np.float64) * k + d


def to_celsius(T, units):
    """Temperatures in the display unit back in °C."""
    _, k, d = UNITS[unit_key(units)]
    if np.ndim(T) == 0:
        return (float(T) - d) / k
    return (np.asarray(T, dtype=np.float64) - d) / k


def blender_unit(system: str, temperature_unit: str) -> str:
    """The unit a Blender scene shows temperatures in (its unit_settings' ``system`` and
    ``temperature_unit``): no unit system → "C" (the panels then show the °C properties),
    metric Celsius → "C", metric Kelvin or Adaptive → "K", imperial → "F" (Blender offers
    Fahrenheit with the imperial system only, and its adaptive unit there is °F)."""
    if system == "NONE":
        return "C"
    if system == "IMPERIAL":
        return "K" if temperature_unit == "KELVIN" else "F"
    return "C" if temperature_unit == "CELSIUS" else "K"
