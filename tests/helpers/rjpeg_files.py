"""FLIR radiometric JPEGs built byte by byte, as cameras write them (FFF header, record
directory, RawData with a PNG or raw samples, CameraInfo with the Planck and object
parameters), for the tests of addon.radiometry.rjpeg and of surveys made of R-JPEGs."""

from __future__ import annotations

import struct

import cv2
import numpy as np

from addon.radiometry import rjpeg

ZERO_C = 273.15


def _camera_info(p: rjpeg.FlirParameters, order: str) -> bytes:
    rec = bytearray(2476)
    struct.pack_into(order + "H", rec, 0, 2)
    for off, v in ((0x20, p.emissivity), (0x24, p.object_distance_m),
                   (0x28, p.reflected_C + ZERO_C), (0x2C, p.atmosphere_C + ZERO_C),
                   (0x30, p.window_C + ZERO_C), (0x34, p.window_transmission),
                   (0x3C, p.humidity_percent / 100), (0x58, p.planck_r1), (0x5C, p.planck_b),
                   (0x60, p.planck_f), (0x70, p.alpha1), (0x74, p.alpha2), (0x78, p.beta1),
                   (0x7C, p.beta2), (0x80, p.x), (0x30C, p.planck_r2),
                   (0x90, 150 + ZERO_C), (0x94, -20 + ZERO_C)):
        struct.pack_into(order + "f", rec, off, v)
    struct.pack_into(order + "i", rec, 0x308, int(p.planck_o))
    rec[0xD4:0xD4 + 9] = b"Test Cam\x00"
    rec[0x104:0x104 + 5] = b"1234\x00"
    return bytes(rec)


def _raw_data(raw: np.ndarray, order: str, png: bool, png_swapped: bool) -> bytes:
    head = bytearray(32)
    struct.pack_into(order + "HHH", head, 0, 2, raw.shape[1], raw.shape[0])
    if png:
        ok, buf = cv2.imencode(".png", raw.byteswap() if png_swapped else raw)
        assert ok
        return bytes(head) + buf.tobytes()
    return bytes(head) + raw.astype(order + "u2").tobytes()


def build_fff(raw, params, order=">", rec_order="<", png=True, png_swapped=True) -> bytes:
    """An FFF record (header, directory, RawData, CameraInfo) as cameras write it."""
    recs = [(rjpeg.REC_RAW_DATA, _raw_data(raw, rec_order, png, png_swapped)),
            (rjpeg.REC_CAMERA_INFO, _camera_info(params, rec_order))]
    head = bytearray(64)
    head[:4] = b"FFF\x00"
    head[4:12] = b"TestCam\x00"
    struct.pack_into(order + "III", head, 0x14, 100, 64, len(recs))
    directory = bytearray()
    body = bytearray()
    pos = 64 + 32 * len(recs)
    for rtype, data in recs:
        directory += struct.pack(order + "HHIIIIIII", rtype, 1, 100, 1, pos + len(body),
                                 len(data), 0, 0, 0)
        body += data
    return bytes(head + directory + body)


def flir_segments(fff: bytes, chunk: int = 65000) -> bytes:
    pieces = [fff[i:i + chunk] for i in range(0, len(fff), chunk)] or [b""]
    out = bytearray()
    for i, piece in enumerate(pieces):
        payload = b"FLIR\x00\x01" + bytes([i, len(pieces) - 1]) + piece
        out += b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload
    return bytes(out)


def build_jpeg(fff: bytes | None, chunk: int = 65000, app3: bytes = b"",
               make: str | None = None, size=(16, 8)) -> bytes:
    """A small colour JPEG with FLIR APP1 segments for ``fff``, optional APP3 data and an
    EXIF Make/Model."""
    ok, buf = cv2.imencode(".jpg", np.full((size[1], size[0], 3), 128, np.uint8))
    jpg = buf.tobytes()
    extra = b""
    if make is not None:
        model = b"ZH20T\x00"
        mk = make.encode() + b"\x00"
        t = bytearray(b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", 2))
        data, data_off = b"", 8 + 2 + 2 * 12 + 4
        for tag, value in ((271, mk), (272, model)):      # up to 4 bytes sit in the entry
            if len(value) <= 4:
                t += struct.pack("<HHI", tag, 2, len(value)) + value.ljust(4, b"\x00")
            else:
                t += struct.pack("<HHII", tag, 2, len(value), data_off + len(data))
                data += value
        t += struct.pack("<I", 0) + data
        payload = b"Exif\x00\x00" + bytes(t)
        extra += b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload
    if fff is not None:
        extra += flir_segments(fff, chunk)
    for i in range(0, len(app3), 65000):
        piece = app3[i:i + 65000]
        extra += b"\xff\xe3" + struct.pack(">H", len(piece) + 2) + piece
    return jpg[:2] + extra + jpg[2:]
