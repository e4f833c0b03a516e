# SPDX-License-Identifier: GPL-3.0-or-later
"""Cost of the GLSL per-cell outputs: the ``PPTBF_CELLS`` build against the plain build.

For each file, ``gpu_harness.HarnessEvaluator(p, zoom)`` and ``HarnessEvaluator(p, zoom,
cells=True)`` (two programs of the same specialisation) render the same SIZE x SIZE grid
("uv" domain, pixel centres, project tables) in one process: one warm-up each (the compile),
then RUNS renders of each, interleaved. Prints the min wall-clock and min CPU seconds (this
process, all llvmpipe threads) of both and the ratio cells / plain, per file and the median.
The plain build's images are checked bitwise against the cells build's value and random.

--periodic: both builds in the periodic mode (``periodic.tileable``, the node's Tileable).

Usage: python bench/bench_glsl_cells.py [SIZE] [--runs N] [--periodic] [--files SUBSTR ...]
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from addon import gpu_harness  # noqa: E402
from addon.core import params_io, periodic  # noqa: E402
from addon.core.glsl_params import zoom_for  # noqa: E402

PARAMS = ROOT.parent / "shared" / "reference" / "params"
FILES = ("cells/111357_seg_scrop", "tilings/wicker_seg_scrop",
         "tilings/TexturesCom_FloorsVarious0030_S_seg_scrop")


def _parse(argv):
    opts = {"size": 512, "runs": 3, "files": [], "periodic": False}
    if argv and argv[0].isdigit():
        opts["size"] = int(argv.pop(0))
    while argv:
        a = argv.pop(0)
        if a == "--runs":
            opts["runs"] = max(1, int(argv.pop(0)))
        elif a == "--periodic":
            opts["periodic"] = True
        elif a == "--files":
            while argv and not argv[0].startswith("--"):
                opts["files"].append(argv.pop(0))
        else:
            raise SystemExit(f"bench_glsl_cells: unknown argument {a!r}")
    return opts


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def bench_file(name, size, runs, periodic_mode=False):
    p = params_io.read_paper(str(PARAMS / (name + ".txt")))
    z = zoom_for(p, size, "uv")
    per = None
    if periodic_mode:
        p, z, per, _moved = periodic.tileable(p, z)
    evs = {"plain": gpu_harness.HarnessEvaluator(p, z, period=per),
           "cells": gpu_harness.HarnessEvaluator(p, z, period=per, cells=True)}
    render = {k: (lambda ev=ev: ev.grid(size, 0, size, 0.5)) for k, ev in evs.items()}
    first = {k: fn() for k, fn in render.items()}    # warm-up: compiles
    same = all(np.array_equal(first["plain"][i], first["cells"][i]) for i in (0, 1))
    wall = {k: [] for k in render}
    cpu = {k: [] for k in render}
    for _ in range(runs):
        for k, fn in render.items():
            _out, w, c = _timed(fn)
            wall[k].append(w)
            cpu[k].append(c)
    return {k: (min(wall[k]), min(cpu[k])) for k in render}, same


def main(argv):
    opts = _parse(list(argv))
    files = [f for f in FILES if not opts["files"] or any(s in f for s in opts["files"])]
    print(f"GLSL harness, {gpu_harness.gl_info()['GL_RENDERER']}; {opts['size']}^2 'uv' grid, "
          f"offset 0.5, min of {opts['runs']} interleaved runs"
          + (", periodic mode" if opts["periodic"] else ""))
    print(f"{'file':50s} {'plain s':>8s} {'cells s':>8s} {'wall x':>7s} {'cpu x':>7s} bitwise")
    ratios = []
    for f in files:
        t, same = bench_file(f, opts["size"], opts["runs"], opts["periodic"])
        rw = t["cells"][0] / t["plain"][0]
        rc = t["cells"][1] / t["plain"][1]
        ratios.append((rw, rc))
        print(f"{f:50s} {t['plain'][0]:8.3f} {t['cells'][0]:8.3f} {rw:7.2f} {rc:7.2f} {same}")
    if ratios:
        med = np.median(np.array(ratios), axis=0)
        print(f"{'median':50s} {'':8s} {'':8s} {med[0]:7.2f} {med[1]:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
