"""Tandem thermal/visible rigs: thermal camera poses from an oriented visible network.

A rig carries a visible camera V and a thermal camera T fixed to each other (DJI H20T, M30T,
Mavic 3T; FLIR Duo / Duo Pro R; a custom mount). Thermal images rarely align well on their
own; with the visible network, the rig's relative orientation and the thermal intrinsics,
every thermal image whose visible partner is registered gets its pose.

Frames and units (all float64):

* Camera frames are COLMAP's (+x right, +y down, +z forward); poses are world-to-camera,
  ``x_cam = R X + t``, centre ``C = -R^T t`` (see ``addon.cameras.network``).
* ``RigOffset.R`` is R_tv, the rotation from visible-camera to thermal-camera coordinates;
  ``RigOffset.lever`` is the thermal projection centre in the visible-camera frame, metres.
  So ``x_t = R_tv (x_v - lever)``, and for a visible pose (R_v, C_v)::

      R_t = R_tv R_v,   C_t = C_v + s R_v^T lever,   t_t = -R_t C_t = R_tv (t_v - s lever)

  with ``s`` the survey's world units per metre (1 for a metric survey).
* Boresight angles, degrees: R_vt = R_tv^T = Ry(yaw) Rx(pitch) Rz(roll), i.e. starting from
  the visible axes, yaw about y (down), then pitch about the new x (right), then roll about
  the new z (optical axis) - intrinsic y-x'-z''; every R_a is right-handed. Positive yaw
  turns the thermal optical axis to the right (+x), positive pitch turns it up (-y),
  positive roll turns the thermal +x axis towards +y (clockwise seen from behind).

Rig file (JSON, UTF-8; only ``lever_arm_m`` and one rotation key are required)::

    {
      "lever_arm_m": [0.07, -0.02, 0.01],
      "boresight_deg": {"roll": 0.3, "pitch": -1.0, "yaw": 2.0},
      "thermal_camera": {"model": "OPENCV", "width": 640, "height": 512,
                         "params": [fx, fy, cx, cy, k1, k2, p1, p2]}
    }

Instead of ``boresight_deg``: ``"rotation": [[...], [...], [...]]`` (R_tv, rows) or
``"quaternion": [w, x, y, z]`` (R_tv, Hamilton, w first as COLMAP). ``thermal_camera`` takes
any COLMAP model with its parameters in COLMAP order (pixels, COLMAP pixel convention).

Pairing by name (case-insensitive, folders and extension ignored): a name's key is its stem
without one role affix, and a visible and a thermal image with the same key pair up.
Visible affixes: suffixes ``_W`` ``_V`` ``_Z`` ``_RGB`` ``_VIS`` and prefixes ``DC_`` ``VIS_``;
thermal: suffixes ``_T`` ``_R`` ``_IR`` ``_TIR`` ``_8b`` ``_THERMAL`` and prefix ``IR_``. So
DJI ``DJI_20230101120000_0001_W.JPG`` / ``..._0001_T.JPG`` (``_V``, ``_Z`` too), FLIR Duo Pro R
``20180807_111529_817.JPG`` / ``..._817_R.JPG`` or ``..._817.TIFF``, ``FLIR0001.jpg`` /
``FLIR0001_R.tiff`` and FLIR's ``DC_0001.jpg`` / ``IR_0001.jpg``. Cameras that number both
streams in one sequence (DJI XT2: ``DJI_0001.JPG`` visible, ``DJI_0002.JPG`` thermal) need
time pairing: nearest capture times within ``max_dt``, one-to-one; times come from
:func:`exif_time` (EXIF DateTimeOriginal + SubSecTimeOriginal of TIFF and JPEG files) or a
CSV (:func:`read_times_csv`).
"""

from __future__ import annotations

import csv
import io
import json
import os
import struct
from dataclasses import dataclass, field
from datetime import datetime, timezone

import numpy as np

from ..errors import SurveyError
from ..inputs import read_text
from ..outputs import atomic_file
from .models import CameraModel
from .network import CameraNetwork, View, quat_to_matrix

__all__ = ["RigOffset", "Rig", "Pairing", "read_rig", "write_rig", "pair_images", "pair_key",
           "exif_time", "read_times_csv", "derive_thermal_network", "estimate_offset"]

_RIG_HINT = "See the rig file format in the Thermal 3D documentation (addon/cameras/rig.py)."


def _rot(axis: int, deg: float) -> np.ndarray:
    """Right-handed rotation by ``deg`` degrees about axis 0 (x), 1 (y) or 2 (z)."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _check_rotation(R, path=None, what: str = "rotation") -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise SurveyError(f"'{what}' must be a 3x3 matrix of finite numbers.", path,
                          hint="Give three rows of three numbers. " + _RIG_HINT)
    err, det = np.abs(R @ R.T - np.eye(3)).max(), np.linalg.det(R)
    if err > 1e-6 or det < 0:
        raise SurveyError(f"'{what}' is not a rotation matrix (|R R^T - I| = {err:.2g}, "
                          f"det = {det:.4g}).", path,
                          hint="Give an orthonormal matrix with determinant +1 (visible to "
                               "thermal camera), or use boresight_deg instead.")
    return R


def _check_lever(lever, path=None) -> np.ndarray:
    try:
        lev = np.asarray(lever, dtype=np.float64)
    except (TypeError, ValueError):
        lev = np.zeros(0)
    if lev.shape != (3,) or not np.all(np.isfinite(lev)):
        raise SurveyError(f"'lever_arm_m' must be three finite numbers, got {lever!r}.", path,
                          hint="Give [x, y, z] in metres in the visible camera frame "
                               "(x right, y down, z forward).")
    if np.linalg.norm(lev) > 10.0:
        raise SurveyError(f"'lever_arm_m' is {np.linalg.norm(lev):g} m long.", path,
                          hint="The lever arm is in metres (70 mm is 0.07); fix the unit.")
    return lev


@dataclass(frozen=True, eq=False)
class RigOffset:
    """Relative orientation of a rig's thermal camera T to its visible camera V.

    ``R``: R_tv (3x3), visible-camera to thermal-camera coordinates. ``lever``: thermal
    camera centre in the visible-camera frame, metres. See the module docstring.
    """

    R: np.ndarray
    lever: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        object.__setattr__(self, "R", np.array(self.R, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "lever", np.array(self.lever, dtype=np.float64).reshape(3))

    @classmethod
    def from_boresight(cls, roll: float, pitch: float, yaw: float, lever=(0.0, 0.0, 0.0)):
        """From boresight angles in degrees (R_tv^T = Ry(yaw) Rx(pitch) Rz(roll)) and the
        lever arm in metres."""
        R_vt = _rot(1, yaw) @ _rot(0, pitch) @ _rot(2, roll)
        return cls(R_vt.T, _check_lever(lever))

    @classmethod
    def from_matrix(cls, R_tv, lever=(0.0, 0.0, 0.0)):
        """From R_tv (3x3 rotation, visible to thermal camera) and the lever arm (metres)."""
        return cls(_check_rotation(R_tv), _check_lever(lever))

    @classmethod
    def from_quaternion(cls, q, lever=(0.0, 0.0, 0.0)):
        """From R_tv as a Hamilton quaternion (w, x, y, z) and the lever arm (metres)."""
        q = np.asarray(q, dtype=np.float64).reshape(4)
        if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-12:
            raise SurveyError(f"'quaternion' {q.tolist()} is not a rotation.",
                              hint="Give [w, x, y, z] with a non-zero norm.")
        return cls(quat_to_matrix(*q), _check_lever(lever))

    def boresight(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in degrees, the inverse of :meth:`from_boresight`
        (pitch in [-90, 90])."""
        M = self.R.T
        pitch = np.degrees(np.arcsin(np.clip(-M[1, 2], -1.0, 1.0)))
        yaw = np.degrees(np.arctan2(M[0, 2], M[2, 2]))
        roll = np.degrees(np.arctan2(M[1, 0], M[1, 1]))
        return float(roll), float(pitch), float(yaw)

    def thermal_pose(self, R_v, t_v, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """World-to-camera pose (R_t, t_t) of the thermal camera from the visible camera's
        (R_v, t_v); ``scale`` = world units per metre (the lever arm is in metres)."""
        R_v = np.asarray(R_v, dtype=np.float64)
        return self.R @ R_v, self.R @ (np.asarray(t_v, dtype=np.float64) - scale * self.lever)


@dataclass
class Rig:
    """A rig file: the offset, the thermal intrinsics (None when the file has none) and the
    file it came from."""

    offset: RigOffset
    thermal_camera: CameraModel | None = None
    source: str = ""


# ------------------------------------------------------------------------------ rig file

_RIG_KEYS = {"lever_arm_m", "boresight_deg", "rotation", "quaternion", "thermal_camera",
             "version", "comment"}


def read_rig(path) -> Rig:
    """Read a rig JSON file (format in the module docstring) into a :class:`Rig`.

    Raises SurveyError naming the file, the key and the fix for unreadable JSON, unknown or
    missing keys, a lever arm that is not three numbers in metres, a matrix that is not a
    rotation, and thermal intrinsics that do not fit their COLMAP model.
    """
    path = os.fspath(path)
    text = read_text(path, "the rig file", "Give the rig JSON file (lever arm, boresight).")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise SurveyError(f"the rig file is not valid JSON ({e.msg}, column {e.colno}).",
                          path, e.lineno, hint="Fix the JSON syntax. " + _RIG_HINT) from None
    if not isinstance(data, dict):
        raise SurveyError("the rig file must hold one JSON object {...}.", path, hint=_RIG_HINT)
    unknown = sorted(set(data) - _RIG_KEYS)
    if unknown:
        raise SurveyError(f"unknown key(s) {', '.join(map(repr, unknown))} in the rig file.",
                          path, hint="Allowed keys: " + ", ".join(sorted(_RIG_KEYS)) + ".")
    if "lever_arm_m" not in data:
        raise SurveyError("the rig file has no 'lever_arm_m'.", path,
                          hint='Add "lever_arm_m": [x, y, z], the thermal camera centre in '
                               "the visible camera frame in metres (x right, y down, z "
                               "forward).")
    lever = _check_lever(data["lever_arm_m"], path)
    given = [k for k in ("boresight_deg", "rotation", "quaternion") if k in data]
    if len(given) != 1:
        raise SurveyError("the rig file needs exactly one of 'boresight_deg', 'rotation', "
                          f"'quaternion' (found {', '.join(given) or 'none'}).", path,
                          hint='Add e.g. "boresight_deg": {"roll": 0, "pitch": 0, "yaw": 0}. '
                               + _RIG_HINT)
    key = given[0]
    value = data[key]
    try:
        if key == "boresight_deg":
            if not isinstance(value, dict) or set(value) - {"roll", "pitch", "yaw"}:
                raise ValueError
            angles = {k: float(value.get(k, 0.0)) for k in ("roll", "pitch", "yaw")}
            if not all(np.isfinite(a) for a in angles.values()):
                raise ValueError
            offset = RigOffset.from_boresight(**angles, lever=lever)
        elif key == "rotation":
            offset = RigOffset(_check_rotation(np.array(value, dtype=np.float64), path), lever)
        else:
            q = np.array(value, dtype=np.float64)
            if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-12:
                raise ValueError
            offset = RigOffset.from_quaternion(q, lever)
    except SurveyError:
        raise
    except (TypeError, ValueError):
        form = {"boresight_deg": '{"roll": r, "pitch": p, "yaw": y} in degrees',
                "rotation": "three rows of three numbers", "quaternion": "[w, x, y, z]"}[key]
        raise SurveyError(f"'{key}' is not valid: {value!r}.", path,
                          hint=f"Give {form}. " + _RIG_HINT) from None
    cam = None
    if data.get("thermal_camera") is not None:
        cam = _camera_from_json(data["thermal_camera"], path)
    return Rig(offset, cam, path)


def _camera_from_json(d, path) -> CameraModel:
    need = ("model", "width", "height", "params")
    if not isinstance(d, dict) or any(k not in d for k in need) or set(d) - set(need):
        raise SurveyError("'thermal_camera' must have exactly the keys model, width, height, "
                          f"params; got {d!r}.", path,
                          hint='e.g. {"model": "PINHOLE", "width": 640, "height": 512, '
                               '"params": [fx, fy, cx, cy]} (pixels).')
    try:
        cam = CameraModel(str(d["model"]), d["width"], d["height"],
                          np.array(d["params"], dtype=np.float64))
    except (TypeError, ValueError):
        raise SurveyError(f"'thermal_camera' params are not numbers: {d['params']!r}.", path,
                          hint="Give the COLMAP parameters as a list of numbers.") from None
    cam.validate(path, name="thermal_camera")
    return cam


def write_rig(path, offset: RigOffset, thermal_camera: CameraModel | None = None) -> None:
    """Write a rig JSON file that :func:`read_rig` reads back (boresight angles in degrees,
    written with full double precision)."""
    roll, pitch, yaw = offset.boresight()
    data = {"version": 1, "lever_arm_m": [float(v) for v in offset.lever],
            "boresight_deg": {"roll": roll, "pitch": pitch, "yaw": yaw}}
    if thermal_camera is not None:
        data["thermal_camera"] = {"model": thermal_camera.model,
                                  "width": int(thermal_camera.width),
                                  "height": int(thermal_camera.height),
                                  "params": [float(v) for v in thermal_camera.params]}
    path = os.fspath(path)
    with atomic_file(path, "w", encoding="utf-8") as f:    # never a truncated rig file
        json.dump(data, f, indent=2)
        f.write("\n")


# ------------------------------------------------------------------------------- pairing

VISIBLE_SUFFIXES = ("_w", "_v", "_z", "_rgb", "_vis")
VISIBLE_PREFIXES = ("dc_", "vis_")
THERMAL_SUFFIXES = ("_t", "_r", "_ir", "_tir", "_8b", "_thermal")
THERMAL_PREFIXES = ("ir_",)


@dataclass
class Pairing:
    """Paired images: ``pairs`` (visible name, thermal name), the names left unpaired on each
    side, ``dt`` (time mode: thermal minus visible capture time per pair, seconds) and
    messages saying why names were left out. Iterating gives the pairs."""

    pairs: list[tuple[str, str]]
    unpaired_visible: list[str] = field(default_factory=list)
    unpaired_thermal: list[str] = field(default_factory=list)
    dt: list[float] | None = None
    messages: list[str] = field(default_factory=list)

    def __iter__(self):
        return iter(self.pairs)

    def __len__(self) -> int:
        return len(self.pairs)


def _stem(name: str) -> str:
    base = name.replace("\\", "/").rsplit("/", 1)[-1]
    return (base.rsplit(".", 1)[0] if "." in base else base).lower()


def pair_key(name: str, role: str) -> tuple[str, int]:
    """(key, rank) of an image name for name pairing; ``role`` is 'visible' or 'thermal'.

    The key is the lower-case stem without one role prefix and one role suffix (see the
    module docstring); the rank (0 = no suffix, then the suffix order) decides between
    names with the same key (``_W`` wins over ``_Z``)."""
    suffixes, prefixes = ((VISIBLE_SUFFIXES, VISIBLE_PREFIXES) if role == "visible"
                          else (THERMAL_SUFFIXES, THERMAL_PREFIXES))
    key, rank = _stem(name), 0
    for p in prefixes:
        if key.startswith(p) and len(key) > len(p):
            key = key[len(p):]
            break
    for i, s in enumerate(suffixes):
        if key.endswith(s) and len(key) > len(s):
            key, rank = key[:-len(s)], i + 1
            break
    return key, rank


def _seconds(value, who: str) -> float:
    """Seconds from a number or a datetime (naive datetimes are read as UTC)."""
    if isinstance(value, datetime):
        if value.tzinfo is None:
            value = value.replace(tzinfo=timezone.utc)
        return value.timestamp()
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not np.isfinite(v):
        raise SurveyError(f"the capture time of {who} is not a number or a datetime: "
                          f"{value!r}.", hint="Give seconds or datetime objects.")
    return v


def pair_images(visible_names, thermal_names, mode: str = "name", times=None,
                max_dt: float = 0.5, time_offset: float = 0.0) -> Pairing:
    """Pair visible and thermal images one-to-one, by ``mode`` 'name' or 'time'.

    Name mode: equal keys (:func:`pair_key`); where several names on one side share a key,
    the best-ranked (then the first) is used and the others are reported unpaired.
    Time mode: ``times`` maps names (or base names) to capture times, seconds or datetimes
    (or is a (visible times, thermal times) tuple where names repeat); pairs are taken in
    order of increasing |dt| with |dt| <= ``max_dt`` seconds, dt = thermal time -
    ``time_offset`` - visible time (``time_offset``: thermal clock minus visible clock, s).
    """
    vis, th = list(visible_names), list(thermal_names)
    messages: list[str] = []
    if mode == "name":
        sides = []
        for names, role in ((vis, "visible"), (th, "thermal")):
            best: dict[str, tuple[int, str]] = {}
            for n in names:
                key, rank = pair_key(n, role)
                if key not in best or rank < best[key][0]:
                    best[key] = (rank, n)
            sides.append({k: n for k, (_, n) in best.items()})
        vk, tk = sides
        pairs = [(vk[k], tk[k]) for k in vk if k in tk]
        used_v, used_t = {p[0] for p in pairs}, {p[1] for p in pairs}
        for names, used, keys, role in ((vis, used_v, vk, "visible"), (th, used_t, tk, "thermal")):
            for n in names:
                key = pair_key(n, role)[0]
                if n not in used and keys.get(key) in used:
                    messages.append(f"{role} image '{n}' is the same capture as "
                                    f"'{keys[key]}', which is paired; left unpaired.")
        dts = None
    elif mode == "time":
        if times is None:
            raise SurveyError("pairing by time needs the capture times.",
                              hint="Read them with exif_time() or read_times_csv().")
        tv, tt = times if isinstance(times, tuple) else (times, times)

        def lookup(table, names, role):
            idx, out, missing = [], [], []
            for i, n in enumerate(names):
                t = table.get(n, table.get(n.replace("\\", "/").rsplit("/", 1)[-1]))
                if t is None:
                    missing.append(n)
                else:
                    idx.append(i)
                    out.append(_seconds(t, f"{role} image '{n}'"))
            if missing:
                messages.append(f"{len(missing)} {role} image(s) have no capture time, e.g. "
                                f"'{missing[0]}'.")
            return np.array(idx, dtype=int), np.array(out, dtype=np.float64)

        iv, sv = lookup(tv, vis, "visible")
        it, st = lookup(tt, th, "thermal")
        st = st - float(time_offset)
        order = np.argsort(st, kind="stable")
        st_sorted = st[order]
        cand = []
        for a, s in zip(iv, sv):
            lo = np.searchsorted(st_sorted, s - max_dt, side="left")
            hi = np.searchsorted(st_sorted, s + max_dt, side="right")
            for k in order[lo:hi]:
                cand.append((abs(st[k] - s), st[k] - s, a, it[k]))
        cand.sort(key=lambda c: (c[0], c[2], c[3]))
        taken_v, taken_t, chosen = set(), set(), []
        for _, d, a, b in cand:
            if a not in taken_v and b not in taken_t:
                taken_v.add(a)
                taken_t.add(b)
                chosen.append((a, b, d))
        chosen.sort()
        pairs = [(vis[a], th[b]) for a, b, _ in chosen]
        dts = [float(d) for _, _, d in chosen]
        used_v, used_t = {p[0] for p in pairs}, {p[1] for p in pairs}
        n_far = len(iv) - len(pairs)
        if n_far:
            messages.append(f"{n_far} visible image(s) with a capture time have no free "
                            f"thermal image within {max_dt:g} s.")
    else:
        raise ValueError(f"mode must be 'name' or 'time', not {mode!r}")
    return Pairing(pairs, [n for n in vis if n not in used_v], [n for n in th if n not in used_t],
                   dts, messages)


# -------------------------------------------------------------------------- capture times

_EXIF_CODES = {"datetimeoriginal": 36867, "subsectimeoriginal": 37521,
               "offsettimeoriginal": 36881, "datetime": 306, "subsectime": 37520}


def _parse_exif_datetime(text: str, subsec: str | None, offset: str | None) -> datetime:
    dt = datetime.strptime(text.strip("\x00 ")[:19], "%Y:%m:%d %H:%M:%S")
    sub = (subsec or "").strip("\x00 ")
    num, _, den = sub.partition("/")          # Workswell writes a fraction: "769/1000"
    num = "".join(c for c in num if c.isdigit())
    den = "".join(c for c in den if c.isdigit())
    if num and den and int(den) > 0:
        dt = dt.replace(microsecond=min(int(round(int(num) / int(den) * 1e6)), 999999))
    elif num:                                 # EXIF: the digits after the decimal point
        dt = dt.replace(microsecond=int((num + "000000")[:6]))
    if offset and offset.strip("\x00 "):
        dt = dt.replace(tzinfo=datetime.strptime(offset.strip("\x00 "), "%z").tzinfo)
    return dt


def _ifd(blob: bytes, off: int, bo: str) -> dict[int, object]:
    """Entries of one TIFF IFD in ``blob``: ASCII as str, SHORT/LONG (count 1) as int."""
    out: dict[int, object] = {}
    (n,) = struct.unpack(bo + "H", blob[off:off + 2])
    for k in range(n):
        e = off + 2 + 12 * k
        tag, typ, count = struct.unpack(bo + "HHI", blob[e:e + 8])
        if typ == 2:
            start = e + 8 if count <= 4 else struct.unpack(bo + "I", blob[e + 8:e + 12])[0]
            out[tag] = blob[start:start + count].split(b"\x00")[0].decode("ascii", "replace")
        elif typ == 3 and count == 1:
            out[tag] = struct.unpack(bo + "H", blob[e + 8:e + 10])[0]
        elif typ == 4 and count == 1:
            out[tag] = struct.unpack(bo + "I", blob[e + 8:e + 12])[0]
    return out


def _jpeg_exif_tags(path: str) -> dict[int, object]:
    """IFD0 and Exif IFD entries of a JPEG's APP1 Exif segment (empty when it has none)."""
    with open(path, "rb") as f:
        data = f.read(1 << 20)
    i = 2
    while i + 4 <= len(data) and data[i] == 0xFF:
        m = data[i + 1]
        if m == 0xFF:
            i += 1
            continue
        if m in (0xD9, 0xDA):
            break
        (n,) = struct.unpack(">H", data[i + 2:i + 4])
        seg = data[i + 4:i + 2 + n]
        if m == 0xE1 and seg.startswith(b"Exif\x00\x00"):
            blob = seg[6:]
            bo = {b"II": "<", b"MM": ">"}.get(blob[:2])
            if bo is None:
                return {}
            tags = _ifd(blob, struct.unpack(bo + "I", blob[4:8])[0], bo)
            if 34665 in tags:
                tags.update(_ifd(blob, int(tags[34665]), bo))
            return tags
        i += 2 + n
    return {}


def _tiff_exif_tags(path: str) -> dict[int, object]:
    import tifffile

    with tifffile.TiffFile(path) as tif:
        page = tif.pages.first if hasattr(tif.pages, "first") else tif.pages[0]
        tags: dict[int, object] = {int(t.code): t.value for t in page.tags.values()}
    exif = tags.get(34665)
    if isinstance(exif, dict):
        for name, value in exif.items():
            code = _EXIF_CODES.get(str(name).lower())
            if code is not None:
                tags[code] = value
    return tags


def exif_time(path) -> datetime:
    """Capture time of an image from EXIF DateTimeOriginal (+ SubSecTimeOriginal, and
    OffsetTimeOriginal when present: then the datetime is timezone-aware), falling back on
    DateTime (+ SubSecTime). TIFFs are read with tifffile, JPEGs with a minimal EXIF reader.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            head = f.read(4)
        if head[:2] == b"\xff\xd8":
            tags = _jpeg_exif_tags(path)
        elif head in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
            tags = _tiff_exif_tags(path)
        else:
            raise SurveyError("capture times can be read from TIFF and JPEG images only.", path,
                              hint="Give the times in a CSV (name,time) instead.")
    except FileNotFoundError:
        raise SurveyError("the image does not exist.", path,
                          hint="Check the image folder and the file name.") from None
    except SurveyError:
        raise
    except Exception as e:  # struct.error, tifffile errors, OSError on damaged files
        raise SurveyError(f"cannot read the image's EXIF ({e}).", path,
                          hint="Check the file, or give the times in a CSV (name,time).") \
            from None
    for main, sub, off in ((36867, 37521, 36881), (306, 37520, None)):
        text = tags.get(main)
        if isinstance(text, bytes):
            text = text.decode("ascii", "replace")
        if isinstance(text, str) and text.strip("\x00 "):
            try:
                return _parse_exif_datetime(text, tags.get(sub), tags.get(off) if off else None)
            except ValueError:
                raise SurveyError(f"the EXIF time {text!r} is not 'YYYY:MM:DD HH:MM:SS'.", path,
                                  hint="Give the times in a CSV (name,time) instead.") from None
    raise SurveyError("the image has no EXIF capture time (DateTimeOriginal).", path,
                      hint="Pair by name, or give the times in a CSV (name,time).")


def _parse_time(text: str):
    """Seconds (a number) or a datetime: ISO 8601 or EXIF 'YYYY:MM:DD HH:MM:SS[.fff]'."""
    text = text.strip()
    try:
        v = float(text)
        if np.isfinite(v):
            return v
    except ValueError:
        pass
    if len(text) >= 10 and text[4] == ":" and text[7] == ":":
        text = text[:4] + "-" + text[5:7] + "-" + text[8:]
    return datetime.fromisoformat(text.replace("Z", "+00:00"))


def read_times_csv(path) -> dict[str, float | datetime]:
    """Capture times from a CSV of ``name,time`` rows: seconds (any epoch) or datetimes
    (ISO 8601 or EXIF style). A header line, blank lines and ``#`` comments are skipped."""
    path = os.fspath(path)
    out: dict[str, float | datetime] = {}
    text = read_text(path, "the times file", "Give a CSV of name,time rows.")
    for line, row in enumerate(csv.reader(io.StringIO(text, newline="")), 1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        if len(row) < 2:
            raise SurveyError(f"expected 'name,time', got {','.join(row)!r}.", path,
                              line, hint="Give one image name and its time per line.")
        try:
            out[row[0].strip()] = _parse_time(row[1])
        except ValueError:
            if not out and line == 1:
                continue  # a header
            raise SurveyError(f"the time {row[1].strip()!r} is not seconds or a date "
                              "and time.", path, line,
                              hint="Use seconds or 'YYYY-MM-DD HH:MM:SS.fff'.") from None
    if not out:
        raise SurveyError("the times file has no name,time rows.", path,
                          hint="Give one image name and its time per line.")
    return out


# ------------------------------------------------------------------ networks from the rig

def _find(network: CameraNetwork, name: str) -> View | None:
    try:
        return network.view(name)
    except KeyError:
        return None


def derive_thermal_network(visible_network: CameraNetwork, pairs, offset: RigOffset | Rig,
                           thermal_camera: CameraModel | None = None, scale: float = 1.0,
                           source: str | None = None) -> CameraNetwork:
    """Thermal views (named by the thermal images) from the registered visible views of
    ``pairs`` ((visible name, thermal name) or a :class:`Pairing`), the rig ``offset`` (a
    :class:`RigOffset`, or a :class:`Rig` whose thermal camera is used when
    ``thermal_camera`` is None) and the thermal intrinsics. ``scale``: world units per metre
    of the visible network. ``source``: the rig file (default: the Rig's ``source``), named
    when the thermal intrinsics are missing or unusable; the visible network's source is
    named for its own problems. Visible images not in the network are skipped and counted.
    Sparse points are shared.
    """
    if isinstance(offset, Rig):
        if thermal_camera is None:
            thermal_camera = offset.thermal_camera
        if source is None:
            source = offset.source
        offset = offset.offset
    rig_src = source or None
    src = visible_network.source or None
    if thermal_camera is None:
        raise SurveyError("the thermal camera intrinsics are missing.", rig_src,
                          hint='Add "thermal_camera" to the rig file or give the calibration.')
    thermal_camera.validate(rig_src, name="thermal")
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be > 0 (world units per metre), not {scale!r}")
    views, missing = [], []
    pairs = list(pairs)
    for vname, tname in pairs:
        v = _find(visible_network, vname)
        if v is None:
            missing.append(vname)
            continue
        R, t = offset.thermal_pose(v.R, v.t, scale)
        views.append(View(tname, thermal_camera, R, t, image_id=len(views) + 1, camera_id=1))
    if not views:
        raise SurveyError(f"none of the {len(pairs)} paired visible images is registered in "
                          "the visible network.", src,
                          hint="Check that the pairs use the network's image names, or pair "
                               "the images again.")
    net = CameraNetwork(views, visible_network.points, visible_network.colors,
                        source=visible_network.source, format="rig")
    net.messages.append(f"{len(views)} thermal views derived from the visible network with "
                        f"the rig offset.")
    if missing:
        net.skipped["visible image not registered"] = len(missing)
        net.messages.append(f"{len(missing)} paired visible image(s) are not registered, "
                            f"e.g. '{missing[0]}'; their thermal images have no pose.")
    return net


def _chordal_mean(Rs: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of rotations (N, 3, 3): the sum projected onto SO(3) by SVD."""
    U, _, Vt = np.linalg.svd(Rs.sum(axis=0))
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def _angles_deg(Rs: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Angles between rotations (N, 3, 3) and R, degrees (chordal form, exact near 0)."""
    chord = np.linalg.norm((Rs - R).reshape(len(Rs), 9), axis=1)
    return np.degrees(2.0 * np.arcsin(np.clip(chord / (2.0 * np.sqrt(2.0)), 0.0, 1.0)))


def estimate_offset(visible_network: CameraNetwork, thermal_network: CameraNetwork, pairs,
                    scale: float = 1.0, reject: float = 3.0, min_pairs: int = 2,
                    floor_deg: float = 1e-3, floor_m: float = 1e-3) -> tuple[RigOffset, dict]:
    """Rig offset from pairs registered in both networks (which must share one world frame,
    e.g. one joint alignment; both may be the same network).

    Per pair: R_i = R_t R_v^T and lever_i = R_v (C_t - C_v) / ``scale`` (metres). The
    rotation is their chordal L2 mean, the lever arm their mean. Starting from the pair
    closest to all others, pairs whose rotation or lever residual exceeds ``reject`` times
    the median residual (and ``floor_deg`` / ``floor_m``) are rejected, iterated to a
    stable set. Returns (offset, report) with report keys ``pairs`` (visible name ->
    thermal, rotation_deg, position_m, inlier), ``rms_rotation_deg`` and ``rms_position_m``
    (inliers), ``rejected`` (visible names), ``missing`` (pairs not in both networks),
    ``n_used``, ``threshold_deg``, ``threshold_m``.
    """
    src = thermal_network.source or visible_network.source or None
    names, missing, Rs, levers = [], [], [], []
    for vname, tname in pairs:
        v, t = _find(visible_network, vname), _find(thermal_network, tname)
        if v is None or t is None:
            missing.append((vname, tname))
            continue
        names.append((vname, tname))
        Rs.append(t.R @ v.R.T)
        levers.append(v.R @ (t.center - v.center) / scale)
    if len(names) < max(1, min_pairs):
        raise SurveyError(f"only {len(names)} image pair(s) are registered in both networks; "
                          f"estimating the rig offset needs at least {max(1, min_pairs)}.", src,
                          hint="Align some thermal images together with their visible "
                               "partners, or give the lever arm and boresight in a rig file.")
    Rs, levers = np.array(Rs), np.array(levers)
    # robust start: the pair with the smallest median rotation distance to the others
    dots = Rs.reshape(len(Rs), 9) @ Rs.reshape(len(Rs), 9).T      # trace(R_i^T R_j)
    start = int(np.argmin(np.median(-dots, axis=1)))
    R, lever = Rs[start], np.median(levers, axis=0)
    inlier = None
    for _ in range(50):
        rot_res = _angles_deg(Rs, R)
        pos_res = np.linalg.norm(levers - lever, axis=1)
        thr_deg = max(reject * float(np.median(rot_res)), floor_deg)
        thr_m = max(reject * float(np.median(pos_res)), floor_m)
        new = (rot_res <= thr_deg) & (pos_res <= thr_m)
        if inlier is not None and np.array_equal(new, inlier):
            break
        inlier = new if new.any() else np.ones(len(Rs), bool)
        R, lever = _chordal_mean(Rs[inlier]), levers[inlier].mean(axis=0)
    rot_res, pos_res = _angles_deg(Rs, R), np.linalg.norm(levers - lever, axis=1)
    report = {
        "pairs": {vn: {"thermal": tn, "rotation_deg": float(a), "position_m": float(p),
                       "inlier": bool(ok)}
                  for (vn, tn), a, p, ok in zip(names, rot_res, pos_res, inlier)},
        "rms_rotation_deg": float(np.sqrt(np.mean(rot_res[inlier] ** 2))),
        "rms_position_m": float(np.sqrt(np.mean(pos_res[inlier] ** 2))),
        "rejected": [vn for (vn, _), ok in zip(names, inlier) if not ok],
        "missing": missing,
        "n_used": int(inlier.sum()),
        "threshold_deg": thr_deg,
        "threshold_m": thr_m,
    }
    return RigOffset(R, lever), report
