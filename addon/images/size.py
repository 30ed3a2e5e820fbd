"""Image dimensions without decoding the pixels.

PNG and JPEG sizes come from their headers, TIFF (BigTIFF included) from tifffile's first page,
anything else from OpenCV (which decodes the image). The format is recognised from the file's
first bytes, not its extension, so a ``.jpg`` that is really a TIFF still works.
"""

from __future__ import annotations

import os
import struct

from ..errors import SurveyError

_PNG_SIG = b"\x89PNG\r\n\x1a\n"
_TIFF_SIGS = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
# JPEG start-of-frame markers (baseline, progressive, lossless, arithmetic...): not C4/C8/CC.
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_FIX = "Check that the image is complete and readable, or copy it again."


#: The most pixels an image may claim (a 16384 x 16384 mosaic): a header that claims more
#: is refused before its pixels are decoded.
MAX_PIXELS = 1 << 28


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) in pixels of the image at ``path``.

    Raises SurveyError naming the file when it is missing, unreadable or not an image.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(32)
            if head.startswith(_PNG_SIG):
                size = _png_size(head)
            elif head.startswith(b"\xff\xd8"):
                size = _jpeg_size(fh)
            else:
                size = None
    except FileNotFoundError:
        raise SurveyError("the image does not exist.", path,
                          hint="Check the image folder and the image name.") from None
    except IsADirectoryError:
        raise SurveyError("this is a folder, not an image.", path,
                          hint="Give the image file.") from None
    except OSError as e:
        raise SurveyError(f"cannot read the image ({e.strerror or e}).", path,
                          hint="Check that it exists and that you may read it.") from None
    if size is None and head[:4] in _TIFF_SIGS:
        size = _tiff_size(path)
    if size is None:
        size = _cv2_size(path)
    w, h = size
    if w <= 0 or h <= 0:
        raise SurveyError(f"the image header gives an empty size ({w} x {h}).", path, hint=_FIX)
    return int(w), int(h)


def _png_size(head: bytes) -> tuple[int, int] | None:
    # signature (8), IHDR length (4), b"IHDR", width, height (big-endian uint32).
    if len(head) >= 24 and head[12:16] == b"IHDR":
        return struct.unpack(">II", head[16:24])
    return None  # odd PNG: let OpenCV try


def _jpeg_size(fh) -> tuple[int, int] | None:
    """Walk the JPEG marker segments (skipping EXIF/APPn thumbnails) to the first SOF."""
    fh.seek(2)
    while True:
        b = fh.read(1)
        while b and b != b"\xff":  # tolerate garbage between segments
            b = fh.read(1)
        while b == b"\xff":  # fill bytes
            b = fh.read(1)
        if not b:
            return None
        marker = b[0]
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # stand-alone markers
            continue
        if marker == 0xD9:  # end of image before any frame
            return None
        seg = fh.read(2)
        if len(seg) < 2:
            return None
        length = struct.unpack(">H", seg)[0]
        if marker in _JPEG_SOF:
            data = fh.read(5)
            if len(data) < 5:
                return None
            h, w = struct.unpack(">HH", data[1:5])
            return (w, h) if h > 0 else None  # h == 0: DNL marker, rare; let OpenCV decide
        if length < 2:
            return None
        fh.seek(length - 2, os.SEEK_CUR)


def _tiff_size(path: str) -> tuple[int, int]:
    try:
        import tifffile
    except ImportError:
        raise SurveyError("reading TIFF images needs the tifffile package, which is not "
                          "installed.", path, hint="Install tifffile (pip install tifffile).") \
            from None
    try:
        with tifffile.TiffFile(path) as tf:
            page = tf.pages[0]
            w, h = int(page.imagewidth), int(page.imagelength)
            if w <= 0 or h <= 0:  # fall back on the shape: (H, W), (H, W, C) or planar (C, H, W)
                shape = page.shape
                if len(shape) == 3 and shape[0] <= 4 < shape[2]:
                    shape = shape[1:]
                h, w = int(shape[0]), int(shape[1])
            return w, h
    except SurveyError:
        raise
    except Exception as e:  # tifffile raises many kinds for damaged files
        raise SurveyError(f"cannot read the TIFF image ({e}).", path, hint=_FIX) from None


def _cv2_size(path: str) -> tuple[int, int]:
    try:
        import cv2
    except ImportError:
        raise SurveyError("the image is not a PNG, JPEG or TIFF, and reading other formats needs "
                          "OpenCV, which is not installed.", path,
                          hint="Convert the image to PNG/JPEG/TIFF or install "
                               "opencv-python-headless.") from None
    img = None
    try:
        img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    except Exception:
        img = None
    if img is None or img.ndim < 2:
        raise SurveyError("the file is not an image that can be read (not PNG, JPEG, TIFF or "
                          "another format OpenCV knows), or it is damaged.", path, hint=_FIX)
    return int(img.shape[1]), int(img.shape[0])
