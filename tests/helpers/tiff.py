"""Minimal TIFF files written byte by byte, for the tests of the Exif readers."""

from __future__ import annotations

import struct


def exif_tiff(dto: bytes, subsec: bytes | None, big_endian=False, tz: bytes | None = None):
    """A 1x1 8-bit TIFF whose Exif IFD holds DateTimeOriginal (+ SubSecTimeOriginal,
    OffsetTimeOriginal)."""
    bo = ">" if big_endian else "<"
    exif_entries = [(36867, 2, len(dto) + 1, dto + b"\x00")]
    for tag, text in ((37521, subsec), (36881, tz)):
        if text is not None:
            exif_entries.append((tag, 2, len(text) + 1, text + b"\x00"))
    ifd0_n, exif_n = 9, len(exif_entries)
    ifd0_off = 8
    exif_off = ifd0_off + 2 + 12 * ifd0_n + 4
    data_off = exif_off + 2 + 12 * exif_n + 4
    extra, entries = b"", []
    for tag, typ, count, value in exif_entries:
        if len(value) <= 4:
            entries.append(struct.pack(bo + "HHI", tag, typ, count) + value.ljust(4, b"\x00"))
        else:
            entries.append(struct.pack(bo + "HHI", tag, typ, count)
                           + struct.pack(bo + "I", data_off + len(extra)))
            extra += value
    pixel_off = data_off + len(extra)

    def short(tag, v):
        return struct.pack(bo + "HHIH", tag, 3, 1, v) + b"\x00\x00"

    def long(tag, v):
        return struct.pack(bo + "HHII", tag, 4, 1, v)

    ifd0 = [short(256, 1), short(257, 1), short(258, 8), short(259, 1), short(262, 1),
            long(273, pixel_off), short(278, 1), long(279, 1), long(34665, exif_off)]
    head = (b"MM" if big_endian else b"II") + struct.pack(bo + "HI", 42, ifd0_off)
    return (head + struct.pack(bo + "H", ifd0_n) + b"".join(ifd0) + b"\x00" * 4
            + struct.pack(bo + "H", exif_n) + b"".join(entries) + b"\x00" * 4 + extra + b"\x80")


def tiff_claiming(path, width: int, height: int) -> str:
    """A 2 x 2 uint16 TIFF (tifffile's layout) whose header then claims width x height:
    what a damaged or hostile file looks like to a reader that trusts the header."""
    import numpy as np
    import tifffile

    tifffile.imwrite(path, np.full((2, 2), 30000, np.uint16), metadata=None)
    with tifffile.TiffFile(path) as tif:
        tags = tif.pages[0].tags
        where = {code: tags[code].valueoffset for code in (256, 257)}
        assert all(tags[c].dtype == 4 for c in where)             # LONG values in place
    with open(path, "r+b") as f:
        for code, value in ((256, width), (257, height)):
            f.seek(where[code])
            f.write(struct.pack("<I", value))
    return str(path)
