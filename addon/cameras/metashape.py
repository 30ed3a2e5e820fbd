"""Agisoft Metashape camera XML (``<document version="1.x">``) -> CameraNetwork.

Conventions (Agisoft Metashape User Manual, Appendix "Camera models", frame cameras):

    x = X/Z, y = Y/Z, r^2 = x^2 + y^2 x' = x (1 + K1 r^2 + K2 r^4 + K3 r^6 + K4 r^8) + (P1 (r^2 + 2
    x^2) + 2 P2 x y) (1 + P3 r^2 + P4 r^4) y' = y (1 + K1 r^2 + K2 r^4 + K3 r^6 + K4 r^8) + (P2 (r^2
    + 2 y^2) + 2 P1 x y) (1 + P3 r^2 + P4 r^4) u  = w/2 + cx + x' (f + B1) + y' B2 v  = h/2 + cy +
    y' f

* Metashape's P1 multiplies (r^2 + 2x^2) in x'; OpenCV/COLMAP's p2 does. So COLMAP
  p1 = Metashape P2 and COLMAP p2 = Metashape P1 (the well-known swap).
* The principal point is ``w/2 + cx``: the geometric image centre plus the offset, i.e.
  pixel coordinates with the origin at the top-left *corner* (the image spans [0, w]),
  the same as COLMAP's. No half-pixel shift is applied.
* Camera frame: x right, y down, z forward (as COLMAP). ``<camera><transform>`` is the
  4x4 camera-to-chunk matrix; the chunk (or the camera's component) ``<transform>``
  maps chunk coordinates to the project frame: world = s * R @ chunk + t.

With B2 = K4 = P3 = P4 = 0 the model is exactly COLMAP's OPENCV (K3 = 0) or FULL_OPENCV
(K3 != 0, k4..k6 = 0) with fx = f + B1, fy = f, and comes in as that (COLMAP-compatible).
Otherwise it comes in as our METASHAPE model (addon.cameras.models: fx = f + B1, fy = f,
skew = B2, K1..K4, P1..P4 in Metashape's order), which has no COLMAP equivalent.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from xml.parsers import expat

import numpy as np

from ..errors import SurveyError
from .models import CameraModel
from .network import CameraNetwork, View, check_image_name, check_pose

__all__ = ["read_metashape", "read_calibration", "calibration_to_camera", "read_markers",
           "marker_residuals"]

_REEXPORT = "Re-export the cameras from Metashape (File > Export > Export Cameras, XML)."


# ----------------------------------------------------------------------------- XML
@dataclass
class _Node:
    tag: str
    attrib: dict
    line: int
    children: list = field(default_factory=list)
    text: str = ""

    def find(self, tag):
        for c in self.children:
            if c.tag == tag:
                return c
        return None

    def findall(self, tag):
        return [c for c in self.children if c.tag == tag]

    def iter(self, tag):
        for c in self.children:
            if c.tag == tag:
                yield c
            yield from c.iter(tag)


def _parse(path) -> _Node:
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise SurveyError("the Metashape file does not exist.", path,
                          hint="Check the path; export the cameras from Metashape as XML.")
    except OSError as exc:
        raise SurveyError(f"cannot read the file ({exc.strerror}).", path,
                          hint="Check the file's permissions.")
    p = expat.ParserCreate()
    stack: list[_Node] = []
    root: list[_Node] = []
    texts: list[list[str]] = []

    def start(tag, attrs):
        n = _Node(tag, dict(attrs), p.CurrentLineNumber)
        if stack:
            stack[-1].children.append(n)
        else:
            root.append(n)
        stack.append(n)
        texts.append([])

    def end(tag):
        n = stack.pop()
        n.text = "".join(texts.pop()).strip()

    def chars(s):
        if texts:
            texts[-1].append(s)

    def doctype(name, *_):
        # Metashape never writes one; its entities would change numbers silently (and
        # nested ones can expand without bound)
        raise SurveyError("the XML declares a document type (DOCTYPE) with entities, which "
                          "Metashape never writes.", path, p.CurrentLineNumber, _REEXPORT)

    p.StartElementHandler = start
    p.EndElementHandler = end
    p.CharacterDataHandler = chars
    p.StartDoctypeDeclHandler = doctype
    try:
        p.Parse(data, True)
    except expat.ExpatError as exc:
        raise SurveyError(f"the XML is malformed ({expat.errors.messages[exc.code]}, "
                          f"column {exc.offset + 1}).", path, exc.lineno, _REEXPORT)
    except LookupError as exc:            # an encoding Python does not know
        raise SurveyError(f"the XML declares an encoding that cannot be read ({exc}).", path,
                          1, _REEXPORT) from None
    if not root:
        raise SurveyError("the file holds no XML element.", path, hint=_REEXPORT)
    return root[0]


def _floats(node: _Node, n: int, path, what: str) -> np.ndarray:
    try:
        vals = np.array([float(x) for x in node.text.split()], dtype=np.float64)
    except ValueError:
        vals = np.zeros(0)
    if vals.size != n or not np.all(np.isfinite(vals)):
        raise SurveyError(f"<{node.tag}> of {what} needs {n} finite numbers, got "
                          f"{node.text[:60]!r}.", path, node.line, _REEXPORT)
    return vals


def _num(node: _Node | None, path, default=0.0) -> float:
    if node is None:
        return default
    try:
        v = float(node.text)
    except ValueError:
        v = float("nan")
    if not np.isfinite(v):
        raise SurveyError(f"<{node.tag}> is not a finite number: {node.text[:40]!r}.",
                          path, node.line, _REEXPORT)
    return v


def _enabled(node: _Node) -> bool:
    return node.attrib.get("enabled", "true").strip().lower() not in ("false", "0")


# ----------------------------------------------------------------------- calibration
_TERMS = ("f", "cx", "cy", "b1", "b2", "k1", "k2", "k3", "k4", "p1", "p2", "p3", "p4")


def _resolution(res: _Node, path, whose: str) -> tuple[int, int]:
    """(width, height) of a ``<resolution width=".." height=".."/>``, whole numbers."""
    try:
        return int(res.attrib["width"]), int(res.attrib["height"])
    except (KeyError, ValueError):
        raise SurveyError(f"{whose} image resolution is not two whole numbers "
                          f"(width={res.attrib.get('width')!r}, "
                          f"height={res.attrib.get('height')!r}).", path, res.line,
                          _REEXPORT) from None


def _calibration(node: _Node, path) -> dict:
    """A ``<calibration>`` element -> dict of width, height, projection and the terms."""
    cal = {t: _num(node.find(t), path) for t in _TERMS}
    res = node.find("resolution")
    w = node.find("width")
    h = node.find("height")
    if res is not None:
        cal["width"], cal["height"] = _resolution(res, path, "the calibration's")
    elif w is not None and h is not None:
        try:
            cal["width"], cal["height"] = int(w.text), int(h.text)
        except ValueError:
            raise SurveyError("the calibration's image resolution is not two whole numbers.",
                              path, w.line, _REEXPORT) from None
    else:
        cal["width"] = cal["height"] = None
    if node.find("f") is None and node.find("fy") is not None:  # PhotoScan 1.0-1.2
        fx, fy = _num(node.find("fx"), path), _num(node.find("fy"), path)
        cal["f"], cal["b1"], cal["b2"] = fy, fx - fy, _num(node.find("skew"), path)
    proj = node.find("projection")
    cal["type"] = (proj.text if proj is not None else node.attrib.get("type", "frame")).lower()
    cal["line"] = node.line
    return cal


def read_calibration(path) -> dict:
    """A Metashape calibration file (root ``<calibration>``, Tools > Camera Calibration >
    Export) -> dict (see :func:`calibration_to_camera`)."""
    root = _parse(path)
    if root.tag != "calibration":
        raise SurveyError(f"expected a <calibration> root element, found <{root.tag}>.",
                          path, root.line, "Export the calibration from Metashape as XML.")
    return _calibration(root, path)


def calibration_to_camera(cal: dict, path=None, name: str = "") -> CameraModel:
    """Metashape frame calibration -> COLMAP OPENCV / FULL_OPENCV :class:`CameraModel`."""
    line = cal.get("line")
    who = f"sensor {name!r}" if name else "the sensor"
    if cal.get("type", "frame") != "frame":
        raise SurveyError(f"{who} uses the {cal['type']!r} camera type; only 'frame' "
                          "(pinhole) cameras are supported.", path, line,
                          "Convert the images to frame cameras or export undistorted images.")
    beyond_colmap = any(cal.get(t, 0.0) != 0.0 for t in ("b2", "k4", "p3", "p4"))
    if cal.get("width") is None or cal.get("f", 0.0) <= 0:
        raise SurveyError(f"{who} has no focal length or image resolution.", path, line,
                          "Align the photos in Metashape before exporting the cameras.")
    f = cal["f"]
    fx, fy = f + cal.get("b1", 0.0), f
    cx, cy = cal["width"] / 2.0 + cal["cx"], cal["height"] / 2.0 + cal["cy"]
    if beyond_colmap:
        cam = CameraModel("METASHAPE", cal["width"], cal["height"],
                          [fx, fy, cx, cy, cal.get("b2", 0.0)]
                          + [cal.get(t, 0.0) for t in ("k1", "k2", "k3", "k4", "p1", "p2",
                                                       "p3", "p4")])
        cam.validate(path, line, name)
        return cam
    # Metashape P1 pairs with (r^2 + 2x^2) like COLMAP's p2: swap.
    p1, p2 = cal["p2"], cal["p1"]
    if cal.get("k3", 0.0) != 0.0:
        cam = CameraModel("FULL_OPENCV", cal["width"], cal["height"],
                          [fx, fy, cx, cy, cal["k1"], cal["k2"], p1, p2, cal["k3"], 0, 0, 0])
    else:
        cam = CameraModel("OPENCV", cal["width"], cal["height"],
                          [fx, fy, cx, cy, cal["k1"], cal["k2"], p1, p2])
    cam.validate(path, line, name)
    return cam


# ---------------------------------------------------------------------------- poses
def _similarity(node: _Node | None, path, what: str):
    """A chunk/component ``<transform>`` -> (s, R, t); identity when absent."""
    if node is None:
        return 1.0, np.eye(3), np.zeros(3)
    if node.find("rotation") is None and node.find("translation") is None and node.text:
        M = _floats(node, 16, path, what).reshape(4, 4)  # a 4x4 matrix form
        A, t = M[:3, :3], M[:3, 3]
        s = float(np.cbrt(np.linalg.det(A))) if np.linalg.det(A) > 0 else -1.0
        R = A / s if s > 0 else A
        line = node.line
    else:
        rot, tr, sc = node.find("rotation"), node.find("translation"), node.find("scale")
        R = _floats(rot, 9, path, what).reshape(3, 3) if rot is not None else np.eye(3)
        t = _floats(tr, 3, path, what) if tr is not None else np.zeros(3)
        s = _num(sc, path, 1.0)
        line = (rot or node).line
    if not s > 0:
        raise SurveyError(f"the {what} transform has scale {s:g}; it must be > 0.", path,
                          node.line, _REEXPORT)
    check_pose(R, np.zeros(3), path, line, what)
    return s, R, t


def _version(root: _Node, path):
    if root.tag != "document":
        raise SurveyError(f"expected a Metashape <document> root element, found "
                          f"<{root.tag}>.", path, root.line, _REEXPORT)
    ver = root.attrib.get("version", "")
    if ver.split(".")[0] != "1":
        raise SurveyError(f"unsupported Metashape document version {ver!r} (1.x is "
                          "supported).", path, root.line, _REEXPORT)


def _chunk(root: _Node, path) -> _Node:
    chunks = list(root.iter("chunk"))
    if not chunks:
        raise SurveyError("the document has no <chunk>.", path, root.line, _REEXPORT)
    enabled = [c for c in chunks if _enabled(c)]
    return (enabled or chunks)[0]


def read_metashape(path, calibrations: dict | None = None) -> CameraNetwork:
    """Read a Metashape camera XML export into a :class:`CameraNetwork`.

    ``calibrations`` optionally maps a sensor id (int) or label (str) to a calibration
    dict from :func:`read_calibration` that replaces the sensor's own calibration.
    Disabled cameras and cameras without a transform (not aligned) are skipped and
    counted in ``network.skipped``.
    """
    path = os.fspath(path)
    root = _parse(path)
    _version(root, path)
    chunk = _chunk(root, path)
    messages = []
    if len(list(root.iter("chunk"))) > 1:
        messages.append(f"the document has several chunks; read '{chunk.attrib.get('label')}'.")
    chunk_sim = _similarity(chunk.find("transform"), path, "chunk")
    comp_sim = {}
    comps = chunk.find("components")
    for comp in (comps.findall("component") if comps is not None else []):
        tr = comp.find("transform")
        if tr is not None:
            comp_sim[comp.attrib.get("id")] = _similarity(tr, path, "component")

    sensors = {}
    sens_node = chunk.find("sensors")
    for s in (sens_node.findall("sensor") if sens_node is not None else []):
        sid = s.attrib.get("id")
        cals = s.findall("calibration")
        adjusted = [c for c in cals if c.attrib.get("class") == "adjusted"]
        cal = (adjusted or cals or [None])[0]
        override = None
        if calibrations:
            override = calibrations.get(int(sid) if sid and sid.isdigit() else sid,
                                        calibrations.get(s.attrib.get("label")))
        sensors[sid] = (s, cal, override)

    views, skipped, cams_cache = [], {}, {}
    cams = chunk.find("cameras")
    for c in (cams.iter("camera") if cams is not None else []):
        label = c.attrib.get("label", f"camera{c.attrib.get('id')}")
        check_image_name(label, path, c.line)
        if not _enabled(c):
            skipped["disabled"] = skipped.get("disabled", 0) + 1
            continue
        tr = c.find("transform")
        if tr is None or not tr.text:
            skipped["unaligned"] = skipped.get("unaligned", 0) + 1
            continue
        sid = c.attrib.get("sensor_id")
        if sid not in sensors:
            raise SurveyError(f"camera '{label}' refers to sensor {sid!r}, which is not in "
                              "<sensors>.", path, c.line, _REEXPORT)
        if sid not in cams_cache:
            s, cal_node, override = sensors[sid]
            if override is not None:
                cal = dict(override)
            elif cal_node is None:
                raise SurveyError(f"sensor {sid} has no <calibration>.", path, s.line,
                                  "Align the photos in Metashape before exporting.")
            else:
                cal = _calibration(cal_node, path)
            res = s.find("resolution")
            if cal.get("width") is None and res is not None:
                cal["width"], cal["height"] = _resolution(res, path, f"sensor {sid}'s")
            if s.attrib.get("type", "frame") != "frame":
                cal["type"] = s.attrib["type"].lower()
            cams_cache[sid] = calibration_to_camera(cal, path, s.attrib.get("label", sid))
        M = _floats(tr, 16, path, f"camera '{label}'").reshape(4, 4)
        if np.abs(M[3] - [0, 0, 0, 1]).max() > 1e-9:
            raise SurveyError(f"camera '{label}': the last row of the transform is not "
                              "0 0 0 1.", path, tr.line, _REEXPORT)
        check_pose(M[:3, :3], M[:3, 3], path, tr.line, label)
        s_, R_, t_ = comp_sim.get(c.attrib.get("component_id"), chunk_sim)
        Rcw = R_ @ M[:3, :3]                      # camera-to-world rotation
        C = s_ * R_ @ M[:3, 3] + t_               # camera centre in the world frame
        R = Rcw.T
        R, t = check_pose(R, -R @ C, path, tr.line, label)
        cid = c.attrib.get("id")
        views.append(View(label, cams_cache[sid], R, t,
                          image_id=int(cid) if cid and cid.isdigit() else None,
                          camera_id=int(sid) if sid and sid.isdigit() else None))
    if not views:
        raise SurveyError("no aligned, enabled camera in the document "
                          f"(skipped: {skipped or 'none'}).", path, chunk.line,
                          "Align the photos in Metashape, then export the cameras.")
    if comp_sim and chunk.find("transform") is not None:
        messages.append("camera poses use their component's transform into the project frame.")
    return CameraNetwork(views, source=path, format="metashape", skipped=skipped,
                         messages=messages)


# -------------------------------------------------------------------------- markers
def read_markers(path) -> dict:
    """Markers of a Metashape XML: ``{label: {"id", "label", "reference" (3,) or None,
    "reference_enabled", "observations": {camera label: (x, y)}}}``.

    Image measurements are in Metashape pixels (origin at the top-left image corner, as
    :class:`CameraModel`)."""
    path = os.fspath(path)
    root = _parse(path)
    _version(root, path)
    chunk = _chunk(root, path)
    cam_label = {}
    cams = chunk.find("cameras")
    for c in (cams.iter("camera") if cams is not None else []):
        cam_label[c.attrib.get("id")] = c.attrib.get("label", f"camera{c.attrib.get('id')}")
    out, by_id = {}, {}
    mk = chunk.find("markers")
    for m in (mk.findall("marker") if mk is not None else []):
        mid = m.attrib.get("id")
        label = m.attrib.get("label", f"marker{mid}")
        ref = m.find("reference")
        xyz, ref_on = None, False
        if ref is not None and all(k in ref.attrib for k in "xyz"):
            try:
                xyz = np.array([float(ref.attrib[k]) for k in "xyz"])
                if not np.all(np.isfinite(xyz)):
                    raise ValueError
            except ValueError:
                raise SurveyError(f"marker '{label}': the reference is not numeric.", path,
                                  ref.line, _REEXPORT)
            ref_on = _enabled(ref)
        out[label] = {"id": int(mid) if mid and mid.isdigit() else mid, "label": label,
                      "reference": xyz, "reference_enabled": ref_on, "observations": {}}
        by_id[mid] = out[label]
    for frame in chunk.iter("frame"):
        fm = frame.find("markers")
        for m in (fm.findall("marker") if fm is not None else []):
            entry = by_id.get(m.attrib.get("marker_id"))
            if entry is None:
                raise SurveyError(f"marker_id {m.attrib.get('marker_id')!r} is not declared "
                                  "in the chunk's <markers>.", path, m.line, _REEXPORT)
            for loc in m.findall("location"):
                try:
                    xy = (float(loc.attrib["x"]), float(loc.attrib["y"]))
                    if not (np.isfinite(xy[0]) and np.isfinite(xy[1])):
                        raise ValueError
                except (KeyError, ValueError):
                    raise SurveyError("a marker <location> needs numeric x and y.", path,
                                      loc.line, _REEXPORT)
                cid = loc.attrib.get("camera_id")
                entry["observations"][cam_label.get(cid, f"camera{cid}")] = xy
    return out


def marker_residuals(network: CameraNetwork, markers: dict,
                     control_points: dict | None = None) -> dict:
    """Reprojection residuals of markers: project each marker's 3-D position (from
    ``control_points`` {label: xyz}, else the marker's reference) into every view that
    measured it. Returns ``{"markers": {label: {"rms_px", "count", "residuals" (N, 2),
    "views"}}, "rms_px", "count"}`` (residual = projected - measured)."""
    res, all_sq = {}, []
    for label, m in markers.items():
        X = None
        if control_points is not None and label in control_points:
            X = np.asarray(control_points[label], dtype=np.float64)
        elif control_points is None and m.get("reference") is not None:
            X = m["reference"]
        if X is None:
            continue
        rows, names = [], []
        for cam, xy in m["observations"].items():
            try:
                v = network.view(cam)
            except KeyError:
                continue
            px, depth = v.project(X.reshape(1, 3))
            if depth[0] <= 0 or not np.all(np.isfinite(px)):
                continue
            rows.append(px[0] - np.asarray(xy))
            names.append(v.name)
        if not rows:
            continue
        r = np.array(rows)
        sq = (r ** 2).sum(axis=1)
        all_sq.extend(sq)
        res[label] = {"rms_px": float(np.sqrt(sq.mean())), "count": len(rows),
                      "residuals": r, "views": names}
    return {"markers": res, "count": len(all_sq),
            "rms_px": float(np.sqrt(np.mean(all_sq))) if all_sq else float("nan")}
