"""addon.texturing.raster.rasterize_fast (what addon.texturing.atlas.rasterize runs): bit-identical
to the numpy rasteriser it replaced (tests/helpers/raster_reference.py), same texel order,
same overlap and small-face handling. No bpy."""

from __future__ import annotations

import numpy as np
import pytest

from addon.geometry import box_mesh
from addon.texturing import atlas as A
from addon.texturing.raster import rasterize_fast
from helpers.meshes import bumpy_grid, fan_on_texel_centres
from helpers.raster_reference import rasterize_reference

FIELDS = ("rows", "cols", "xyz", "normal", "face", "bary", "area", "overlaps", "extra")


def assert_same(at, small_faces=True, **kw):
    """rasterize_fast == rasterize, bit for bit (floats compared as raw bits: -0.0 and NaN
    payloads count too); returns the numpy surface."""
    s = rasterize_reference(at, small_faces=small_faces, **kw)
    got = rasterize_fast(at.width, at.height, at.faces, at.uv, at.vertices, small_faces)
    assert len(got) == len(FIELDS)
    ref = (s.rows, s.cols, s.xyz, s.normal, s.face, s.bary, s.area, s.overlaps, s.extra)
    for name, a, b in zip(FIELDS, ref, got):
        if isinstance(a, np.ndarray):
            assert isinstance(b, np.ndarray), name
            assert a.dtype == b.dtype and a.shape == b.shape, (name, a.dtype, b.dtype,
                                                               a.shape, b.shape)
            assert np.array_equal(a, b), name
            ab = np.ascontiguousarray(a).view(np.uint8)
            bb = np.ascontiguousarray(b).view(np.uint8)
            assert np.array_equal(ab, bb), name + " (bits)"
        else:
            assert type(b) is type(a) and a == b, (name, a, b)
    return s


def check_both(at):
    s1 = assert_same(at, True)
    s0 = assert_same(at, False)
    assert s0.extra == 0
    return s1, s0


# ----------------------------------------------------------------------- xatlas atlases

def test_xatlas_box():
    V, F = box_mesh((12.0, 8.0, 6.0), 6)
    at = A.unwrap(V, F, texel_size=0.05)
    s1, s0 = check_both(at)
    assert len(s1) > 50_000 and s1.overlaps == 0


@pytest.mark.parametrize("size", [128, 200])
def test_xatlas_noisy_grid_with_small_faces(size):
    """A coarse texture for many faces: slivers and faces without a texel centre."""
    V, F = bumpy_grid(70)
    at = A.unwrap(V, F, texture_size=size)
    s1, s0 = check_both(at)
    assert s1.extra > 0                                   # the extras are exercised
    assert len(s1) == len(s0) + s1.extra


def test_xatlas_atlas_with_degenerate_and_repeated_faces():
    V, F = box_mesh((12.0, 8.0, 6.0), 4)
    at = A.unwrap(V, F, texel_size=0.1)
    # repeat some faces (same UVs: overlaps) and add a face with zero UV and 3D area
    Fx = np.vstack([at.faces, at.faces[:7], [[0, 0, 1]]])
    at2 = A.Atlas(at.width, at.height, at.texel_size, at.vertices, Fx, at.uv, at.vertex_map,
                  np.concatenate([at.chart, at.chart[:7], [-1]]), at.padding)
    s1, _ = check_both(at2)
    assert s1.overlaps > 0


# ---------------------------------------------------------------------- hand-made atlases

def atlas_from_texels(W, H, uvt, faces, V=None):
    uvt = np.asarray(uvt, np.float64)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if V is None:
        V = np.concatenate([uvt, np.zeros((len(uvt), 1))], axis=1)
    return A.Atlas(W, H, 1.0, np.asarray(V, np.float64), faces, uvt / (W, H),
                   np.arange(len(uvt)), np.zeros(len(faces), np.int64), 2)


def test_watertight_on_texel_centres_top_left_rule():
    """Vertices on texel centres, mixed orientations, a fan of 8 around one centre (shared
    edges and vertices on centres), as tests/test_atlas.py builds it."""
    W, H, uvt, faces = fan_on_texel_centres()
    at = atlas_from_texels(W, H, uvt, faces)
    s1, s0 = check_both(at)
    assert len(s0) == 16 and s1.extra > 0


def test_horizontal_and_vertical_edges_through_centres():
    """Axis-aligned edges exactly on centre rows/columns (dy == 0 and dx == 0 edges), both
    windings, a non-square atlas."""
    W, H = 13, 7
    uvt = [[0.5, 0.5], [6.5, 0.5], [0.5, 4.5], [6.5, 4.5], [12.5, 6.5], [12.5, 0.5]]
    faces = [[0, 1, 2], [1, 3, 2], [1, 5, 3], [3, 5, 4], [2, 3, 4]]
    at = atlas_from_texels(W, H, uvt, faces)
    check_both(at)
    faces = np.array(faces)[:, ::-1]
    check_both(atlas_from_texels(W, H, uvt, faces))


def test_degenerate_overlapping_tiny_and_outside_faces():
    W, H = 32, 24
    uvt = np.array([
        [2.0, 2.0], [20.0, 3.0], [4.0, 18.0],             # 0-2 a big face
        [3.0, 3.0], [25.0, 4.0], [6.0, 20.0],             # 3-5 overlapping it
        [10.0, 10.0], [10.0, 10.0], [10.0, 10.0],         # 6-8 zero area (a point)
        [1.0, 1.0], [5.0, 5.0], [9.0, 9.0],               # 9-11 zero area (collinear)
        [28.1, 20.1], [28.3, 20.2], [28.2, 20.4],         # 12-14 tiny, no centre
        [28.15, 20.15], [28.35, 20.25], [28.25, 20.45],   # 15-17 tiny, same centroid texel
        [8.1, 8.1], [8.3, 8.2], [8.2, 8.4],               # 18-20 tiny inside the big face
        [-3.0, -2.0], [5.0, -1.0], [-1.0, 6.0],           # 21-23 partly outside
        [30.0, 22.0], [40.0, 23.0], [31.0, 30.0],         # 24-26 partly outside
        [-2.2, 10.1], [-2.1, 10.3], [-2.3, 10.4],         # 27-29 tiny, outside (clipped)
        [31.9, 23.9], [31.95, 23.99], [31.99, 23.95],     # 30-32 tiny, last texel
        [15.5, 0.5], [18.5, 0.5], [15.5, 0.5000001],      # 33-35 sliver along a centre row
    ])
    faces = [[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11], [12, 13, 14], [15, 16, 17],
             [18, 19, 20], [21, 22, 23], [24, 25, 26], [27, 28, 29], [30, 31, 32],
             [33, 34, 35], [14, 13, 12], [2, 1, 0]]
    rng = np.random.default_rng(3)
    V = rng.normal(size=(len(uvt), 3)) * 10
    V[[12, 13, 14]] = V[12]                               # tiny face, zero 3D area: no extra
    at = atlas_from_texels(W, H, uvt, faces, V)
    s1, s0 = check_both(at)
    assert s1.overlaps > 0 and s1.extra > 0
    # tiny, outside, corner and sliver faces alone: few or no exact texels, mostly extras
    at_one = atlas_from_texels(W, H, uvt, faces[4:7] + faces[9:12], V)
    check_both(at_one)


def test_half_texel_fixed_point_ties_and_random_soup():
    """Random triangles (heavy overlaps) with corners on a 1/2048-texel grid: np.rint ties
    (half to even), edges and vertices through centres, all windings."""
    rng = np.random.default_rng(7)
    W, H = 48, 40
    for n, scale in ((300, 6.0), (60, 30.0), (2000, 0.8)):
        c = rng.uniform(-2, [W + 2, H + 2], (n, 1, 2))
        t = c + rng.normal(0, scale, (n, 3, 2))
        t = np.round(t * 2048) / 2048                    # many exact x.5 / 1024 ties
        t[::5] = np.round(t[::5] * 2) / 2                # corners on centres and corners
        uvt = t.reshape(-1, 2)
        faces = np.arange(3 * n).reshape(n, 3)
        V = np.concatenate([uvt, rng.normal(0, 1, (len(uvt), 1))], axis=1)
        V[3:9] = V[3]                                    # zero 3D area faces
        at = atlas_from_texels(W, H, uvt, faces, V)
        s1, s0 = check_both(at)
        assert s0.overlaps > 0


def test_shared_vertex_atlas_with_ties():
    """A shared-vertex triangulated grid whose vertices sit on fixed-point ties (x + 1/2048
    texel) and texel centres, jittered: watertight, every centre once."""
    rng = np.random.default_rng(11)
    W, H = 40, 36
    n = 12
    g = np.linspace(1.5, 34.5, n + 1)
    gx, gy = np.meshgrid(g, g)
    uvt = np.stack([gx.ravel(), gy.ravel()], axis=1)
    inner = (gx.ravel() > 2) & (gx.ravel() < 34) & (gy.ravel() > 2) & (gy.ravel() < 34)
    uvt[inner] += rng.integers(-1, 2, (int(inner.sum()), 2)) * (0.5 + 1 / 2048)
    k = n + 1
    a = (np.arange(n)[:, None] * k + np.arange(n)[None, :]).ravel()
    F = np.concatenate([np.stack([a, a + 1, a + k + 1], 1), np.stack([a, a + k + 1, a + k], 1)])
    F[1::4] = F[1::4, ::-1]
    at = atlas_from_texels(W, H, uvt, F)
    s1, s0 = check_both(at)
    assert s0.overlaps == 0


def test_no_faces_and_no_texels():
    at = atlas_from_texels(16, 16, np.zeros((0, 2)), np.zeros((0, 3), np.int64),
                           np.zeros((0, 3)))
    check_both(at)
    at = atlas_from_texels(16, 16, [[3.1, 3.1], [3.2, 3.1], [3.1, 3.3]], [[0, 1, 2]])
    s1, s0 = check_both(at)
    assert len(s0) == 0 and s1.extra == 1


def test_texel_order_and_views():
    """Texels come by face, row, column; the returned arrays are usable as TexelSurface
    fields."""
    V, F = box_mesh((3.0, 2.0, 1.0), 3)
    at = A.unwrap(V, F, texel_size=0.02)
    rows, cols, xyz, normal, face, bary, area, ov, extra = rasterize_fast(
        at.width, at.height, at.faces, at.uv, at.vertices)
    n = len(rows) - extra
    key = (face[:n] * at.height + rows[:n]) * at.width + cols[:n]
    assert np.all(np.diff(key) > 0)
    s = A.TexelSurface(at.width, at.height, rows, cols, xyz, normal, face, bary, area, ov,
                       extra)
    assert s.covered().sum() == len(s)


def test_fixed_point_is_one_1024th_texel_in_both_rasterisers():
    """The snapping grid the docstrings state (1/1024 texel), the same in the reference."""
    from addon.texturing import raster as atlas_raster
    from helpers import raster_reference

    assert atlas_raster.SUBPIXEL == 1024 and raster_reference.SUBPIXEL == 1024


@pytest.mark.parametrize("small_faces", [True, False])
def test_atlas_rasterize_keeps_normals_per_face(small_faces):
    """addon.texturing.atlas.rasterize stores one normal per face; TexelSurface.normal (and
    normals_of) give every texel exactly the reference's per-texel normal, extras and a
    tile (faces=) included, and the other fields are the reference's."""
    V, F = bumpy_grid(70)
    at = A.unwrap(V, F, texture_size=128)
    ref = rasterize_reference(at, small_faces=small_faces)
    got = A.rasterize(at, small_faces=small_faces)
    assert got.texel_normal is None and got.face_normals.shape == (len(at.faces), 3)
    assert not small_faces or got.extra > 0
    for name in ("rows", "cols", "xyz", "face", "bary"):
        assert np.array_equal(getattr(got, name), getattr(ref, name)), name
    assert np.array_equal(got.normal, ref.normal)
    idx = np.arange(0, len(ref), 7)
    assert np.array_equal(got.normals_of(idx), ref.normal[idx])
    tile = np.arange(len(at.faces))[::3]
    ref_t = rasterize_reference(at, small_faces=small_faces, faces=tile)
    got_t = A.rasterize(at, small_faces=small_faces, faces=tile)
    assert np.array_equal(got_t.face, ref_t.face)
    assert np.array_equal(got_t.normal, ref_t.normal)


def test_compiled_areas_are_numpy_bits():
    """face_areas and uv_areas (compiled) give numpy's np.cross / norm and UV cross bits."""
    from addon.geometry import face_areas
    from addon.texturing.raster import uv_areas

    rng = np.random.default_rng(7)
    V = rng.normal(size=(500, 3)) * np.array([1e5, 3.0, 1e-3])   # UTM-like and tiny
    F = rng.integers(0, 500, (4000, 3))
    tri = V[F]
    ref = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert np.array_equal(face_areas(V, F).view(np.int64), ref.view(np.int64))
    uv = rng.random((500, 2)) * 4096
    t = uv[F]
    ref = 0.5 * np.abs((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                       - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))
    assert np.array_equal(uv_areas(uv, F).view(np.int64), ref.view(np.int64))


def test_parallel_fill_and_scatters_match_numpy():
    """fill / scatter / put / scatter_take (the texture images' assembly) = numpy's
    assignments, for the dtypes the images use."""
    from addon.texturing.raster import fill, put, scatter, scatter_take

    rng = np.random.default_rng(3)
    n = 50_000
    lin = rng.permutation(2 * n)[:n].astype(np.int64)      # unique, scattered
    for dtype, value in ((np.float32, np.nan), (np.bool_, False), (np.int32, -1)):
        got = np.empty(2 * n, dtype)
        fill(got, dtype(value))
        assert np.array_equal(got, np.full(2 * n, value, dtype), equal_nan=True)
    src = rng.normal(size=n).astype(np.float32)
    ref = np.full(2 * n, np.nan, np.float32)
    ref[lin] = src
    got = np.full(2 * n, np.nan, np.float32)
    scatter(lin, src, got)
    assert np.array_equal(got.view(np.uint32), ref.view(np.uint32))
    cov = np.zeros(2 * n, bool)
    put(lin, True, cov)
    assert cov.sum() == n and cov[lin].all()
    face = rng.integers(0, 700, n)
    table = rng.integers(-2, 5000, 700).astype(np.int32)
    ref = np.full(2 * n, -1, np.int32)
    ref[lin] = table[face]
    got = np.full(2 * n, -1, np.int32)
    scatter_take(lin, face, table, got)
    assert np.array_equal(got, ref)


def test_texture_images_from_spare_memory():
    """addon.texturing.job._texture_images: carved from fusion's spare maps when they fit (no
    image overlaps another, all inside the spare buffer), new arrays otherwise; the same
    dtypes, shapes and fill values either way."""
    from addon.texturing.job import CHANNELS, _texture_images

    H, W = 48, 40
    fills = {"T": np.nan, "n": 0.0, "std": np.nan, "best": -1.0, "angle": np.nan,
             "gsd": np.nan, "distance": np.nan}
    spare = np.full((H * W * 5, 2), 7.0, np.float32)        # as fusion's (P, 2) maps
    a_ch, a_cov, a_chart = _texture_images(H, W, fills, (spare,))
    b_ch, b_cov, b_chart = _texture_images(H, W, fills)
    c_ch, c_cov, c_chart = _texture_images(H, W, fills, (spare[:H * W],))   # too small
    arrays = list(a_ch.values()) + [a_cov, a_chart]
    for x in arrays:
        assert np.shares_memory(x, spare)
    for i, x in enumerate(arrays):
        for y in arrays[i + 1:]:
            assert not np.shares_memory(x, y)
    for x in list(c_ch.values()) + [c_cov, c_chart]:
        assert not np.shares_memory(x, spare)
    for ch, cov, chart in ((a_ch, a_cov, a_chart), (b_ch, b_cov, b_chart),
                           (c_ch, c_cov, c_chart)):
        assert list(ch) == list(CHANNELS)
        for name in CHANNELS:
            assert ch[name].shape == (H, W) and ch[name].dtype == np.float32
            assert np.array_equal(ch[name], np.full((H, W), fills[name], np.float32),
                                  equal_nan=True)
        assert cov.dtype == np.bool_ and cov.shape == (H, W) and not cov.any()
        assert chart.dtype == np.int32 and (chart == -1).all()


def test_viewer_channels_and_gutter_copy_match_numpy():
    """viewer_channels = numpy's where / isfinite (inf and NaN are no data); gutter_apply
    copies values bit for bit (NaN payloads too), from the source texel or in place."""
    from addon.texturing.raster import gutter_apply, viewer_channels

    rng = np.random.default_rng(5)
    T = rng.normal(20, 5, 10_000).astype(np.float32)
    T[rng.random(T.size) < 0.3] = np.nan
    T[:4] = [np.inf, -np.inf, np.uint32(0x7FC00123).view(np.float32), -0.0]
    Y, A = np.empty_like(T), np.empty_like(T)
    viewer_channels(T, np.float32(-273.15), Y, A)
    known = np.isfinite(T)
    assert np.array_equal(Y.view(np.uint32),
                          np.where(known, T, np.float32(-273.15)).view(np.uint32))
    assert np.array_equal(A, known.astype(np.float32))
    img = rng.normal(size=(T.size, 3)).astype(np.float32)
    img[7, 1] = np.uint32(0xFFC00F00).view(np.float32)
    src = np.where(rng.random(T.size) < 0.4, rng.integers(0, T.size, T.size), -1)
    src[3] = 7
    src = src.astype(np.int32)
    out = np.empty_like(img)
    gutter_apply(src, img, out)
    ref = img.copy()
    at = src >= 0
    ref[at] = img[src[at]]
    assert np.array_equal(out.view(np.uint32), ref.view(np.uint32))


@pytest.mark.parametrize("shape,r", [((30, 41), 3), ((5, 2), 3), ((7, 9), 1), ((3, 1), 4)])
def test_row_counts_are_the_covered_texels_of_each_row_window(shape, r):
    """gutter_sources' quick test: covered texels of row y within columns x - r .. x + r."""
    from addon.texturing.raster import _row_counts

    cov = np.random.default_rng(r).random(shape) < 0.3
    want = np.array([[cov[y, max(x - r, 0):x + r + 1].sum() for x in range(shape[1])]
                     for y in range(shape[0])])
    np.testing.assert_array_equal(_row_counts(cov, r), want)


def test_face_centroids_are_numpys_bits():
    """geometry.face_centroids (compiled for float64 points) against numpy's expression, bit
    for bit, over 3-D and 2-D points at survey (UTM-sized) and small scales; other inputs
    (float32, 1-D) take numpy's path and give its dtype."""
    from addon.geometry import face_centroids

    rng = np.random.default_rng(7)
    for D, scale in ((3, 1.0), (3, 5e5), (2, 1e-3)):
        V = rng.normal(size=(500, D)) * scale + scale
        F = rng.integers(0, 500, size=(2000, 3))
        want = (V[F[:, 0]] + V[F[:, 1]] + V[F[:, 2]]) / 3
        got = face_centroids(V, F)
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got.view(np.uint64), want.view(np.uint64))
    V32 = V.astype(np.float32)
    assert face_centroids(V32, F).dtype == np.float32
    np.testing.assert_array_equal(face_centroids(V32, F),
                                  (V32[F[:, 0]] + V32[F[:, 1]] + V32[F[:, 2]]) / 3)
    u = rng.normal(size=500)
    np.testing.assert_array_equal(face_centroids(u, F), (u[F[:, 0]] + u[F[:, 1]] + u[F[:, 2]]) / 3)
    assert face_centroids(V, F[:0]).shape == (0, 2)
