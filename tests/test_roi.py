"""addon.inspection.roi: texel areas, region statistics, region growing over seams, line profiles
and their exports, on a synthetic box with an analytic temperature field. No bpy."""

from __future__ import annotations

import csv
import json
import math

import cv2
import numpy as np
import pytest

from addon.errors import SurveyError
from addon.geometry import box_mesh
from addon.inspection import roi
from addon.texturing import atlas as A

BOX = (12.0, 8.0, 6.0)
TS = 0.05
# T = a x + b z + c  (°C)
TA, TB, TC = 0.5, 2.0, 20.0
GRAD = math.hypot(TA, TB)          # |grad T| on every side (at most: it has no y part)


def field(P):
    P = np.asarray(P, dtype=np.float64)
    return TA * P[..., 0] + TB * P[..., 2] + TC


@pytest.fixture(scope="module")
def box():
    V, F = box_mesh(BOX)
    at = A.unwrap(V, F, texel_size=TS)
    surf = A.rasterize(at)
    T = field(surf.xyz)
    return V, F, at, surf, T


def side_faces(V, F, axis, value):
    cen = V[F].mean(axis=1)
    return np.nonzero(np.abs(cen[:, axis] - value) < 1e-9)[0]


# ------------------------------------------------------------------------------ areas

def test_texel_areas_sum_to_mesh_and_face_areas(box):
    V, F, at, surf, _ = box
    a = roi.texel_areas(at, surf)
    assert a.shape == (len(surf),) and np.all(a > 0)
    assert a.sum() == pytest.approx(432.0, rel=1e-9)
    tri = V[F]
    fa = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    per_face = np.bincount(surf.face, weights=a, minlength=len(F))
    np.testing.assert_allclose(per_face, fa, rtol=1e-9)


def test_texel_areas_orphan_face_keeps_total(box):
    """A face without any texel (dropped here by hand) hands its area to a nearby texel."""
    V, F, at, surf, _ = box
    keep = surf.face != 0
    cut = A.TexelSurface(surf.width, surf.height, surf.rows[keep], surf.cols[keep],
                         surf.xyz[keep], surf.normal[keep], surf.face[keep], surf.bary[keep],
                         surf.area)
    a = roi.texel_areas(at, cut)
    assert a.sum() == pytest.approx(432.0, rel=1e-9)


# -------------------------------------------------------------------------- statistics

@pytest.mark.parametrize("axis,value,area,centre", [
    (1, -4.0, 12 * 6, TC + TB * 3),                 # -y side: x in +-6, z in 0..6
    (0, 6.0, 8 * 6, TC + TA * 6 + TB * 3),          # +x side
    (2, 6.0, 12 * 8, TC + TB * 6),                  # top
])
def test_side_region_stats(box, axis, value, area, centre):
    V, F, at, surf, T = box
    a = roi.texel_areas(at, surf)
    mask = roi.region_from_faces(surf, side_faces(V, F, axis, value))
    st = roi.region_stats("side", T, a, mask, above=(centre, 1e3), below=(centre,))
    assert st.area_m2 == pytest.approx(area, rel=1e-9)
    assert st.area_seen_m2 == pytest.approx(area, rel=1e-9)
    # Mean: per face, texel areas are equal, so the face's mean is T at the centroid of its
    # texel centres, which lies within about one texel (TS) of the face's true centroid
    # (the uncovered boundary strip is less than a texel wide): error <= |grad T| * TS.
    # For a linear field the area-weighted mean of a rectangle is its centre value.
    tol = GRAD * TS
    assert abs(st.mean - centre) <= tol
    assert abs(st.median - centre) <= tol
    # min / max: the true extremes lie at the rectangle's corners / edges; the nearest texel
    # centre is within a texel diagonal (sqrt 2 TS) of them. (1e-5 slack: xatlas' float32
    # UVs can put a centre that lies on a chart border ~1e-6 m outside the face.)
    lo = field(V[F[side_faces(V, F, axis, value)]].reshape(-1, 3)).min()
    hi = field(V[F[side_faces(V, F, axis, value)]].reshape(-1, 3)).max()
    assert lo - 1e-5 <= st.min <= lo + GRAD * TS * math.sqrt(2) + 1e-5
    assert hi - GRAD * TS * math.sqrt(2) - 1e-5 <= st.max <= hi + 1e-5
    # symmetric distribution of a linear field on a rectangle: half the area above the mean
    if hi > lo:
        assert st.share_above[float(centre)] == pytest.approx(0.5, abs=0.02)
        assert st.share_below[float(centre)] == pytest.approx(0.5, abs=0.02)
    assert st.share_above[1e3] == 0.0
    # std of a linear field on a rectangle: sqrt(sum (g_i L_i)^2 / 12)
    ext = np.ptp(V[F[side_faces(V, F, axis, value)]].reshape(-1, 3), axis=0)
    g = np.array([TA, 0.0, TB])
    assert st.std == pytest.approx(math.sqrt(np.sum((g * ext) ** 2) / 12), rel=0.02)


def test_stats_with_unseen_texels_and_delta_t(box):
    V, F, at, surf, T = box
    a = roi.texel_areas(at, surf)
    m1 = roi.region_from_faces(surf, side_faces(V, F, 1, -4.0))
    m2 = roi.region_from_faces(surf, side_faces(V, F, 2, 6.0))
    s1 = roi.region_stats("south", T, a, m1)
    s2 = roi.region_stats("roof", T, a, m2)
    d = roi.delta_t(s2, s1)
    assert d["a"] == "roof" and d["b"] == "south"
    assert d["mean"] == pytest.approx((TC + 6 * TB) - (TC + 3 * TB), abs=2 * GRAD * TS)
    assert d["median"] == pytest.approx(3 * TB, abs=2 * GRAD * TS)
    # unseen texels: the area stays, the seen area shrinks, the stats ignore them
    Tn = T.copy()
    hide = m1 & (surf.xyz[:, 0] < 0)
    Tn[hide] = np.nan
    s3 = roi.region_stats("half", Tn, a, m1)
    assert s3.area_m2 == pytest.approx(72.0, rel=1e-9)
    assert s3.area_seen_m2 == pytest.approx(36.0, rel=0.02)
    assert s3.mean == pytest.approx(TC + 3 * TB + TA * 3, abs=GRAD * TS)
    empty = roi.region_stats("none", Tn, a, hide, above=(0.0,))
    assert empty.area_seen_m2 == 0 and math.isnan(empty.mean)
    assert empty.as_dict()["mean"] is None and empty.as_dict()["share_above"] == {"0": None}


def test_weighted_median_and_std():
    T = np.array([1.0, 2.0, 3.0, np.nan])
    a = np.array([1.0, 1.0, 2.0, 5.0])
    st = roi.region_stats("x", T, a, np.ones(4, bool), above=(2.0,), below=(2.0,))
    assert st.n_texels == 4 and st.area_m2 == 9.0 and st.area_seen_m2 == 4.0
    assert st.mean == pytest.approx(9.0 / 4)
    assert st.median == pytest.approx(2.5)          # half the area is <= 2, half is 3
    assert st.std == pytest.approx(math.sqrt((1.5625 + 0.0625 + 2 * 0.5625) / 4))
    assert st.share_above[2.0] == 0.5 and st.share_below[2.0] == 0.25


# ------------------------------------------------------------------------ region growing

def test_grow_region_crosses_seam_and_stops_at_range(box):
    V, F, at, surf, T = box
    south, east = side_faces(V, F, 1, -4.0), side_faces(V, F, 0, 6.0)
    # the two sides are separate charts: crossing between them needs the seam links
    assert set(at.chart[south]).isdisjoint(at.chart[east])
    lo, hi = 26.0, 28.0      # a band running round the walls, below the roof's values
    Tm = T.copy()
    # an in-range patch on the roof, cut off from the band by hotter texels
    patch = (np.abs(surf.xyz[:, 2] - 6) < 1e-9) & (surf.xyz[:, 0] < -3)
    assert patch.any()
    Tm[patch] = 27.0
    inr = (Tm >= lo) & (Tm <= hi)
    on_south = roi.region_from_faces(surf, south)
    on_east = roi.region_from_faces(surf, east)
    cand = np.nonzero(inr & on_south)[0]
    seed = cand[np.argmin(np.abs(surf.xyz[cand, 0]))]      # near x = 0 on the south wall
    graph = roi.surface_graph(at, surf)
    mask = roi.grow_region(at, surf, Tm, seed, lo, hi, graph=graph)
    assert mask[seed]
    assert np.all((Tm[mask] >= lo) & (Tm[mask] <= hi))     # stops at the range limits
    assert (mask & on_east).sum() == (inr & on_east).sum() > 100   # crossed the seam
    assert not (mask & patch).any()                         # not the disconnected patch
    np.testing.assert_array_equal(mask, inr & ~patch)       # the whole connected band
    # without the seam links the region would stay on the south wall's chart
    cham = at.chart[surf.face]
    a, b = graph
    inside = cham[a] == cham[b]
    local = roi.grow_region(at, surf, Tm, seed, lo, hi, graph=(a[inside], b[inside]))
    assert not (local & on_east).any()
    with pytest.raises(SurveyError, match="outside the range"):
        roi.grow_region(at, surf, Tm, seed, 40.0, 50.0, graph=graph)


# ----------------------------------------------------------------------------- profile

def test_line_profile_over_an_edge(box, tmp_path):
    V, F, at, surf, T = box
    p0 = np.array([3.0, -4.0, 2.0])        # on the south wall (y = -4)
    p1 = np.array([6.0, 0.0, 4.0])         # on the east wall (x = 6)
    lookup = roi.texture_lookup(at, surf, T)
    prof = roi.line_profile(V, F, lookup, p0, p1, n=200)
    assert np.all(np.isfinite(prof["s"])) and np.all(prof["face"] >= 0)
    xyz = prof["xyz"]
    on_s = np.abs(xyz[:, 1] + 4) < 1e-4
    on_e = np.abs(xyz[:, 0] - 6) < 1e-4
    assert np.all(on_s | on_e) and on_s.any() and on_e.any()
    # the projection along (1, -1, 0)/sqrt 2 meets the edge x = 6, y = -4 at t = 3/7
    corner = np.array([6.0, -4.0, 2.0 + 6.0 / 7.0])
    legs = np.linalg.norm(corner - p0) + np.linalg.norm(p1 - corner)
    chord = np.linalg.norm(p1 - p0)
    assert prof["chord_m"] == pytest.approx(chord)
    assert prof["length_m"] > chord + 1.5
    # one sample step cuts the corner: error << 1 %
    assert prof["length_m"] == pytest.approx(legs, rel=2e-3)
    assert prof["s"][0] == 0 and np.all(np.diff(prof["s"]) > 0)
    np.testing.assert_allclose(xyz[0], p0, atol=1e-4)
    np.testing.assert_allclose(xyz[-1], p1, atol=1e-4)
    # nearest-texel temperatures: within a texel diagonal's variation of the field
    assert np.max(np.abs(prof["T"] - field(xyz))) <= GRAD * TS * math.sqrt(2)
    # an exact lookup gives the field exactly
    exact = roi.line_profile(V, F, lambda P, f: field(P), p0, p1, n=50)
    np.testing.assert_allclose(exact["T"], field(exact["xyz"]))

    c = roi.write_profile_csv(tmp_path / "p.csv", prof)
    rows = list(csv.reader(open(c, encoding="utf-8")))
    assert rows[0] == ["s_m", "x", "y", "z", "face", "T_C"] and len(rows) == 201
    assert float(rows[-1][0]) == pytest.approx(prof["length_m"])
    png = roi.profile_png(tmp_path / "p.png", prof, "South-east corner, 2024-03-01")
    img = cv2.imread(png)
    assert img is not None and img.shape == (500, 900, 3)
    assert (img < 128).any() and (img[..., 2] < 100).sum() > 0        # axes and a curve
    for fn, p in ((roi.write_profile_csv, c), (roi.profile_png, png)):
        with pytest.raises(SurveyError, match="p\\.(csv|png)"):
            fn(p, prof)
    roi.write_profile_csv(c, prof, overwrite=True)


def test_line_profile_finds_end_faces_and_gaps():
    """Opposite end faces (a profile across the roof from wall to wall), no face ids given."""
    V, F = box_mesh(BOX)
    p0, p1 = np.array([-6.0, 0.0, 3.0]), np.array([-2.0, 0.0, 6.0])   # west wall -> roof
    prof = roi.line_profile(V, F, lambda P, f: field(P), p0, p1, n=101)
    xyz = prof["xyz"]
    assert np.all((np.abs(xyz[:, 0] + 6) < 1e-4) | (np.abs(xyz[:, 2] - 6) < 1e-4))
    legs = np.linalg.norm([0, 0, 3]) + 4.0     # n = (-1, 0, 1)/sqrt2: edge point (-6, 0, 6)
    assert prof["length_m"] == pytest.approx(legs, rel=5e-3)


# ------------------------------------------------------------------------------ exports

def test_region_exports(box, tmp_path):
    V, F, at, surf, T = box
    a = roi.texel_areas(at, surf)
    s1 = roi.region_stats("south wall", T, a, roi.region_from_faces(surf, side_faces(V, F, 1, -4)),
                          above=(26.0,), below=(22.0,))
    s2 = roi.region_stats("roof", T, a, roi.region_from_faces(surf, side_faces(V, F, 2, 6)),
                          above=(30.0, 26.0))
    p = roi.write_regions_csv(tmp_path / "r.csv", [s1, s2])
    rows = list(csv.DictReader(open(p, encoding="utf-8")))
    assert [r["name"] for r in rows] == ["south wall", "roof"]
    assert float(rows[0]["area_m2"]) == pytest.approx(72.0, rel=1e-9)
    assert float(rows[1]["mean_C"]) == pytest.approx(s2.mean)
    assert rows[0]["share_above_30"] == "" and float(rows[1]["share_above_30"]) > 0
    assert float(rows[0]["share_below_22"]) == pytest.approx(s1.share_below[22.0])
    meta = {"emissivity": 0.95, "T_refl_C": 20.0, "palette": "iron", "span": [18, 35]}
    j = roi.write_regions_json(tmp_path / "r.json", [s1, s2], meta,
                               deltas=[roi.delta_t(s2, s1)])
    doc = json.load(open(j, encoding="utf-8"))
    assert doc["metadata"] == meta
    assert doc["regions"][0]["name"] == "south wall"
    assert doc["regions"][1]["share_above"]["30"] == pytest.approx(s2.share_above[30.0])
    assert doc["delta_t"][0]["mean"] == pytest.approx(s2.mean - s1.mean)
    for fn, path, args in ((roi.write_regions_csv, p, ()), (roi.write_regions_json, j, (meta,))):
        with pytest.raises(SurveyError) as e:
            fn(path, [s1], *args)
        assert str(path) in str(e.value)
        fn(path, [s1], *args, overwrite=True)
    assert len(list(csv.DictReader(open(p, encoding="utf-8")))) == 1


def _quad(x0, x1, y, z0, z1):
    V = np.array([[x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]], float)
    return V, np.array([[0, 1, 2], [0, 2, 3]])


def _meshes(*parts):
    Vs, Fs, off = [], [], 0
    for V, F in parts:
        Vs.append(V)
        Fs.append(F + off)
        off += len(V)
    return np.concatenate(Vs), np.concatenate(Fs)


@pytest.mark.parametrize("back", [False, True])
def test_line_profile_between_two_walls_keeps_the_gap_a_gap(tmp_path, back):
    """Two walls 8 m apart (a gate, a gap between buildings), optionally a third surface 5 m
    behind the opening: the profile counts no length across the gap and draws no line over
    it (the curve is broken at the surface's edges)."""
    parts = [_quad(0, 2, 0, 0, 3), _quad(10, 12, 0, 0, 3)]
    if back:
        parts.append(_quad(0, 12, 5, 0, 3))
    V, F = _meshes(*parts)
    p0, p1 = np.array([1.0, 0.0, 1.5]), np.array([11.0, 0.0, 1.5])
    prof = roi.line_profile(V, F, lambda P, f: P[:, 0] + 20.0, p0, p1, n=201, faces=[0, 2])
    on_walls = np.isfinite(prof["s"]) & (np.abs(prof["xyz"][:, 1]) < 1e-6)
    assert on_walls.sum() == 42                         # x = 1..2 and 10..11, 0.05 m apart
    assert prof["gap"].sum() == (2 if back else 1)
    want = 2.0 + (7.9 if back else 0.0)     # the walls (and the far surface, 2.05 to 9.95)
    assert prof["length_m"] == pytest.approx(want, abs=0.06)
    png = roi.profile_png(tmp_path / "p.png", prof)
    import cv2

    img = cv2.imread(str(png))
    curve = (img[:, :, 2] > 150) & (img[:, :, 0] < 120) & (img[:, :, 1] < 120)
    cols = np.flatnonzero(curve.any(axis=0))
    runs = 1 + int((np.diff(cols) > 3).sum())
    # without a far surface the opening is blank on the distance axis; with one, the curve
    # is broken at both edges (the jumps are in depth, so the runs touch on that axis)
    assert runs == (1 if back else 2)
    if not back:
        s = prof["s"][np.isfinite(prof["s"])]
        assert np.diff(s).max() == pytest.approx(8.0, abs=0.06)     # the gap, to scale
