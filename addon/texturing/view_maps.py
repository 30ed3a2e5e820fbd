"""The per-view maps fusion samples, in groups of views, optionally computed ahead of time.

For every pixel of a view (row-major, p = row * W + col; the pixel's centre is at (col + 0.5,
row + 0.5) as everywhere in addon.texturing.projection) a group holds:

* ``maps[off[j] + p, 0]``: the image, float32 °C (NaN = masked or no data);
* ``maps[off[j] + p, 1]``: the depth, float32 metres along the pixel's ray to the first
  surface (inf = no surface), as addon.texturing.projection.depth_map defines it;
* ``emap[off[j] + p]``: the squared distance to the nearest depth edge, uint16 px², clipped
  at addon.texturing.fusion.EDGE_CLIP (exact: cv2's exact transform gives square roots of
  integers).

Groups (``view_groups``) are consecutive views whose maps fit ``MAP_BUDGET``
(median fusion: all views in one group).

``MapPrefetch`` computes the depth and edge maps of the first group on background threads
while the job does work that uses one core (reading images, the atlas, the texel raster):
the survey's depth maps need only the mesh and the cameras. They run serial compiled code
that releases the GIL and never enters numba's threading layer, so it is safe beside the
caller's parallel kernels whatever layer numba uses, and claims views from an atomic
counter, so the threads need the GIL only to start and end (while the job's thread runs
xatlas or Embree's build, which hold it for seconds). When fusion needs the maps, its thread
claims the views that are left too (``help``), then ``take`` hands over the group; views it
cannot rasterise fusion does itself. The maps are the same bits either way.
"""

from __future__ import annotations

import os
import sys
import threading

import numpy as np

from ..compute.parallel import thread_count
from .fusion import pack_depth, pack_image, view_arrays
from .zbuffer import (
    ViewPoses,
    can_rasterise,
    claim_all,
    edge_distances,
    kernel_views,
    prepare,
    view_maps_claimed,
)

PREFETCH_BATCH = 2       # views per background claim: what take() waits for at most
MAP_PIXEL_BYTES = 10     # per pixel of a view's maps: image, depth (float32), edge² (uint16)
MAP_BUDGET = 1 << 30     # bytes of per-view maps held at once (~330 views of 640 x 512)


def view_groups(views, median: bool) -> list[list[int]]:
    """Indices of views in consecutive groups whose maps fit MAP_BUDGET (one
    group for median fusion, which needs every view's sample of a texel at once)."""
    groups, cur, size = [], [], 0
    for k, v in enumerate(views):
        b = v.camera.width * v.camera.height * MAP_PIXEL_BYTES
        if cur and size + b > MAP_BUDGET and not median:
            groups.append(cur)
            cur, size = [], 0
        cur.append(k)
        size += b
    groups.append(cur)
    return groups


class GroupMaps:
    """The maps of one group of views (``grp``: indices into the survey's views); ``done``:
    the group positions j whose depth and edge maps are in."""

    def __init__(self, views, grp):
        self.grp = list(grp)
        gv = [views[k] for k in self.grp]
        self.va = view_arrays(gv)
        sizes = [v.camera.width * v.camera.height for v in gv]
        self.off = np.zeros(len(gv), np.int64)
        self.off[1:] = np.cumsum(sizes)[:-1]
        P = int(sum(sizes))
        self.maps = np.empty((P, 2), np.float32)    # image, depth
        self.emap = np.empty(P, np.uint16)          # squared edge distance
        self.done: set[int] = set()

    def add_depths(self, js, depths, rel: float, threads: int | None = None) -> None:
        """Depth maps (H, W) of group positions js, and their edge distances (depth edges
        at relative jump ``rel``)."""
        for j, D, E in zip(js, depths, edge_distances(depths, rel, threads)):
            pack_depth(self.maps, self.emap, int(self.off[j]), np.ascontiguousarray(D),
                       np.ascontiguousarray(E))
            self.done.add(j)

    def add_images(self, views, images) -> None:
        """Every view's image (°C, (H, W) as its camera) into the maps."""
        for j, k in enumerate(self.grp):
            W, H = views[k].camera.width, views[k].camera.height
            img = np.ascontiguousarray(images[k], dtype=np.float32)
            if img.shape != (H, W):
                raise ValueError(f"image {k} is {img.shape[::-1]} px, its camera {W} x {H}")
            pack_image(self.maps, int(self.off[j]), img)

    def arrays(self):
        return self.va, self.off, self.maps, self.emap


BACKGROUND_NICE = 19     # the threads' nice value (Linux) once they yield to the job's


def _lower_priority(tid=None) -> None:
    """Gives thread ``tid`` (native id; default the calling thread) the lowest scheduling
    priority where the system allows it per thread (Linux: nice applies to a thread id;
    it cannot be raised again without privileges). The job's own parallel kernels then keep
    the cores when they need them (a parallel region waits for its slowest thread, and a
    third runnable thread on two cores made the texel rasteriser take 2-4 instead of
    1.7 s); the background work fills what they leave idle."""
    if not sys.platform.startswith("linux"):
        return
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id() if tid is None else tid,
                       BACKGROUND_NICE)
    except (AttributeError, OSError):
        pass


class MapPrefetch:
    """Depth and edge maps of the first view group, computed on daemon threads from the
    moment it is made (see the module docstring): numba's thread count less one (the caller's thread
    is busy), at least one. ``key``: the fusion's cache key of that group. Only views whose lens can
    be rasterised (addon.texturing.zbuffer.can_rasterise) are done here; the others are left to
    fusion (Embree rays). The threads claim views one at a time from a shared atomic counter inside
    compiled code (addon.texturing.zbuffer.view_maps_claimed), so they never need the GIL between
    views; ``help`` lets the caller's thread claim them too, in
    steps of PREFETCH_BATCH views (dynamic: no thread waits for another's share)."""

    def __init__(self, views, V, F, params, workers: int | None = None):
        grp = view_groups(views, params.blend == "median")[0]
        self.key = (tuple(grp), params.depth_edge_rel)
        self._views = views
        self._rel = float(params.depth_edge_rel)
        self._V, self._F = V, F
        self.group = GroupMaps(views, grp)
        self._fast = [j for j, k in enumerate(grp) if can_rasterise(views[k].camera)]
        self._counter = np.zeros(1, np.int64)        # next view of _fast to claim
        self._done = np.zeros(len(self._fast), np.uint8)
        self._args = None                            # view_maps_claimed's, once prepared
        self._stop = False
        self._error: BaseException | None = None
        self._ready = threading.Event()        # zbuffer's caches are filled
        n = max(1, thread_count() - 1) if workers is None else max(1, int(workers))
        self._threads = [threading.Thread(target=self._work, args=(w == 0,),
                                          name="thermal3d-depth-maps", daemon=True)
                         for w in range(n)]
        for t in self._threads:
            t.start()

    def _prepare(self) -> None:
        """Face clusters and pixel bins (zbuffer's caches), then the kernel's arguments."""
        fast = [self._views[self.group.grp[j]] for j in self._fast]
        if not fast:
            return
        prepare(fast, self._V, self._F, serial=True)
        mesh, R, C, view_bins, packed = kernel_views(fast, self._V, self._F, True)
        off = np.ascontiguousarray(self.group.off[self._fast], dtype=np.int64)
        self._args = (
            mesh, ViewPoses(R, C, view_bins, off), packed,
            (np.array([v.camera.width for v in fast], np.int64),
             np.array([v.camera.height for v in fast], np.int64)), self._rel,
            (self.group.maps, self.group.emap))

    def _run(self, max_count: int) -> int:
        """Claims and does up to max_count views on this thread (no GIL meanwhile)."""
        if self._args is None or self._stop or self._error is not None:
            return 0
        return int(view_maps_claimed(*self._args, (self._counter, np.int64(max_count),
                                                   self._done,
                                                   np.zeros(len(self._fast), np.int64))))

    def _work(self, first: bool) -> None:
        try:
            if first:
                try:
                    self._prepare()
                finally:
                    self._ready.set()
            self._ready.wait()
            self._run(len(self._fast))
        except BaseException as err:       # handed to the caller by take()
            self._error = err

    def wait_ready(self) -> None:
        """Waits until the threads have filled addon.texturing.zbuffer's caches for this mesh and
        these cameras (face clusters, pixel bins), so that the caller's own zbuffer calls
        on them find them there instead of making them again beside the threads."""
        self._ready.wait()

    def matches(self, key, V, F) -> bool:
        """Whether it was made for this group key and mesh (the same arrays)."""
        return self.group is not None and key == self.key and V is self._V \
            and F is self._F

    def help(self):
        """Generator: claims views on the calling thread until none is left, yielding the
        number done in each step of at most PREFETCH_BATCH (progress; closing it stops
        claiming)."""
        self._ready.wait()
        if self._error is not None:
            raise self._error
        while (n := self._run(PREFETCH_BATCH)) > 0:
            yield n
        if self._error is not None:
            raise self._error

    def join(self) -> None:
        """Waits until the threads have no more work (nothing is stopped)."""
        for t in self._threads:
            t.join()

    def yield_cores(self) -> None:
        """Lowers the threads' priority for good (see _lower_priority): the job calls it
        before its own parallel stages (texel rasterisation, fusion). Until then the threads
        share the cores equally with the job's mostly single-threaded stages (reading,
        xatlas): alternating runs were ~0.3 s faster so than at low priority throughout."""
        for t in self._threads:
            if t.native_id is not None and t.is_alive():
                _lower_priority(t.native_id)

    def stop(self) -> None:
        """Stops after the views being done now and waits for them (the job failed or
        ended)."""
        self._stop = True
        claim_all(self._counter, len(self._fast) + 1)
        self.join()

    def take(self, key, V, F) -> GroupMaps | None:
        """The group (stopped, with ``done`` views) if ``key`` and the mesh are the ones it
        was made for, else None (it is stopped either way). It lets go of the group: the
        maps are freed with the caller's last reference."""
        self.stop()
        same = self.matches(key, V, F)
        group, self.group = self.group, None
        if group is not None:
            group.done.update(self._fast[i] for i in np.flatnonzero(self._done))
        self._args = None
        self._V = self._F = self._views = None
        if self._error is not None:
            raise self._error
        return group if same else None

    @property
    def alive(self) -> bool:
        return any(t.is_alive() for t in self._threads)

    @property
    def finished(self) -> int:
        """Views whose depth maps are done (read while it runs: a progress figure)."""
        return int(self._done.sum()) if self.group is not None else 0
