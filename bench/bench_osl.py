# SPDX-License-Identifier: GPL-3.0-or-later
"""OSL bake speed: the PPTBF script node baked with Cycles (CPU, 1 sample), per benchmark file.

For each file of shared/reference/bench.json: one warm-up bake at 8x8 (its time ~ the fixed
cost: scene sync, OSL optimisation + LLVM JIT of the specialised shader), then the bake at
SIZE^2 (paper domain, domain_scale = SIZE, project tables). Reports the bake operator's wall
time and Mpx/s, the process CPU time, and the steady-state rate without the fixed cost.
Baseline in the same process: Blender's Voronoi Texture (Smooth F1) baked the same way.

Usage: python bench/bench_osl.py [SIZE] [--files a,b,...] [--reps N] [--osl-dir DIR]
(--osl-dir: bake the shader of another folder, e.g. a copy of an earlier osl/, for a
before/after comparison on the same machine.)
Record the figures in docs/osl.md ("Speed").
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("size", nargs="?", type=int, default=1024)
    ap.add_argument("--files", default=None)
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--osl-dir", default=None)
    args = ap.parse_args(argv)

    import numpy as np
    try:
        import bpy  # noqa: F401
    except ImportError:
        print("bench_osl: bpy not available, skipped")
        return 0
    from addon.blender import osl_bake
    from addon.core import schema

    shared = Path(os.environ.get("PPTBF_SHARED", ROOT.parent / "shared")) / "reference"
    index = json.loads((shared / "oracle" / "index.json").read_text())
    entries = {e["category"] + "/" + e["name"]: e for e in index["files"]}
    keys = (args.files.split(",") if args.files
            else json.loads((shared / "bench.json").read_text())["files"])
    n = args.size
    mpx = n * n / 1e6
    print(f"OSL bake {n}x{n}, paper domain, project tables; Cycles CPU, "
          f"{os.cpu_count()} cores, {platform.machine()}")

    def best(fn):
        runs = []
        for _ in range(args.reps):
            c0 = _cpu()
            r = fn()
            runs.append((r["seconds"], _cpu() - c0))
        return min(runs)

    vor_small = best(lambda: osl_bake.bake_voronoi(8))
    vor = best(lambda: osl_bake.bake_voronoi(n))
    print(f"baseline Voronoi Smooth F1: {vor[0]:.2f} s ({mpx / vor[0]:.2f} Mpx/s), "
          f"cpu {vor[1]:.2f} s, fixed {vor_small[0]:.2f} s")
    print(f"{'file':64s} {'fixed s':>7s} {'bake s':>7s} {'Mpx/s':>6s} {'cpu s':>6s} "
          f"{'steady':>6s} {'x vor':>6s}")
    rates, steadies, ratios = [], [], []
    for key in keys:
        e = entries[key]
        params = {p.name: (int(math.trunc(float(np.float32(v)))) if p.is_integer
                           else float(np.float32(v)))
                  for p, v in zip(schema.PARAMS, e["params"])}
        small = best(lambda: osl_bake.bake_osl(params, 8, n, osl_dir=args.osl_dir))
        big = best(lambda: osl_bake.bake_osl(params, n, n, osl_dir=args.osl_dir))
        rate = mpx / big[0]
        steady = mpx / max(big[0] - small[0], 1e-9)
        ratio = big[0] / vor[0]
        rates.append(rate)
        steadies.append(steady)
        ratios.append(ratio)
        print(f"{key[:64]:64s} {small[0]:7.2f} {big[0]:7.2f} {rate:6.2f} {big[1]:6.2f} "
              f"{steady:6.2f} {ratio:6.2f}", flush=True)
    print(f"median: {statistics.median(rates):.2f} Mpx/s (bake operator wall time), "
          f"{statistics.median(steadies):.2f} Mpx/s without the fixed cost, "
          f"{statistics.median(ratios):.2f}x the Voronoi bake time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
