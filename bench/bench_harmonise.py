"""Benchmark: what per-image harmonisation costs on the real DUNR survey.

    .venv/bin/python bench/bench_harmonise.py [--repeat 3]

Workload: the 45 Workswell WIRIS images of Thermitage DUNR (../shared/data/thermitage-dunr)
on a facade plane fitted to its control points, 3 cm texels (about 103 000 texels). Runs the
texturing job without and with ``--harmonise offsets`` (and gains) in this process, after one
warm-up run (compiled kernels loaded), and prints the median wall time of each, the
harmonisation stage's own time, and the views' spread (median std) before and after.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))     # helpers: the DUNR files and the plane

import numpy as np  # noqa: E402

from addon.texturing.harmonise import HarmoniseOptions  # noqa: E402
from addon.texturing.job import TexturingOptions, run  # noqa: E402
from helpers.env import dunr  # noqa: E402
from helpers.meshes import dunr_facade  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    net, V, F, _, _ = dunr_facade()
    base = dict(texel_size=0.03, valid_range=(-15.0, None))
    run(net, V, F, dunr("tir"), TexturingOptions(**base))            # warm-up
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    for label, h in (("plain", None), ("offsets", HarmoniseOptions()),
                     ("gains", HarmoniseOptions(mode="gains"))):
        times, stage = [], []
        for _ in range(args.repeat):
            t = time.perf_counter()
            res = run(net, V, F, dunr("tir"), TexturingOptions(**base, harmonise=h))
            times.append(time.perf_counter() - t)
            stage.append(res.report["timings_s"].get("harmonisation", 0.0))
        ch = res.channels
        spread = float(np.nanmedian(ch["std"][ch["n"] >= 2]))
        print(f"{label:8s} total {np.median(times):6.2f} s   harmonisation "
              f"{np.median(stage):5.2f} s   median std {spread:.2f} K   "
              f"texels {res.report['coverage']['texels_seen']}")


if __name__ == "__main__":
    main()
