"""Benchmark: a campaign of eight demo-sized surveys on a LocalCluster of one and of two
workers, the Dask overhead per task, and an estimate for a 200-building campaign.

    .venv/bin/python bench/bench_campaign.py [--surveys 8] [--workers 1 2]
    .venv/bin/python bench/bench_campaign.py --building [--surveys 4]

Each survey is the bundled demo (12 images of 320 x 256, a 497 x 528-texel atlas, --viewer),
copied once per survey so that no two share files. With --building each survey is instead
bench_projection.py's building (200 images of 640 x 512, 1.08 M triangles, a 4096² atlas;
bench/data/projection_200_480, made by bench/bench_projection.py), its files shared. The
campaign script runs as a user runs it (scripts/thermal_campaign.py, a fresh output folder
each time, the compiled kernels already cached by a warm-up batch run); its wall time
includes starting the cluster. Dask's own
overhead per task is measured with 200 empty tasks on a LocalCluster of two processes.

The estimate for B buildings on M machines of C cores: surveys run in rounds of M x W
(W workers per machine, each with C // W threads), so
    T = cluster start + ceil(B / (M x W)) x t_survey(W) + B x overhead,
with t_survey(W) the mean survey time measured with W workers here. It holds for surveys
as big as the demo's; a survey k times the demo's cost scales the middle term by k.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from addon.campaign import cluster  # noqa: E402

SCRIPT = os.path.join(ROOT, "scripts", "thermal_campaign.py")
BATCH = os.path.join(ROOT, "scripts", "thermal_batch.py")


BUILDING = os.path.join(HERE, "data", "projection_200_480")


def _building_mesh(folder: str) -> str:
    """bench_projection's building as a binary PLY (the batch imports a mesh file)."""
    import numpy as np

    V = np.load(os.path.join(BUILDING, "V.npy")).astype("<f4")
    F = np.load(os.path.join(BUILDING, "F.npy")).astype("<i4")
    path = os.path.join(folder, "building.ply")
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(V)}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.empty(len(F), dtype=[("n", "u1"), ("i", "<i4", 3)])
    faces["n"], faces["i"] = 3, F
    with open(path, "wb") as f:
        f.write(head.encode() + V.tobytes() + faces.tobytes())
    return path


def _site(folder: str, n: int, building: bool = False) -> str:
    rows = ["[defaults]", "viewer = true"] + (["texture_size = 4096"] if building else []) + [""]
    mesh = _building_mesh(folder) if building else None
    for i in range(n):
        name = f"b{i + 1:02d}"
        if building:
            rows += ["[[survey]]", f'name = "{name}"', f'cameras = "{BUILDING}/sparse/0"',
                     f'images = "{BUILDING}/tir"', f'mesh = "{mesh}"', ""]
            continue
        d = os.path.join(folder, name)
        shutil.copytree(os.path.join(ROOT, "demo"), d)
        rows += ["[[survey]]", f'name = "{name}"', f'cameras = "{name}/sparse/0"',
                 f'images = "{name}/tir"', f'mesh = "{name}/mesh.ply"', ""]
    path = os.path.join(folder, "campaign.toml")
    with open(path, "w") as f:
        f.write("\n".join(rows))
    return path


def _campaign(path: str, out: str, workers: int) -> dict:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, SCRIPT, path, "--out", out, "--workers", str(workers)],
                       capture_output=True, text=True)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"campaign failed ({r.returncode}):\n{r.stderr}")
    with open(os.path.join(out, "campaign.json")) as f:
        doc = json.load(f)
    times = [s["time_s"] for s in doc["surveys"]]
    return {"workers": workers, "wall_s": wall, "survey_mean_s": sum(times) / len(times),
            "threads": doc.get("threads_per_survey"),
            "peak_MiB": max(s["peak_rss_MiB"] or 0 for s in doc["surveys"])}


def _overhead(n: int = 200) -> tuple[float, float]:
    """(cluster start s, Dask overhead per empty task s) on a LocalCluster of 2 processes."""
    t = time.perf_counter()
    client = cluster.local_client(cluster.plan(2, 2), dashboard=False)
    start = time.perf_counter() - t
    try:
        client.gather(client.map(abs, [-1], pure=False))           # warm
        t = time.perf_counter()
        for i in range(n):                                       # one at a time, as surveys
            client.submit(abs, -i, pure=False).result()
        per = (time.perf_counter() - t) / n
    finally:
        client.close()
        client.cluster.close()
    return start, per


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--surveys", type=int, default=None, help="default 8 (--building: 4)")
    ap.add_argument("--building", action="store_true",
                    help="surveys of bench_projection.py's building instead of the demo")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    if args.surveys is None:
        args.surveys = 4 if args.building else 8
    if args.building and not os.path.isdir(BUILDING):
        raise SystemExit(f"{BUILDING} is missing: run bench/bench_projection.py once first")
    kind = "building-sized" if args.building else "demo-sized"
    cores = cluster.available_cores()
    print(f"machine: {platform.processor() or platform.machine()}, {cores} cores, "
          f"python {platform.python_version()}")
    with tempfile.TemporaryDirectory(prefix="thermal3d-bench-campaign-") as tmp:
        path = _site(tmp, args.surveys, args.building)
        warm = os.path.join(tmp, "warm")             # the kernels compiled and cached
        subprocess.run([sys.executable, BATCH, "--cameras", os.path.join(ROOT, "demo/sparse/0"),
                        "--images", os.path.join(ROOT, "demo/tir"), "--mesh",
                        os.path.join(ROOT, "demo/mesh.ply"), "--out", warm], check=True,
                       capture_output=True)
        runs = [_campaign(path, os.path.join(tmp, f"out-{w}"), w) for w in args.workers]
    start, per = _overhead()
    base = runs[0]["wall_s"]
    print(f"\n{args.surveys} {kind} surveys (scripts/thermal_campaign.py, LocalCluster):")
    print("| workers | threads per survey | wall time (s) | mean survey (s) | speed-up | "
          "peak RSS per survey |")
    print("|---|---|---|---|---|---|")
    for r in runs:
        print(f"| {r['workers']} | {r['threads']} | {r['wall_s']:.1f} | "
              f"{r['survey_mean_s']:.1f} | {base / r['wall_s']:.2f} | "
              f"{r['peak_MiB']:.0f} MiB |")
    print(f"\nLocalCluster start: {start:.2f} s; Dask overhead per task: {1e3 * per:.1f} ms")
    best = max(runs, key=lambda r: r["workers"])
    W, t_s = best["workers"], best["survey_mean_s"]
    for B, M in ((200, 10),):
        rounds = math.ceil(B / (M * W))
        est = start + rounds * t_s + B * per
        print(f"estimate, {B} {kind} surveys on {M} machines like this one ({W} "
              f"workers each): {rounds} rounds x {t_s:.1f} s + start + overhead = "
              f"{est / 60:.1f} min")


if __name__ == "__main__":
    main()
