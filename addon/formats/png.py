"""PNG files (8 bits per sample: legends, orthophotos, plots, the glTF data texture): one
encoder and one decoder, numpy and zlib only (deterministic bytes, never bpy or OpenCV).
Pixels are (H, W[, C]) uint8, rows top-down, channels grey, grey+alpha, RGB or RGBA."""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np

from ..errors import SurveyError
from ..outputs import write_bytes_atomic

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COLOUR_TYPES = {1: 0, 2: 4, 3: 2, 4: 6}  # channels -> PNG colour type
_CHANNELS = {v: k for k, v in _COLOUR_TYPES.items()}


def rgb_of_bgr(img: np.ndarray) -> np.ndarray:
    """OpenCV's BGR(A) channel order (what cv2's drawing gives) as RGB(A)."""
    img = np.asarray(img)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        order = [2, 1, 0, 3][:img.shape[2]]
        return np.ascontiguousarray(img[..., order])
    return img


def write_png(path, img: np.ndarray, what: str = "the image") -> str:
    """Write ``encode_png(img)`` (RGB(A) or grey pixels) to ``path``, atomically (a whole
    file or none, addon.outputs.atomic_file); the caller checks for an existing file
    (addon.outputs.check_new)."""
    path = os.fspath(path)
    try:
        data = encode_png(img)
    except ValueError as e:
        raise SurveyError(f"could not encode {what} as PNG ({e}).", path) from None
    try:
        write_bytes_atomic(path, data)
    except OSError as e:
        raise SurveyError(f"cannot write {what}: {e.strerror or e}.", path,
                          hint="Check that the folder exists and is writable.") from None
    return path


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))


def encode_png(pixels, level: int = 1) -> bytes:
    """A PNG (8 bits per sample, no interlace, no colour chunks) of (H, W), (H, W, 1..4)
    uint8 pixels, rows top-down. Each row uses the filter None, Sub or Up that gives the
    smallest sum of absolute differences (the usual heuristic); deterministic bytes. zlib
    ``level`` 1 by default: on a 4096² data texture 7x faster than 6 for 10 % more bytes."""
    a = np.asarray(pixels)
    if a.dtype != np.uint8:
        raise ValueError(f"PNG pixels must be uint8, got {a.dtype}")
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in _COLOUR_TYPES or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"PNG pixels must be (H, W) or (H, W, 1..4), got {a.shape}")
    H, W, C = a.shape
    raw = np.ascontiguousarray(a).reshape(H, W * C)
    rows = np.empty((H, 1 + W * C), np.uint8)
    block = max(1, (1 << 22) // (W * C))           # rows per block: a few MB at a time
    for r0 in range(0, H, block):
        r1 = min(H, r0 + block)
        cur = raw[r0:r1]
        prev = raw[r0 - 1:r1 - 1] if r0 > 0 else np.vstack([np.zeros_like(cur[:1]), cur[:-1]])
        sub = cur.copy()
        sub[:, C:] = cur[:, C:] - cur[:, :-C]      # uint8 arithmetic wraps mod 256
        up = cur - prev
        cands = (cur, sub, up)
        cost = np.stack([np.abs(c.view(np.int8).astype(np.int16)).sum(axis=1, dtype=np.int64)
                         for c in cands])          # (3, rows): filtered bytes as signed
        best = np.argmin(cost, axis=0)
        rows[r0:r1, 0] = best
        for f, c in enumerate(cands):
            sel = best == f
            rows[r0:r1][sel, 1:] = c[sel]
    ihdr = struct.pack(">IIBBBBB", W, H, 8, _COLOUR_TYPES[C], 0, 0, 0)
    return (_PNG_SIGNATURE + _chunk(b"IHDR", ihdr)
            + _chunk(b"IDAT", zlib.compress(rows.tobytes(), level)) + _chunk(b"IEND", b""))


def decode_png(data: bytes) -> np.ndarray:
    """(H, W, C) uint8 of an 8-bit, non-interlaced greyscale/RGB/grey-alpha/RGBA PNG (all
    five row filters; Average and Paeth rows go through a slow per-pixel path)."""
    data = bytes(data)
    if data[:8] != _PNG_SIGNATURE:
        raise ValueError("not a PNG file")
    pos, idat, hdr = 8, [], None
    while pos < len(data):
        n, kind = struct.unpack_from(">I4s", data, pos)
        body = data[pos + 8:pos + 8 + n]
        if zlib.crc32(kind + body) & 0xFFFFFFFF != struct.unpack_from(">I", data, pos + 8 + n)[0]:
            raise ValueError(f"PNG chunk {kind!r} has a bad CRC")
        if kind == b"IHDR":
            hdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        pos += 12 + n
    if hdr is None:
        raise ValueError("PNG without IHDR")
    W, H, depth, ctype, _, _, interlace = hdr
    if depth != 8 or ctype not in _CHANNELS or interlace:
        raise ValueError(f"unsupported PNG (bit depth {depth}, colour type {ctype}, "
                         f"interlace {interlace}): only 8-bit non-interlaced")
    C = _CHANNELS[ctype]
    stride = W * C
    buf = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8)
    if buf.size != H * (stride + 1):
        raise ValueError("PNG image data has the wrong length")
    rows = buf.reshape(H, stride + 1)
    out = np.empty((H, stride), np.uint8)
    prev = np.zeros(stride, np.uint8)
    for r in range(H):
        f, line = rows[r, 0], rows[r, 1:]
        if f == 0:
            cur = line.copy()
        elif f == 1:
            cur = _unsub(line, C)
        elif f == 2:
            cur = line + prev
        elif f in (3, 4):
            cur = _unfilter_slow(line, prev, C, f)
        else:
            raise ValueError(f"PNG row {r} has an unknown filter type {f}")
        out[r] = cur
        prev = cur
    return out.reshape(H, W, C)


def _unsub(line: np.ndarray, C: int) -> np.ndarray:
    x = line.reshape(-1, C).astype(np.int64)
    return (np.cumsum(x, axis=0) & 0xFF).astype(np.uint8).reshape(-1)


def _unfilter_slow(line, prev, C, f) -> np.ndarray:
    cur = np.zeros(line.size, np.int64)
    up = prev.astype(np.int64)
    ln = line.astype(np.int64)
    for i in range(line.size):
        a = cur[i - C] if i >= C else 0
        b = up[i]
        if f == 3:
            cur[i] = (ln[i] + (a + b) // 2) & 0xFF
        else:
            c = up[i - C] if i >= C else 0
            p = a + b - c
            pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            pred = a if (pa <= pb and pa <= pc) else (b if pb <= pc else c)
            cur[i] = (ln[i] + pred) & 0xFF
    return cur.astype(np.uint8)
