"""Radiometric images read as temperatures in degrees Celsius: single-band TIFFs, and
radiometric JPEGs through addon.radiometry.rjpeg.

Every raster is converted with a linear rule ``degC = raw * scale + offset`` whose origin is
kept in an :class:`~addon.radiometry.interpretation.Interpretation` and reported per image.
The rule is chosen in this order (see docs/radiometry.md):

1. what the user gave (``units``, or ``scale`` and ``offset`` together): source ``"user"``;
2. explicit metadata: GDAL ``SCALE``/``OFFSET``/``UNITTYPE`` (TIFF tag 42112), FLIR
   ``TlinearGain`` (XMP tag 700 or ImageDescription): source ``"metadata"``;
3. a camera rule for a camera whose files say nothing (CAMERA_RULES: Workswell WIRIS):
   source ``"camera rule"``;
4. data type and value range of the finite pixels (1st-99th percentiles): uint16
   21000-45000 is centikelvin, 5300-11000 is TLinear 0.04 K; float -60..600 is Celsius, float
   whose 1st percentile is above 200 (and 99th below 900) is kelvin: source ``"value range"``;
5. otherwise a SurveyError asking for ``--units`` or ``--scale``/``--offset``. int16 always
   asks (DJI's int16 is 0.1 degC, but it overlaps the 0.04 K counts).

8-bit images, RGB(A) and palette TIFFs, and JPEGs and PNGs without a radiometric record are
colourised thermograms, not measurements: they are refused with a message that says how to
export radiometric TIFFs.

Pixels that must never be projected are NaN in :attr:`RadiometricImage.celsius`: the nodata
value (GDAL tag 42113), NaN/inf, temperatures outside the valid range, and black pixels of an
optional mask file (white = use). Each is counted once, under the first reason that applies,
in the order of :data:`MASK_REASONS`.

No bpy here: the engine runs in tests and batch jobs.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import SurveyError
from ..images.size import MAX_PIXELS
from . import kernels as radiometry_kernels
from . import rjpeg
from .interpretation import (
    EXPORT_HINT,
    UNIT_LABELS,
    UNITS,
    ZERO_C,
    Interpretation,
    linear_text,
)

_UNIT_ALIASES = {"tlinear-0.04": "tlinear", "tlinear0.04": "tlinear", "tlinear0.4": "tlinear-0.4",
                 "c": "celsius", "degc": "celsius", "°c": "celsius", "k": "kelvin"}

#: Why a pixel is NaN, in the order they are tested (a pixel counts under the first).
MASK_REASONS = ("nodata", "not finite", "below range", "above range", "mask file")

COLOUR_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".gif", ".webp")

# TIFF tags used here.
TAG_IMAGE_DESCRIPTION = 270
TAG_MAKE = 271
TAG_MODEL = 272
TAG_SOFTWARE = 305
TAG_PHOTOMETRIC = 262
TAG_SAMPLES_PER_PIXEL = 277
TAG_BITS_PER_SAMPLE = 258
TAG_XMP = 700
TAG_COLORMAP = 320
TAG_GDAL_METADATA = 42112
TAG_GDAL_NODATA = 42113
_TAG_NAMES = {
    TAG_IMAGE_DESCRIPTION: "ImageDescription", TAG_MAKE: "Make", TAG_MODEL: "Model",
    TAG_PHOTOMETRIC: "PhotometricInterpretation", TAG_SAMPLES_PER_PIXEL: "SamplesPerPixel",
    TAG_BITS_PER_SAMPLE: "BitsPerSample", TAG_XMP: "XMP", TAG_COLORMAP: "ColorMap",
    TAG_GDAL_METADATA: "GDAL_METADATA", TAG_GDAL_NODATA: "GDAL_NODATA",
}
_PHOTOMETRIC_COLOUR = {2: "an RGB", 3: "a palette", 6: "a YCbCr", 8: "a CIELab"}

# Value-range rules (1st and 99th percentiles of the usable pixels must lie inside).
UINT16_CENTIKELVIN = (21000.0, 45000.0)
UINT16_TLINEAR = (5300.0, 11000.0)
FLOAT_CELSIUS = (-60.0, 600.0)
FLOAT_KELVIN = (200.0, 900.0)

UNITS_HINT = ("Give the units with --units (celsius, kelvin, decikelvin, centikelvin, "
              "decicelsius, tlinear = 0.04 K, tlinear-0.4 = 0.4 K), or a linear conversion "
              "with --scale and --offset (°C = raw × scale + offset).")
WORKSWELL_NOTE = ("Workswell WIRIS radiometric TIFFs do not document their counts-to-"
                  "temperature scale: fit --scale and --offset to spot measurements "
                  "(contact or infrared-thermometer readings at markers), or export "
                  "temperatures from Workswell CorePlayer.")


@dataclass(frozen=True)
class CameraRule:
    """A counts-to-°C rule for a camera whose files carry no scale, offset or units tag,
    with where it comes from and how sure it is (docs/radiometry.md#workswell-wiris-tiffs)."""

    name: str           # the Interpretation's units
    make: str           # lower-case substring of the TIFF Make tag
    model: str          # lower-case substring of the TIFF Model tag
    scale: float        # K (= °C) per count
    offset: float       # °C at count 0
    evidence: str       # where the rule comes from
    uncertainty_K: float  # how far off the absolute level may be
    caveat: str         # what is not known
    firmware: str       # the firmware (TIFF Software tag) the evidence is for

    def as_dict(self, software: str = "") -> dict:
        """The rule as report.json records it per image."""
        same = not software or software == self.firmware
        return {"name": self.name, "formula": linear_text(self.scale, self.offset),
                "scale_K_per_count": self.scale, "offset_C": self.offset,
                "evidence": self.evidence, "uncertainty_K": self.uncertainty_K,
                "caveat": self.caveat, "evidence_firmware": self.firmware,
                "file_firmware": software or None,
                "confidence": "as fitted for this firmware" if same else
                "fitted for another firmware: check against a spot reading"}


#: Camera rules, tried after GDAL metadata and FLIR TlinearGain and before the value range.
CAMERA_RULES = (
    CameraRule(
        name="workswell-wiris", make="workswell", model="wiris", scale=0.025, offset=-100.0,
        evidence="fitted to 120 readings (7.9-83.3 °C) on 40 on-camera screenshots of the same "
                 "Workswell WIRIS Pro (serial 1017-WWP-190408) against its TIFF counts: slope "
                 "0.02474 K/count, offset -98.8 °C, rms 0.35 K; with the slope fixed at 0.025 "
                 "the offset is -100.03 °C (rms 0.38 K); 0.01 or 0.04 K/count leave about 9 K "
                 "rms",
        uncertainty_K=1.0,
        caveat="whether the camera's emissivity setting is already applied is not known",
        firmware="1.6.51"),
)
#: Temperatures a camera rule must give (1st-99th percentile, °C) to be taken.
RULE_PLAUSIBLE_C = (-70.0, 700.0)


@dataclass
class RadiometricImage:
    """One thermogram in °C, NaN where it must not be used."""

    path: str
    celsius: np.ndarray  # float32 (H, W)
    interpretation: Interpretation
    n_masked: dict[str, int] = field(default_factory=lambda: {r: 0 for r in MASK_REASONS})
    #: (lowest, highest) °C of the usable pixels, None if there are none (see range_c)
    _range: tuple | None = field(default=None, repr=False, compare=False)

    def range_c(self) -> tuple[float, float] | None:
        """(lowest, highest) temperature (°C, the float32 values) of the usable pixels,
        None when every pixel is masked."""
        if self._range is None:
            ok = ~np.isnan(self.celsius)
            self._range = (float(self.celsius.min(where=ok, initial=np.inf)),
                           float(self.celsius.max(where=ok, initial=-np.inf))) \
                if ok.any() else ()
        return self._range or None

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return int(self.celsius.shape[1]), int(self.celsius.shape[0])

    @property
    def n_valid(self) -> int:
        return int(self.celsius.size - sum(self.n_masked.values()))

    def summary(self) -> str:
        """One report line: the file, the interpretation and what was masked."""
        masked = ", ".join(f"{k} {v}" for k, v in self.n_masked.items() if v)
        line = f"{os.path.basename(self.path)}: {self.interpretation.describe()}"
        finite = self.celsius[np.isfinite(self.celsius)]
        if finite.size:
            line += f" Usable pixels {finite.size} ({finite.min():.2f} to {finite.max():.2f} °C)"
        else:
            line += " No usable pixels"
        line += f"; masked: {masked}." if masked else "; nothing masked."
        return line


# --------------------------------------------------------------------------------------
# tags and metadata


def _tag(tags: dict | None, code: int):
    """A tag value by code, or by its name (tifffile's or ours)."""
    if not tags:
        return None
    if code in tags:
        return tags[code]
    name = _TAG_NAMES.get(code)
    if name is not None:
        for key in (name, name.lower()):
            if key in tags:
                return tags[key]
    return None


def _text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (bytes, bytearray, memoryview)):
        return bytes(value).decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray):
        return value.tobytes().decode("utf-8", errors="replace")
    if isinstance(value, (tuple, list)) and value and all(isinstance(v, int) for v in value):
        try:
            return bytes(value).decode("utf-8", errors="replace")
        except ValueError:
            return str(value)
    return str(value)


def page_tags(page) -> dict:
    """{tag code: value} of a tifffile page (what detect_units takes as ``tiff_tags``)."""
    out: dict = {}
    for tag in page.tags.values():
        out[int(tag.code)] = tag.value
    return out


_TLINEAR_RE = re.compile(
    r"TlinearGain\s*(?:=\s*[\"']?|>\s*|:\s*[\"']?|[\"']\s*[:=]\s*[\"']?)\s*"
    r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)", re.IGNORECASE)


def _tlinear_gain(tags: dict) -> tuple[float, str] | None:
    """(gain, where) from FLIR's TlinearGain in XMP (tag 700) or the ImageDescription."""
    for code, where in ((TAG_XMP, "XMP"), (TAG_IMAGE_DESCRIPTION, "ImageDescription")):
        m = _TLINEAR_RE.search(_text(_tag(tags, code)))
        if m:
            gain = float(m.group(1))
            if math.isfinite(gain) and gain > 0:
                return gain, where
    return None


@dataclass
class _Gdal:
    scale: float | None = None
    offset: float | None = None
    unit: str | None = None


def _gdal_metadata(tags: dict, path) -> _Gdal:
    """SCALE, OFFSET (band 0) and the unit from GDAL's XML metadata (tag 42112)."""
    text = _text(_tag(tags, TAG_GDAL_METADATA)).strip().strip("\x00")
    g = _Gdal()
    if not text:
        return g
    try:
        root = ET.fromstring(text)
        items = [(it.get("name") or "", it.get("sample"), it.get("role") or "",
                  (it.text or "").strip()) for it in root.iter("Item")]
    except ET.ParseError:
        items = [(m.group(1), m.group(2), "", m.group(3).strip()) for m in re.finditer(
            r"<Item\s+name=\"([^\"]*)\"(?:[^>]*?sample=\"(\d+)\")?[^>]*>([^<]*)</Item>", text)]
    for name, sample, role, value in items:
        key = (name or role).strip().lower()
        if sample not in (None, "0"):
            continue
        try:
            if key == "scale":
                g.scale = float(value)
            elif key == "offset":
                g.offset = float(value)
            elif key in ("unittype", "units", "unit", "unit_type") and value:
                g.unit = value
        except ValueError:
            raise SurveyError(f"the GDAL metadata item {name} is not a number ({value!r}).",
                              path, hint=UNITS_HINT) from None
    return g


def _unit_kind(unit: str) -> str | None:
    """'K' or 'C' for temperature unit strings ('K', 'kelvin', '°C', 'degC', 'Celsius'...),
    None for anything else."""
    u = unit.strip().lower().replace("°", "").replace("º", "")
    for word in ("degrees", "degree", "deg"):
        u = u.replace(word, "")
    u = "".join(ch for ch in u if ch.isalpha())
    if u in ("k", "kelvin", "kelvins"):
        return "K"
    if u in ("c", "celsius", "centigrade"):
        return "C"
    return None


def gdal_nodata(tags: dict | None) -> float | None:
    """The GDAL_NODATA value (tag 42113), NaN included; None when absent."""
    text = _text(_tag(tags, TAG_GDAL_NODATA)).strip().strip("\x00").strip()
    if not text:
        return None
    try:
        return float(text)
    except ValueError:
        return None


# --------------------------------------------------------------------------------------
# colour pictures


def _colour_reason(raw: np.ndarray | None, tags: dict | None) -> str | None:
    """Why this image is a colour picture rather than a measurement, or None."""
    photometric = _tag(tags, TAG_PHOTOMETRIC)
    try:
        photometric = int(photometric) if photometric is not None else None
    except (TypeError, ValueError):
        photometric = None
    if _tag(tags, TAG_COLORMAP) is not None or photometric == 3:
        return "a palette (indexed-colour) TIFF"
    if photometric in _PHOTOMETRIC_COLOUR:
        return f"{_PHOTOMETRIC_COLOUR[photometric]} image"
    spp = _tag(tags, TAG_SAMPLES_PER_PIXEL)
    try:
        spp = int(spp) if spp is not None else None
    except (TypeError, ValueError):
        spp = None
    if spp in (3, 4):
        return f"a {spp}-channel (colour) image"
    if raw is not None:
        if raw.ndim == 3 and raw.shape[-1] in (3, 4):
            return f"a {raw.shape[-1]}-channel (colour) image"
        if raw.dtype in (np.uint8, np.int8, np.bool_):
            return "an 8-bit image"
    bps = _tag(tags, TAG_BITS_PER_SAMPLE)
    if isinstance(bps, (tuple, list)):
        bps = bps[0] if bps else None
    if bps is not None and int(bps) <= 8:
        return "an 8-bit image"
    return None


def _refuse_colour(reason: str, path) -> SurveyError:
    return SurveyError(
        f"this is {reason}: a colour picture of a thermogram, not a measurement; its pixel "
        f"values are palette colours, not temperatures.", path, hint=EXPORT_HINT)


# --------------------------------------------------------------------------------------
# unit detection


def _usable(raw: np.ndarray, nodata: float | None) -> np.ndarray:
    """The finite pixels that are not nodata, as a new flat float64 array (subsampled if
    huge)."""
    flat = raw.reshape(-1)
    if flat.size > 4_000_000:
        flat = flat[:: flat.size // 4_000_000 + 1]
    k = _kernels()
    out = np.empty(flat.size, np.float64)
    n = k.usable(_native(flat), nodata is not None,
                 float("nan") if nodata is None else float(nodata), out)
    return out[:n]


def _fmt(v: float, integer: bool) -> str:
    return f"{v:.0f}" if integer else f"{v:.4g}"


def _range_text(lo: float, hi: float, integer: bool) -> str:
    return f"{_fmt(lo, integer)}-{_fmt(hi, integer)}" if lo >= 0 else \
        f"{_fmt(lo, integer)} to {_fmt(hi, integer)}"


def _celsius_text(scale: float, offset: float, lo: float, hi: float) -> str:
    a, b = sorted((lo * scale + offset, hi * scale + offset))
    return f"{a:.1f} to {b:.1f} °C"


def user_interpretation(units: str | None = None, scale: float | None = None,
                        offset: float | None = None, path=None) -> Interpretation | None:
    """The interpretation the user asked for, None when they gave nothing.

    Raises SurveyError for unknown units, scale without offset (or the reverse), both units
    and scale/offset, or non-finite/zero scale."""
    if units is None and scale is None and offset is None:
        return None
    if units is not None:
        if scale is not None or offset is not None:
            raise SurveyError("both --units and --scale/--offset were given.", path,
                              hint="Give either --units, or --scale and --offset, not both.")
        key = str(units).strip().lower()
        key = _UNIT_ALIASES.get(key, key)
        if key not in UNITS:
            raise SurveyError(f"unknown temperature units {units!r}.", path,
                              hint="Choose one of: " + ", ".join(
                                  f"{k} ({UNIT_LABELS[k]})" for k in UNITS) + ".")
        s, o = UNITS[key]
        return Interpretation(key, s, o, "user", f"units given by the user: {key} "
                                                  f"({UNIT_LABELS[key]})")
    if scale is None or offset is None:
        given, missing = ("--scale", "--offset") if offset is None else ("--offset", "--scale")
        raise SurveyError(f"{given} was given without {missing}.", path,
                          hint="Give both: °C = raw × scale + offset (e.g. centikelvin is "
                               "--scale 0.01 --offset -273.15), or use --units.")
    s, o = float(scale), float(offset)
    if not (math.isfinite(s) and math.isfinite(o)) or s == 0:
        raise SurveyError(f"the scale and offset must be finite numbers and the scale not zero "
                          f"(got scale {scale!r}, offset {offset!r}).", path,
                          hint="°C = raw × scale + offset.")
    return Interpretation("linear", s, o, "user",
                          f"scale {s:g} and offset {o:g} given by the user (°C = raw × scale "
                          f"+ offset)")


def _by_range(values: np.ndarray, dtype: np.dtype, path, tags: dict, scaled: str = "",
              name: str | None = None) -> Interpretation:
    """The value-range rule for ``values`` of type ``dtype`` (reordered in place by the
    percentiles); ``scaled`` names values that were already scaled by metadata (then the
    float rules apply)."""
    if values.size == 0:
        raise SurveyError("the image has no usable pixels (all nodata, NaN or infinite), so "
                          "its units cannot be told.", path, hint=UNITS_HINT)
    lo, hi = (float(v) for v in np.percentile(values, [1, 99], overwrite_input=True))
    name = name or np.dtype(dtype).name
    is_int = np.issubdtype(dtype, np.integer) and not scaled
    what = scaled or f"{name} values"
    rng = _range_text(lo, hi, is_int)

    def found(units: str, why: str) -> Interpretation:
        s, o = UNITS[units]
        return Interpretation(units, s, o, "value range",
                              f"{what} {rng} (1st-99th percentile) {why}: "
                              f"{_celsius_text(s, o, lo, hi)}")

    fmake = _text(_tag(tags, TAG_MAKE)).strip()
    workswell = "workswell" in fmake.lower() or "wiris" in _text(_tag(tags, TAG_MODEL)).lower()
    if np.issubdtype(dtype, np.floating) or scaled:
        if FLOAT_KELVIN[0] <= lo and hi <= FLOAT_KELVIN[1]:
            return found("kelvin", "fit kelvin (a 1st percentile above 200 is implausible as °C)")
        if FLOAT_CELSIUS[0] <= lo and hi <= FLOAT_CELSIUS[1]:
            return found("celsius", "fit °C")
        reason = (f"they fit neither °C ({FLOAT_CELSIUS[0]:g} to {FLOAT_CELSIUS[1]:g}) nor "
                  f"kelvin ({FLOAT_KELVIN[0]:g} to {FLOAT_KELVIN[1]:g})")
    elif dtype == np.uint16:
        if UINT16_CENTIKELVIN[0] <= lo and hi <= UINT16_CENTIKELVIN[1]:
            return found("centikelvin", "fit centikelvin (0.01 K)")
        if UINT16_TLINEAR[0] <= lo and hi <= UINT16_TLINEAR[1]:
            return found("tlinear", "fit TLinear 0.04 K")
        reason = (f"they fit neither centikelvin ({UINT16_CENTIKELVIN[0]:.0f}-"
                  f"{UINT16_CENTIKELVIN[1]:.0f}) nor TLinear 0.04 K ({UINT16_TLINEAR[0]:.0f}-"
                  f"{UINT16_TLINEAR[1]:.0f})")
        if workswell:
            reason += f" and the file comes from a {fmake or 'Workswell'} camera. " + WORKSWELL_NOTE
            reason = reason.rstrip(".")
    elif dtype == np.int16:
        reason = ("int16 rasters are usually DJI Thermal SDK output in 0.1 °C (--units "
                  "decicelsius), but that overlaps other integer encodings (0.04 K counts), so "
                  "it is not guessed")
    else:
        reason = f"there is no value-range rule for {name} data"
    raise SurveyError(f"cannot tell the temperature units of this {name} image: values "
                      f"{rng} (1st-99th percentile); {reason}.", path, hint=UNITS_HINT)


def _camera_rule(values: np.ndarray, dtype, tags: dict, path) -> Interpretation | None:
    """The CameraRule for a uint16 image of a camera that has one (Make/Model tags), None
    for other files; SurveyError when the rule gives implausible temperatures (another
    encoding from that maker: then the user's scale is needed)."""
    make = _text(_tag(tags, TAG_MAKE)).strip()
    model = _text(_tag(tags, TAG_MODEL)).strip()
    rule = next((r for r in CAMERA_RULES if r.make in make.lower()
                 and r.model in model.lower()), None)
    if rule is None or dtype != np.uint16 or values.size == 0:
        return None
    lo, hi = (float(v) for v in np.percentile(values, [1, 99]))
    t_lo, t_hi = lo * rule.scale + rule.offset, hi * rule.scale + rule.offset
    if not (RULE_PLAUSIBLE_C[0] <= t_lo and t_hi <= RULE_PLAUSIBLE_C[1]):
        raise SurveyError(
            f"this {make} {model} image does not fit the {rule.name} rule "
            f"({linear_text(rule.scale, rule.offset)}): its counts "
            f"{_range_text(lo, hi, True)} would be {t_lo:.1f} to {t_hi:.1f} °C.", path,
            hint=WORKSWELL_NOTE + " " + UNITS_HINT)
    software = _text(_tag(tags, TAG_SOFTWARE)).strip()
    record = rule.as_dict(software)
    detail = (f"{make} {model} (firmware {software or 'not recorded'}), fitted to the "
              f"camera's own readings (level ±{rule.uncertainty_K:g} K, "
              f"{record['confidence']}; report.json units_rule): uint16 counts "
              f"{_range_text(lo, hi, True)} give "
              f"{_celsius_text(rule.scale, rule.offset, lo, hi)}")
    return Interpretation(rule.name, rule.scale, rule.offset, "camera rule", detail,
                          rule=record)


def detect_units(raw: np.ndarray, tiff_tags: dict, path) -> Interpretation:
    """How to turn ``raw`` (a single-band raster) into °C, from its TIFF tags and values.

    ``tiff_tags`` maps TIFF tag codes (or tifffile tag names) to values; see :func:`page_tags`.
    Order: colour pictures are refused; GDAL metadata (scale/offset/units); FLIR TlinearGain;
    a camera rule (CAMERA_RULES: Workswell WIRIS); the data type and value range; otherwise a
    SurveyError asking for --units or --scale/--offset. The nodata value (tag 42113) and
    NaN/inf are ignored for the ranges.
    """
    raw = np.asarray(raw)
    tags = tiff_tags or {}
    reason = _colour_reason(raw, tags)
    if reason:
        raise _refuse_colour(reason, path)
    if raw.ndim == 3 and 1 in raw.shape:
        raw = raw.reshape([n for n in raw.shape if n != 1] or [1])
    if raw.ndim != 2:
        raise SurveyError(f"expected a single-band image, got an array of shape {raw.shape}.",
                          path, hint="Give one single-band radiometric TIFF per image.")
    if not (np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)):
        raise SurveyError(f"unsupported pixel type {raw.dtype}.", path,
                          hint="Radiometric TIFFs are float32/float64, uint16 or int16.")
    nodata = gdal_nodata(tags)
    values = _usable(raw, nodata)
    name = raw.dtype.name

    g = _gdal_metadata(tags, path)
    if g.scale is not None or g.offset is not None or g.unit is not None:
        s = 1.0 if g.scale is None else g.scale
        o = 0.0 if g.offset is None else g.offset
        if not (math.isfinite(s) and math.isfinite(o)) or s == 0:
            raise SurveyError(f"the GDAL metadata gives an unusable scale {s!r} / offset {o!r}.",
                              path, hint=UNITS_HINT)
        parts = []
        if g.scale is not None or g.offset is not None:
            parts.append(f"scale {s:g}, offset {o:g}")
        if g.unit is not None:
            parts.append(f"unit {g.unit!r}")
        meta = "GDAL metadata: " + ", ".join(parts)
        kind = _unit_kind(g.unit) if g.unit is not None else None
        if g.unit is not None and kind is None:
            raise SurveyError(f"the GDAL metadata unit {g.unit!r} is not a temperature unit "
                              f"(K or °C).", path,
                              hint="If the values are temperatures anyway, g" + UNITS_HINT[1:])
        if kind is None:
            # Scale/offset without a unit: the scaled values must tell °C from K.
            scaled = values * s + o
            by = _by_range(scaled, np.dtype(np.float64), path, tags, scaled="scaled values",
                           name=name)
            so = by.offset
            detail = f"{meta} (no unit given; {by.detail})"
            return Interpretation("linear", s, o + so, "metadata", detail)
        shift = -ZERO_C if kind == "K" else 0.0
        units = "linear"
        if g.scale is None and g.offset is None:
            units = "kelvin" if kind == "K" else "celsius"
        detail = meta
        if values.size:
            lo, hi = np.percentile(values, [1, 99], overwrite_input=True)
            detail += f": {_celsius_text(s, o + shift, float(lo), float(hi))} (1st-99th percentile)"
        return Interpretation(units, s, o + shift, "metadata", detail)

    tl = _tlinear_gain(tags)
    if tl is not None and np.issubdtype(raw.dtype, np.integer):
        gain, where = tl
        units = "linear"
        for k in ("tlinear", "tlinear-0.4"):
            if math.isclose(gain, UNITS[k][0], rel_tol=1e-6):
                units = k
        detail = f"FLIR TlinearGain {gain:g} K per count in the {where} tag"
        if values.size:
            lo, hi = np.percentile(values, [1, 99], overwrite_input=True)
            detail += (f": {name} values {_range_text(float(lo), float(hi), True)} give "
                       f"{_celsius_text(gain, -ZERO_C, float(lo), float(hi))}")
        return Interpretation(units, gain, -ZERO_C, "metadata", detail)

    rule = _camera_rule(values, raw.dtype, tags, path)
    if rule is not None:
        return rule
    interp = _by_range(values, raw.dtype, path, tags)
    if tl is not None:
        interp = replace(interp, detail=interp.detail + f" (TlinearGain {tl[0]:g} ignored: "
                                                        f"the data are already floating point)")
    return interp


# --------------------------------------------------------------------------------------
# reading


def _check_size(shape, expected_size, path) -> None:
    """SurveyError when a (H, W) image is not its camera's (W, H) ``expected_size``."""
    h, w = shape[:2]
    if expected_size is not None:
        ew, eh = int(expected_size[0]), int(expected_size[1])
        if (w, h) != (ew, eh):
            raise SurveyError(
                f"the image is {w} x {h} pixels but its camera is {ew} x {eh}.", path,
                hint="Images are never rescaled: give the radiometric TIFFs the survey was "
                     "computed from (same size), or a survey of these images.")


def _read_tiff(path: str, expected_size=None) -> tuple[np.ndarray, dict, int]:
    """(first page's pixels, its tags, number of pages); colour pictures, a size that is
    not the camera's ``expected_size`` (W, H) and more than MAX_PIXELS are refused from the
    header, before the pixels are decoded."""
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            pages = tif.pages
            page = pages.first if hasattr(pages, "first") else pages[0]
            tags = page_tags(page)
            reason = _colour_reason(None, tags)
            if reason:
                raise _refuse_colour(reason, path)
            try:
                n_pages = len(pages)
            except Exception:  # pragma: no cover - broken IFD chain after the first page
                n_pages = 1
            shape = [n for n in page.shape if n != 1] or [1, 1]
            if len(shape) == 2:
                _check_size(shape, expected_size, path)
            if int(np.prod(page.shape, dtype=np.float64)) > MAX_PIXELS:
                raise SurveyError(f"the image claims {' x '.join(map(str, page.shape))} "
                                  "pixels, more than any thermal camera makes.", path,
                                  hint="The file is damaged or not a radiometric image.")
            try:
                raw = page.asarray()
            except (KeyError, ValueError, ImportError, ModuleNotFoundError) as e:
                raw = _read_with_opencv(path, e)
    except SurveyError:
        raise
    except FileNotFoundError:
        raise SurveyError("the radiometric image does not exist.", path,
                          hint="Check the image folder and the file name.") from None
    except IsADirectoryError:
        raise SurveyError("this is a folder, not a radiometric image.", path,
                          hint="Give the TIFF file.") from None
    except (tifffile.TiffFileError, IndexError, KeyError, ValueError, TypeError,
            OverflowError, MemoryError) as e:      # a damaged header, however it fails
        raise SurveyError(f"not a readable TIFF ({e or type(e).__name__}).", path,
                          hint="Radiometric images must be single-band TIFFs; check the file is "
                               "complete, or export it again.") from None
    except OSError as e:
        raise SurveyError(f"cannot read the image ({e.strerror or e}).", path,
                          hint="Check that it exists and that you may read it.") from None
    return raw, tags, n_pages


def _read_with_opencv(path: str, error: Exception) -> np.ndarray:
    """OpenCV decodes the compressions tifffile needs imagecodecs for (LZW, PackBits)."""
    try:
        import cv2
    except ImportError:  # pragma: no cover
        cv2 = None
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED) if cv2 is not None else None
    if img is None:
        raise SurveyError(f"cannot decode the TIFF's pixels ({error}).", path,
                          hint="Save it uncompressed or with Deflate compression, or install "
                               "the 'imagecodecs' package.")
    return img


def _read_mask(mask_path: str, shape: tuple[int, int], image_path: str) -> np.ndarray:
    """Boolean (H, W): True = use. White (>= half the type's maximum) is use."""
    mask_path = os.fspath(mask_path)
    if not os.path.isfile(mask_path):
        raise SurveyError("the mask file does not exist.", mask_path,
                          hint=f"It was given for {image_path}; check the mask folder.")
    arr = None
    if mask_path.lower().endswith((".tif", ".tiff")):
        import tifffile
        try:
            arr = tifffile.imread(mask_path, key=0)
        except Exception:
            arr = None
    if arr is None:
        import cv2
        arr = cv2.imread(mask_path, cv2.IMREAD_UNCHANGED)
        if arr is not None and arr.ndim == 3 and arr.shape[-1] in (3, 4):
            arr = arr[..., [2, 1, 0] + ([3] if arr.shape[-1] == 4 else [])]  # BGR(A) -> RGB(A)
    if arr is None:
        raise SurveyError("cannot read the mask image.", mask_path,
                          hint="Masks are 8- or 16-bit grey or RGB images (PNG, TIFF, BMP), "
                               "white = use.")
    arr = np.asarray(arr)
    if arr.ndim == 3 and arr.shape[0] in (1, 3, 4) and arr.shape[-1] not in (1, 3, 4):
        arr = np.moveaxis(arr, 0, -1)  # planar
    if arr.ndim == 3 and arr.shape[-1] == 1:
        arr = arr[..., 0]
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[-1] not in (3, 4)):
        raise SurveyError(f"the mask has an unexpected shape {arr.shape}.", mask_path,
                          hint="Masks are single-band or RGB images, white = use.")
    if arr.shape[:2] != tuple(shape):
        raise SurveyError(
            f"the mask is {arr.shape[1]} x {arr.shape[0]} pixels but its image {image_path} is "
            f"{shape[1]} x {shape[0]}.", mask_path,
            hint="A mask must have the size of its image; masks are never rescaled.")
    if arr.dtype == np.bool_:
        full = 1.0
    elif np.issubdtype(arr.dtype, np.integer):
        full = float(np.iinfo(arr.dtype).max)
    elif np.issubdtype(arr.dtype, np.floating):
        full = 1.0
    else:
        raise SurveyError(f"unsupported mask pixel type {arr.dtype}.", mask_path,
                          hint="Masks are 8- or 16-bit images, white = use.")
    half = full / 2.0
    a = arr.astype(np.float64)
    if a.ndim == 3:
        use = a[..., :3].mean(axis=-1) >= half
        if a.shape[-1] == 4:
            use &= a[..., 3] >= half
    else:
        use = a >= half
    return use


_PICTURE_MAGIC = ((b"\xff\xd8", "JPEG"), (b"\x89PNG", "PNG"), (b"BM", "BMP"), (b"GIF8", "GIF"),
                  (b"RIFF", "WebP"))


def _refuse_picture_files(path: str) -> None:
    """JPEG/PNG/BMP/GIF/WebP files (by content, or by name when unreadable) are refused
    (radiometric JPEGs are read before this: addon.radiometry.rjpeg)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError:
        head = None
    kind = None
    if head is not None:
        kind = next((k for magic, k in _PICTURE_MAGIC if head.startswith(magic)), None)
    elif path.lower().endswith(COLOUR_EXTS):
        kind = os.path.splitext(path)[1].lstrip(".").upper()
    if kind:
        raise SurveyError(
            f"this is a {kind} file: {kind} files are colour pictures, not measurements; their "
            f"pixels are palette colours, not temperatures"
            + (" (and this one carries no FLIR radiometric record or DJI thermal data, which "
               "are read from R-JPEGs)" if kind == "JPEG" else "") + ".", path,
            hint=EXPORT_HINT)


def read_radiometric(path, units: str | None = None, scale: float | None = None,
                     offset: float | None = None,
                     valid_range: tuple[float | None, float | None] = (None, None),
                     mask_path: str | None = None,
                     expected_size: tuple[int, int] | None = None,
                     dji_sdk: str | None = None) -> RadiometricImage:
    """Read a single-band radiometric TIFF, or a radiometric JPEG, as °C (float32, NaN where
    not usable).

    ``units`` (a UNITS key) or ``scale`` and ``offset`` (°C = raw × scale + offset) override
    detection. ``valid_range`` (°C, None = open) drops implausible values (e.g. the night
    sky below -30 °C). ``mask_path``: an image of the same size, white = use.
    ``expected_size`` (width, height): the camera's size; a different image size is an
    error (images are never rescaled). A FLIR R-JPEG (by content: the FLIR APP1 record) is
    converted with its own constants (addon.radiometry.rjpeg; the user's units apply to its
    raw counts); a DJI R-JPEG needs DJI's Thermal SDK, whose folder is ``dji_sdk``.
    """
    path = os.fspath(path)
    user = user_interpretation(units, scale, offset, path)
    jpeg = rjpeg.read_thermal_jpeg(path, user, expected_size, dji_sdk)
    if jpeg is None:
        _refuse_picture_files(path)
    lo, hi = valid_range if valid_range is not None else (None, None)
    if lo is not None and hi is not None and lo > hi:
        raise SurveyError(f"the valid temperature range is empty ({lo} > {hi} °C).", path,
                          hint="Give the lower limit first.")

    if jpeg is not None:
        (raw, interp), tags = jpeg, {}
    else:
        raw, tags, n_pages = _read_tiff(path, expected_size)
        reason = _colour_reason(raw, tags)
        if reason:
            raise _refuse_colour(reason, path)
        if raw.ndim == 3 and 1 in raw.shape:
            raw = raw.reshape([n for n in raw.shape if n != 1])
        if raw.ndim != 2:
            raise SurveyError(f"expected a single-band image, the first page has shape "
                              f"{raw.shape}.", path,
                              hint="Give one single-band radiometric TIFF per image.")
        _check_size(raw.shape, expected_size, path)

        interp = user if user is not None else detect_units(raw, tags, path)
        if n_pages > 1:
            interp = replace(interp, detail=interp.detail +
                             f" (first of {n_pages} pages used)")

    nodata = gdal_nodata(tags)
    use = (_read_mask(mask_path, raw.shape, path) if mask_path is not None
           else np.ones((1, 1), bool))
    out = np.empty(raw.shape, np.float32)
    n = np.zeros(len(MASK_REASONS), np.int64)
    n_ok, t_lo, t_hi = _kernels().to_celsius_masked(
        _native(raw), (float(interp.scale), float(interp.offset)),
        (nodata is not None, float("nan") if nodata is None else float(nodata),
         lo is not None, float(lo) if lo is not None else 0.0,
         hi is not None, float(hi) if hi is not None else 0.0, mask_path is not None),
        np.ascontiguousarray(use, dtype=bool), out, n)
    counts = {r: int(c) for r, c in zip(MASK_REASONS, n)}
    return RadiometricImage(path=path, celsius=out, interpretation=interp, n_masked=counts,
                            _range=(float(t_lo), float(t_hi)) if n_ok else ())


_KERNELS = None


def _native(a: np.ndarray) -> np.ndarray:
    """``a`` C-contiguous in native byte order, float16 widened to float32 (exactly): what
    the compiled passes take."""
    if a.dtype == np.float16:
        a = a.astype(np.float32)
    elif not a.dtype.isnative:
        a = a.astype(a.dtype.newbyteorder("="))
    return np.ascontiguousarray(a)


def _kernels():
    """The compiled passes (addon.radiometry.kernels), imported on first use (numba)."""
    global _KERNELS
    if _KERNELS is None:
        _KERNELS = radiometry_kernels
    return _KERNELS
