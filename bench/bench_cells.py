# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-cell outputs: what they cost in the numpy evaluator and in a bake.

Same process, interleaved, best of R repeats (CPU time: less sensitive to other load):

* ``evaluate(params, u, v, zoom)`` vs ``evaluate(..., cells=True)`` on a SIZE x SIZE grid of
  pixel centres, per preset;
* a bake of ``pptbf,random`` vs ``pptbf,random,cell_id,cell_position,cell_uv,edge_distance``
  (EXR float, in a temporary folder) at BAKE x BAKE.

Prints the times and the ratios with / without. Record them in docs/benchmarks.md
("Per-cell outputs").

Usage: python bench/bench_cells.py [--size 256] [--bake 512] [--repeats 3]
                                  [--presets tiles,bricks,cells,herringbone] [--backend numpy]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from addon.core import bake, evaluator, params_io          # noqa: E402
from addon.core.evaluators import grid_coords             # noqa: E402

CELLS = "cell_id,cell_position,cell_uv,edge_distance"


def _cpu(fn, repeats):
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def bench_evaluate(preset, size, repeats):
    p = params_io.read_preset(ROOT / "presets" / f"{preset}.json")
    u, v = grid_coords(size, 0, size, 0.5)
    zoom = evaluator.domain_zoom(p, size)
    plain = cells = float("inf")
    for _ in range(repeats):     # interleaved: a drift of the machine hits both alike
        plain = min(plain, _cpu(lambda: evaluator.evaluate(p, u, v, zoom), 1))
        cells = min(cells, _cpu(lambda: evaluator.evaluate(p, u, v, zoom, cells=True), 1))
    return plain, cells


def bench_bake(preset, size, repeats, backend):
    p = params_io.read_preset(ROOT / "presets" / f"{preset}.json")
    with tempfile.TemporaryDirectory() as out:
        def run(outputs):
            bake.bake(p, size, outputs, out, fmt="exr", backend=backend, name="b")
        plain = cells = float("inf")
        for _ in range(repeats):
            plain = min(plain, _cpu(lambda: run("pptbf,random"), 1))
            cells = min(cells, _cpu(lambda: run("pptbf,random," + CELLS), 1))
    return plain, cells


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--bake", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--presets", default="tiles,bricks,cells,herringbone")
    ap.add_argument("--backend", default="numpy", help="backend of the bake rows")
    args = ap.parse_args(argv)
    presets = [s.strip() for s in args.presets.split(",") if s.strip()]
    print(f"per-cell outputs, best of {args.repeats} (CPU s); {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, python {platform.python_version()}, numpy {np.__version__}")
    print(f"{'what':>32s} {'without':>9s} {'with':>9s} {'ratio':>7s}")
    ratios = []
    for name in presets:
        a, b = bench_evaluate(name, args.size, args.repeats)
        ratios.append(b / a)
        print(f"{f'evaluate {name} {args.size}²':>32s} {a:9.3f} {b:9.3f} {b / a:7.3f}", flush=True)
    a, b = bench_bake(presets[0], args.bake, args.repeats, args.backend)
    print(f"{f'bake {args.backend} {presets[0]} {args.bake}² exr':>32s} {a:9.3f} {b:9.3f} {b / a:7.3f}")
    print(f"evaluate ratio, geometric mean over {len(ratios)} presets: "
          f"{float(np.exp(np.mean(np.log(ratios)))):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
