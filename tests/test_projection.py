"""Projection and fusion against the analytic truth of the synthetic thermal survey.

The survey (helpers.synthetic_thermal) has an irregular building mesh with an occluder in
front of one facade, an analytic field with smooth parts and sharp edges, OPENCV cameras with
distortion, fx != fy and an off-centre principal point, images integrated over each pixel's
footprint. The reference set of texels ("seen at < 75°") is computed here independently of
the projection code: a view sees a texel when the texel projects inside the image, faces the
camera at < 75° and an Embree occlusion ray from the texel to the camera is free.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from addon.cameras.bundler import read_bundler
from addon.cameras.colmap import read_colmap
from addon.errors import SurveyError
from addon.texturing.job import TexturingOptions, run
from addon.texturing.projection import ProjectionParams
from helpers.projection_reference import reference_seen
from helpers.synthetic_thermal import write_survey


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("synthetic")
    paths = write_survey(str(out), n_views=16, width=320, height=256, supersample=3, seed=0,
                         ground=False)
    return paths


def _mesh(paths):
    s = paths["scene"]
    return s.vertices, s.faces


def _metrics(result, paths, V, F, views):
    surf = result.surface
    truth = paths["scene"].temperature(surf.xyz, surf.face)
    ref = reference_seen(surf, views, V, F)
    T = result.fusion.T.astype(np.float64)
    got = np.isfinite(T)
    both = ref & got
    err = T[both] - truth[both]
    return {
        "coverage": both.sum() / ref.sum(),
        "median": float(np.median(np.abs(err))),
        "p90": float(np.percentile(np.abs(err), 90)),
        "bias": float(np.mean(err)),
        "err": err, "both": both, "truth": truth,
    }


def _run(paths, images, cameras, **kw):
    V, F = _mesh(paths)
    net = read_colmap(cameras) if os.path.isdir(cameras) else \
        read_bundler(cameras, image_dir=images)
    opts = TexturingOptions(**kw)
    return run(net, V, F, images, opts), net


@pytest.fixture(scope="module")
def celsius(survey):
    return _run(survey, survey["colmap_celsius"], survey["sparse"])


def test_accuracy_and_coverage_float_celsius(survey, celsius):
    result, net = celsius
    V, F = _mesh(survey)
    m = _metrics(result, survey, V, F, net.views)
    assert m["coverage"] >= 0.97, m["coverage"]
    assert m["median"] <= 0.03, m["median"]
    assert m["p90"] <= 0.15, m["p90"]
    assert abs(m["bias"]) <= 0.03, m["bias"]
    rep = result.report
    assert rep["units"] == "degC" and rep["fusion"]["mode"] == "weighted"
    assert set(rep["images"]) == {v.key for v in net.views}
    assert all(e["units"] == "celsius" for e in rep["images"].values())


@pytest.mark.parametrize("max_views", [0, 4])
def test_accuracy_with_every_view_and_with_few(survey, celsius, max_views):
    """The accuracy and coverage goals hold when every usable view is fused (0) and when
    each texel takes only the 4 best-ranked of its face (most texels here have more)."""
    result, net = _run(survey, survey["colmap_celsius"], survey["sparse"],
                       params=ProjectionParams(max_views=max_views))
    V, F = _mesh(survey)
    m = _metrics(result, survey, V, F, net.views)
    assert m["coverage"] >= 0.97, m["coverage"]
    assert m["median"] <= 0.03 and m["p90"] <= 0.15 and abs(m["bias"]) <= 0.03, m
    n, n16 = result.fusion.n, celsius[0].fusion.n
    if max_views:
        assert n.max() == 4 and (n16 > 4).mean() > 0.5
        np.testing.assert_array_equal(n, np.minimum(n16, 4))
        beyond = sum(e["rejected"]["beyond max views"]
                     for e in result.report["images"].values())
        assert beyond > 0
    else:
        np.testing.assert_array_equal(n, n16)     # 16 views: the default takes them all
    assert result.report["fusion"]["parameters"]["max_views"] == max_views


def test_no_leakage_from_the_occluder(survey, celsius):
    """Texels of the facade behind the occluder, in a band around its outline, keep the
    facade's temperature (the occluder is > 5 °C colder)."""
    result, net = celsius
    V, F = _mesh(survey)
    surf = result.surface
    scene = survey["scene"]
    facade = (scene.part[surf.face] == 0) & (np.abs(surf.xyz[:, 1] + 4.0) < 1e-6)
    x, z = surf.xyz[:, 0], surf.xyz[:, 2]
    near = (np.abs(x) < 2.5) & (z < 5.0) & ~((np.abs(x) < 1.2) & (z < 3.6))
    band = facade & near & np.isfinite(result.fusion.T)
    assert band.sum() > 100
    truth = scene.temperature(surf.xyz[band], surf.face[band])
    err = result.fusion.T[band] - truth
    assert abs(float(np.mean(err))) <= 0.25 and float(np.mean(np.abs(err))) <= 0.25


def test_centikelvin_images_give_the_same_texture(survey, celsius):
    result_c, net = celsius
    result_k, _ = _run(survey, survey["colmap_ck"], survey["sparse"])
    assert all(e["units"] == "centikelvin" for e in result_k.report["images"].values())
    a, b = result_c.fusion.T, result_k.fusion.T
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    f = np.isfinite(a)
    assert np.abs(a[f] - b[f]).max() <= 0.006  # the 0.01 K quantisation, halved, plus rounding


def test_bundler_export_gives_the_same_accuracy(survey):
    result, net = _run(survey, survey["bundler_celsius"], survey["bundle"])
    V, F = _mesh(survey)
    m = _metrics(result, survey, V, F, net.views)
    assert m["coverage"] >= 0.97 and m["median"] <= 0.03 and m["p90"] <= 0.15
    assert abs(m["bias"]) <= 0.03


@pytest.mark.parametrize("blend", ["best", "median"])
def test_other_fusion_modes_hold_the_values(survey, blend):
    result, net = _run(survey, survey["colmap_celsius"], survey["sparse"],
                       params=ProjectionParams(blend=blend))
    V, F = _mesh(survey)
    m = _metrics(result, survey, V, F, net.views)
    assert m["coverage"] >= 0.97 and m["median"] <= 0.03 and abs(m["bias"]) <= 0.03


def test_provenance_channels(survey, celsius):
    result, net = celsius
    ch = result.channels
    f = result.fusion
    seen = f.n > 0
    assert np.all(f.best[seen] >= 0) and np.all(f.best[~seen] == -1)
    assert np.all((f.angle[seen] >= 0) & (f.angle[seen] < 75))
    assert np.all(f.std[seen] >= 0) and np.all(f.std[seen & (f.n == 1)] == 0)
    g = f.gsd[seen]
    assert np.all((g > 0.01) & (g < 0.5))  # metres per pixel at ~18 m with f ~ 330 px
    s = result.surface
    assert np.array_equal(ch["T"][s.rows, s.cols][seen], f.T[seen])


def test_no_overlap_is_an_error(survey):
    V, F = _mesh(survey)
    net = read_colmap(survey["sparse"])
    with pytest.raises(SurveyError, match="overlap|do not see|no view"):
        run(net, V + np.array([500.0, 0, 0]), F, survey["colmap_celsius"])


def test_image_folder_without_matches_is_an_error(survey, tmp_path):
    V, F = _mesh(survey)
    net = read_colmap(survey["sparse"])
    (tmp_path / "other.tiff").write_bytes(b"")
    with pytest.raises(SurveyError, match="no radiometric TIFF"):
        run(net, V, F, str(tmp_path))


def test_existing_uvs_are_kept(survey, celsius):
    """--keep-uvs: the mesh's own per-corner UVs define the texture layout unchanged."""
    first, net = celsius
    a = first.atlas
    corner_uv = a.uv[a.faces]  # (F, 3, 2), glTF convention
    result, _ = _run(survey, survey["colmap_celsius"], survey["sparse"],
                     existing_uv=corner_uv, texture_size=512)
    b = result.atlas
    assert (b.width, b.height) == (512, 512)
    np.testing.assert_allclose(b.uv[b.faces], corner_uv, atol=1e-12)
    V, F = _mesh(survey)
    m = _metrics(result, survey, V, F, net.views)
    assert m["coverage"] >= 0.97 and m["median"] <= 0.03 and abs(m["bias"]) <= 0.03


def test_exr_holds_the_computed_floats(survey, tmp_path):
    from addon.formats.exr import read_exr

    V, F = _mesh(survey)
    net = read_colmap(survey["sparse"])
    exr = str(tmp_path / "temperature.exr")
    result = run(net, V, F, survey["colmap_celsius"], exr_path=exr)
    channels, attrs = read_exr(exr)
    assert set(channels) == {"T", "n", "std", "best", "angle", "gsd", "distance", "Y", "A"}
    known = np.isfinite(channels["T"])
    assert np.array_equal(channels["Y"][known], channels["T"][known])
    assert np.all(channels["Y"][~known] == -273.15) and np.all(channels["A"] == known)
    d = channels["distance"][np.isfinite(channels["distance"])]
    assert d.min() > 5 and d.max() < 40  # cameras 14-25 m from the building
    for name, arr in result.channels.items():
        assert np.array_equal(channels[name].view(np.uint32), arr.view(np.uint32)), name
    assert attrs["thermal3d:fusion"] == "weighted"
    with pytest.raises(SurveyError, match="already exists"):
        run(net, V, F, survey["colmap_celsius"], exr_path=exr)


def test_texture_too_large_for_memory_is_refused_before_work(survey):
    V, F = _mesh(survey)
    net = read_colmap(survey["sparse"])
    with pytest.raises(SurveyError, match="GB"):
        run(net, V, F, survey["colmap_celsius"], TexturingOptions(texture_size=65536))


def test_threshold_image_masks_are_applied_and_reported(survey):
    from addon.images.masks import MaskSpec

    spec = MaskSpec(mode="threshold", threshold=0.8)
    result, net = _run(survey, survey["colmap_celsius"], survey["sparse"], image_mask=spec)
    entries = result.report["images"].values()
    assert all(e["image_mask"]["mode"] == "threshold" and e["image_mask"]["removed_pixels"] > 0
               for e in entries)
    # against the -40 degC sky the building is the warm subject: the sky and the coldest
    # surfaces (the occluder) go, so fewer texels are seen and those seen are warmer
    full, _ = _run(survey, survey["colmap_celsius"], survey["sparse"])
    seen = np.isfinite(result.fusion.T)
    assert seen.sum() < np.isfinite(full.fusion.T).sum()
    occ = survey["scene"].part[result.surface.face] == 1
    assert np.isfinite(result.fusion.T[occ]).mean() < np.isfinite(full.fusion.T[occ]).mean()
    assert np.nanmedian(result.fusion.T) > np.nanmedian(full.fusion.T)


def test_survey_date_is_the_earliest_capture_time_in_report_and_exr(survey, tmp_path):
    """The survey date (report.json "survey_date", EXR header thermal3d:survey_date, which
    the glTF export reads) is the earliest EXIF time of the images used; files without a
    time are skipped; the values are unchanged by rewriting the TIFFs with a time."""
    import datetime as dt
    import shutil

    import tifffile

    from addon.formats.exr import read_exr

    src = survey["colmap_celsius"]
    images = tmp_path / "tir"
    shutil.copytree(src, images)
    names = sorted(n for n in os.listdir(images) if n.lower().endswith((".tif", ".tiff")))
    start = dt.datetime(2024, 3, 1, 21, 40, 5)
    for k, name in enumerate(names[1:]):     # the first image keeps no time
        data = tifffile.imread(images / name)
        tifffile.imwrite(images / name, data,
                         datetime=start + dt.timedelta(seconds=7 * (len(names) - k)))
    earliest = start + dt.timedelta(seconds=7 * (len(names) - (len(names) - 2)))
    V, F = _mesh(survey)
    net = read_colmap(survey["sparse"])
    exr = str(tmp_path / "t.exr")
    res = run(net, V, F, str(images), TexturingOptions(texture_size=128), exr_path=exr)
    assert res.report["survey_date"] == earliest.isoformat() == "2024-03-01T21:40:19"
    _, header = read_exr(exr)
    assert header["thermal3d:survey_date"] == earliest.isoformat()
    plain = run(net, V, F, src, TexturingOptions(texture_size=128))
    assert plain.report["survey_date"] is None
    assert np.array_equal(res.fusion.T, plain.fusion.T, equal_nan=True)


def test_per_image_ranges_honour_the_valid_range_and_the_image_mask(survey):
    """report.json's per-image valid_range_C (what the "images" display range averages) is
    taken over the pixels the projection used: valid range and image mask applied."""
    import tifffile

    from addon.images.masks import MaskSpec, apply_mask
    from addon.pipeline import images_range
    from addon.radiometry.rasters import read_radiometric

    V, F = _mesh(survey)
    net = read_colmap(survey["sparse"])
    spec = MaskSpec(mode="threshold", threshold=0.6)
    res = run(net, V, F, survey["colmap_celsius"],
              TexturingOptions(texture_size=128, valid_range=(12.0, 40.0), image_mask=spec))
    lows = []
    for entry in res.report["images"].values():
        img = read_radiometric(entry["file"], valid_range=(12.0, 40.0)).celsius
        masked, _ = apply_mask(img, spec)
        want = [float(np.nanmin(masked)), float(np.nanmax(masked))]
        assert entry["valid_range_C"] == want
        raw = tifffile.imread(entry["file"])
        assert want[0] >= 12.0 and want[0] > float(np.nanmin(raw))   # the mask cut some
        lows.append(want[0])
    assert images_range(res.report["images"])[0] == pytest.approx(np.mean(lows))
