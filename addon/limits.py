"""The physical range of every numeric option, checked before any work starts.

Both front ends check their values here (the batch's flags, the Blender properties): a value
outside its range is a SurveyError that names the option as the user knows it (``names``
maps a key to the flag or property label; the default is the key in words) and says what is
allowed. Temperatures are °C, angles degrees, lengths metres unless the key says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import SurveyError

ABSOLUTE_ZERO_C = -273.15


@dataclass(frozen=True)
class Limit:
    """A closed or open interval [lo, hi] (None: unbounded) for one option; ``integer``: a
    whole number; ``hint``: how to choose a good value."""

    words: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""
    integer: bool = False
    hint: str = ""

    def interval(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        if self.lo is not None and self.hi is not None:
            return (f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                    f"{')' if self.hi_open else ']'}{u}")
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}{u}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {self.hi:g}{u}"
        return "a finite number"

    def inside(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        if self.integer and v != int(v):
            return False
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return not (self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi))


TEMPERATURE = dict(lo=ABSOLUTE_ZERO_C, lo_open=True, hi=3000.0, unit="°C")

LIMITS = {
    # images and units
    "scale": Limit("the scale (°C per raw unit)", hint="°C = raw · scale + offset, e.g. "
                   "scale 0.01 and offset -273.15 for centikelvin."),
    "offset": Limit("the offset (°C)", hint="°C = raw · scale + offset."),
    "valid_min": Limit("the valid range's minimum", **TEMPERATURE),
    "valid_max": Limit("the valid range's maximum", **TEMPERATURE),
    "mask_threshold": Limit("the mask threshold", 0.0, 1.0,
                            hint="A share of each image's normalised range, e.g. 0.8."),
    # atlas
    "texture_size": Limit("the texture size", 16, 16384, unit="texels", integer=True,
                          hint="Choose a size such as 2048, 4096 or 8192."),
    "texel_size": Limit("the texel size", 0.0, lo_open=True, unit="m",
                        hint="E.g. 0.02 for 2 cm texels, or leave it out for the survey's "
                             "median ground sampling distance."),
    # fusion
    "max_angle": Limit("the largest view angle", 0.0, 90.0, lo_open=True, hi_open=True,
                       unit="degrees", hint="The angle between the view and the surface "
                                            "normal; 75 is usual, 60 for shiny surfaces."),
    "max_views": Limit("the number of views per texel", 0, integer=True,
                       hint="A whole number; 0 fuses every view that passes."),
    # correction
    "emissivity": Limit("the emissivity", 0.0, 1.0, lo_open=True,
                        hint="A fraction: about 0.9-0.95 for brick, plaster and paint, "
                             "0.85-0.9 for glass."),
    "image_emissivity": Limit("the emissivity the images were computed with", 0.0, 1.0,
                              lo_open=True, hint="1 unless the camera was set to another "
                                                 "emissivity."),
    "material_emissivity": Limit("a material's emissivity", 0.0, 1.0, lo_open=True,
                                 hint="A fraction in (0, 1], or a preset name."),
    "reflected_C": Limit("the reflected temperature", **TEMPERATURE,
                         hint="Measure it as in ASTM E1862 (a crumpled foil reflector)."),
    "image_reflected_C": Limit("the reflected temperature the images were computed with",
                               **TEMPERATURE),
    "humidity_percent": Limit("the relative humidity", 0.0, 100.0, unit="%"),
    "atmosphere_C": Limit("the air temperature", -100.0, 100.0, unit="°C"),
    # display
    "range_min": Limit("the display range's minimum", **TEMPERATURE),
    "range_max": Limit("the display range's maximum", **TEMPERATURE),
    # regions of interest
    "region_low": Limit("the region's low temperature", **TEMPERATURE),
    "region_high": Limit("the region's high temperature", **TEMPERATURE),
    "region_above": Limit("the 'share above' temperature", **TEMPERATURE),
    "region_below": Limit("the 'share below' temperature", **TEMPERATURE),
    # deliverables
    "ortho_pixel_mm": Limit("the orthophoto pixel size", 0.0, lo_open=True, unit="mm",
                            hint="E.g. 10 for 1 cm pixels."),
    "ortho_depth": Limit("the orthophoto depth", 0.0, unit="m",
                         hint="Surface within this distance of the plane; 0 = all in front."),
    "ortho_plane": Limit("a coordinate of the orthophoto plane"),
    "points_max_distance": Limit("the point cloud's largest distance", 0.0, lo_open=True,
                                 unit="m"),
    # validation, rig
    "max_control_distance": Limit("the largest control-point distance", 0.0, lo_open=True,
                                  unit="m"),
    "max_dt": Limit("the largest capture-time difference", 0.0, unit="s"),
    "time_offset": Limit("the time offset", unit="s"),
    "rig_scale": Limit("the rig scale", 0.0, lo_open=True, unit="world units per metre",
                       hint="1 for a survey in metres."),
}


def check(key: str, value, names: dict | None = None):
    """``value`` if it is a number inside LIMITS[key]; else SurveyError naming the option
    (``names[key]`` when given: a flag or a property label)."""
    lim = LIMITS[key]
    name = (names or {}).get(key) or lim.words
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not lim.inside(v):
        raise SurveyError(f"{name} must be {lim.interval()}, not {value!r}.",
                          hint=lim.hint or None)
    return value


def check_range(lo_key: str, hi_key: str, lo, hi, names: dict | None = None) -> None:
    """Both ends checked (``check``) and lo < hi."""
    check(lo_key, lo, names)
    check(hi_key, hi, names)
    if not lo < hi:
        n = names or {}
        raise SurveyError(f"{n.get(lo_key) or LIMITS[lo_key].words} ({lo:g}) must be below "
                          f"{n.get(hi_key) or LIMITS[hi_key].words} ({hi:g}).",
                          hint="Give the lower temperature first.")
