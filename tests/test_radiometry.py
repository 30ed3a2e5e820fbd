"""Radiometric TIFFs: units detection, overrides, refusals, size check and masks."""

from __future__ import annotations

import glob
import os
import re

import cv2
import numpy as np
import pytest
import tifffile

from addon.errors import SurveyError
from addon.radiometry.rasters import (
    MASK_REASONS,
    UNITS,
    Interpretation,
    RadiometricImage,
    detect_units,
    read_radiometric,
)
from helpers.env import dunr


def gdal_xml(scale=None, offset=None, unit=None, unit_item="UNITTYPE") -> str:
    items = []
    if offset is not None:
        items.append(f'<Item name="OFFSET" sample="0" role="offset">{offset}</Item>')
    if scale is not None:
        items.append(f'<Item name="SCALE" sample="0" role="scale">{scale}</Item>')
    if unit is not None:
        items.append(f'<Item name="{unit_item}" sample="0" role="unittype">{unit}</Item>')
    return "<GDALMetadata>\n  " + "\n  ".join(items) + "\n</GDALMetadata>\n"


def write(path, data, gdal=None, nodata=None, xmp=None, description=None, **kw) -> str:
    extratags = []
    if gdal is not None:
        extratags.append((42112, "s", 0, gdal, True))
    if nodata is not None:
        extratags.append((42113, "s", 0, str(nodata), True))
    if xmp is not None:
        b = xmp.encode()
        extratags.append((700, "B", len(b), b, True))
    tifffile.imwrite(str(path), data, extratags=extratags, description=description,
                     metadata=None, **kw)
    return str(path)


def ramp(lo, hi, shape=(48, 64), dtype=np.float32):
    return np.linspace(lo, hi, shape[0] * shape[1]).reshape(shape).astype(dtype)


# ------------------------------------------------------------------ units by value range


def test_unit_table():
    assert UNITS["celsius"] == (1, 0) and UNITS["kelvin"] == (1, -273.15)
    assert UNITS["decikelvin"] == (0.1, -273.15) and UNITS["centikelvin"] == (0.01, -273.15)
    assert UNITS["decicelsius"] == (0.1, 0) and UNITS["tlinear"] == (0.04, -273.15)
    assert UNITS["tlinear-0.4"] == (0.4, -273.15)


def test_float32_celsius(tmp_path):
    raw = ramp(-5.0, 35.0)
    img = read_radiometric(write(tmp_path / "c.tif", raw))
    assert isinstance(img, RadiometricImage)
    assert img.celsius.dtype == np.float32 and img.celsius.shape == (48, 64)
    np.testing.assert_array_equal(img.celsius, raw)
    it = img.interpretation
    assert (it.units, it.scale, it.offset, it.source) == ("celsius", 1.0, 0.0, "value range")
    assert "float32" in it.detail and "°C" in it.detail
    assert img.n_masked == {r: 0 for r in MASK_REASONS}
    assert "c.tif" in img.summary() and "celsius" in img.summary()


def test_float64_kelvin(tmp_path):
    raw = ramp(263.15, 313.15, dtype=np.float64)
    img = read_radiometric(write(tmp_path / "k.tif", raw))
    assert img.interpretation.units == "kelvin" and img.interpretation.source == "value range"
    np.testing.assert_allclose(img.celsius, raw - 273.15, atol=1e-4)
    assert img.celsius[0, 0] == pytest.approx(-10.0, abs=1e-4)
    assert "fit kelvin" in img.interpretation.detail


def test_uint16_centikelvin(tmp_path):
    raw = (29315 + np.arange(48 * 64).reshape(48, 64) % 1500).astype(np.uint16)
    img = read_radiometric(write(tmp_path / "ck.tif", raw))
    it = img.interpretation
    assert (it.units, it.source) == ("centikelvin", "value range")
    assert it.detail.startswith("uint16 values ") and "fit centikelvin (0.01 K)" in it.detail
    assert img.celsius[0, 0] == pytest.approx(20.0, abs=1e-4)
    np.testing.assert_allclose(img.celsius, raw * 0.01 - 273.15, atol=1e-4)


def test_uint16_tlinear(tmp_path):
    raw = ramp(7000, 7600, dtype=np.uint16)
    raw[0, 0] = 7325  # 293.0 K
    img = read_radiometric(write(tmp_path / "tl.tif", raw))
    assert img.interpretation.units == "tlinear"
    assert img.interpretation.source == "value range"
    assert img.celsius[0, 0] == pytest.approx(7325 * 0.04 - 273.15, abs=1e-4)
    np.testing.assert_allclose(img.celsius, raw * 0.04 - 273.15, atol=1e-4)


def test_float_outside_both_ranges_asks(tmp_path):
    p = write(tmp_path / "odd.tif", ramp(-100.0, 1500.0))
    with pytest.raises(SurveyError) as e:
        read_radiometric(p)
    assert e.value.path == p and "--units" in str(e.value) and "--scale" in str(e.value)


def test_uint16_outside_ranges_asks(tmp_path):
    p = write(tmp_path / "counts.tif", ramp(700, 760, dtype=np.uint16))
    with pytest.raises(SurveyError, match="cannot tell the temperature units") as e:
        read_radiometric(p)
    assert e.value.path == p and "--units" in str(e.value)


def test_int16_asks_and_mentions_dji(tmp_path):
    p = write(tmp_path / "dji.tif", ramp(150, 350, dtype=np.int16))
    with pytest.raises(SurveyError) as e:
        read_radiometric(p)
    msg = str(e.value)
    assert e.value.path == p and "dji.tif" in msg
    assert "int16" in msg and "0.1 °C" in msg and "decicelsius" in msg
    assert "--units" in msg and "--scale" in msg and "--offset" in msg
    # what the message suggests works
    img = read_radiometric(p, units="decicelsius")
    assert img.interpretation.units == "decicelsius" and img.interpretation.source == "user"
    np.testing.assert_allclose(img.celsius, ramp(150, 350, dtype=np.int16) / 10.0, atol=1e-5)


# ------------------------------------------------------------------ metadata


def test_gdal_scale_offset_unit_and_nodata(tmp_path):
    raw = ramp(26000, 31000, dtype=np.uint16)
    raw[:2, :3] = 0  # 6 nodata pixels
    p = write(tmp_path / "g.tif", raw, gdal=gdal_xml(0.01, 0, "K"), nodata=0)
    img = read_radiometric(p)
    it = img.interpretation
    assert (it.units, it.source) == ("linear", "metadata")
    assert it.scale == 0.01 and it.offset == pytest.approx(-273.15)
    assert it.detail.startswith("GDAL metadata: scale 0.01, offset 0, unit 'K'")
    assert img.n_masked["nodata"] == 6 and sum(img.n_masked.values()) == 6
    assert np.isnan(img.celsius[:2, :3]).all()
    good = raw != 0
    np.testing.assert_allclose(img.celsius[good], raw[good] * 0.01 - 273.15, atol=1e-4)


def test_gdal_scale_offset_without_unit(tmp_path):
    raw = ramp(26000, 31000, dtype=np.uint16)
    p = write(tmp_path / "g2.tif", raw, gdal=gdal_xml(0.01, -273.15))
    it = read_radiometric(p).interpretation
    assert (it.units, it.source, it.scale) == ("linear", "metadata", 0.01)
    assert it.offset == pytest.approx(-273.15)
    assert it.detail.startswith("GDAL metadata: scale 0.01, offset -273.15")
    # scaled to kelvin without a unit: the scaled values say kelvin
    p = write(tmp_path / "g3.tif", raw, gdal=gdal_xml(0.01, 0))
    it = read_radiometric(p).interpretation
    assert it.offset == pytest.approx(-273.15) and "kelvin" in it.detail


def test_gdal_metadata_beats_value_range(tmp_path):
    # values that look like centikelvin, declared decicelsius-like by GDAL in °C
    raw = ramp(26000, 31000, dtype=np.uint16)
    p = write(tmp_path / "g4.tif", raw, gdal=gdal_xml(0.001, -10, "Celsius"))
    img = read_radiometric(p)
    assert img.interpretation.source == "metadata" and img.interpretation.offset == -10
    np.testing.assert_allclose(img.celsius, raw * 0.001 - 10, atol=1e-4)


def test_gdal_unit_only(tmp_path):
    raw = ramp(250.0, 320.0)  # would be kelvin by range too; here metadata says °C
    p = write(tmp_path / "u.tif", raw, gdal=gdal_xml(unit="degC", unit_item="units"))
    it = read_radiometric(p).interpretation
    assert (it.units, it.source, it.scale, it.offset) == ("celsius", "metadata", 1.0, 0.0)
    p = write(tmp_path / "uk.tif", raw, gdal=gdal_xml(unit="kelvin", unit_item="unit"))
    it = read_radiometric(p).interpretation
    assert (it.units, it.offset) == ("kelvin", -273.15)


def test_gdal_non_temperature_unit_asks(tmp_path):
    p = write(tmp_path / "rad.tif", ramp(1.0, 9.0), gdal=gdal_xml(1, 0, "W m-2 sr-1 um-1"))
    with pytest.raises(SurveyError, match="not a temperature unit") as e:
        read_radiometric(p)
    assert e.value.path == p and "--units" in str(e.value)


def test_gdal_nodata_nan_counts_as_nodata(tmp_path):
    raw = ramp(5.0, 25.0)
    raw[0, :4] = np.nan
    raw[1, 0] = np.inf
    img = read_radiometric(write(tmp_path / "nn.tif", raw, nodata="nan"))
    assert img.n_masked["nodata"] == 4 and img.n_masked["not finite"] == 1


def test_flir_tlinear_gain_xmp(tmp_path):
    # 700-760 counts would ask without metadata (see test_uint16_outside_ranges_asks)
    raw = ramp(700, 760, dtype=np.uint16)
    xmp = ('<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/'
           '22-rdf-syntax-ns#"><rdf:Description xmlns:FLIR="http://ns.flir.com/xmp/1.0/">'
           '<FLIR:TlinearGain>0.4</FLIR:TlinearGain></rdf:Description></rdf:RDF></x:xmpmeta>')
    img = read_radiometric(write(tmp_path / "flir.tif", raw, xmp=xmp))
    it = img.interpretation
    assert (it.units, it.source, it.scale, it.offset) == ("tlinear-0.4", "metadata", 0.4,
                                                          -273.15)
    assert "TlinearGain 0.4" in it.detail and "XMP" in it.detail
    np.testing.assert_allclose(img.celsius, raw * 0.4 - 273.15, atol=1e-4)
    # attribute form, and in the ImageDescription
    raw2 = ramp(28000, 30000, dtype=np.uint16)  # centikelvin by range; metadata wins
    xmp2 = '<rdf:Description FLIR:TlinearGain="0.04"/>'
    it = read_radiometric(write(tmp_path / "flir2.tif", raw2, xmp=xmp2)).interpretation
    assert (it.units, it.scale, it.source) == ("tlinear", 0.04, "metadata")
    p3 = write(tmp_path / "flir3.tif", ramp(7000, 7500, dtype=np.uint16),
               description="TlinearGain=0.04")
    it = read_radiometric(p3).interpretation
    assert (it.units, it.source) == ("tlinear", "metadata") and "ImageDescription" in it.detail


def test_detect_units_direct():
    raw = ramp(29000, 30000, dtype=np.uint16)
    it = detect_units(raw, {}, "x.tif")
    assert isinstance(it, Interpretation) and it.units == "centikelvin"
    it = detect_units(raw, {"GDAL_METADATA": gdal_xml(0.01, -273.15, "C")}, "x.tif")
    assert (it.units, it.source, it.offset) == ("linear", "metadata", -273.15)
    it = detect_units(raw, {42112: gdal_xml(0.01, -273.15, "C")}, "x.tif")
    assert it.source == "metadata"
    with pytest.raises(SurveyError) as e:
        detect_units(ramp(100, 200, dtype=np.int16), {}, "y.tif")
    assert e.value.path == "y.tif"
    with pytest.raises(SurveyError, match="colour picture"):
        detect_units(np.zeros((4, 4), np.uint8), {}, "z.tif")
    with pytest.raises(SurveyError, match="no usable pixels"):
        detect_units(np.full((4, 4), np.nan, np.float32), {}, "n.tif")


# ------------------------------------------------------------------ user overrides


def test_user_units_override_detection(tmp_path):
    raw = ramp(29000, 30000, dtype=np.uint16)  # centikelvin by range
    p = write(tmp_path / "o.tif", raw, gdal=gdal_xml(1, 0, "K"))
    img = read_radiometric(p, units="tlinear")
    it = img.interpretation
    assert (it.units, it.scale, it.offset, it.source) == ("tlinear", 0.04, -273.15, "user")
    np.testing.assert_allclose(img.celsius, raw * 0.04 - 273.15, atol=1e-3)
    it = read_radiometric(p, units="Decikelvin").interpretation
    assert it.units == "decikelvin"


def test_user_scale_offset(tmp_path):
    raw = ramp(29000, 30000, dtype=np.uint16)
    img = read_radiometric(write(tmp_path / "s.tif", raw), scale=0.02, offset=-500)
    it = img.interpretation
    assert (it.units, it.scale, it.offset, it.source) == ("linear", 0.02, -500.0, "user")
    np.testing.assert_allclose(img.celsius, raw * 0.02 - 500, atol=1e-3)


def test_user_argument_errors(tmp_path):
    p = write(tmp_path / "e.tif", ramp(5.0, 25.0))
    with pytest.raises(SurveyError, match="--scale was given without --offset") as e:
        read_radiometric(p, scale=0.01)
    assert e.value.path == p
    with pytest.raises(SurveyError, match="--offset was given without --scale"):
        read_radiometric(p, offset=-273.15)
    with pytest.raises(SurveyError, match="not both"):
        read_radiometric(p, units="celsius", scale=1, offset=0)
    with pytest.raises(SurveyError, match="unknown temperature units") as e:
        read_radiometric(p, units="fahrenheit")
    assert "centikelvin" in str(e.value)
    with pytest.raises(SurveyError, match="scale not zero"):
        read_radiometric(p, scale=0, offset=1)


# ------------------------------------------------------------------ refusals


def _assert_colour_refusal(err, path):
    msg = str(err)
    assert err.path == str(path) and os.path.basename(str(path)) in msg
    assert re.search(r"colour pictures?( of a thermogram)?, not (a )?measurements?", msg)
    assert "dji_irp -a measure --measurefmt float32" in msg
    assert "FLIR" in msg and "radiometric TIFF" in msg and "Workswell CorePlayer" in msg


@pytest.mark.parametrize("kind", ["gray8", "rgb", "rgba", "palette", "rgb16"])
def test_colour_tiffs_refused(tmp_path, kind):
    p = tmp_path / f"{kind}.tif"
    if kind == "gray8":
        tifffile.imwrite(p, np.zeros((8, 8), np.uint8))
    elif kind == "rgb":
        tifffile.imwrite(p, np.zeros((8, 8, 3), np.uint8), photometric="rgb")
    elif kind == "rgba":
        tifffile.imwrite(p, np.zeros((8, 8, 4), np.uint8), photometric="rgb",
                         extrasamples=["unassalpha"])
    elif kind == "palette":
        cmap = np.zeros((3, 256), np.uint16)
        cmap[0] = np.arange(256) * 256
        tifffile.imwrite(p, np.zeros((8, 8), np.uint8), photometric="palette", colormap=cmap)
    else:
        tifffile.imwrite(p, np.zeros((8, 8, 3), np.uint16), photometric="rgb")
    with pytest.raises(SurveyError) as e:
        read_radiometric(p)
    _assert_colour_refusal(e.value, p)
    with pytest.raises(SurveyError):  # user units do not make a colour picture a measurement
        read_radiometric(p, units="celsius")


@pytest.mark.parametrize("ext", [".jpg", ".png"])
def test_jpeg_png_refused(tmp_path, ext):
    p = tmp_path / f"DJI_0001_T{ext}"
    cv2.imwrite(str(p), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(SurveyError) as e:
        read_radiometric(p)
    _assert_colour_refusal(e.value, p)


def test_jpeg_content_named_tif_refused(tmp_path):
    p = tmp_path / "DJI_0001_T.tif"
    ok, buf = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
    p.write_bytes(buf.tobytes())
    with pytest.raises(SurveyError, match="JPEG") as e:
        read_radiometric(p)
    _assert_colour_refusal(e.value, p)


def test_not_a_tiff(tmp_path):
    p = tmp_path / "broken.tif"
    p.write_bytes(b"this is not a tiff at all")
    with pytest.raises(SurveyError, match="not a readable TIFF") as e:
        read_radiometric(p)
    assert e.value.path == str(p)
    with pytest.raises(SurveyError, match="does not exist"):
        read_radiometric(tmp_path / "nothere.tif")


# ------------------------------------------------------------------ sizes, pages, codecs


def test_size_mismatch_is_an_error(tmp_path):
    p = write(tmp_path / "small.tif", ramp(5.0, 25.0))  # 64 x 48
    with pytest.raises(SurveyError) as e:
        read_radiometric(p, expected_size=(640, 512))
    msg = str(e.value)
    assert e.value.path == p and "64 x 48" in msg and "640 x 512" in msg
    assert "never rescaled" in msg
    assert read_radiometric(p, expected_size=(64, 48)).size == (64, 48)


def test_multipage_uses_first_page(tmp_path):
    p = str(tmp_path / "multi.tif")
    with tifffile.TiffWriter(p) as w:
        w.write(ramp(5.0, 25.0))
        w.write(ramp(100.0, 200.0))
    img = read_radiometric(p)
    assert img.celsius.max() == pytest.approx(25.0)
    assert "first of 2 pages" in img.interpretation.detail


def test_lzw_tiff_decoded_without_imagecodecs(tmp_path):
    raw = ramp(29000, 30000, dtype=np.uint16)
    p = str(tmp_path / "lzw.tif")
    assert cv2.imwrite(p, raw)  # OpenCV writes LZW TIFFs
    img = read_radiometric(p)
    assert img.interpretation.units == "centikelvin"
    np.testing.assert_allclose(img.celsius, raw * 0.01 - 273.15, atol=1e-4)


# ------------------------------------------------------------------ masks


def test_masks_exact_counts(tmp_path):
    raw = np.full((20, 30), 10.0, np.float32)
    raw[0, 0:4] = -9999  # nodata: 4
    raw[1, 0:3] = np.nan  # not finite: 3 + 1 inf
    raw[1, 5] = np.inf
    raw[2, 0:5] = -40.0  # below range (night sky): 5
    raw[3, 0:2] = 80.0  # above range: 2
    raw[4, 0] = -30.0  # on the limit: kept
    raw[4, 1] = 50.0  # on the limit: kept
    p = write(tmp_path / "m.tif", raw, nodata=-9999)
    mask = np.full((20, 30), 255, np.uint8)
    mask[10:12, 10:13] = 0  # 6 pixels masked by file
    mask[0, 0:2] = 0  # already nodata: counted there, not twice
    mask[19, 29] = 127  # below half: masked -> 7
    mask[18, 29] = 128  # half: used
    mpath = str(tmp_path / "m_mask.png")
    cv2.imwrite(mpath, mask)
    img = read_radiometric(p, valid_range=(-30.0, 50.0), mask_path=mpath)
    assert img.interpretation.units == "celsius"
    assert img.n_masked == {"nodata": 4, "not finite": 4, "below range": 5,
                            "above range": 2, "mask file": 7}
    assert int(np.isnan(img.celsius).sum()) == 22 == sum(img.n_masked.values())
    assert img.celsius[4, 0] == -30.0 and img.celsius[4, 1] == 50.0
    assert img.celsius[18, 29] == 10.0 and np.isnan(img.celsius[19, 29])
    assert img.n_valid == 600 - 22
    assert "below range 5" in img.summary()


def test_valid_range_one_side(tmp_path):
    raw = ramp(-50.0, 50.0, shape=(10, 10))
    p = write(tmp_path / "r.tif", raw)
    img = read_radiometric(p, valid_range=(-30.0, None))
    assert img.n_masked["below range"] == int((raw < -30).sum()) > 0
    assert img.n_masked["above range"] == 0
    img = read_radiometric(p, valid_range=(None, 0.0))
    assert img.n_masked["above range"] == int((raw > 0).sum()) and img.n_masked["below range"] == 0
    with pytest.raises(SurveyError, match="empty"):
        read_radiometric(p, valid_range=(10.0, -10.0))


def test_mask_file_variants(tmp_path):
    raw = ramp(5.0, 25.0, shape=(6, 8))
    p = write(tmp_path / "v.tif", raw)
    m16 = np.full((6, 8), 65535, np.uint16)
    m16[0, :3] = 1000
    tifffile.imwrite(tmp_path / "m16.tif", m16)
    assert read_radiometric(p, mask_path=str(tmp_path / "m16.tif")).n_masked["mask file"] == 3
    rgb = np.full((6, 8, 3), 255, np.uint8)
    rgb[5, :2] = 0
    rgb[4, 0] = (255, 0, 0)  # red is not white
    cv2.imwrite(str(tmp_path / "rgb.png"), rgb)
    assert read_radiometric(p, mask_path=str(tmp_path / "rgb.png")).n_masked["mask file"] == 3
    cv2.imwrite(str(tmp_path / "big.png"), np.full((7, 8), 255, np.uint8))
    with pytest.raises(SurveyError, match="never rescaled") as e:
        read_radiometric(p, mask_path=str(tmp_path / "big.png"))
    assert "8 x 7" in str(e.value) and "8 x 6" in str(e.value)
    with pytest.raises(SurveyError, match="does not exist"):
        read_radiometric(p, mask_path=str(tmp_path / "none.png"))


# ------------------------------------------------------------------ the real DUNR survey


def _dunr_files():
    files = sorted(glob.glob(dunr("tir", "*.tiff")))
    assert len(files) == 45, f"expected 45 DUNR TIFFs in {dunr('tir')}, found {len(files)}"
    return files


def test_dunr_workswell_wiris_rule():
    """The WIRIS counts (uint16, ~3000-4400, no scale tag) are read with the WIRIS rule,
    °C = raw * 0.025 - 100, recorded with its evidence and confidence."""
    f = _dunr_files()[0]
    with tifffile.TiffFile(f) as t:
        page = t.pages[0]
        assert page.dtype == np.uint16 and page.shape == (512, 640)
        assert page.tags["Make"].value == "Workswell"
        assert 42112 not in page.tags and 700 not in page.tags
    img = read_radiometric(f, expected_size=(640, 512))
    it = img.interpretation
    assert (it.units, it.source, it.scale, it.offset) == ("workswell-wiris", "camera rule",
                                                          0.025, -100.0)
    np.testing.assert_allclose(img.celsius, tifffile.imread(f) * 0.025 - 100.0, atol=1e-4)
    assert it.rule["uncertainty_K"] == 1.0 and "rms 0.35 K" in it.rule["evidence"]
    assert it.rule["file_firmware"] == "1.6.51"
    assert it.rule["confidence"] == "as fitted for this firmware"
    assert "WIRIS Pro" in it.detail and "±1 K" in it.detail
    # another firmware: still the rule, with a word of caution
    raw = tifffile.imread(f)
    other = detect_units(raw, {271: "Workswell", 272: "WIRIS Pro", 305: "2.0.1"}, f)
    assert other.units == "workswell-wiris" and "another firmware" in other.rule["confidence"]
    # a WIRIS file whose counts the rule makes implausible: the user's scale is asked for
    with pytest.raises(SurveyError) as e:
        detect_units(raw * 0 + 60000, {271: "Workswell", 272: "WIRIS Pro"}, f)
    assert "does not fit the workswell-wiris rule" in str(e.value) and "--scale" in str(e.value)
    # the user's scale still overrides
    assert read_radiometric(f, scale=0.01, offset=-37.0).interpretation.source == "user"
    # other makers' uint16 files are not touched by the rule
    with pytest.raises(SurveyError, match="cannot tell the temperature units"):
        detect_units(raw, {271: "Acme", 272: "IR-1"}, f)


def test_dunr_with_user_scale_reads():
    for f in _dunr_files()[:3]:
        img = read_radiometric(f, scale=0.01, offset=-37.0, expected_size=(640, 512),
                               valid_range=(-30.0, None))
        assert img.interpretation.source == "user" and img.interpretation.units == "linear"
        assert img.celsius.shape == (512, 640) and img.celsius.dtype == np.float32
        assert np.isfinite(img.celsius).all()
        raw = tifffile.imread(f)
        np.testing.assert_allclose(img.celsius, raw * 0.01 - 37.0, atol=1e-4)


def test_dunr_all_files_read_by_the_wiris_rule():
    """Every DUNR image gives night-time facade and sky temperatures with the rule: sky
    -25..-18 °C, facade around 0 °C (docs/radiometry.md#workswell-wiris-tiffs)."""
    for f in _dunr_files():
        raw = tifffile.imread(f)
        assert raw.dtype == np.uint16 and 2900 <= raw.min() and raw.max() <= 4500
        it = detect_units(raw, {271: "Workswell", 272: "WIRIS Pro"}, f)
        T = it.to_celsius(raw)
        assert it.units == "workswell-wiris"
        assert -30 < T.min() and T.max() < 15
        assert -8 < np.median(T) < 5


def _numpy_celsius(raw, scale, offset, nodata, lo, hi, use):
    """The numpy expressions the compiled pass replaced (the reference): °C float32 with
    NaN where masked, and the counts per reason, each pixel under its first reason."""
    counts = {r: 0 for r in MASK_REASONS}
    bad = np.zeros(raw.shape, bool)

    def take(name, m):
        new = m & ~bad
        counts[name] = int(new.sum())
        bad[new] = True

    rawf = raw.astype(np.float64, copy=False)
    if nodata is not None:
        take("nodata", np.isnan(rawf) if np.isnan(nodata) else rawf == nodata)
    with np.errstate(invalid="ignore", over="ignore"):
        c = rawf * scale + offset
    take("not finite", ~np.isfinite(rawf) | ~np.isfinite(c))
    with np.errstate(invalid="ignore"):
        if lo is not None:
            take("below range", c < lo)
        if hi is not None:
            take("above range", c > hi)
    if use is not None:
        take("mask file", ~use)
    with np.errstate(over="ignore"):
        out = c.astype(np.float32)
    out[bad] = np.nan
    return out, counts


@pytest.mark.parametrize("dtype", ["uint16", "int16", ">u2", "float16", "float32", ">f4",
                                   "float64"])
def test_compiled_conversion_is_the_numpy_one_bit_for_bit(dtype):
    from addon.radiometry.rasters import _kernels, _native

    rng = np.random.default_rng(7)
    dt = np.dtype(dtype)
    if dt.kind == "f":
        raw = (rng.normal(20, 30, (37, 53))).astype(dt)
        raw.flat[::11] = np.nan
        raw.flat[5::17] = np.inf
        raw.flat[7::19] = -np.inf
        raw.flat[3::13] = -9999
    else:
        info = np.iinfo(dt)
        raw = rng.integers(info.min, info.max, (37, 53), endpoint=True).astype(dt)
        raw.flat[3::13] = 0
    use = rng.random(raw.shape) > 0.2
    cases = [(0.01, -273.15, None, None, None, None), (1.0, 0.0, -9999.0, -30.0, 60.0, use),
             (0.1, -273.15, 0.0, None, 2000.0, None), (1e300, 1e300, float("nan"), -50.0,
                                                       None, use)]
    for scale, offset, nodata, lo, hi, u in cases:
        want, wcounts = _numpy_celsius(raw, scale, offset, nodata, lo, hi, u)
        out = np.empty(raw.shape, np.float32)
        n = np.zeros(len(MASK_REASONS), np.int64)
        n_ok, t_lo, t_hi = _kernels().to_celsius_masked(
            _native(raw), (scale, offset),
            (nodata is not None, np.nan if nodata is None else nodata, lo is not None,
             lo or 0.0, hi is not None, hi or 0.0, u is not None),
            np.ones((1, 1), bool) if u is None else u, out, n)
        np.testing.assert_array_equal(out.view(np.uint32), want.view(np.uint32))
        assert dict(zip(MASK_REASONS, n.tolist())) == wcounts
        ok = ~np.isnan(want)
        assert n_ok == ok.sum() > 0
        assert (t_lo, t_hi) == (want[ok].min(), want[ok].max())
        assert sum(wcounts.values()) > 0 or (nodata is None and lo is None and dt.kind != "f")
        # the usable values for unit detection: finite, not nodata, in order
        flat = raw.reshape(-1).astype(np.float64)
        keep = np.isfinite(flat)
        if nodata is not None:
            keep &= ~np.isnan(flat) if np.isnan(nodata) else flat != nodata
        buf = np.empty(flat.size)
        m = _kernels().usable(_native(raw.reshape(-1)), nodata is not None,
                              np.nan if nodata is None else nodata, buf)
        np.testing.assert_array_equal(buf[:m], flat[keep])
