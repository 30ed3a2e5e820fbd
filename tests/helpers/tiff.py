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


def thermal_tiff_with_exif(path, raw, big_endian: bool = False, make: bytes = b"TestCam",
                           model: bytes = b"IR 640", dto: bytes = b"2024:03:01 12:34:56",
                           subsec: bytes = b"250", focal=(13000, 1000),
                           focal_plane=((640000, 1088), (512000, 870), 3),
                           gps=((48, 1), (51, 1), (2430, 100), b"N", (2, 1), (21, 1),
                                (780, 100), b"E", (3512, 10))) -> str:
    """A uint16 single-strip TIFF of ``raw`` written byte by byte (not by the code under
    test) whose IFD0 has Make, Model, an Exif IFD (DateTimeOriginal, SubSecTimeOriginal,
    FocalLength, FocalPlaneX/YResolution and unit) and a GPS IFD (version, latitude 48° 51'
    24.30" N, longitude 2° 21' 7.80" E, altitude 351.2 m above sea level), in either byte
    order."""
    import numpy as np

    bo = ">" if big_endian else "<"
    raw = np.asarray(raw, dtype=bo + "u2")
    h, w = raw.shape
    pixels = raw.tobytes()

    def ascii_(text):
        return (2, len(text) + 1, text + b"\x00")

    def rationals(*pairs):
        return (5, len(pairs), b"".join(struct.pack(bo + "II", *p) for p in pairs))

    def short(v):
        return (3, 1, struct.pack(bo + "H", v))

    def long_(v):
        return (4, 1, struct.pack(bo + "I", v))

    (lat_d, lat_m, lat_s, lat_ref, lon_d, lon_m, lon_s, lon_ref, alt) = gps
    exif = {36867: ascii_(dto), 37521: ascii_(subsec), 37386: rationals(focal),
            41486: rationals(focal_plane[0]), 41487: rationals(focal_plane[1]),
            41488: short(focal_plane[2])}
    gps_ifd = {0: (1, 4, b"\x02\x03\x00\x00"), 1: ascii_(lat_ref),
               2: rationals(lat_d, lat_m, lat_s), 3: ascii_(lon_ref),
               4: rationals(lon_d, lon_m, lon_s), 5: (1, 1, b"\x00"), 6: rationals(alt)}
    ifd0 = {256: long_(w), 257: long_(h), 258: short(16), 259: short(1), 262: short(1),
            271: ascii_(make), 272: ascii_(model), 273: long_(0), 277: short(1),
            278: long_(h), 279: long_(len(pixels)), 34665: long_(0), 34853: long_(0)}

    def ifd_size(d):
        return 2 + 12 * len(d) + 4 + sum(len(v[2]) + len(v[2]) % 2 for v in d.values()
                                         if len(v[2]) > 4)

    off0 = 8
    off_exif = off0 + ifd_size(ifd0)
    off_gps = off_exif + ifd_size(exif)
    off_pix = off_gps + ifd_size(gps_ifd)
    ifd0[273] = long_(off_pix)
    ifd0[34665] = long_(off_exif)
    ifd0[34853] = long_(off_gps)

    def ifd(d, at):
        head, extra = struct.pack(bo + "H", len(d)), b""
        data_at = at + 2 + 12 * len(d) + 4
        for tag in sorted(d):
            typ, count, value = d[tag]
            head += struct.pack(bo + "HHI", tag, typ, count)
            if len(value) <= 4:
                head += value.ljust(4, b"\x00")
            else:
                head += struct.pack(bo + "I", data_at + len(extra))
                extra += value + b"\x00" * (len(value) % 2)
        return head + b"\x00" * 4 + extra

    blob = ((b"MM" if big_endian else b"II") + struct.pack(bo + "HI", 42, off0)
            + ifd(ifd0, off0) + ifd(exif, off_exif) + ifd(gps_ifd, off_gps) + pixels)
    with open(path, "wb") as f:
        f.write(blob)
    return str(path)
