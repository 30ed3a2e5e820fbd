"""COLMAP reader (addon.cameras.colmap): models written by pycolmap 4.2.1 itself, then read back and
compared with pycolmap's own view of the same files. No bpy.

Bad files are made by editing what pycolmap wrote, byte by byte (binary) or token by token
(text), with the COLMAP layouts spelled out in the helpers below (independent of
addon.cameras.colmap, so a wrong layout there cannot hide behind the same mistake here).
"""

from __future__ import annotations

import os
import shutil
import struct

import numpy as np
import pycolmap
import pytest

from addon.cameras import colmap as colmap_mod
from addon.cameras.colmap import MODEL_IDS, MODEL_PARAM_COUNT, find_model, read_colmap
from addon.cameras.models import MODEL_PARAMS, CameraModel
from addon.cameras.network import CameraNetwork, View
from addon.errors import SurveyError
from addon.geometry import box_mesh
from helpers.synthetic import ring_network, surface_points, write_colmap

W, H = 640, 512
CAM_A = CameraModel("OPENCV", W, H, [500.0, 505.0, 320.5, 255.5, -0.1, 0.01, 0.001, -0.0005])
CAM_B = CameraModel("SIMPLE_RADIAL", 480, 640, [612.25, 240.75, 321.0, -0.02])

#: COLMAP model id -> number of parameters, from pycolmap (for the layout helpers).
NPARAMS = {int(m.value): len(pycolmap.Camera.create_from_model_id(1, m, 100.0, 64, 48).params)
           for k, m in pycolmap.CameraModelId.__members__.items() if k != "INVALID"}


# --------------------------------------------------------------------------- networks

def make_network(n: int = 6, n_points: int = 80, seed: int = 0, cameras=(CAM_A,),
                 prefix: str = "IMG_") -> CameraNetwork:
    """Ring of n views (cameras alternate between ``cameras``) around the box, with sparse
    points on the box surface and random colours."""
    base = ring_network(cameras[0], n=n, seed=seed, prefix=prefix)
    views = [View(v.name, cameras[i % len(cameras)], v.R, v.t, image_id=v.image_id,
                  camera_id=i % len(cameras) + 1) for i, v in enumerate(base.views)]
    V, F = box_mesh()
    pts = surface_points(V, F, n_points, seed=seed)
    cols = np.random.default_rng(seed).integers(0, 256, (n_points, 3)).astype(np.uint8)
    return CameraNetwork(views, pts, cols, format="synthetic")


def write_tracked(net: CameraNetwork, out: str, binary: bool = True) -> str:
    """Like synthetic.write_colmap, but every image carries its 2D observations and every
    sparse point its track (so images.bin has POINTS2D and points3D.bin has tracks)."""
    os.makedirs(out, exist_ok=True)
    rec = pycolmap.Reconstruction()
    cam_ids = {}
    for v in net.views:
        if v.camera not in cam_ids:
            cam_ids[v.camera] = len(cam_ids) + 1
            rec.add_camera_with_trivial_rig(v.camera.to_pycolmap(cam_ids[v.camera]))
    obs: dict[int, list[tuple[int, int]]] = {}
    for v in net.views:
        px, depth = v.project(net.points)
        ok = (depth > 0) & np.all(np.isfinite(px), axis=1) & (px[:, 0] >= 0) & \
            (px[:, 1] >= 0) & (px[:, 0] < v.camera.width) & (px[:, 1] < v.camera.height)
        idx = np.flatnonzero(ok)
        assert len(idx) > 3
        img = pycolmap.Image(name=v.name, keypoints=px[idx], camera_id=cam_ids[v.camera],
                             image_id=v.image_id)
        rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(pycolmap.Rotation3d(v.R), v.t))
        for k, j in enumerate(idx):
            obs.setdefault(int(j), []).append((v.image_id, k))
    for j, (p, c) in enumerate(zip(net.points, net.colors)):
        track = pycolmap.Track()
        for image_id, k in obs.get(j, []):
            track.add_element(image_id, k)
        rec.add_point3D(p, track, c)
    (rec.write_binary if binary else rec.write_text)(out)
    return out


def pycolmap_projection(rec, image_id: int, X: np.ndarray) -> np.ndarray:
    """pycolmap's own projection: cam_from_world * X, then Camera.img_from_cam."""
    image = rec.images[image_id]
    pc = image.cam_from_world() * np.ascontiguousarray(X, dtype=np.float64)
    return np.asarray(rec.cameras[image.camera_id].img_from_cam(pc), dtype=np.float64)


def sorted_points(rec) -> tuple[np.ndarray, np.ndarray]:
    ids = sorted(rec.points3D.keys())
    xyz = np.array([rec.points3D[i].xyz for i in ids], dtype=np.float64).reshape(-1, 3)
    rgb = np.array([rec.points3D[i].color for i in ids], dtype=np.uint8).reshape(-1, 3)
    return xyz, rgb


# --------------------------------------------------------------------------- binary layouts

def cameras_layout(buf: bytes) -> list[dict]:
    (n,) = struct.unpack_from("<Q", buf, 0)
    pos, out = 8, []
    for _ in range(n):
        cid, mid, w, h = struct.unpack_from("<iiQQ", buf, pos)
        npar = NPARAMS[mid]
        out.append(dict(start=pos, id=cid, model=mid, w=w, h=h, params=pos + 24, npar=npar,
                        end=pos + 24 + 8 * npar))
        pos = out[-1]["end"]
    assert pos == len(buf)
    return out


def images_layout(buf: bytes) -> list[dict]:
    (n,) = struct.unpack_from("<Q", buf, 0)
    pos, out = 8, []
    for _ in range(n):
        (iid,) = struct.unpack_from("<I", buf, pos)
        name_at = pos + 64
        nul = buf.index(b"\0", name_at)
        (npts,) = struct.unpack_from("<Q", buf, nul + 1)
        out.append(dict(start=pos, id=iid, q=pos + 4, t=pos + 36, camera=pos + 60,
                        name=name_at, name_len=nul - name_at,
                        name_str=buf[name_at:nul].decode(), npts_at=nul + 1,
                        pts=nul + 9, npts=npts, end=nul + 9 + 24 * npts))
        pos = out[-1]["end"]
    assert pos == len(buf)
    return out


def points_layout(buf: bytes) -> list[dict]:
    (n,) = struct.unpack_from("<Q", buf, 0)
    pos, out = 8, []
    for _ in range(n):
        (tl,) = struct.unpack_from("<Q", buf, pos + 43)
        out.append(dict(start=pos, xyz=pos + 8, rgb=pos + 32, err=pos + 35, tl_at=pos + 43,
                        track=pos + 51, tl=tl, end=pos + 51 + 8 * tl))
        pos = out[-1]["end"]
    assert pos == len(buf)
    return out


def frames_layout(buf: bytes) -> list[dict]:
    (n,) = struct.unpack_from("<Q", buf, 0)
    pos, out = 8, []
    for _ in range(n):
        (nd,) = struct.unpack_from("<I", buf, pos + 64)
        out.append(dict(start=pos, q=pos + 8, t=pos + 40, nd=nd, end=pos + 68 + 16 * nd))
        pos = out[-1]["end"]
    assert pos == len(buf)
    return out


def read_bytes(path) -> bytearray:
    with open(path, "rb") as f:
        return bytearray(f.read())


def write_bytes(path, data) -> None:
    with open(path, "wb") as f:
        f.write(bytes(data))


# --------------------------------------------------------------------------- text helpers

def read_lines(path) -> list[str]:
    with open(path, encoding="utf-8") as f:
        return f.read().split("\n")


def write_lines(path, lines) -> None:
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines))


def data_line_numbers(path) -> list[int]:
    """1-based numbers of the non-empty, non-comment lines."""
    return [i + 1 for i, ln in enumerate(read_lines(path))
            if ln.strip() and not ln.lstrip().startswith("#")]


def image_line(path, name: str) -> int:
    """1-based number of the IMAGE_ID ... NAME line of image ``name`` in images.txt."""
    for i, ln in enumerate(read_lines(path)):
        tok = ln.split()
        if not ln.startswith("#") and len(tok) == 10 and tok[9] == name:
            return i + 1
    raise AssertionError(name)


def set_token(path, line: int, index: int, value: str) -> None:
    lines = read_lines(path)
    tok = lines[line - 1].split(" ")
    tok[index] = value
    lines[line - 1] = " ".join(tok)
    write_lines(path, lines)


def set_line(path, line: int, text: str) -> None:
    lines = read_lines(path)
    lines[line - 1] = text
    write_lines(path, lines)


# --------------------------------------------------------------------------- error checks

def expect_error(path, fname: str, line: int | None = None, **kw) -> SurveyError:
    """read_colmap(path) must raise SurveyError (and return nothing) whose path is the file
    ``fname`` (basename), whose str names it (and ``fname:line:`` for text models), and
    which says what is wrong and what to do after the location."""
    result = "not set"
    with pytest.raises(SurveyError) as info:
        result = read_colmap(path, **kw)
    assert result == "not set"  # nothing came back
    e = info.value
    s = str(e)
    assert e.path is not None, s
    assert os.path.basename(os.path.normpath(e.path)) == fname, s
    assert fname in s, s
    if line is not None:
        assert e.line == line, s
        assert f"{fname}:{line}: " in s, s
    loc = e.path + (f":{e.line}" if e.line is not None else "") + ": "
    assert s.startswith(loc), s
    after = s[len(loc):]
    assert e.message and e.message.strip() and after.startswith(e.message), s
    assert e.hint and len(e.hint.strip()) > 10, f"no hint of what to do: {s}"
    assert s.endswith(e.hint), s
    return e


# --------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def net():
    return make_network(cameras=(CAM_A, CAM_B))


@pytest.fixture(scope="module")
def models(tmp_path_factory, net):
    """Pristine models: plain (write_colmap) and tracked (2D points + tracks), bin and txt."""
    root = tmp_path_factory.mktemp("models")
    return {
        ("plain", "bin"): write_colmap(net, str(root / "plain_bin"), binary=True),
        ("plain", "txt"): write_colmap(net, str(root / "plain_txt"), binary=False),
        ("tracked", "bin"): write_tracked(net, str(root / "tracked_bin"), binary=True),
        ("tracked", "txt"): write_tracked(net, str(root / "tracked_txt"), binary=False),
    }


@pytest.fixture
def copy_model(models, tmp_path):
    """copy_model(kind, ext) -> path of a fresh, editable copy of a pristine model."""
    def make(kind="tracked", ext="bin"):
        dst = str(tmp_path / f"{kind}_{ext}")
        shutil.copytree(models[(kind, ext)], dst)
        return dst
    return make


# =========================================================================== 1. bin == txt

@pytest.mark.parametrize("kind", ["plain", "tracked"])
def test_binary_and_text_read_the_same(models, net, kind):
    nb = read_colmap(models[(kind, "bin")])
    nt = read_colmap(models[(kind, "txt")])
    assert nb.format == "colmap-bin" and nt.format == "colmap-txt"
    assert nb.source == os.path.abspath(models[(kind, "bin")])
    assert [v.name for v in nb.views] == [v.name for v in nt.views] == \
        [v.name for v in net.views]
    assert nb.skipped == {} and nt.skipped == {}
    truth = {v.name: v for v in net.views}
    for vb, vt in zip(nb.views, nt.views):
        assert vb.image_id == vt.image_id == truth[vb.name].image_id
        assert vb.camera_id == vt.camera_id
        assert vb.R.dtype == np.float64 and vb.R.shape == (3, 3) and vb.t.shape == (3,)
        np.testing.assert_allclose(vb.R, vt.R, rtol=0, atol=1e-12)
        np.testing.assert_allclose(vb.t, vt.t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(vb.R, truth[vb.name].R, rtol=0, atol=1e-12)
        np.testing.assert_allclose(vb.t, truth[vb.name].t, rtol=0, atol=1e-12)
        assert vb.camera == vt.camera == truth[vb.name].camera  # exact params (%.17g text)
        np.testing.assert_array_equal(vb.camera.params, truth[vb.name].camera.params)
    assert nb.common_size() is None  # two camera sizes really made it through


@pytest.mark.parametrize("ext", ["bin", "txt"])
@pytest.mark.parametrize("kind", ["plain", "tracked"])
def test_projection_and_points_equal_pycolmap(models, kind, ext):
    path = models[(kind, ext)]
    network = read_colmap(path)
    rec = pycolmap.Reconstruction(path)
    xyz, rgb = sorted_points(rec)
    assert len(xyz) == 80
    if ext == "bin":  # the numpy walk over points3D.bin gives pycolmap's values exactly
        np.testing.assert_array_equal(network.points, xyz)
    else:  # %.17g round-trips a double; allow an ulp for pycolmap's long-double parse
        np.testing.assert_allclose(network.points, xyz, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(network.colors, rgb)
    assert network.points.dtype == np.float64 and network.colors.dtype == np.uint8
    for view in network.views:
        image = rec.images[view.image_id]
        assert image.name == view.name and image.camera_id == view.camera_id
        assert view.camera == CameraModel.from_pycolmap(rec.cameras[image.camera_id])
        px, depth = view.project(xyz)
        ref = pycolmap_projection(rec, view.image_id, xyz)
        assert np.all(depth > 0)
        assert np.all(np.isfinite(px))
        np.testing.assert_allclose(px, ref, rtol=0, atol=1e-9)
        pose = image.cam_from_world()
        np.testing.assert_allclose(view.R, pose.rotation.matrix(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(view.t, pose.translation, rtol=0, atol=1e-12)


def test_tracked_observations_match_projection(models):
    """The 2D points pycolmap stored are where View.project puts their 3D points."""
    path = models[("tracked", "bin")]
    network = read_colmap(path)
    rec = pycolmap.Reconstruction(path)
    n_obs = 0
    for view in network.views:
        image = rec.images[view.image_id]
        for p2d in image.points2D:
            if p2d.has_point3D():
                X = rec.points3D[p2d.point3D_id].xyz
                px, _ = view.project(X[None])
                np.testing.assert_allclose(px[0], p2d.xy, rtol=0, atol=1e-9)
                n_obs += 1
    assert n_obs > 50


def test_every_pycolmap_model_round_trips(tmp_path):
    """Each camera model pycolmap knows: written bin and txt, read back with exact params,
    and projected like pycolmap."""
    V, F = box_mesh()
    X = surface_points(V, F, 30, seed=3)
    for k, mid in pycolmap.CameraModelId.__members__.items():
        if k == "INVALID":
            continue
        params = np.array(pycolmap.Camera.create_from_model_id(1, mid, 500.0, W, H).params)
        n_fp = {"EQUIRECTANGULAR": 2}.get(k, 3 if k.startswith("SIMPLE") else 4)
        params[n_fp:] = 0.003 * (1 + np.arange(len(params) - n_fp))  # small distortion
        if k == "FOV":
            params[4] = 0.9
        if k == "EUCM":
            params[4:] = (0.6, 1.1)
        cam = CameraModel(k, W, H, params)
        cam.validate()
        network = make_network(n=4, n_points=5, cameras=(cam,))
        for binary in (True, False):
            d = write_colmap(network, str(tmp_path / f"{k}_{int(binary)}"), binary=binary)
            got = read_colmap(d)
            rec = pycolmap.Reconstruction(d)
            for view in got.views:
                assert view.camera.model == k
                np.testing.assert_array_equal(view.camera.params, params, err_msg=k)
                px, _ = view.project(X)
                ref = pycolmap_projection(rec, view.image_id, X)
                np.testing.assert_allclose(px, ref, rtol=0, atol=1e-9, err_msg=k)


def test_with_points_false_and_pathlike(models):
    network = read_colmap(models[("tracked", "bin")], with_points=False)
    assert network.points.shape == (0, 3) and network.colors.shape == (0, 3)
    assert len(network) == 6
    import pathlib
    network = read_colmap(pathlib.Path(models[("tracked", "txt")]))
    assert len(network) == 6 and network.points.shape == (80, 3)


def test_nan_sparse_point_is_left_out_with_message(copy_model):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "points3D.bin")
    buf = read_bytes(p)
    lay = points_layout(buf)
    struct.pack_into("<d", buf, lay[5]["xyz"] + 8, float("nan"))
    write_bytes(p, buf)
    ref = sorted_points(pycolmap.Reconstruction(d))
    network = read_colmap(d)
    keep = np.ones(80, bool)
    keep[5] = False
    np.testing.assert_array_equal(network.points, ref[0][keep])
    np.testing.assert_array_equal(network.colors, ref[1][keep])
    assert any("1 sparse point" in m for m in network.messages), network.messages


# =========================================================================== 2. layouts

@pytest.mark.parametrize("ext", ["bin", "txt"])
def test_layouts(models, tmp_path, ext):
    src = models[("tracked", ext)]
    expect = [v.name for v in read_colmap(src).views]

    def check(point_at, model_dir):
        d, e, msgs = find_model(point_at)
        assert (d, e) == (os.path.abspath(model_dir), ext)
        assert msgs == [], msgs  # one model: nothing to say
        network = read_colmap(point_at)
        assert [v.name for v in network.views] == expect
        assert network.source == os.path.abspath(model_dir)
        assert network.messages == [], network.messages

    # the model folder itself, and a file inside it
    check(src, src)
    check(os.path.join(src, f"cameras.{ext}"), src)
    check(os.path.join(src, f"images.{ext}"), src)
    # sparse/0, pointed at directly and through the workspace root (and sparse/)
    ws = tmp_path / "ws0"
    shutil.copytree(src, ws / "sparse" / "0")
    (ws / "images").mkdir()
    (ws / "database.db").write_bytes(b"")
    check(ws / "sparse" / "0", ws / "sparse" / "0")
    check(ws / "sparse", ws / "sparse" / "0")
    check(ws, ws / "sparse" / "0")
    check(ws / "database.db", ws / "sparse" / "0")
    # sparse/ with the model files directly in it
    ws = tmp_path / "ws1"
    shutil.copytree(src, ws / "sparse")
    (ws / "images").mkdir()
    check(ws / "sparse", ws / "sparse")
    check(ws / "sparse" / f"points3D.{ext}", ws / "sparse")


def test_workspace_root_with_sparse_files_directly_reports_one_model(models, tmp_path):
    # Regression: <root>/sparse is both a sub-folder of the root and the 'sparse' base;
    # find_model once listed it twice ("2 COLMAP models found: sparse (6 images), sparse
    # (6 images)") although there is one model.
    ws = tmp_path / "ws"
    shutil.copytree(models[("tracked", "bin")], ws / "sparse")
    d, ext, msgs = find_model(ws)
    assert d == str(ws / "sparse") and ext == "bin"
    assert msgs == [], msgs
    assert read_colmap(ws).messages == []


def _subset_model(net: CameraNetwork, n: int, out: str, binary: bool) -> str:
    sub = CameraNetwork(net.views[:n], net.points, net.colors, format="synthetic")
    return write_colmap(sub, out, binary=binary)


@pytest.mark.parametrize("ext", ["bin", "txt"])
@pytest.mark.parametrize("bigger", ["0", "1"])
def test_several_models_the_one_with_more_images_wins(net, tmp_path, ext, bigger):
    smaller = "1" if bigger == "0" else "0"
    ws = tmp_path / "ws"
    _subset_model(net, 6, str(ws / "sparse" / bigger), ext == "bin")
    _subset_model(net, 3, str(ws / "sparse" / smaller), ext == "bin")
    chosen = os.path.join("sparse", bigger)
    other = os.path.join("sparse", smaller)
    for point_at, rel_chosen, rel_other in ((ws, chosen, other),
                                            (ws / "sparse", bigger, smaller)):
        network = read_colmap(point_at)
        assert network.source == str(ws / "sparse" / bigger)
        assert len(network) == 6
        assert len(network.messages) == 1, network.messages
        msg = network.messages[0]
        assert f"{rel_chosen} (6 images)" in msg, msg
        assert f"{rel_other} (3 images)" in msg, msg
        assert f"using {rel_chosen} " in msg, msg
        assert "2 COLMAP models" in msg, msg


# =========================================================================== 3. rigs

def build_rig(names=("ir/F{k:04d}_T.JPG", "rgb/F{k:04d}_W.JPG"), n_frames=4, seed=1,
              sensor_pose=True):
    """A pycolmap Reconstruction with one 2-camera rig (the second camera with a non-trivial
    sensor_from_rig) and n_frames frames holding both images."""
    rng = np.random.default_rng(seed)
    rec = pycolmap.Reconstruction()
    c1 = CameraModel("PINHOLE", 640, 512, [520.0, 518.5, 321.25, 254.75]).to_pycolmap(1)
    c2 = CameraModel("OPENCV", 1280, 1024,
                     [1010.0, 1012.5, 640.5, 511.5, -0.05, 0.01, 0.0005, -0.0002]).to_pycolmap(2)
    rec.add_camera(c1)
    rec.add_camera(c2)
    rig = pycolmap.Rig(rig_id=1)
    rig.add_ref_sensor(c1.sensor_id)
    sensor_from_rig = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([0.05, -0.2, 0.1])),
                                       np.array([0.12, -0.03, 0.02]))
    rig.add_sensor(c2.sensor_id, sensor_from_rig if sensor_pose else None)
    rec.add_rig(rig)
    base = ring_network(CAM_A, n=n_frames, seed=seed)
    for k, v in enumerate(base.views):
        frame = pycolmap.Frame(frame_id=k + 1, rig_id=1)
        frame.rig_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(v.R), v.t)
        ids = (2 * k + 1, 2 * k + 2)
        frame.add_data_id(pycolmap.data_t(c1.sensor_id, ids[0]))
        frame.add_data_id(pycolmap.data_t(c2.sensor_id, ids[1]))
        rec.add_frame(frame)
        for image_id, cam_id, pattern in zip(ids, (1, 2), names):
            image = pycolmap.Image(name=pattern.format(k=k + 1), camera_id=cam_id,
                                   image_id=image_id)
            image.frame_id = k + 1
            rec.add_image(image)
        rec.register_frame(k + 1)
    V, F = box_mesh()
    for p in surface_points(V, F, 25, seed=seed):
        rec.add_point3D(p, pycolmap.Track(), rng.integers(0, 256, 3).astype(np.uint8))
    return rec, sensor_from_rig


def test_rig_api_is_usable():
    rec, _ = build_rig()
    assert rec.num_rigs() == 1 and rec.num_frames() == 4 and rec.num_reg_images() == 8
    for image in rec.images.values():
        assert image.has_pose


@pytest.mark.parametrize("ext", ["bin", "txt"])
def test_rig_poses_are_composed(tmp_path, ext):
    rec, sensor_from_rig = build_rig()
    d = str(tmp_path / "rig")
    os.makedirs(d)
    (rec.write_binary if ext == "bin" else rec.write_text)(d)
    assert os.path.exists(os.path.join(d, f"rigs.{ext}"))
    assert os.path.exists(os.path.join(d, f"frames.{ext}"))
    network = read_colmap(d)
    assert len(network) == 8 and network.skipped == {}
    disk = pycolmap.Reconstruction(d)
    assert disk.num_rigs() == 1 and disk.num_frames() == 4
    xyz, _ = sorted_points(disk)
    n_second = 0
    for view in network.views:
        image = rec.images[view.image_id]
        assert image.name == view.name
        pose = image.cam_from_world()
        np.testing.assert_allclose(view.R, pose.rotation.matrix(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(view.t, pose.translation, rtol=0, atol=1e-12)
        assert view.camera == CameraModel.from_pycolmap(rec.cameras[image.camera_id])
        assert view.camera_id == image.camera_id
        rig_from_world = rec.frames[image.frame_id].rig_from_world
        if image.camera_id == 2:  # the composition really happened
            n_second += 1
            assert np.abs(view.R - rig_from_world.rotation.matrix()).max() > 1e-2
            assert np.abs(view.t - rig_from_world.translation).max() > 1e-2
            expect = sensor_from_rig * rig_from_world
            np.testing.assert_allclose(view.R, expect.rotation.matrix(), atol=1e-12)
            np.testing.assert_allclose(view.t, expect.translation, atol=1e-12)
        else:
            np.testing.assert_allclose(view.R, rig_from_world.rotation.matrix(), atol=1e-12)
            np.testing.assert_allclose(view.t, rig_from_world.translation, atol=1e-12)
        px, _ = view.project(xyz)
        np.testing.assert_allclose(px, pycolmap_projection(disk, view.image_id, xyz),
                                   rtol=0, atol=1e-9)
    assert n_second == 4


@pytest.mark.parametrize("ext", ["bin", "txt"])
def test_rig_with_colmap_rig_naming(tmp_path, ext):
    # EXPOSES BUG (addon/cameras/network.py, CameraNetwork.__post_init__): COLMAP's rig support
    # (rig_configurator, COLMAP 3.12+) groups images into frames by giving the images of one
    # frame the same file name in per-camera folders: rig1/cam1/image0001.jpg,
    # rig1/cam2/image0001.jpg. CameraNetwork refuses any two views whose file stems agree
    # ignoring folders, so every such rig model is rejected ("share the file name
    # 'image0001'"). Fix: only refuse identical full names; for the object/thermal-match
    # key use the stem where it is unique and fall back to the name with its folders
    # (e.g. 'cam1_image0001', from name.replace('/', '_') minus the extension) where stems
    # collide, and have View.stem / CameraNetwork.view follow that key.
    rec, _ = build_rig(names=("rig1/cam1/image{k:04d}.jpg", "rig1/cam2/image{k:04d}.jpg"))
    d = str(tmp_path / "rig")
    os.makedirs(d)
    (rec.write_binary if ext == "bin" else rec.write_text)(d)
    network = read_colmap(d)
    assert len(network) == 8
    assert network.view("rig1/cam2/image0003.jpg").camera_id == 2


@pytest.mark.parametrize("ext", ["bin", "txt"])
def test_rig_sensor_without_calibration(tmp_path, ext):
    # EXPOSES BUG (addon/cameras/colmap.py, read_colmap): a rig whose non-reference sensor has no
    # sensor_from_rig (HAS_POSE 0 in rigs.bin/rigs.txt, which COLMAP reads fine) gives
    # image.has_pose == True but image.cam_from_world() raises RuntimeError('bad optional
    # access'), which escapes read_colmap as a raw RuntimeError. Fix: in the view loop,
    # before cam_from_world(), test
    #   frame = rec.frames[image.frame_id]; sensor = rec.cameras[image.camera_id].sensor_id
    #   if not frame.rig.is_ref_sensor(sensor) and not frame.rig.has_sensor_from_rig(sensor):
    # and either skip+count it (net.skipped["rig sensor without calibration"]) or raise
    # SurveyError naming rigs.<ext> (hint: calibrate the rig / re-run the mapper).
    rec, _ = build_rig()
    d = str(tmp_path / "rig")
    os.makedirs(d)
    (rec.write_binary if ext == "bin" else rec.write_text)(d)
    rigs = os.path.join(d, f"rigs.{ext}")
    if ext == "bin":
        buf = read_bytes(rigs)
        # count, rig_id, num_sensors, ref (type, id), sensor (type, id), HAS_POSE at 32
        assert len(buf) == 89 and buf[32] == 1
        write_bytes(rigs, buf[:32] + b"\0")
    else:
        line = data_line_numbers(rigs)[0]
        tok = read_lines(rigs)[line - 1].split()
        assert tok[6] == "1"
        set_line(rigs, line, " ".join(tok[:6] + ["0"]))
    disk = pycolmap.Reconstruction(d)  # COLMAP accepts it
    assert not disk.rigs[1].has_sensor_from_rig(disk.cameras[2].sensor_id)
    try:
        network = read_colmap(d)
    except SurveyError as e:
        assert os.path.basename(e.path) == f"rigs.{ext}", str(e)
        assert e.hint
        return
    assert [v.camera_id for v in network.views] == [1] * 4
    assert sum(network.skipped.values()) == 4, network.skipped


# =========================================================================== 4. model ids

def test_model_ids_match_pycolmap():
    members = {k: m for k, m in pycolmap.CameraModelId.__members__.items() if k != "INVALID"}
    assert len(members) >= 18
    for name, mid in members.items():
        n = len(pycolmap.Camera.create_from_model_id(1, mid, 100.0, 640, 480).params)
        assert int(mid.value) in MODEL_IDS, f"{name} ({int(mid.value)}) missing in MODEL_IDS"
        assert MODEL_IDS[int(mid.value)] == (name, n), name
        assert pycolmap.Camera(model=name, width=640, height=480).model_name == name
    assert set(MODEL_IDS) == {int(m.value) for m in members.values()}
    assert MODEL_PARAM_COUNT == {name: n for name, n in MODEL_IDS.values()}
    for name, n in MODEL_IDS.values():  # and camera_models agrees
        assert len(MODEL_PARAMS[name]) == n, name


# =========================================================================== 5. bad input

def test_missing_path(tmp_path):
    expect_error(tmp_path / "no_such_model", "no_such_model")
    expect_error(tmp_path / "nope" / "sparse" / "0", "0")


def test_folder_without_model(tmp_path, models):
    empty = tmp_path / "empty"
    (empty / "sparse" / "0").mkdir(parents=True)
    expect_error(empty, "empty")
    half = tmp_path / "half"
    half.mkdir()
    shutil.copy(os.path.join(models[("plain", "bin")], "cameras.bin"), half)
    shutil.copy(os.path.join(models[("plain", "txt")], "images.txt"), half)
    expect_error(half, "half")
    expect_error(half / "cameras.bin", "half")


@pytest.mark.parametrize("ext", ["bin", "txt"])
def test_missing_points3d_is_a_survey_error(copy_model, ext):
    d = copy_model("tracked", ext)
    os.remove(os.path.join(d, f"points3D.{ext}"))
    for kw in ({}, {"with_points": False}):
        with pytest.raises(SurveyError) as info:
            read_colmap(d, **kw)
        assert "points3D" in str(info.value)


CAMERA_CUTS = {
    "empty file": lambda L: 0,
    "inside the count": lambda L: 5,
    "after the count": lambda L: 8,
    "inside camera id": lambda L: L[0]["start"] + 2,
    "inside model id": lambda L: L[0]["start"] + 6,
    "inside width": lambda L: L[0]["start"] + 11,
    "inside params": lambda L: L[0]["params"] + 8 * 3 + 5,
    "between cameras": lambda L: L[1]["start"],
    "inside last params": lambda L: L[-1]["end"] - 3,
    "last byte": lambda L: L[-1]["end"] - 1,
}


@pytest.mark.parametrize("ext_kind", ["plain", "tracked"])
@pytest.mark.parametrize("where", list(CAMERA_CUTS))
def test_truncated_cameras_bin(copy_model, where, ext_kind):
    d = copy_model(ext_kind, "bin")
    p = os.path.join(d, "cameras.bin")
    buf = read_bytes(p)
    lay = cameras_layout(buf)
    assert len(lay) == 2
    write_bytes(p, buf[:CAMERA_CUTS[where](lay)])
    expect_error(d, "cameras.bin")


IMAGE_CUTS = {
    "inside the count": lambda L: 3,
    "after the count": lambda L: 8,
    "inside image id": lambda L: L[0]["start"] + 2,
    "inside quaternion": lambda L: L[0]["q"] + 13,
    "inside translation": lambda L: L[1]["t"] + 20,
    "inside camera id": lambda L: L[2]["camera"] + 1,
    "inside first name": lambda L: L[0]["name"] + 3,
    "inside last name": lambda L: L[-1]["name"] + L[-1]["name_len"] - 1,
    "just before the NUL of a name": lambda L: L[3]["name"] + L[3]["name_len"],
    "inside point count": lambda L: L[1]["npts_at"] + 4,
    "inside 2D points": lambda L: L[2]["pts"] + 24 * 2 + 9,
    "inside a point3D id": lambda L: L[2]["pts"] + 24 * 3 + 20,
    "between images": lambda L: L[4]["start"],
    "last byte": lambda L: L[-1]["end"] - 1,
}


@pytest.mark.parametrize("where", list(IMAGE_CUTS))
def test_truncated_images_bin(copy_model, where):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "images.bin")
    buf = read_bytes(p)
    lay = images_layout(buf)
    assert len(lay) == 6 and all(r["npts"] > 3 for r in lay)
    write_bytes(p, buf[:IMAGE_CUTS[where](lay)])
    expect_error(d, "images.bin")


POINT_CUTS = {
    "inside the count": lambda L: 7,
    "after the count": lambda L: 8,
    "inside point id": lambda L: L[0]["start"] + 3,
    "inside xyz": lambda L: L[1]["xyz"] + 17,
    "inside colour": lambda L: L[2]["rgb"] + 1,
    "inside error": lambda L: L[3]["err"] + 4,
    "inside track length": lambda L: L[4]["tl_at"] + 2,
    "inside a track": lambda L: next(r for r in L if r["tl"] >= 2)["track"] + 8 + 3,
    "inside the last pair of a track": lambda L: next(r for r in L if r["tl"] >= 2)["end"] - 1,
    "inside the last track": lambda L: L[-1]["end"] - 5,
    "between points": lambda L: L[10]["start"],
    "one point short": lambda L: L[-1]["start"],
    "last byte": lambda L: L[-1]["end"] - 1,
}


@pytest.mark.parametrize("where", list(POINT_CUTS))
def test_truncated_points3d_bin(copy_model, where):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "points3D.bin")
    buf = read_bytes(p)
    lay = points_layout(buf)
    assert len(lay) == 80 and lay[-1]["tl"] >= 1
    write_bytes(p, buf[:POINT_CUTS[where](lay)])
    expect_error(d, "points3D.bin")


_CHILD = r"""
import sys
sys.path.insert(0, sys.argv[1])
from addon.cameras.colmap import read_colmap
from addon.errors import SurveyError
try:
    n = read_colmap(sys.argv[2], with_points=False)
    print("VIEWS", len(n))
except SurveyError as e:
    print("SURVEYERROR", e.path)
"""


@pytest.mark.parametrize("where", ["inside xyz", "inside the count", "inside a track"])
def test_truncated_points3d_bin_without_points(copy_model, where):
    # EXPOSES BUG (addon/cameras/colmap.py, read_colmap): with with_points=False the structure walk
    # of points3D.bin is skipped, but pycolmap.Reconstruction(model_dir) still reads that
    # file, and COLMAP's reader does not notice truncation: cut inside a point's xyz it
    # never returns (runs for minutes: a frozen Blender), cut elsewhere it fails with
    # unrelated messages ("Image with ID 80 does not exist", naming the folder).
    # Fix: always run the check (`_walk_points_bin` / `_read_points_txt`) when the
    # points3D file exists, and only drop its result when with_points is False.
    # Run in a child process so a hang or an abort cannot take the test run with it.
    import subprocess
    import sys
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "points3D.bin")
    buf = read_bytes(p)
    write_bytes(p, buf[:POINT_CUTS[where](points_layout(buf))])
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        out = subprocess.run([sys.executable, "-c", _CHILD, root, d], capture_output=True,
                             text=True, timeout=4)
    except subprocess.TimeoutExpired:
        pytest.fail("read_colmap(with_points=False) hangs on a truncated points3D.bin")
    last = (out.stdout.strip().splitlines() or ["<no output>"])[-1]
    assert out.returncode == 0, f"child died ({out.returncode}): {out.stderr[-500:]}"
    assert last == "VIEWS 6" or (last.startswith("SURVEYERROR") and
                                 last.endswith("points3D.bin")), last


@pytest.mark.parametrize("fname", ["cameras.bin", "images.bin", "points3D.bin", "rigs.bin",
                                   "frames.bin"])
@pytest.mark.parametrize("garbage", [b"\0", b"\x01\x02garbage", bytes(200)])
def test_trailing_garbage(copy_model, fname, garbage):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, fname)
    write_bytes(p, read_bytes(p) + garbage)
    expect_error(d, fname)


@pytest.mark.parametrize("fname", ["rigs.bin", "frames.bin"])
def test_truncated_rigs_and_frames_bin(copy_model, fname):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, fname)
    buf = read_bytes(p)
    for cut in (3, 8, 13, len(buf) // 2, len(buf) - 1):
        write_bytes(p, buf[:cut])
        expect_error(d, fname)


def test_huge_counts_bin(copy_model):
    for fname in ("cameras.bin", "images.bin", "points3D.bin"):
        d = copy_model("tracked", "bin")
        p = os.path.join(d, fname)
        buf = read_bytes(p)
        struct.pack_into("<Q", buf, 0, 2 ** 62)
        write_bytes(p, buf)
        expect_error(d, fname)
        shutil.rmtree(d)


def test_huge_track_length_bin(copy_model):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "points3D.bin")
    buf = read_bytes(p)
    lay = points_layout(buf)
    struct.pack_into("<Q", buf, lay[40]["tl_at"], 2 ** 61)
    write_bytes(p, buf)
    expect_error(d, "points3D.bin")


def test_unknown_model_id_bin(copy_model):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "cameras.bin")
    buf = read_bytes(p)
    struct.pack_into("<i", buf, cameras_layout(buf)[1]["start"] + 4, 99)
    write_bytes(p, buf)
    expect_error(d, "cameras.bin")


# ----------------------------------------------------------------- corrupt text tokens

def test_text_non_numeric_pose(copy_model, net):
    d = copy_model("tracked", "txt")
    p = os.path.join(d, "images.txt")
    line = image_line(p, net.views[2].name)
    set_token(p, line, 5, "1.2.3")  # TX
    e = expect_error(d, "images.txt", line)
    assert "1.2.3" in e.message
    set_token(p, line, 5, "0.5")
    set_token(p, line, 1, "abc")  # QW
    expect_error(d, "images.txt", line)


def test_text_image_line_field_count(copy_model, net):
    d = copy_model("tracked", "txt")
    p = os.path.join(d, "images.txt")
    line = image_line(p, net.views[4].name)
    tok = read_lines(p)[line - 1].split()
    set_line(p, line, " ".join(tok[:8] + tok[9:]))  # camera id dropped: 9 fields
    expect_error(d, "images.txt", line)


def test_text_points2d_line(copy_model, net):
    d = copy_model("tracked", "txt")
    p = os.path.join(d, "images.txt")
    line = image_line(p, net.views[1].name) + 1
    tok = read_lines(p)[line - 1].split()
    assert len(tok) % 3 == 0 and len(tok) > 6
    set_line(p, line, " ".join(tok[:-1]))  # not triples
    expect_error(d, "images.txt", line)
    set_line(p, line, " ".join(tok[:3] + ["x"] + tok[4:]))  # not a number
    expect_error(d, "images.txt", line)


def test_text_camera_param_count(copy_model):
    d = copy_model("tracked", "txt")
    p = os.path.join(d, "cameras.txt")
    for line in data_line_numbers(p):
        good = read_lines(p)[line - 1]
        tok = good.split()
        set_line(p, line, " ".join(tok[:-1]))  # one parameter short
        e = expect_error(d, "cameras.txt", line)
        assert tok[1] in e.message
        set_line(p, line, " ".join(tok + ["0.5"]))  # one too many
        expect_error(d, "cameras.txt", line)
        set_line(p, line, good)
    assert len(read_colmap(d)) == 6


def test_text_unknown_camera_model(copy_model):
    d = copy_model("tracked", "txt")
    p = os.path.join(d, "cameras.txt")
    line = data_line_numbers(p)[1]
    set_token(p, line, 1, "OPENCV_NEW")
    e = expect_error(d, "cameras.txt", line)
    assert "OPENCV_NEW" in e.message and "PINHOLE" in e.hint


def test_text_camera_non_numeric(copy_model):
    d = copy_model("tracked", "txt")
    p = os.path.join(d, "cameras.txt")
    line = data_line_numbers(p)[0]
    set_token(p, line, 2, "640px")
    expect_error(d, "cameras.txt", line)
    set_token(p, line, 2, "640")
    set_token(p, line, 5, "fx")
    expect_error(d, "cameras.txt", line)
    set_line(p, line, "1 OPENCV 640")
    expect_error(d, "cameras.txt", line)


def test_text_points_line(copy_model):
    d = copy_model("tracked", "txt")
    p = os.path.join(d, "points3D.txt")
    lines = data_line_numbers(p)
    assert len(lines) == 80
    line = lines[17]
    good = read_lines(p)[line - 1]
    tok = good.split()
    set_line(p, line, " ".join(tok[:5]))  # too short
    expect_error(d, "points3D.txt", line)
    set_line(p, line, " ".join(tok[:-1]))  # track with half a pair
    expect_error(d, "points3D.txt", line)
    set_line(p, line, " ".join(tok[:2] + ["y"] + tok[3:]))  # not a number
    expect_error(d, "points3D.txt", line)
    set_line(p, line, good)
    assert read_colmap(d).points.shape == (80, 3)


def test_text_binary_bytes(copy_model):
    d = copy_model("tracked", "txt")
    with open(os.path.join(d, "images.txt"), "ab") as f:
        f.write(b"\xff\xfe\x00\x81")
    expect_error(d, "images.txt")


# ----------------------------------------------------------------- names

@pytest.mark.parametrize("prefix", ["../", "sub/../../", "/abs/path/", "C:/photos/",
                                    "..\\"])
@pytest.mark.parametrize("ext", ["bin", "txt"])
def test_image_names_outside_the_image_folder(net, tmp_path, prefix, ext):
    bad = make_network(n=4)
    for v in bad.views:   # (renamed after the fact: a CameraNetwork refuses such names)
        v.name = prefix + v.name
    d = write_colmap(bad, str(tmp_path / "m"), binary=(ext == "bin"))
    line = image_line(os.path.join(d, "images.txt"), bad.views[0].name) if ext == "txt" \
        else None
    e = expect_error(d, f"images.{ext}", line)
    assert bad.views[0].name in e.message


def test_image_names_with_folders_are_fine(tmp_path):
    ok = make_network(n=4, prefix="images/thermal/")
    for binary in (True, False):
        d = write_colmap(ok, str(tmp_path / f"m{binary}"), binary=binary)
        assert [v.name for v in read_colmap(d).views] == [v.name for v in ok.views]


def _rename_bin(path, index, new_name):
    buf = read_bytes(path)
    rec = images_layout(buf)[index]
    new = new_name.encode()
    write_bytes(path, buf[:rec["name"]] + new + buf[rec["name"] + rec["name_len"]:])


@pytest.mark.parametrize("ext", ["bin", "txt"])
def test_duplicate_image_names(copy_model, net, ext):
    d = copy_model("tracked", ext)
    p = os.path.join(d, f"images.{ext}")
    first, dup = net.views[1].name, net.views[4].name
    if ext == "bin":
        _rename_bin(p, 4, first)
        line = None
    else:
        line = image_line(p, dup)
        set_token(p, line, 9, first)
    e = expect_error(d, f"images.{ext}", line)
    assert first in e.message


@pytest.mark.parametrize("ext", ["bin", "txt"])
def test_image_with_missing_camera(copy_model, net, ext):
    d = copy_model("tracked", ext)
    p = os.path.join(d, f"images.{ext}")
    if ext == "bin":
        buf = read_bytes(p)
        struct.pack_into("<I", buf, images_layout(buf)[3]["camera"], 99)
        write_bytes(p, buf)
        line = None
    else:
        line = image_line(p, net.views[3].name)
        set_token(p, line, 8, "99")
    e = expect_error(d, f"images.{ext}", line)
    assert "99" in e.message and net.views[3].name in e.message


# ----------------------------------------------------------------- poses

@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
@pytest.mark.parametrize("field", ["q", "t"])
def test_nan_pose_bin(copy_model, value, field):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "images.bin")
    buf = read_bytes(p)
    struct.pack_into("<d", buf, images_layout(buf)[2][field] + 8, value)
    write_bytes(p, buf)
    expect_error(d, "images.bin")


@pytest.mark.parametrize("token", ["nan", "NaN", "inf", "-inf"])
@pytest.mark.parametrize("index", [2, 6])
def test_nan_pose_txt(copy_model, net, token, index):
    d = copy_model("tracked", "txt")
    p = os.path.join(d, "images.txt")
    line = image_line(p, net.views[2].name)
    set_token(p, line, index, token)
    expect_error(d, "images.txt", line)


def test_nan_frame_pose_bin(copy_model):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "frames.bin")
    buf = read_bytes(p)
    struct.pack_into("<d", buf, frames_layout(buf)[3]["t"], float("nan"))
    write_bytes(p, buf)
    expect_error(d, "frames.bin")


def test_nan_frame_pose_txt(copy_model):
    # COLMAP 3.12+ takes the pose from frames.txt; a NaN there must still be refused.
    d = copy_model("tracked", "txt")
    p = os.path.join(d, "frames.txt")
    line = data_line_numbers(p)[3]
    set_token(p, line, 6, "nan")
    with pytest.raises(SurveyError) as info:
        read_colmap(d)
    assert info.value.hint


@pytest.mark.parametrize("ext", ["bin", "txt"])
@pytest.mark.parametrize("scale", [2.0, 0.5, 1.01])
def test_non_unit_quaternion(copy_model, net, ext, scale):
    d = copy_model("tracked", ext)
    p = os.path.join(d, f"images.{ext}")
    if ext == "bin":
        buf = read_bytes(p)
        at = images_layout(buf)[1]["q"]
        q = struct.unpack_from("<4d", buf, at)
        struct.pack_into("<4d", buf, at, *[scale * x for x in q])
        write_bytes(p, buf)
        line = None
    else:
        line = image_line(p, net.views[1].name)
        tok = read_lines(p)[line - 1].split()
        tok[1:5] = [repr(scale * float(x)) for x in tok[1:5]]
        set_line(p, line, " ".join(tok))
    e = expect_error(d, f"images.{ext}", line)
    assert net.views[1].name in e.message


def test_non_unit_quaternion_in_frames_bin(copy_model):
    # pycolmap does not normalise the frame quaternion: the result must be a SurveyError,
    # never a silently scaled "rotation".
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "frames.bin")
    buf = read_bytes(p)
    at = frames_layout(buf)[0]["q"]
    q = struct.unpack_from("<4d", buf, at)
    struct.pack_into("<4d", buf, at, *[2 * x for x in q])
    write_bytes(p, buf)
    with pytest.raises(SurveyError) as info:
        read_colmap(d)
    assert os.path.basename(info.value.path) in ("frames.bin", "images.bin")


# ----------------------------------------------------------------- intrinsics

@pytest.mark.parametrize("ext", ["bin", "txt"])
@pytest.mark.parametrize("index,value", [(0, 0.0), (0, -500.0), (1, 0.0), (1, -1e-3),
                                         (0, float("nan")), (1, float("inf"))])
def test_bad_focal_length(copy_model, ext, index, value):
    # EXPOSES BUG (addon/cameras/colmap.py, _check_cameras_txt) for [nan-txt] / [inf-txt]: the text
    # check accepts 'nan'/'inf' parameters (Python float() parses them), pycolmap's text
    # reader then fails ("Check failed: camera.VerifyParams()") and read_colmap reports the
    # model folder instead of cameras.txt and its line. Fix: in _check_cameras_txt, after
    # the param-count check, build CameraModel(model, w, h, params) and call
    # .validate(path, no, name=f"camera {cam_id}") (gives line numbers for zero/negative
    # focal lengths too), or at least raise SurveyError(..., path, no, FIX_TXT) when a
    # parameter is not finite.
    d = copy_model("tracked", ext)
    p = os.path.join(d, f"cameras.{ext}")
    if ext == "bin":
        buf = read_bytes(p)
        lay = cameras_layout(buf)
        assert lay[0]["model"] == 4  # OPENCV: fx, fy first
        struct.pack_into("<d", buf, lay[0]["params"] + 8 * index, value)
        write_bytes(p, buf)
    else:
        line = data_line_numbers(p)[0]
        assert read_lines(p)[line - 1].split()[1] == "OPENCV"
        set_token(p, line, 4 + index, repr(value))
    e = expect_error(d, f"cameras.{ext}")
    assert "camera 1" in str(e)


def test_bad_focal_length_simple_model(copy_model):
    d = copy_model("tracked", "bin")
    p = os.path.join(d, "cameras.bin")
    buf = read_bytes(p)
    lay = cameras_layout(buf)
    assert lay[1]["model"] == 2  # SIMPLE_RADIAL: f first
    struct.pack_into("<d", buf, lay[1]["params"], -612.25)
    write_bytes(p, buf)
    e = expect_error(d, "cameras.bin")
    assert "camera 2" in str(e)


# =========================================================================== 6. unregistered

def test_unregistered_images_are_skipped_and_counted(models, monkeypatch):
    # pycolmap 4.2.1 cannot put an image without a pose on disk: its writers keep only
    # registered images/frames, and its readers give every image they read a pose (a
    # frames file missing an image's frame is an error). So the model pycolmap reads is
    # changed after reading: two frames deregistered, as an older/other writer might
    # leave them.
    real = pycolmap.Reconstruction
    path = models[("tracked", "bin")]
    names = [v.name for v in read_colmap(path).views]

    def with_unregistered(p):
        rec = real(p)
        for image_id in (2, 5):
            rec.deregister_frame(rec.images[image_id].frame_id)
        assert not rec.images[2].has_pose and rec.images[1].has_pose
        return rec

    monkeypatch.setattr(pycolmap, "Reconstruction", with_unregistered)
    network = read_colmap(path)
    assert [v.name for v in network.views] == [n for i, n in enumerate(names) if i not in
                                              (1, 4)]
    assert network.skipped == {"not registered (no pose)": 2}
    assert any("2 images without a pose" in m for m in network.messages), network.messages
    assert network.points.shape == (80, 3)


def test_no_registered_images_is_an_error(models, monkeypatch):
    real = pycolmap.Reconstruction
    path = models[("plain", "txt")]

    def none_registered(p):
        rec = real(p)
        for frame_id in list(rec.frames.keys()):
            rec.deregister_frame(frame_id)
        return rec

    monkeypatch.setattr(pycolmap, "Reconstruction", none_registered)
    expect_error(path, os.path.basename(path))


def test_module_does_not_import_bpy():
    with open(colmap_mod.__file__, encoding="utf-8") as f:
        source = f.read()
    assert "import bpy" not in source and "from bpy" not in source
