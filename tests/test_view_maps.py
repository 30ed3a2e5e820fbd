"""addon.texturing.view_maps: the depth maps computed ahead on a background thread (MapPrefetch)
give fusion exactly what it computes itself, whatever share of the views the thread finished; the
thread's errors reach the caller, and a job that fails leaves no thread running."""

from __future__ import annotations

import os
import sys
import threading
import time

import numpy as np
import pytest
import tifffile

from addon.cameras.colmap import read_colmap
from addon.errors import SurveyError
from addon.radiometry.rasters import read_radiometric
from addon.raycast import RayCaster
from addon.texturing import job as texturing
from addon.texturing import projection, view_maps, zbuffer
from addon.texturing.atlas import rasterize, unwrap
from addon.texturing.projection import ProjectionParams
from helpers.synthetic_thermal import write_survey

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
    def idle(self, first):              # the threads prepare, then claim nothing
        if first:
            self._prepare()
            self._ready.set()

    def some(self, first):              # two batches, then the threads end
        idle(self, first)
        if first:
            self._run(2 * view_maps.PREFETCH_BATCH)

    if share == "fusion's thread":     # fusion's thread claims every view
        monkeypatch.setattr(view_maps.MapPrefetch, "_work", idle)
    elif share == "none":    # nobody claims: fusion makes every map itself
        monkeypatch.setattr(view_maps.MapPrefetch, "_run", lambda self, n: 0)
    elif share == "some":    # fusion's thread claims the rest
        monkeypatch.setattr(view_maps.MapPrefetch, "_work", some)
    pf = view_maps.MapPrefetch(views, V, F, params)
    want = {"all": len(views), "some": 2 * view_maps.PREFETCH_BATCH, "none": 0,
            "fusion's thread": 0}[share]
    _wait(pf, want)
    pf.join()
    assert pf.finished == want
    claimed = []
    real_run = view_maps.MapPrefetch._run
    monkeypatch.setattr(view_maps.MapPrefetch, "_run",
                        lambda self, n: claimed.append(real_run(self, n)) or claimed[-1])
    _same(plain, _fuse(surface, views, images, caster, params, prefetch=pf))
    assert pf.group is None and not pf.alive     # the maps went to fusion
    # what the threads left, fusion's thread claimed (none when nobody may claim)
    assert sum(claimed) == (0 if share == "none" else len(views) - want)
    assert all(0 <= n <= view_maps.PREFETCH_BATCH for n in claimed)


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

    monkeypatch.setattr(view_maps, "prepare", broken)     # (what its threads call)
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


def test_claimed_view_maps_are_the_fusion_path_bits(survey):
    """zbuffer.view_maps_claimed (what the threads run) = rasterised_depth_maps +
    edge_distances + pack_depth, bit for bit; two threads on one counter do every view once
    (their counts add up) and leave the same maps."""
    from addon.texturing.fusion import pack_depth

    _, views, _, V, F, _ = survey
    rel = ProjectionParams().depth_edge_rel
    ref = view_maps.GroupMaps(views, range(len(views)))
    Ds = zbuffer.rasterised_depth_maps(views, V, F, serial=True)
    for j, (D, E) in enumerate(zip(Ds, zbuffer.edge_distances(Ds, rel, threads=1))):
        pack_depth(ref.maps, ref.emap, int(ref.off[j]), np.ascontiguousarray(D),
                   np.ascontiguousarray(E))
    for n_threads in (1, 2):
        pf = view_maps.MapPrefetch.__new__(view_maps.MapPrefetch)   # its arguments only
        pf._views, pf._V, pf._F, pf._rel = views, V, F, rel
        pf.group = view_maps.GroupMaps(views, range(len(views)))
        pf.group.maps[:] = np.nan
        pf._fast = list(range(len(views)))
        pf._prepare()
        counter = np.zeros(1, np.int64)
        done = np.zeros(len(views), np.uint8)
        counts = []

        def run():
            counts.append(zbuffer.view_maps_claimed(
                *pf._args, (counter, np.int64(len(views)), done, np.zeros(len(views), np.int64))))

        threads = [threading.Thread(target=run) for _ in range(n_threads)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sum(counts) == len(views) and done.all()
        np.testing.assert_array_equal(pf.group.maps[:, 1].view(np.uint32),
                                      ref.maps[:, 1].view(np.uint32))
        np.testing.assert_array_equal(pf.group.emap, ref.emap)
        assert np.isfinite(pf.group.maps[:, 1]).mean() > 0.2
        assert (ref.emap < zbuffer.EDGE_CLIP).mean() > 0.2   # edges were found


def test_background_threads_yield_the_cores_when_told(survey, monkeypatch):
    """The prefetch threads keep the caller's priority until yield_cores, then run at
    BACKGROUND_NICE (Linux, per thread); the caller's own priority never changes."""
    _, views, _, V, F, _ = survey
    seen = []
    go = threading.Event()
    real = view_maps.MapPrefetch._prepare

    def spy(self):
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))
        assert go.wait(60)
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))
        real(self)

    monkeypatch.setattr(view_maps.MapPrefetch, "_prepare", spy)
    before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    pf = view_maps.MapPrefetch(views, V, F, ProjectionParams())
    t = time.monotonic()
    while not seen:
        assert time.monotonic() - t < 60
        time.sleep(0.01)
    pf.yield_cores()
    go.set()
    pf.join()
    linux = sys.platform.startswith("linux")
    assert seen == [before, max(before, view_maps.BACKGROUND_NICE) if linux else before]
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == before
    assert pf.finished == len(views)
