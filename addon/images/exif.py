"""EXIF of image files, read as raw TIFF entries and written into new files. No bpy.

What Structure-from-Motion tools take from an image (COLMAP: Make, Model, FocalLength with
FocalPlaneXResolution/-Unit or FocalLengthIn35mmFilm, GPS; Metashape: the same and the
capture time) is EXIF, a TIFF-structured block: IFD0 (Make, Model, ...), pointing at the Exif
IFD (tag 34665: DateTimeOriginal, FocalLength, ...) and the GPS IFD (tag 34853). A radiometric
TIFF holds these IFDs itself; a JPEG holds the block in its APP1 ``Exif\\0\\0`` segment.

:func:`read_tiff_exif` and :func:`read_jpeg_metadata` read them entry by entry, keeping each
entry's TIFF type, count and value bytes (turned little-endian), so that nothing is lost to
decoding: rationals stay rationals, GPS stays GPS. :func:`tiff_structure` writes entries back
as a little-endian TIFF: with pixels, a file; without, the block an APP1 segment carries
(:func:`jpeg_with_metadata`). Exif-IFD tags that a camera wrote into IFD0 (the Workswell WIRIS
writes DateTimeOriginal there) are moved to the Exif IFD, where readers look for them
(:func:`output_ifds`). Reading is lenient: a damaged entry is left out, never an error (the
pixels, not the EXIF, decide whether an image can be used).
"""

from __future__ import annotations

import mmap
import os
import struct
from dataclasses import dataclass, field
from fractions import Fraction

#: bytes per value of each TIFF type (BYTE, ASCII, SHORT, LONG, RATIONAL, SBYTE, UNDEFINED,
#: SSHORT, SLONG, SRATIONAL, FLOAT, DOUBLE, IFD)
TYPE_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8, 13: 4}
#: the unit that is byte-swapped for each multi-byte type (rationals: each of their two LONGs)
_SWAP = {3: 2, 8: 2, 4: 4, 9: 4, 11: 4, 13: 4, 5: 4, 10: 4, 12: 8}
ASCII, SHORT, LONG, RATIONAL, UNDEFINED = 2, 3, 4, 5, 7

TAG_EXIF_IFD = 34665
TAG_GPS_IFD = 34853
TAG_INTEROP_IFD = 40965
TAG_XMP = 700
TAG_MAKER_NOTE = 37500
TAG_PIXEL_X, TAG_PIXEL_Y = 40962, 40963
TAG_FOCAL_PLANE_X, TAG_FOCAL_PLANE_Y = 41486, 41487

#: IFD0 tags carried into a new file: Make, Model, Orientation, Software, DateTime, Artist,
#: HostComputer, Copyright, CameraSerialNumber (DNG; the WIRIS writes it).
IFD0_KEEP = (271, 272, 274, 305, 306, 315, 316, 33432, 50735)

#: Tags that belong to the Exif IFD (Exif 2.32), moved there when a camera put them in IFD0.
EXIF_IFD_TAGS = frozenset(
    [33434, 33437, 34850, 34852, 34855, 34856, 34864, 34865, 34866, 34867, 36864, 36867,
     36868, 36880, 36881, 36882, 37121, 37122, 37377, 37378, 37379, 37380, 37381, 37382,
     37383, 37384, 37385, 37386, 37396, 37510, 37520, 37521, 37522, 37888, 37889, 37890,
     37891, 37892, 37893, 40960, 40961, 40964, 41483, 41484, 41486, 41487, 41488, 41492,
     41493, 41495, 41728, 41729, 41730] + list(range(41985, 41997))
    + [42016, 42032, 42033, 42034, 42035, 42036, 42037, 42240])
#: Exif-IFD entries not carried: the maker note (its offsets point into the old file), the
#: interoperability pointer, and the pixel dimensions (written for the new image).
EXIF_DROP = frozenset((TAG_MAKER_NOTE, TAG_INTEROP_IFD, TAG_PIXEL_X, TAG_PIXEL_Y))

#: the largest value of one entry that is read (no EXIF entry comes near it)
MAX_ENTRY_BYTES = 1 << 20
#: the most an APP1 segment can carry after its marker and length
APP1_MAX = 65533
EXIF_HEADER = b"Exif\x00\x00"
XMP_HEADER = b"http://ns.adobe.com/xap/1.0/\x00"


@dataclass(frozen=True)
class Entry:
    """One TIFF directory entry: its tag, type, count and value bytes (little-endian)."""

    tag: int
    type: int
    count: int
    data: bytes

    def __post_init__(self):
        if len(self.data) != TYPE_SIZES[self.type] * self.count:
            raise ValueError(f"tag {self.tag}: {len(self.data)} bytes for {self.count} values "
                             f"of type {self.type}")

    def value(self):
        """The decoded value: str (ASCII), float or tuple of floats (rationals), int or tuple
        of ints, bytes (UNDEFINED, BYTE)."""
        t, d = self.type, self.data
        if t == ASCII:
            return d.split(b"\x00")[0].decode("utf-8", "replace").strip()
        if t in (1, 7):
            return d
        fmt = {3: "H", 4: "I", 8: "h", 9: "i", 11: "f", 12: "d", 13: "I", 6: "b"}.get(t)
        if fmt is not None:
            v = struct.unpack(f"<{self.count}{fmt}", d)
        else:                                              # rationals
            ints = struct.unpack(f"<{2 * self.count}{'I' if t == 5 else 'i'}", d)
            v = tuple(ints[i] / ints[i + 1] if ints[i + 1] else float("nan")
                      for i in range(0, len(ints), 2))
        return v[0] if len(v) == 1 else v


def ascii_entry(tag: int, text: str) -> Entry:
    """An ASCII entry (non-ASCII characters as '?'), NUL-terminated."""
    data = text.encode("ascii", "replace") + b"\x00"
    return Entry(tag, ASCII, len(data), data)


def short_entry(tag: int, *values: int) -> Entry:
    return Entry(tag, SHORT, len(values), struct.pack(f"<{len(values)}H", *values))


def long_entry(tag: int, *values: int) -> Entry:
    return Entry(tag, LONG, len(values), struct.pack(f"<{len(values)}I", *values))


def rational_entry(tag: int, *pairs: tuple[int, int]) -> Entry:
    flat = [int(x) for p in pairs for x in p]
    return Entry(tag, RATIONAL, len(pairs), struct.pack(f"<{len(flat)}I", *flat))


@dataclass
class Exif:
    """The EXIF of one image: IFD0, Exif and GPS entries by tag, and its XMP packet."""

    ifd0: dict[int, Entry] = field(default_factory=dict)
    exif: dict[int, Entry] = field(default_factory=dict)
    gps: dict[int, Entry] = field(default_factory=dict)
    xmp: bytes | None = None
    #: why nothing (or not everything) was read, for the record; "" when all was read
    note: str = ""

    def get(self, tag: int):
        """The decoded value of ``tag`` in the Exif IFD, else IFD0; None when absent."""
        e = self.exif.get(tag) or self.ifd0.get(tag)
        return e.value() if e is not None else None

    def summary(self) -> dict:
        """What the conversion records: camera, capture time, focal length, GPS."""
        def text(tag):
            v = self.get(tag)
            return v if isinstance(v, str) and v else None

        def num(v):
            return float(v) if isinstance(v, (int, float)) else None

        out = {"make": text(271), "model": text(272), "software": text(305),
               "serial": text(42033) or text(50735), "lens": text(42036),
               "capture_time": text(36867) or text(306),
               "capture_subsec": text(37521) if text(36867) else text(37520),
               "capture_offset": text(36881) if text(36867) else None,
               "focal_length_mm": num(self.get(37386)),
               "focal_length_35mm": num(self.get(41989)), "gps": gps_degrees(self.gps)}
        return {k: v for k, v in out.items() if v is not None}

    def __bool__(self) -> bool:
        return bool(self.ifd0 or self.exif or self.gps or self.xmp)


def gps_degrees(gps: dict[int, Entry]) -> dict | None:
    """{"latitude", "longitude"[, "altitude_m"]} in decimal degrees (north and east
    positive) from a GPS IFD; None without a position."""
    def dms(tag, ref_tag, negative):
        e = gps.get(tag)
        if e is None or e.type != RATIONAL or e.count != 3:
            return None
        d, m, s = e.value()
        v = d + m / 60.0 + s / 3600.0
        ref = gps.get(ref_tag)
        if ref is not None and ref.type == ASCII and ref.value().upper().startswith(negative):
            v = -v
        return v

    lat, lon = dms(2, 1, "S"), dms(4, 3, "W")
    if lat is None or lon is None:
        return None
    out = {"latitude": lat, "longitude": lon}
    alt = gps.get(6)
    if alt is not None and alt.type == RATIONAL and alt.count == 1:
        below = gps.get(5)
        sign = -1.0 if below is not None and below.data[:1] == b"\x01" else 1.0
        out["altitude_m"] = sign * alt.value()
    return out


# --------------------------------------------------------------------------------------
# reading


def _swap(data: bytes, typ: int) -> bytes:
    unit = _SWAP.get(typ)
    if unit is None:
        return data
    return b"".join(data[i:i + unit][::-1] for i in range(0, len(data), unit))


def _read_ifd(buf, base: int, off: int, bo: str) -> dict[int, Entry]:
    """The entries of the IFD at ``base + off`` (offsets relative to ``base``, the TIFF
    header), little-endian; damaged or unknown entries are left out."""
    out: dict[int, Entry] = {}
    start = base + off
    if off < 8 or start + 2 > len(buf):
        return out
    (n,) = struct.unpack(bo + "H", buf[start:start + 2])
    for k in range(min(n, 4096)):
        e = start + 2 + 12 * k
        if e + 12 > len(buf):
            break
        tag, typ, count = struct.unpack(bo + "HHI", buf[e:e + 8])
        size = TYPE_SIZES.get(typ)
        if size is None or count == 0 or size * count > MAX_ENTRY_BYTES:
            continue
        nbytes = size * count
        if nbytes <= 4:
            raw = bytes(buf[e + 8:e + 8 + nbytes])
        else:
            (voff,) = struct.unpack(bo + "I", buf[e + 8:e + 12])
            if base + voff + nbytes > len(buf):
                continue
            raw = bytes(buf[base + voff:base + voff + nbytes])
        out[tag] = Entry(tag, typ, count, _swap(raw, typ) if bo == ">" else raw)
    return out


def _pointer(entries: dict[int, Entry], tag: int) -> int | None:
    e = entries.get(tag)
    if e is None or e.type not in (LONG, 13) or e.count != 1:
        return None
    return struct.unpack("<I", e.data)[0]


def parse_tiff_block(buf, base: int = 0) -> Exif:
    """IFD0, Exif IFD and GPS IFD of the classic TIFF structure at ``buf[base:]`` (a file or
    an APP1 block). BigTIFF and other layouts give an empty Exif with a note."""
    head = bytes(buf[base:base + 8])
    bo = {b"II": "<", b"MM": ">"}.get(head[:2])
    if bo is None or len(head) < 8:
        return Exif(note="not a TIFF structure")
    (magic,) = struct.unpack(bo + "H", head[2:4])
    if magic != 42:
        return Exif(note="BigTIFF: its EXIF is not carried" if magic == 43 else
                    "not a TIFF structure")
    (off,) = struct.unpack(bo + "I", head[4:8])
    ifd0 = _read_ifd(buf, base, off, bo)
    sub = {}
    for tag in (TAG_EXIF_IFD, TAG_GPS_IFD):
        p = _pointer(ifd0, tag)
        sub[tag] = _read_ifd(buf, base, p, bo) if p is not None else {}
    xmp = ifd0.get(TAG_XMP)
    return Exif(ifd0=ifd0, exif=sub[TAG_EXIF_IFD], gps=sub[TAG_GPS_IFD],
                xmp=xmp.data if xmp is not None and xmp.type in (1, 2, 7) else None)


def read_tiff_exif(path) -> Exif:
    """The EXIF (and XMP) of a TIFF file; an empty Exif with a note when it cannot be read."""
    try:
        with open(os.fspath(path), "rb") as f:
            if os.fstat(f.fileno()).st_size < 8:
                return Exif(note="file too short")
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
                return parse_tiff_block(buf)
    except (OSError, ValueError, struct.error) as e:
        return Exif(note=f"EXIF not readable ({e})")


def jpeg_segments(data: bytes) -> list[tuple[int, bytes]]:
    """(marker, payload) of the marker segments of a JPEG before its image data (SOS)."""
    out = []
    if data[:2] != b"\xff\xd8":
        return out
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            break
        m = data[i + 1]
        if m == 0xFF:              # fill byte
            i += 1
            continue
        if m in (0xD8, 0x01) or 0xD0 <= m <= 0xD7:   # no length
            i += 2
            continue
        if m in (0xD9, 0xDA):
            break
        (n,) = struct.unpack(">H", data[i + 2:i + 4])
        if n < 2 or i + 2 + n > len(data):
            break
        out.append((m, data[i + 4:i + 2 + n]))
        i += 2 + n
    return out


@dataclass
class JpegMetadata:
    """A JPEG's APP1 Exif block (after ``Exif\\0\\0``, verbatim), its XMP packet, the
    parsed EXIF and the picture's size (its frame header)."""

    exif_block: bytes | None
    xmp: bytes | None
    exif: Exif
    size: tuple[int, int] | None = None


def read_jpeg_metadata(path) -> JpegMetadata:
    """The APP1 Exif block and XMP of a JPEG file (None for what it lacks)."""
    try:
        with open(os.fspath(path), "rb") as f:
            data = f.read()
    except OSError as e:
        return JpegMetadata(None, None, Exif(note=f"EXIF not readable ({e.strerror or e})"))
    block = xmp = None
    for m, payload in jpeg_segments(data):
        if m != 0xE1:
            continue
        if block is None and payload.startswith(EXIF_HEADER):
            block = payload[len(EXIF_HEADER):]
        elif xmp is None and payload.startswith(XMP_HEADER):
            xmp = payload[len(XMP_HEADER):]
    try:
        exif = parse_tiff_block(block) if block else Exif(note="no EXIF")
    except (ValueError, struct.error) as e:
        exif = Exif(note=f"EXIF not readable ({e})")
    exif.xmp = xmp
    return JpegMetadata(block, xmp, exif, jpeg_size(data))


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) of a JPEG from its frame header (SOFn), None when it has none."""
    for m, payload in jpeg_segments(data):
        if 0xC0 <= m <= 0xCF and m not in (0xC4, 0xC8, 0xCC) and len(payload) >= 5:
            h, w = struct.unpack(">HH", payload[1:5])
            return w, h
    return None


def scaled_rational(num: int, den: int, factor: Fraction) -> tuple[int, int]:
    """num/den x factor as a RATIONAL whose terms fit 32 bits."""
    v = (Fraction(num, den) * factor).limit_denominator(100000) if den else Fraction(0)
    while v.numerator >= 1 << 32:
        v = v.limit_denominator(max(1, v.denominator // 10))
    return v.numerator, v.denominator


def fit_block(block: bytes, width: int, height: int,
              source_size: tuple[int, int] | None = None) -> bytes:
    """An APP1 Exif block copied as it is, made true of an image of ``width`` x ``height``:
    its PixelXDimension/PixelYDimension set to them and, when the source image was another
    size (``source_size``), its FocalPlaneX/YResolution (pixels per unit on the sensor)
    scaled with the image, in place; every other byte as it was."""
    bo = {b"II": "<", b"MM": ">"}.get(block[:2])
    if bo is None or len(block) < 8:
        return block
    out = bytearray(block)
    sx = Fraction(width, source_size[0]) if source_size else Fraction(1)
    sy = Fraction(height, source_size[1]) if source_size else Fraction(1)
    try:
        (off,) = struct.unpack(bo + "I", block[4:8])
        exif_at = next((struct.unpack(bo + "I", block[e + 8:e + 12])[0]
                        for tag, typ, count, e in _raw_entries(block, off, bo)
                        if tag == TAG_EXIF_IFD and count == 1 and typ in (LONG, 13)), None)
        if exif_at is None:
            return block
        for tag, typ, count, e in _raw_entries(block, exif_at, bo):
            if count != 1:
                continue
            value = {TAG_PIXEL_X: width, TAG_PIXEL_Y: height}.get(tag)
            if value is not None and typ == SHORT and value < 65536:
                out[e + 8:e + 10] = struct.pack(bo + "H", value)
            elif value is not None and typ == LONG:
                out[e + 8:e + 12] = struct.pack(bo + "I", value)
            factor = {TAG_FOCAL_PLANE_X: sx, TAG_FOCAL_PLANE_Y: sy}.get(tag)
            if factor is not None and factor != 1 and typ == RATIONAL:
                (at,) = struct.unpack(bo + "I", block[e + 8:e + 12])
                num, den = struct.unpack(bo + "II", block[at:at + 8])
                out[at:at + 8] = struct.pack(bo + "II", *scaled_rational(num, den, factor))
    except struct.error:
        return block
    return bytes(out)


def _raw_entries(block: bytes, off: int, bo: str):
    """(tag, type, count, entry offset) of the IFD at ``off`` of a TIFF block."""
    if off < 8 or off + 2 > len(block):
        return []
    (n,) = struct.unpack(bo + "H", block[off:off + 2])
    out = []
    for k in range(min(n, 4096)):
        e = off + 2 + 12 * k
        if e + 12 > len(block):
            break
        out.append((*struct.unpack(bo + "HHI", block[e:e + 8]), e))
    return out


# --------------------------------------------------------------------------------------
# writing


def output_ifds(exif: Exif, width: int, height: int,
                source_size: tuple[int, int] | None = None) -> tuple[dict, dict, dict]:
    """(IFD0, Exif IFD, GPS IFD) entries for a new image of ``width`` x ``height`` with the
    source's EXIF: IFD0's camera tags (IFD0_KEEP), Exif-IFD tags found in IFD0 moved to the
    Exif IFD (the Exif IFD's own win), the Exif IFD without EXIF_DROP, PixelXDimension,
    PixelYDimension (and ExifVersion 0232 where the source has none), the GPS IFD as it is.
    When the source image was another size (``source_size``: a FLIR R-JPEG's picture is often
    larger than its thermal raw image) FocalPlaneX/YResolution are scaled with the image."""
    ifd0 = {t: exif.ifd0[t] for t in IFD0_KEEP if t in exif.ifd0}
    sub = {t: e for t, e in exif.ifd0.items() if t in EXIF_IFD_TAGS}
    sub.update({t: e for t, e in exif.exif.items()
                if t not in EXIF_DROP and e.type != 13})
    sub.setdefault(36864, Entry(36864, UNDEFINED, 4, b"0232"))
    if source_size:
        for tag, factor in ((TAG_FOCAL_PLANE_X, Fraction(width, source_size[0])),
                            (TAG_FOCAL_PLANE_Y, Fraction(height, source_size[1]))):
            e = sub.get(tag)
            if e is not None and e.type == RATIONAL and e.count == 1 and factor != 1:
                num, den = struct.unpack("<II", e.data)
                sub[tag] = rational_entry(tag, scaled_rational(num, den, factor))
    sub[TAG_PIXEL_X] = long_entry(TAG_PIXEL_X, width)
    sub[TAG_PIXEL_Y] = long_entry(TAG_PIXEL_Y, height)
    gps = {t: e for t, e in exif.gps.items() if e.type != 13}
    return ifd0, sub, gps


def _write_ifd(buf: bytearray, entries: dict[int, Entry]) -> dict[int, int]:
    """Appends an IFD (no next IFD) and its values to ``buf``; returns the position of each
    entry's value field."""
    if len(buf) % 2:
        buf += b"\x00"
    start = len(buf)
    ordered = [entries[t] for t in sorted(entries)]
    data_at = start + 2 + 12 * len(ordered) + 4
    head, extra, where = bytearray(struct.pack("<H", len(ordered))), bytearray(), {}
    for i, e in enumerate(ordered):
        head += struct.pack("<HHI", e.tag, e.type, e.count)
        where[e.tag] = start + 2 + 12 * i + 8
        if len(e.data) <= 4:
            head += e.data.ljust(4, b"\x00")
        else:
            head += struct.pack("<I", data_at + len(extra))
            extra += e.data
            if len(extra) % 2:
                extra += b"\x00"
    buf += head + b"\x00\x00\x00\x00" + extra
    return where


def tiff_structure(ifd0: dict[int, Entry], exif: dict[int, Entry] | None = None,
                   gps: dict[int, Entry] | None = None, pixels: bytes | None = None) -> bytes:
    """A little-endian classic TIFF: ``pixels`` (one strip, right after the header: the
    caller gives the image's other tags) and IFD0 with pointers to the Exif and GPS IFDs
    that are not empty. Without pixels, the TIFF block of an APP1 Exif segment."""
    buf = bytearray(b"II*\x00\x00\x00\x00\x00")
    ifd0 = dict(ifd0)
    if pixels is not None:
        buf += pixels
        ifd0[273] = long_entry(273, 8)
        ifd0[279] = long_entry(279, len(pixels))
    subs = [(tag, d) for tag, d in ((TAG_EXIF_IFD, exif), (TAG_GPS_IFD, gps)) if d]
    for tag, _ in subs:
        ifd0[tag] = long_entry(tag, 0)                        # set below
    if len(buf) % 2:
        buf += b"\x00"
    buf[4:8] = struct.pack("<I", len(buf))
    where = _write_ifd(buf, ifd0)
    for tag, entries in subs:
        if len(buf) % 2:
            buf += b"\x00"
        buf[where[tag]:where[tag] + 4] = struct.pack("<I", len(buf))
        _write_ifd(buf, entries)
    return bytes(buf)


def exif_block(ifd0: dict[int, Entry], exif: dict[int, Entry], gps: dict[int, Entry]) -> bytes:
    """The TIFF block of an APP1 Exif segment for these IFDs; the largest entries that are
    not camera, time, focal length or position are left out while it is too long for one
    segment."""
    keep = {271, 272, 36867, 37521, 37386, 41486, 41487, 41488, 41989, TAG_PIXEL_X,
            TAG_PIXEL_Y}
    ifd0, exif = dict(ifd0), dict(exif)
    while True:
        block = tiff_structure(ifd0, exif, gps)
        if len(block) + len(EXIF_HEADER) <= APP1_MAX:
            return block
        big = [(len(e.data), d, t) for d in (ifd0, exif) for t, e in d.items() if t not in keep]
        if not big:
            return tiff_structure({t: ifd0[t] for t in ifd0 if t in keep},
                                  {t: exif[t] for t in exif if t in keep}, gps)
        _, d, t = max(big, key=lambda x: x[0])
        del d[t]


def jpeg_with_metadata(jpeg: bytes, exif_block_bytes: bytes | None = None,
                       xmp: bytes | None = None) -> bytes:
    """``jpeg`` (an encoder's output) with its APP0 JFIF segment replaced by an APP1 Exif
    segment (and an APP1 XMP segment) right after SOI, as cameras write them; an XMP packet
    too long for one segment is left out."""
    if jpeg[:2] != b"\xff\xd8":
        raise ValueError("not a JPEG")
    rest = 2
    if jpeg[2:4] == b"\xff\xe0":                               # APP0 (JFIF)
        (n,) = struct.unpack(">H", jpeg[4:6])
        rest = 4 + n
    segs = b""
    for header, payload in ((EXIF_HEADER, exif_block_bytes), (XMP_HEADER, xmp)):
        if payload and len(header) + len(payload) <= APP1_MAX:
            segs += b"\xff\xe1" + struct.pack(">H", 2 + len(header) + len(payload)) + header \
                + payload
    return jpeg[:2] + segs + jpeg[rest:]
