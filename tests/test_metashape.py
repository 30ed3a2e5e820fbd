"""Metashape camera XML reader (addon/cameras/metashape.py)."""

import csv
import os

import numpy as np
import pytest

from addon.cameras.metashape import (
    calibration_to_camera,
    marker_residuals,
    read_calibration,
    read_markers,
    read_metashape,
)
from addon.errors import SurveyError
from helpers.env import dunr


def _rot(ax, ang):
    ax = np.asarray(ax, float) / np.linalg.norm(ax)
    K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


def _manual_project(Xw, Rcw, C, cal):
    """Independent implementation of the manual's frame-camera formula."""
    Xc = (np.atleast_2d(Xw) - C) @ Rcw  # Rcw.T @ (X - C)
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    r2 = x * x + y * y
    rad = 1 + cal["k1"] * r2 + cal["k2"] * r2**2 + cal["k3"] * r2**3
    xp = x * rad + cal["p1"] * (r2 + 2 * x * x) + 2 * cal["p2"] * x * y
    yp = y * rad + cal["p2"] * (r2 + 2 * y * y) + 2 * cal["p1"] * x * y
    u = cal["w"] * 0.5 + cal["cx"] + xp * cal["f"] + xp * cal["b1"]
    v = cal["h"] * 0.5 + cal["cy"] + yp * cal["f"]
    return np.stack([u, v], axis=1)


SENSORS = [
    dict(w=640, h=512, f=770.0, cx=-7.4, cy=1.75, b1=0.8, k1=-0.04, k2=0.37, k3=-0.2,
         p1=-6e-4, p2=9e-5),
    dict(w=994, h=663, f=1013.0, cx=3.0, cy=-2.0, b1=0.0, k1=0.01, k2=0.0, k3=0.0,
         p1=2e-3, p2=-1e-3),
]
CHUNK = dict(R=_rot([0.3, -1, 0.5], 1.1), t=np.array([999.6, 1002.9, 101.1]), s=0.7488)


def _poses():
    rng = np.random.default_rng(1)
    out = []
    for i in range(5):
        Rc = _rot(rng.normal(size=3), rng.uniform(0.1, 0.5))   # camera-to-chunk
        tc = rng.normal(size=3) * 2
        out.append((Rc, tc))
    return out


def _xml(extra_cameras="", version="1.2.0", chunk_rot=None):
    R = CHUNK["R"] if chunk_rot is None else chunk_rot
    fmt = lambda a: " ".join(repr(float(v)) for v in np.ravel(a))  # noqa: E731
    s = [f'<?xml version="1.0" encoding="UTF-8"?>\n<document version="{version}">',
         '<chunk label="c" enabled="true"><sensors next_id="2">']
    for i, c in enumerate(SENSORS):
        s.append(f'<sensor id="{i}" label="s{i}" type="frame">'
                 f'<resolution width="{c["w"]}" height="{c["h"]}"/>'
                 f'<calibration type="frame" class="initial"><resolution width="{c["w"]}" '
                 f'height="{c["h"]}"/><f>1</f></calibration>'
                 f'<calibration type="frame" class="adjusted">'
                 f'<resolution width="{c["w"]}" height="{c["h"]}"/>'
                 + "".join(f"<{k}>{c[k]!r}</{k}>" for k in
                           ("f", "cx", "cy", "b1", "k1", "k2", "k3", "p1", "p2"))
                 + "</calibration></sensor>")
    s.append('</sensors><cameras>')
    for i, (Rc, tc) in enumerate(_poses()):
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = Rc, tc
        s.append(f'<camera id="{i}" sensor_id="{i % 2}" label="img{i}">'
                 f'<transform>{fmt(M)}</transform></camera>')
    s.append(extra_cameras)
    s.append(f'</cameras><transform><rotation>{fmt(R)}</rotation>'
             f'<translation>{fmt(CHUNK["t"])}</translation><scale>{CHUNK["s"]!r}</scale>'
             '</transform></chunk></document>')
    return "\n".join(s)


def _write(tmp_path, text, name="cams.xml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_roundtrip_poses_and_projection(tmp_path):
    extra = ('<camera id="10" sensor_id="0" label="off" enabled="false"><transform>'
             + " ".join(["1", "0", "0", "0"] * 3) + ' 0 0 0 1</transform></camera>'
             '<camera id="11" sensor_id="0" label="unaligned"/>'
             '<camera id="12" sensor_id="1" label="off0" enabled="0"/>')
    net = read_metashape(_write(tmp_path, _xml(extra)))
    assert len(net) == 5
    assert net.skipped == {"disabled": 2, "unaligned": 1}
    assert net.format == "metashape"
    rng = np.random.default_rng(7)
    for i, (Rc, tc) in enumerate(_poses()):
        v = net.view(f"img{i}")
        assert v.image_id == i and v.camera_id == i % 2
        Rcw = CHUNK["R"] @ Rc
        C = CHUNK["s"] * CHUNK["R"] @ tc + CHUNK["t"]
        np.testing.assert_allclose(v.R, Rcw.T, atol=1e-9)
        np.testing.assert_allclose(v.center, C, atol=1e-9)
        # points in front of the camera, spread over the image
        d = np.column_stack([rng.uniform(-0.35, 0.35, 50), rng.uniform(-0.3, 0.3, 50),
                             np.ones(50)])
        X = C + (d * rng.uniform(2, 20, (50, 1))) @ Rcw.T
        cal = SENSORS[i % 2]
        px, depth = v.project(X)
        assert np.all(depth > 0)
        np.testing.assert_allclose(px, _manual_project(X, Rcw, C, cal), atol=1e-6)
        # and back: rays through those pixels hit the points
        o, dirs = v.rays(px)
        w = X - o
        np.testing.assert_allclose(np.cross(w, dirs), 0, atol=1e-6 * np.abs(w).max())


def test_p1_p2_order_matters(tmp_path):
    """A pure-P1 lens shifts x' by P1 (r^2 + 2x^2): check the sign/axis, not just symmetry."""
    cal = dict(width=100, height=100, f=100.0, cx=0, cy=0, b1=0, b2=0, k1=0, k2=0, k3=0,
               k4=0, p1=0.01, p2=0.0, p3=0, p4=0)
    cam = calibration_to_camera(cal)
    px = cam.img_from_cam(np.array([[0.5, 0.0, 1.0]]))[0]
    # x' = 0.5 + 0.01 * (0.25 + 0.5) = 0.5075 ; y' = 0 + 2*P2*x*y = 0
    np.testing.assert_allclose(px, [50 + 50.75, 50.0], atol=1e-9)


def _metashape_pixel(cal, P):
    """Agisoft's frame-camera formula, written out (camera-frame points P (N, 3))."""
    x, y = P[:, 0] / P[:, 2], P[:, 1] / P[:, 2]
    r2 = x * x + y * y
    rad = 1 + cal["k1"] * r2 + cal["k2"] * r2 ** 2 + cal["k3"] * r2 ** 3 + cal["k4"] * r2 ** 4
    tan = 1 + cal["p3"] * r2 + cal["p4"] * r2 ** 2
    xd = x * rad + (cal["p1"] * (r2 + 2 * x * x) + 2 * cal["p2"] * x * y) * tan
    yd = y * rad + (cal["p2"] * (r2 + 2 * y * y) + 2 * cal["p1"] * x * y) * tan
    u = cal["width"] * 0.5 + cal["cx"] + xd * cal["f"] + xd * cal["b1"] + yd * cal["b2"]
    v = cal["height"] * 0.5 + cal["cy"] + yd * cal["f"]
    return np.stack([u, v], 1)


def test_terms_beyond_colmap_use_the_metashape_model(tmp_path):
    """B2 (skew), K4, P3, P4: no COLMAP model has them; they come in as METASHAPE, which
    projects exactly as Agisoft's formula and unprojects back (rays, Blender backgrounds)."""
    cal = dict(width=640, height=512, f=770.0, cx=-7.4, cy=1.75, b1=3.2, b2=0.9, k1=-0.04,
               k2=0.37, k3=-0.2, k4=0.08, p1=-6.4e-3, p2=9.3e-4, p3=0.5, p4=-0.4)
    cam = calibration_to_camera(cal)
    assert cam.model == "METASHAPE"
    rng = np.random.default_rng(3)
    P = np.c_[rng.uniform(-0.38, 0.38, (2000, 2)), np.ones(2000)] * rng.uniform(1, 60, (2000, 1))
    np.testing.assert_allclose(cam.img_from_cam(P), _metashape_pixel(cal, P), atol=1e-9)
    d = P / np.linalg.norm(P, axis=1, keepdims=True)
    np.testing.assert_allclose(cam.rays(_metashape_pixel(cal, P)), d, atol=1e-9)
    # each term matters (so the test can fail)
    for t in ("b2", "k4", "p3", "p4"):
        off = _metashape_pixel(dict(cal, **{t: 0.0}), P)
        assert np.abs(off - cam.img_from_cam(P)).max() > 1e-3, t   # >> the 1e-9 above
    # without those terms it stays COLMAP's OPENCV / FULL_OPENCV
    plain = calibration_to_camera(dict(cal, b2=0.0, k4=0.0, p3=0.0, p4=0.0))
    assert plain.model == "FULL_OPENCV"
    np.testing.assert_allclose(plain.img_from_cam(P),
                               _metashape_pixel(dict(cal, b2=0.0, k4=0.0, p3=0.0, p4=0.0), P),
                               atol=1e-9)
    with pytest.raises(SurveyError, match="no COLMAP equivalent"):
        cam.to_pycolmap()


def test_bad_input(tmp_path):
    with pytest.raises(SurveyError, match="does not exist"):
        read_metashape(str(tmp_path / "nope.xml"))
    bad = _xml().replace("</cameras>", "</camera>", 1)
    with pytest.raises(SurveyError) as e:
        read_metashape(_write(tmp_path, bad))
    assert e.value.line is not None and e.value.line > 1 and "malformed" in str(e.value)
    with pytest.raises(SurveyError, match="version"):
        read_metashape(_write(tmp_path, _xml(version="2.0.0")))
    with pytest.raises(SurveyError, match="rotation"):
        read_metashape(_write(tmp_path, _xml(chunk_rot=np.diag([1.0, 1.0, -1.0]))))
    with pytest.raises(SurveyError, match="rotation"):
        read_metashape(_write(tmp_path, _xml(chunk_rot=np.eye(3) * 1.1)))
    cam_bad = ('<camera id="20" sensor_id="0" label="sheared"><transform>'
               '1 0.3 0 0 0 1 0 0 0 0 1 0 0 0 0 1</transform></camera>')
    with pytest.raises(SurveyError, match="sheared"):
        read_metashape(_write(tmp_path, _xml(cam_bad)))
    with pytest.raises(SurveyError, match="<document>"):
        read_metashape(_write(tmp_path, "<calibration/>"))


@pytest.mark.parametrize("label", ["../secret/secret.png", "sub/../../x.png", "/etc/x.png",
                                   "C:/photos/x.png", "..\\x.png", "\\\\server\\x.png", ""])
def test_camera_labels_that_leave_the_image_folder_are_refused(tmp_path, label):
    """A camera label is an image name: one that points outside the image folder refuses the
    survey, naming the XML and the camera's line (nothing outside --images is read)."""
    text = _xml().replace('label="img2"', f'label="{label}"')
    path = _write(tmp_path, text)
    with pytest.raises(SurveyError) as e:
        read_metashape(path)
    assert "outside the image folder" in str(e.value) and e.value.path == path
    assert e.value.line == text.splitlines().index(
        next(ln for ln in text.splitlines() if f'label="{label}"' in ln)) + 1


def test_camera_labels_with_subfolders_are_fine(tmp_path):
    text = _xml().replace('label="img2"', 'label="flight 1/img2.tif"')
    assert "flight 1/img2.tif" in [v.name for v in read_metashape(_write(tmp_path, text)).views]


def test_real_dunr_import():
    path = dunr("DUNR-ImgCoords-TIR.xml")
    net = read_metashape(path)
    # 45 aligned TIR cameras, all on sensor 0 (640x512); sensor 1 (994x663 RGB) is unused.
    assert len(net) == 45 and net.skipped == {}
    assert net.common_size() == (640, 512)
    assert {v.camera_id for v in net.views} == {0}
    cam = net.views[0].camera
    assert cam.model == "OPENCV"
    np.testing.assert_allclose(cam.params[:4], [773.73270872853072] * 2 + [320, 256])
    tifs = {os.path.splitext(f)[0] for f in os.listdir(dunr("tir"))}
    assert {v.name for v in net.views} == tifs
    # markers against the total-station control: a few pixels (thermal, 640x512)
    markers = read_markers(path)
    assert sorted(markers) == ["P1", "P2", "P3", "P4", "P5", "P6"]
    assert sum(len(m["observations"]) for m in markers.values()) == 60
    with open(dunr("DUNR-GeomControl.csv")) as fh:
        gcp = {r["Point ID"]: [float(r["Easting (X)(m)"]), float(r["Northing (Y)(m)"]),
                               float(r["Height (Z)(m)"])] for r in csv.DictReader(fh)}
    res = marker_residuals(net, markers, gcp)
    assert res["count"] == 60
    assert res["rms_px"] < 5.0, res["rms_px"]
    # the chunk's own marker references agree with the CSV
    for k, m in markers.items():
        np.testing.assert_allclose(m["reference"], gcp[k], atol=1e-6)


def test_real_dunr_calibration_file():
    cal = read_calibration(dunr("DUNR-GeoCamCal-TIR.xml"))
    assert (cal["width"], cal["height"]) == (640, 512)
    cam = calibration_to_camera(cal)
    np.testing.assert_allclose(cam.params[2:4], [320 - 7.4152602539158226,
                                                 256 + 1.7547809346120151])
    # swapped: COLMAP p1 = Metashape P2
    np.testing.assert_allclose(cam.params[6:8], [9.3220444877214486e-05,
                                                 -0.00063888289217806245])
    net = read_metashape(dunr("DUNR-ImgCoords-TIR.xml"),
                         calibrations={0: cal})
    assert net.views[0].camera == cam


def _metashape_project(xml_path, gcp):
    """Independent of addon.cameras.metashape: the marker projections by Agisoft's frame-camera
    model (Metashape user manual, appendix "Camera models") from the XML's own numbers.

    chunk point X_c = R^T (X - T) / s (component transform: rotation R, translation T,
    scale s); camera point = inverse(camera transform) X_c; x = X/Z, y = Y/Z, r² = x² + y²;
    x' = x (1 + K1 r² + K2 r⁴ + K3 r⁶ + K4 r⁸) + (P1 (r² + 2x²) + 2 P2 x y) (1 + P3 r² + P4 r⁴)
    y' = y (1 + K1 r² + ...) + (P2 (r² + 2y²) + 2 P1 x y) (1 + P3 r² + P4 r⁴)
    u = w/2 + cx + x' f + x' B1 + y' B2,  v = h/2 + cy + y' f   (pixels, origin at the
    image's top-left corner). Returns {(marker label, camera label): (u, v, measured u, v)}."""
    import xml.etree.ElementTree as ET

    root = ET.parse(xml_path).getroot()
    chunk = root.find("chunk")
    sensors = {}
    for s in chunk.find("sensors"):
        cal = s.find("calibration")
        res = cal.find("resolution")
        get = (lambda k: float(cal.findtext(k)) if cal.find(k) is not None else 0.0)
        sensors[s.get("id")] = dict(
            w=float(res.get("width")), h=float(res.get("height")),
            **{k: get(k) for k in ("f", "cx", "cy", "k1", "k2", "k3", "k4", "p1", "p2", "p3",
                                   "p4", "b1", "b2")})
    comp = chunk.find("components").find("component").find("transform")
    R = np.array(comp.findtext("rotation").split(), float).reshape(3, 3)
    T = np.array(comp.findtext("translation").split(), float)
    s = float(comp.findtext("scale"))
    cams = {}
    for c in chunk.find("cameras"):
        tr = c.find("transform")
        if tr is None or not tr.text:
            continue
        cams[c.get("id")] = (c.get("label"), c.get("sensor_id"),
                             np.linalg.inv(np.array(tr.text.split(), float).reshape(4, 4)))
    labels = {m.get("id"): m.get("label") for m in chunk.find("markers")}
    out = {}
    for m in chunk.find("frames").find("frame").find("markers"):
        label = labels[m.get("marker_id")]
        Xc = R.T @ (np.asarray(gcp[label]) - T) / s
        for loc in m.findall("location"):
            if loc.get("camera_id") not in cams:
                continue
            name, sid, inv = cams[loc.get("camera_id")]
            k = sensors[sid]
            P = inv @ np.append(Xc, 1.0)
            x, y = P[0] / P[2], P[1] / P[2]
            r2 = x * x + y * y
            rad = 1 + k["k1"] * r2 + k["k2"] * r2 ** 2 + k["k3"] * r2 ** 3 + k["k4"] * r2 ** 4
            tan = 1 + k["p3"] * r2 + k["p4"] * r2 ** 2
            xd = x * rad + (k["p1"] * (r2 + 2 * x * x) + 2 * k["p2"] * x * y) * tan
            yd = y * rad + (k["p2"] * (r2 + 2 * y * y) + 2 * k["p1"] * x * y) * tan
            u = k["w"] * 0.5 + k["cx"] + xd * k["f"] + xd * k["b1"] + yd * k["b2"]
            v = k["h"] * 0.5 + k["cy"] + yd * k["f"]
            out[(label, name)] = (u, v, float(loc.get("x")), float(loc.get("y")))
    return out


def test_real_dunr_marker_residuals_equal_metashape_model():
    """The residuals the import reports (through our camera network and lens model) are the
    ones Metashape's own camera model gives with the XML's calibration and transforms."""
    path = dunr("DUNR-ImgCoords-TIR.xml")
    with open(dunr("DUNR-GeomControl.csv")) as fh:
        gcp = {r["Point ID"]: [float(r["Easting (X)(m)"]), float(r["Northing (Y)(m)"]),
                               float(r["Height (Z)(m)"])] for r in csv.DictReader(fh)}
    ref = _metashape_project(path, gcp)
    assert len(ref) == 60
    res = marker_residuals(read_metashape(path), read_markers(path), gcp)
    got = {}
    for label, m in res["markers"].items():
        for name, r in zip(m["views"], m["residuals"]):
            got[(label, os.path.splitext(name)[0])] = r
    assert len(got) == len(ref)
    for key, (u, v, mu, mv) in ref.items():
        np.testing.assert_allclose(got[key], [u - mu, v - mv], atol=1e-6, err_msg=str(key))
    sq = [(u - mu) ** 2 + (v - mv) ** 2 for u, v, mu, mv in ref.values()]
    assert res["rms_px"] == pytest.approx(np.sqrt(np.mean(sq)), abs=1e-9)
