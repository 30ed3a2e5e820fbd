"""addon.view_maps: the depth maps computed ahead on a background thread (MapPrefetch) give
fusion exactly what it computes itself, whatever share of the views the thread finished;
the thread's errors reach the caller, and a job that fails leaves no thread running."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest
import tifffile

from addon import projection, texturing, view_maps, zbuffer
from addon.atlas import rasterize, unwrap
from addon.colmap import read_colmap
from addon.errors import SurveyError
from addon.projection import ProjectionParams
from addon.radiometry import read_radiometric
from addon.raycast import RayCaster
from addon.synthetic_thermal import write_survey

NAMES = ("T", "n", "std", "best", "angle", "gsd", "distance")


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("prefetch")
    paths = write_survey(str(out), n_views=9, width=160, height=128, supersample=1, seed=5,
                         ground=True)
    s = paths["scene"]
    net = read_colmap(paths["sparse"])
    images = [read_radiometric(os.path.join(paths["colmap_celsius"], v.stem + ".tiff")).celsius
              for v in net.views]
    V = np.ascontiguousarray(s.vertices, dtype=np.float64)
    F = np.ascontiguousarray(s.faces, dtype=np.int64)
    surface = projection.in_visit_order(rasterize(unwrap(V, F, texture_size=256)))
    return paths, net.views, images, V, F, surface


def _fuse(surface, views, images, caster, params, prefetch=None):
    steps = projection.fuse_steps(surface, views, images, caster, params, prefetch=prefetch)
    last = None
    while True:
        try:
            last = next(steps)
        except StopIteration as done:
            assert last[0] == last[1]          # progress still reaches its total
            return done.value


def _same(a, b):
    for name in NAMES:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert [s.rejected for s in a.stats] == [s.rejected for s in b.stats]
    assert [s.used for s in a.stats] == [s.used for s in b.stats]


def _wait(pf, n, timeout=60.0):
    t = time.monotonic()
    while pf.finished < n:
        assert time.monotonic() - t < timeout, "the background thread made no progress"
        time.sleep(0.01)


def test_serial_depth_maps_are_the_parallel_ones(survey):
    _, views, _, V, F, _ = survey
    a, b = {}, {}
    par = zbuffer.rasterised_depth_maps(views, V, F, a)
    ser = zbuffer.rasterised_depth_maps(views, V, F, b, serial=True)
    for x, y in zip(par, ser):
        assert np.isfinite(x).mean() > 0.2
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a["hidden"], b["hidden"])


@pytest.mark.parametrize("blend", ["weighted", "median"])
@pytest.mark.parametrize("share", ["all", "some", "none", "fusion's thread"])
def test_prefetched_maps_give_the_same_fusion(survey, monkeypatch, blend, share):
    _, views, images, V, F, surface = survey
    params = ProjectionParams(blend=blend)
    caster = RayCaster(V, F)
    assert caster.vertices is V and caster.faces is F     # what the prefetch is keyed on
    plain = _fuse(surface, views, images, caster, params)
    if share == "fusion's thread":     # the threads do nothing: fusion claims every view
        monkeypatch.setattr(view_maps.MapPrefetch, "_work",
                            lambda self, first: self._ready.set())
    elif share == "none":    # stopped before its first batch
        monkeypatch.setattr(view_maps.MapPrefetch, "_claim", lambda self: None)
    elif share == "some":    # two batches, then it stops
        real = view_maps.MapPrefetch._claim
        calls = []

        def two(self):
            calls.append(1)
            return real(self) if len(calls) <= 2 else None

        monkeypatch.setattr(view_maps.MapPrefetch, "_claim", two)
    pf = view_maps.MapPrefetch(views, V, F, params)
    want = {"all": len(views), "some": 2 * view_maps.PREFETCH_BATCH, "none": 0,
            "fusion's thread": 0}[share]
    _wait(pf, want)
    pf.join()
    assert pf.finished == want
    claimed = []
    real_batch = view_maps.MapPrefetch._batch
    monkeypatch.setattr(view_maps.MapPrefetch, "_batch",
                        lambda self, js: claimed.append(js) or real_batch(self, js))
    _same(plain, _fuse(surface, views, images, caster, params, prefetch=pf))
    assert pf.group is None and not pf.alive     # the maps went to fusion
    # what the threads left, fusion's thread claimed (unless the claims were cut short)
    assert sum(map(len, claimed)) == (len(views) if share == "fusion's thread" else
                                      len(views) - want if share == "all" else 0)


def test_prefetch_for_another_mesh_is_not_used(survey):
    _, views, images, V, F, surface = survey
    params = ProjectionParams()
    caster = RayCaster(V, F)
    plain = _fuse(surface, views, images, caster, params)
    pf = view_maps.MapPrefetch(views, V.copy(), F, params)   # equal values, another array
    _wait(pf, len(views))
    assert pf.take(pf.key, V, F) is None
    pf = view_maps.MapPrefetch(views, V.copy(), F, params)
    _same(plain, _fuse(surface, views, images, caster, params, prefetch=pf))


def test_background_errors_reach_fusion(survey, monkeypatch):
    _, views, images, V, F, surface = survey

    def broken(*args, **kwargs):
        raise MemoryError("no memory for the depth maps")

    monkeypatch.setattr(zbuffer, "rasterised_depth_maps", broken)
    pf = view_maps.MapPrefetch(views, V, F, ProjectionParams())
    pf.join()
    with pytest.raises(MemoryError, match="depth maps"):
        _fuse(surface, views, images, RayCaster(V, F), ProjectionParams(), prefetch=pf)


def test_failed_job_leaves_no_thread(survey, tmp_path):
    """A job that stops with an error after the thread started (here: an 8-bit colour
    picture among the radiometric TIFFs) stops the thread too."""
    paths, views, _, V, F, _ = survey
    folder = tmp_path / "tir"
    folder.mkdir()
    for k, v in enumerate(views):
        src = os.path.join(paths["colmap_celsius"], v.stem + ".tiff")
        if k == len(views) - 1:
            tifffile.imwrite(folder / (v.stem + ".tiff"),
                             np.zeros((v.camera.height, v.camera.width, 3), np.uint8))
        else:
            os.link(src, folder / (v.stem + ".tiff"))
    started = []
    real = view_maps.MapPrefetch.__init__

    def spy(self, *a, **k):
        real(self, *a, **k)
        started.append(self)

    view_maps.MapPrefetch.__init__ = spy
    try:
        with pytest.raises(SurveyError, match="colour"):
            texturing.run(read_colmap(paths["sparse"]), V, F, str(folder),
                          texturing.TexturingOptions(texture_size=256))
    finally:
        view_maps.MapPrefetch.__init__ = real
    assert started and not started[0].alive
    assert not any(t.name == "thermal3d-depth-maps" and t.is_alive()
                   for t in threading.enumerate())
