"""How raw raster values become temperatures: the units a radiometric image can be in, the
linear rule ``degC = raw * scale + offset`` and where it came from (an :class:`Interpretation`,
reported per image). Shared by the TIFF reader (addon.radiometry.rasters) and the radiometric
JPEG reader (addon.radiometry.rjpeg). No bpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ZERO_C = 273.15

#: name -> (scale, offset) with degC = raw * scale + offset.
UNITS: dict[str, tuple[float, float]] = {
    "celsius": (1.0, 0.0),
    "kelvin": (1.0, -ZERO_C),
    "decikelvin": (0.1, -ZERO_C),
    "centikelvin": (0.01, -ZERO_C),
    "decicelsius": (0.1, 0.0),
    "tlinear": (0.04, -ZERO_C),
    "tlinear-0.4": (0.4, -ZERO_C),
}

#: name -> what one raw step is, for messages.
UNIT_LABELS: dict[str, str] = {
    "celsius": "°C",
    "kelvin": "K",
    "decikelvin": "0.1 K",
    "centikelvin": "0.01 K",
    "decicelsius": "0.1 °C",
    "tlinear": "TLinear 0.04 K",
    "tlinear-0.4": "TLinear 0.4 K",
}

EXPORT_HINT = ("Export radiometric TIFFs instead: from DJI R-JPEGs with the DJI Thermal SDK "
               "(`dji_irp -a measure --measurefmt float32`, then save the float32 °C raster as "
               "a TIFF), from FLIR images with FLIR Tools / FLIR Thermal Studio (radiometric "
               "TIFF export), from Workswell WIRIS with Workswell CorePlayer (radiometric TIFF "
               "export).")


def linear_text(scale: float, offset: float) -> str:
    """'°C = raw × 0.01 − 273.15'."""
    sign = "−" if offset < 0 else "+"
    return f"°C = raw × {scale:g} {sign} {abs(offset):g}"


@dataclass(frozen=True)
class Interpretation:
    """How raw pixel values become temperatures: ``degC = raw * scale + offset``."""

    units: str  # a UNITS key, a CameraRule name, or "linear" (user or GDAL scale/offset)
    scale: float
    offset: float
    source: str  # "metadata", "camera rule", "value range", "user"
    detail: str  # one human sentence
    rule: dict | None = None  # CameraRule.as_dict() when a camera rule was used

    def to_celsius(self, raw: np.ndarray) -> np.ndarray:
        """float64 temperatures of ``raw``."""
        return np.asarray(raw, dtype=np.float64) * self.scale + self.offset

    def describe(self) -> str:
        """e.g. 'centikelvin (0.01 K), from the value range: uint16 values ... .'"""
        what = (f"{self.units} ({UNIT_LABELS[self.units]})" if self.units in UNIT_LABELS
                else f"{self.units}, {linear_text(self.scale, self.offset)}" if self.rule
                else f"linear, {linear_text(self.scale, self.offset)}")
        return f"{what}, from the {self.source}: {self.detail}."
