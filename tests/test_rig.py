"""Tandem thermal/visible rigs (addon.cameras.rig) on a synthetic rig with known offsets."""

from __future__ import annotations

import json
import struct
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from addon.cameras.models import CameraModel
from addon.cameras.network import CameraNetwork, View
from addon.cameras.rig import (
    Rig,
    RigOffset,
    derive_thermal_network,
    estimate_offset,
    exif_time,
    pair_images,
    read_rig,
    read_times_csv,
    write_rig,
)
from addon.errors import SurveyError
from helpers.tiff import exif_tiff

LEVER = np.array([0.07, -0.02, 0.01])
ROLL, PITCH, YAW = 0.8, -1.5, 2.3          # degrees
VIS_CAM = CameraModel("OPENCV", 4000, 3000,
                      [3000.0, 3010.0, 2001.5, 1498.0, -0.05, 0.01, 1e-4, -2e-4])
TH_CAM = CameraModel("OPENCV", 640, 512, [720.0, 722.0, 321.0, 254.5, -0.2, 0.05, 3e-4, 1e-4])


def rx(a):
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def small_rotation(rng, sigma_deg):
    """exp of a random axis-angle vector with per-axis std sigma_deg (Rodrigues)."""
    w = np.radians(rng.normal(0.0, sigma_deg, 3))
    th = np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / max(th, 1e-300)
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def log_rotation(R):
    """Rotation vector (radians) of a rotation matrix with angle < 180 degrees."""
    th = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    return v * (th / np.sin(th) if th > 1e-12 else 1.0)


def dji(i, role):
    return f"DJI_20230101120{i:03d}_{i:04d}_{role}.JPG"


def visible_network(n=12, seed=1):
    """n views on a ring ~10 m around the origin, looking at it with random tilts."""
    rng = np.random.default_rng(seed)
    views = []
    for i in range(n):
        a = 2 * np.pi * i / n
        C = np.array([10 * np.cos(a), 10 * np.sin(a), 3.0 + rng.uniform(-1, 1)])
        z = -C / np.linalg.norm(C)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])       # rows: camera axes in world
        R = small_rotation(rng, 3.0) @ R
        views.append(View(f"images/{dji(i, 'W')}", VIS_CAM, R, -R @ C, image_id=i + 1,
                          camera_id=1))
    return CameraNetwork(views, source="synthetic.txt", format="synthetic")


def dji_pairs(net):
    return [(v.name, f"thermal/{dji(i, 'T')}") for i, v in enumerate(net.views)]


def truth_thermal_view(v: View, R_tv, lever, name="t"):
    """Thermal view built by composing 4x4 camera-to-world matrices (independent path)."""
    T_vt = np.eye(4)                     # thermal camera -> visible camera
    T_vt[:3, :3] = R_tv.T
    T_vt[:3, 3] = lever
    M = v.cam_to_world() @ T_vt          # thermal camera -> world
    R = M[:3, :3].T
    return View(name, TH_CAM, R, -R @ M[:3, 3])


@pytest.fixture
def offset():
    return RigOffset.from_boresight(ROLL, PITCH, YAW, LEVER)


# ---------------------------------------------------------------------------- offset

def test_boresight_matches_documented_axes_and_round_trips(offset):
    R_vt = ry(YAW) @ rx(PITCH) @ rz(ROLL)
    np.testing.assert_allclose(offset.R, R_vt.T, atol=1e-15)
    np.testing.assert_allclose(offset.boresight(), (ROLL, PITCH, YAW), atol=1e-12)
    # positive yaw looks right (+x), positive pitch looks up (-y), positive roll is clockwise
    assert (RigOffset.from_boresight(0, 0, 5).R.T @ [0, 0, 1])[0] > 0.08
    assert (RigOffset.from_boresight(0, 5, 0).R.T @ [0, 0, 1])[1] < -0.08
    assert (RigOffset.from_boresight(5, 0, 0).R.T @ [1, 0, 0])[1] > 0.08
    q = [np.cos(0.1), 0.0, np.sin(0.1), 0.0]            # 0.2 rad about y
    np.testing.assert_allclose(RigOffset.from_quaternion(q, LEVER).R, ry(np.degrees(0.2)),
                               atol=1e-15)
    np.testing.assert_allclose(RigOffset.from_matrix(offset.R, LEVER).R, offset.R)
    with pytest.raises(SurveyError, match="not a rotation"):
        RigOffset.from_matrix(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(SurveyError, match="metres"):
        RigOffset.from_boresight(0, 0, 0, [70.0, -20.0, 10.0])       # millimetres by mistake


def test_derived_views_project_like_a_directly_built_thermal_camera(offset):
    net = visible_network()
    th = derive_thermal_network(net, dji_pairs(net), offset, TH_CAM)
    assert len(th) == 12 and th.format == "rig" and th.skipped == {}
    assert th.views[0].name == f"thermal/{dji(0, 'T')}" and th.views[0].key == dji(0, "T")[:-4]
    rng = np.random.default_rng(7)
    pts = rng.uniform(-1.0, 1.0, (500, 3))
    n_seen = 0
    for v, t in zip(net.views, th.views):
        ref = truth_thermal_view(v, offset.R, LEVER)
        px, depth = t.project(pts)
        px_ref, depth_ref = ref.project(pts)
        seen = np.all(np.isfinite(px_ref), axis=1)
        n_seen += seen.sum()
        assert np.array_equal(seen, np.all(np.isfinite(px), axis=1))
        assert np.abs(px[seen] - px_ref[seen]).max() < 1e-9
        np.testing.assert_allclose(depth, depth_ref, atol=1e-12)
        # the camera-to-world convention the rest of the code uses
        np.testing.assert_allclose(t.center, v.center + v.R.T @ LEVER, atol=1e-12)
        np.testing.assert_allclose(t.cam_to_world(), ref.cam_to_world(), atol=1e-12)
        np.testing.assert_allclose(t.R, offset.R @ v.R, atol=1e-15)
        # a point on the thermal optical axis lands on the thermal principal point
        axis_pt = t.center + 5.0 * (t.R.T @ [0, 0, 1.0])
        np.testing.assert_allclose(t.project(axis_pt)[0][0], [TH_CAM.cx, TH_CAM.cy], atol=1e-9)
    assert n_seen > 5000                   # the points really are in the thermal images
    # the offset is not a no-op: the visible pose alone would miss by many pixels
    v0, t0 = net.views[0], th.views[0]
    wrong = View("w", TH_CAM, v0.R, v0.t).project(pts)[0]
    assert np.nanmax(np.abs(wrong - t0.project(pts)[0])) > 20


def test_scale_and_unregistered_pairs(offset):
    net = visible_network()
    pairs = dji_pairs(net) + [("images/not_aligned_W.JPG", "thermal/not_aligned_T.JPG")]
    th = derive_thermal_network(net, pairs, offset, TH_CAM, scale=2.5)
    assert len(th) == 12 and th.skipped == {"visible image not registered": 1}
    assert any("not_aligned_W" in m for m in th.messages)
    v = net.views[3]
    np.testing.assert_allclose(th.views[3].center, v.center + 2.5 * v.R.T @ LEVER, atol=1e-12)
    with pytest.raises(SurveyError, match="none of the 1 paired"):
        derive_thermal_network(net, pairs[-1:], offset, TH_CAM)
    with pytest.raises(SurveyError, match="parameters"):
        derive_thermal_network(net, pairs, offset, CameraModel("PINHOLE", 640, 512, [1, 2, 3]))


def test_missing_thermal_intrinsics_name_the_rig_file(offset):
    """The error names the rig file (source=, or the Rig's), never the visible network's."""
    net = visible_network()
    net.source = "/survey/sparse/0"
    pairs = dji_pairs(net)
    with pytest.raises(SurveyError, match="intrinsics are missing") as e:
        derive_thermal_network(net, pairs, offset, None, source="/survey/rig.json")
    assert e.value.path == "/survey/rig.json" and "rig file" in str(e.value)
    rig = Rig(offset, None, "/survey/from_rig.json")
    with pytest.raises(SurveyError, match="intrinsics are missing") as e:
        derive_thermal_network(net, pairs, rig)
    assert e.value.path == "/survey/from_rig.json"
    with pytest.raises(SurveyError, match="intrinsics are missing") as e:
        derive_thermal_network(net, pairs, rig, source="/elsewhere/rig.json")
    assert e.value.path == "/elsewhere/rig.json"
    with pytest.raises(SurveyError, match="intrinsics are missing") as e:
        derive_thermal_network(net, pairs, offset, None)
    assert e.value.path is None                       # not the visible network's source
    # bad intrinsics are reported against the rig file too
    with pytest.raises(SurveyError, match="parameters") as e:
        derive_thermal_network(net, pairs, offset, CameraModel("PINHOLE", 640, 512, [1, 2]),
                               source="/survey/rig.json")
    assert e.value.path == "/survey/rig.json"
    # a Rig with intrinsics derives like its offset and camera given apart
    a = derive_thermal_network(net, pairs, Rig(offset, TH_CAM, "/survey/rig.json"), scale=2.0)
    b = derive_thermal_network(net, pairs, offset, TH_CAM, scale=2.0)
    assert [v.name for v in a.views] == [v.name for v in b.views]
    for va, vb in zip(a.views, b.views):
        np.testing.assert_array_equal(va.R, vb.R) and np.testing.assert_array_equal(va.t, vb.t)
        assert va.camera is TH_CAM
    assert a.source == net.source                     # the derived network is the survey's
    # the visible network still names itself when none of its images is registered
    with pytest.raises(SurveyError, match="none of the 1 paired") as e:
        derive_thermal_network(net, [("x_W.JPG", "x_T.JPG")], offset, TH_CAM,
                               source="/survey/rig.json")
    assert e.value.path == "/survey/sparse/0"


# -------------------------------------------------------------------------- estimation

def test_estimate_recovers_exact_offset(offset):
    net = visible_network()
    th = derive_thermal_network(net, dji_pairs(net), offset, TH_CAM)
    est, rep = estimate_offset(net, th, dji_pairs(net))
    np.testing.assert_allclose(est.R, offset.R, atol=1e-12)
    np.testing.assert_allclose(est.lever, LEVER, atol=1e-12)
    assert rep["n_used"] == 12 and rep["rejected"] == [] and rep["rms_position_m"] < 1e-12
    # one joint network holding both image sets works the same; scale is undone
    joint = CameraNetwork(net.views + th.views)
    est2, _ = estimate_offset(joint, joint, dji_pairs(net))
    np.testing.assert_allclose(est2.lever, LEVER, atol=1e-12)
    th3 = derive_thermal_network(net, dji_pairs(net), offset, TH_CAM, scale=3.0)
    np.testing.assert_allclose(estimate_offset(net, th3, dji_pairs(net), scale=3.0)[0].lever,
                               LEVER, atol=1e-12)


def test_estimate_from_noisy_poses_rejects_the_outlier(offset):
    net = visible_network(n=12, seed=3)
    rng = np.random.default_rng(11)
    views = []
    for i, v in enumerate(net.views):
        ref = truth_thermal_view(v, offset.R, LEVER, f"thermal/{dji(i, 'T')}")
        dR = small_rotation(rng, 0.005)                      # 0.005 deg per axis
        dC = rng.normal(0.0, 0.002, 3)                       # 2 mm per axis
        if i == 5:                                           # a badly aligned thermal image
            dR, dC = rx(1.0) @ rz(0.5), np.array([0.25, 0.0, -0.1])
        R = dR @ ref.R
        views.append(View(ref.name, TH_CAM, R, -R @ (ref.center + dC)))
    th = CameraNetwork(views)
    pairs = dji_pairs(net) + [("images/missing_W.JPG", "thermal/missing_T.JPG")]
    est, rep = estimate_offset(net, th, pairs)
    assert rep["rejected"] == [net.views[5].name] and rep["n_used"] == 11
    assert rep["pairs"][net.views[5].name]["rotation_deg"] > 1.0
    assert not rep["pairs"][net.views[5].name]["inlier"]
    assert rep["missing"] == [pairs[-1]]
    ang = np.degrees(np.arccos(np.clip((np.trace(est.R @ offset.R.T) - 1) / 2, -1, 1)))
    assert ang < 0.01                                        # degrees
    assert np.linalg.norm(est.lever - LEVER) < 0.003         # metres (3 mm)
    assert 0.0005 < rep["rms_position_m"] < 0.01 and rep["rms_rotation_deg"] < 0.02
    # a proper rotation mean: for small spreads the chordal L2 mean equals the mean of the
    # rotation vectors about the truth (to third order), which no single pair does
    Ri = [t.R @ v.R.T for i, (v, t) in enumerate(zip(net.views, th.views)) if i != 5]
    w = np.mean([log_rotation(r @ offset.R.T) for r in Ri], axis=0)
    assert np.linalg.norm(log_rotation(est.R @ offset.R.T) - w) < 1e-9          # radians
    assert min(np.linalg.norm(log_rotation(r @ est.R.T)) for r in Ri) > 1e-6
    np.testing.assert_allclose(est.lever, np.mean([v.R @ (t.center - v.center) for i, (v, t)
                                                   in enumerate(zip(net.views, th.views))
                                                   if i != 5], axis=0), atol=1e-15)
    # without rejection the outlier drags the estimate well past these tolerances
    bad, rep_all = estimate_offset(net, th, pairs, reject=1e9)
    assert rep_all["rejected"] == [] and np.linalg.norm(bad.lever - LEVER) > 0.01


def test_estimate_needs_pairs(offset):
    net = visible_network()
    th = derive_thermal_network(net, dji_pairs(net), offset, TH_CAM)
    with pytest.raises(SurveyError, match="only 1 image pair"):
        estimate_offset(net, th, dji_pairs(net)[:1])
    with pytest.raises(SurveyError, match="only 0 image pair"):
        estimate_offset(net, th, [("a.jpg", "b.jpg")], min_pairs=1)
    est, rep = estimate_offset(net, th, dji_pairs(net)[:1], min_pairs=1)
    np.testing.assert_allclose(est.lever, LEVER, atol=1e-12)


# ----------------------------------------------------------------------------- pairing

def test_pair_dji_names():
    vis = [f"images/{dji(i, 'W')}" for i in range(5)] + [dji(9, "W"), dji(2, "Z")]
    th = [f"thermal/{dji(i, 'T').lower()[:-4]}.tiff" for i in (4, 3, 2, 1, 0)] + [dji(7, "T")]
    p = pair_images(vis, th)
    assert dict(p.pairs) == {vis[i]: f"thermal/{dji(i, 'T').lower()[:-4]}.tiff"
                             for i in range(5)}
    assert p.unpaired_visible == [dji(9, "W"), dji(2, "Z")]
    assert p.unpaired_thermal == [dji(7, "T")]
    assert any(dji(2, "Z") in m for m in p.messages)
    assert list(p) == p.pairs and len(p) == 5 and p.dt is None
    # V and Z visible variants pair too when they are the only visible image
    assert pair_images([dji(1, "V"), dji(2, "Z")], [dji(2, "T"), dji(1, "T")]).pairs == \
        [(dji(1, "V"), dji(1, "T")), (dji(2, "Z"), dji(2, "T"))]


def test_pair_flir_names():
    vis = ["FLIR0001.jpg", "DC_0002.JPG", "20180807_111529_817.JPG", "vis/FLIR0004.jpg"]
    th = ["FLIR0001_R.tiff", "IR_0002.jpg", "20180807_111529_817_R.JPG", "FLIR0005_R.JPG"]
    p = pair_images(vis, th)
    assert p.pairs == list(zip(vis[:3], th[:3]))
    assert p.unpaired_visible == ["vis/FLIR0004.jpg"] and p.unpaired_thermal == ["FLIR0005_R.JPG"]
    # Duo Pro R TIFF thermal: same stem, other extension
    assert pair_images(["a/20180807_111529_817.JPG"], ["b/20180807_111529_817.TIFF"]).pairs == \
        [("a/20180807_111529_817.JPG", "b/20180807_111529_817.TIFF")]


def test_pair_by_time():
    vis = [f"DJI_{i:04d}.JPG" for i in range(1, 11, 2)]          # XT2: one sequence
    th = [f"DJI_{i:04d}.JPG" for i in range(2, 13, 2)] + ["late.tiff"]
    t_vis = [0.0, 2.0, 4.0, 6.0, 8.0]
    t_th = [0.1, 2.05, 2.3, 6.9, 8.0, 11.0]                       # 6.9: 0.9 s gap
    times = (dict(zip(vis, t_vis)), dict(zip(th, t_th)))
    p = pair_images(vis, th, mode="time", times=times)
    assert p.pairs == [(vis[0], th[0]), (vis[1], th[1]), (vis[4], th[4])]
    np.testing.assert_allclose(p.dt, [0.1, 0.05, 0.0], atol=1e-12)
    assert p.unpaired_visible == [vis[2], vis[3]]
    assert p.unpaired_thermal == [th[2], th[3], th[5], "late.tiff"]
    assert any("no capture time" in m for m in p.messages)
    # datetimes, one shared dict, a clock offset and a wider window
    t0 = datetime(2023, 1, 1, 12, 0, 0)
    names_v, names_t = ["v1.jpg", "v2.jpg"], ["t1.tif", "t2.tif"]
    times = {"v1.jpg": t0, "v2.jpg": t0 + timedelta(seconds=3),
             "t1.tif": t0 + timedelta(seconds=60.2), "t2.tif": t0 + timedelta(seconds=63.4)}
    p = pair_images(names_v, ["x/t2.tif", "x/t1.tif"], mode="time", times=times,
                    time_offset=60.0)
    assert p.pairs == [("v1.jpg", "x/t1.tif"), ("v2.jpg", "x/t2.tif")]
    assert pair_images(names_v, names_t, mode="time", times=times).pairs == []
    with pytest.raises(SurveyError, match="capture times"):
        pair_images(names_v, names_t, mode="time")


def test_read_times_csv(tmp_path):
    f = tmp_path / "times.csv"
    f.write_text("name,time\n# a comment\nDJI_0001.JPG,12.5\n\n"
                 "DJI_0002.JPG, 2023:01:01 12:00:00.250\n"
                 "\"a,b.tif\",2023-01-01T12:00:01+00:00\n", encoding="utf-8")
    t = read_times_csv(f)
    assert t["DJI_0001.JPG"] == 12.5
    assert t["DJI_0002.JPG"] == datetime(2023, 1, 1, 12, 0, 0, 250000)
    assert t["a,b.tif"] == datetime(2023, 1, 1, 12, 0, 1, tzinfo=timezone.utc)
    f.write_text("a.jpg,1.0\nb.jpg,noon\n", encoding="utf-8")
    with pytest.raises(SurveyError) as e:
        read_times_csv(f)
    assert e.value.path == str(f) and e.value.line == 2 and "noon" in str(e.value)


def test_exif_time_tiff_and_jpeg(tmp_path):
    tif = tmp_path / "IR_0001.tiff"
    tif.write_bytes(exif_tiff(b"2023:01:01 12:00:05", b"25"))
    assert exif_time(tif) == datetime(2023, 1, 1, 12, 0, 5, 250000)
    tz = tmp_path / "IR_tz.tiff"
    tz.write_bytes(exif_tiff(b"2023:01:01 14:00:05", None, tz=b"+02:00"))
    assert exif_time(tz) == datetime(2023, 1, 1, 12, 0, 5, tzinfo=timezone.utc)
    import tifffile
    assert tifffile.imread(tif).shape == (1, 1)              # a real TIFF
    for big in (False, True):
        blob = exif_tiff(b"2023:01:01 12:00:05", b"7", big_endian=big)
        app1 = b"Exif\x00\x00" + blob
        jpg = tmp_path / f"DC_0001_{big}.jpg"
        app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00" + b"\x00" * 9
        app1 = b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1
        jpg.write_bytes(b"\xff\xd8" + app0 + app1 + b"\xff\xd9")
        assert exif_time(jpg) == datetime(2023, 1, 1, 12, 0, 5, 700000)
    # pairing from these times
    times = {"DC_0001_False.jpg": exif_time(tmp_path / "DC_0001_False.jpg"),
             "IR_0001.tiff": exif_time(tif)}
    assert pair_images(["DC_0001_False.jpg"], ["IR_0001.tiff"], mode="time",
                       times=times).dt == pytest.approx([-0.45])
    bare = tmp_path / "bare.jpg"
    bare.write_bytes(b"\xff\xd8\xff\xd9")
    with pytest.raises(SurveyError, match="no EXIF capture time") as e:
        exif_time(bare)
    assert e.value.path == str(bare)
    (tmp_path / "x.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(SurveyError, match="CSV"):
        exif_time(tmp_path / "x.png")


# ---------------------------------------------------------------------------- rig file

def test_rig_file_round_trip(tmp_path, offset):
    path = tmp_path / "rig.json"
    write_rig(path, offset, TH_CAM)
    rig = read_rig(path)
    np.testing.assert_allclose(rig.offset.R, offset.R, atol=1e-14)
    np.testing.assert_allclose(rig.offset.lever, LEVER, atol=0)
    assert rig.thermal_camera == TH_CAM and rig.source == str(path)
    data = json.loads(path.read_text())
    assert data["boresight_deg"] == pytest.approx({"roll": ROLL, "pitch": PITCH, "yaw": YAW})
    # rotation matrix and quaternion forms, no intrinsics
    path.write_text(json.dumps({"lever_arm_m": [0, 0, 0.05], "rotation": rz(90).tolist()}))
    rig = read_rig(path)
    np.testing.assert_allclose(rig.offset.R, rz(90), atol=1e-15)
    assert rig.thermal_camera is None
    path.write_text(json.dumps({"lever_arm_m": [0, 0, 0], "quaternion": [1, 0, 0, 0]}))
    np.testing.assert_allclose(read_rig(path).offset.R, np.eye(3))


@pytest.mark.parametrize("data, words", [
    ({"boresight_deg": {"roll": 0, "pitch": 0, "yaw": 0}}, ["lever_arm_m", "metres"]),
    ({"lever_arm_m": [0.07, 0.01], "boresight_deg": {}}, ["lever_arm_m", "three"]),
    ({"lever_arm_m": [0, 0, 0], "rotation": [[1, 0, 0], [0, 1, 0], [0, 0.5, 1]]},
     ["rotation", "not a rotation matrix"]),
    ({"lever_arm_m": [0, 0, 0], "rotation": [[1, 0], [0, 1]]}, ["rotation", "3x3"]),
    ({"lever_arm_m": [0, 0, 0]}, ["boresight_deg", "none"]),
    ({"lever_arm_m": [0, 0, 0], "boresight_deg": {"rol": 1}}, ["boresight_deg", "not valid"]),
    ({"lever_arm_m": [0, 0, 0], "boresight_deg": {}, "quaternion": [1, 0, 0, 0]},
     ["exactly one"]),
    ({"lever_arm": [0, 0, 0], "boresight_deg": {}}, ["unknown key", "lever_arm"]),
    ({"lever_arm_m": [0, 0, 0], "boresight_deg": {},
      "thermal_camera": {"model": "PINHOLE", "width": 640, "height": 512, "params": [700, 1]}},
     ["thermal_camera", "parameters"]),
])
def test_rig_file_errors_name_file_and_key(tmp_path, data, words):
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(data))
    with pytest.raises(SurveyError) as e:
        read_rig(path)
    assert e.value.path == str(path) and str(path) in str(e.value)
    for w in words:
        assert w in str(e.value)
    assert e.value.hint


def test_rig_file_bad_json_and_missing_file(tmp_path):
    path = tmp_path / "rig.json"
    path.write_text('{\n  "lever_arm_m": [0, 0, 0],\n  "boresight_deg": {roll: 1}\n}')
    with pytest.raises(SurveyError, match="not valid JSON") as e:
        read_rig(path)
    assert e.value.line == 3
    with pytest.raises(SurveyError, match="does not exist"):
        read_rig(tmp_path / "nope.json")


def test_exif_subseconds_as_a_fraction():
    """EXIF SubSecTime holds the digits after the decimal point ("05" = 0.05 s); Workswell
    writes a fraction ("769/1000" = 0.769 s), read as such (not as 0.7691 s)."""
    from addon.cameras.rig import exif_time
    from helpers.env import dunr

    t = exif_time(dunr("tir", "22-18-41-880-radiometric.tiff"))
    assert (t.hour, t.minute, t.second, t.microsecond) == (22, 18, 41, 769000)
