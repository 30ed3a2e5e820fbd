"""Radiometric JPEGs (R-JPEG): FLIR's FFF record read and converted to °C; DJI's own format
through DJI's Thermal SDK where the user has it. No bpy.

**FLIR** (and cameras with a FLIR core that write FLIR's record: DJI Zenmuse XT2, Duo Pro R):
the JPEG's APP1 segments that start with ``FLIR\\0`` carry, after an 8-byte header (``FLIR\\0``,
a version byte, the segment's index and the index of the last segment), the pieces of one
"FFF" record. Reassembled in index order it holds (layout as ExifTool's FLIR.pm reads it):

* a 64-byte header: ``FFF\\0``, the creator, a version (100-199; it tells the byte order:
  read big-endian first, little-endian when that is not a version), the offset and number of
  32-byte directory entries (type, subtype, version, id, offset, length, ...);
* record type 1, RawData: a byte-order word (2), width, height, then at byte 32 the raw
  16-bit image, either as a PNG (16-bit grey; FLIR writes the samples little-endian into a
  big-endian format, so they are byte-swapped after decoding) or as width x height raw
  little-endian samples (ExifTool calls that "TIFF": it adds a TIFF header to extract it);
* record type 32 (0x20), CameraInfo: a byte-order word (2), then floats at fixed offsets:
  emissivity (0x20), object distance (m, 0x24), reflected apparent, atmospheric and IR window
  temperatures (K, 0x28, 0x2c, 0x30), IR window transmission (0x34), relative humidity (0x3c,
  a fraction, or a percentage when above 2), Planck R1, B, F (0x58-0x60), the atmospheric
  constants α1, α2, β1, β2, X (0x70-0x80), the camera's range (0x90-0xac), camera model, part
  and serial number, software and lens (strings at 0xd4-0x170), Planck O (int32, 0x308),
  R2 (0x30c) and the raw value range min, max (uint16, 0x310, 0x312), median and span
  (0x338, 0x33c).

Every length and offset is checked against what the file holds before anything is allocated
(a header that claims 65535 x 65535 pixels is refused from its header, and a PNG cannot claim
more pixels than its bytes can hold at deflate's largest ratio), and anything malformed is a
SurveyError that names the file.

**Conversion** (docs/radiometry.md#flir-radiometric-jpegs), on a single path, with the file's
own parameters. With S(T) = R1 / (R2 (exp(B/T) − F)) − O (T in kelvin) and τ the FLIR
atmosphere model (:func:`addon.radiometry.emissivity.atmospheric_transmission`) over the
object distance d at the file's humidity and air temperature::

    S_obj = [S − (1 − ε) τ S(T_refl) − (1 − τ) S(T_atm)] / (ε τ)
    T_obj = B / ln(R1 / (R2 (S_obj + O)) + F)

An IR window (transmission τ_w < 1) is modelled in front of the camera on that single path,
after the whole atmosphere, emitting as a grey body at its own temperature (emissivity
1 − τ_w) and reflecting nothing (FLIR's own assumption: window reflection 0)::

    S = τ_w [ε τ S(T_obj) + (1−ε) τ S(T_refl) + (1−τ) S(T_atm)] + (1−τ_w) S(T_win)

so S is first taken to (S − (1 − τ_w) S(T_win)) / τ_w; with τ_w = 1 this is the formula
above exactly. Peer libraries (Thermimage, flirimageextractor, flyr) split the air into two
halves, τ(d/2) before and after the window, which amounts to τ(d/2)² instead of τ(d) on the
path; the difference is bounded and tested (tests/test_rjpeg.py). Pixels whose signal gives
no temperature (S_obj + O ≤ 0) are NaN.

:func:`raw_to_celsius` takes a per-pixel distance array (metres) in place of the file's
single object distance: the 3D model knows each texel's real camera distance.

**DJI** R-JPEGs of the H20T, H20N, H30T, M30T, M3T, M2EA (APP3 raw data with DJI's own
parameters, EXIF Make "DJI") are converted only by DJI's Thermal SDK (``dji_irp``), which
cannot be shipped with the extension: :func:`read_dji_with_sdk` runs the user's copy.
"""

from __future__ import annotations

import math
import os
import shutil
import struct
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import SurveyError
from ..images.size import MAX_PIXELS
from .emissivity import atmospheric_transmission
from .interpretation import EXPORT_HINT, ZERO_C, Interpretation

# JPEG markers
_SOI = 0xD8
_EOI = 0xD9
_SOS = 0xDA
_APP1 = 0xE1
_APP3 = 0xE3
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_STANDALONE = {0x01} | set(range(0xD0, 0xD8))

FLIR_MAGIC = b"FLIR\x00"
FLIR_HEADER = 8                 # "FLIR\0", version, segment index, last segment index
FFF_HEADER = 0x40
FFF_ENTRY = 0x20
REC_RAW_DATA = 0x01
REC_CAMERA_INFO = 0x20
RAW_DATA_HEADER = 0x20          # the raw image starts 32 bytes into the RawData record
CAMERA_INFO_MIN = 0x310         # up to and including Planck R2 (0x30c)
#: deflate never packs more than ~1032 bytes into one: a PNG that claims more pixels than
#: that many times its size is damaged (and decoding it would allocate what it claims).
DEFLATE_MAX_RATIO = 1100
_PNG_SIG = b"\x89PNG\r\n\x1a\n"

PLAUSIBLE_K = (100.0, 2000.0)   # parameter temperatures (reflected, atmosphere, window)
DJI_TIMEOUT_S = 120.0

FIX = ("The file is damaged or was rewritten by a program that dropped part of its FLIR "
       "record: copy the camera's original again, or export a radiometric TIFF with FLIR "
       "Tools / FLIR Thermal Studio.")
DJI_SDK_HINT = ("Download DJI's Thermal SDK (dji_thermal_sdk, free from DJI; its licence does "
                "not let it ship with this extension), unpack it, and give its folder: "
                "`--dji-sdk DIR` in the batch, or the DJI Thermal SDK folder in the add-on's "
                "preferences. Its `dji_irp -a measure --measurefmt float32` is then run on "
                "each image (or run it yourself and save the float32 °C rasters as TIFFs).")


# --------------------------------------------------------------------------------------
# parameters


@dataclass(frozen=True)
class FlirParameters:
    """The constants of one FLIR record, in the units named (temperatures in °C)."""

    planck_r1: float
    planck_b: float
    planck_f: float
    planck_o: float
    planck_r2: float
    emissivity: float
    object_distance_m: float
    reflected_C: float
    atmosphere_C: float
    window_C: float
    window_transmission: float
    humidity_percent: float
    alpha1: float
    alpha2: float
    beta1: float
    beta2: float
    x: float
    camera_model: str = ""
    camera_part: str = ""
    camera_serial: str = ""
    camera_software: str = ""
    lens_model: str = ""
    camera_range_C: tuple[float, float] | None = None
    raw_value_range_min: int | None = None
    raw_value_range_max: int | None = None
    raw_value_median: int | None = None
    raw_value_range: int | None = None

    def with_(self, **changes) -> "FlirParameters":
        """A copy with some parameters changed (e.g. ``emissivity=0.9``)."""
        return replace(self, **changes)


@dataclass
class FlirImage:
    """A FLIR R-JPEG's raw thermal image and its constants."""

    path: str
    raw: np.ndarray                 # uint16 (H, W): the camera's counts
    raw_format: str                 # "PNG" or "raw" (ExifTool's "TIFF")
    params: FlirParameters
    make: str = ""                  # EXIF Make / Model of the JPEG
    model: str = ""
    jpeg_size: tuple[int, int] | None = None  # (W, H) of the JPEG picture itself
    swapped: bool = False           # PNG samples byte-swapped (FLIR's usual order)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the raw thermal image."""
        return int(self.raw.shape[1]), int(self.raw.shape[0])

    @property
    def camera(self) -> str:
        """The camera, for messages: 'FLIR E40 (serial 49033333)', 'DJI FLIR'."""
        return camera_name(self.params, self.make, self.model)

    def celsius(self, distance_m=None) -> np.ndarray:
        """float64 (H, W) °C (:func:`raw_to_celsius`; ``distance_m``: per-pixel metres)."""
        return raw_to_celsius(self.raw, self.params, distance_m)


def camera_name(params: FlirParameters | None, make: str = "", model: str = "") -> str:
    """The camera model from the FLIR record, else EXIF Make and Model; and the serial."""
    name = params.camera_model.strip() if params is not None else ""
    if not name or name == "*":
        exif = " ".join(s for s in (make.strip(), model.strip()) if s and s != "*")
        if exif and model.strip() and model.strip().lower().startswith(make.strip().lower()[:4]):
            exif = model.strip()
        name = exif or name or "unnamed camera"
    serial = params.camera_serial.strip() if params is not None else ""
    if serial and serial != "*":
        name += f" (serial {serial})"
    return name


def planck_signal(t_kelvin, params: FlirParameters):
    """S(T) = R1 / (R2 (exp(B/T) − F)) − O: the raw counts of a black body at T (K)."""
    t = np.asarray(t_kelvin, dtype=np.float64)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        s = params.planck_r1 / (params.planck_r2 * (np.exp(params.planck_b / t)
                                                    - params.planck_f)) - params.planck_o
    return s if s.ndim else s[()]


def signal_kelvin(signal, params: FlirParameters):
    """T = B / ln(R1 / (R2 (S + O)) + F) (K), NaN where S gives no temperature."""
    s = np.asarray(signal, dtype=np.float64)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        arg = params.planck_r1 / (params.planck_r2 * (s + params.planck_o)) + params.planck_f
        t = params.planck_b / np.log(arg)
        t = np.where(np.isfinite(t) & (arg > 1.0), t, np.nan)
    return t if t.ndim else t[()]


def _distance(distance_m, params: FlirParameters):
    if distance_m is None:
        return params.object_distance_m
    d = np.asarray(distance_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        if (d < 0).any():
            raise SurveyError("a camera-to-surface distance is negative.",
                              hint="Distances are metres from the camera, >= 0 (NaN where "
                                   "unknown).")
    return d


def transmission(params: FlirParameters, distance_m=None):
    """τ of the air over ``distance_m`` (default the file's object distance; per-pixel
    arrays allowed) with the file's humidity, air temperature and constants; NaN stays
    NaN."""
    d = np.asarray(_distance(distance_m, params), dtype=np.float64)
    unknown = np.isnan(d)
    tau = atmospheric_transmission(np.where(unknown, 0.0, d), params.humidity_percent,
                                   params.atmosphere_C, X=params.x, a1=params.alpha1,
                                   a2=params.alpha2, b1=params.beta1, b2=params.beta2)
    tau = np.where(unknown, np.nan, tau)
    return tau if tau.ndim else float(tau)


def raw_to_celsius(raw, params: FlirParameters, distance_m=None, tau=None) -> np.ndarray:
    """°C (float64) of raw counts on FLIR's single path (module docstring): the file's
    emissivity, reflected and atmospheric temperature, humidity and IR window, over
    ``distance_m`` — the file's object distance when None, else metres per pixel (an array
    broadcast against ``raw``; NaN gives NaN). ``tau``: an atmospheric transmission to use
    instead of FLIR's model (a measured one; scalar or per pixel). NaN where the counts give
    no temperature."""
    p = params
    s = np.asarray(raw, dtype=np.float64)
    tau = transmission(p, distance_m) if tau is None else np.asarray(tau, dtype=np.float64)
    s_refl = planck_signal(p.reflected_C + ZERO_C, p)
    s_atm = planck_signal(p.atmosphere_C + ZERO_C, p)
    tw = p.window_transmission
    if tw != 1.0:
        s = (s - (1.0 - tw) * planck_signal(p.window_C + ZERO_C, p)) / tw
    eps = p.emissivity
    with np.errstate(divide="ignore", invalid="ignore"):
        s_obj = (s - (1.0 - eps) * tau * s_refl - (1.0 - tau) * s_atm) / (eps * tau)
    out = signal_kelvin(s_obj, p) - ZERO_C
    return np.asarray(out, dtype=np.float64)


def celsius_to_raw(t_celsius, params: FlirParameters, distance_m=None) -> np.ndarray:
    """The raw counts (float64) the camera records for an object at ``t_celsius``: the
    forward model of :func:`raw_to_celsius` (Thermimage's temp2raw with atmosphere and
    window)."""
    p = params
    tau = transmission(p, distance_m)
    s = (p.emissivity * tau * planck_signal(np.asarray(t_celsius, np.float64) + ZERO_C, p)
         + (1.0 - p.emissivity) * tau * planck_signal(p.reflected_C + ZERO_C, p)
         + (1.0 - tau) * planck_signal(p.atmosphere_C + ZERO_C, p))
    tw = p.window_transmission
    if tw != 1.0:
        s = tw * s + (1.0 - tw) * planck_signal(p.window_C + ZERO_C, p)
    return np.asarray(s, dtype=np.float64)


CONVERSION = ("FLIR single path: S_obj = [S − (1−ε)·τ·S(T_refl) − (1−τ)·S(T_atm)]"
              "/(ε·τ), T = B/ln(R1/(R2·(S_obj+O))+F); an IR window (transmission < 1) in "
              "front of the camera, after the air, emitting at its temperature with emissivity "
              "1 − transmission, reflecting nothing")


def parameters_dict(params: FlirParameters, distance_m: float | None = None) -> dict:
    """The parameters used, for report.json: names carry their units (_C °C, _m metres,
    _percent %, _K kelvin); ``atmospheric_transmission`` is τ at ``distance_m`` (default the
    object distance)."""
    p = params
    d = p.object_distance_m if distance_m is None else float(distance_m)
    rng = None if p.raw_value_range_min is None else [p.raw_value_range_min,
                                                      p.raw_value_range_max]
    return {
        "conversion": CONVERSION,
        "camera_model": p.camera_model or None, "camera_serial": p.camera_serial or None,
        "camera_part_number": p.camera_part or None,
        "camera_software": p.camera_software or None, "lens_model": p.lens_model or None,
        "planck_R1": p.planck_r1, "planck_B_K": p.planck_b, "planck_F": p.planck_f,
        "planck_O": p.planck_o, "planck_R2": p.planck_r2,
        "emissivity": p.emissivity,
        "object_distance_m": p.object_distance_m,
        "reflected_temperature_C": p.reflected_C,
        "atmospheric_temperature_C": p.atmosphere_C,
        "ir_window_temperature_C": p.window_C,
        "ir_window_transmission": p.window_transmission,
        "ir_window_modelled": p.window_transmission != 1.0,
        "relative_humidity_percent": p.humidity_percent,
        "atmospheric_trans_alpha1_per_sqrt_m": p.alpha1,
        "atmospheric_trans_alpha2_per_sqrt_m": p.alpha2,
        "atmospheric_trans_beta1_per_sqrt_m_sqrt_g_m3": p.beta1,
        "atmospheric_trans_beta2_per_sqrt_m_sqrt_g_m3": p.beta2,
        "atmospheric_trans_X": p.x,
        "distance_m": d,
        "atmospheric_transmission": float(transmission(p, d)),
        "camera_range_C": list(p.camera_range_C) if p.camera_range_C else None,
        "raw_value_range": rng,
        "raw_value_median": p.raw_value_median,
        "raw_value_span": p.raw_value_range,
    }


def parameters_text(params: FlirParameters) -> str:
    """'R1 14866.5, B 1395.7, ...': the parameters in one clause, for messages."""
    p = params
    text = (f"Planck R1 {p.planck_r1:g}, B {p.planck_b:g}, F {p.planck_f:g}, O {p.planck_o:g}, "
            f"R2 {p.planck_r2:g}; emissivity {p.emissivity:g}, distance "
            f"{p.object_distance_m:g} m, reflected {p.reflected_C:g} °C, atmosphere "
            f"{p.atmosphere_C:g} °C at {p.humidity_percent:g} % RH (τ "
            f"{float(transmission(p)):.4f})")
    if p.window_transmission != 1.0:
        text += (f", IR window {p.window_C:g} °C with transmission "
                 f"{p.window_transmission:g}")
    else:
        text += ", no IR window (transmission 1)"
    return text


# --------------------------------------------------------------------------------------
# the JPEG


@dataclass
class _Scan:
    """What the JPEG's header segments hold (before the first scan)."""

    size: int                                   # file size, bytes
    flir: list = field(default_factory=list)    # (index, last, payload, file offset)
    flir_problem: str | None = None             # a FLIR segment that is not whole
    exif: bytes | None = None
    app3_bytes: int = 0
    app3_segments: int = 0
    frame: tuple[int, int] | None = None        # (W, H) of the JPEG picture
    problem: str | None = None                  # where the segment structure broke


def _scan(fh, size: int) -> _Scan:
    """Walks the segments from SOI to SOS (or the end): reads FLIR and Exif APP1 payloads,
    counts APP3 bytes; every length is checked against the file size first."""
    sc = _Scan(size=size)
    pos = 2
    while True:
        fh.seek(pos)
        two = fh.read(2)
        if len(two) < 2:
            sc.problem = f"the file ends at byte {pos} before the picture's data"
            return sc
        if two[0] != 0xFF:
            sc.problem = f"no JPEG marker at byte {pos}"
            return sc
        marker = two[1]
        if marker == 0xFF:                  # fill byte
            pos += 1
            continue
        if marker in _STANDALONE:
            pos += 2
            continue
        if marker in (_SOS, _EOI, _SOI):
            return sc
        head = fh.read(2)
        if len(head) < 2:
            sc.problem = f"segment 0x{marker:02X} at byte {pos} is cut off"
            return sc
        length = struct.unpack(">H", head)[0]
        start, end = pos + 4, pos + 2 + length
        if length < 2 or end > size:
            sc.problem = (f"segment 0x{marker:02X} at byte {pos} claims {length} bytes, "
                          f"past the end of the file ({size} bytes)")
            if marker == _APP1 and fh.read(5) == FLIR_MAGIC:
                sc.flir_problem = sc.problem
            return sc
        n = length - 2
        if marker == _APP1:
            peek = fh.read(min(n, 6))
            if peek.startswith(FLIR_MAGIC):
                fh.seek(start)
                payload = fh.read(n)
                if len(payload) < FLIR_HEADER:
                    sc.flir_problem = (f"the FLIR segment at byte {pos} has {len(payload)} "
                                       f"bytes, less than its {FLIR_HEADER}-byte header")
                else:
                    sc.flir.append((payload[6], payload[7], payload[FLIR_HEADER:], pos))
            elif peek.startswith(b"Exif\x00") and sc.exif is None:
                fh.seek(start)
                sc.exif = fh.read(n)
        elif marker == _APP3:
            sc.app3_bytes += n
            sc.app3_segments += 1
        elif marker in _SOF and n >= 5:
            fh.seek(start)
            f = fh.read(5)
            h, w = struct.unpack(">HH", f[1:5])
            sc.frame = (w, h)
        pos = end


def _exif_make_model(exif: bytes | None) -> tuple[str, str]:
    """EXIF IFD0 Make and Model (tags 271, 272), '' where absent or unreadable."""
    if not exif or len(exif) < 14:
        return "", ""
    t = exif[6:]
    order = {b"II": "<", b"MM": ">"}.get(t[:2])
    if order is None:
        return "", ""
    try:
        (ifd,) = struct.unpack_from(order + "I", t, 4)
        if ifd + 2 > len(t):
            return "", ""
        (n,) = struct.unpack_from(order + "H", t, ifd)
        out = {}
        for i in range(min(n, 512)):
            e = ifd + 2 + 12 * i
            if e + 12 > len(t):
                break
            tag, typ, count = struct.unpack_from(order + "HHI", t, e)
            if tag not in (271, 272) or typ != 2:
                continue
            if count <= 4:
                raw = t[e + 8:e + 8 + count]
            else:
                (off,) = struct.unpack_from(order + "I", t, e + 8)
                if off + count > len(t):
                    continue
                raw = t[off:off + count]
            out[tag] = raw.split(b"\x00")[0].decode("latin-1").strip()
        return out.get(271, ""), out.get(272, "")
    except struct.error:
        return "", ""


@dataclass
class JpegKind:
    """What kind of radiometric JPEG a file is (:func:`probe`)."""

    kind: str | None            # "flir", "dji" or None (not a radiometric JPEG)
    make: str = ""
    model: str = ""
    frame: tuple[int, int] | None = None
    scan: _Scan | None = None


def probe(path) -> JpegKind:
    """Reads the JPEG's header segments only: "flir" when it has FLIR APP1 segments, "dji"
    for DJI's own R-JPEG (APP3 data and EXIF Make DJI, no FLIR record), else None (also
    for files that are not JPEGs or cannot be read: the caller's own reading says why)."""
    path = os.fspath(path)
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as fh:
            if fh.read(2) != b"\xff\xd8":
                return JpegKind(None)
            sc = _scan(fh, size)
    except OSError:
        return JpegKind(None)
    make, model = _exif_make_model(sc.exif)
    if sc.flir or sc.flir_problem:
        return JpegKind("flir", make, model, sc.frame, sc)
    if sc.app3_bytes and "dji" in make.lower():
        return JpegKind("dji", make, model, sc.frame, sc)
    return JpegKind(None, make, model, sc.frame, sc)


def _assemble(sc: _Scan, path: str) -> bytes:
    """The FFF record from the FLIR segments in index order; SurveyError when one is
    missing, repeated or the segments disagree on how many there are."""
    if sc.flir_problem:
        raise SurveyError(f"its FLIR radiometric record is damaged: {sc.flir_problem}.", path,
                          hint=FIX)
    lasts = sorted({last for _, last, _, _ in sc.flir})
    if len(lasts) != 1:
        raise SurveyError(f"its FLIR segments disagree on how many there are (last index "
                          f"{', '.join(map(str, lasts))}).", path, hint=FIX)
    last = lasts[0]
    parts: dict[int, bytes] = {}
    for idx, _, payload, pos in sc.flir:
        if idx > last:
            raise SurveyError(f"its FLIR segment at byte {pos} is number {idx} of "
                              f"{last + 1}.", path, hint=FIX)
        if idx in parts:
            raise SurveyError(f"its FLIR record has segment {idx} twice (again at byte "
                              f"{pos}).", path, hint=FIX)
        parts[idx] = payload
    missing = [i for i in range(last + 1) if i not in parts]
    if missing:
        raise SurveyError(f"its FLIR record is split into {last + 1} segments but "
                          f"{len(missing)} are missing (number {', '.join(map(str, missing[:5]))}"
                          f"{' ...' if len(missing) > 5 else ''}): the file was cut or "
                          f"rewritten.", path, hint=FIX)
    return b"".join(parts[i] for i in range(last + 1))


# --------------------------------------------------------------------------------------
# the FFF record


def _fff_directory(fff: bytes, path: str) -> tuple[str, dict[int, tuple[int, int]]]:
    """(byte order, {record type: (offset, length)} of the first record of each type)."""
    if len(fff) < FFF_HEADER or fff[:4] not in (b"FFF\x00", b"AFF\x00"):
        raise SurveyError("its FLIR segments do not hold an FFF record "
                          f"(starts {fff[:4]!r}, {len(fff)} bytes).", path, hint=FIX)
    for order in (">", "<"):
        version = struct.unpack_from(order + "I", fff, 0x14)[0]
        if 100 <= version < 200:
            break
    else:
        raise SurveyError("its FLIR FFF record has an unknown version "
                          f"({struct.unpack_from('>I', fff, 0x14)[0]}).", path, hint=FIX)
    dir_off, n = struct.unpack_from(order + "II", fff, 0x18)
    if dir_off > len(fff) or n > (len(fff) - dir_off) // FFF_ENTRY:
        raise SurveyError(f"its FLIR FFF directory ({n} entries at byte {dir_off}) lies past "
                          f"the end of the record ({len(fff)} bytes).", path, hint=FIX)
    records: dict[int, tuple[int, int]] = {}
    for i in range(n):
        e = dir_off + i * FFF_ENTRY
        rtype = struct.unpack_from(order + "H", fff, e)[0]
        if rtype == 0 or rtype in records:
            continue
        off, length = struct.unpack_from(order + "II", fff, e + 0x0C)
        if rtype in (REC_RAW_DATA, REC_CAMERA_INFO) and (off > len(fff)
                                                        or length > len(fff) - off):
            name = "RawData" if rtype == REC_RAW_DATA else "CameraInfo"
            raise SurveyError(f"its FLIR {name} record ({length} bytes at byte {off}) lies "
                              f"past the end of the FFF record ({len(fff)} bytes).", path,
                              hint=FIX)
        records[rtype] = (off, length)
    for rtype, name in ((REC_RAW_DATA, "RawData (the raw thermal image)"),
                        (REC_CAMERA_INFO, "CameraInfo (the Planck constants)")):
        if rtype not in records:
            raise SurveyError(f"its FLIR record has no {name}.", path, hint=FIX)
    return order, records


def _record_order(rec: bytes, order: str) -> str:
    """A record's byte order: its first int16u reads 2 (ExifTool: toggle when >= 0x100)."""
    if len(rec) >= 2 and struct.unpack_from(order + "H", rec, 0)[0] >= 0x100:
        return "<" if order == ">" else ">"
    return order


def _f32_clean(v: float) -> float:
    """A float32's shortest decimal (0.949999988 -> 0.95)."""
    return float(str(np.float32(v)))


def _string(rec: bytes, off: int, n: int) -> str:
    if off + n > len(rec):
        return ""
    return rec[off:off + n].split(b"\x00")[0].decode("latin-1", errors="replace").strip()


def _camera_info(rec: bytes, order: str, path: str) -> FlirParameters:
    if len(rec) < CAMERA_INFO_MIN:
        raise SurveyError(f"its FLIR CameraInfo record has {len(rec)} bytes, too few for the "
                          f"Planck constants (which end at byte {CAMERA_INFO_MIN}).", path,
                          hint=FIX)
    o = _record_order(rec, order)

    def f(off):
        return _f32_clean(struct.unpack_from(o + "f", rec, off)[0])

    def u16(off):
        return struct.unpack_from(o + "H", rec, off)[0] if off + 2 <= len(rec) else None

    def kelvin_c(name, off):
        k = f(off)
        if not (math.isfinite(k) and PLAUSIBLE_K[0] <= k <= PLAUSIBLE_K[1]):
            raise SurveyError(f"its FLIR {name} is {k!r} K, not a temperature.", path,
                              hint=FIX)
        return round(k - ZERO_C, 6)

    r1, b, fF, r2 = f(0x58), f(0x5C), f(0x60), f(0x30C)
    planck_o = float(struct.unpack_from(o + "i", rec, 0x308)[0])
    if not all(math.isfinite(v) for v in (r1, b, fF, r2)) or r1 <= 0 or b <= 0 or r2 <= 0:
        raise SurveyError(f"its FLIR record carries no usable Planck calibration (R1 {r1:g}, "
                          f"B {b:g}, F {fF:g}, O {planck_o:g}, R2 {r2:g}).", path,
                          hint="Without the camera's Planck constants its counts cannot be "
                               "converted: export radiometric TIFFs with the camera maker's "
                               "software, or give --scale/--offset for the raw counts.")
    eps, dist, tw = f(0x20), f(0x24), f(0x34)
    if not (math.isfinite(eps) and 0.0 < eps <= 1.0):
        raise SurveyError(f"its FLIR emissivity is {eps!r} (must be in (0, 1]).", path, hint=FIX)
    if not (math.isfinite(dist) and 0.0 <= dist <= 1e5):
        raise SurveyError(f"its FLIR object distance is {dist!r} m.", path, hint=FIX)
    if not (math.isfinite(tw) and 0.0 < tw <= 1.0):
        raise SurveyError(f"its FLIR IR window transmission is {tw!r} (must be in (0, 1]).",
                          path, hint=FIX)
    rh = f(0x3C)
    if math.isfinite(rh) and rh > 2.0:          # some files hold per cent (ExifTool)
        rh = rh / 100.0
    if not (math.isfinite(rh) and 0.0 <= rh <= 1.0):
        raise SurveyError(f"its FLIR relative humidity is {f(0x3C)!r}.", path, hint=FIX)
    consts = [f(off) for off in (0x70, 0x74, 0x78, 0x7C, 0x80)]
    if not all(math.isfinite(v) for v in consts):
        raise SurveyError(f"its FLIR atmospheric constants are not numbers ({consts}).", path,
                          hint=FIX)
    lo_k, hi_k = f(0x94), f(0x90)
    cam_range = ((round(lo_k - ZERO_C, 6), round(hi_k - ZERO_C, 6))
                 if all(math.isfinite(v) and 0 < v < 1e4 for v in (lo_k, hi_k)) else None)
    return FlirParameters(
        planck_r1=r1, planck_b=b, planck_f=fF, planck_o=planck_o, planck_r2=r2,
        emissivity=eps, object_distance_m=dist,
        reflected_C=kelvin_c("reflected apparent temperature", 0x28),
        atmosphere_C=kelvin_c("atmospheric temperature", 0x2C),
        window_C=kelvin_c("IR window temperature", 0x30),
        window_transmission=tw, humidity_percent=round(rh * 100.0, 6),
        alpha1=consts[0], alpha2=consts[1], beta1=consts[2], beta2=consts[3], x=consts[4],
        camera_model=_string(rec, 0xD4, 32), camera_part=_string(rec, 0xF4, 16),
        camera_serial=_string(rec, 0x104, 16), camera_software=_string(rec, 0x114, 16),
        lens_model=_string(rec, 0x170, 32), camera_range_C=cam_range,
        raw_value_range_min=u16(0x310), raw_value_range_max=u16(0x312),
        raw_value_median=u16(0x338), raw_value_range=u16(0x33C))


def _png_header(png: bytes, path: str) -> tuple[int, int, int, int]:
    """(width, height, bit depth, colour type) from the PNG's IHDR."""
    if len(png) < 33 or png[12:16] != b"IHDR":
        raise SurveyError("its FLIR raw thermal PNG has no header (IHDR).", path, hint=FIX)
    w, h, depth, colour = struct.unpack(">IIBB", png[16:26])
    return w, h, depth, colour


def _roughness(img: np.ndarray) -> float:
    """Mean |difference| of horizontally neighbouring samples (on at most ~64 rows)."""
    rows = img[:: max(1, img.shape[0] // 64)].astype(np.int32)
    return float(np.abs(np.diff(rows, axis=1)).mean()) if img.shape[1] > 1 else 0.0


def _raw_image(rec: bytes, order: str, params: FlirParameters, path: str):
    """(uint16 (H, W), "PNG"/"raw", swapped) from the RawData record."""
    if len(rec) < RAW_DATA_HEADER:
        raise SurveyError(f"its FLIR RawData record has {len(rec)} bytes, less than its "
                          f"{RAW_DATA_HEADER}-byte header.", path, hint=FIX)
    o = _record_order(rec, order)
    w, h = struct.unpack_from(o + "HH", rec, 2)
    data = memoryview(rec)[RAW_DATA_HEADER:]
    if w == 0 or h == 0 or w * h > MAX_PIXELS:
        raise SurveyError(f"its FLIR raw thermal image claims {w} x {h} pixels.", path, hint=FIX)
    if bytes(data[:8]) == _PNG_SIG:
        pw, ph, depth, colour = _png_header(bytes(data[:33]), path)
        if (pw, ph) != (w, h):
            raise SurveyError(f"its FLIR raw thermal PNG is {pw} x {ph} pixels but its record "
                              f"says {w} x {h}.", path, hint=FIX)
        if depth != 16 or colour != 0:
            raise SurveyError(f"its FLIR raw thermal PNG is not 16-bit grey (bit depth {depth}, "
                              f"colour type {colour}).", path, hint=FIX)
        if h * (2 * w + 1) > DEFLATE_MAX_RATIO * len(data):
            raise SurveyError(f"its FLIR raw thermal PNG claims {w} x {h} pixels in "
                              f"{len(data)} bytes, more than compression can hold.", path,
                              hint=FIX)
        import cv2
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.shape != (h, w) or img.dtype != np.uint16:
            raise SurveyError("its FLIR raw thermal PNG cannot be decoded (cut or damaged).",
                              path, hint=FIX)
        swapped = img.byteswap()
        # FLIR writes little-endian samples into PNG's big-endian ones: swap when the record
        # is little-endian (every camera seen), not when it is big-endian; and whichever
        # order is far smoother wins (a wrong order turns low-byte steps into jumps of 256)
        swap = o == "<"
        r_png, r_swapped = _roughness(img), _roughness(swapped)
        if swap and r_png * 8 < r_swapped:
            swap = False
        elif not swap and r_swapped * 8 < r_png:
            swap = True
        return (swapped if swap else img), "PNG", swap
    if len(data) != 2 * w * h:
        raise SurveyError(f"its FLIR raw thermal image should hold {w} x {h} 16-bit samples "
                          f"({2 * w * h} bytes) but has {len(data)} bytes.", path, hint=FIX)
    img = np.frombuffer(data, dtype=np.dtype(o + "u2")).reshape(h, w)
    return img.astype(np.uint16), "raw", False


def read_flir(path) -> FlirImage:
    """The raw thermal image and constants of a FLIR R-JPEG; SurveyError naming the file
    when it is not one or its record is damaged."""
    path = os.fspath(path)
    kind = probe(path)
    if kind.kind != "flir":
        if not os.path.isfile(path):
            raise SurveyError("the image does not exist.", path,
                              hint="Check the image folder and the file name.")
        raise SurveyError("this is not a FLIR radiometric JPEG (no FLIR APP1 record).", path,
                          hint=EXPORT_HINT)
    fff = _assemble(kind.scan, path)
    kind.scan.flir = []                                  # the pieces are in fff now
    order, records = _fff_directory(fff, path)
    off, n = records[REC_CAMERA_INFO]
    params = _camera_info(fff[off:off + n], order, path)
    off, n = records[REC_RAW_DATA]
    raw, fmt, swapped = _raw_image(fff[off:off + n], order, params, path)
    return FlirImage(path=path, raw=raw, raw_format=fmt, params=params, make=kind.make,
                     model=kind.model, jpeg_size=kind.frame, swapped=swapped)


# --------------------------------------------------------------------------------------
# DJI


def dji_refusal(path: str, model: str) -> SurveyError:
    """The message for a DJI R-JPEG when no Thermal SDK folder was given."""
    return SurveyError(
        f"this is a DJI {model or 'thermal camera'} radiometric JPEG: its temperatures are in "
        f"DJI's own format (raw data in APP3 segments with DJI's parameters), which only DJI's "
        f"Thermal SDK (dji_thermal_sdk, its dji_irp tool) converts.", path, hint=DJI_SDK_HINT)


def _platform_dirs() -> list[tuple[str, str]]:
    """(platform folder, executable name) of dji_irp in DJI's SDK for this machine."""
    if sys.platform.startswith("win"):
        return [("windows/release_x64", "dji_irp.exe"), ("windows/release_x86", "dji_irp.exe")]
    if sys.platform.startswith("linux"):
        return [("linux/release_x64", "dji_irp"), ("linux/release_x86", "dji_irp")]
    return []


def find_dji_irp(sdk_dir) -> str:
    """The dji_irp executable of the DJI Thermal SDK at ``sdk_dir``: the SDK's folder (its
    ``utility/bin/<platform>/release_x64/``), a folder one level above it (the unpacked
    archive), the bin folder itself, or the executable. SurveyError naming the folder
    otherwise."""
    sdk_dir = os.fspath(sdk_dir)
    dirs = _platform_dirs()
    if not dirs:
        raise SurveyError(f"DJI's Thermal SDK has no dji_irp for this system ({sys.platform}); "
                          f"it is made for Windows and Linux.", sdk_dir,
                          hint="Convert the DJI images on a Windows or Linux computer "
                               "(`dji_irp -a measure --measurefmt float32`) and give the "
                               "float32 °C rasters as TIFFs.")
    if os.path.isfile(sdk_dir):
        return os.path.abspath(sdk_dir)
    if not os.path.isdir(sdk_dir):
        raise SurveyError("the DJI Thermal SDK folder does not exist.", sdk_dir,
                          hint=DJI_SDK_HINT)
    roots = [sdk_dir]
    try:
        roots += sorted(os.path.join(sdk_dir, e) for e in os.listdir(sdk_dir)
                        if os.path.isdir(os.path.join(sdk_dir, e)))
    except OSError:
        pass
    names = {exe for _, exe in dirs}
    for root in roots:
        for sub, exe in dirs:
            cand = os.path.join(root, "utility", "bin", *sub.split("/"), exe)
            if os.path.isfile(cand):
                return os.path.abspath(cand)
    for name in names:
        cand = os.path.join(sdk_dir, name)
        if os.path.isfile(cand):
            return os.path.abspath(cand)
    sub, exe = dirs[0]
    raise SurveyError(f"no {exe} in this folder: DJI's Thermal SDK keeps it in "
                      f"utility/bin/{sub}/.", sdk_dir,
                      hint="Give the folder the SDK archive unpacked into "
                           "(dji_thermal_sdk_v1.x_...), or the folder holding dji_irp.")


def read_dji_with_sdk(path, sdk_dir, size: tuple[int, int] | None = None,
                      timeout_s: float = DJI_TIMEOUT_S) -> np.ndarray:
    """float32 (H, W) °C of a DJI R-JPEG from DJI's Thermal SDK: runs ``dji_irp -s IN -a
    measure -o OUT.raw --measurefmt float32`` in a temporary folder (removed after) and reads
    the headerless little-endian float32 raster of ``size`` (W, H; default the JPEG's own).
    The SDK uses the file's own emissivity, distance, humidity and reflected temperature.
    SurveyError naming the image for a missing SDK, a failure, a timeout or a raster of the
    wrong size."""
    path = os.path.abspath(os.fspath(path))
    exe = find_dji_irp(sdk_dir)
    if size is None:
        kind = probe(path)
        size = kind.frame
        if size is None:
            raise SurveyError("the JPEG has no picture size (SOF segment).", path, hint=FIX)
    w, h = int(size[0]), int(size[1])
    if w <= 0 or h <= 0 or w * h > MAX_PIXELS:
        raise SurveyError(f"the JPEG claims {w} x {h} pixels.", path, hint=FIX)
    exe_dir = os.path.dirname(exe)
    env = dict(os.environ)
    if not sys.platform.startswith("win"):
        libs = [exe_dir]
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(exe_dir))))
        core = os.path.join(root, "tsdk-core", "lib", *os.path.relpath(
            exe_dir, os.path.join(root, "utility", "bin")).split(os.sep))
        if os.path.isdir(core):
            libs.append(core)
        if env.get("LD_LIBRARY_PATH"):
            libs.append(env["LD_LIBRARY_PATH"])
        env["LD_LIBRARY_PATH"] = os.pathsep.join(libs)
    tmp = tempfile.mkdtemp(prefix="thermal3d-dji-")
    try:
        out = os.path.join(tmp, "measure.raw")
        cmd = [exe, "-s", path, "-a", "measure", "-o", out, "--measurefmt", "float32"]
        try:
            run = subprocess.run(cmd, cwd=exe_dir, env=env, stdin=subprocess.DEVNULL,
                                 capture_output=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise SurveyError(f"DJI's dji_irp did not finish within {timeout_s:g} s.", path,
                              hint="Check the SDK runs on its own (dji_irp -h) and that the "
                                   "image is a DJI R-JPEG.") from None
        except OSError as e:
            raise SurveyError(f"DJI's dji_irp cannot be run ({e.strerror or e}).", path,
                              hint=f"Check {exe} is the SDK's executable and may be run "
                                   f"(chmod +x on Linux).") from None
        said = (run.stdout + run.stderr).decode("utf-8", errors="replace").strip()
        said = " ".join(said.split())[-300:]
        if run.returncode != 0:
            raise SurveyError(f"DJI's dji_irp failed (exit status {run.returncode}): "
                              f"{said or 'it printed nothing'}.", path,
                              hint="The SDK converts the H20T, H20N, H30T, M30T, M3T, M2EA "
                                   "and other DJI R-JPEGs; check the image is the camera's "
                                   "original.")
        expect = 4 * w * h
        got = os.path.getsize(out) if os.path.isfile(out) else None
        if got != expect:
            wrote = "no raster" if got is None else f"{got} bytes"
            raise SurveyError(f"DJI's dji_irp wrote {wrote}, not the {w} x {h} float32 raster "
                              f"({expect} bytes) expected.",
                              path, hint=f"It said: {said or 'nothing'}.")
        return np.fromfile(out, dtype="<f4").reshape(h, w).astype(np.float32)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# --------------------------------------------------------------------------------------
# read_radiometric's hook


@dataclass(frozen=True)
class JpegInterpretation(Interpretation):
    """How an R-JPEG became °C: not linear. ``scale`` 1 and ``offset`` 0 apply to the
    converted °C raster; :meth:`to_celsius` converts raw counts (FLIR) or passes °C (DJI
    SDK); ``parameters`` is :func:`parameters_dict` (FLIR) or the SDK used (DJI)."""

    label: str = ""
    parameters: dict | None = None
    flir: FlirParameters | None = None

    def to_celsius(self, raw: np.ndarray) -> np.ndarray:
        if self.flir is not None:
            return raw_to_celsius(raw, self.flir)
        return super().to_celsius(raw)

    def describe(self) -> str:
        return f"{self.units} ({self.label}), from the {self.source}: {self.detail}."


def _check_size(shape, expected_size, path, what: str, note: str = "") -> None:
    h, w = shape[:2]
    if expected_size is not None and (w, h) != (int(expected_size[0]), int(expected_size[1])):
        ew, eh = int(expected_size[0]), int(expected_size[1])
        raise SurveyError(f"{what} is {w} x {h} pixels{note} but its camera is {ew} x {eh}.",
                          path,
                          hint="Images are never rescaled: calibrate the cameras at the raw "
                               "thermal image's size (FLIR cameras often show a JPEG picture "
                               "upscaled from it), or give radiometric TIFFs of the camera's "
                               "size.")


def _percentiles(c: np.ndarray) -> str:
    f = c[np.isfinite(c)]
    if not f.size:
        return "no pixel gives a temperature"
    lo, hi = np.percentile(f, [1, 99])
    return f"{lo:.1f} to {hi:.1f} °C (1st-99th percentile)"


def read_thermal_jpeg(path: str, user: Interpretation | None = None,
                      expected_size: tuple[int, int] | None = None,
                      dji_sdk: str | None = None):
    """For read_radiometric: None when ``path`` is not a radiometric JPEG (by content);
    otherwise (values, Interpretation): a FLIR R-JPEG's °C (float64) from its own constants,
    or its raw counts with the user's interpretation ``user`` when given; a DJI R-JPEG's
    float32 °C from DJI's Thermal SDK in ``dji_sdk`` (the user's scale/offset, if given,
    applied to those °C), refused with a SurveyError that says how when ``dji_sdk`` is
    None."""
    kind = probe(path)
    if kind.kind == "flir":
        img = read_flir(path)
        _check_size(img.raw.shape, expected_size, path,
                    "the raw thermal image of this FLIR R-JPEG",
                    f" (its JPEG picture is {img.jpeg_size[0]} x {img.jpeg_size[1]})"
                    if img.jpeg_size and img.jpeg_size != img.size else "")
        what = (f"FLIR radiometric JPEG (camera {img.camera}): {img.size[0]} x {img.size[1]} "
                f"raw counts ({img.raw_format})")
        if user is not None:
            return img.raw, replace(user, detail=user.detail + f" (applied to the {what}; its "
                                                               f"Planck constants not used)")
        celsius = img.celsius()
        detail = (f"{what} converted with the file's own {parameters_text(img.params)}, on a "
                  f"single path: {_percentiles(celsius)}")
        return celsius, JpegInterpretation(
            "flir-rjpeg", 1.0, 0.0, "metadata", detail, label="FLIR Planck conversion of the "
            "raw counts", parameters=parameters_dict(img.params), flir=img.params)
    if kind.kind == "dji":
        if dji_sdk is None:
            raise dji_refusal(path, kind.model)
        if kind.frame is None:
            raise SurveyError("the JPEG has no picture size (SOF segment).", path, hint=FIX)
        _check_size((kind.frame[1], kind.frame[0]), expected_size, path,
                    f"this DJI {kind.model} R-JPEG")
        celsius = read_dji_with_sdk(path, dji_sdk, kind.frame)
        exe = find_dji_irp(dji_sdk)
        what = (f"DJI {kind.model} radiometric JPEG converted by DJI's Thermal SDK "
                f"({exe} -a measure --measurefmt float32, with the file's own parameters)")
        if user is not None:
            return celsius, replace(user, detail=user.detail + f" (applied to the °C of the "
                                                               f"{what})")
        return celsius, JpegInterpretation(
            "dji-sdk", 1.0, 0.0, "metadata", f"{what}: {_percentiles(celsius)}",
            label="DJI Thermal SDK, °C", parameters={"camera_model": kind.model,
                                                    "dji_irp": exe})
    return None
