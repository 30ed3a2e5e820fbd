"""Measurements on a thermogram and their link to the model (addon.inspection.measurements),
against known truth: synthetic images of an analytic field (box and ellipse statistics equal
numpy's on masks built here pixel by pixel; profiles equal the field), the rays of pixel
centres for every lens model (the hit projects back onto its pixel), and the synthetic survey
(helpers.synthetic_thermal), whose analytic temperature field T_2D and T_3D must both give."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from addon.cameras import lens
from addon.cameras.network import View
from addon.errors import SurveyError
from addon.inspection import measurements as ms
from addon.inspection.validation import ValidationParams
from addon.raycast import RayCaster
from helpers.lens_cases import MODELS, WIDE, camera
from helpers.synthetic_thermal import (
    make_scene,
    render,
    smooth_points,
    survey_network,
    thermal_camera,
)

W, H = 40, 30


def _field(u, v):
    """A smooth analytic field of pixel position (°C)."""
    return 20.0 + 3.0 * np.sin(u / 7.0) + 2.0 * np.cos(v / 5.0) + 0.01 * u * v


def _image(nan_every=0):
    i, j = np.mgrid[0:H, 0:W]
    T = _field(j + 0.5, i + 0.5)
    if nan_every:
        T.ravel()[::nan_every] = np.nan
    return T


def _mask_by_hand(kind, u0, v0, u1, v1):
    a, b = sorted((u0, u1))
    c, d = sorted((v0, v1))
    m = np.zeros((H, W), bool)
    for i in range(H):
        for j in range(W):
            x, y = j + 0.5, i + 0.5
            if kind == "box":
                m[i, j] = a <= x <= b and c <= y <= d
            else:
                m[i, j] = ((x - (a + b) / 2) / ((b - a) / 2)) ** 2 + \
                    ((y - (c + d) / 2) / ((d - c) / 2)) ** 2 <= 1
    return m


@pytest.mark.parametrize("kind", ["box", "ellipse"])
@pytest.mark.parametrize("corners", [(3.2, 4.9, 17.7, 21.3), (30.0, 2.0, 8.5, 12.5),
                                     (0.0, 0.0, 40.0, 30.0), (10.1, 10.1, 36.9, 11.9)])
def test_area_statistics_equal_numpy_on_the_mask(kind, corners):
    T = _image(nan_every=7)
    m = ms.Measurement(kind, *corners)
    got = ms.measure(T, m)
    mask = _mask_by_hand(kind, *corners)
    assert np.array_equal(ms.area_mask(kind, W, H, *corners), mask)
    vals = T[mask]
    fin = vals[np.isfinite(vals)]
    assert got["n"] == fin.size and got["n_nan"] == vals.size - fin.size > 0
    assert got["min"] == fin.min() and got["max"] == fin.max()
    assert got["mean"] == pytest.approx(fin.mean(), abs=1e-12)
    assert got["std"] == pytest.approx(fin.std(), abs=1e-12)
    assert got["median"] == np.median(fin)
    hot, cold = got["hot"], got["cold"]
    i, j = hot["pixel"][1], hot["pixel"][0]
    assert mask[i, j] and T[i, j] == fin.max() and (hot["u"], hot["v"]) == (j + 0.5, i + 0.5)
    i, j = cold["pixel"][1], cold["pixel"][0]
    assert mask[i, j] and T[i, j] == fin.min() and cold["T"] == fin.min()


def test_small_areas_spots_and_hot_cold_of_the_image():
    T = _image()
    # a box smaller than a pixel between centres: the pixel under its centre
    got = ms.measure(T, ms.Measurement("box", 5.6, 7.6, 5.9, 7.9))
    assert got["n"] == 1 and got["mean"] == T[7, 5]
    got = ms.measure(T, ms.Measurement("ellipse", 5.1, 7.1, 5.2, 7.2))
    assert got["n"] == 1 and got["mean"] == T[7, 5]
    # a spot at a pixel centre reads the pixel; elsewhere the bilinear sample; at the
    # border (no bilinear neighbour) the pixel under it
    assert ms.measure(T, ms.Measurement("spot", 12.5, 3.5))["T"] == T[3, 12]
    u, v = 12.8, 3.25
    f = (u - 12.5, v - 2.5)
    bil = (T[2, 12] * (1 - f[0]) * (1 - f[1]) + T[2, 13] * f[0] * (1 - f[1])
           + T[3, 12] * (1 - f[0]) * f[1] + T[3, 13] * f[0] * f[1])
    assert ms.measure(T, ms.Measurement("spot", u, v))["T"] == pytest.approx(bil, abs=1e-12)
    assert ms.measure(T, ms.Measurement("spot", 0.2, 0.1))["T"] == T[0, 0]
    assert math.isnan(ms.measure(T, ms.Measurement("spot", -1.0, 3.0))["T"])
    assert ms.snap_to_centre(12.93, 3.01) == (12.5, 3.5)
    # the whole image's extremes, first in row-major order on ties
    T2 = T.copy()
    T2[4, 9] = T2[20, 3] = 99.0
    T2[11, 30] = -5.0
    T2[0, 0] = np.nan
    hc = ms.hot_cold(T2)
    assert hc["hot"]["pixel"] == (9, 4) and hc["hot"]["T"] == 99.0
    assert (hc["cold"]["u"], hc["cold"]["v"]) == (30.5, 11.5) and hc["cold"]["T"] == -5.0
    assert ms.hot_cold(np.full((3, 3), np.nan))["hot"]["pixel"] is None
    with pytest.raises(ValueError):
        ms.Measurement("polygon", 1, 2, 3, 4)
    with pytest.raises(ValueError):
        ms.Measurement("box", 1, 2, np.nan, 4)


def test_line_profile_samples_and_values():
    """One sample per pixel of length (n = ceil(L) + 1, evenly spaced, end points included),
    each the bilinear sample: exact on a field linear in u and v, within bilinear
    interpolation's bound (h²/8 max|f''| per axis) on the smooth field."""
    i, j = np.mgrid[0:H, 0:W]
    lin = 5.0 + 0.3 * (j + 0.5) - 0.2 * (i + 0.5)
    m = ms.Measurement("line", 2.5, 3.5, 33.1, 25.9)
    got = ms.measure(lin, m)
    prof = got["profile"]
    L = math.hypot(33.1 - 2.5, 25.9 - 3.5)
    assert got["length_px"] == pytest.approx(L) and len(prof["T"]) == math.ceil(L) + 1
    step = np.diff(prof["distance_px"])
    assert np.all(step <= 1.0) and np.allclose(step, step[0])
    assert (prof["u"][0], prof["v"][0], prof["u"][-1], prof["v"][-1]) == \
        pytest.approx((2.5, 3.5, 33.1, 25.9))
    np.testing.assert_allclose(prof["T"], 5.0 + 0.3 * prof["u"] - 0.2 * prof["v"], atol=1e-12)
    assert got["max"] == pytest.approx(prof["T"].max())
    assert got["hot"]["distance_px"] == pytest.approx(L) and got["cold"]["u"] == 2.5
    # the smooth field: |f_uu| <= 3/49, |f_vv| <= 2/25 -> error <= (3/49 + 2/25) / 8
    got = ms.measure(_image(), m)["profile"]
    err = np.abs(got["T"] - _field(got["u"], got["v"]))
    assert err.max() < (3 / 49 + 2 / 25) / 8 + 1e-12
    # a line of integer length 4: 5 samples one pixel apart; a zero-length line: 2 samples
    assert len(ms.line_profile(lin, 5.5, 5.5, 9.5, 5.5)["T"]) == 5
    assert len(ms.line_profile(lin, 5.5, 5.5, 5.5, 5.5)["T"]) == 2
    # NaN samples are counted, not averaged
    nan_img = lin.copy()
    nan_img[:, 10:14] = np.nan
    got = ms.measure(nan_img, ms.Measurement("line", 2.5, 5.5, 30.5, 5.5))
    assert got["n_nan"] > 0 and got["n"] + got["n_nan"] == len(got["profile"]["T"])
    assert np.isfinite(got["mean"])


def _box_around(c, half=10.0):
    """A closed cube (12 triangles) of half side ``half`` around c: every ray from c hits."""
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    V = c + half * s
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return V, F


def _rotation(seed):
    q = np.random.default_rng(seed).normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize("model", MODELS + ["METASHAPE"])
def test_the_ray_of_a_pixel_centre_lands_on_the_point_that_projects_back(model):
    """For every lens model: pixel_ray at a pixel centre is addon.cameras.lens.pixel_rays'
    ray of that pixel (turned into the world), and the surface point link_pixel finds on it
    projects back through the full model onto the pixel centre within 1e-6 px."""
    cam = camera(model)
    R = _rotation(sum(map(ord, model)))
    C = np.array([1000.5, -2000.25, 40.0])        # survey-like coordinates, off the origin
    view = View("img.tif", cam, R, -R @ C)
    V, F = _box_around(C + np.array([0.3, -0.7, 0.2]), 6.0)
    caster = RayCaster(V, F)
    rays = lens.pixel_rays(cam)
    rng = np.random.default_rng(1)
    js = rng.integers(0, cam.width, 60)
    iss = rng.integers(0, cam.height, 60)
    n_ok = 0
    for j, i in zip(js, iss):
        u, v = j + 0.5, i + 0.5
        o, d = ms.pixel_ray(view, u, v)
        ref = rays[i * cam.width + j]
        if not np.all(np.isfinite(ref)):
            assert not np.all(np.isfinite(d))
            continue
        np.testing.assert_allclose(d, ref @ R, atol=1e-12)
        np.testing.assert_allclose(o, C, atol=1e-9)
        link = ms.link_pixel(view, u, v, None, V, F, caster)
        assert link["status"] == "ok" and link["first_surface"]
        X = np.array(link["xyz"])
        pc = view.to_camera(X[None])
        back = cam.img_from_cam(pc, allow_behind=model in WIDE)[0]
        assert np.abs(back - (u, v)).max() < 1e-6, (model, u, v, back)
        assert link["distance_m"] == pytest.approx(np.linalg.norm(X - C), rel=1e-12)
        n_ok += 1
    assert n_ok >= 40


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    """The synthetic survey (no ground) textured by the texturing pipeline from its rendered
    images: the fusion's texture, its n channel, the images, the analytic field."""
    import tifffile

    from addon.texturing.job import TexturingOptions, run

    out = tmp_path_factory.mktemp("meas")
    scene = make_scene(0, ground=False)
    net = survey_network(thermal_camera("opencv", 256, 208), scene, 12, 0)
    images = render(scene, net, supersample=3)
    for view, img in zip(net.views, images):
        tifffile.imwrite(str(out / f"{view.stem}.tiff"), img)
    result = run(net, scene.vertices, scene.faces, str(out), TexturingOptions(texel_size=0.04))
    return {"scene": scene, "net": net, "images": images, "atlas": result.atlas,
            "T": result.channels["T"], "n": result.channels["n"],
            "caster": RayCaster(result.atlas.vertices, result.atlas.faces)}


def _sighting(s, p):
    """(view index, u, v) of the most perpendicular view that sees point p (validation)."""
    res = ms.link_point(p, s["net"], s["images"], s["atlas"].vertices, s["atlas"].faces,
                        s["caster"])
    best = min(res["views"], key=lambda e: e["angle_deg"])
    k = [v.key for v in s["net"].views].index(best["view"])
    return k, best["u"], best["v"], res


def test_a_spot_links_to_the_surface_and_the_model_agrees(survey):
    """On the synthetic survey: at the pixel where a smooth surface point appears, the spot's
    ray finds that point again (mm), T_2D (the image) and T_3D (the fused texture) both equal
    the analytic field within the fusion's error, the fusion used views there; the reverse
    link of the point found puts it on the same pixel within 0.01 px."""
    s = survey
    scene, atlas = s["scene"], s["atlas"]
    pts = smooth_points(n_per_side=3, seed=5)
    d2, d3, px_err = [], [], []
    for pid, (p, _side) in pts.items():
        k, u, v, _ = _sighting(s, p)
        view, img = s["net"].views[k], s["images"][k]
        link = ms.link_pixel(view, u, v, img, atlas.vertices, atlas.faces, s["caster"],
                             atlas, s["T"], s["n"])
        assert link["status"] == "ok" and link["seen"] and link["reason"] == ""
        X = np.array(link["xyz"])
        assert np.linalg.norm(X - p) < 1e-6, pid
        truth = float(scene.temperature(X[None])[0])
        d2.append(link["T_2D"] - truth)
        d3.append(link["T_3D"] - truth)
        assert link["n_views"] >= 1
        assert link["dT_3D_2D"] == pytest.approx(link["T_3D"] - link["T_2D"])
        assert link["distance_m"] == pytest.approx(np.linalg.norm(X - view.center), rel=1e-9)
        n = np.array(link["normal"])
        cos = (view.center - X) @ n / np.linalg.norm(view.center - X)
        assert link["angle_deg"] == pytest.approx(math.degrees(math.acos(cos)), abs=1e-9)
        back = ms.link_point(X, s["net"], s["images"], atlas.vertices, atlas.faces,
                             s["caster"])
        mine = next(e for e in back["views"] if e["view"] == view.key)
        px_err.append(math.hypot(mine["u"] - u, mine["v"] - v))
        assert mine["T"] == pytest.approx(link["T_2D"], abs=1e-9)
        for e in back["views"]:        # each camera's pixel is the point's projection
            w = s["net"].view(e["view"])
            assert np.abs(w.project(X[None])[0][0] - (e["u"], e["v"])).max() < 0.01
    d2, d3 = np.abs(d2), np.abs(d3)
    print(f"\n|T_2D - field| max {d2.max():.4f} K, |T_3D - field| max {d3.max():.4f} K, "
          f"reverse pixel max {max(px_err):.2e} px over {len(d2)} spots")
    assert d2.max() < 0.02 and d3.max() < 0.05
    assert max(px_err) < 0.01


def test_links_that_find_nothing_and_occluded_views(survey):
    s = survey
    atlas = s["atlas"]
    view = s["net"].views[0]
    sky = ms.link_pixel(view, 0.5, 0.5, s["images"][0], atlas.vertices, atlas.faces,
                        s["caster"], atlas, s["T"], s["n"])
    if sky["status"] != "ok":              # the top-left corner looks into the sky
        assert sky["status"] == "no surface" and sky["xyz"] is None
        assert math.isnan(sky["T_3D"]) and np.isfinite(sky["T_2D"])
    # a point behind the free-standing wall: the view facing it square on lists it as
    # occluded; a view that sees it gives its pixel
    p = np.array([0.2, -4.0, 2.0])
    res = ms.link_point(p, s["net"], s["images"], atlas.vertices, atlas.faces, s["caster"])
    assert res["rejected"].get("occluded")
    assert all(e["view"] not in res["rejected"]["occluded"] for e in res["views"])
    assert res["mesh_distance_m"] < 1e-9


def test_overlay_geometry_and_pixel_mapping():
    assert ms.image_uv(0.0, 0.0, 40, 30) == (0.0, 1.0)
    assert ms.image_uv(40.0, 30.0, 40, 30) == (1.0, 0.0)
    assert ms.pixel_of_image_uv(*ms.image_uv(12.25, 7.5, 40, 30), 40, 30) == \
        pytest.approx((12.25, 7.5))
    items = [{"kind": "spot", "u0": 10.5, "v0": 5.5, "T": 21.234, "name": "Sp1",
              "active": True},
             {"kind": "box", "u0": 2, "v0": 3, "u1": 12, "v1": 23, "mean": 20.0, "max": 25.0,
              "name": "Bx1"},
             {"kind": "ellipse", "u0": 2, "v0": 3, "u1": 12, "v1": 23, "mean": 20.0,
              "max": 25.0},
             {"kind": "line", "u0": 1, "v0": 1, "u1": 30, "v1": 20, "mean": 1.0,
              "max": 2.0},
             {"kind": "hot", "u0": np.nan, "v0": 1.0, "T": 3.0}]
    sh = ms.overlay_shapes(items, 40, 30, segments=16, to_unit=lambda t: t + 273.15,
                           unit="K")
    assert [s["kind"] for s in sh] == ["spot", "box", "ellipse", "line"]
    assert sh[0]["label"] == "Sp1: 294.38 K" and sh[0]["active"]
    assert sh[0]["points"] == [(10.5 / 40, 1 - 5.5 / 30)]
    assert sh[1]["closed"] and len(sh[1]["points"]) == 4 and sh[1]["label_at"] == (0.05, 0.9)
    pts = np.array(sh[2]["points"])
    x, y = pts[:, 0] * 40, (1 - pts[:, 1]) * 30       # back in pixels: on the ellipse
    np.testing.assert_allclose(((x - 7) / 5) ** 2 + ((y - 13) / 10) ** 2, 1.0)
    assert not sh[3]["closed"] and len(sh[3]["points"]) == 2
    prof = ms.line_profile(_image(), 1.5, 1.5, 30.5, 20.5)
    prof["T"][5:8] = np.nan
    plot = ms.profile_plot(prof, (10, 10, 210, 90))
    assert len(plot["curves"]) == 2
    allp = np.array([p for c in plot["curves"] for p in c])
    assert allp[:, 0].min() == pytest.approx(10) and allp[:, 0].max() == pytest.approx(210)
    assert allp[:, 1].min() == pytest.approx(10) and allp[:, 1].max() == pytest.approx(90)


def test_csv_rows_and_overwrite_refusal(tmp_path):
    T = _image()
    m = ms.Measurement("box", 3, 3, 20, 20, name="Bx1")
    link = {"status": "ok", "u": 11.5, "v": 11.5, "xyz": [1.0, 2.0, 3.0], "face": 7,
            "distance_m": 12.0, "angle_deg": 20.0, "first_surface": True, "seen": True,
            "n_views": 3.0, "T_2D": 20.5, "T_3D": 20.6, "dT_3D_2D": 0.1}
    rows = [ms.csv_row("TIR_0001", "TIR_0001.tiff", m, ms.measure(T, m), link),
            ms.csv_row("TIR_0001", "TIR_0001.tiff", ms.Measurement("spot", 4.5, 4.5),
                       ms.measure(T, ms.Measurement("spot", 4.5, 4.5)))]
    path = ms.write_csv(str(tmp_path / "m.csv"), rows)
    with open(path, newline="") as f:
        got = list(csv.DictReader(f))
    assert list(got[0]) == list(ms.CSV_COLUMNS)
    assert got[0]["kind"] == "box" and float(got[0]["mean_C"]) == pytest.approx(
        ms.measure(T, m)["mean"], abs=1e-6)
    assert got[0]["first_surface"] == "1" and got[0]["z"] == "3.0"
    assert float(got[1]["T_C"]) == pytest.approx(T[4, 4], abs=1e-6) and got[1]["x"] == ""
    with pytest.raises(SurveyError, match="already exists"):
        ms.write_csv(path, rows)
    prof = ms.line_profile(T, 1.5, 1.5, 9.5, 1.5)
    p2 = ms.write_profiles_csv(str(tmp_path / "p.csv"), [("TIR_0001", "Li1", prof)])
    with open(p2, newline="") as f:
        got = list(csv.DictReader(f))
    assert len(got) == 9 and float(got[-1]["u"]) == 9.5
    with pytest.raises(SurveyError):
        ms.check_image(T, 30, 40)
    assert ms.check_image(T, W, H) is not None


def test_validation_params_pass_through(survey):
    """A view whose angle to the surface is above max_angle is not 'seen' for the link,
    with the reason, but the hit and T_3D are still given."""
    s = survey
    atlas = s["atlas"]
    p = smooth_points(n_per_side=1, seed=9)
    pt = next(iter(p.values()))[0]
    k, u, v, res = _sighting(s, pt)
    ang = min(e["angle_deg"] for e in res["views"])
    link = ms.link_pixel(s["net"].views[k], u, v, s["images"][k], atlas.vertices, atlas.faces,
                         s["caster"], atlas, s["T"], s["n"],
                         ValidationParams(max_angle=max(ang - 1.0, 0.5)))
    assert link["status"] == "ok" and not link["seen"] and link["reason"] == "angle"
    assert np.isfinite(link["T_3D"])
