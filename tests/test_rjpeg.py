"""FLIR radiometric JPEGs (addon.radiometry.rjpeg) and their way into read_radiometric.

Checked against truth: Thermimage's published test vectors (temp2raw, raw2temp, SampleSEQ),
the ExifTool 12.35 dumps of the samples in shared/data/rjpeg-samples (parameters, raw image,
the cameras' own max/min), and flyr (an independent Python decoder, a development-only
dependency) pixel by pixel. DJI R-JPEGs: the refusal, and the Thermal SDK path with a fake
dji_irp. Then seeded mutations of real files: each reads or is refused with a SurveyError
naming it, within a stated memory bound.
"""

from __future__ import annotations

import json
import os
import random
import re
import struct
import sys
import tracemalloc

import numpy as np
import pytest

from addon.errors import SurveyError
from addon.radiometry import rjpeg
from addon.radiometry.emissivity import atmospheric_transmission
from addon.radiometry.rasters import read_radiometric
from helpers.env import SHARED
from helpers.rjpeg_files import build_fff, build_jpeg, flir_segments

SAMPLES = os.path.join(SHARED, "data", "rjpeg-samples")
FLIR_SAMPLES = ["FLIR", "FLIR_AX8", "FLIR_B60", "FLIR_E40", "FLIR_T640", "DJI_XT2"]
ZERO_C = 273.15


def sample(name: str) -> str:
    """A sample R-JPEG of the shared material; AssertionError naming it when missing (never
    skipped, as helpers.env's DUNR survey)."""
    p = os.path.join(SAMPLES, name + ".jpg")
    assert os.path.isfile(p), (f"the shared R-JPEG sample is missing: {p} (put the shared "
                               "material beside the checkout as ../shared, or point "
                               "THERMAL3D_SHARED at it)")
    return p


def _flyr():
    try:
        import flyr
    except ImportError:                                  # pragma: no cover
        pytest.fail("flyr is missing: pip install -r requirements-dev.txt")
    return flyr


def dump(name: str) -> dict:
    """The ExifTool dump of a sample: {tag name: text}, first occurrence."""
    out: dict = {}
    with open(os.path.join(SAMPLES, name + ".exiftool.txt"), encoding="utf-8") as fh:
        for line in fh:
            if ":" in line:
                k, v = line.split(":", 1)
                out.setdefault(k.strip(), v.strip())
    return out


def num(text: str) -> float:
    """'20.0 C' -> 20.0, '1.00 m' -> 1.0, '50.0 %' -> 50.0."""
    return float(text.split()[0])


# ------------------------------------------------------------------ Thermimage vectors

#: The constants of Thermimage's SC660 and of its SampleSEQ.seq (that file's own FFF
#: CameraInfo, read with this module: FLIR SC660 serial 404003980, emissivity 0.95, 1 m,
#: 20 °C reflected/atmosphere/window, window transmission 1, RH 50 %).
SC660 = rjpeg.FlirParameters(
    planck_r1=21106.77, planck_b=1501.0, planck_f=1.0, planck_o=-7340.0,
    planck_r2=0.012545258, emissivity=1.0, object_distance_m=0.0, reflected_C=20.0,
    atmosphere_C=20.0, window_C=20.0, window_transmission=1.0, humidity_percent=50.0,
    alpha1=0.006569, alpha2=0.01262, beta1=-0.002276, beta2=-0.00667, x=1.9)


def two_pass_celsius(raw, p: rjpeg.FlirParameters):
    """Thermimage's raw2temp (also flirimageextractor's and flyr's): the air split into two
    halves, τ(d/2) between object and window and again between window and camera; window
    emissivity 1 − transmission, window reflection 0. Only here, for the comparisons."""
    t1 = t2 = atmospheric_transmission(p.object_distance_m / 2, p.humidity_percent,
                                       p.atmosphere_C, p.x, p.alpha1, p.alpha2, p.beta1,
                                       p.beta2)
    e, tw = p.emissivity, p.window_transmission

    def s(t_c):
        return rjpeg.planck_signal(t_c + ZERO_C, p)

    obj = (np.asarray(raw, np.float64) / (e * t1 * tw * t2)
           - (1 - t1) / (e * t1) * s(p.atmosphere_C)
           - (1 - t2) / (e * t1 * tw * t2) * s(p.atmosphere_C)
           - (1 - tw) / (e * t1 * tw) * s(p.window_C)
           - (1 - e) / e * s(p.reflected_C))
    return rjpeg.signal_kelvin(obj, p) - ZERO_C


def test_thermimage_temp2raw():
    assert rjpeg.celsius_to_raw(23.0, SC660) == pytest.approx(17994.06, abs=0.005)
    assert rjpeg.raw_to_celsius(17994.06349, SC660) == pytest.approx(23.0, abs=1e-6)


def test_thermimage_raw2temp_window_vector():
    """raw2temp(17994.06, ε 0.95, 1 m, 20 °C, window 0.96, RH 50 %) = 23.31223 °C is their
    two-pass model; the single path (window after the whole air) gives 23.30411 °C: 0.0081 K
    less, the documented difference of the two window models at this distance."""
    p = SC660.with_(emissivity=0.95, object_distance_m=1.0, window_transmission=0.96)
    assert two_pass_celsius(17994.06, p) == pytest.approx(23.31223, abs=5e-6)
    single = rjpeg.raw_to_celsius(17994.06, p)
    assert single == pytest.approx(23.30411, abs=5e-5)
    assert single - 23.31223 == pytest.approx(-0.0081, abs=2e-4)


@pytest.mark.parametrize("raw, want, single", [(17171, 18.30356, 18.30783),
                                               (18272, 24.77367, 24.76205),
                                               (24931, 57.07398, 56.99502)])
def test_thermimage_sample_seq(raw, want, single):
    """SampleSEQ (SC660, ε 0.95, 1 m): the two-pass values to 1e-5 K; the single path is
    0.004 K above at 18 °C (the object is near the air's 20 °C) and 0.079 K below at 57 °C
    (τ(1 m) = 0.99394 against τ(0.5 m)² = 0.99146 in the two-pass model)."""
    p = SC660.with_(emissivity=0.95, object_distance_m=1.0)
    assert two_pass_celsius(raw, p) == pytest.approx(want, abs=1e-5)
    assert rjpeg.raw_to_celsius(raw, p) == pytest.approx(single, abs=1e-5)


def test_round_trip_with_window_and_distances():
    p = SC660.with_(emissivity=0.9, object_distance_m=12.0, window_transmission=0.8,
                    window_C=5.0, reflected_C=-10.0, atmosphere_C=30.0, humidity_percent=80)
    t = np.linspace(-30, 300, 50)
    d = np.linspace(0, 200, 50)
    back = rjpeg.raw_to_celsius(rjpeg.celsius_to_raw(t, p, d), p, d)
    np.testing.assert_allclose(back, t, atol=1e-8)


# ------------------------------------------------------------------ per-texel distance


def test_distance_per_pixel():
    img = rjpeg.read_flir(sample("FLIR_T640"))
    p = img.params
    raw = img.raw[:4, :5]
    np.testing.assert_array_equal(
        rjpeg.raw_to_celsius(raw, p, np.full(raw.shape, p.object_distance_m)),
        rjpeg.raw_to_celsius(raw, p))
    d = np.array([[0.0, 1.0, 10.0, 100.0, np.nan]])          # broadcast over the rows
    t = rjpeg.raw_to_celsius(raw, p, d)
    assert t.shape == raw.shape and np.isnan(t[:, 4]).all() and np.isfinite(t[:, :4]).all()
    # a surface warmer than the 20 °C air: the more air in between, the more it hid
    flat = np.full((4, 5), int(np.median(img.raw)), np.uint16)
    t = rjpeg.raw_to_celsius(flat, p, d)
    assert (t[:, :4] > 30).all() and (np.diff(t[:, :4], axis=1) > 0).all()
    tau = rjpeg.transmission(p, d)
    assert tau[0, 0] == 1.0 and np.isnan(tau[0, 4]) and (np.diff(tau[0, :4]) < 0).all()
    with pytest.raises(SurveyError, match="negative"):
        rjpeg.raw_to_celsius(raw, p, -1.0)
    # τ given directly (a measured transmission) is what the model is run with
    np.testing.assert_allclose(rjpeg.raw_to_celsius(raw, p, tau=tau[0, 2]),
                               rjpeg.raw_to_celsius(raw, p, 10.0), atol=1e-12)
    np.testing.assert_allclose(img.celsius(np.full(img.raw.shape, 1.0)), img.celsius())


def test_parameters_dict_units():
    img = rjpeg.read_flir(sample("FLIR_E40"))
    d = rjpeg.parameters_dict(img.params)
    json.dumps(d)
    assert d["camera_model"] == "FLIR E40" and d["camera_serial"] == "49033333"
    assert (d["planck_R1"], d["planck_B_K"], d["planck_O"]) == (14866.514, 1395.7, -5859.0)
    assert d["emissivity"] == 0.95 and d["object_distance_m"] == 2.0
    assert d["atmospheric_temperature_C"] == pytest.approx(14.0, abs=0.011)
    assert d["relative_humidity_percent"] == pytest.approx(49.0, abs=1e-4)
    assert d["ir_window_transmission"] == 0.98 and d["ir_window_modelled"] is True
    assert d["atmospheric_transmission"] == pytest.approx(0.99267, abs=1e-5)
    assert d["raw_value_range"] == [7783, 57300]
    assert "single path" in d["conversion"]
    assert rjpeg.parameters_dict(img.params, 30.0)["atmospheric_transmission"] < 0.98


# ------------------------------------------------------------------ the samples vs ExifTool


@pytest.mark.parametrize("name", FLIR_SAMPLES)
def test_parameters_match_exiftool(name):
    img = rjpeg.read_flir(sample(name))
    p, x = img.params, dump(name)
    assert p.planck_r1 == pytest.approx(float(x["Planck R1"]), rel=1e-7)
    assert p.planck_b == pytest.approx(float(x["Planck B"]), rel=1e-7)
    assert p.planck_f == pytest.approx(float(x["Planck F"]), rel=1e-7)
    assert p.planck_o == float(x["Planck O"])
    assert p.planck_r2 == pytest.approx(float(x["Planck R2"]), rel=1e-7)
    assert p.emissivity == pytest.approx(float(x["Emissivity"]), abs=0.005)
    assert p.object_distance_m == pytest.approx(num(x["Object Distance"]), abs=0.005)
    for ours, tag in ((p.reflected_C, "Reflected Apparent Temperature"),
                      (p.atmosphere_C, "Atmospheric Temperature"),
                      (p.window_C, "IR Window Temperature")):
        assert ours == pytest.approx(num(x[tag]), abs=0.05), tag    # ExifTool prints %.1f
    assert p.window_transmission == pytest.approx(float(x["IR Window Transmission"]), abs=0.005)
    assert p.humidity_percent == pytest.approx(num(x["Relative Humidity"]), abs=0.05)
    for ours, tag in ((p.alpha1, "Atmospheric Trans Alpha 1"),
                      (p.alpha2, "Atmospheric Trans Alpha 2"),
                      (p.beta1, "Atmospheric Trans Beta 1"),
                      (p.beta2, "Atmospheric Trans Beta 2"), (p.x, "Atmospheric Trans X")):
        assert ours == pytest.approx(float(x[tag]), abs=5e-7), tag
    assert img.size == (int(x["Raw Thermal Image Width"]), int(x["Raw Thermal Image Height"]))
    assert {"PNG": "PNG", "raw": "TIFF"}[img.raw_format] == x["Raw Thermal Image Type"]
    assert p.raw_value_range_min == int(x["Raw Value Range Min"])
    assert p.raw_value_range_max == int(x["Raw Value Range Max"])
    assert p.raw_value_median == int(x["Raw Value Median"])
    assert p.raw_value_range == int(x["Raw Value Range"])
    assert p.camera_model == x["Camera Model"] and p.camera_serial == x["Camera Serial Number"]
    assert p.camera_range_C == (num(x["Camera Temperature Range Min"]),
                                num(x["Camera Temperature Range Max"]))
    assert img.jpeg_size == (int(x["Image Width"]), int(x["Image Height"]))
    assert img.raw.dtype == np.uint16


def _display_span_k(img):
    """The camera's palette span, RawValueMedian ± RawValueRange/2, in kelvin."""
    p = img.params
    lo, hi = p.raw_value_median - p.raw_value_range / 2, p.raw_value_median + p.raw_value_range / 2
    return rjpeg.raw_to_celsius(np.array([lo, hi]), p) + ZERO_C


#: What the dump's "Image Temperature Max/Min" (integer K, maker notes) are per sample:
#: "extremes" - the image's own max/min; "span" - the camera's palette span (RawValueMedian ±
#: RawValueRange/2); "placeholder" - max = min = the camera's CameraTemperatureMinClip, no
#: measurement at all; None - not in the dump.
CAMERA_MAX_MIN = {"FLIR_AX8": "extremes", "FLIR_E40": "extremes and span", "FLIR_T640": "span",
                  "FLIR": "placeholder", "FLIR_B60": "placeholder", "DJI_XT2": None}


@pytest.mark.parametrize("name", FLIR_SAMPLES)
def test_temperatures_vs_camera_max_min(name):
    """Decoded max/min against the camera's (integer K): within 1 K where the camera records
    its image's extremes (AX8: 297.50/298.61 K against 298/299; E40: 291.01/297.82 against
    291/297). The T640 records its palette span instead (301.45/331.22 K from its
    RawValueMedian ± RawValueRange/2, against 301/331): its image reaches 97.7 °C (370.85 K)
    in a hot spot above that span, 25.4 °C (298.60 K) below it. FLIR.jpg and the B60 record
    max = min = their CameraTemperatureMinClip (213 K = −60 °C, 233 K = −40 °C), which is no
    measurement: there the decoded extremes are checked against the span (FLIR.jpg
    299.08/335.38 K against 299.06/334.85; the B60's maximum 272.98 against 273.63, while its
    minimum, the sky at −67.6 °C, is far below its −20 °C range and the span's 260.36 K). The
    XT2's span is its raw minimum and maximum exactly."""
    img = rjpeg.read_flir(sample(name))
    x = dump(name)
    k = img.celsius() + ZERO_C
    lo, hi = float(np.nanmin(k)), float(np.nanmax(k))
    span = _display_span_k(img)
    kind = CAMERA_MAX_MIN[name]
    if kind is None:
        assert "Image Temperature Max" not in x
        assert (img.raw.min(), img.raw.max()) == (
            img.params.raw_value_median - img.params.raw_value_range // 2,
            img.params.raw_value_median + img.params.raw_value_range // 2)
        np.testing.assert_allclose(span, [lo, hi], atol=1e-9)
        return
    cam_max, cam_min = float(x["Image Temperature Max"]), float(x["Image Temperature Min"])
    if "extremes" in kind:
        assert abs(lo - cam_min) <= 1.0 and abs(hi - cam_max) <= 1.0, (lo, hi, cam_min, cam_max)
    if "span" in kind:
        assert abs(span[0] - cam_min) <= 1.0 and abs(span[1] - cam_max) <= 1.0, span
    if name == "FLIR_T640":
        assert hi - cam_max > 35 and cam_min - lo > 2     # a hot spot above the span
    if kind == "placeholder":
        assert cam_max == cam_min == round(num(x["Camera Temperature Min Clip"]) + ZERO_C)
        assert abs(hi - span[1]) <= 1.0
        if name == "FLIR":
            assert abs(lo - span[0]) <= 1.0
        else:                                              # the B60: sky below its range
            assert lo < img.params.camera_range_C[0] + ZERO_C < span[0]


# ------------------------------------------------------------------ flyr, pixel by pixel

#: Largest |ours − flyr| (K) per sample: flyr (Thermimage's two-pass model) takes τ(d/2)²
#: for τ(d): 0.99146 against 0.99394 at 1 m, 0.98966 against 0.99267 at 2 m (E40). The
#: difference grows with how far the object is from the air's temperature: 0.013 K for the
#: AX8 (25 °C objects, 20 °C air), 0.09/0.15 K for FLIR.jpg/T640 (up to 62/98 °C), 0.49 K
#: for the B60's sky at −67.6 °C.
FLYR_MAX_DIFF = {"FLIR": 0.09, "FLIR_AX8": 0.014, "FLIR_B60": 0.50, "FLIR_E40": 0.033,
                 "FLIR_T640": 0.155}


@pytest.mark.parametrize("name", sorted(FLYR_MAX_DIFF))
def test_flyr_per_pixel(name):
    path = sample(name)
    img = rjpeg.read_flir(path)
    th = _flyr().unpack(path)
    # the raw counts: decoded independently (flyr: PIL and its own FFF reader), bit for bit
    np.testing.assert_array_equal(np.asarray(th._FlyrThermogram__thermal), img.raw)
    theirs = np.asarray(th.celsius, np.float64)
    # flyr is the two-pass model on the same counts and constants (flyr rounds the
    # temperatures to 0.01 K and has 273.17 for 273.15 in one term of its H2O: < 0.001 K)
    np.testing.assert_allclose(theirs, two_pass_celsius(img.raw, img.params), atol=1e-3)
    ours = img.celsius()
    p = img.params
    tau_d2 = float(rjpeg.transmission(p, p.object_distance_m / 2)) ** 2
    diff = ours - theirs
    # the whole difference is the window model's: with its τ(d/2)² on our single path...
    same_tau = rjpeg.raw_to_celsius(img.raw, p, tau=tau_d2)
    if p.window_transmission == 1.0:
        np.testing.assert_allclose(same_tau, theirs, atol=0.01)
    else:   # E40, window 0.98 at 19 °C: also where the window sits in the air, < 0.002 K
        np.testing.assert_allclose(same_tau, theirs, atol=0.002)
    assert np.nanmax(np.abs(diff)) <= FLYR_MAX_DIFF[name]
    assert np.nanmax(np.abs(diff)) >= FLYR_MAX_DIFF[name] * 0.8   # (the bound is tight)


def test_flyr_xt2_with_exiftool_parameters():
    """flyr cannot read the XT2: it reads FFF headers big-endian only, and the XT2's is
    little-endian (its directory count 2 reads as 33554432 entries; flyr.unpack fails with a
    KeyError after ~12 s of reading them). So flyr's conversion is run on our raw counts with
    ExifTool's parameters (the dump, an independent parse) and equals our two-pass values;
    ours differ from it by the τ model only (20 m of 40 °C air at 50 %: τ 0.95338 against
    τ(10 m)² = 0.93666)."""
    path = sample("DJI_XT2")
    img = rjpeg.read_flir(path)
    x = dump("DJI_XT2")
    md = {"emissivity": float(x["Emissivity"]), "object_distance": num(x["Object Distance"]),
          "atmospheric_temperature": num(x["Atmospheric Temperature"]) + ZERO_C,
          "ir_window_temperature": num(x["IR Window Temperature"]) + ZERO_C,
          "ir_window_transmission": float(x["IR Window Transmission"]),
          "reflected_apparent_temperature": num(x["Reflected Apparent Temperature"]) + ZERO_C,
          "relative_humidity": num(x["Relative Humidity"]) / 100,
          "planck_r1": float(x["Planck R1"]), "planck_r2": float(x["Planck R2"]),
          "planck_b": float(x["Planck B"]), "planck_f": float(x["Planck F"]),
          "planck_o": int(x["Planck O"]),
          "atmospheric_trans_alpha1": float(x["Atmospheric Trans Alpha 1"]),
          "atmospheric_trans_alpha2": float(x["Atmospheric Trans Alpha 2"]),
          "atmospheric_trans_beta1": float(x["Atmospheric Trans Beta 1"]),
          "atmospheric_trans_beta2": float(x["Atmospheric Trans Beta 2"]),
          "atmospheric_trans_x": float(x["Atmospheric Trans X"])}
    _flyr()
    from flyr.thermogram import FlyrThermogram
    raw = img.raw[::4, ::4]                     # (flyr takes ~14 s for all 640 x 512)
    theirs = np.asarray(FlyrThermogram(raw.astype(np.int64), md).celsius, np.float64)
    np.testing.assert_allclose(theirs, two_pass_celsius(raw, img.params), atol=2e-3)
    p = img.params
    tau_d2 = float(rjpeg.transmission(p, p.object_distance_m / 2)) ** 2
    np.testing.assert_allclose(rjpeg.raw_to_celsius(raw, p, tau=tau_d2), theirs, atol=0.01)
    diff = np.abs(rjpeg.raw_to_celsius(raw, p) - theirs)
    assert 0.1 < np.nanmax(diff) < 1.0          # 20 m of 40 °C air at 50 %: τ matters


# ------------------------------------------------------------------ synthetic records


def smooth_raw(h=24, w=32, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    return (15000 + 40 * xx + 25 * yy + rng.integers(0, 6, (h, w))).astype(np.uint16)


PARAMS = SC660.with_(emissivity=0.95, object_distance_m=3.0, reflected_C=15.0,
                     atmosphere_C=10.0, humidity_percent=70.0)


@pytest.mark.parametrize("order, rec_order, png, png_swapped, chunk", [
    (">", "<", True, True, 65000),     # the cameras': big-endian FFF, little-endian records
    ("<", "<", False, False, 65000),   # the XT2's: all little-endian, raw samples
    (">", ">", True, False, 700),      # big-endian records, PNG in its own order, 3 pieces
    (">", "<", True, False, 65000),    # little-endian record whose PNG is not swapped
    (">", ">", False, False, 301),     # big-endian raw samples, many pieces
])
def test_synthetic_records(tmp_path, order, rec_order, png, png_swapped, chunk):
    raw = smooth_raw()
    p = tmp_path / "syn.jpg"
    p.write_bytes(build_jpeg(build_fff(raw, PARAMS, order, rec_order, png, png_swapped), chunk))
    img = rjpeg.read_flir(p)
    np.testing.assert_array_equal(img.raw, raw)
    assert img.raw_format == ("PNG" if png else "raw")
    for f in ("planck_r1", "planck_b", "planck_r2", "emissivity", "object_distance_m",
              "humidity_percent", "reflected_C", "atmosphere_C"):
        assert getattr(img.params, f) == pytest.approx(getattr(PARAMS, f), abs=1e-4), f
    assert img.params.camera_model == "Test Cam" and img.camera == "Test Cam (serial 1234)"
    np.testing.assert_allclose(img.celsius(), rjpeg.raw_to_celsius(raw, PARAMS), atol=1e-4)


def test_window_is_modelled_on_the_single_path(tmp_path):
    p = PARAMS.with_(window_transmission=0.7, window_C=40.0)
    t = np.linspace(-10, 120, 24 * 32).reshape(24, 32)
    raw = np.round(rjpeg.celsius_to_raw(t, p)).astype(np.uint16)
    path = tmp_path / "win.jpg"
    path.write_bytes(build_jpeg(build_fff(raw, p)))
    img = rjpeg.read_flir(path)
    np.testing.assert_allclose(img.celsius(), t, atol=0.05)   # one count is ~0.03 K here
    # ignoring the window would be far off
    assert np.abs(rjpeg.raw_to_celsius(raw, p.with_(window_transmission=1.0)) - t).max() > 5


@pytest.mark.parametrize("case, match", [
    ("zero planck", "no usable Planck calibration"),
    ("emissivity 0", "emissivity"),
    ("window 0", "window transmission"),
    ("no camera info", "no CameraInfo"),
    ("short camera info", "too few"),
    ("version", "unknown version"),
    ("not fff", "do not hold an FFF record"),
    ("png size", "PNG is"),
    ("raw size", "should hold"),
])
def test_malformed_records(tmp_path, case, match):
    raw = smooth_raw()
    params = PARAMS
    if case == "zero planck":
        params = PARAMS.with_(planck_r1=0.0, planck_b=0.0, planck_r2=0.0)
    elif case == "emissivity 0":
        params = PARAMS.with_(emissivity=0.0)
    elif case == "window 0":
        params = PARAMS.with_(window_transmission=0.0)
    fff = bytearray(build_fff(raw, params, png=case != "raw size"))
    order, recs = rjpeg._fff_directory(bytes(fff), "x")
    if case == "no camera info":
        struct.pack_into(">H", fff, 64 + 32, 0)
    elif case == "short camera info":
        struct.pack_into(">I", fff, 64 + 32 + 0x10, 100)
    elif case == "version":
        struct.pack_into(">I", fff, 0x14, 7)
    elif case == "not fff":
        fff[:4] = b"XYZ\x00"
    elif case == "png size":
        off = recs[rjpeg.REC_RAW_DATA][0]
        struct.pack_into("<H", fff, off + 2, 33)          # the record says 33 wide
    elif case == "raw size":
        off = recs[rjpeg.REC_RAW_DATA][0]
        struct.pack_into("<H", fff, off + 4, 25)
    path = tmp_path / "bad.jpg"
    path.write_bytes(build_jpeg(bytes(fff)))
    with pytest.raises(SurveyError, match=match) as e:
        rjpeg.read_flir(path)
    assert e.value.path == str(path) and "bad.jpg" in str(e.value)
    with pytest.raises(SurveyError) as e:            # and through read_radiometric
        read_radiometric(path)
    assert e.value.path == str(path)


@pytest.mark.parametrize("case, match", [
    ("missing", "are missing"), ("twice", "twice"), ("counts", "disagree"),
    ("past end", "past the end"), ("index", "number 7 of"),
])
def test_broken_segments(tmp_path, case, match):
    fff = build_fff(smooth_raw(48, 64), PARAMS)
    data = bytearray(build_jpeg(fff, chunk=1000))
    segs = [m.start() for m in re.finditer(rb"\xff\xe1..FLIR\x00", bytes(data), re.S)]
    assert len(segs) > 3
    s1 = segs[1]
    n1 = struct.unpack_from(">H", data, s1 + 2)[0] + 2
    if case == "missing":
        del data[s1:s1 + n1]
    elif case == "twice":
        data[s1:s1] = data[segs[2]:segs[2] + n1]
    elif case == "counts":
        data[s1 + 4 + 7] += 1
    elif case == "index":
        data[s1 + 4 + 6] = 7
        data[s1 + 4 + 7] = 5
        for s in segs:
            data[s + 4 + 7] = 5
    elif case == "past end":
        data = data[:segs[-1] + 100]
    path = tmp_path / "seg.jpg"
    path.write_bytes(bytes(data))
    with pytest.raises(SurveyError, match=match) as e:
        read_radiometric(path)
    assert e.value.path == str(path)


# ------------------------------------------------------------------ read_radiometric


def test_read_radiometric_flir(tmp_path):
    path = sample("FLIR_E40")
    img = read_radiometric(path)
    it = img.interpretation
    assert (it.units, it.source) == ("flir-rjpeg", "metadata")
    for word in ("FLIR E40", "49033333", "R1 14866.5", "emissivity 0.95", "distance 2 m",
                 "49 % RH", "IR window", "single path"):
        assert word in it.detail, word
    assert it.describe().startswith("flir-rjpeg (FLIR Planck conversion")
    assert it.parameters["planck_O"] == -5859.0 and it.parameters["distance_m"] == 2.0
    ref = rjpeg.read_flir(path).celsius().astype(np.float32)
    np.testing.assert_array_equal(img.celsius, ref)
    assert img.size == (160, 120)
    np.testing.assert_allclose(it.to_celsius(rjpeg.read_flir(path).raw), ref, atol=1e-5)
    # the valid range masks as for TIFFs
    cut = read_radiometric(path, valid_range=(None, 22.0))
    assert cut.n_masked["above range"] == int((ref > 22.0).sum()) > 0
    # the camera's size is the raw image's: a survey made of the upscaled JPEGs is told
    with pytest.raises(SurveyError, match=r"160 x 120 pixels \(its JPEG picture is 320 x "
                                          r"240\) but its camera is 320 x 240"):
        read_radiometric(path, expected_size=(320, 240))
    assert read_radiometric(path, expected_size=(160, 120)).size == (160, 120)


def test_read_radiometric_user_units_apply_to_raw_counts():
    path = sample("FLIR_E40")
    raw = rjpeg.read_flir(path).raw
    img = read_radiometric(path, scale=0.04, offset=-273.15)
    assert (img.interpretation.units, img.interpretation.source) == ("linear", "user")
    assert "raw counts" in img.interpretation.detail
    np.testing.assert_allclose(img.celsius, raw * 0.04 - 273.15, atol=1e-3)
    assert read_radiometric(path, units="centikelvin").interpretation.units == "centikelvin"


def test_colour_jpegs_still_refused(tmp_path):
    p = tmp_path / "DJI_0001_T.jpg"
    p.write_bytes(build_jpeg(None, make="DJI"))           # DJI's Make, but no thermal data
    with pytest.raises(SurveyError, match="colour pictures") as e:
        read_radiometric(p)
    assert "no FLIR radiometric record" in str(e.value) and "dji_irp" in str(e.value)


# ------------------------------------------------------------------ DJI


def test_dji_h20t_refused():
    path = sample("DJI_H20T")
    assert rjpeg.probe(path).kind == "dji"
    with pytest.raises(SurveyError) as e:
        read_radiometric(path)
    msg = str(e.value)
    assert e.value.path == path
    for word in ("DJI ZH20T", "dji_irp", "dji_thermal_sdk", "Thermal SDK", "--dji-sdk",
                 "preferences", "APP3"):
        assert word in msg, word


FAKE_IRP = r'''#!{python}
import json, os, sys, time
import numpy as np
args = sys.argv[1:]
mode = {mode!r}
with open({log!r}, "w") as fh:
    json.dump({{"args": args, "cwd": os.getcwd(),
               "ld": os.environ.get("LD_LIBRARY_PATH", "")}}, fh)
if mode == "fail":
    print("ERROR: call dirp_create_from_rjpeg failed"); sys.exit(3)
if mode == "sleep":
    time.sleep(30)
out = args[args.index("-o") + 1]
assert args[args.index("-a") + 1] == "measure"
assert args[args.index("--measurefmt") + 1] == "float32"
w, h = (640, 512) if mode != "small" else (10, 10)
t = (20 + np.arange(w * h, dtype=np.float32).reshape(h, w) / 1000).astype("<f4")
t.tofile(out)
'''


def fake_sdk(tmp_path, mode="ok"):
    if not sys.platform.startswith("linux"):
        pytest.skip("the fake dji_irp is a Linux script")
    root = tmp_path / "dji_thermal_sdk_v1.7_20241205"
    bin_dir = root / "utility" / "bin" / "linux" / "release_x64"
    bin_dir.mkdir(parents=True)
    (root / "tsdk-core" / "lib" / "linux" / "release_x64").mkdir(parents=True)
    log = tmp_path / f"irp-{mode}.json"
    exe = bin_dir / "dji_irp"
    exe.write_text(FAKE_IRP.format(python=sys.executable, mode=mode, log=str(log)))
    exe.chmod(0o755)
    return tmp_path, exe, log


def test_dji_with_sdk(tmp_path):
    sdk, exe, log = fake_sdk(tmp_path)
    path = sample("DJI_H20T")
    img = read_radiometric(path, dji_sdk=str(sdk), expected_size=(640, 512))
    want = (20 + np.arange(640 * 512, dtype=np.float32).reshape(512, 640) / 1000)
    np.testing.assert_array_equal(img.celsius, want)
    it = img.interpretation
    assert (it.units, it.source) == ("dji-sdk", "metadata")
    assert "DJI ZH20T" in it.detail and "dji_irp" in it.detail
    ran = json.loads(log.read_text())
    a = ran["args"]
    assert a[:4] == ["-s", os.path.abspath(path), "-a", "measure"]
    assert a[4] == "-o" and a[5].endswith(".raw") and a[6:] == ["--measurefmt", "float32"]
    assert not os.path.exists(os.path.dirname(a[5]))           # its temporary folder is gone
    assert ran["cwd"] == str(exe.parent)
    assert str(exe.parent) in ran["ld"] and "tsdk-core" in ran["ld"]
    # the folder itself, the archive's folder, the bin folder and the executable all work
    assert rjpeg.find_dji_irp(sdk) == rjpeg.find_dji_irp(exe.parent.parent.parent.parent.parent)
    assert rjpeg.find_dji_irp(exe.parent) == rjpeg.find_dji_irp(exe) == str(exe)
    # the user's scale applies to the SDK's °C
    img = read_radiometric(path, dji_sdk=str(sdk), scale=1.0, offset=-1.0)
    np.testing.assert_allclose(img.celsius, want - 1.0, atol=1e-5)
    assert "DJI" in img.interpretation.detail


@pytest.mark.parametrize("mode, match", [("fail", "exit status 3.*dirp_create_from_rjpeg"),
                                         ("small", "not the 640 x 512 float32 raster"),
                                         ("sleep", "did not finish")])
def test_dji_sdk_failures(tmp_path, mode, match):
    sdk, exe, log = fake_sdk(tmp_path, mode)
    path = sample("DJI_H20T")
    with pytest.raises(SurveyError, match=match) as e:
        rjpeg.read_dji_with_sdk(path, sdk, timeout_s=1.0 if mode == "sleep" else 60)
    assert e.value.path == os.path.abspath(path)


def test_dji_sdk_folder_errors(tmp_path):
    with pytest.raises(SurveyError, match="does not exist") as e:
        read_radiometric(sample("DJI_H20T"), dji_sdk=str(tmp_path / "nope"))
    assert e.value.path == str(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    if rjpeg._platform_dirs():
        with pytest.raises(SurveyError, match="utility/bin/") as e:
            rjpeg.find_dji_irp(tmp_path / "empty")
        assert e.value.path == str(tmp_path / "empty")


def test_synthetic_dji_probe(tmp_path):
    p = tmp_path / "m3t.jpg"
    p.write_bytes(build_jpeg(None, app3=bytes(2 * 16 * 8), make="DJI"))
    k = rjpeg.probe(p)
    assert (k.kind, k.make, k.model, k.frame) == ("dji", "DJI", "ZH20T", (16, 8))
    with pytest.raises(SurveyError, match="DJI ZH20T"):
        read_radiometric(p)
    p.write_bytes(build_jpeg(None, app3=bytes(100), make="Canon"))
    assert rjpeg.probe(p).kind is None


# ------------------------------------------------------------------ fuzz

CASES = 300                     # per file, seeded
#: Peak allocation (tracemalloc: Python objects and numpy arrays; what OpenCV's PNG decoder
#: allocates internally is not seen, the checks before it bound it) of one read_radiometric
#: of a mutated file: MEMORY_BASE + MEMORY_PER_BYTE x its size. Measured on the unmutated
#: samples: 2.5 x the file size (AX8, PNG, 80 x 60 raw in 138 kB) to 21 x (XT2, raw samples);
#: the conversion takes ~50 bytes per raw pixel and a file holds a raw pixel in 2 bytes (raw)
#: or less (PNG, ~2:1). A header claiming 65535 x 65535 pixels that was believed would be
#: 8 GiB for the counts alone.
MEMORY_BASE = 4 << 20
MEMORY_PER_BYTE = 64


def _segments(data: bytes) -> list[tuple[int, int, int]]:
    """(marker, position, total length) of the segments before the scan."""
    out, pos = [], 2
    while pos + 4 <= len(data) and data[pos] == 0xFF and data[pos + 1] not in (0xDA, 0xD9):
        n = struct.unpack_from(">H", data, pos + 2)[0]
        out.append((data[pos + 1], pos, n + 2))
        pos += n + 2
    return out


def _replace_fff(data: bytes, fff: bytes) -> bytes:
    segs = [s for s in _segments(data) if s[0] == 0xE1 and data[s[1] + 4:s[1] + 9] == b"FLIR\x00"]
    first, last = segs[0][1], segs[-1][1] + segs[-1][2]
    return data[:first] + flir_segments(fff, 65000) + data[last:]


def _mutate(data: bytes, fff: bytes, rng: random.Random) -> bytes:
    flir = [s for s in _segments(data) if s[0] == 0xE1 and data[s[1] + 4:s[1] + 9] == b"FLIR\x00"]
    b = bytearray(data)
    kind = rng.randrange(11)
    _, pos, n = rng.choice(flir)
    if kind == 0:                                       # truncated
        return bytes(b[:rng.randrange(0, flir[-1][1] + flir[-1][2] + 200)])
    if kind == 1:                                       # wrong index / count bytes
        b[pos + 4 + rng.choice((6, 7))] = rng.randrange(256)
        return bytes(b)
    if kind == 2:                                       # a length past the end
        struct.pack_into(">H", b, pos + 2, rng.randrange(n - 2, 65536))
        return bytes(b[:pos + rng.randrange(4, n)])
    if kind == 3:                                       # a segment dropped or repeated
        return bytes(b[:pos] + b[pos + n:]) if rng.random() < 0.5 else \
            bytes(b[:pos] + b[pos:pos + n] + b[pos:])
    f = bytearray(fff)
    order, recs = rjpeg._fff_directory(fff, "x")
    raw_off = recs[rjpeg.REC_RAW_DATA][0]
    ci_off = recs[rjpeg.REC_CAMERA_INFO][0]
    if kind == 4:                                       # huge width/height (PNG's too)
        w, h = rng.choice([(65535, 65535), (65535, 1), (1, 65535), (0, 7), (4096, 4096)])
        ro = "<" if struct.unpack_from("<H", f, raw_off)[0] == 2 else ">"
        struct.pack_into(ro + "HH", f, raw_off + 2, w, h)
        if f[raw_off + 32:raw_off + 36] == b"\x89PNG" and rng.random() < 0.7:
            struct.pack_into(">II", f, raw_off + 32 + 16, w, h)
    elif kind == 5:                                     # directory count / offset
        struct.pack_into(order + "I", f, rng.choice((0x18, 0x1C)), rng.randrange(2 ** 32))
    elif kind == 6:                                     # a record's offset / length
        e = 64 + 32 * rng.randrange(struct.unpack_from(order + "I", f, 0x1C)[0])
        struct.pack_into(order + "I", f, e + rng.choice((0x0C, 0x10)), rng.randrange(2 ** 32))
    elif kind == 7:                                     # a parameter: nan, inf, 0, -1, huge
        off = ci_off + rng.choice((0x20, 0x24, 0x28, 0x2C, 0x30, 0x34, 0x3C, 0x58, 0x5C,
                                   0x60, 0x70, 0x80, 0x30C))
        struct.pack_into("<f", f, off, rng.choice((float("nan"), float("inf"), 0.0, -1.0,
                                                   1e30, 1e-30)))
    elif kind == 8:                                     # the version / magic
        f[rng.choice((0, 0x14, 0x17))] ^= 0xFF
    elif kind == 9:                                     # flips in the raw image
        for _ in range(rng.randrange(1, 9)):
            f[rng.randrange(raw_off, len(f))] ^= 1 << rng.randrange(8)
    else:                                               # flips anywhere in the record
        for _ in range(rng.randrange(1, 9)):
            f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
    return _replace_fff(data, bytes(f))


@pytest.mark.parametrize("name, seed", [("FLIR_E40", 1), ("FLIR_AX8", 2), ("DJI_XT2", 3)])
def test_fuzz_rjpeg(tmp_path, name, seed):
    src = sample(name)
    data = open(src, "rb").read()
    fff = rjpeg._assemble(rjpeg.probe(src).scan, src)
    read_radiometric(src)                               # imports and compiles, unwatched
    rng = random.Random(seed)
    read = refused = 0
    worst = 0.0
    for i in range(CASES):
        path = tmp_path / f"case{i:03d}.jpg"
        path.write_bytes(_mutate(data, fff, rng))
        size = path.stat().st_size
        tracemalloc.start()
        try:
            read_radiometric(path)
            read += 1
        except SurveyError as e:
            assert e.path == str(path), (i, str(e))
            refused += 1
        except Exception as e:                          # noqa: BLE001
            pytest.fail(f"case {i}: {type(e).__name__}: {e}")
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak <= MEMORY_BASE + MEMORY_PER_BYTE * size, (i, peak, size)
        worst = max(worst, peak / size)
        path.unlink()
    print(f"{name}: {read} read, {refused} refused, peak at most {worst:.1f} x the size")
    assert read > 5 and refused > CASES // 3, (read, refused)
