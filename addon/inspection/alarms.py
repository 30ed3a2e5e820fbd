"""Building-audit alarms and isotherm areas on a thermal texture. No bpy.

* Dew point (Magnus formula): ``dew_point(T_air, RH)``; the dew-point alarm marks surfaces at
  or below the dew point of the room air plus a margin (``DewPointAlarm``).
* Temperature factor: ``frsi(T, T_in, T_out) = (T − T_out) / (T_in − T_out)``; the f_Rsi
  alarm marks surfaces whose factor is below a threshold (``FrsiAlarm``).
* Areas (m² of 3D surface, roi.texel_areas) and shares of every alarm and isotherm band, on
  the whole texture or a region (``rule_areas``).
* ``ColourRules``: the out-of-range colours, isotherm bands, alarms and display unit as one
  record (what the Blender material stores, the batch records, colorize_ex and the legend
  take).

Formulas, constants and sources: docs/radiometry.md, "Isotherms" and "Building-audit alarms".
Temperatures are °C, differences K, relative humidity %.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from ..display.palettes import (
    IsothermBand,
    colour_hex,
    parse_colour,
)
from ..display.units import unit_key

# ------------------------------------------------------------------------------- dew point


@dataclass(frozen=True)
class MagnusConstants:
    """e_s(T) = C · exp(A·T / (B + T)) hPa over liquid water, T in °C, valid in [lo, hi] °C."""

    A: float
    B: float
    C: float
    lo: float
    hi: float
    source: str


#: Sonntag (1990), the constants of WMO-No. 8 (CIMO Guide, Annex 4.B): over water,
#: -45..60 °C. The default.
SONNTAG_1990 = MagnusConstants(17.62, 243.12, 6.112, -45.0, 60.0,
                               "Sonntag 1990 (WMO-No. 8, Annex 4.B), over water")
#: Alduchov & Eskridge (1996), "AERK": over water, -40..50 °C.
ALDUCHOV_ESKRIDGE_1996 = MagnusConstants(17.625, 243.04, 6.1094, -40.0, 50.0,
                                         "Alduchov & Eskridge 1996 (AERK), over water")
MAGNUS = {"sonntag1990": SONNTAG_1990, "alduchov-eskridge1996": ALDUCHOV_ESKRIDGE_1996}


def _constants(constants) -> MagnusConstants:
    if isinstance(constants, MagnusConstants):
        return constants
    try:
        return MAGNUS[str(constants).lower()]
    except KeyError:
        raise ValueError(f"unknown Magnus constants {constants!r}: choose "
                         + " or ".join(MAGNUS)) from None


def _constants_name(c: MagnusConstants) -> str:
    return next((k for k, v in MAGNUS.items() if v == c), "custom")


def _check_air(T_air, RH, c: MagnusConstants):
    T = np.asarray(T_air, dtype=np.float64)
    H = np.asarray(RH, dtype=np.float64)
    if not np.all(np.isfinite(T)) or np.any(T < c.lo) or np.any(T > c.hi):
        raise ValueError(f"the air temperature must lie in [{c.lo:g}, {c.hi:g}] °C, where "
                         f"the Magnus formula ({c.source}) holds; got {T_air!r}")
    if not np.all(np.isfinite(H)) or np.any(H <= 0) or np.any(H > 100):
        raise ValueError(f"the relative humidity must lie in (0, 100] %, got {RH!r}")
    return T, H


def saturation_vapour_pressure(T, constants="sonntag1990"):
    """e_s(T) in hPa over liquid water (Magnus)."""
    c = _constants(constants)
    T = np.asarray(T, dtype=np.float64)
    e = c.C * np.exp(c.A * T / (c.B + T))
    return float(e) if e.ndim == 0 else e


def dew_point(T_air, RH, constants="sonntag1990"):
    """Dew point (°C) of air at T_air (°C) and relative humidity RH (%, over water):
    T_d = B·γ / (A − γ) with γ = ln(RH/100) + A·T/(B + T) (Magnus; Sonntag 1990 constants
    A = 17.62, B = 243.12 °C by default, valid for air at -45..60 °C). 20 °C, 50 % → 9.26 °C.
    ValueError outside the valid range or for RH outside (0, 100]."""
    c = _constants(constants)
    T, H = _check_air(T_air, RH, c)
    g = np.log(H / 100.0) + c.A * T / (c.B + T)
    Td = c.B * g / (c.A - g)
    return float(Td) if Td.ndim == 0 else Td


def temperature_at_vapour_pressure(e, constants="sonntag1990"):
    """The temperature (°C) whose saturation vapour pressure is ``e`` hPa (Magnus inverted)."""
    c = _constants(constants)
    g = np.log(np.asarray(e, dtype=np.float64) / c.C)
    T = c.B * g / (c.A - g)
    return float(T) if T.ndim == 0 else T


def surface_humidity(T_surface, T_air, RH, constants="sonntag1990"):
    """Relative humidity (%) at a surface at T_surface of the air (T_air, RH) touching it:
    100 · e / e_s(T_surface), e = RH/100 · e_s(T_air) (above 100: condensation)."""
    c = _constants(constants)
    T, H = _check_air(T_air, RH, c)
    e = H / 100.0 * saturation_vapour_pressure(T, c)
    out = 100.0 * e / saturation_vapour_pressure(T_surface, c)
    return float(out) if np.ndim(out) == 0 else out


def mould_limit(T_air, RH, surface_rh: float = 80.0, constants="sonntag1990") -> float:
    """The surface temperature (°C) at which the surface's relative humidity reaches
    ``surface_rh`` % (80 %: the mould criterion of EN ISO 13788): e_s(T) = e / 0.8. For
    20 °C, 50 % it is 12.6 °C, 3.4 K above the dew point (the ~3 K margin conservators use)."""
    c = _constants(constants)
    T, H = _check_air(T_air, RH, c)
    if not 0 < surface_rh <= 100:
        raise ValueError(f"the surface humidity must lie in (0, 100] %, got {surface_rh!r}")
    e = H / 100.0 * saturation_vapour_pressure(T, c)
    return temperature_at_vapour_pressure(e / (surface_rh / 100.0), c)


# ------------------------------------------------------------------------------- f_Rsi

def _check_in_out(T_in, T_out):
    a, b = float(T_in), float(T_out)
    if not (math.isfinite(a) and math.isfinite(b)) or a <= -273.15 or b <= -273.15:
        raise ValueError(f"the inside and outside temperatures must be finite and above "
                         f"-273.15 °C, got {T_in!r} and {T_out!r}")
    if a == b:
        raise ValueError(f"f_Rsi needs different inside and outside temperatures (both "
                         f"{a:g} °C): (T − T_out) / (T_in − T_out) is undefined")
    return a, b


def frsi(T, T_in, T_out):
    """Temperature factor f_Rsi = (T − T_out) / (T_in − T_out) of surface temperatures T (°C)
    (EN ISO 10211, EN ISO 13788); ValueError when T_in == T_out."""
    a, b = _check_in_out(T_in, T_out)
    f = (np.asarray(T, dtype=np.float64) - b) / (a - b)
    return float(f) if f.ndim == 0 else f


def frsi_limit(T_in, T_out, threshold: float) -> float:
    """The surface temperature (°C) where f_Rsi equals ``threshold``:
    T_out + threshold · (T_in − T_out)."""
    a, b = _check_in_out(T_in, T_out)
    return b + float(threshold) * (a - b)


# ------------------------------------------------------------------------------- alarms

#: Default alarm colours (sRGB): azure for condensation, magenta for the insulation alarm.
DEW_COLOUR = (0, 128, 255)
FRSI_COLOUR = (255, 0, 255)
#: The most alarms the Blender material evaluates live (one node chain each).
MAX_ALARMS = 4
#: Below this inside-outside difference (K) f_Rsi is unreliable (EN 13187 asks for 10 K).
FRSI_MIN_DIFFERENCE_K = 10.0
#: The conservators' margin for mould risk (surface RH about 80 %), K.
MOULD_MARGIN_K = 3.0

DEW_DEFINITION = "T_surface <= T_dew(T_air, RH) + margin"
DEW_FORMULA = ("Magnus: T_dew = B*g / (A - g), g = ln(RH/100) + A*T_air / (B + T_air)")
FRSI_DEFINITION = "f_Rsi = (T_surface - T_out) / (T_in - T_out) < threshold"


@dataclass
class DewPointAlarm:
    """Surfaces at or below the dew point of the air (T_air °C, RH %) plus ``margin_K``:
    condensation (margin 0, the default) or, with about 3 K, mould risk (surface RH ~80 %)."""

    air_C: float
    humidity_percent: float
    margin_K: float = 0.0
    colour: tuple = DEW_COLOUR
    name: str = ""
    constants: str = "sonntag1990"

    kind = "dewpoint"

    def __post_init__(self):
        c = _constants(self.constants)
        self.air_C, self.humidity_percent = (float(v) for v in _check_air(
            self.air_C, self.humidity_percent, c))
        m = float(self.margin_K)
        if not math.isfinite(m) or m < 0 or m > 50:
            raise ValueError(f"the dew-point margin must lie in [0, 50] K, got "
                             f"{self.margin_K!r}")
        self.margin_K = m
        self.colour = parse_colour(self.colour) if isinstance(self.colour, str) else \
            tuple(int(v) for v in self.colour)
        self.name = self.name or "dew point"

    @property
    def dew_point_C(self) -> float:
        return dew_point(self.air_C, self.humidity_percent, self.constants)

    @property
    def limit_C(self) -> float:
        """Surfaces at or below this temperature (°C) are marked."""
        return self.dew_point_C + self.margin_K

    def interval(self) -> tuple[float, float]:
        """(lo, hi) °C of the marked temperatures (inclusive; the material's band)."""
        return -math.inf, self.limit_C

    def mask(self, T) -> np.ndarray:
        T = np.asarray(T, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return np.isfinite(T) & (T <= self.limit_C)

    def record(self) -> dict:
        c = _constants(self.constants)
        return {"name": self.name, "kind": self.kind, "definition": DEW_DEFINITION,
                "parameters": {"air_C": self.air_C, "humidity_percent": self.humidity_percent,
                               "margin_K": self.margin_K},
                "formula": DEW_FORMULA,
                "constants": {"name": _constants_name(c), "A": c.A, "B_C": c.B,
                              "C_hPa": c.C, "source": c.source, "valid_air_C": [c.lo, c.hi]},
                "dew_point_C": self.dew_point_C, "limit_C": self.limit_C,
                "mould_limit_C": mould_limit(self.air_C, self.humidity_percent, 80.0, c),
                "colour": colour_hex(self.colour)}


@dataclass
class FrsiAlarm:
    """Surfaces whose temperature factor f_Rsi = (T − T_out) / (T_in − T_out) is below
    ``threshold`` (0.7 by default: DIN 4108-2's minimum for thermal bridges). With
    T_in > T_out (heating season) that is T < T_out + threshold · (T_in − T_out)."""

    inside_C: float
    outside_C: float
    threshold: float = 0.7
    colour: tuple = FRSI_COLOUR
    name: str = ""

    kind = "frsi"

    def __post_init__(self):
        self.inside_C, self.outside_C = _check_in_out(self.inside_C, self.outside_C)
        t = float(self.threshold)
        if not math.isfinite(t) or not 0 < t <= 1:
            raise ValueError(f"the f_Rsi threshold must lie in (0, 1], got {self.threshold!r}")
        self.threshold = t
        self.colour = parse_colour(self.colour) if isinstance(self.colour, str) else \
            tuple(int(v) for v in self.colour)
        self.name = self.name or "f_Rsi"

    @property
    def limit_C(self) -> float:
        """The surface temperature (°C) at which f_Rsi equals the threshold."""
        return frsi_limit(self.inside_C, self.outside_C, self.threshold)

    def interval(self) -> tuple[float, float]:
        """(lo, hi) °C of the marked temperatures (the material's band; its ends inclusive
        where the alarm's are strict: they differ only at T = limit exactly)."""
        if self.inside_C > self.outside_C:
            return -math.inf, self.limit_C
        return self.limit_C, math.inf

    def mask(self, T) -> np.ndarray:
        T = np.asarray(T, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            below = T < self.limit_C if self.inside_C > self.outside_C else T > self.limit_C
        return np.isfinite(T) & below

    def warnings(self) -> list[str]:
        d = abs(self.inside_C - self.outside_C)
        if d < FRSI_MIN_DIFFERENCE_K:
            return [f"the inside-outside difference is {d:g} K: below "
                    f"{FRSI_MIN_DIFFERENCE_K:g} K (EN 13187) a 0.5 K error in a surface "
                    f"temperature moves f_Rsi by {0.5 / d:.2f}"]
        return []

    def record(self) -> dict:
        return {"name": self.name, "kind": self.kind, "definition": FRSI_DEFINITION,
                "parameters": {"inside_C": self.inside_C, "outside_C": self.outside_C,
                               "threshold": self.threshold},
                "limit_C": self.limit_C, "colour": colour_hex(self.colour),
                "warnings": self.warnings()}


ALARM_KINDS = {"dewpoint": DewPointAlarm, "frsi": FrsiAlarm}


def alarm_from_record(d: dict):
    """A DewPointAlarm or FrsiAlarm from its record()."""
    if not isinstance(d, dict) or d.get("kind") not in ALARM_KINDS:
        raise ValueError(f"an alarm record needs a kind of {', '.join(ALARM_KINDS)}: {d!r}")
    p = d.get("parameters", {})
    colour = d.get("colour", None)
    kw = {"name": d.get("name", "")}
    if colour is not None:
        kw["colour"] = parse_colour(colour) if isinstance(colour, str) else colour
    if d["kind"] == "dewpoint":
        name = (d.get("constants") or {}).get("name", "sonntag1990")
        return DewPointAlarm(p["air_C"], p["humidity_percent"], p.get("margin_K", 0.0),
                             constants=name if name in MAGNUS else "sonntag1990", **kw)
    return FrsiAlarm(p["inside_C"], p["outside_C"], p.get("threshold", 0.7), **kw)


# ------------------------------------------------------------------- command-line specs

def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{what} '{text}' is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{what} must be a finite number, got '{text}'")
    return v


def parse_alarm(text: str):
    """``dewpoint:AIR_C:RH[:MARGIN]`` or ``frsi:IN_C:OUT_C[:THRESHOLD]`` → an alarm;
    ValueError saying what is wrong."""
    parts = str(text).split(":")
    kind = parts[0].strip().lower().replace("-", "").replace("_", "")
    if kind == "dewpoint":
        if len(parts) not in (3, 4):
            raise ValueError(f"'{text}' is not dewpoint:AIR_C:RH[:MARGIN] (e.g. "
                             "dewpoint:20:50 or dewpoint:20:50:3)")
        vals = [_number(parts[1], "the air temperature"), _number(parts[2], "the humidity")]
        if len(parts) == 4:
            vals.append(_number(parts[3], "the margin"))
        return DewPointAlarm(*vals)
    if kind == "frsi":
        if len(parts) not in (3, 4):
            raise ValueError(f"'{text}' is not frsi:IN_C:OUT_C[:THRESHOLD] (e.g. "
                             "frsi:20:-5 or frsi:20:-5:0.7)")
        vals = [_number(parts[1], "the inside temperature"),
                _number(parts[2], "the outside temperature")]
        if len(parts) == 4:
            vals.append(_number(parts[3], "the threshold"))
        return FrsiAlarm(*vals)
    raise ValueError(f"'{text}': an alarm is dewpoint:AIR_C:RH[:MARGIN] or "
                     "frsi:IN_C:OUT_C[:THRESHOLD]")


def parse_isotherm(text: str) -> IsothermBand:
    """``LOW:HIGH:COLOUR`` → an IsothermBand: both ends a "between" band, LOW only "above"
    (``25::red``), HIGH only "below" (``:10:blue``); COLOUR a name or #RRGGBB."""
    parts = str(text).split(":")
    if len(parts) != 3:
        raise ValueError(f"'{text}' is not LOW:HIGH:COLOUR (e.g. 15:20:cyan, 25::red for "
                         "above 25, :10:blue for below 10)")
    lo_t, hi_t, colour = (p.strip() for p in parts)
    lo = _number(lo_t, "LOW") if lo_t else None
    hi = _number(hi_t, "HIGH") if hi_t else None
    if lo is None and hi is None:
        raise ValueError(f"'{text}' gives neither LOW nor HIGH")
    if lo is not None and hi is not None and hi < lo:
        raise ValueError(f"'{text}': LOW {lo:g} is above HIGH {hi:g}")
    kind = "between" if lo is not None and hi is not None else ("above" if lo is not None
                                                                else "below")
    for v in (lo, hi):
        if v is not None and not -273.15 < v <= 3000:
            raise ValueError(f"'{text}': {v:g} °C is not a temperature in (-273.15, 3000]")
    return IsothermBand(kind, lo, hi, parse_colour(colour))


# ------------------------------------------------------------------------------- areas

def unique_names(names) -> list[str]:
    """The names with " 2", " 3", ... added to repeats (keys of a region's statistics)."""
    out, seen = [], {}
    for n in names:
        n = str(n) or "unnamed"
        k = seen.get(n, 0) + 1
        seen[n] = k
        out.append(n if k == 1 else f"{n} {k}")
    return out


def rule_areas(T, areas, bands=(), alarms=(), mask=None) -> dict:
    """Area (m²) and share of every isotherm band and alarm over the texels ``mask`` (K,)
    (default: all) of temperatures T (K,) °C with texel areas ``areas`` (K,) m²
    (roi.texel_areas). The share is of the area with a temperature (``area_seen_m2``); None
    when there is none. Returns {"area_seen_m2", "isotherms": {name: {"area_m2", "share"}},
    "alarms": {...}} (names made unique)."""
    T = np.asarray(T, dtype=np.float64).reshape(-1)
    a = np.asarray(areas, dtype=np.float64).reshape(-1)
    m = np.ones(len(T), bool) if mask is None else np.asarray(mask, bool).reshape(-1)
    if not len(T) == len(a) == len(m):
        raise ValueError(f"T ({len(T)}), areas ({len(a)}) and mask ({len(m)}) differ in "
                         "length")
    seen = m & np.isfinite(T)
    total = float(a[seen].sum())
    out = {"area_seen_m2": total}
    for key, rules in (("isotherms", list(bands or ())), ("alarms", list(alarms or ()))):
        entry = {}
        for name, r in zip(unique_names(r.name for r in rules), rules):
            area = float(a[seen & np.asarray(r.mask(T), bool)].sum())
            entry[name] = {"area_m2": area, "share": area / total if total > 0 else None}
        out[key] = entry
    return out


# ------------------------------------------------------------------------ colour rules

@dataclass
class ColourRules:
    """Everything drawn over the palette, and the unit of the labels: out-of-range colours
    (None: clamp), isotherm bands with the rest grey or in the palette, alarms. Bands are
    drawn in list order (later over earlier), the alarms over them in theirs."""

    below: tuple | None = None
    above: tuple | None = None
    bands: list = field(default_factory=list)
    rest: str = "palette"
    alarms: list = field(default_factory=list)
    units: str = "C"

    def __post_init__(self):
        self.bands = [IsothermBand.from_dict(b) for b in self.bands]
        self.alarms = [a if hasattr(a, "mask") else alarm_from_record(a) for a in self.alarms]
        self.rest = "grey" if str(self.rest).lower() in ("grey", "gray") else "palette"
        self.units = unit_key(self.units)
        for k in ("below", "above"):
            v = getattr(self, k)
            if isinstance(v, str):
                setattr(self, k, parse_colour(v))
            elif v is not None:
                setattr(self, k, tuple(int(c) for c in v))

    def colorize_kwargs(self) -> dict:
        """Keyword arguments of palettes.colorize_ex."""
        return {"below": self.below, "above": self.above, "bands": self.bands,
                "rest": self.rest, "alarms": self.alarms}

    def legend_kwargs(self) -> dict:
        """Keyword arguments of colorbar.legend_image (the unit included)."""
        return {**self.colorize_kwargs(), "units": self.units}

    def record(self) -> dict:
        """JSON-able: {"units", "below", "above", "isotherms": {"rest", "bands"},
        "alarms"} (colours as #rrggbb)."""
        return {"units": self.units,
                "below": colour_hex(self.below) if self.below is not None else None,
                "above": colour_hex(self.above) if self.above is not None else None,
                "isotherms": {"rest": self.rest, "bands": [b.as_dict() for b in self.bands]},
                "alarms": [a.record() for a in self.alarms]}

    def to_json(self) -> str:
        return json.dumps(self.record(), sort_keys=True)

    @classmethod
    def from_record(cls, d: dict | None) -> "ColourRules":
        d = d or {}
        iso = d.get("isotherms") or {}
        return cls(below=d.get("below"), above=d.get("above"), bands=iso.get("bands", []),
                   rest=iso.get("rest", "palette"), alarms=d.get("alarms", []),
                   units=d.get("units", "C"))

    @classmethod
    def from_json(cls, text: str | None) -> "ColourRules":
        """The rules of a JSON record ('' or None: none)."""
        return cls.from_record(json.loads(text) if text else None)
