"""Rasterised depth maps (addon.texturing.zbuffer) against Embree ray casting
(projection.depth_map)."""

from __future__ import annotations

import numpy as np
import pytest

from addon.cameras.models import CameraModel
from addon.cameras.network import View
from addon.raycast import RayCaster
from addon.texturing import projection, zbuffer
from helpers.synthetic_thermal import survey_network, thermal_camera, write_survey


def _look_at(cam, C, target, up=(0, 0, 1)):
    z = np.asarray(target, float) - C
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return View(name="v.tif", camera=cam, R=R, t=-R @ C)


def _compare(views, V, F, max_bad=0.0):
    caster = RayCaster(V, F)
    got = zbuffer.rasterised_depth_maps(views, V, F)
    for v, D in zip(views, got):
        ref = projection.depth_map(v, caster)
        fin = np.isfinite(ref)
        assert fin.any()
        # hit / miss agree except on a few grazing pixels; distances agree to float32
        assert np.mean(np.isfinite(D) != fin) <= max_bad
        both = fin & np.isfinite(D)
        rel = np.abs(D[both] - ref[both]) / ref[both]
        assert np.mean(rel > 1e-5) <= max_bad
        assert np.median(rel) < 1e-6


def test_synthetic_survey_with_distortion_and_occluder(tmp_path):
    paths = write_survey(str(tmp_path), n_views=6, width=160, height=128, supersample=1,
                         seed=5, ground=True)
    s = paths["scene"]
    net = survey_network(thermal_camera("opencv", 160, 128), s, 6, 5)
    assert zbuffer.can_rasterise(net.views[0].camera)
    _compare(net.views, s.vertices, s.faces, max_bad=2e-3)


def test_large_triangles_behind_the_camera_and_back_faces():
    """Two triangles of a 200 m plane through the camera's position (part behind it: clipped
    at the near plane) and a quad seen from its back side."""
    cam = CameraModel("OPENCV", 96, 80, [80.0, 82.0, 47.3, 41.1, -0.2, 0.05, 1e-3, -1e-3])
    V = np.array([[-100, -100, -1.0], [100, -100, -1.0], [100, 100, -1.0], [-100, 100, -1.0],
                  [-2, 5, -3], [2, 5, -3], [2, 5, 1], [-2, 5, 1]], float)
    F = np.array([[0, 1, 2], [0, 2, 3],        # ground plane z = -1, normal up
                  [4, 6, 5], [4, 7, 6]])       # wall y = 5, normal toward +y (away)
    views = [_look_at(cam, np.array([0.0, 0.0, 0.5]), [0, 5, -0.5]),
             _look_at(cam, np.array([0.3, -1.0, 0.2]), [0.5, 3, -2.0])]
    _compare(views, V, F, max_bad=2e-3)


def test_camera_inside_a_box_every_ray_hits():
    cam = CameraModel("PINHOLE", 64, 48, [40.0, 40.0, 32.0, 24.0])
    c = np.array([[x, y, z] for x in (-3, 3) for y in (-2, 2) for z in (-1, 4)], float)
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    views = [_look_at(cam, np.array([0.5, 0.2, 1.0]), t) for t in
             ([3, 0, 1], [0, 2, 0], [-1, -1, 4], [0.2, 0.1, -1])]
    got = zbuffer.rasterised_depth_maps(views, c, F)
    assert all(np.isfinite(D).all() for D in got)
    _compare(views, c, F)


def test_fisheye_is_left_to_ray_casting():
    assert not zbuffer.can_rasterise(thermal_camera("opencv", 64, 48).__class__(
        "OPENCV_FISHEYE", 64, 48, [30.0, 30.0, 32.0, 24.0, 0.01, 0.0, 0.0, 0.0]))


def _dense_box_survey():
    """The synthetic building's box triangulated finely (as the benchmark's, smaller)."""
    from helpers import synthetic_thermal as st

    V, F, side = st.irregular_box(st.BUILDING_BOX, (24, 16, 12), np.random.default_rng(0))
    scene = st.ThermalScene(V, F, np.zeros(len(F), np.int64), side)
    return V, F, st.survey_network(thermal_camera("opencv", 160, 128), scene, 4, 0).views


@pytest.mark.parametrize("mesh", ["survey", "dense box"])
@pytest.mark.parametrize("cluster", [1, 7, 64])
def test_occlusion_culling_gives_the_same_maps(tmp_path, monkeypatch, cluster, mesh):
    """Clusters of faces hidden behind what is already drawn are skipped; the maps are the
    same, bit for bit, as with one cluster of every face (which nothing can hide)."""
    if mesh == "survey":     # occluder, ground, large faces
        paths = write_survey(str(tmp_path), n_views=4, width=160, height=128,
                             supersample=1, seed=2, ground=True)
        s = paths["scene"]
        V, F = s.vertices, s.faces
        views = survey_network(thermal_camera("opencv", 160, 128), s, 4, 2).views
    else:
        V, F, views = _dense_box_survey()
    monkeypatch.setattr(zbuffer, "CLUSTER", 10 ** 9)
    monkeypatch.setattr(zbuffer, "_CLUSTERS", [])
    whole = zbuffer.rasterised_depth_maps(views, V, F)
    monkeypatch.setattr(zbuffer, "CLUSTER", cluster)
    monkeypatch.setattr(zbuffer, "_CLUSTERS", [])
    stats = {}
    culled = zbuffer.rasterised_depth_maps(views, V, F, stats)
    assert stats["clusters"] > 2
    if mesh == "dense box" and cluster <= 7:   # convex: every view's far side is hidden
        assert (stats["hidden"] > 0.05 * stats["clusters"]).all(), stats
    for a, b in zip(whole, culled):
        assert np.isfinite(a).mean() > 0.2
        np.testing.assert_array_equal(a, b)


def _behind_camera_scene():
    cam = CameraModel("OPENCV", 96, 80, [80.0, 82.0, 47.3, 41.1, -0.2, 0.05, 1e-3, -1e-3])
    V = np.array([[-100, -100, -1.0], [100, -100, -1.0], [100, 100, -1.0], [-100, 100, -1.0],
                  [-2, 5, -3], [2, 5, -3], [2, 5, 1], [-2, 5, 1]], float)
    F = np.array([[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]])
    return V, F, [_look_at(cam, np.array([0.0, 0.0, 0.5]), [0, 5, -0.5]),
                  _look_at(cam, np.array([0.3, -1.0, 0.2]), [0.5, 3, -2.0])]


@pytest.mark.parametrize("mesh", ["survey", "dense box", "behind the camera"])
@pytest.mark.parametrize("cluster", [3, 64])
def test_sample_depths_are_the_depth_maps_at_those_pixels(tmp_path, monkeypatch, mesh,
                                                          cluster):
    """sample_depths draws only what can reach a few pixels (lazily projected clusters, a
    per-pixel occlusion test): its depths are the full maps' at those pixels, bit for bit,
    misses included."""
    monkeypatch.setattr(zbuffer, "CLUSTER", cluster)
    monkeypatch.setattr(zbuffer, "_CLUSTERS", [])
    if mesh == "survey":
        paths = write_survey(str(tmp_path), n_views=4, width=160, height=128,
                             supersample=1, seed=2, ground=True)
        s = paths["scene"]
        V, F = s.vertices, s.faces
        views = survey_network(thermal_camera("opencv", 160, 128), s, 4, 2).views
    elif mesh == "dense box":
        V, F, views = _dense_box_survey()
    else:
        V, F, views = _behind_camera_scene()
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    full = zbuffer.rasterised_depth_maps(views, V, F)
    rng = np.random.default_rng(3)

    def pixels(cam):       # a grid, random pixels, corners and a repeated one
        n = cam.width * cam.height
        grid = (np.arange(4)[:, None] * (cam.height // 4) * cam.width
                + np.arange(5)[None, :] * (cam.width // 5)).ravel()
        return np.r_[grid, rng.choice(n, 400, replace=False), 0, n - 1, cam.width - 1, 7, 7]

    want = {}
    got = zbuffer.sample_depths(views, V, F, lambda c: want.setdefault(c, pixels(c)))
    for v, D, d in zip(views, full, got):
        assert d.dtype == np.float64 and d.shape == want[v.camera].shape
        np.testing.assert_array_equal(d, D.ravel()[want[v.camera]])
    hits = np.concatenate(got)
    assert np.isfinite(hits).mean() > 0.2 and not np.isfinite(hits).all()


def test_sample_depths_refuses_pixels_outside_the_image():
    V, F, views = _behind_camera_scene()
    with pytest.raises(ValueError, match="outside the 96 x 80 image"):
        zbuffer.sample_depths(views, V, F, lambda c: np.array([0, 96 * 80]))


def _sq_cv2(src):
    """cv2's exact Euclidean distances to the 0 pixels, squared and clipped as the edge map
    holds them (addon.texturing.fusion.pack_depth)."""
    import cv2

    if src.all():
        return np.full(src.shape, zbuffer.EDGE_CLIP, np.int64)
    e = cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float64)
    q = e * e
    return np.where(q < zbuffer.EDGE_CLIP, np.rint(q), zbuffer.EDGE_CLIP).astype(np.int64)


def _sq_numba(src):
    H, W = src.shape
    out = np.empty((H, W), np.int64)
    zbuffer.sq_edge_distances(src, out, np.empty((H, W), np.int64), np.empty(W, np.int64),
                              np.empty(W + 1), np.empty(W, np.int64))
    return np.minimum(out, zbuffer.EDGE_CLIP)


def test_squared_edge_distances_are_cv2s_exact_transform():
    """sq_edge_distances (the background threads' edge maps) = cv2's DIST_MASK_PRECISE
    transform squared, on sparse, dense, single-pixel, empty-row and edge-free images and
    with distances past the uint16 clip."""
    rng = np.random.default_rng(11)
    cases = [np.full((7, 9), 255, np.uint8), np.zeros((5, 4), np.uint8)]
    one = np.full((300, 420), 255, np.uint8)
    one[3, 417] = 0                                      # far corners reach > 256 px
    cases.append(one)
    rows = np.full((40, 30), 255, np.uint8)
    rows[:, 7] = 0                                       # every row but by a column only
    cases.append(rows)
    for _ in range(200):
        h, w = rng.integers(1, 50, 2)
        p = rng.choice([0.002, 0.02, 0.2, 0.6, 0.95])
        cases.append(np.where(rng.random((h, w)) < p, 0, 255).astype(np.uint8))
    for src in cases:
        np.testing.assert_array_equal(_sq_numba(src), _sq_cv2(src), err_msg=str(src.shape))


def test_first_use_order_is_numpys():
    """Vertices renumbered in order of first use, as np.unique + argsort of first uses."""
    idx = np.random.default_rng(4).integers(0, 500, 3000)
    rank, order = zbuffer._first_use(idx, 600)
    used, first = np.unique(idx, return_index=True)
    want = used[np.argsort(first, kind="stable")]
    np.testing.assert_array_equal(order, want)
    np.testing.assert_array_equal(rank[want], np.arange(len(want)))
    assert (rank[np.setdiff1d(np.arange(600), used)] == -1).all()


def test_inside_test_is_the_three_edge_comparisons():
    """zbuffer._inside (one branch) against the plain comparisons it replaces, on random
    triangles and points, on edges and vertices (e = 0, -0), and with inf / NaN edges."""
    from numba import njit

    @njit
    def inside(ax, ay, bx, by, cx, cy, s, px, py):
        return zbuffer._inside(ax, ay, bx, by, cx, cy, s, px, py)

    def plain(ax, ay, bx, by, cx, cy, s, px, py):
        e = [s * ((bx - ax) * (py - ay) - (by - ay) * (px - ax)),
             s * ((cx - bx) * (py - by) - (cy - by) * (px - bx)),
             s * ((ax - cx) * (py - cy) - (ay - cy) * (px - cx))]
        return not any(x < 0.0 for x in e)

    rng = np.random.default_rng(1)
    cases = [tuple(rng.integers(-2, 3, 6).astype(float)) + (s,) + tuple(rng.integers(-2, 3, 2)
             .astype(float)) for s in (1.0, -1.0) for _ in range(400)]      # many on edges
    cases += [tuple(rng.normal(size=6)) + (1.0,) + tuple(rng.normal(size=2) * 0.3)
              for _ in range(2000)]
    big = 1e300
    cases += [(0, 0, big, 0, 0, big, 1.0, 1.0, 1.0), (0, 0, np.inf, 0, 0, 1, 1.0, 0.5, 0.5),
              (0, 0, np.inf, 0, 0, 1, 1.0, -0.5, 0.5), (np.nan, 0, 1, 0, 0, 1, 1.0, 0.2, 0.2),
              (0, 0, 1, 0, 0, 1, 1.0, np.nan, 0.2), (0, 0, 1, 0, 0, 1, -1.0, -0.0, 0.0)]
    got = [inside(*map(float, c)) for c in cases]
    want = [plain(*map(float, c)) for c in cases]
    assert got == want
    assert 0.05 < np.mean(want) < 0.8


@pytest.mark.parametrize("cluster", [1, 5, 64])
def test_cluster_vertex_ranges_cover_every_vertex_a_cluster_uses(monkeypatch, cluster):
    """face_clusters' vertex ranges (zbuffer.cluster_vertices), from which the depth maps
    project only the clusters they reach: the own ranges split the vertices in order, and
    each cluster's vertices lie in its own range or in those of the earlier clusters it
    lists (once each)."""
    monkeypatch.setattr(zbuffer, "CLUSTER", cluster)
    monkeypatch.setattr(zbuffer, "_CLUSTERS", [])
    V, F, _ = _dense_box_survey()
    Vs, Fs, cl_start, _, _, _, cl_vert = zbuffer.face_clusters(V, F)
    G = len(cl_start) - 1
    vstart, dstart, dep = cl_vert[:G + 1], cl_vert[G + 1:2 * G + 2], cl_vert[2 * G + 2:]
    assert vstart[0] == 0 and vstart[-1] == len(Vs) and np.all(np.diff(vstart) >= 0)
    assert dstart[0] == 0 and dstart[-1] == len(dep)
    owner = np.repeat(np.arange(G), np.diff(vstart))
    for g in range(G):
        used = np.unique(Fs[cl_start[g]:cl_start[g + 1]])
        listed = dep[dstart[g]:dstart[g + 1]]
        assert len(set(listed)) == len(listed) and np.all(listed < g)
        assert set(owner[used]) == {g} | set(listed) or (
            set(owner[used]) == set(listed) and vstart[g] == vstart[g + 1])
