"""Images for alignment, and a converter (addon/radiometry/convert.py, addon/images/exif.py,
scripts/thermal_images.py, Convert Thermal Images): every radiometric image the projection
reads becomes a float32 °C TIFF that reads back as °C from its own metadata, with the same
values, and/or an 8-bit CLAHE JPEG whose EXIF COLMAP reads as it reads the source's."""

from __future__ import annotations

import glob
import json
import os
import shutil
import struct
import subprocess

import cv2
import numpy as np
import pytest
import tifffile
from PIL import Image

from addon.cameras.rig import exif_time
from addon.errors import SurveyError
from addon.images import exif as exiflib
from addon.images.files import match_radiometric
from addon.radiometry import convert
from addon.radiometry.rasters import read_radiometric
from helpers.env import ROOT, SHARED, dunr, python_script_cmd
from helpers.tiff import thermal_tiff_with_exif

SCRIPT = os.path.join(ROOT, "scripts", "thermal_images.py")
SAMPLES = os.path.join(SHARED, "data", "rjpeg-samples")
EXIF_IFD, GPS_IFD = 0x8769, 0x8825


def sample(name: str) -> str:
    p = os.path.join(SAMPLES, name + ".jpg")
    assert os.path.isfile(p), (f"the shared R-JPEG sample is missing: {p} (put the shared "
                               "material beside the checkout as ../shared, or point "
                               "THERMAL3D_SHARED at it)")
    return p


def scene(h=96, w=128, seed=0) -> np.ndarray:
    """°C: a smooth field with detail, 5 to 35 °C."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    t = 20 + 10 * np.sin(x / 17.0) * np.cos(y / 11.0) + rng.normal(0, 0.3, (h, w))
    return t.astype(np.float32)


def write_sources(folder) -> dict[str, str]:
    """Float °C (with NaN), centikelvin uint16, a Workswell WIRIS uint16 and a colourised
    8-bit RGB TIFF."""
    os.makedirs(folder, exist_ok=True)
    t = scene()
    t_nan = t.copy()
    t_nan[:5, :7] = np.nan
    paths = {k: os.path.join(folder, f"{k}.tiff") for k in ("float", "centik", "wiris", "rgb")}
    tifffile.imwrite(paths["float"], t_nan, metadata=None)
    tifffile.imwrite(paths["centik"], np.round((t + 273.15) * 100).astype(np.uint16),
                     metadata=None)
    tifffile.imwrite(paths["wiris"], np.round((t + 100) / 0.025).astype(np.uint16),
                     metadata=None, software="1.6.51",
                     extratags=[(271, "s", 0, "Workswell", True),
                                (272, "s", 0, "WIRIS Pro", True),
                                (36867, "s", 0, "2023:10:15 22:18:41", True)])
    rgb = np.dstack([np.clip((t - 5) * 8, 0, 255).astype(np.uint8)] * 3)
    tifffile.imwrite(paths["rgb"], rgb, photometric="rgb", metadata=None)
    return paths


def gdal_items(path) -> dict[str, str]:
    import xml.etree.ElementTree as ET

    with tifffile.TiffFile(path) as tif:
        text = tif.pages[0].tags[42112].value
    return {it.get("name"): it.text for it in ET.fromstring(text).iter("Item")}


def description(path) -> dict:
    with tifffile.TiffFile(path) as tif:
        return json.loads(tif.pages[0].tags[270].value)["thermal3d"]


def same(a, b) -> bool:
    return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


# ------------------------------------------------------------------------ °C TIFFs


def test_tiffs_read_back_as_celsius_with_the_same_values(tmp_path):
    src = write_sources(tmp_path / "in")
    res = convert.convert_many([src["float"], src["centik"], src["wiris"]], tmp_path / "out")
    assert not res.failed and len(res.records) == 3
    expect = {"float": "celsius", "centik": "centikelvin", "wiris": "workswell-wiris"}
    for rec in res.records:
        key = os.path.splitext(rec["source_name"])[0]
        a, b = read_radiometric(rec["source"]), read_radiometric(rec["tiff"])
        assert same(a.celsius, b.celsius), key                    # exactly, NaN where NaN
        assert (b.interpretation.units, b.interpretation.source) == ("celsius", "metadata")
        assert rec["interpretation"]["units"] == expect[key] == a.interpretation.units
        assert rec["sfm"] is None and not os.path.exists(tmp_path / "out" / "sfm")
        items = gdal_items(rec["tiff"])
        assert items["UNITTYPE"] == "degC"
        assert items["THERMAL3D_SOURCE_FILE"] == rec["source_name"]
        assert items["THERMAL3D_UNITS_RULE"] == expect[key]
        assert float(items["THERMAL3D_UNITS_SCALE"]) == a.interpretation.scale
        assert float(items["THERMAL3D_UNITS_OFFSET"]) == a.interpretation.offset
        assert items["THERMAL3D_UNITS_SOURCE"] == a.interpretation.source
        assert items["THERMAL3D_UNITS_DETAIL"] == a.interpretation.detail    # non-ASCII kept
        d = description(rec["tiff"])
        assert d["interpretation"]["detail"] == a.interpretation.detail
        assert d["source_name"] == rec["source_name"] and d["units"] == "°C"
        with tifffile.TiffFile(rec["tiff"]) as tif:
            page = tif.pages[0]
            assert page.dtype == np.float32 and page.tags[42113].value == "nan"
        # OpenCV (libtiff) and PIL read the same float32 pixels
        assert same(cv2.imread(rec["tiff"], cv2.IMREAD_UNCHANGED), a.celsius)
        assert same(np.asarray(Image.open(rec["tiff"])), a.celsius)
    wiris = next(r for r in res.records if r["source_name"] == "wiris.tiff")
    rule = json.loads(gdal_items(wiris["tiff"])["THERMAL3D_UNITS_CAMERA_RULE"])
    assert rule["name"] == "workswell-wiris" and rule["file_firmware"] == "1.6.51"
    assert description(wiris["tiff"])["interpretation"]["rule"] == rule
    assert items_camera(wiris["tiff"]) == ("Workswell", "WIRIS Pro")
    assert exif_time(wiris["tiff"]).isoformat() == "2023-10-15T22:18:41"
    # NaN stays NaN: the float source's corner is unusable in the converted file too
    fl = read_radiometric(next(r["tiff"] for r in res.records
                               if r["source_name"] == "float.tiff"))
    assert np.isnan(fl.celsius[:5, :7]).all() and fl.n_masked["nodata"] == 35


def items_camera(path):
    e = Image.open(path).getexif()
    return e.get(271), e.get(272)


def test_a_colour_picture_is_refused_by_name_and_the_rest_converted(tmp_path):
    src = write_sources(tmp_path / "in")
    with open(tmp_path / "in" / "notes.txt", "w") as f:
        f.write("not an image")
    lines = []
    res = convert.convert_many([tmp_path / "in"], tmp_path / "out", sfm=True, tiff=True,
                               log=lines.append)
    assert [os.path.basename(r["source"]) for r in res.records] == \
        ["centik.tiff", "float.tiff", "wiris.tiff"]
    assert res.failed_names() == ["rgb.tiff"]
    err = res.failed[0]
    assert err.path == src["rgb"] and "colour picture" in str(err)
    assert res.skipped == [str(tmp_path / "in" / "notes.txt")]
    assert not os.path.exists(tmp_path / "out" / "rgb.tiff")
    assert not os.path.exists(tmp_path / "out" / "sfm" / "rgb.jpg")
    assert sorted(os.listdir(tmp_path / "out" / "sfm")) == \
        ["centik.jpg", "float.jpg", "wiris.jpg"]
    assert res.summary().endswith("(3 °C TIFFs, 3 SfM JPEGs); 1 failed: rgb.tiff; 1 file in "
                                  "the folders skipped (not .tif, .tiff, .jpg or .jpeg)")
    assert any(line.startswith("failed: " + src["rgb"]) for line in lines)


# ------------------------------------------------------------------------ EXIF


@pytest.mark.parametrize("big_endian", [False, True])
def test_exif_and_gps_of_a_tiff_survive_in_both_outputs(tmp_path, big_endian):
    import pycolmap

    raw = np.round((scene(64, 80) + 273.15) * 100).astype(np.uint16)
    src = thermal_tiff_with_exif(tmp_path / "IR_0001.tif", raw, big_endian)
    rec = convert.convert_image(src, tmp_path / "out", tiff=True, sfm=True)
    assert rec["camera"]["make"] == "TestCam" and rec["camera"]["focal_length_mm"] == 13.0
    assert rec["camera"]["gps"]["latitude"] == pytest.approx(48 + 51 / 60 + 24.3 / 3600)
    assert rec["camera"]["gps"]["altitude_m"] == pytest.approx(351.2)
    assert rec["camera"]["capture_time"] == "2024:03:01 12:34:56"
    for out in (rec["tiff"], rec["sfm"]):
        im = Image.open(out)
        e = im.getexif()
        ex, gps = e.get_ifd(EXIF_IFD), e.get_ifd(GPS_IFD)
        assert (e.get(271), e.get(272)) == ("TestCam", "IR 640")
        assert ex[36867] == "2024:03:01 12:34:56" and ex[37521] == "250"
        assert float(ex[37386]) == 13.0 and ex[41488] == 3
        assert float(ex[41486]) == pytest.approx(640000 / 1088)
        assert (ex[40962], ex[40963]) == (80, 64)
        assert gps[1] == "N" and [float(v) for v in gps[2]] == pytest.approx([48, 51, 24.3])
        assert gps[3] == "E" and [float(v) for v in gps[4]] == pytest.approx([2, 21, 7.8])
        assert float(gps[6]) == pytest.approx(351.2) and gps[0] == b"\x02\x03\x00\x00"
        assert exif_time(out) == exif_time(src)
        # COLMAP's own EXIF reader: the same camera, focal length (px) and position
        a, b = pycolmap.Bitmap.read(src, False), pycolmap.Bitmap.read(out, False)
        assert b.exif_camera_model() == a.exif_camera_model() == "TestCam-IR 640-13.000000-80x64"
        assert b.exif_focal_length() == a.exif_focal_length() == pytest.approx(764.7059, 1e-6)
        assert (b.exif_latitude(), b.exif_longitude(), b.exif_altitude()) == \
            (a.exif_latitude(), a.exif_longitude(), a.exif_altitude())
    # the JPEG: one APP1 Exif segment right after SOI, no JFIF, 8-bit grey
    data = open(rec["sfm"], "rb").read()
    assert data[2:4] == b"\xff\xe1" and data[6:12] == b"Exif\x00\x00"
    assert [m for m, _ in exiflib.jpeg_segments(data)].count(0xE0) == 0
    jpg = Image.open(rec["sfm"])
    assert jpg.mode == "L" and jpg.size == (80, 64)


def test_dunr_first_three(tmp_path):
    """The real Workswell WIRIS Pro TIFFs: values exactly read_radiometric's, °C from the
    metadata, capture time, focal length and camera kept; the alignment JPEGs' names pair
    with the converted TIFFs as an SfM reconstruction of them would be matched."""
    import pycolmap

    srcs = sorted(glob.glob(dunr("tir", "*.tiff")))[:3]
    assert len(srcs) == 3
    res = convert.convert_many(srcs, tmp_path / "out", tiff=True, sfm=True)
    assert not res.failed
    for rec, src in zip(res.records, srcs):
        a, b = read_radiometric(src), read_radiometric(rec["tiff"])
        assert same(a.celsius, b.celsius)
        assert a.interpretation.units == "workswell-wiris"
        assert (b.interpretation.units, b.interpretation.source) == ("celsius", "metadata")
        assert gdal_items(rec["tiff"])["UNITTYPE"] == "degC"
        for out in (rec["tiff"], rec["sfm"]):
            assert exif_time(out) == exif_time(src)           # 2023-10-15 22:18:..
            e = Image.open(out).getexif()
            assert (e.get(271), e.get(272), e.get(305)) == ("Workswell", "WIRIS Pro", "1.6.51")
            assert e.get_ifd(EXIF_IFD)[42036] == "640p-45d-13mm"
            bm = pycolmap.Bitmap.read(out, False)
            assert bm.exif_focal_length() == pytest.approx(764.7059, 1e-6)   # 13 mm
            assert bm.exif_camera_model() == "Workswell-WIRIS Pro-13.000000-640x512"
        jpg = Image.open(rec["sfm"])
        assert jpg.mode == "L" and jpg.size == (640, 512)
    assert rec["camera"]["capture_time"].startswith("2023:10:15 22:1")
    names = [os.path.basename(r["sfm"]) for r in res.records]
    m = match_radiometric(names, str(tmp_path / "out"))
    assert m.paths == {n: os.path.join(str(tmp_path / "out"), n[:-4] + ".tiff") for n in names}
    assert not m.missing and not m.unused
    # a COLMAP/Metashape name with the folder the JPEGs were aligned from
    m = match_radiometric(["sfm/" + n for n in names], str(tmp_path / "out"))
    assert len(m.paths) == 3 and not m.missing


def test_a_jpegs_exif_segment_is_copied(tmp_path):
    """An R-JPEG's APP1 Exif block goes into the alignment JPEG byte for byte, but for its
    pixel dimensions (the FLIR E40's picture is 320 x 240, its thermal image 160 x 120); the
    DJI XT2's GPS reads the same in COLMAP."""
    import pycolmap

    for name, size in (("FLIR_E40", (160, 120)), ("DJI_XT2", (640, 512))):
        src = sample(name)
        rec = convert.convert_image(src, tmp_path / "out", tiff=True, sfm=True)
        meta_src = exiflib.read_jpeg_metadata(src)
        meta_out = exiflib.read_jpeg_metadata(rec["sfm"])
        assert meta_out.size == size and meta_out.xmp == meta_src.xmp
        a, b = meta_src.exif_block, meta_out.exif_block
        assert len(a) == len(b)
        diff = [i for i in range(len(a)) if a[i] != b[i]]
        pos = {t: e for t, _, _, e in exiflib_entries(a)}
        allowed = {pos[t] + 8 + k for t in (40962, 40963) if t in pos for k in range(4)}
        assert set(diff) <= allowed
        if 40962 in meta_src.exif.exif:                          # (the XT2 has none)
            assert (meta_out.exif.get(40962), meta_out.exif.get(40963)) == size
            assert meta_src.exif.get(40962) == 320                 # the E40's picture
        sa, sb = pycolmap.Bitmap.read(src, False), pycolmap.Bitmap.read(rec["sfm"], False)
        assert sb.exif_camera_model().rsplit("-", 1)[0] == sa.exif_camera_model().rsplit(
            "-", 1)[0]                                         # (…-WxH: the image's own)
        assert (sb.exif_latitude(), sb.exif_longitude(), sb.exif_altitude()) == \
            (sa.exif_latitude(), sa.exif_longitude(), sa.exif_altitude())
        assert same(read_radiometric(rec["tiff"]).celsius, read_radiometric(src).celsius)
        assert Image.open(rec["tiff"]).getexif().get(271) == meta_src.exif.get(271)
    assert sb.exif_latitude() == pytest.approx(9.972157, 1e-6)     # DJI XT2: N 9° 58'


def exiflib_entries(block: bytes):
    """(tag, type, count, entry offset) of a block's Exif IFD."""
    bo = {b"II": "<", b"MM": ">"}[block[:2]]
    (off,) = struct.unpack(bo + "I", block[4:8])
    (n,) = struct.unpack(bo + "H", block[off:off + 2])
    ifd0 = [struct.unpack(bo + "HHII", block[off + 2 + 12 * k:off + 14 + 12 * k])
            for k in range(n)]
    at = next(v for t, _, _, v in ifd0 if t == 34665)
    (n,) = struct.unpack(bo + "H", block[at:at + 2])
    return [(*struct.unpack(bo + "HHI", block[at + 2 + 12 * k:at + 10 + 12 * k]),
             at + 2 + 12 * k) for k in range(n)]


def test_focal_plane_resolution_follows_the_image_size():
    """A picture twice the thermal image's size: pixels per unit on the sensor halve, in a
    copied block (in place) and in written IFDs; the focal length in pixels stays right."""
    from PIL.TiffImagePlugin import IFDRational

    e = Image.Exif()
    ex = e.get_ifd(EXIF_IFD)
    ex[37386] = IFDRational(18, 1)
    ex[41486], ex[41487], ex[41488] = IFDRational(1000, 1), IFDRational(3000, 3), 3
    ex[40962], ex[40963] = 320, 240
    block = e.tobytes()[len(b"Exif\x00\x00"):]
    fitted = exiflib.fit_block(block, 160, 120, (320, 240))
    assert len(fitted) == len(block)
    parsed = exiflib.parse_tiff_block(fitted)
    assert parsed.get(41486) == parsed.get(41487) == 500.0
    assert (parsed.get(40962), parsed.get(40963)) == (160, 120)
    assert parsed.get(37386) == 18.0
    _, sub, _ = exiflib.output_ifds(exiflib.parse_tiff_block(block), 160, 120, (320, 240))
    assert sub[41486].value() == 500.0 and sub[40962].value() == 160
    assert exiflib.fit_block(block, 320, 240, (320, 240)) == block


# ------------------------------------------------------------------------ alignment JPEGs


def test_sfm_images_are_clahe_not_a_linear_stretch(tmp_path):
    """A strong gradient (0 to 60 °C across) with 0.3 K detail: a global 1-99 % stretch
    leaves the detail about one grey level; CLAHE makes it several times stronger."""
    h, w = 256, 320
    y, x = np.mgrid[0:h, 0:w]
    t = (60.0 * x / w + 0.3 * np.sin(x / 2.5) * np.sin(y / 2.5)).astype(np.float32)
    t[100:120, 40:60] = np.nan
    img, how = convert.sfm_image(t)
    assert img.dtype == np.uint8 and img.shape == t.shape
    assert (img[100:120, 40:60] == 0).all() and how["clip_limit"] == 2.0
    ok = np.isfinite(t)
    lo, hi = np.percentile(t[ok], [1, 99])
    assert how["range_C"] == pytest.approx([lo, hi])
    linear = np.zeros(t.shape, np.uint8)
    linear[ok] = np.clip(np.rint((t[ok] - lo) * (255 / (hi - lo))), 0, 255)
    expect = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8)).apply(linear)
    expect[~ok] = 0
    assert np.array_equal(img, expect)

    def local_contrast(a):
        a = a.astype(np.float64)
        return np.abs(a - cv2.blur(a, (7, 7)))[20:-20, 80:-20].mean()

    assert local_contrast(img) > 2 * local_contrast(linear)          # 2.5 x here
    # through the converter: the JPEG holds that image (JPEG-compressed)
    tifffile.imwrite(tmp_path / "ramp.tiff", t, metadata=None)
    rec = convert.convert_image(tmp_path / "ramp.tiff", tmp_path / "out", tiff=False, sfm=True)
    jpg = np.asarray(Image.open(rec["sfm"]))
    assert jpg.shape == t.shape and np.abs(jpg.astype(int) - img).mean() < 2
    assert rec["tiff"] is None and not os.path.exists(tmp_path / "out" / "ramp.tiff")


# ------------------------------------------------------------------------ refusals


def _state(folder):
    out = {}
    for d, _, fs in os.walk(folder):
        for f in fs:
            p = os.path.join(d, f)
            st = os.stat(p)
            out[p] = (open(p, "rb").read(), st.st_mtime_ns)
    return out


def test_existing_outputs_are_not_replaced_and_nothing_is_written(tmp_path):
    src = write_sources(tmp_path / "in")
    out = tmp_path / "out"
    convert.convert_many([src["float"]], out, tiff=True, sfm=True)
    before = _state(out)
    with pytest.raises(SurveyError, match="already exists") as err:
        convert.convert_many([src["centik"], src["float"], src["wiris"]], out, sfm=True)
    assert err.value.path == str(out / "float.tiff")       # the first of two
    assert "(2 of the outputs exist; nothing was written)" in str(err.value)
    assert "nothing was written" in str(err.value) and "--overwrite" in str(err.value)
    assert _state(out) == before                   # centik and wiris not written either
    res = convert.convert_many([src["centik"], src["float"]], out, sfm=True, tiff=True,
                               overwrite=True)
    assert len(res.records) == 2 and (out / "centik.tiff").exists()
    assert not list(out.glob(".*.tmp")) and not list((out / "sfm").glob(".*.tmp"))


def test_refusals_before_anything_is_written(tmp_path):
    src = write_sources(tmp_path / "in")
    # the output folder is the input folder: a .tiff would replace itself, even with
    # --overwrite
    before = _state(tmp_path / "in")
    with pytest.raises(SurveyError, match="replace its own source"):
        convert.convert_many([tmp_path / "in"], tmp_path / "in", overwrite=True)
    assert _state(tmp_path / "in") == before
    # two inputs with one stem
    os.makedirs(tmp_path / "b")
    shutil.copy(src["float"], tmp_path / "b" / "FLOAT.tif")
    with pytest.raises(SurveyError, match="stem 'float'"):
        convert.convert_many([src["float"], tmp_path / "b" / "FLOAT.tif"], tmp_path / "o")
    with pytest.raises(SurveyError, match="both --units and --scale"):
        convert.convert_many([src["float"]], tmp_path / "o", units="celsius", scale=1.0,
                             offset=0.0)
    os.makedirs(tmp_path / "empty")
    with pytest.raises(SurveyError, match="no image to convert"):
        convert.convert_many([tmp_path / "empty"], tmp_path / "o")
    with pytest.raises(SurveyError, match="DJI Thermal SDK folder does not exist"):
        convert.convert_many([src["float"]], tmp_path / "o", dji_sdk=str(tmp_path / "nosdk"))
    assert not os.path.exists(tmp_path / "o")
    # units given by the user apply to every image
    res = convert.convert_many([src["centik"]], tmp_path / "o", scale=0.01, offset=-273.15)
    assert res.records[0]["interpretation"]["source"] == "user"
    assert same(read_radiometric(res.records[0]["tiff"]).celsius,
                read_radiometric(src["centik"]).celsius)


# ------------------------------------------------------------------------ the script


def _script(*args):
    return subprocess.run(python_script_cmd(SCRIPT, *map(str, args)), capture_output=True,
                          text=True, timeout=300)


def test_script_exit_status_and_messages(tmp_path):
    src = write_sources(tmp_path / "in")
    r = _script(tmp_path / "in", "--out", tmp_path / "out", "--tiff", "--sfm")
    assert r.returncode == 2, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("thermal_images: error:")]
    assert len(errors) == 1 and errors[0].startswith(f"thermal_images: error: {src['rgb']}: ")
    assert r.stdout.strip().splitlines()[-1] == (
        f"thermal_images: converted 3 of 4 images into {tmp_path / 'out'} (3 °C TIFFs, 3 SfM "
        f"JPEGs); 1 failed: rgb.tiff")
    assert sorted(os.listdir(tmp_path / "out")) == ["centik.tiff", "float.tiff", "sfm",
                                                     "wiris.tiff"]
    # the TIFF is the default; all good: exit 0
    r = _script(src["float"], src["wiris"], "--out", tmp_path / "out2")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path / "out2")) == ["float.tiff", "wiris.tiff"]
    assert same(read_radiometric(tmp_path / "out2" / "wiris.tiff").celsius,
                read_radiometric(src["wiris"]).celsius)
    # existing outputs: one message, exit 2, nothing touched
    before = _state(tmp_path / "out2")
    r = _script(src["float"], src["centik"], "--out", tmp_path / "out2")
    assert r.returncode == 2 and "already exists" in r.stderr and "--overwrite" in r.stderr
    assert _state(tmp_path / "out2") == before
    r = _script(src["float"], "--out", tmp_path / "out2", "--sfm", "--overwrite")
    assert r.returncode == 0 and os.listdir(tmp_path / "out2" / "sfm") == ["float.jpg"]
    r = _script(src["centik"], "--out", tmp_path / "o3", "--scale", "0.01")
    assert r.returncode == 2 and "--scale was given without --offset" in r.stderr


# ------------------------------------------------------------------------ Blender


@pytest.mark.blender
def test_convert_images_operator(blank, tmp_path):
    from helpers.recording_layout import FakePanel

    bpy = blank
    src = write_sources(tmp_path / "in")
    out = tmp_path / "out"
    assert bpy.ops.thermal3d.convert_images(
        directory=str(tmp_path / "in"), files=[{"name": "wiris.tiff"}, {"name": "rgb.tiff"}],
        output_dir=str(out), sfm=True) == {"FINISHED"}
    assert sorted(os.listdir(out)) == ["sfm", "wiris.tiff"]
    assert os.listdir(out / "sfm") == ["wiris.jpg"]
    assert same(read_radiometric(out / "wiris.tiff").celsius,
                read_radiometric(src["wiris"]).celsius)
    # a whole folder into the default folder beside it; existing outputs are refused
    assert bpy.ops.thermal3d.convert_images(directory=str(tmp_path / "in")) == {"FINISHED"}
    assert sorted(os.listdir(tmp_path / "in" / "converted")) == \
        ["centik.tiff", "float.tiff", "wiris.tiff"]
    with pytest.raises(RuntimeError, match="already exists.*Tick Overwrite"):
        bpy.ops.thermal3d.convert_images(directory=str(tmp_path / "in"))
    with pytest.raises(RuntimeError, match="Converted 0 of 1 images.*1 failed: rgb.tiff"):
        bpy.ops.thermal3d.convert_images(directory=str(tmp_path / "in"),
                                         files=[{"name": "rgb.tiff"}], output_dir=str(out))
    panel = FakePanel()
    bpy.types.THERMAL3D_PT_survey.draw(panel, bpy.context)
    assert "thermal3d.convert_images" in panel.layout.operators()
