"""addon.delivery.orthophoto: plane fitting, orthophoto resampling on analytic façades (exact
values, pixel <-> world mapping, first-hit occlusion, a real xatlas texture), TIFF and PNG output.
No bpy."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import tifffile

from addon.delivery import orthophoto as O
from addon.display.palettes import NO_DATA_RGB
from addon.errors import SurveyError
from addon.geometry import box_mesh
from addon.raycast import RayCaster
from addon.texturing import atlas as A
from helpers.synthetic import surface_points

# T = a + b x + c z (°C) on a wall in the plane y = 0, x 0..10 m, z 0..6 m, facing -Y
TA, TB, TC = 20.0, 0.7, -1.3
WALL = (10.0, 6.0)
MARGIN = 0.02                      # UV margin of the wall inside its texture region


def field(P):
    P = np.asarray(P, np.float64)
    return TA + TB * P[..., 0] + TC * P[..., 2]


def grid_wall(nx=8, nz=5, size=WALL):
    """Wall grid at y = 0 with outward normal -Y (counter-clockwise seen from -Y)."""
    xs, zs = np.linspace(0, size[0], nx + 1), np.linspace(0, size[1], nz + 1)
    X, Z = np.meshgrid(xs, zs)
    V = np.stack([X.ravel(), np.zeros(X.size), Z.ravel()], axis=1)
    k = nx + 1
    F = []
    for j in range(nz):
        for i in range(nx):
            a = j * k + i
            F += [(a, a + 1, a + k + 1), (a, a + k + 1, a + k)]
    return V, np.asarray(F, np.int64)


def wall_texture(V, F, width=500, height=300, u_range=(0.0, 1.0), size=WALL, n=3.0,
                 std=0.25):
    """Per-corner UVs mapping the wall linearly into u_range x 0..1 (with a margin) and a
    texture holding the analytic field at every texel centre of that region (so bilinear
    interpolation is exact)."""
    ua, ub = u_range[0] + MARGIN, u_range[1] - MARGIN
    va, vb = MARGIN, 1.0 - MARGIN

    def to_uv(P):
        return np.stack([ua + (ub - ua) * P[:, 0] / size[0],
                         va + (vb - va) * (1.0 - P[:, 2] / size[1])], axis=1)

    uvc = to_uv(V[F].reshape(-1, 3)).reshape(-1, 3, 2)
    uu = (np.arange(width) + 0.5) / width
    vv = (np.arange(height) + 0.5) / height
    x = (uu - ua) / (ub - ua) * size[0]
    z = (1.0 - (vv - va) / (vb - va)) * size[1]
    T = (TA + TB * x[None, :] + TC * z[:, None]).astype(np.float32)
    ch = {"T": T, "n": np.full(T.shape, n, np.float32), "std": np.full(T.shape, std, np.float32)}
    return uvc, ch


@pytest.fixture(scope="module")
def wall():
    V, F = grid_wall()
    uvc, ch = wall_texture(V, F)
    return V, F, uvc, ch


@pytest.fixture(scope="module")
def wall_ortho(wall):
    V, F, uvc, ch = wall
    plane = O.plane_from_faces(V, F)
    return O.orthophoto(V, F, uvc, ch, plane, 0.05)


# ----------------------------------------------------------------------------------- planes

def test_plane_from_faces_orientation_convention(wall):
    V, F, _, _ = wall
    pl = O.plane_from_faces(V, F)
    np.testing.assert_allclose(pl.normal, [0, -1, 0], atol=1e-12)   # winding: outside = -Y
    np.testing.assert_allclose(pl.u, [1, 0, 0], atol=1e-12)         # left to right from -Y
    np.testing.assert_allclose(pl.v, [0, 0, 1], atol=1e-12)         # up
    np.testing.assert_allclose(pl.origin, [5, 0, 3], atol=1e-12)
    assert pl.rms < 1e-12
    np.testing.assert_allclose(np.cross(pl.u, pl.v), pl.normal, atol=1e-12)
    # toward a point behind the wall flips the view (and so u)
    back = O.plane_from_faces(V, F, toward=[5, 10, 3])
    np.testing.assert_allclose(back.normal, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(back.u, [-1, 0, 0], atol=1e-12)
    # a subset: its own centroid
    half = V[F].mean(axis=1)[:, 0] < 5
    np.testing.assert_allclose(O.plane_from_faces(V, F, half).origin, [2.5, 0, 3], atol=1e-12)


def test_fit_plane_recovers_tilted_plane():
    rng = np.random.default_rng(1)
    n0 = np.array([0.3, -0.9, 0.35])
    n0 /= np.linalg.norm(n0)
    o0 = np.array([100.0, 200.0, 10.0])
    a = np.cross([0, 0, 1], n0)
    a /= np.linalg.norm(a)
    b = np.cross(n0, a)
    s, t = rng.uniform(-5, 5, 4000), rng.uniform(-3, 3, 4000)
    sigma = 0.002
    P = o0 + s[:, None] * a + t[:, None] * b + rng.normal(0, sigma, 4000)[:, None] * n0
    pl = O.fit_plane(P, toward=o0 + 10 * n0)
    assert np.dot(pl.normal, n0) > 1 - 1e-7
    assert abs(pl.u[2]) < 1e-12 and pl.v[2] > 0
    np.testing.assert_allclose(np.cross(pl.u, pl.v), pl.normal, atol=1e-12)
    assert pl.rms == pytest.approx(sigma, rel=0.05)
    assert np.linalg.norm(pl.origin - P.mean(axis=0)) < 1e-9
    # no `toward`: deterministic sign (largest component positive), here the back side
    assert np.dot(O.fit_plane(P).normal, n0) < -1 + 1e-7
    # weights: zero-weight outliers change nothing
    Q = np.concatenate([P, o0 + 50 * n0 + rng.normal(0, 1, (50, 3))])
    w = np.r_[np.ones(len(P)), np.zeros(50)]
    assert np.dot(O.fit_plane(Q, w, toward=o0 + 10 * n0).normal, n0) > 1 - 1e-7


def test_fit_plane_horizontal_uses_principal_axis():
    d = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    e = np.array([-1.0, 1.0, 0.0]) / math.sqrt(2)
    a, b = np.meshgrid(np.linspace(-10, 10, 41), np.linspace(-1, 1, 5))
    P = a.reshape(-1, 1) * d + b.reshape(-1, 1) * e + [0, 0, 2]
    pl = O.fit_plane(P, toward=[0, 0, 50])
    np.testing.assert_allclose(pl.normal, [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(pl.u, d, atol=1e-9)                # principal axis, +x
    np.testing.assert_allclose(np.cross(pl.u, pl.v), pl.normal, atol=1e-12)
    given = O.Plane.from_normal([0, 0, 0], [0, 0, -1])             # no points: world X
    np.testing.assert_allclose(given.u, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(given.v, [0, -1, 0], atol=1e-12)


def test_plane_from_faces_area_moments_match_dense_samples():
    """Exact triangle second moments = a fit to dense area-uniform surface samples (an L of
    two box sides, so the plane is a compromise with a known RMS)."""
    V, F = box_mesh((4.0, 3.0, 2.0), divisions=3)
    cen = V[F].mean(axis=1)
    sel = (np.abs(cen[:, 1] + 1.5) < 1e-9) | (np.abs(cen[:, 0] - 2.0) < 1e-9)
    pl = O.plane_from_faces(V, F, sel)
    P = surface_points(V, F[sel], 400_000, seed=3)
    ref = O.fit_plane(P, toward=pl.origin + pl.normal)
    assert abs(np.dot(pl.normal, ref.normal)) > 1 - 1e-4
    assert pl.rms == pytest.approx(ref.rms, rel=0.01)
    np.testing.assert_allclose(pl.origin, ref.origin, atol=0.01)


# ------------------------------------------------------------------------------ orthophoto

def test_embree_barycentric_convention(wall):
    V, F, _, _ = wall
    rng = np.random.default_rng(4)
    o = np.c_[rng.uniform(0.1, 9.9, 200), np.full(200, -3.0), rng.uniform(0.1, 5.9, 200)]
    d = np.array([0.2, 1.0, -0.1])
    d /= np.linalg.norm(d)
    t, f, bu, bv = RayCaster(V, F).intersect(o, np.broadcast_to(d, o.shape))
    ok = f >= 0
    tri = V[F[f[ok]]]
    p = tri[:, 0] + bu[ok, None] * (tri[:, 1] - tri[:, 0]) + bv[ok, None] * (tri[:, 2] - tri[:, 0])
    np.testing.assert_allclose(p, o[ok] + t[ok, None] * d, atol=1e-5)


def test_orthophoto_analytic_values_and_orientation(wall_ortho):
    o = wall_ortho
    assert (o.height, o.width) == (120, 200)
    assert o.extent == pytest.approx((-5.0, 5.0, -3.0, 3.0))
    assert o.T.dtype == np.float32 and np.isfinite(o.T).all()
    ii, jj = np.mgrid[0:o.height, 0:o.width]
    X = o.pixel_centre(ii, jj)
    assert np.abs(o.T - field(X)).max() < 2e-4
    # columns go left to right (+x seen from outside, -Y), rows go down
    assert np.all(np.diff(o.T, axis=1) > 0) and np.all(np.diff(o.T, axis=0) > 0)
    assert np.all(o.channels["n"] == 3) and np.all(o.channels["std"] == np.float32(0.25))
    assert np.abs(o.depth).max() < 1e-5 and np.all(o.face >= 0)


def test_pixel_world_mapping(wall_ortho):
    o = wall_ortho
    np.testing.assert_allclose(o.corner, [0, 0, 6], atol=1e-12)      # top-left from outside
    np.testing.assert_allclose(o.col_step, [0.05, 0, 0], atol=1e-15)
    np.testing.assert_allclose(o.row_step, [0, 0, -0.05], atol=1e-15)
    np.testing.assert_allclose(o.pixel_centre(0, 0), [0.025, 0, 5.975], atol=1e-12)
    np.testing.assert_allclose(o.pixel_centre(119, 199), [9.975, 0, 0.025], atol=1e-12)
    rng = np.random.default_rng(5)
    xy = rng.uniform(0, 100, (50, 2))
    d = rng.uniform(-1, 1, 50)
    back = o.world_to_pixel(o.pixel_to_world(xy[:, 0], xy[:, 1], d))
    np.testing.assert_allclose(back, np.c_[xy, d], atol=1e-9)
    g = o.geo_dict()
    assert g["corner_world"] == pytest.approx([0, 0, 6]) and g["width"] == 200


def test_orthophoto_tilted_plane_large_coordinates(wall):
    """A plane tilted 15° about Z through survey-frame coordinates: rays are oblique to the
    wall; the hit (pixel centre moved by its depth) carries the analytic value there."""
    V, F, uvc, ch = wall
    off = np.array([512000.0, 5400000.0, 300.0])
    f0 = lambda P: field(np.asarray(P) - off)
    a = math.radians(15)
    pl = O.Plane.from_normal(off + [5, 0, 3], [math.sin(a), -math.cos(a), 0.0])
    o = O.orthophoto(V + off, F, uvc, ch, pl, 0.04, extent=(-4, 4, -2.5, 2.5))
    assert (o.height, o.width) == (125, 200)
    ii, jj = np.mgrid[0:o.height, 0:o.width]
    hit = o.pixel_to_world(jj + 0.5, ii + 0.5, o.depth.astype(np.float64))
    assert np.abs(hit[..., 1] - off[1]).max() < 1e-3            # on the wall (y = 0)
    assert np.abs(o.T - f0(hit)).max() < 2e-3
    assert np.ptp(o.depth) > 1.0                                 # really oblique


def occluded_wall():
    """The wall plus a floating 1 m box 0.5..1.5 m in front of it (x 4..5, z 2..3). The wall
    maps into u 0..0.7 of the texture, the box's corners all to one texel at T = 50."""
    V, F = grid_wall()
    Vb, Fb = box_mesh((1.0, 1.0, 1.0), divisions=1)
    Vb = Vb + [4.5, -1.0, 2.0]
    V2 = np.concatenate([V, Vb])
    F2 = np.concatenate([F, Fb + len(V)])
    uvc, ch = wall_texture(V, F, u_range=(0.0, 0.7))
    H, W = ch["T"].shape
    ch["T"][:, int(0.8 * W):] = 50.0
    uvb = np.broadcast_to([0.9, 0.5], (len(Fb), 3, 2))
    return V2, F2, np.concatenate([uvc, uvb]), ch, len(F)


def test_orthophoto_first_hit_and_depth_window():
    V, F, uvc, ch, n_wall = occluded_wall()
    pl = O.plane_from_faces(V, F, np.arange(n_wall))
    o = O.orthophoto(V, F, uvc, ch, pl, 0.05, faces=np.arange(n_wall))
    ii, jj = np.mgrid[0:o.height, 0:o.width]
    X = o.pixel_centre(ii, jj)
    inside = (X[..., 0] > 4) & (X[..., 0] < 5) & (X[..., 2] > 2) & (X[..., 2] < 3)
    assert inside.sum() == 400
    assert np.all(o.T[inside] == 50.0)
    np.testing.assert_allclose(o.depth[inside], 1.5, atol=1e-5)
    assert np.all(o.face[inside] >= n_wall) and np.all(o.face[~inside] < n_wall)
    assert np.abs(o.T[~inside] - field(X[~inside])).max() < 2e-4
    # a depth window of +-0.3 m keeps only the wall
    o2 = O.orthophoto(V, F, uvc, ch, pl, 0.05, max_depth=0.3)
    assert o2.T.shape == o.T.shape
    assert np.abs(o2.T - field(X)).max() < 2e-4 and np.all(o2.face < n_wall)
    # the default extent covers only faces within the window (here: the wall)
    assert o2.extent == pytest.approx(o.extent)


def test_orthophoto_no_hit_is_nan(wall):
    V, F, uvc, ch = wall
    pl = O.plane_from_faces(V, F)
    o = O.orthophoto(V, F, uvc, ch, pl, 0.1, extent=(-6, 6, -3, 3))   # 1 m beyond each side
    assert o.width == 120
    assert np.isnan(o.T[:, :10]).all() and np.isnan(o.T[:, -10:]).all()
    assert np.all(o.channels["n"][:, :10] == 0) and np.all(o.face[:, :10] == -1)
    assert np.isfinite(o.T[:, 10:-10]).all()
    with pytest.raises(SurveyError, match="pixels"):
        O.orthophoto(V, F, uvc, ch, pl, 0.001, max_pixels=10_000)


def test_orthophoto_from_xatlas_texture():
    """The real pipeline's texture (xatlas charts, texel rasterisation, gutter fill): values
    within a texel's worth of the analytic field, provenance exact."""
    V, F = box_mesh((12.0, 8.0, 6.0))
    ts = 0.05
    at = A.unwrap(V, F, texel_size=ts)
    surf = A.rasterize(at)
    H, W = at.height, at.width
    T = np.full((H, W), np.nan, np.float32)
    T[surf.rows, surf.cols] = field(surf.xyz)
    cov = surf.covered()
    chart = A.chart_map(at, surf)
    n = np.zeros((H, W), np.float32)
    n[cov] = 2
    std = np.full((H, W), np.nan, np.float32)
    std[cov] = 0.3
    ch = {"T": A.gutter_fill(T, cov, chart, at.padding + 1), "n": n, "std": std}
    side = np.flatnonzero(np.abs(V[F].mean(axis=1)[:, 1] + 4) < 1e-9)
    pl = O.plane_from_faces(V, F, side, toward=[0, -30, 3])
    o = O.orthophoto(V, F, at, ch, pl, 0.03, max_depth=0.2, faces=side)
    ii, jj = np.mgrid[0:o.height, 0:o.width]
    err = np.abs(o.T - field(o.pixel_centre(ii, jj)))
    grad = math.hypot(TB, TC)
    assert np.isfinite(o.T).all()
    assert err.max() < 1.5 * grad * ts and np.median(err) < 1e-4
    assert np.all(o.channels["n"] == 2) and np.all(o.channels["std"] == np.float32(0.3))


# ================================================================================== files

def test_write_tiff_round_trip_and_metadata(wall_ortho, tmp_path):
    o = wall_ortho
    T = o.T.copy()
    T[:5, :7] = np.nan
    oo = O.Ortho(T, o.channels, o.depth, o.face, o.plane, o.pixel_size, o.extent)
    path = str(tmp_path / "ortho.tif")
    assert O.write_ortho_tiff(path, oo, world_file=True) == path
    back = tifffile.imread(path)
    assert back.dtype == np.float32 and back.shape == T.shape
    assert np.array_equal(back.view(np.uint32), T.view(np.uint32))     # bit for bit, NaN too
    with tifffile.TiffFile(path) as tf:
        page = tf.pages[0]
        assert page.tags[42113].value == "nan"
        meta = json.loads(page.description)
        assert page.tags["ResolutionUnit"].value == 3                  # centimetre
        xr = page.tags["XResolution"].value
        assert xr[0] / xr[1] == pytest.approx(0.2)                     # 5 cm pixels
    assert meta["units"] == "degC" and meta["pixel_size_m"] == 0.05
    assert meta["grid"]["corner_world"] == pytest.approx([0, 0, 6])
    assert meta["grid"]["row_step_world"] == pytest.approx([0, 0, -0.05])
    assert meta["plane"]["normal"] == pytest.approx([0, -1, 0])
    tfw = [float(x) for x in open(str(tmp_path / "ortho.tfw")).read().split()]
    assert tfw == pytest.approx([0.05, 0, 0, -0.05, -4.975, 2.975])


def test_files_refuse_to_overwrite(wall_ortho, tmp_path):
    for name, write in (("a.tif", O.write_ortho_tiff), ("a.png", O.write_ortho_png)):
        path = tmp_path / name
        path.write_bytes(b"keep")
        with pytest.raises(SurveyError) as e:
            write(str(path), wall_ortho)
        assert str(path) in str(e.value) and path.read_bytes() == b"keep"
        write(str(path), wall_ortho, overwrite=True)
        assert path.read_bytes() != b"keep"


@pytest.mark.parametrize("width,length,label", [
    (10.0, 2.0, "2 m"), (4.0, 1.0, "1 m"), (1.0, 0.2, "20 cm"), (2.2, 0.5, "50 cm"),
    (0.02, 0.005, "5 mm"), (300.0, 50.0, "50 m")])
def test_scale_bar_length(width, length, label):
    assert O.scale_bar_length(width) == (pytest.approx(length), label)


def test_png_scale_bar_legend_and_nodata(wall_ortho, tmp_path):
    o = wall_ortho
    T = o.T.copy()
    T[:10, :20] = np.nan
    oo = O.Ortho(T, o.channels, o.depth, o.face, o.plane, o.pixel_size, o.extent)
    info = O.write_ortho_png(str(tmp_path / "o.png"), oo, "iron", 10.0, 30.0)
    img = cv2.imread(info["path"], cv2.IMREAD_UNCHANGED)
    assert img.shape[2] == 4
    rgba = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    sb = info["scale_bar"]
    assert sb["label"] == "2 m" and sb["length_m"] == 2.0
    assert sb["pixels"] == round(sb["length_m"] / o.pixel_size) == 40
    x0, y0, x1, y1 = sb["box"]
    row = rgba[(y0 + y1) // 2]
    black = np.all(row[:, :3] == 0, axis=1) & (row[:, 3] == 255)
    run = np.flatnonzero(black[x0:])
    length = int(np.argmax(np.diff(np.r_[run, -5]) != 1)) + 1 if run[0] == 0 else 0
    assert length == sb["pixels"] and not black[x0 - 1]
    # image: colours where known, transparent where NaN
    ix0, iy0, ix1, iy1 = info["image_box"]
    assert (ix1 - ix0, iy1 - iy0) == (o.width, o.height)
    area = rgba[iy0:iy1, ix0:ix1]
    assert np.all(area[:10, :20, 3] == 0) and np.all(area[10:, :, 3] == 255)
    from addon.display.palettes import colorize
    np.testing.assert_array_equal(area[10:, :, :3], colorize(T[10:], 10.0, 30.0, "iron"))
    # legend beside the image, holding the palette's colours
    lx0, ly0, lx1, ly1 = info["legend_box"]
    assert lx0 >= ix1 and rgba.shape[1] >= lx1
    leg = rgba[ly0:ly1, lx0:lx1, :3].reshape(-1, 3)
    from addon.display.palettes import palette_lut
    lut = palette_lut("iron")
    present = (leg[:, None, :] == lut[None, :, :]).all(axis=2).any(axis=0)
    assert present.sum() > 150 and present[3] and present[128] and present[252]
    # grey no data
    img2, _ = O.ortho_png_image(oo, "iron", 10.0, 30.0, nodata="grey")
    assert np.all(img2[iy0:iy0 + 10, ix0:ix0 + 20, :3] == NO_DATA_RGB)
    assert np.all(img2[iy0:iy0 + 10, ix0:ix0 + 20, 3] == 255)


def test_the_default_facade_is_the_wall_the_cameras_face():
    """No plane, material or selection given: the orthophoto's plane is fitted to one wall
    (the one most cameras are in front of, by area), never to the whole building."""
    from helpers.synthetic_thermal import BUILDING_BOX, irregular_box

    V, F, side = irregular_box(BUILDING_BOX, (12, 8, 6), np.random.default_rng(3))
    (x0, x1), (y0, y1), (z0, z1) = BUILDING_BOX
    cx, cz = 0.5 * (x0 + x1), 0.5 * (z0 + z1)
    front = np.array([[cx + dx, y0 - 12.0, cz + dz] for dx in (-4, 0, 4) for dz in (-1, 2)])
    for eyes, wall in ((front, 0), (front * [1, -1, 1] + [0, y0 + y1, 0], 1)):
        got = O.dominant_facade(V, F, eyes)
        assert set(side[got]) == {wall}
        assert got.sum() >= 0.95 * (side == wall).sum()
        plane = O.plane_from_faces(V, F, got, toward=eyes)
        assert abs(abs(plane.normal[1]) - 1) < 1e-9 and plane.rms < 1e-9
    # with the cameras all round, still one planar wall (the heaviest), not the building
    ring = np.array([[cx + 30 * np.cos(a), 0.5 * (y0 + y1) + 30 * np.sin(a), cz]
                     for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)])
    got = O.dominant_facade(V, F, ring)
    assert len(set(side[got])) == 1
    assert O.plane_from_faces(V, F, got, toward=ring).rms < 1e-9
    all_faces = O.plane_from_faces(V, F, None, toward=ring)
    assert all_faces.rms > 0.5                  # what the old default fitted: meaningless
