"""COLMAP models (binary or text, COLMAP 3.12+ rigs/frames included) -> CameraNetwork.

pycolmap reads the model. Before it does, the files are checked here for structure, because
COLMAP's own reader does not notice a truncated ``.bin`` (it reads zeros and carries on) and
reports text errors without a line number. The check walks every record once, and the point
cloud (positions, colours) is taken from that walk with numpy instead of a million pycolmap
calls.

Conventions: see ``addon.cameras.network`` (world-to-camera poses, COLMAP camera and pixel frames).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import numpy as np

from ..errors import SurveyError
from ..inputs import read_text
from .models import CameraModel
from .network import CameraNetwork, View, check_image_name, check_pose

#: COLMAP camera model id -> (name, number of parameters); checked against pycolmap in tests.
MODEL_IDS: dict[int, tuple[str, int]] = {
    0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5),
    4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4), 9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12),
    11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16), 12: ("SIMPLE_DIVISION", 4), 13: ("DIVISION", 5),
    14: ("SIMPLE_FISHEYE", 3), 15: ("FISHEYE", 4), 16: ("EUCM", 6), 17: ("EQUIRECTANGULAR", 2),
}
MODEL_PARAM_COUNT = {name: n for name, n in MODEL_IDS.values()}

FIX_BIN = ("Re-export the model from COLMAP (File > Export model) or copy it again; "
           "the file is truncated or not a COLMAP binary model.")
FIX_TXT = "Fix that line or re-export the model from COLMAP as text."


# --------------------------------------------------------------------------- locating models

def _has_model(d: str) -> str | None:
    """'bin' or 'txt' when folder d holds a COLMAP model, else None."""
    for ext in ("bin", "txt"):
        if all(os.path.isfile(os.path.join(d, f"{n}.{ext}")) for n in ("cameras", "images")):
            return ext
    return None


def _count_registered(d: str, ext: str) -> int:
    """Number of registered images in the model folder d, read from the file header."""
    path = os.path.join(d, f"images.{ext}")
    try:
        if ext == "bin":
            with open(path, "rb") as f:
                head = f.read(8)
            return struct.unpack("<Q", head)[0] if len(head) == 8 else 0
        with open(path, "r", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("# Number of images:"):
                    return int(line.split(":")[1].split(",")[0])
                if not line.startswith("#"):
                    break
        with open(path, "r", encoding="utf-8", errors="replace") as f:
            data = [ln for ln in f if ln.strip() and not ln.startswith("#")]
        return len(data) // 2
    except (OSError, ValueError):
        return 0


def find_model(path: str | os.PathLike) -> tuple[str, str, list[str]]:
    """Locate the COLMAP model a user pointed at.

    Accepts the model folder itself, a file inside it, ``sparse/0``, ``sparse/`` or a workspace
    root holding ``sparse/``. Where several models exist the one with the most registered images
    wins. Returns (model folder, 'bin' or 'txt', messages saying what was chosen).
    """
    path = os.path.abspath(os.fspath(path))
    if not os.path.exists(path):
        raise SurveyError("the COLMAP model does not exist.", path,
                          hint="Give the model folder (with cameras.bin and images.bin, or the "
                               ".txt files), its sparse/ folder or the workspace root.")
    if os.path.isfile(path):
        path = os.path.dirname(path)
    candidates: list[str] = []
    for base in (path, os.path.join(path, "sparse")):
        if not os.path.isdir(base):
            continue
        if _has_model(base):
            candidates.append(base)
        for sub in sorted(os.listdir(base)):
            d = os.path.join(base, sub)
            if os.path.isdir(d) and _has_model(d):
                candidates.append(d)
    candidates = list(dict.fromkeys(candidates))  # sparse/ is both a base and a subfolder
    if not candidates:
        raise SurveyError("no COLMAP model found here (looked for cameras.bin/images.bin or "
                          "cameras.txt/images.txt in it, in sparse/ and in sparse/*/).", path,
                          hint="Point at the folder that holds the model files.")
    counts = [(_count_registered(d, _has_model(d)), d) for d in candidates]
    best_count, best = max(counts, key=lambda c: c[0])
    messages = []
    if len(candidates) > 1:
        listing = ", ".join(f"{os.path.relpath(d, path) or '.'} ({n} images)" for n, d in counts)
        messages.append(f"{len(candidates)} COLMAP models found: {listing}; using "
                        f"{os.path.relpath(best, path)} with the most registered images.")
    return best, _has_model(best), messages


# --------------------------------------------------------------------------- binary checks

class _Bin:
    """Bounds-checked little-endian reader over one binary file."""

    def __init__(self, path: str):
        self.path = path
        try:
            with open(path, "rb") as f:
                self.buf = f.read()
        except OSError as e:
            raise SurveyError(f"cannot read the file ({e.strerror}).", path,
                              hint="Check that it exists and that you may read it.") from None
        self.pos = 0

    def take(self, fmt: str, what: str):
        size = struct.calcsize(fmt)
        if self.pos + size > len(self.buf):
            raise SurveyError(f"the file ends inside {what} (byte {self.pos} of "
                              f"{len(self.buf)}).", self.path, hint=FIX_BIN)
        out = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += size
        return out

    def skip(self, nbytes: int, what: str):
        if nbytes < 0 or self.pos + nbytes > len(self.buf):
            raise SurveyError(f"the file ends inside {what} (needs {nbytes} more bytes at byte "
                              f"{self.pos}, the file has {len(self.buf)}).", self.path,
                              hint=FIX_BIN)
        self.pos += nbytes

    def cstring(self, what: str) -> str:
        end = self.buf.find(b"\0", self.pos)
        if end < 0:
            raise SurveyError(f"the file ends inside {what}.", self.path, hint=FIX_BIN)
        raw = self.buf[self.pos:end]
        self.pos = end + 1
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise SurveyError(f"{what} is not valid UTF-8 text.", self.path, hint=FIX_BIN) from None

    def count(self, what: str, max_count: int) -> int:
        (n,) = self.take("<Q", what)
        if n > max_count:
            raise SurveyError(f"{what} says {n}, more than the file can hold.", self.path,
                              hint=FIX_BIN)
        return n

    def finish(self):
        if self.pos != len(self.buf):
            raise SurveyError(f"{len(self.buf) - self.pos} unexpected bytes after the last "
                              "record.", self.path, hint=FIX_BIN)


@dataclass
class _ImageRecord:
    image_id: int
    camera_id: int
    name: str
    q: tuple
    t: tuple
    line: int | None = None


def _check_cameras_bin(path: str) -> dict[int, tuple[str, int, int]]:
    b = _Bin(path)
    n = b.count("the camera count", len(b.buf) // 24)
    cams = {}
    for i in range(n):
        cam_id, model_id, w, h = b.take("<iiQQ", f"camera record {i + 1}")
        if model_id not in MODEL_IDS:
            raise SurveyError(f"camera {cam_id} has an unknown camera model id {model_id}.",
                              path, hint=FIX_BIN)
        name, npar = MODEL_IDS[model_id]
        params = b.take(f"<{npar}d", f"the parameters of camera {cam_id}")
        CameraModel(name, w, h, params).validate(path, None, name=f"camera {cam_id}")
        cams[cam_id] = (name, w, h)
    b.finish()
    return cams


def _check_images_bin(path: str) -> list[_ImageRecord]:
    b = _Bin(path)
    n = b.count("the image count", len(b.buf) // 72)
    out = []
    for i in range(n):
        vals = b.take("<I7dI", f"image record {i + 1}")
        name = b.cstring(f"the name of image {vals[0]}")
        (npts,) = b.take("<Q", f"the point count of image '{name}'")
        b.skip(24 * npts, f"the 2D points of image '{name}'")
        out.append(_ImageRecord(vals[0], vals[8], name, vals[1:5], vals[5:8]))
    b.finish()
    return out


def _walk_points_bin(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Check points3D.bin and return (xyz float64 (M,3), rgb uint8 (M,3))."""
    b = _Bin(path)
    buf = b.buf
    n = b.count("the point count", len(buf) // 51)
    offsets = np.empty(n, dtype=np.int64)
    pos = 8
    size = len(buf)
    unpack = struct.Struct("<Q").unpack_from
    for i in range(n):
        if pos + 51 > size:
            raise SurveyError(f"the file ends inside point record {i + 1} of {n}.", path,
                              hint=FIX_BIN)
        offsets[i] = pos
        (tl,) = unpack(buf, pos + 43)
        pos += 51 + 8 * tl
    if pos != size:
        what = "ends inside the track of the last point" if pos > size else \
            f"has {size - pos} unexpected bytes after the last point"
        raise SurveyError(f"the file {what}.", path, hint=FIX_BIN)
    raw = np.frombuffer(buf, dtype=np.uint8)
    idx = offsets[:, None] + np.arange(8, 32)[None, :]
    xyz = raw[idx].reshape(n, 24).copy().view("<f8").reshape(n, 3)
    rgb = raw[offsets[:, None] + np.arange(32, 35)[None, :]].reshape(n, 3).copy()
    return xyz.astype(np.float64), rgb


def _check_rigs_bin(path: str):
    b = _Bin(path)
    n = b.count("the rig count", len(b.buf) // 16)
    for i in range(n):
        rig_id, nsens = b.take("<II", f"rig record {i + 1}")
        if nsens == 0:
            continue
        b.take("<iI", f"the reference sensor of rig {rig_id}")
        for _ in range(nsens - 1):
            b.take("<iI", f"a sensor of rig {rig_id}")
            (has_pose,) = b.take("<B", f"a sensor of rig {rig_id}")
            if has_pose:
                b.skip(56, f"a sensor pose of rig {rig_id}")
    b.finish()


def _check_frames_bin(path: str):
    b = _Bin(path)
    n = b.count("the frame count", len(b.buf) // 68)
    for i in range(n):
        frame_id, rig_id = b.take("<II", f"frame record {i + 1}")
        pose = b.take("<7d", f"the pose of frame {frame_id}")
        _check_frame_pose(pose, frame_id, path, None)
        (nd,) = b.take("<I", f"the data count of frame {frame_id}")
        b.skip(16 * nd, f"the data ids of frame {frame_id}")
    b.finish()


def _check_frame_pose(pose, frame_id, path, line):
    if not all(np.isfinite(pose)):
        raise SurveyError(f"frame {frame_id} has a NaN or infinite pose.", path, line,
                          "Re-export the model from COLMAP.")
    qn = float(np.linalg.norm(pose[:4]))
    if abs(qn - 1.0) > 1e-3:
        raise SurveyError(f"frame {frame_id} has a rotation quaternion of length {qn:.6g}, "
                          "not a rotation.", path, line,
                          "COLMAP writes unit quaternions: the file is corrupt; re-export it.")


# --------------------------------------------------------------------------- text checks

_SENSOR_WORDS = {"CAMERA", "IMU", "INVALID"}


def _check_rigs_frames_txt(path: str, frames: bool) -> None:
    """Every field of rigs.txt / frames.txt is a finite number or a sensor type word; frame
    poses are unit quaternions."""
    for no, tok in _text_lines(path):
        nums = [t for t in tok if t not in _SENSOR_WORDS]
        vals = _numbers(nums, path, no, "this line")
        if not all(np.isfinite(vals)):
            raise SurveyError("the line holds NaN or infinite values.", path, no, FIX_TXT)
        if frames:
            if len(tok) < 10:
                raise SurveyError("a frame line needs FRAME_ID RIG_ID QW QX QY QZ TX TY TZ "
                                  "NUM_DATA_IDS DATA_IDS[].", path, no, FIX_TXT)
            _check_frame_pose([float(t) for t in tok[2:9]], tok[0], path, no)

def _text_lines(path: str):
    """(line number, tokens) for each data line of a COLMAP text file."""
    text = read_text(path, "the file", "Is this a binary model with a .txt name? Re-export it.")
    for no, line in enumerate(text.split("\n"), 1):
        s = line.strip()
        if s and not s.startswith("#"):
            yield no, s.split()


def _numbers(tokens, path, line, what, kind=float):
    try:
        vals = [kind(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t, kind))
        raise SurveyError(f"'{bad}' in {what} is not a number.", path, line, FIX_TXT) from None
    return vals


def _is_number(tok, kind):
    try:
        kind(tok)
        return True
    except ValueError:
        return False


def _check_cameras_txt(path: str) -> dict[int, tuple[str, int, int]]:
    cams = {}
    for no, tok in _text_lines(path):
        if len(tok) < 4:
            raise SurveyError("a camera line needs CAMERA_ID MODEL WIDTH HEIGHT PARAMS[].",
                              path, no, FIX_TXT)
        model = tok[1]
        if model not in MODEL_PARAM_COUNT:
            raise SurveyError(f"unknown camera model '{model}'.", path, no,
                              "Use one of " + ", ".join(MODEL_PARAM_COUNT) + ".")
        cam_id, w, h = _numbers([tok[0], tok[2], tok[3]], path, no, "the camera line", int)
        need = MODEL_PARAM_COUNT[model]
        if len(tok) - 4 != need:
            raise SurveyError(f"camera {cam_id} ({model}) has {len(tok) - 4} parameters, the "
                              f"model needs {need}.", path, no, FIX_TXT)
        params = _numbers(tok[4:], path, no, f"the parameters of camera {cam_id}")
        CameraModel(model, w, h, params).validate(path, no, name=f"camera {cam_id}")
        cams[cam_id] = (model, w, h)
    return cams


def _check_images_txt(path: str) -> list[_ImageRecord]:
    out = []
    lines = list(_text_lines_keep_empty_points(path))
    i = 0
    while i < len(lines):
        no, tok = lines[i]
        if tok is None:  # an empty points line where a header was expected
            i += 1
            continue
        if len(tok) != 10:
            raise SurveyError("an image line needs IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME "
                              f"(10 fields, found {len(tok)}).", path, no, FIX_TXT)
        vals = _numbers(tok[1:8], path, no, "the image pose")
        image_id, cam_id = _numbers([tok[0], tok[8]], path, no, "the image line", int)
        out.append(_ImageRecord(image_id, cam_id, tok[9], tuple(vals[:4]), tuple(vals[4:]), no))
        if i + 1 < len(lines):
            pno, ptok = lines[i + 1]
            if ptok:
                if len(ptok) % 3:
                    raise SurveyError(f"the 2D points of image '{tok[9]}' are not triples "
                                      "(X Y POINT3D_ID).", path, pno, FIX_TXT)
                _numbers(ptok, path, pno, f"the 2D points of image '{tok[9]}'")
        i += 2
    return out


def _text_lines_keep_empty_points(path: str):
    """images.txt: two lines per image, the second (points) may be empty."""
    raw = read_text(path, "the file",
                    "Is this a binary model with a .txt name? Re-export it.").split("\n")
    body = [(no, ln) for no, ln in enumerate(raw, 1) if not ln.lstrip().startswith("#")]
    # Drop trailing blank lines; keep blank lines in the body (empty point lists).
    while body and not body[-1][1].strip():
        body.pop()
    # Skip blank lines that precede the first header.
    while body and not body[0][1].strip():
        body.pop(0)
    for no, ln in body:
        yield no, (ln.split() if ln.strip() else [])


def _read_points_txt(path: str) -> tuple[np.ndarray, np.ndarray]:
    xyz, rgb = [], []
    for no, tok in _text_lines(path):
        if len(tok) < 8 or (len(tok) - 8) % 2:
            raise SurveyError("a point line needs POINT3D_ID X Y Z R G B ERROR TRACK[] "
                              "(image id, point index pairs).", path, no, FIX_TXT)
        v = _numbers(tok[1:8], path, no, "the point line")
        xyz.append(v[:3])
        rgb.append(v[3:6])
    return (np.asarray(xyz, dtype=np.float64).reshape(-1, 3),
            np.clip(np.asarray(rgb), 0, 255).astype(np.uint8).reshape(-1, 3))


# --------------------------------------------------------------------------- reading

def read_colmap(path: str | os.PathLike, with_points: bool = True) -> CameraNetwork:
    """Read a COLMAP model (see find_model for what ``path`` may be) into a CameraNetwork.

    Only registered images (with a pose) become views. Raises SurveyError naming the file and,
    for text models, the line, for anything that would otherwise import wrongly.
    """
    model_dir, ext, messages = find_model(path)
    f = {n: os.path.join(model_dir, f"{n}.{ext}") for n in
         ("cameras", "images", "points3D", "rigs", "frames")}
    if ext == "bin":
        cams = _check_cameras_bin(f["cameras"])
        images = _check_images_bin(f["images"])
        for key in ("rigs", "frames"):
            if os.path.exists(f[key]):
                (_check_rigs_bin if key == "rigs" else _check_frames_bin)(f[key])
    else:
        cams = _check_cameras_txt(f["cameras"])
        images = _check_images_txt(f["images"])
        for key in ("rigs", "frames"):
            if os.path.exists(f[key]):
                _check_rigs_frames_txt(f[key], frames=key == "frames")
    seen, ids = {}, {}
    for k, rec in enumerate(images, 1):
        where = (f["images"], rec.line)
        check_image_name(rec.name, *where)
        if rec.image_id in ids:
            first = ids[rec.image_id]
            raise SurveyError(f"the image id {rec.image_id} appears twice ('{first.name}'"
                              + (f" on line {first.line}" if first.line else "")
                              + f" and '{rec.name}'" + ("" if rec.line else f", record {k}")
                              + ").", *where, "Each image needs its own IMAGE_ID; the files "
                                              "were edited or merged: export the model again.")
        ids[rec.image_id] = rec
        if rec.name in seen:
            raise SurveyError(f"the image name '{rec.name}' appears twice (image ids "
                              f"{seen[rec.name]} and {rec.image_id}).", *where,
                              "Each image needs a unique name; remove or rename the duplicate.")
        seen[rec.name] = rec.image_id
        if rec.camera_id not in cams:
            raise SurveyError(f"image '{rec.name}' uses camera {rec.camera_id}, which "
                              f"{os.path.basename(f['cameras'])} does not define.", *where,
                              "The model files do not belong together; export them again.")
        vals = np.array(rec.q + rec.t)
        if not np.all(np.isfinite(vals)):
            raise SurveyError(f"image '{rec.name}' has a NaN or infinite pose.", *where,
                              "Re-run or re-export the reconstruction.")
        qn = float(np.linalg.norm(rec.q))
        if abs(qn - 1.0) > 1e-3:
            raise SurveyError(f"image '{rec.name}' has a rotation quaternion of length {qn:.6g}"
                              ", not a rotation.", *where,
                              "COLMAP writes unit quaternions: the file is corrupt; re-export it.")

    points = np.zeros((0, 3))
    colors = np.zeros((0, 3), dtype=np.uint8)
    if not os.path.exists(f["points3D"]):
        raise SurveyError(f"points3D.{ext} is missing from the model.", f["points3D"],
                          hint="COLMAP needs all model files (cameras, images, points3D); "
                               "copy the whole model folder.")
    # Checked even when the points are not wanted: pycolmap reads the file regardless and
    # hangs or misreports on a truncated one.
    points, colors = (_walk_points_bin if ext == "bin" else _read_points_txt)(f["points3D"])
    if not with_points:
        points, colors = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint8)
    if points.size:
        keep = np.all(np.isfinite(points), axis=1)
        if not keep.all():
            messages.append(f"{int((~keep).sum())} sparse points with NaN coordinates were "
                            "left out.")
            points, colors = points[keep], colors[keep]

    import pycolmap  # the reference reader; imported late so errors above come first

    try:
        rec = pycolmap.Reconstruction(model_dir)
    except Exception as e:  # pycolmap raises ValueError/IndexError/RuntimeError
        raise SurveyError(f"COLMAP could not read the model: {e}", model_dir,
                          hint="Check that all files come from the same export.") from None

    by_id = {r.image_id: r for r in images}
    views = []
    not_registered = 0
    for image_id in sorted(rec.images.keys()):
        image = rec.images[image_id]
        if not image.has_pose:
            not_registered += 1
            continue
        r = by_id.get(image_id)
        where = (f["images"], r.line if r else None)
        pc_camera = rec.cameras[image.camera_id]
        camera = CameraModel.from_pycolmap(pc_camera)
        camera.validate(f["cameras"], None, name=f"camera {image.camera_id}")
        rig = rec.frames[image.frame_id].rig
        sensor = pc_camera.sensor_id
        if not rig.is_ref_sensor(sensor) and not rig.has_sensor_from_rig(sensor):
            raise SurveyError(
                f"image '{image.name}' belongs to camera {image.camera_id} of rig "
                f"{rig.rig_id}, whose position in the rig is not known (no sensor_from_rig).",
                os.path.join(model_dir, f"rigs.{ext}"),
                hint="Calibrate the rig (COLMAP rig_configurator, then the mapper with rig "
                     "refinement) or export the model without the rig.")
        pose = image.cam_from_world()
        R, t = check_pose(pose.rotation.matrix(), pose.translation, *where, name=image.name)
        views.append(View(image.name, camera, R, t, image_id=image_id,
                          camera_id=image.camera_id))
    if not views:
        raise SurveyError("the model has no registered images.", model_dir,
                          hint="Run the reconstruction again or choose another model.")
    net = CameraNetwork(views, points, colors, source=model_dir, format=f"colmap-{ext}",
                        messages=messages)
    if not_registered:
        net.skipped["not registered (no pose)"] = not_registered
        net.messages.append(f"{not_registered} images without a pose were skipped.")
    return net
