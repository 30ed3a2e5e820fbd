"""Emissivity / reflected temperature / atmosphere correction against the radiometry notes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from addon.radiometry.emissivity import (
    C1L,
    C2,
    GLASS_IEC_62446_3,
    apparent,
    atmospheric_transmission,
    band_radiance,
    correct,
    fresnel_emissivity,
    inverse_band_radiance,
    table_emissivity,
)
from addon.radiometry.materials import PRESETS, UnknownMaterialError, emissivity_of

# docs/radiometry.md: (T_m, eps, T_refl) -> (Stefan-Boltzmann, 8-14 um band), all degC
REFERENCE = [
    (30.0, 0.95, 20.0, 30.500, 30.502),
    (50.0, 0.95, 20.0, 51.364, 51.392),
    (30.0, 0.50, 20.0, 39.098, 39.182),
    (80.0, 0.80, 25.0, 90.391, 91.047),
]


@pytest.mark.parametrize("tm, eps, tr, sb, band", REFERENCE)
def test_reference_table(tm, eps, tr, sb, band):
    assert abs(correct(tm, eps, tr, model="broadband") - sb) < 0.005
    assert abs(correct(tm, eps, tr, model="band") - band) < 0.005


def test_reference_table_vectorised():
    tm, eps, tr, sb, band = (np.array(c) for c in zip(*REFERENCE))
    np.testing.assert_allclose(correct(tm, eps, tr, model="broadband"), sb, atol=0.005)
    np.testing.assert_allclose(correct(tm, eps, tr), band, atol=0.005)


@pytest.mark.parametrize("model", ["band", "broadband"])
def test_identity(model):
    t = np.array([-20.0, 0.0, 25.3, 80.0, 300.0])
    assert np.array_equal(correct(t, 1.0, 20.0, model=model), t)
    # the image's own emissivity / reflected temperature give the input back
    assert np.array_equal(correct(t, 0.93, 12.0, model=model, image_emissivity=0.93,
                                  image_reflected_C=12.0), t)
    # not short-circuited (full forward + Newton inverse): still within 1e-9 of the input
    near = correct(t, 1.0 - 1e-15, 20.0, model=model)
    np.testing.assert_allclose(near, t, atol=1e-9)


@pytest.mark.parametrize("model", ["band", "broadband"])
def test_round_trip(model):
    rng = np.random.default_rng(0)
    t_obj = rng.uniform(-30.0, 150.0, 200)
    eps = rng.uniform(0.6, 1.0, 200)
    refl = rng.uniform(-40.0, 40.0, 200)
    tau = rng.uniform(0.8, 1.0, 200)
    kw = dict(model=model, tau=tau, atmosphere_C=15.0, image_emissivity=0.95,
              image_reflected_C=20.0)
    t_app = apparent(t_obj, eps, refl, **kw)
    assert not np.allclose(t_app, t_obj)
    np.testing.assert_allclose(correct(t_app, eps, refl, **kw), t_obj, atol=1e-6, rtol=0)


def test_undo_image_correction():
    # a camera at eps0 = 0.95 / 20 degC showed 30.502; the raw (eps=1) reading was 30 degC
    shown = correct(30.0, 0.95, 20.0)
    back = correct(shown, 1.0, 20.0, image_emissivity=0.95, image_reflected_C=20.0)
    assert abs(back - 30.0) < 1e-6
    # and re-correcting with another eps goes through the measured signal
    direct = correct(30.0, 0.80, 20.0)
    via = correct(shown, 0.80, 20.0, image_emissivity=0.95, image_reflected_C=20.0)
    assert abs(direct - via) < 1e-6


def brute_band(T, lo=8.0, hi=14.0, n=100_000):
    lam = np.linspace(lo, hi, n + 1)
    f = C1L / lam ** 5 / np.expm1(C2 / (lam * T))
    h = (hi - lo) / n
    # composite Simpson (n even): error far below 1e-6 relative
    return h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())


@pytest.mark.parametrize("T", [200.0, 273.15, 300.0, 373.15, 800.0, 1500.0])
def test_band_radiance_vs_brute_force(T):
    assert abs(band_radiance(T) / brute_band(T) - 1) < 1e-6
    assert abs(band_radiance(T, band=(3.0, 5.0)) / brute_band(T, 3.0, 5.0) - 1) < 1e-6


def test_band_radiance_value_and_shape():
    # about 37 % of the blackbody radiance sigma T^4 / pi lies in 8-14 um at 300 K
    frac = band_radiance(300.0) / (5.670374419e-8 * 300.0 ** 4 / math.pi)
    assert 0.35 < frac < 0.40
    a = np.full((3, 4), 300.0)
    assert band_radiance(a).shape == (3, 4)
    assert band_radiance(0.0) == 0.0


def test_inverse_accuracy():
    T = np.concatenate([np.linspace(180.0, 500.0, 321), [700.0, 1200.0, 2500.0]])
    np.testing.assert_allclose(inverse_band_radiance(band_radiance(T)), T, atol=1e-6, rtol=0)
    T2 = np.array([250.0, 600.0])
    np.testing.assert_allclose(inverse_band_radiance(band_radiance(T2, (3, 5)), (3, 5)), T2,
                               atol=1e-6, rtol=0)
    assert np.isnan(inverse_band_radiance(-1.0))
    assert np.isnan(inverse_band_radiance(0.0))


def test_nan_passes_through():
    t = np.array([[30.0, np.nan], [50.0, 40.0]])
    eps = np.array([[0.9, 0.9], [np.nan, 0.9]])
    for model in ("band", "broadband"):
        out = correct(t, eps, 20.0, model=model)
        assert out.shape == (2, 2)
        assert np.isnan(out[0, 1]) and np.isnan(out[1, 0])
        assert np.isfinite(out[0, 0]) and np.isfinite(out[1, 1])
    assert np.isnan(band_radiance(np.nan))
    assert np.isnan(atmospheric_transmission(np.array([np.nan]), 50, 20)).all()
    assert np.isnan(fresnel_emissivity(0.95, np.nan))
    assert np.isnan(table_emissivity(np.array([np.nan, 30.0]))[0])


def test_over_correction_is_nan():
    # eps small, cold object, hot surroundings: no positive object radiance left
    assert np.isnan(correct(-30.0, 0.1, 60.0))
    assert np.isnan(correct(-30.0, 0.1, 60.0, model="broadband"))


def test_invalid_emissivity():
    with pytest.raises(ValueError):
        correct(30.0, 0.0, 20.0)
    with pytest.raises(ValueError):
        correct(30.0, 1.2, 20.0)
    with pytest.raises(ValueError):
        correct(30.0, 0.9, 20.0, model="mwir")


@pytest.mark.parametrize("angle, expected", [(45, 0.939), (60, 0.899), (70, 0.816), (80, 0.601)])
def test_fresnel_notes(angle, expected):
    assert abs(fresnel_emissivity(0.95, angle) - expected) < 0.001


def test_fresnel_properties():
    for eps_n in (0.5, 0.8, 0.95, 0.99):
        assert abs(fresnel_emissivity(eps_n, 0.0) - eps_n) < 1e-12
        e = fresnel_emissivity(eps_n, np.linspace(0, 89, 90))
        assert ((e >= 0) & (e <= 1)).all()
        assert (np.diff(e[82:]) < 0).all() and e[-1] < eps_n   # falls off at grazing angles
    assert fresnel_emissivity(1.0, 60.0) == 1.0
    assert fresnel_emissivity(0.95, 90.0) == 0.0
    assert np.isnan(fresnel_emissivity(0.95, 95.0))


def test_glass_table():
    assert table_emissivity(0.0) == 0.88
    assert table_emissivity(20.0) == 0.88
    assert table_emissivity(60.0) == pytest.approx(0.80)
    assert table_emissivity(62.5) == pytest.approx(0.78)
    assert table_emissivity(77.5) == pytest.approx(0.52)
    assert table_emissivity(85.0) == pytest.approx(0.44)
    np.testing.assert_allclose(table_emissivity(np.array([42.5, 72.0]), GLASS_IEC_62446_3),
                               [0.865, 0.66])
    assert table_emissivity(30.0, [(0, 0.9), (90, 0.0)]) == pytest.approx(0.6)


def test_atmospheric_transmission():
    assert atmospheric_transmission(0.0, 50.0, 20.0) == 1.0
    d = np.array([1.0, 10.0, 50.0, 200.0, 1000.0])
    tau = atmospheric_transmission(d, 50.0, 20.0)
    assert (np.diff(tau) < 0).all() and (tau < 1).all() and (tau > 0).all()
    rh = np.array([10.0, 30.0, 50.0, 80.0, 100.0])
    assert (np.diff(atmospheric_transmission(100.0, rh, 20.0)) < 0).all()
    # by hand from the notes at d = 10 m, RH 50 %, 20 degC
    t = 20.0
    h2o = 0.5 * math.exp(1.5587 + 0.06939 * t - 0.00027816 * t ** 2 + 6.8455e-7 * t ** 3)
    sd, sh = math.sqrt(10.0), math.sqrt(h2o)
    expected = (1.9 * math.exp(-sd * (0.006569 - 0.002276 * sh))
                + (1 - 1.9) * math.exp(-sd * (0.01262 - 0.00667 * sh)))
    assert abs(atmospheric_transmission(10.0, 50.0, 20.0) - expected) < 1e-12
    assert 0.97 < expected < 0.99


def test_correct_with_atmosphere():
    tau = atmospheric_transmission(30.0, 60.0, 15.0)
    t_app = apparent(25.0, 0.92, 10.0, tau=tau, atmosphere_C=15.0)
    assert abs(correct(t_app, 0.92, 10.0, tau=tau, atmosphere_C=15.0) - 25.0) < 1e-6
    # per-texel distances
    taus = atmospheric_transmission(np.array([5.0, 50.0, 150.0]), 60.0, 15.0)
    out = correct(np.full(3, 20.0), 0.95, 10.0, tau=taus, atmosphere_C=15.0)
    assert out.shape == (3,) and np.isfinite(out).all()


def test_presets():
    assert emissivity_of("red brick") == 0.90
    assert emissivity_of("Red Brick") == 0.90
    for name in ("concrete", "limestone", "sandstone", "marble", "granite", "lime plaster",
                 "gypsum plaster", "wood (planed oak)", "glass (normal)", "clay roof tile",
                 "slate", "bitumen / roofing felt", "painted surface (non-metallic paint)",
                 "copper (oxidised)", "iron (weathered / rusted)", "aluminium (polished)",
                 "galvanised steel", "water", "snow"):
        assert name in PRESETS
    for name, p in PRESETS.items():
        assert set(p) == {"emissivity", "source", "note"}
        assert 0 < p["emissivity"] <= 1
        assert p["source"] and p["note"]
    with pytest.raises(KeyError) as err:
        emissivity_of("unobtainium")
    assert isinstance(err.value, UnknownMaterialError)
    assert "red brick" in str(err.value) and "unobtainium" in str(err.value)
