"""Per-image offset harmonisation (addon.texturing.harmonise): the solver against samples with
known offsets and gains, the synthetic survey with injected camera drift (a ramp plus random
steps of up to ±3 K), and the real DUNR sequence, whose Workswell camera drifts."""

from __future__ import annotations

import glob
import json
import os

import numpy as np
import pytest
import tifffile

from addon.errors import SurveyError
from addon.formats.exr import read_exr
from addon.texturing.harmonise import HarmoniseOptions, disagreement_warning, estimate
from addon.texturing.job import TexturingOptions, run
from addon.texturing.projection import ViewSamples
from helpers.synthetic_thermal import write_survey


def _chain_samples(n_views=30, K=40_000, seed=0, gains=None, outliers=0.02, noise=0.1):
    """Texels seen by up to 7 consecutive views (a drone's strip), view k reading
    T_true - o_k (or through a gain), 2 % gross outliers (reflections)."""
    rng = np.random.default_rng(seed)
    o = np.linspace(0, 4.6, n_views) + rng.uniform(-3, 3, n_views)
    g = np.ones(n_views) if gains is None else gains
    T_true = rng.normal(5, 3, K)
    centre = rng.integers(0, n_views, K)
    t, v, w, T = [], [], [], []
    pivot = 5.0
    for d in range(-3, 4):
        k = centre + d
        ok = (k >= 0) & (k < n_views) & (rng.random(K) < 0.8)
        kk = k[ok]
        t.append(np.flatnonzero(ok))
        v.append(kk)
        w.append(rng.uniform(0.2, 1.5, ok.sum()))
        # T' = pivot + g (T - pivot) + o = T_true  =>  T = pivot + (T_true - o - pivot) / g
        T.append(pivot + (T_true[ok] - o[kk] - pivot) / g[kk] + rng.normal(0, noise, ok.sum()))
    T = np.concatenate(T)
    bad = rng.random(len(T)) < outliers
    T[bad] += rng.normal(0, 10, bad.sum())
    s = ViewSamples(np.concatenate(t), np.concatenate(v).astype(np.int32), np.concatenate(w),
                    T)
    return s, o, g, [f"IMG_{k:03d}" for k in range(n_views)]


@pytest.mark.engine
def test_offsets_recovered_with_the_level_kept():
    s, o, _, names = _chain_samples()
    h = estimate(s, len(names), HarmoniseOptions(), names)
    c = h.weights / h.weights.sum()
    level = float(c @ o)
    assert abs(float(c @ h.offsets)) < 1e-9                # the weighted mean is zero
    np.testing.assert_allclose(h.offsets, o - level, atol=0.01)
    assert np.all(h.offset_std > 0) and np.all(h.offset_std < 0.01)
    assert h.rms_before > 1.0 and h.sigma < 0.15         # the 0.1 K noise, outliers aside
    rep = h.report(names)
    assert rep["images"]["IMG_000"]["offset_K"] == pytest.approx(o[0] - level, abs=0.01)
    assert rep["anchor"] == "weighted mean" and rep["model"] == "T' = T + offset"


@pytest.mark.engine
def test_reference_image_keeps_its_level():
    s, o, _, names = _chain_samples(seed=1)
    h = estimate(s, len(names), HarmoniseOptions(reference="IMG_010"), names)
    assert h.offsets[10] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(h.offsets, o - o[10], atol=0.01)
    assert h.anchor == "reference IMG_010"
    with pytest.raises(SurveyError, match="'NOPE' is not an image"):
        estimate(s, len(names), HarmoniseOptions(reference="NOPE"), names)


@pytest.mark.engine
def test_gains_and_offsets():
    rng = np.random.default_rng(2)
    g = rng.uniform(0.95, 1.05, 30)
    s, o, _, names = _chain_samples(seed=2, gains=g, outliers=0.0, noise=0.05)
    h = estimate(s, len(names), HarmoniseOptions(mode="gains"), names)
    c = h.weights / h.weights.sum()
    # every image maps the same true temperatures to the same harmonised ones (the level
    # and scale being the constraints': mean gain 1, mean offset 0 about the pivot)
    T = np.linspace(-3, 12, 7)
    out = np.array([h.apply(k, 5.0 + (T - o[k] - 5.0) / g[k]) for k in range(30)])
    assert np.abs(out - out.mean(axis=0)).max() < 0.03
    assert abs(float(c @ (h.gains - 1.0))) < 1e-9 and abs(float(c @ h.offsets)) < 1e-9


@pytest.mark.engine
def test_images_that_overlap_nothing():
    s, o, _, names = _chain_samples(n_views=10, K=5000)
    lone = ViewSamples(np.concatenate([s.texel, [10**6]]), np.concatenate([s.view, [10]]),
                       np.concatenate([s.w, [1.0]]), np.concatenate([s.T, [3.0]]))
    h = estimate(lone, 11, HarmoniseOptions(), names + ["LONE"])
    assert h.offsets[10] == 0.0 and h.extra["not_overlapping"] == ["LONE"]
    with pytest.raises(SurveyError, match="no texel is seen by two images"):
        estimate(ViewSamples(np.arange(5), np.arange(5, dtype=np.int32), np.ones(5),
                             np.ones(5)), 5, HarmoniseOptions(), names[:5])


@pytest.mark.engine
def test_disagreement_warning():
    n = np.full(1000, 3.0)
    assert disagreement_warning(np.full(1000, 0.1), n, 0.05) is None
    msg = disagreement_warning(np.full(1000, 2.1), n, 0.08)
    assert msg.startswith("images disagree by 2.1 K where they overlap") and "--harmonise" in msg


# ------------------------------------------------------------------ the synthetic survey

@pytest.fixture(scope="module")
def drifted(tmp_path_factory):
    """The synthetic survey and a copy of its °C images with a drift ramp plus random steps
    of up to ±3 K added (image k reads T + d_k)."""
    out = tmp_path_factory.mktemp("harmonise")
    s = write_survey(str(out), n_views=12, width=192, height=160, supersample=2, seed=5,
                     ground=False)
    files = sorted(glob.glob(os.path.join(s["colmap_celsius"], "*.tif*")))
    rng = np.random.default_rng(11)
    d = np.linspace(0.0, 2.5, len(files)) + rng.uniform(-3, 3, len(files))
    folder = out / "drifted"
    folder.mkdir()
    for f, dk in zip(files, d):
        img = tifffile.imread(f)
        tifffile.imwrite(str(folder / os.path.basename(f)), (img + dk).astype(img.dtype))
    names = [os.path.splitext(os.path.basename(f))[0] for f in files]
    return s, str(folder), dict(zip(names, d))


def _run(s, images, harmonise=None):
    net = s["network"]
    scene = s["scene"]
    return run(net, scene.vertices, scene.faces, images,
               TexturingOptions(texel_size=0.05, harmonise=harmonise))


@pytest.mark.engine
def test_injected_drift_is_recovered(drifted, tmp_path):
    s, folder, d = drifted
    clean = _run(s, s["colmap_celsius"])
    plain = _run(s, folder)
    harm = _run(s, folder, HarmoniseOptions())
    rep = harm.report["harmonisation"]
    keys = list(rep["images"])
    w = np.array([rep["images"][k]["weight"] for k in keys])
    inj = np.array([d[k] for k in keys])              # view keys are the file stems
    level = float(w @ inj / w.sum())
    got = np.array([rep["images"][k]["offset_K"] for k in keys])
    # image k read T + d_k: its offset is -(d_k - level)
    assert np.max(np.abs(got + inj - level)) < 0.05, got + inj - level
    truth = s["scene"].temperature(clean.surface.xyz)
    sel = clean.surface.rows, clean.surface.cols

    def err(res):
        return res.channels["T"][sel] - truth
    e_clean, e_plain, e_harm = err(clean), err(plain), err(harm)
    ok = np.isfinite(e_clean) & np.isfinite(e_harm)
    # back to the undisturbed survey's errors, up to the kept level
    assert abs(np.median(e_harm[ok] - e_clean[ok]) - level) < 0.02
    assert np.percentile(np.abs(e_harm[ok] - level - e_clean[ok]), 95) < 0.05
    assert np.percentile(np.abs(e_plain[ok] - e_clean[ok] - level), 95) > 0.5
    # the views agree again
    n = harm.channels["n"] >= 2
    assert np.nanmedian(harm.channels["std"][n]) < 0.5 * np.nanmedian(plain.channels["std"][n])
    # without harmonisation the report says so; with it, nothing to say
    assert any(w_.startswith("images disagree by") for w_ in plain.report["warnings"])
    assert not any(w_.startswith("images disagree by") for w_ in harm.report["warnings"])
    assert clean.report["harmonisation"] is None
    assert harm.report["images"][keys[0]]["harmonisation"]["offset_K"] == pytest.approx(got[0])
    # the EXR header records that and how
    from addon.texturing.job import write_temperature_exr

    path = write_temperature_exr(str(tmp_path / "t.exr"), harm)
    attrs = read_exr(path)[1]
    rec = json.loads(attrs["thermal3d:harmonisation"])
    assert rec["mode"] == "offsets" and rec["anchor"] == "weighted mean"
    assert rec["offsets_K"][keys[0]] == pytest.approx(got[0])
    path = write_temperature_exr(str(tmp_path / "c.exr"), clean)
    assert read_exr(path)[1]["thermal3d:harmonisation"] == "none"


@pytest.mark.engine
def test_reference_image_on_the_survey(drifted):
    s, folder, d = drifted
    ref = s["network"].views[4].name             # the image name the user gives
    harm = _run(s, folder, HarmoniseOptions(reference=ref))
    rep = harm.report["harmonisation"]
    keys = list(rep["images"])
    got = {k: rep["images"][k]["offset_K"] for k in keys}
    ref_key = s["network"].views[4].key
    assert got[ref_key] == 0.0 or abs(got[ref_key]) < 1e-9
    for k in keys:
        want = -(d[k] - d[ref_key])
        assert abs(got[k] - want) < 0.05, (k, got[k], want)


# ------------------------------------------------------------------ the real DUNR survey

@pytest.mark.engine
def test_dunr_drift(tmp_path):
    """DUNR's WIRIS drifts: harmonised, the views' spread (median std) falls by more than
    30 %, and the offsets follow the capture times: a steady fall within each run of images
    between the camera's recalibrations (jumps of a few kelvin)."""
    from helpers.env import dunr
    from helpers.meshes import dunr_facade

    net, V, F, _, _ = dunr_facade()
    opts = dict(texel_size=0.03, valid_range=(-15.0, None))
    plain = run(net, V, F, dunr("tir"), TexturingOptions(**opts))
    harm = run(net, V, F, dunr("tir"), TexturingOptions(**opts, harmonise=HarmoniseOptions()))
    med = [np.nanmedian(r.channels["std"][r.channels["n"] >= 2]) for r in (plain, harm)]
    assert med[1] < 0.7 * med[0], med
    assert any(w.startswith("images disagree by") for w in plain.report["warnings"])
    rep = harm.report["harmonisation"]
    names = sorted(rep["images"])                # file stems are capture times
    off = np.array([rep["images"][k]["offset_K"] for k in names])
    # the first 12 images (22:18:41 - 22:19:46): one run without a recalibration
    assert np.all(np.diff(off[:12]) < 0), off[:12]
    assert off[0] - off[11] > 3.0
    # the level is the images' own (weighted mean of the offsets zero)
    w = np.array([rep["images"][k]["weight"] for k in names])
    assert abs(w @ off / w.sum()) < 1e-6


@pytest.mark.blender  # the batch script runs with bpy
def test_batch_harmonise_flags(drifted, tmp_path):
    """--harmonise offsets with --harmonise-reference: the reference keeps its level, the
    report and the EXR header say what was done; the reference alone is refused."""
    import subprocess

    from helpers.env import ROOT, python_script_cmd

    s, folder, d = drifted
    ref = s["network"].views[2].key
    base = ["--cameras", s["sparse"], "--mesh", s["mesh"], "--images", folder,
            "--texel-size", "0.05", "--no-points"]

    def batch(*args):
        return subprocess.run(python_script_cmd(os.path.join(ROOT, "scripts",
                                                             "thermal_batch.py"),
                                                *map(str, args)),
                              capture_output=True, text=True, timeout=900)
    r = batch(*base, "--harmonise-reference", ref, "--out", tmp_path / "bad")
    assert r.returncode == 2 and "--harmonise-reference needs --harmonise" in r.stderr
    assert not (tmp_path / "bad").exists()
    r = batch(*base, "--harmonise", "offsets", "--harmonise-reference", ref,
              "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "harmonised 12 images (offsets, reference" in r.stderr
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    h = rep["harmonisation"]
    assert h["anchor"].startswith("reference ") and h["images"][ref]["offset_K"] == 0.0
    for k, e in h["images"].items():
        assert abs(e["offset_K"] + d[k] - d[ref]) < 0.05, (k, e)
    attrs = read_exr(str(tmp_path / "out" / "temperature.exr"))[1]
    assert json.loads(attrs["thermal3d:harmonisation"])["offsets_K"][ref] == 0.0


@pytest.mark.engine
def test_anchored_to_control_points(drifted):
    """With control points carrying T_obs the harmonised level is theirs: T_obs here is the
    analytic field, so the anchored texture is the truth's level (the weighted-mean level of
    the injected drift is not), and the images and offsets moved with it."""
    from addon.background import drain
    from addon.pipeline import JobOptions, job_steps

    s, folder, d = drifted
    scene = s["scene"]
    clean = _run(s, s["colmap_celsius"])
    seen = np.flatnonzero(clean.fusion.n >= 3)
    pick = seen[np.linspace(0, len(seen) - 1, 6).astype(int)]
    xyz = clean.surface.xyz[pick]
    points = {f"P{i + 1}": {"xyz": x, "T_obs": float(scene.temperature(x[None])[0])}
              for i, x in enumerate(xyz)}
    opts = JobOptions(texturing=TexturingOptions(texel_size=0.05, harmonise=HarmoniseOptions()),
                      anchor_points=points)
    job = drain(job_steps(s["network"], scene.vertices, scene.faces, folder, opts))
    res = job.texturing
    rep = res.report["harmonisation"]
    assert rep["anchor"].startswith("control points P1") and rep["anchor_points"]["points"] == 6
    truth = scene.temperature(res.surface.xyz)
    err = res.fusion.T - truth
    ok = np.isfinite(err)
    assert abs(np.median(err[ok])) < 0.03, np.median(err[ok])
    keys = list(rep["images"])
    got = np.array([rep["images"][k]["offset_K"] for k in keys])
    inj = np.array([d[k] for k in keys])
    assert np.max(np.abs(got + inj)) < 0.06            # the absolute drift, level included
    res_k = rep["anchor_points"]["residuals_K"]
    assert all(abs(r) < 0.3 for r in res_k.values()), res_k      # the texture at a point
    h = json.loads(res.attributes["thermal3d:harmonisation"])
    assert h["anchor"] == rep["anchor"] and h["offsets_K"][keys[0]] == pytest.approx(got[0])
