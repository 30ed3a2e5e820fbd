"""Engine: the glTF temperature data texture (encode/decode, PNG, GLB reading) and the viewer
writer. No bpy, no browser (tests/test_gltf_delivery.py runs the browser and validator)."""

from __future__ import annotations

import base64
import json
import os
import re
import struct

import cv2
import numpy as np
import pytest

from addon.delivery import viewer
from addon.errors import SurveyError
from addon.formats import gltf as g
from addon.formats.png import decode_png, encode_png
from helpers.env import ROOT
from helpers.glb import realistic_field, tiny_glb


def test_round_trip_within_half_a_millikelvin_and_nan_preserved():
    T = realistic_field()
    D = g.decode_temperatures(g.encode_temperatures(T))
    known = np.isfinite(T)
    assert np.array_equal(np.isnan(D), ~known)
    err = np.abs(D[known] - T[known].astype(np.float64))
    assert err.max() <= g.MAX_ERROR <= 0.005
    # through the PNG too, and with the reference decoder
    D2 = g.read_data_texture(g.data_texture_png(T))
    assert np.array_equal(D2, D, equal_nan=True)


def test_code_layout_is_millikelvin_big_endian_rgb():
    T = np.array([[20.0, -273.15, np.nan, g.OFFSET + g.SCALE * g.MAX_CODE]], np.float64)
    rgb = g.encode_temperatures(T)
    # 20 °C = 293150 mK = 0x04791E
    assert rgb[0, 0].tolist() == [0x04, 0x79, 0x1E]
    assert rgb[0, 1].tolist() == [0, 0, 0]
    assert rgb[0, 2].tolist() == [255, 255, 255]            # no data
    assert rgb[0, 3].tolist() == [255, 255, 254]            # largest code
    D = g.decode_temperatures(rgb)
    assert D[0, 0] == pytest.approx(20.0, abs=1e-9)
    assert np.isnan(D[0, 2])
    assert g.NO_DATA == 0xFFFFFF and g.SCALE == 0.001 and g.OFFSET == -273.15


@pytest.mark.parametrize("bad", [-273.2, 16504.1, np.inf, -np.inf])
def test_unencodable_values_are_refused(bad):
    with pytest.raises(ValueError):
        g.encode_temperatures(np.array([[20.0, bad]]))


def test_texel_of_uv_follows_gltf_convention():
    row, col = g.texel_of_uv([0.0, 0.999, 1.0, 0.5, -0.1], [0.0, 0.0, 1.0, 0.25, 2.0], 10, 4)
    assert col.tolist() == [0, 9, 9, 5, 0]
    assert row.tolist() == [0, 0, 3, 1, 3]


@pytest.mark.parametrize("channels", [1, 2, 3, 4])
def test_png_encoder_is_read_by_opencv_and_decoder_reads_opencv(channels):
    rng = np.random.default_rng(channels)
    img = rng.integers(0, 256, (37, 53, channels), dtype=np.uint8)
    img[:10] = 7  # flat rows: the filters differ per row
    png = encode_png(img)
    back = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    back = back.reshape(37, 53, -1)
    if channels == 2:  # OpenCV reads grey+alpha as BGRA
        back = back[..., [0, 3]]
    elif channels >= 3:
        back = back[..., [2, 1, 0] + ([3] if channels == 4 else [])]
    assert np.array_equal(back, img)
    assert np.array_equal(decode_png(png), img)
    # OpenCV uses Paeth/Average rows too: the decoder's slow path
    conv = {1: None, 2: None, 3: cv2.COLOR_RGB2BGR, 4: cv2.COLOR_RGBA2BGRA}[channels]
    if channels != 2:  # OpenCV writes no grey+alpha PNG
        src = img if conv is None else cv2.cvtColor(img, conv)
        ok, buf = cv2.imencode(".png", src[..., 0] if channels == 1 else src)
        assert ok
        assert np.array_equal(decode_png(buf.tobytes()), img)


def test_png_is_deterministic_and_checked():
    T = realistic_field(1, (64, 80))
    a, b = g.data_texture_png(T), g.data_texture_png(T.copy())
    assert a == b and a[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"gAMA" not in a and b"iCCP" not in a and b"sRGB" not in a
    bad = bytearray(a)
    bad[40] ^= 0xFF
    with pytest.raises(ValueError):
        decode_png(bytes(bad))


def test_metadata_is_json_without_nan():
    T = realistic_field(2, (20, 30))
    m = g.build_metadata(T, palette="iron", reverse=False, vrange=(np.float32(1.5), 9.0),
                         legend_size=(120, 600), fusion={"mode": "weighted", "x": float("nan")},
                         survey_date="2024-03-01")
    text = json.dumps(m, allow_nan=False)
    assert m["temperature"]["scale"] == g.SCALE and m["temperature"]["noData"] == g.NO_DATA
    assert m["temperature"]["width"] == 30 and m["temperature"]["height"] == 20
    assert m["display"]["range_degC"] == [1.5, 9.0]
    assert m["fusion"]["x"] is None and m["survey"]["date"] == "2024-03-01"
    assert m["units"] == "degC" and m["software"].startswith("Thermal 3D ")
    assert "NaN" not in text


def test_reference_client_reads_a_glb():
    T = realistic_field(3, (40, 50))
    D, meta = g.read_glb_temperatures(tiny_glb(T))
    known = np.isfinite(T)
    assert np.array_equal(np.isnan(D), ~known)
    assert np.abs(D[known] - T[known]).max() <= g.MAX_ERROR
    assert meta["format"] == g.FORMAT
    with pytest.raises(ValueError):
        g.parse_glb(b"glTF" + b"\0" * 30)


def test_viewer_is_self_contained_and_never_overwrites(tmp_path):
    T = realistic_field(4, (16, 16))
    glb = tiny_glb(T)
    out = tmp_path / "viewer.html"
    assert viewer.write_viewer(out, glb, {"title": "Test <site>", "Coverage": "93 %"}) == str(out)
    html = out.read_text(encoding="utf-8")
    assert "%%THERMAL3D_" not in html
    assert "<title>Test &lt;site&gt;</title>" in html
    # nothing is fetched: no external scripts, styles or images
    assert not re.search(r"<script[^>]+src=|<link[^>]+href=|https?://(?!www\.w3\.org)", html)
    glb_b64 = re.search(r'id="thermal3d-glb">([^<]*)<', html).group(1)
    assert base64.b64decode(glb_b64) == glb
    cfg = json.loads(re.search(r'id="thermal3d-config">([^<]*)<', html).group(1))
    assert set(cfg["palettes"]) >= {"iron", "rainbow", "white-hot", "turbo"}
    assert len(cfg["palettes"]["iron"]) == 256 * 6 and cfg["info"] == {"Coverage": "93 %"}
    assert "THERMAL3D_THREE" in html and "Permission is hereby granted" in html  # MIT text
    before = out.read_bytes()
    with pytest.raises(SurveyError, match="already exists") as e:
        viewer.write_viewer(out, glb)
    assert e.value.path == str(out) and out.read_bytes() == before
    viewer.write_viewer(out, glb, overwrite=True, title="again")
    assert "<title>again</title>" in out.read_text(encoding="utf-8")
    assert not list(tmp_path.glob("*.tmp"))


def test_viewer_refuses_a_glb_without_thermal_metadata(tmp_path):
    glb = bytearray(tiny_glb(realistic_field(5, (8, 8))))
    gltf, binary = g.parse_glb(bytes(glb))
    del gltf["asset"]["extras"]
    js = json.dumps(gltf).encode()
    js += b" " * (-len(js) % 4)
    plain = (struct.pack("<4sII", b"glTF", 2, 28 + len(js) + len(binary))
             + struct.pack("<I4s", len(js), b"JSON") + js
             + struct.pack("<I4s", len(binary), b"BIN\0") + binary)
    with pytest.raises(SurveyError, match="no Thermal 3D metadata"):
        viewer.write_viewer(tmp_path / "v.html", plain)
    assert not (tmp_path / "v.html").exists()


def test_vendored_bundle_matches_the_pinned_three():
    pkg = json.load(open(os.path.join(ROOT, "tests", "web", "package.json")))
    head = open(viewer.BUNDLE, encoding="utf-8").read(300)
    assert f"three.js {pkg['dependencies']['three']} " in head
    assert os.path.isfile(viewer.LICENCE)
    assert "MIT License" in open(viewer.LICENCE, encoding="utf-8").read()
