"""Isotherm bands and building-audit alarms (addon.inspection.alarms, palettes.colorize_ex,
the legend's units): dew points against the literature and an independent saturation-pressure
formula, f_Rsi, and areas on a plane of known geometry whose temperature field makes every
band's area analytic. No bpy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from addon.display import colorbar, palettes, units
from addon.display.palettes import NO_DATA_RGB, IsothermBand, colorize, colorize_ex
from addon.inspection import alarms as A
from addon.inspection import roi
from addon.texturing import atlas as atlas_mod

# ------------------------------------------------------------------------------ dew point

#: Dew points (°C) of DIN 4108-3's table (Taupunkttemperatur, air temperature and relative
#: humidity; values to 0.1 K), reproduced in most building-physics handbooks.
DIN_4108_3 = [(20, 30, 1.9), (20, 40, 6.0), (20, 50, 9.3), (20, 60, 12.0), (20, 70, 14.4),
              (20, 80, 16.4), (20, 90, 18.3), (10, 80, 6.7), (25, 60, 16.7), (30, 50, 18.4)]


def _hardy_es(T_C):
    """Saturation vapour pressure over water (Pa), Hardy 1998 (ITS-90 formulation of Wexler
    1976): independent of the Magnus fit."""
    g = (-2.8365744e3, -6.028076559e3, 1.954263612e1, -2.737830188e-2, 1.6261698e-5,
         7.0229056e-10, -1.8680009e-13)
    T = np.asarray(T_C, np.float64) + 273.15
    return np.exp(sum(gi * T ** (i - 2) for i, gi in enumerate(g)) + 2.7150305 * np.log(T))


def _hardy_dew_point(T_air, RH):
    """The dew point from Hardy's e_s, inverted by bisection (to 1e-9 K)."""
    e = RH / 100.0 * _hardy_es(T_air)
    lo, hi = -80.0, float(T_air)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _hardy_es(mid) < e else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("T,RH,Td", DIN_4108_3)
def test_dew_point_matches_the_din_table(T, RH, Td):
    assert A.dew_point(T, RH) == pytest.approx(Td, abs=0.06)        # the table rounds to 0.1
    assert A.dew_point(T, RH, "alduchov-eskridge1996") == pytest.approx(Td, abs=0.06)


def test_dew_point_against_an_independent_formula_over_the_valid_range():
    """Within 0.1 K of Hardy's ITS-90 saturation pressure for air at -20..50 °C, 10..100 %."""
    worst = 0.0
    for T in np.arange(-20.0, 50.1, 5.0):
        for RH in (10, 20, 35, 50, 65, 80, 95, 100):
            d = abs(A.dew_point(T, RH) - _hardy_dew_point(T, RH))
            worst = max(worst, d)
    assert worst < 0.1, worst
    assert A.dew_point(20, 50) == pytest.approx(9.255, abs=1e-3)   # docs/radiometry.md
    assert A.dew_point(20.0, 100.0) == pytest.approx(20.0, abs=1e-12)
    # vectorised
    np.testing.assert_allclose(A.dew_point(np.array([20.0, 10.0]), np.array([50.0, 80.0])),
                               [A.dew_point(20, 50), A.dew_point(10, 80)])


def test_dew_point_refuses_outside_the_magnus_range():
    for T, RH in ((70, 50), (-50, 50), (20, 0), (20, 101), (float("nan"), 50), (20, -5)):
        with pytest.raises(ValueError):
            A.dew_point(T, RH)
    with pytest.raises(ValueError, match="-40"):
        A.dew_point(55, 50, "alduchov-eskridge1996")      # AERK: -40..50 °C
    with pytest.raises(ValueError):
        A.dew_point(20, 50, "goff-gratch")


def test_mould_limit_is_the_80_percent_surface_humidity():
    T80 = A.mould_limit(20, 50)
    assert A.surface_humidity(T80, 20, 50) == pytest.approx(80.0, abs=1e-9)
    assert A.surface_humidity(A.dew_point(20, 50), 20, 50) == pytest.approx(100.0, abs=1e-9)
    assert T80 == pytest.approx(12.6, abs=0.05)
    # the conservators' ~3 K margin is this difference for usual room air
    for T, RH in ((20, 50), (18, 60), (22, 45)):
        assert 2.9 < A.mould_limit(T, RH) - A.dew_point(T, RH) < 3.6


# ------------------------------------------------------------------------------ f_Rsi

def test_frsi_and_its_limit():
    assert A.frsi(12.5, 20, -5) == pytest.approx(0.7)
    np.testing.assert_allclose(A.frsi(np.array([-5.0, 20.0, 7.5]), 20, -5), [0, 1, 0.5])
    assert A.frsi_limit(20, -5, 0.7) == pytest.approx(12.5)
    with pytest.raises(ValueError, match="different inside and outside"):
        A.frsi(10, 20, 20)
    with pytest.raises(ValueError, match="different inside and outside"):
        A.FrsiAlarm(20, 20)
    a = A.FrsiAlarm(20, -5)
    assert a.threshold == 0.7 and a.limit_C == pytest.approx(12.5)
    T = np.array([12.0, 12.5, 13.0, np.nan])
    f = A.frsi(T, 20, -5)
    assert list(a.mask(T)) == [True, False, False, False]
    assert list(a.mask(T)) == list(np.nan_to_num(f, nan=1) < 0.7)
    # summer (inside cooler): f < 0.7 means a surface too warm
    s = A.FrsiAlarm(22, 32, 0.7)
    assert s.limit_C == pytest.approx(25.0)
    assert list(s.mask(np.array([24.0, 26.0]))) == [False, True]
    assert list(s.mask(np.array([24.0, 26.0]))) == list(A.frsi(np.array([24.0, 26.0]), 22,
                                                               32) < 0.7)
    assert A.FrsiAlarm(20, 15).warnings() and not a.warnings()
    for bad in (0, 1.5, float("nan")):
        with pytest.raises(ValueError):
            A.FrsiAlarm(20, -5, bad)


def test_dew_point_alarm():
    a = A.DewPointAlarm(20, 50)
    assert a.margin_K == 0 and a.limit_C == pytest.approx(9.255, abs=1e-3)
    m = A.DewPointAlarm(20, 50, A.MOULD_MARGIN_K)
    assert m.limit_C == pytest.approx(a.limit_C + 3.0)
    T = np.array([9.0, a.limit_C, 9.5, np.nan])
    assert list(a.mask(T)) == [True, True, False, False]
    rec = m.record()
    assert rec["dew_point_C"] == pytest.approx(9.255, abs=1e-3)
    assert rec["parameters"] == {"air_C": 20.0, "humidity_percent": 50.0, "margin_K": 3.0}
    assert rec["constants"]["A"] == 17.62 and rec["constants"]["B_C"] == 243.12
    assert A.alarm_from_record(rec) == m
    with pytest.raises(ValueError, match="margin"):
        A.DewPointAlarm(20, 50, -1)


# ------------------------------------------------------------------------------ specs

def test_command_line_specs():
    b = A.parse_isotherm("15:20:cyan")
    assert (b.kind, b.low, b.high, b.colour) == ("between", 15.0, 20.0, (0, 255, 255))
    b = A.parse_isotherm("25::red")
    assert (b.kind, b.low, b.high, b.colour, b.name) == ("above", 25.0, None, (255, 0, 0),
                                                         "above 25 °C")
    b = A.parse_isotherm(":-2.5:#00FF80")
    assert (b.kind, b.high, b.colour) == ("below", -2.5, (0, 255, 128))
    for bad in ("15:20", "::red", "20:15:red", "15:20:reddish", "a:20:red", "15:20:#12345",
                "-300:0:red", "15:inf:red"):
        with pytest.raises(ValueError):
            A.parse_isotherm(bad)
    d = A.parse_alarm("dewpoint:20:50")
    assert isinstance(d, A.DewPointAlarm) and d.margin_K == 0
    assert A.parse_alarm("dewpoint:20:50:3").margin_K == 3
    f = A.parse_alarm("frsi:20:-5")
    assert isinstance(f, A.FrsiAlarm) and f.threshold == 0.7
    assert A.parse_alarm("frsi:20:-5:0.75").threshold == 0.75
    for bad in ("dewpoint:20", "dewpoint:20:150", "dewpoint:x:50", "frsi:20:20",
                "frsi:20:-5:2", "mould:20:50", "dewpoint:20:50:3:4"):
        with pytest.raises(ValueError):
            A.parse_alarm(bad)


# ------------------------------------------------------------------------------ colours

def test_bands_precedence_rest_and_alarms():
    T = np.array([5.0, 12.0, 15.0, 18.0, 25.0, np.nan, 50.0])
    base = colorize(T, 0, 30, "iron")
    red, green, blue = (255, 0, 0), (0, 255, 0), (0, 0, 255)
    bands = [IsothermBand("between", 10, 16, red), IsothermBand("between", 14, 20, green),
             IsothermBand("above", 24, None, blue)]
    out = colorize_ex(T, 0, 30, "iron", bands=bands, above=(255, 255, 0))
    assert tuple(out[0]) == tuple(base[0])               # outside every band: the palette
    assert tuple(out[1]) == red
    assert tuple(out[2]) == green and tuple(out[3]) == green   # later band over earlier
    assert tuple(out[4]) == blue and tuple(out[6]) == blue     # a band beats 'above'
    assert tuple(out[5]) == NO_DATA_RGB
    grey = colorize_ex(T, 0, 30, "iron", bands=bands, rest="grey")
    g = int(round(palettes.luminance(base[0].astype(float))))
    assert tuple(grey[0]) == (g, g, g) and tuple(grey[1]) == red
    # alarms over the bands, later over earlier
    dew = A.DewPointAlarm(20, 50, 3.0, colour=(10, 20, 30))       # T <= 12.26
    fr = A.FrsiAlarm(20, -5, 0.7, colour=(40, 50, 60))           # T < 12.5
    al = colorize_ex(T, 0, 30, "iron", bands=bands, alarms=[dew, fr])
    assert tuple(al[0]) == (40, 50, 60) and tuple(al[1]) == (40, 50, 60)
    assert tuple(al[2]) == green and tuple(al[5]) == NO_DATA_RGB
    al2 = colorize_ex(T, 0, 30, "iron", bands=bands, alarms=[fr, dew])
    assert tuple(al2[1]) == (10, 20, 30)
    # the single isotherm of earlier versions is one band
    assert np.array_equal(colorize_ex(T, 0, 30, "iron", isotherm=(16, 10, red, "grey")),
                          colorize_ex(T, 0, 30, "iron", bands=bands[:1], rest="grey"))
    with pytest.raises(ValueError):
        colorize_ex(T, 0, 30, isotherm=(10, 16, red, "grey"), bands=bands)
    with pytest.raises(ValueError):
        IsothermBand("inside", 1, 2)
    with pytest.raises(ValueError):
        IsothermBand("above", None, 2)


def test_colour_rules_round_trip():
    r = A.ColourRules(below=(0, 0, 0), bands=[A.parse_isotherm("15:20:cyan"),
                                              A.parse_isotherm("25::red")],
                      rest="grey", alarms=[A.DewPointAlarm(20, 50), A.FrsiAlarm(20, -5)],
                      units="F")
    back = A.ColourRules.from_json(r.to_json())
    assert back.record() == r.record() and back.units == "F"
    assert back.record()["isotherms"]["bands"][1] == {
        "name": "above 25 °C", "kind": "above", "low_C": 25.0, "high_C": None,
        "colour": "#ff0000"}
    T = np.linspace(0, 30, 61)
    assert np.array_equal(colorize_ex(T, 0, 30, "iron", **back.colorize_kwargs()),
                          colorize_ex(T, 0, 30, "iron", **r.colorize_kwargs()))
    assert A.ColourRules.from_json("").record()["alarms"] == []


# ------------------------------------------------------------------------------ units

def test_units_conversion():
    assert units.from_celsius(20.0, "K") == pytest.approx(293.15)
    assert units.from_celsius(100.0, "°F") == pytest.approx(212.0)
    assert units.to_celsius(32.0, "F") == pytest.approx(0.0)
    np.testing.assert_allclose(units.to_celsius(units.from_celsius([-40.0, 37.0], "F"), "F"),
                               [-40.0, 37.0])
    assert [units.unit_label(u) for u in ("C", "kelvin", "degF")] == ["°C", "K", "°F"]
    with pytest.raises(ValueError):
        units.unit_key("R")
    assert units.blender_unit("NONE", "KELVIN") == "C"
    assert units.blender_unit("METRIC", "CELSIUS") == "C"
    assert units.blender_unit("METRIC", "ADAPTIVE") == "K"
    assert units.blender_unit("IMPERIAL", "FAHRENHEIT") == "F"
    assert units.blender_unit("IMPERIAL", "KELVIN") == "K"


def test_legend_ticks_in_the_display_unit():
    vals, texts, fr = colorbar.legend_ticks(10.0, 30.0, "°C")
    assert vals[0] == 10 and texts[-1] == "30"
    vals, texts, fr = colorbar.legend_ticks(10.0, 30.0, "K")
    # labels are round kelvin values, placed where they are on the °C bar
    for v, t, f in zip(vals, texts, fr):
        assert float(t) == v and v == round(v)
        assert 10.0 + f * 20.0 == pytest.approx(units.to_celsius(v, "K"))
    assert 285 in vals and 300 in vals
    vals, texts, fr = colorbar.legend_ticks(0.0, 30.0, "F")
    assert vals[0] >= 32 and vals[-1] <= 86 and all(0 <= f <= 1 for f in fr)
    for v, f in zip(vals, fr):
        assert f * 30.0 == pytest.approx(units.to_celsius(v, "F"))
    a = colorbar.legend_image(10, 30, "iron", units="°C")
    b = colorbar.legend_image(10, 30, "iron", units="K")
    c = colorbar.legend_image(10, 30, "iron", units="°F")
    assert not np.array_equal(a, b) and not np.array_equal(a, c)
    x0, y0, x1, y1 = colorbar.legend_layout(120, 600, None, "K")["bar"]
    assert np.array_equal(a[y0:y1, x0:x1], b[y0:y1, x0:x1])       # the same bar
    with pytest.raises(ValueError):
        colorbar.legend_image(10, 30, "iron", units="Rankine")


def test_legend_bar_shows_the_bands_and_alarms():
    W, H = 120, 600
    band = IsothermBand("between", 15, 20, (0, 255, 0))
    dew = A.DewPointAlarm(20, 50, colour=(0, 0, 255))             # T <= 9.26
    img = colorbar.legend_image(0, 30, "iron", W, H, bands=[band], alarms=[dew])
    plain = colorbar.legend_image(0, 30, "iron", W, H)
    x0, y0, x1, y1 = colorbar.legend_layout(W, H, None, "°C")["bar"]
    n = y1 - y0
    rows = np.arange(y0 + 1, y1 - 1)
    v = 30.0 * (1.0 - (rows - y0 + 0.5) / n)
    col = img[rows, (x0 + x1) // 2, :3]
    ref = plain[rows, (x0 + x1) // 2, :3]
    inb, ina = (v >= 15) & (v <= 20), v <= dew.limit_C
    assert np.all(col[inb] == (0, 255, 0)) and np.all(col[ina] == (0, 0, 255))
    assert np.array_equal(col[~inb & ~ina], ref[~inb & ~ina])
    # the model's colours: colorize_ex of the same values
    assert np.array_equal(col, colorize_ex(v, 0, 30, "iron", bands=[band], alarms=[dew]))


# ------------------------------------------------------------------------------ areas

#: A 2 m x 3 m plane (x across, y up), T = 10 + 5 x °C: 10 °C at x = 0, 20 °C at x = 2.
PLANE_W, PLANE_H = 2.0, 3.0


def _plane_field(x):
    return 10.0 + 5.0 * np.asarray(x)


@pytest.fixture(scope="module")
def plane():
    V = np.array([[0, 0, 0], [PLANE_W, 0, 0], [PLANE_W, PLANE_H, 0], [0, PLANE_H, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    at = atlas_mod.unwrap(V, F, texel_size=0.01)
    surf = atlas_mod.rasterize(at)
    areas = roi.texel_areas(at, surf)
    return at, surf, _plane_field(surf.xyz[:, 0]), areas


def _strip(x0, x1):
    """The analytic area (m²) of the plane between x0 and x1."""
    return (min(x1, PLANE_W) - max(x0, 0.0)) * PLANE_H


def test_band_and_alarm_areas_on_a_plane(plane):
    at, surf, T, areas = plane
    assert areas.sum() == pytest.approx(6.0, rel=1e-9)
    bands = [IsothermBand("between", 12, 16), IsothermBand("above", 18),
             IsothermBand("below", None, 11)]
    dew = A.DewPointAlarm(20, 65)                     # T <= 13.217: x <= 0.6434
    fr = A.FrsiAlarm(20, -5)                          # T < 12.5: x < 0.5
    got = A.rule_areas(T, areas, bands, [dew, fr])
    tol = 0.03 * PLANE_H                               # three texel columns of 1 cm
    want_b = [_strip(0.4, 1.2), _strip(1.6, 2.0), _strip(0.0, 0.2)]
    for b, want in zip(bands, want_b):
        e = got["isotherms"][b.name]
        assert e["area_m2"] == pytest.approx(want, abs=tol), b.name
        assert e["share"] == pytest.approx(want / 6.0, abs=tol / 6)
    xd = (dew.limit_C - 10.0) / 5.0
    assert got["alarms"]["dew point"]["area_m2"] == pytest.approx(_strip(0, xd), abs=tol)
    assert got["alarms"]["f_Rsi"]["area_m2"] == pytest.approx(_strip(0, 0.5), abs=tol)
    assert got["area_seen_m2"] == pytest.approx(6.0)
    # unseen texels count in neither the area nor the share's basis
    T2 = T.copy()
    T2[surf.xyz[:, 1] > 1.5] = np.nan                  # the top half unseen
    half = A.rule_areas(T2, areas, bands[:1])
    assert half["area_seen_m2"] == pytest.approx(3.0, abs=0.03)
    assert half["isotherms"][bands[0].name]["area_m2"] == pytest.approx(1.2, abs=tol / 2)
    assert half["isotherms"][bands[0].name]["share"] == pytest.approx(0.4, abs=0.01)


def test_region_statistics_carry_band_and_alarm_areas(plane):
    at, surf, T, areas = plane
    lower = surf.face == 0                            # the triangle below the diagonal
    band = IsothermBand("between", 15, 20, name="warm")
    fr = A.FrsiAlarm(20, -5)
    st = roi.region_stats("lower", T, areas, lower, bands=[band], alarms=[fr])
    # triangle (0,0)-(2,0)-(2,3): height at x is 1.5 x; x in [1, 2]: 2.25 m²; x < 0.5: 0.1875
    assert st.area_m2 == pytest.approx(3.0)
    assert st.isotherms["warm"]["area_m2"] == pytest.approx(2.25, abs=0.03)
    assert st.isotherms["warm"]["share"] == pytest.approx(0.75, abs=0.01)
    assert st.alarms["f_Rsi"]["area_m2"] == pytest.approx(0.1875, abs=0.01)
    d = st.as_dict()
    assert set(d["isotherms"]) == {"warm"} and set(d["alarms"]) == {"f_Rsi"}
    assert "isotherms" not in roi.region_stats("x", T, areas, lower).as_dict()


def test_region_csv_has_band_columns(plane, tmp_path):
    import csv

    at, surf, T, areas = plane
    band = IsothermBand("between", 15, 20, name="warm")
    st = [roi.region_stats("all", T, areas, np.ones(len(T), bool), bands=[band]),
          roi.region_stats("none", T, areas, np.zeros(len(T), bool))]
    p = roi.write_regions_csv(str(tmp_path / "r.csv"), st)
    rows = list(csv.reader(open(p, encoding="utf-8")))
    assert rows[0][-2:] == ["warm area_m2", "warm share"]
    assert float(rows[1][-2]) == pytest.approx(3.0, abs=0.03) and rows[2][-1] == ""


def test_unique_names():
    assert A.unique_names(["f_Rsi", "dew point", "f_Rsi", "f_Rsi"]) == [
        "f_Rsi", "dew point", "f_Rsi 2", "f_Rsi 3"]
    assert math.isclose(A.frsi(0.0, 1.0, -1.0), 0.5)
