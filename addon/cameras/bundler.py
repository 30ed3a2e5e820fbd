"""Bundler v0.3 surveys (``bundle.out`` + ``list.txt``) <-> CameraNetwork.

Format (Noah Snavely's Bundler; Metashape, VisualSfM and others export it)::

    # Bundle file v0.3
    <num_cameras> <num_points>
    <f> <k1> <k2>            } one block per camera; camera i is line i of list.txt
    <R row 0>                }
    <R row 1>                }
    <R row 2>                }
    <t>                      }
    <x> <y> <z>              ] one block per point
    <r> <g> <b>              ]
    <n> (<cam> <key> <x> <y>) * n

Bundler's camera looks down -z with +y up; ``P = R X + t``, ``p = -P / P_z``,
``p' = f (1 + k1 |p|^2 + k2 |p|^4) p`` with the image origin at the centre and y up. In COLMAP
terms that is ``R_colmap = diag(1,-1,-1) R``, ``t_colmap = diag(1,-1,-1) t`` and a RADIAL camera
(f, W/2, H/2, k1, k2). Image sizes are not stored: they are read from the images or given.
A camera with f = 0 was not reconstructed and is skipped (and counted).

Parsing: the usual one-record-per-line layout is read section by section with numpy; if that
layout does not hold (wrapped lines, blank lines, a bad token) the file is read again token by
token, which accepts any whitespace layout and reports the exact line of a problem.
"""

from __future__ import annotations

import gc
import itertools
import os
import warnings

import numpy as np

from ..errors import SurveyError
from ..images.files import find_image
from ..images.size import image_size as _read_image_size
from ..inputs import read_text
from ..outputs import write_text_atomic
from .models import CameraModel, radial_model_from_bundler
from .network import CameraNetwork, View, check_image_name, check_pose

HEADER = "# Bundle file v0.3"
NOT_RECONSTRUCTED = "not reconstructed (f = 0)"
_FLIP = np.diag([1.0, -1.0, -1.0])
_FIX = "The file is damaged or not a Bundler v0.3 file; fix that line or re-export the survey."
_SIZE_HINT = ("Bundler files do not store image sizes: pass --images DIR with the folder that "
              "holds the images, or --image-size WxH when all images have the same size.")


# --------------------------------------------------------------------------- reading files

def _find_list(bundle_path: str) -> str:
    folder = os.path.dirname(bundle_path)
    base = os.path.basename(bundle_path)
    stem = base.rsplit(".", 1)[0] if "." in base else base
    names = [f"{stem}.list.txt", "list.txt", "bundle.list.txt"]
    if "." in stem:  # bundle.rd.out -> bundle.list.txt too
        names.append(stem.split(".", 1)[0] + ".list.txt")
    names = list(dict.fromkeys(names))
    for n in names:
        p = os.path.join(folder, n)
        if os.path.isfile(p):
            return p
    raise SurveyError(f"no image list found beside the Bundler file (looked for "
                      f"{', '.join(names)}).", bundle_path,
                      hint="Bundler needs the list.txt that names the image of each camera; "
                           "pass it explicitly (--image-list FILE).")


def _resolve_bundle(path: str) -> str:
    """A folder is accepted when it holds bundle.out (or exactly one .out file)."""
    if os.path.isdir(path):
        p = os.path.join(path, "bundle.out")
        if os.path.isfile(p):
            return p
        outs = sorted(f for f in os.listdir(path) if f.lower().endswith(".out"))
        if len(outs) == 1:
            return os.path.join(path, outs[0])
        raise SurveyError("this folder holds no bundle.out" +
                          (f" but several .out files ({', '.join(outs)})" if outs else "") + ".",
                          path, hint="Give the Bundler file (bundle.out) itself.")
    return path


# --------------------------------------------------------------------------- parsing

class _Fallback(Exception):
    """The fast line-layout path cannot read this file; use the token path."""


class _Parsed:
    """Numbers of one bundle file and the 1-based line of each, for error messages."""

    def __init__(self, n_cam, n_pt, cams, cam_lines, pos, pos_lines, col, col_lines):
        self.n_cam, self.n_pt = n_cam, n_pt
        self.cams, self.cam_lines = cams, cam_lines  # (N, 15), (N, 15)
        self.pos, self.pos_lines = pos, pos_lines  # (M, 3), callable j -> line
        self.col, self.col_lines = col, col_lines


def _loadtxt(lines: list[str], ncols: int) -> np.ndarray:
    """Strict numeric table: every line exactly ncols numbers, else _Fallback."""
    if not lines:
        return np.zeros((0, ncols))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = np.loadtxt(lines, dtype=np.float64, comments=None, ndmin=2)
    except Exception:
        raise _Fallback from None
    if a.shape != (len(lines), ncols):  # loadtxt skips blank lines
        raise _Fallback
    return a


def _parse_fast(lines: list[str]) -> _Parsed:
    """The usual layout: counts on line 2, 5 lines per camera, 3 lines per point."""
    toks = lines[1].split() if len(lines) > 1 else []
    if len(toks) != 2 or not all(t.isascii() and t.isdigit() for t in toks):
        raise _Fallback
    n_cam, n_pt = int(toks[0]), int(toks[1])
    c0 = 2
    c1 = c0 + 5 * n_cam
    p1 = c1 + 3 * n_pt
    if len(lines) < p1 or any(s.strip() for s in lines[p1:]):
        raise _Fallback
    cams = _loadtxt(lines[c0:c1], 3).reshape(n_cam, 15)
    rows = np.repeat(np.arange(5), 3)
    cam_lines = c0 + 1 + 5 * np.arange(n_cam)[:, None] + rows[None, :]
    pos = _loadtxt(lines[c1:p1:3], 3)
    col = _loadtxt(lines[c1 + 1:p1:3], 3)
    views = lines[c1 + 2:p1:3]
    if n_pt:
        counts = np.fromiter(map(len, map(str.split, views)), dtype=np.int64, count=n_pt)
        if counts.min() < 1:
            raise _Fallback
        try:
            first = np.array([s.split(None, 1)[0] for s in views], dtype=np.int64)
        except (ValueError, OverflowError):
            raise _Fallback from None
        if np.any(first < 0) or np.any(counts != 1 + 4 * first):
            raise _Fallback
    return _Parsed(n_cam, n_pt, cams, cam_lines,
                   pos, lambda j: c1 + 1 + 3 * j, col, lambda j: c1 + 2 + 3 * j)


def _parse_tokens(lines: list[str], path: str) -> _Parsed:
    """Any whitespace layout, token by token, with the line of every problem."""
    split = [s.split() for s in lines[1:]]
    counts = np.fromiter(map(len, split), dtype=np.int64, count=len(split))
    tline_a = np.repeat(np.arange(2, len(lines) + 1, dtype=np.int64), counts)
    toks: list[str] = list(itertools.chain.from_iterable(split))
    del split
    ntok = len(toks)
    last = int(tline_a[-1]) if ntok else 1

    class _Lines:  # line of token k, for the messages
        def __getitem__(self, k):
            return int(tline_a[k])
    tline = _Lines()

    def ends(what):
        raise SurveyError(f"the file ends after line {last} in {what}: it is shorter than the "
                          f"counts on line {tline[0] if ntok else 2} promise.", path, last,
                          "The file is truncated; copy or export it again.")

    def whole(k, what):
        s = toks[k]
        if not (s.isascii() and s.isdigit()):
            raise SurveyError(f"{what} must be a whole number >= 0, not '{s}'.", path, tline[k],
                              _FIX)
        return int(s)

    def floats(idx, what):
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        sel = [toks[k] for k in idx.tolist()]
        try:
            return np.array(sel, dtype=np.float64)
        except ValueError:
            for k, s in zip(idx.tolist(), sel):
                try:
                    float(s)
                except ValueError:
                    raise SurveyError(f"'{s}' is not a number ({what(k)}).", path, tline[k],
                                      _FIX) from None
            raise

    if ntok < 2:
        ends("the camera and point counts")
    n_cam = whole(0, "the number of cameras")
    n_pt = whole(1, "the number of points")
    pos = 2
    if ntok < pos + 15 * n_cam:
        ends(f"camera {(ntok - pos) // 15} (cameras are numbered from 0; {n_cam} promised)")
    cam_idx = pos + np.arange(15 * n_cam).reshape(n_cam, 15)
    pos += 15 * n_cam

    def cam_what(k):
        i, r = divmod(k - 2, 15)
        part = "f k1 k2" if r < 3 else ("the rotation" if r < 12 else "the translation")
        return f"camera {i}, {part}"

    cams = floats(cam_idx, cam_what).reshape(n_cam, 15)
    cam_lines = tline_a[cam_idx] if n_cam else np.zeros((0, 15), dtype=np.int64)

    start_list: list[int] = []
    for j in range(n_pt):
        if pos + 7 > ntok:
            ends(f"point {j} (points are numbered from 0; {n_pt} promised)")
        start_list.append(pos)
        n = whole(pos + 6, f"the view-list length of point {j}")
        pos += 7 + 4 * n
        if pos > ntok:
            ends(f"the view list of point {j}")
    if pos < ntok:
        raise SurveyError(f"unexpected data after the {n_cam} cameras and {n_pt} points that "
                          f"the counts promise.", path, tline[pos],
                          "The counts on line 2 do not match the file; re-export it.")
    starts = np.asarray(start_list, dtype=np.int64)
    pidx = starts[:, None] + np.arange(3)[None, :]

    def pt_what(name):
        def what(k):
            j = int(np.searchsorted(starts, k, side="right")) - 1
            return f"point {j}, {name}"
        return what

    pts = floats(pidx, pt_what("position")).reshape(n_pt, 3)
    col = floats(pidx + 3, pt_what("colour")).reshape(n_pt, 3)
    return _Parsed(n_cam, n_pt, cams, cam_lines,
                   pts, lambda j: int(tline_a[starts[j]]),
                   col, lambda j: int(tline_a[starts[j] + 3]))


def _parse_bundle(text: str, path: str) -> _Parsed:
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise SurveyError("the file is empty.", path, None,
                          "Export the survey again as Bundler v0.3 (bundle.out).")
    head = " ".join(lines[0].split())
    if not head.lower().startswith("# bundle file"):
        raise SurveyError(f"line 1 should be the header '{HEADER}', not '{head[:60]}'.", path, 1,
                          "This is not a Bundler file; export the survey as Bundler v0.3 "
                          "(bundle.out).")
    version = head[len("# bundle file"):].strip()
    if version.lower() != "v0.3":
        raise SurveyError(f"Bundler file version '{version}' is not supported (only v0.3).",
                          path, 1, "Export the survey as Bundler v0.3.")
    # Millions of short-lived lists: the cyclic GC would rescan them again and again.
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        try:
            return _parse_fast(lines)
        except _Fallback:
            try:
                return _parse_tokens(lines, path)
            except SurveyError:
                _check_counts(lines, path)      # a wrong count on line 2 says so
                raise
    finally:
        if was_enabled:
            gc.enable()


def _check_counts(lines: list[str], path: str) -> None:
    """SurveyError naming line 2 when its camera count is wrong: the lines that follow are
    exactly some other number of cameras (5 lines of 3 numbers each) and then the promised
    points (position, colour, view list); nothing otherwise (a truncated file, say)."""
    try:
        nc, npt = (int(t) for t in lines[1].split()[:2])
    except (ValueError, IndexError):
        return
    body = [ln.split() for ln in lines[2:] if ln.strip() and not ln.lstrip().startswith("#")]
    have = (len(body) - 3 * npt) // 5
    if nc < 0 or npt < 0 or have == nc or have < 0 or len(body) != 5 * have + 3 * npt:
        return
    if any(len(t) != 3 for t in body[:5 * have]):
        return
    for k in range(5 * have, len(body), 3):
        views = body[k + 2]
        try:
            fits = len(body[k]) == 3 and len(body[k + 1]) == 3 and \
                len(views) == 1 + 4 * int(views[0])
        except ValueError:
            fits = False
        if not fits:
            return
    raise SurveyError(f"line 2 promises {nc} cameras, but the file holds {have} (5 lines "
                      f"each, before the {npt} points).", path, 2,
                      f"Correct the camera count on line 2 to {have}, or export the survey "
                      "again.")


# --------------------------------------------------------------------------- list.txt



def _read_list(list_path: str) -> tuple[list[str], list[int]]:
    text = read_text(list_path, "the image list (list.txt)",
                     "Give the list.txt that came with the Bundler file.", fallback="latin-1")
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    names, where = [], []
    seen: dict[str, int] = {}
    for i, s in enumerate(lines, start=1):
        t = s.split()
        if not t:
            raise SurveyError(f"line {i} is empty; every line must name the image of one "
                              "camera.", list_path, i, "Remove the blank line or re-export.")
        name = t[0]
        check_image_name(name, list_path, i)
        if name in seen:
            raise SurveyError(f"the image name '{name}' appears twice (lines {seen[name]} and "
                              f"{i}).", list_path, i,
                              "Each camera needs its own image; fix list.txt or re-export.")
        seen[name] = i
        names.append(name)
        where.append(i)
    return names, where


def _check_size(image_size) -> tuple[int, int]:
    try:
        w, h = image_size
        if int(w) != w or int(h) != h or w <= 0 or h <= 0:
            raise ValueError
        return int(w), int(h)
    except (TypeError, ValueError):
        raise SurveyError(f"the image size {image_size!r} is not two positive whole numbers.",
                          hint="Give it as WxH, for example --image-size 640x512.") from None


# --------------------------------------------------------------------------- public API

def read_bundler(bundle_path, list_path=None, image_dir=None,
                 image_size: tuple[int, int] | None = None) -> CameraNetwork:
    """Read a Bundler v0.3 survey into a CameraNetwork (COLMAP conventions).

    ``list_path`` defaults to ``<stem>.list.txt``, ``list.txt`` or ``bundle.list.txt`` beside
    the bundle file. Image sizes come from ``image_size=(W, H)`` for every image, or else from
    the image files, looked up in ``image_dir`` (default: the list's folder) by their listed
    path and then by their base name. View.name is the list entry as written; image_id is the
    camera's 0-based index in the file + 1.
    """
    bundle_path = _resolve_bundle(os.fspath(bundle_path))
    text = read_text(bundle_path, "the Bundler file",
                     "Give the bundle.out exported by the reconstruction software.",
                     fallback="latin-1")
    parsed = _parse_bundle(text, bundle_path)
    list_path = os.fspath(list_path) if list_path is not None else _find_list(bundle_path)
    names, name_lines = _read_list(list_path)
    if len(names) != parsed.n_cam:
        raise SurveyError(f"the image list names {len(names)} images but the Bundler file "
                          f"{bundle_path} has {parsed.n_cam} cameras (its line 2).", list_path,
                          None, "Use the list.txt exported together with this bundle.out "
                                "(one line per camera, in order).")
    if image_size is not None:
        image_size = _check_size(image_size)
    image_dir = os.fspath(image_dir) if image_dir is not None else \
        (os.path.dirname(os.path.abspath(list_path)))
    if image_size is None and not os.path.isdir(image_dir):
        raise SurveyError("the image folder does not exist.", image_dir, hint=_SIZE_HINT)

    cams = parsed.cams
    bad = ~np.isfinite(cams)
    if bad.any():
        i, k = np.argwhere(bad)[0]
        raise SurveyError(f"camera {i} ('{names[i]}') has a NaN or infinite value.",
                          bundle_path, int(parsed.cam_lines[i, k]), _FIX)
    for arr, line_of, what in ((parsed.pos, parsed.pos_lines, "position"),
                               (parsed.col, parsed.col_lines, "colour")):
        bad = ~np.isfinite(arr)
        if bad.any():
            j = int(np.argwhere(bad)[0][0])
            raise SurveyError(f"point {j} has a NaN or infinite {what}.", bundle_path,
                              line_of(j), _FIX)
    col = parsed.col
    bad = (col < 0) | (col > 255)
    if bad.any():
        j = int(np.argwhere(bad)[0][0])
        raise SurveyError(f"point {j} has the colour {col[j].tolist()} outside 0-255.",
                          bundle_path, parsed.col_lines(j), _FIX)

    views: list[View] = []
    skipped: list[str] = []
    sizes: dict[str, tuple[int, int]] = {}
    for i in range(parsed.n_cam):
        f, k1, k2 = cams[i, :3]
        if f == 0:
            skipped.append(names[i])
            continue
        if f < 0:
            raise SurveyError(f"camera {i} ('{names[i]}') has a negative focal length "
                              f"f = {f!r}.", bundle_path, int(parsed.cam_lines[i, 0]),
                              "Bundler focal lengths are positive (pixels); re-export the "
                              "survey.")
        Rb, tb = check_pose(cams[i, 3:12], cams[i, 12:15], bundle_path,
                            int(parsed.cam_lines[i, 3]), names[i])
        if image_size is not None:
            W, H = image_size
        else:
            found = find_image(image_dir, names[i])
            if found is None:
                raise SurveyError(
                    f"the image '{names[i]}' (camera {i}) is not in the image folder "
                    f"{image_dir} (looked for {names[i]} and its base name), and its size is "
                    f"needed.", list_path, name_lines[i], _SIZE_HINT)
            if found not in sizes:
                sizes[found] = _read_image_size(found)
            W, H = sizes[found]
        camera = radial_model_from_bundler(float(f), float(k1), float(k2), W, H)
        views.append(View(name=names[i], camera=camera, R=_FLIP @ Rb, t=_FLIP @ tb,
                          image_id=i + 1, camera_id=i + 1))

    if not views:
        raise SurveyError(f"none of the {parsed.n_cam} cameras was reconstructed (all have "
                          "f = 0)." if parsed.n_cam else "the file holds no cameras.",
                          bundle_path, 2, "Export the survey again after the alignment has "
                                          "registered the images.")
    messages = []
    skipped_counts = {}
    if skipped:
        skipped_counts[NOT_RECONSTRUCTED] = len(skipped)
        shown = ", ".join(skipped[:5]) + (", ..." if len(skipped) > 5 else "")
        messages.append(f"{len(skipped)} of {parsed.n_cam} cameras were not reconstructed "
                        f"(f = 0) and were skipped: {shown}.")
    try:
        return CameraNetwork(views=views,
                             points=np.ascontiguousarray(parsed.pos, dtype=np.float64),
                             colors=np.rint(col).astype(np.uint8).reshape(-1, 3),
                             source=bundle_path, format="bundler",
                             skipped=skipped_counts, messages=messages)
    except SurveyError as e:  # name clashes: point at the list, where names live
        raise SurveyError(e.message, list_path, None, e.hint) from None


def _bundler_intrinsics(v: View) -> tuple[float, float, float]:
    cam: CameraModel = v.camera
    p = [float(x) for x in np.asarray(cam.params, dtype=np.float64).reshape(-1)]
    model = cam.model
    if model == "RADIAL":
        f, cx, cy, k1, k2 = p
    elif model == "SIMPLE_RADIAL":
        (f, cx, cy, k1), k2 = p, 0.0
    elif model == "SIMPLE_PINHOLE":
        (f, cx, cy), k1, k2 = p, 0.0, 0.0
    elif model == "PINHOLE" and p[0] == p[1]:
        (f, _, cx, cy), k1, k2 = p, 0.0, 0.0
    else:
        raise ValueError(f"image '{v.name}': a {model} camera cannot be written as Bundler "
                         "(needs RADIAL, SIMPLE_RADIAL or SIMPLE_PINHOLE with fx == fy).")
    tol = 1e-9 * max(cam.width, cam.height)
    if abs(cx - cam.width / 2) > tol or abs(cy - cam.height / 2) > tol:
        raise ValueError(f"image '{v.name}': the principal point ({cx}, {cy}) is not the image "
                         f"centre ({cam.width / 2}, {cam.height / 2}); Bundler cannot store it.")
    return f, k1, k2


def _fmt(values) -> str:
    values = [float(x) for x in values]
    if not all(np.isfinite(values)):
        raise ValueError(f"cannot write non-finite numbers {values} to a Bundler file.")
    return " ".join(repr(x) for x in values)


def write_bundler(network: CameraNetwork, bundle_path, list_path) -> None:
    """Write a CameraNetwork as Bundler v0.3 (``bundle_path``) + image list (``list_path``).

    Full float precision; points carry their colours and empty view lists. Raises ValueError
    for cameras Bundler cannot express (other models, off-centre principal point, fx != fy) and
    for image names with whitespace (list.txt is whitespace-separated).
    """
    views = list(network.views)
    out = [HEADER]
    names = []
    cam_lines = []
    for v in views:
        if not v.name or any(c.isspace() for c in v.name):
            raise ValueError(f"image name {v.name!r} cannot be written to list.txt "
                             "(empty or contains whitespace).")
        f, k1, k2 = _bundler_intrinsics(v)
        Rb = _FLIP @ np.asarray(v.R, dtype=np.float64).reshape(3, 3)
        tb = _FLIP @ np.asarray(v.t, dtype=np.float64).reshape(3)
        cam_lines += [_fmt((f, k1, k2)), _fmt(Rb[0]), _fmt(Rb[1]), _fmt(Rb[2]), _fmt(tb)]
        names.append(v.name)
    pts = np.asarray(network.points, dtype=np.float64).reshape(-1, 3)
    cols = np.asarray(network.colors).reshape(-1, 3)
    if len(cols) == 0 and len(pts):
        cols = np.full((len(pts), 3), 255)
    if len(cols) != len(pts):
        raise ValueError(f"{len(pts)} points but {len(cols)} colours.")
    if not np.all(np.isfinite(pts)):
        raise ValueError("cannot write non-finite point positions to a Bundler file.")
    out.append(f"{len(views)} {len(pts)}")
    out += cam_lines
    cols_i = np.clip(np.rint(cols.astype(np.float64)), 0, 255).astype(np.int64).tolist()
    for p, c in zip(pts.tolist(), cols_i):
        out.append(f"{p[0]!r} {p[1]!r} {p[2]!r}")
        out.append(f"{c[0]} {c[1]} {c[2]}")
        out.append("0")
    write_text_atomic(bundle_path, "\n".join(out) + "\n")
    write_text_atomic(list_path, "".join(n + "\n" for n in names))
