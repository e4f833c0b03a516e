# SPDX-License-Identifier: GPL-3.0-or-later
"""GLSL speed: the GLSL library (moderngl compute harness) next to the numpy reference.

Renders each of the 10 files of ``../shared/reference/bench.json`` at SIZE x SIZE
(default 1024) in the "paper" domain (zoom = SIZE / R, as the authors' kernel was
timed) with the authors' tables. In the same process, on the same machine, the
numpy reference (``evaluator.render(p, size, "paper", tables)``) is the baseline:
one GLSL warm-up render (includes the shader compile on first use), then per file
the median of 3 GLSL renders and NUMPY_RUNS numpy renders (default 1; numpy takes
a few seconds to ~30 s per file at 1024^2), interleaved. Prints Mpx/s of both
(wall clock), the ratio GLSL / numpy (wall clock, and per CPU-second: llvmpipe
uses every core, numpy one), and the authors' kernel figures recorded in
bench.json for this machine class (guide figures from another run: compare ratios
measured in one run where you can).

Usage: python bench/bench_glsl.py [SIZE] [--numpy-size N] [--numpy-runs N] [--no-numpy]
                                  [--files SUBSTR ...]
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from addon.core import evaluator, params_io, tables  # noqa: E402

SHARED = ROOT.parent / "shared" / "reference"


def _timed(fn, runs):
    """Median wall-clock and median CPU seconds (this process, all threads) of ``runs`` calls."""
    wall, cpu = [], []
    for _ in range(runs):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return float(np.median(wall)), float(np.median(cpu))


def _parse(argv):
    opts = {"size": 1024, "numpy_size": None, "numpy_runs": 1, "numpy": True, "files": []}
    if argv and argv[0].isdigit():
        opts["size"] = int(argv[0])
        argv = argv[1:]
    while argv:
        a = argv.pop(0)
        if a == "--numpy-size":
            opts["numpy_size"] = int(argv.pop(0))
        elif a == "--numpy-runs":
            opts["numpy_runs"] = max(1, int(argv.pop(0)))
        elif a == "--no-numpy":
            opts["numpy"] = False
        elif a == "--files":
            opts["files"] = argv
            argv = []
        else:
            raise SystemExit(f"bench_glsl: unknown argument {a!r}\n{__doc__}")
    if opts["numpy_size"] is None:
        opts["numpy_size"] = opts["size"]
    return opts


def main(argv) -> int:
    o = _parse(list(argv))
    size, nsize = o["size"], o["numpy_size"]
    try:
        from addon import gpu_harness
        info = gpu_harness.gl_info()
    except Exception as exc:  # noqa: BLE001 - no moderngl / no GL 4.3 context
        print(f"GLSL harness unavailable: {exc}")
        return 0
    bench = json.loads((SHARED / "bench.json").read_text())
    authors = {(r["file"], r["size"]): r["mpx_per_s"] for r in bench["authors_kernel_llvmpipe"]["results"]}
    tab = tables.load_tables(SHARED / "tables")
    mpx, nmpx = size * size / 1e6, nsize * nsize / 1e6
    print(f"GLSL library (compute harness) at {size}x{size}, paper domain, authors' tables; "
          f"median of 3 after a warm-up")
    if o["numpy"]:
        print(f"baseline: numpy reference (evaluator.render, paper domain) at {nsize}x{nsize}, "
              f"{o['numpy_runs']} run(s) per file, same process, interleaved")
    print(f"device: {info['GL_RENDERER']} / {info['GL_VERSION']}")
    print(f"{'file':58s} {'glsl':>7s} {'numpy':>7s} {'g/np':>6s} {'g/np cpu':>8s} "
          f"{'authors*':>8s} {'g/auth*':>7s}   (Mpx/s, wall clock)")
    rows = []
    for name in bench["files"]:
        if o["files"] and not any(s in name for s in o["files"]):
            continue
        p = params_io.read_paper(SHARED / "params" / f"{name}.txt")
        run = lambda: gpu_harness.render_glsl(p, size, domain="paper", tables=tab)  # noqa: E731
        run()
        gw, gc = _timed(run, 3)
        nw = nc = float("nan")
        if o["numpy"]:
            nw, nc = _timed(lambda: evaluator.render(p, nsize, "paper", tab), o["numpy_runs"])
        a = authors.get((name, size), float("nan"))
        g, n = mpx / gw, nmpx / nw
        gcpu, ncpu = mpx / gc, nmpx / nc
        rows.append((g, n, gcpu / ncpu, a))
        print(f"{name[:58]:58s} {g:7.3f} {n:7.3f} {g / n:6.2f} {gcpu / ncpu:8.2f} {a:8.3f} {g / a:7.2f}",
              flush=True)
    if rows:
        r = np.array(rows)
        print(f"median: glsl {np.median(r[:, 0]):.3f} Mpx/s, numpy {np.median(r[:, 1]):.3f} Mpx/s; "
              f"median ratio glsl/numpy {np.median(r[:, 0] / r[:, 1]):.2f} (wall), "
              f"{np.median(r[:, 2]):.2f} (per CPU-second); slowest glsl {r[:, 0].min():.3f} Mpx/s; "
              f"median glsl/authors* {np.median(r[:, 0] / r[:, 3]):.2f}")
        if nsize != size:
            print(f"(numpy at {nsize}x{nsize}, GLSL at {size}x{size}: Mpx/s compared across sizes)")
        print("* authors' kernel on llvmpipe, from bench.json (guide figures, another run)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
