# SPDX-License-Identifier: GPL-3.0-or-later
"""GLSL speed: Mpx/s of the GLSL library (moderngl compute harness) on the shared benchmark set.

Renders each of the 10 files of ``../shared/reference/bench.json`` at SIZE x SIZE
(default 1024) in the "paper" domain (zoom = SIZE / R, as the authors' kernel was
timed) with the authors' tables; one warm-up render (includes the shader compile
on first use), then the median of 3. Prints Mpx/s per file next to the authors'
kernel figures recorded in bench.json for this machine class (guide figures from
another run: compare ratios measured in one run where you can).

Usage: python bench/bench_glsl.py [SIZE] [--files SUBSTR ...]
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from addon.core import params_io, tables  # noqa: E402

SHARED = ROOT.parent / "shared" / "reference"


def _median_of(fn, runs=3):
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main(argv) -> int:
    size = 1024
    subs = []
    if argv and argv[0].isdigit():
        size = int(argv[0])
        argv = argv[1:]
    if argv and argv[0] == "--files":
        subs = argv[1:]
    try:
        from addon import gpu_harness
        info = gpu_harness.gl_info()
    except Exception as exc:  # noqa: BLE001 - no moderngl / no GL 4.3 context
        print(f"GLSL harness unavailable: {exc}")
        return 0
    bench = json.loads((SHARED / "bench.json").read_text())
    authors = {(r["file"], r["size"]): r["mpx_per_s"] for r in bench["authors_kernel_llvmpipe"]["results"]}
    tab = tables.load_tables(SHARED / "tables")
    mpx = size * size / 1e6
    print(f"GLSL library (compute harness) at {size}x{size}, paper domain, authors' tables; "
          f"median of 3 after a warm-up")
    print(f"device: {info['GL_RENDERER']} / {info['GL_VERSION']}")
    print(f"{'file':62s} {'glsl Mpx/s':>10s} {'authors*':>9s} {'ratio':>6s}")
    rows = []
    for name in bench["files"]:
        if subs and not any(s in name for s in subs):
            continue
        p = params_io.read_paper(SHARED / "params" / f"{name}.txt")
        run = lambda: gpu_harness.render_glsl(p, size, domain="paper", tables=tab)  # noqa: E731
        run()
        t = _median_of(run)
        a = authors.get((name, size), float("nan"))
        rows.append((name, mpx / t, a))
        print(f"{name[:62]:62s} {mpx / t:10.3f} {a:9.3f} {mpx / t / a:6.2f}", flush=True)
    if rows:
        r = np.array([(x[1], x[2]) for x in rows])
        print(f"median {np.median(r[:, 0]):.3f} Mpx/s (authors* {np.median(r[:, 1]):.3f}); "
              f"slowest {r[:, 0].min():.3f} Mpx/s; median ratio {np.median(r[:, 0] / r[:, 1]):.2f}")
        print("* authors' kernel on llvmpipe, from bench.json (guide figures, another run)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
