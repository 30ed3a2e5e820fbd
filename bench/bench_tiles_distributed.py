"""Benchmark: does fusing an atlas's tiles on a cluster pay? (prototype, measured only).

    .venv/bin/python bench/bench_tiles_distributed.py [--data demo] [--size 4096]
        [--tile-rows 512] [--workers 2] [--setup recompute|ship-maps|both]

A survey whose atlas is fused in tiles (forced with TexturingOptions.tile_rows) is fused

(a) on this machine, all threads, as addon.texturing.job does it (the same public functions,
    stage by stage: read images, atlas, tiles, then per tile texel rasterisation + visiting
    order and fusion, the depth maps computed by the first tile and cached for the others,
    each tile scattered into the full-size channels; then gutter fill and the viewer channels),
    checked bit for bit against addon.texturing.job.run with the same options;
(b) on a dask.distributed LocalCluster of ``--workers`` worker processes, 1 thread each
    (NUMBA_NUM_THREADS=1): the driver broadcasts what a tile needs (atlas, views, images in °C,
    mesh for the depth maps, parameters, g_ref), each worker does its own setup on its first
    tile ("recompute": depth maps from the mesh; "ship-maps": it receives the driver's view
    maps, image + depth + edge distance per pixel, instead), fuses its tiles and sends back
    each tile's texel indices, chart ids and 7 channels; the driver assembles them in tile
    order and finishes the channels as in (a); checked bit for bit against (a).

Prints the stage times, the bytes shipped (per worker, per tile), and the speed-up projected
for M machines like this one from the measured costs (setup repeated on every machine vs
divided among them, result transfer at 1 and 10 Gbit/s). ``--data``: ``demo`` (the bundled
demo survey) or a folder laid out as bench_projection.py's workloads (V.npy, F.npy,
sparse/0, tir/).

Names outside the engine's public ones: numpy's private _set_madvise_hugepage switch (what
addon.texturing.job turns off while a job runs), and the map cache's content is passed as an
opaque dict (fuse_steps' public ``map_cache`` argument).
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

FILLS = {"T": np.nan, "n": 0.0, "std": np.nan, "best": -1.0, "angle": np.nan,
         "gsd": np.nan, "distance": np.nan}     # as addon.texturing.job fills the channels
GBIT = 1e9 / 8                                  # bytes/s of 1 Gbit/s


# ------------------------------------------------------------------------------ helpers

def huge_pages_off():
    """What addon.texturing.job does while a job runs (numpy's private switch)."""
    try:
        from numpy.core import multiarray as ma
    except ImportError:
        from numpy._core import multiarray as ma
    sw = getattr(ma, "_set_madvise_hugepage", None)
    if sw is not None:
        sw(False)


def nbytes(obj) -> int:
    """Bytes of obj as dask ships it (pickle protocol 5, buffers out of band)."""
    bufs = []
    head = pickle.dumps(obj, protocol=5, buffer_callback=bufs.append)
    return len(head) + sum(b.raw().nbytes for b in bufs)


def read_ply(path):
    """(V, F) of a binary little-endian PLY of double x y z and uchar/int triangle lists."""
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode("ascii").split("\n")
    nv = int(next(ln for ln in head if ln.startswith("element vertex")).split()[2])
    nf = int(next(ln for ln in head if ln.startswith("element face")).split()[2])
    V = np.frombuffer(data, "<f8", 3 * nv, end).reshape(nv, 3).astype(np.float64)
    rec = np.frombuffer(data, np.dtype([("n", "u1"), ("i", "<i4", 3)]), nf, end + 24 * nv)
    assert (rec["n"] == 3).all(), "triangles only"
    return V, rec["i"].astype(np.int64)


def load(data):
    from addon.cameras.colmap import read_colmap

    if data == "demo":
        d = os.path.join(ROOT, "demo")
        V, F = read_ply(os.path.join(d, "mesh.ply"))
    else:
        d = data
        V, F = np.load(os.path.join(d, "V.npy")), np.load(os.path.join(d, "F.npy"))
    return read_colmap(os.path.join(d, "sparse", "0")), V.astype(np.float64), \
        F.astype(np.int64), os.path.join(d, "tir")


def read_images(net, image_dir):
    """The views that have an image and their °C images, as job._read_images reads them with
    default options (no units given, no masks)."""
    from addon.images.files import match_radiometric
    from addon.radiometry import rjpeg
    from addon.radiometry.rasters import read_radiometric

    match = match_radiometric(net, image_dir, jpeg=lambda p: rjpeg.probe(p).kind is not None)
    views, images = [], []
    for v in net.views:
        p = match.paths.get(v.name)
        if p is None:
            continue
        img = read_radiometric(p, expected_size=(v.camera.width, v.camera.height))
        if img.interpretation.units == "flir-rjpeg":
            raise SystemExit("FLIR R-JPEGs: the job models the air path again; not done here")
        views.append(v)
        images.append(img.celsius)
    return views, images


def new_channels(H, W):
    ch = {k: np.full((H, W), v, np.float32) for k, v in FILLS.items()}
    return ch, np.zeros((H, W), bool), np.full((H, W), -1, np.int32)


def add_tile(ch, covered, chart, lin, values, chart_ids):
    """One tile's results into the full-size images (job._add_tile's scatters)."""
    from addon.texturing.job import CHANNELS
    from addon.texturing.raster import put, scatter

    for name, vals in zip(CHANNELS, values):
        scatter(lin, vals, ch[name].reshape(-1))
    put(lin, True, covered.reshape(-1))
    scatter(lin, chart_ids, chart.reshape(-1))


def finish(ch, covered, chart):
    """Gutter fill of T and the viewer channels (job._finish_channels' image part)."""
    from addon.texturing.atlas import gutter_fill
    from addon.texturing.job import NO_DATA_Y
    from addon.texturing.raster import viewer_channels

    ch["T"] = gutter_fill(ch["T"], covered, chart)
    T = np.ascontiguousarray(ch["T"], dtype=np.float32)
    Y, A = np.empty_like(T), np.empty_like(T)
    viewer_channels(T.reshape(-1), np.float32(NO_DATA_Y), Y.reshape(-1), A.reshape(-1))
    ch["Y"], ch["A"] = Y, A
    return ch


def tile_values(atlas, surface, fusion):
    """What a tile sends back: texel indices, chart ids, the 7 channels, view counters."""
    from addon.texturing.job import CHANNELS

    lin = surface.rows.astype(np.int64) * atlas.width + surface.cols
    chart_ids = atlas.chart.astype(np.int32, copy=False)[surface.face]
    counts = np.array([[s.candidates, s.used] + list(s.rejected.values())
                       for s in fusion.stats], np.int64)
    return lin, chart_ids, [getattr(fusion, n) for n in CHANNELS], counts


def same(a: dict, b: dict, names) -> dict:
    """Per channel: bit for bit equal (NaN-aware: equal_nan and the same bits)."""
    out = {}
    for k in names:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        ok = x.shape == y.shape and x.dtype == y.dtype
        if ok and x.dtype.kind == "f":
            ok = np.array_equal(x, y, equal_nan=True) and \
                np.array_equal(x.view(np.uint8), y.view(np.uint8))
        elif ok:
            ok = np.array_equal(x, y)
        out[k] = bool(ok)
    return out


# ------------------------------------------------------------------------ (a) one machine

def single_machine(net, V, F, image_dir, size, rows, params):
    from addon.background import drain
    from addon.raycast import RayCaster
    from addon.texturing.atlas import rasterize, tile_faces, unwrap
    from addon.texturing.projection import fuse_steps, in_visit_order, reference_gsd

    T = {}
    t0 = t = time.perf_counter()
    views, images = read_images(net, image_dir)
    T["read images"] = time.perf_counter() - t
    t = time.perf_counter()
    atlas = unwrap(V, F, texture_size=size, padding=2)
    T["atlas (unwrap)"] = time.perf_counter() - t
    t = time.perf_counter()
    tiles = tile_faces(atlas, rows)
    g_ref = reference_gsd(views, atlas.vertices)
    caster = RayCaster(V, F)
    T["tiles, g_ref, caster"] = time.perf_counter() - t
    ch, covered, chart = new_channels(atlas.height, atlas.width)
    cache, per_tile, counts = {}, [], None
    for ti, faces in enumerate(tiles):
        r = {}
        t = time.perf_counter()
        surface = in_visit_order(rasterize(atlas, faces=faces))
        r["raster"] = time.perf_counter() - t
        t = time.perf_counter()
        fusion = drain(fuse_steps(surface, views, images, caster, params, g_ref=g_ref,
                                  map_cache=cache))
        r["fuse"] = time.perf_counter() - t
        r["maps"] = fusion.timings["visibility (depth maps)"]
        r["kernel"] = fusion.timings["sampling and fusion"]
        t = time.perf_counter()
        lin, chart_ids, vals, c = tile_values(atlas, surface, fusion)
        add_tile(ch, covered, chart, lin, vals, chart_ids)
        counts = c if counts is None else counts + c
        r["assemble"] = time.perf_counter() - t
        r["texels"] = len(surface)
        r["result bytes"] = nbytes((lin, chart_ids, vals, c))
        per_tile.append(r)
        del surface, fusion, lin, chart_ids, vals
    t = time.perf_counter()
    finish(ch, covered, chart)
    T["gutter + viewer channels"] = time.perf_counter() - t
    T["total"] = time.perf_counter() - t0
    ctx = dict(views=views, images=images, atlas=atlas, tiles=tiles, g_ref=g_ref,
               cache=cache)
    return ch, covered, chart, counts, T, per_tile, ctx


# ----------------------------------------------------------------------- (b) the workers

def worker_warm():
    """In each worker: the engine's kernels loaded (disk cache) by the tiny survey."""
    huge_pages_off()
    t = time.perf_counter()
    from addon.compute.parallel import thread_count
    from addon.texturing.job import prepare_lens_kernels

    prepare_lens_kernels("pinhole")
    return os.getpid(), time.perf_counter() - t, thread_count()


def tile_task(survey, ti, faces):
    """One tile fused on a worker; the worker's setup (caster, depth maps via the map cache)
    is done by its first tile and kept on the worker object."""
    from distributed import get_worker

    from addon.background import drain
    from addon.raycast import RayCaster
    from addon.texturing.atlas import rasterize
    from addon.texturing.projection import fuse_steps, in_visit_order

    w = get_worker()
    st = getattr(w, "_t3d_state", None)
    r = {"tile": ti, "pid": os.getpid(), "setup": 0.0}
    if st is None or st["token"] != survey["token"]:
        t = time.perf_counter()
        if survey["maps"] is not None:          # ship-maps: no depth maps here
            st = {"token": survey["token"], "caster": None, "cache": dict(survey["maps"]),
                  "images": [None] * len(survey["views"])}
        else:
            st = {"token": survey["token"], "caster": RayCaster(survey["V"], survey["F"]),
                  "cache": {}, "images": survey["images"]}
        w._t3d_state = st
        r["setup"] = time.perf_counter() - t
    atlas = survey["atlas"]
    t = time.perf_counter()
    surface = in_visit_order(rasterize(atlas, faces=faces))
    r["raster"] = time.perf_counter() - t
    t = time.perf_counter()
    fusion = drain(fuse_steps(surface, survey["views"], st["images"], st["caster"],
                              survey["params"], g_ref=survey["g_ref"],
                              map_cache=st["cache"]))
    r["fuse"] = time.perf_counter() - t
    r["maps"] = fusion.timings["visibility (depth maps)"]
    r["kernel"] = fusion.timings["sampling and fusion"]
    r["texels"] = len(surface)
    return r, tile_values(atlas, surface, fusion)


def distributed_fusion(client, ctx, V, F, params, mode):
    from distributed import as_completed

    atlas, tiles = ctx["atlas"], ctx["tiles"]
    survey = {"token": f"{mode}-{time.time()}", "atlas": atlas, "views": ctx["views"],
              "params": params, "g_ref": ctx["g_ref"]}
    if mode == "recompute":
        survey.update(images=ctx["images"], V=V, F=F, maps=None)
    else:
        survey.update(images=None, V=None, F=None, maps=ctx["cache"])
    T = {}
    sizes = {"survey per worker": nbytes(survey),
             "of it atlas": nbytes(atlas), "of it images": nbytes(ctx["images"]),
             "of it mesh (V, F)": nbytes((V, F)), "of it view maps": nbytes(ctx["cache"]),
             "per tile in (faces)": sum(nbytes(f) for f in tiles) / len(tiles)}
    if mode == "recompute":
        sizes.pop("of it view maps")
    else:
        sizes.pop("of it images")
        sizes.pop("of it mesh (V, F)")
    t0 = t = time.perf_counter()
    fut = client.scatter(survey, broadcast=True)
    T["broadcast survey"] = time.perf_counter() - t
    t = time.perf_counter()
    futures = [client.submit(tile_task, fut, ti, faces, pure=False, priority=-ti)
               for ti, faces in enumerate(tiles)]
    ch, covered, chart = new_channels(atlas.height, atlas.width)
    done, next_ti, counts, reports = {}, 0, None, []
    t_gather = t_asm = 0.0
    result_bytes = []
    for f in as_completed(futures):
        tg = time.perf_counter()
        r, vals = f.result()
        t_gather += time.perf_counter() - tg
        reports.append(r)
        result_bytes.append(nbytes(vals))
        done[r["tile"]] = vals
        f.release()
        while next_ti in done:        # in tile order, as (a): the last write wins
            ta = time.perf_counter()
            lin, chart_ids, v, c = done.pop(next_ti)
            add_tile(ch, covered, chart, lin, v, chart_ids)
            counts = c if counts is None else counts + c
            t_asm += time.perf_counter() - ta
            next_ti += 1
    T["tiles (submit to last assembled)"] = time.perf_counter() - t
    T["  of it: driver fetching results"] = t_gather
    T["  of it: driver assembling"] = t_asm
    t = time.perf_counter()
    finish(ch, covered, chart)
    T["gutter + viewer channels"] = time.perf_counter() - t
    T["total"] = time.perf_counter() - t0
    del futures, fut
    return ch, covered, chart, counts, T, sorted(reports, key=lambda r: r["tile"]), sizes, \
        result_bytes


# --------------------------------------------------------------------------- projection

def lpt(times, m):
    """Makespan of tiles ``times`` on m machines, longest first to the least loaded."""
    load = [0.0] * m
    for x in sorted(times, reverse=True):
        i = load.index(min(load))
        load[i] += x
    return max(load)


def project(Ta, per_tile, survey_bytes, map_bytes, atlas_bytes, machines):
    """Projected job time on M machines like this one (from (a)'s measurements):

    serial on the driver: read images, atlas, tiles, per-tile assembly, gutter;
    setup S: the depth maps (all cores, done by the first tile in (a));
    tiles: raster + fuse less the depth maps, spread by LPT over the machines;
    repeated: each machine redoes S, and receives the survey (images + mesh + atlas) through
      the driver's link, one machine after the other;
    divided: each machine does S/M of the views and they exchange maps, (M-1)/M of the
      map bytes per machine, each on its own link (an all-gather); the driver sends the
      atlas to each machine;
    results: streamed to the driver while tiles compute (max of compute and transfer)."""
    S = sum(r["maps"] for r in per_tile)
    work = [r["raster"] + r["fuse"] - r["maps"] for r in per_tile]
    R = sum(r["result bytes"] for r in per_tile)
    serial = Ta["read images"] + Ta["atlas (unwrap)"] + Ta["tiles, g_ref, caster"] + \
        sum(r["assemble"] for r in per_tile) + Ta["gutter + viewer channels"]
    t1 = serial + S + sum(work)
    rows = []
    for bw_name, bw in (("1 Gbit/s", GBIT), ("10 Gbit/s", 10 * GBIT)):
        for M in machines:
            if M == 1:
                rows.append((bw_name, M, t1, t1, 1.0, 1.0))
                continue
            comp = lpt(work, M)
            rep = serial + (M - 1) * survey_bytes / bw + S + max(comp, R / bw)
            div = serial + (M - 1) * atlas_bytes / bw + S / M + \
                map_bytes * (M - 1) / M / bw + max(comp, R / bw)
            rows.append((bw_name, M, rep, div, t1 / rep, t1 / div))
    return t1, serial, S, sum(work), R, rows


# --------------------------------------------------------------------------------- main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="tiles on a dask cluster: does it pay?")
    ap.add_argument("--data", default="demo")
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--tile-rows", type=int, default=512)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--setup", default="both", choices=("recompute", "ship-maps", "both"))
    ap.add_argument("--machines", default="1,2,4,8,16")
    ap.add_argument("--no-engine-check", action="store_true",
                    help="skip the check of (a) against addon.texturing.job.run")
    a = ap.parse_args(argv)
    huge_pages_off()

    from addon.compute.parallel import thread_count
    from addon.texturing import warmup
    from addon.texturing.job import CHANNELS, TexturingOptions, prepare_kernels, run
    from addon.texturing.projection import ProjectionParams

    if not warmup.ready():
        print(f"compiling kernels (first run) ... {prepare_kernels():.0f} s")
    else:
        prepare_kernels()          # load them from the disk cache, outside the timings
    net, V, F, image_dir = load(a.data)
    params = ProjectionParams()
    print(f"survey {a.data}: {len(F)} faces, {len(net.views)} cameras; atlas {a.size}^2, "
          f"tiles of {a.tile_rows} rows; this machine {os.cpu_count()} CPUs, "
          f"{thread_count()} kernel threads")

    # (a) -----------------------------------------------------------------------------
    ch_a, cov_a, chart_a, counts_a, Ta, per_tile, ctx = single_machine(
        net, V, F, image_dir, a.size, a.tile_rows, params)
    nt = len(ctx["tiles"])
    K = sum(r["texels"] for r in per_tile)
    nv = len(ctx["views"])
    px = sum(v.camera.width * v.camera.height for v in ctx["views"])
    print(f"\n(a) one machine, {thread_count()} threads: {nt} tiles, {K} texels, {nv} views "
          f"({px} pixels)")
    for k, v in Ta.items():
        print(f"  {k:34s} {v:8.2f} s")
    S = sum(r["maps"] for r in per_tile)
    print(f"  {'of it depth maps (first tile)':34s} {S:8.2f} s")
    print("  per tile: texels, raster s, fuse s (maps, kernel), assemble s, result MB")
    for i, r in enumerate(per_tile):
        print(f"    {i:3d} {r['texels']:9d} {r['raster']:6.2f} {r['fuse']:6.2f} "
              f"({r['maps']:.2f}, {r['kernel']:.2f}) {r['assemble']:6.3f} "
              f"{r['result bytes'] / 1e6:7.1f}")
    names = list(CHANNELS) + ["Y", "A"]
    if not a.no_engine_check:
        t = time.perf_counter()
        res = run(net, V, F, image_dir, TexturingOptions(texture_size=a.size,
                                                          tile_rows=a.tile_rows))
        t_engine = time.perf_counter() - t
        eq = same(res.channels, ch_a, names)
        eq["atlas uv"] = bool(np.array_equal(res.atlas.uv, ctx["atlas"].uv))
        used = [res.report["images"][v.key]["used"] for v in ctx["views"]]
        eq["per-view used"] = used == [int(c) for c in counts_a[:, 1]]
        print(f"  engine run() same options: {t_engine:.2f} s "
              f"({res.report['atlas']['tiles']} tiles); its timings: " + ", ".join(
                  f"{k} {v:.2f}" for k, v in res.report["timings_s"].items()))
        print(f"  (a) == engine run(), bit for bit: {all(eq.values())} {eq}")
        del res

    # (b) -----------------------------------------------------------------------------
    from distributed import Client, LocalCluster

    modes = ["recompute", "ship-maps"] if a.setup == "both" else [a.setup]
    t = time.perf_counter()
    env = {"NUMBA_NUM_THREADS": "1", "PYTHONPATH": ROOT, "OMP_NUM_THREADS": "1"}
    cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, env=env)
    client = Client(cluster)
    t_cluster = time.perf_counter() - t
    t = time.perf_counter()
    warm = client.run(worker_warm)
    t_warm = time.perf_counter() - t
    print(f"\n(b) LocalCluster: {a.workers} worker processes x 1 thread; start "
          f"{t_cluster:.1f} s, kernels loaded in the workers {t_warm:.1f} s "
          f"({', '.join(f'{v[1]:.1f} s, {v[2]} thread' for v in warm.values())}); "
          "not counted below")
    sizes_by_mode = {}
    for mode in modes:
        ch_b, cov_b, chart_b, counts_b, Tb, reps, sizes, rbytes = distributed_fusion(
            client, ctx, V, F, params, mode)
        sizes_by_mode[mode] = sizes
        print(f"\n  setup '{mode}':")
        for k, v in Tb.items():
            print(f"    {k:36s} {v:8.2f} s")
        part_a = Ta["total"] - Ta["read images"] - Ta["atlas (unwrap)"] - \
            Ta["tiles, g_ref, caster"]
        extra = S if mode == "ship-maps" else 0.0     # the driver's depth maps, from (a)
        print(f"    fusion part: (a) {part_a:.2f} s, (b) {Tb['total'] + extra:.2f} s"
              + (f" (with the driver's depth maps {S:.2f} s, taken from (a))" if extra
                 else "") + f": (a)/(b) = {part_a / (Tb['total'] + extra):.2f}")
        for k, v in sizes.items():
            print(f"    bytes {k:30s} {v / 1e6:10.2f} MB")
        print(f"    bytes per tile out (results)         {np.mean(rbytes) / 1e6:10.2f} MB "
              f"(all tiles {sum(rbytes) / 1e6:.1f} MB, "
              f"{sum(rbytes) / max(K, 1):.1f} B/texel)")
        print("    per tile on the workers: pid, setup s, raster s, fuse s (maps, kernel)")
        for r in reps:
            print(f"      {r['tile']:3d} {r['pid']:7d} {r['setup']:6.2f} {r['raster']:6.2f} "
                  f"{r['fuse']:6.2f} ({r['maps']:.2f}, {r['kernel']:.2f})")
        busy = {}
        for r in reps:
            busy[r["pid"]] = busy.get(r["pid"], 0.0) + r["setup"] + r["raster"] + r["fuse"]
        print(f"    worker busy s: {', '.join(f'{v:.2f}' for v in busy.values())}")
        eq = same(ch_a, ch_b, names)
        eq["covered"] = bool(np.array_equal(cov_a, cov_b))
        eq["chart"] = bool(np.array_equal(chart_a, chart_b))
        eq["view counters"] = bool(np.array_equal(counts_a, counts_b))
        print(f"    (b) == (a), bit for bit: {all(eq.values())} {eq}")
        del ch_b, cov_b, chart_b
    client.close()
    cluster.close()

    # projection ------------------------------------------------------------------------
    machines = [int(m) for m in a.machines.split(",")]
    sz = sizes_by_mode.get("recompute") or next(iter(sizes_by_mode.values()))
    survey_bytes = sz["survey per worker"]
    map_bytes = nbytes(ctx["cache"])
    t1, serial, S, work, R, rows = project(Ta, per_tile, survey_bytes, map_bytes,
                                           sz["of it atlas"], machines)
    longest = max(r["raster"] + r["fuse"] - r["maps"] for r in per_tile)
    print(f"\nprojection for M machines like this one (from (a)): T1 {t1:.2f} s = serial on "
          f"the driver {serial:.2f} s + depth maps {S:.2f} s + tiles {work:.2f} s; "
          f"survey {survey_bytes / 1e6:.1f} MB per machine, view maps {map_bytes / 1e6:.1f} MB, "
          f"results {R / 1e6:.1f} MB; bound (any M, free network, setup divided): "
          f"{t1 / (serial + longest):.2f}x (serial {serial:.2f} s + longest tile "
          f"{longest:.2f} s)")
    print("  link       M   repeated s  divided s  speed-up repeated  divided")
    for bw_name, M, rep, div, s_rep, s_div in rows:
        print(f"  {bw_name:9s} {M:3d} {rep:10.2f} {div:10.2f} {s_rep:12.2f}x {s_div:10.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
