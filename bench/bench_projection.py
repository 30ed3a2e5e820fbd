"""Benchmark: thermal projection of the reference workload.

    .venv/bin/python bench/bench_projection.py [--images 200] [--size 4096] [--divisions 480]

Workload (made once into bench/data/): 200 images of 640 x 512 (OPENCV lens) on rings around
the synthetic building of helpers.synthetic_thermal, whose box is triangulated irregularly
(jittered grid lines, random diagonals) into about 1.08 M triangles, a 4096² atlas. Prints
the time of each stage (from report.json's timings), the total, the peak resident memory of
the child process that ran the job, and its CPU time (user, system) and minor page faults.
The peer, MeshLab's raster texturing on the same workload: bench/bench_pymeshlab.py.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))     # helpers: the synthetic workload

CHILD = r"""
import json, os, sys, time
sys.path.insert(0, os.environ["T3D_ROOT"])
import numpy as np
from addon.cameras.colmap import read_colmap
from addon.texturing.job import TexturingOptions, run
d = os.environ["T3D_DATA"]
net = read_colmap(os.path.join(d, "sparse", "0"))
V = np.load(os.path.join(d, "V.npy")); F = np.load(os.path.join(d, "F.npy"))
t = time.perf_counter()
res = run(net, V, F, os.path.join(d, "tir"),
          TexturingOptions(texture_size=int(os.environ["T3D_SIZE"])),
          exr_path=os.path.join(d, "out.exr"), overwrite=True,
          log=lambda m: print(m, file=sys.stderr))
print("RESULT=" + json.dumps({"wall": time.perf_counter() - t, "timings": res.report["timings_s"],
      "coverage": res.report["coverage"], "faces": int(len(F))}))
"""


def make_workload(d: str, n_images: int, divisions: int) -> None:
    import numpy as np

    from helpers import synthetic
    from helpers import synthetic_thermal as st

    rng = np.random.default_rng(0)
    nx, ny, nz = divisions, divisions * 2 // 3, divisions // 2
    V, F, side = st.irregular_box(st.BUILDING_BOX, (nx, ny, nz), rng)
    os.makedirs(os.path.join(d, "tir"), exist_ok=True)
    np.save(os.path.join(d, "V.npy"), V)
    np.save(os.path.join(d, "F.npy"), F)
    scene = st.ThermalScene(V, F, np.zeros(len(F), np.int64), side)
    cam = st.thermal_camera("opencv", 640, 512)
    net = st.survey_network(cam, scene, n_views=n_images, seed=0)
    synthetic.write_colmap(net, os.path.join(d, "sparse", "0"))
    import tifffile

    t = time.perf_counter()
    for v, img in zip(net.views, st.render(scene, net, supersample=1)):
        tifffile.imwrite(os.path.join(d, "tir", v.stem + ".tiff"), img)
    print(f"workload: {len(F)} faces, {n_images} images rendered in "
          f"{time.perf_counter() - t:.0f} s -> {d}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="thermal projection benchmark")
    ap.add_argument("--images", type=int, default=200)
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--divisions", type=int, default=480)
    a = ap.parse_args(argv)
    d = os.path.join(HERE, "data", f"projection_{a.images}_{a.divisions}")
    if not os.path.exists(os.path.join(d, "F.npy")):
        make_workload(d, a.images, a.divisions)
    env = dict(os.environ, T3D_ROOT=ROOT, T3D_DATA=d, T3D_SIZE=str(a.size))
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    peak = ru.ru_maxrss / 1024
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT=")]
    if r.returncode or not line:
        print(r.stdout[-3000:], r.stderr[-3000:], file=sys.stderr)
        return 1
    out = json.loads(line[0][7:])
    print(f"{out['faces']} faces, {a.images} images 640x512, {a.size}^2 atlas: "
          f"job {out['wall']:.1f} s, process {wall:.1f} s, peak RSS {peak:.0f} MiB, "
          f"coverage {out['coverage']['fraction'] * 100:.1f} %")
    for k, v in out["timings"].items():
        print(f"  {k:36s} {v:7.2f} s")
    # the whole child process (imports and loading too): on this VM first touches of memory
    # are costly, so the system time and the page faults are worth watching
    print(f"  process CPU: user {ru.ru_utime:.1f} s, system {ru.ru_stime:.1f} s, "
          f"{ru.ru_minflt} minor page faults")
    return 0


if __name__ == "__main__":
    sys.exit(main())
