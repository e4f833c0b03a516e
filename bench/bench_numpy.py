# SPDX-License-Identifier: GPL-3.0-or-later
"""numpy reference speed: Mpx/s at 512^2 on the shared benchmark set.

Baselines: the GLSL port on Mesa llvmpipe, timed in this process on the same
device (when moderngl/EGL is available), and the authors' kernel figures that
../shared/reference/bench.json records for this machine class (guide figures).
Usage: python bench/bench_numpy.py [SIZE]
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


def _best_of(fn, runs=3):
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main(size: int = 512) -> int:
    bench = json.loads((SHARED / "bench.json").read_text())
    authors = {(r["file"], r["size"]): r["mpx_per_s"] for r in bench["authors_kernel_llvmpipe"]["results"]}
    tab = tables.load_tables(SHARED / "tables")
    try:
        from addon import gpu_harness
        glsl = gpu_harness.render_glsl
        glsl(params_io.read_paper(SHARED / "params" / f"{bench['files'][0]}.txt"), 64, tables=tab)
    except Exception as exc:  # no EGL/moderngl: report numpy alone
        print(f"(GLSL baseline unavailable: {exc})")
        glsl = None
    mpx = size * size / 1e6
    print(f"numpy reference at {size}x{size} (median of 3), authors' tables")
    print(f"{'file':58s} {'numpy':>8s} {'glsl':>8s} {'np/glsl':>8s} {'authors':>8s} {'np/auth':>8s}")
    rows = []
    for name in bench["files"]:
        p = params_io.read_paper(SHARED / "params" / f"{name}.txt")
        t_np = _best_of(lambda: evaluator.render(p, size, "uv", tab))
        t_gl = _best_of(lambda: glsl(p, size, tables=tab)) if glsl else float("nan")
        a = authors.get((name, size), float("nan"))
        rows.append((name, mpx / t_np, mpx / t_gl, a))
        print(f"{name[:58]:58s} {mpx / t_np:8.3f} {mpx / t_gl:8.3f} {t_gl / t_np:8.2f} {a:8.3f} {mpx / t_np / a:8.2f}",
              flush=True)
    med = np.median([r[1] for r in rows])
    print(f"median numpy {med:.3f} Mpx/s; slowest {min(r[1] for r in rows):.3f} Mpx/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 512))
