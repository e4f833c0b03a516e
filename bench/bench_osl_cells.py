# SPDX-License-Identifier: GPL-3.0-or-later
"""Cost of the OSL per-cell outputs (issue 12): render and bake time with them vs without.

For each file (default: shared/reference/bench.json), in ONE bpy process, interleaved and
best of --reps, the bake operator's wall time at SIZE^2 (project "uv" domain) of:

* ``plain``  the script node with only PPTBF and Random linked (what a node without the
  new outputs costs; Cycles' OSL optimiser drops the unconnected outputs' code);
* ``all``    one render with PPTBF, Random, CellID, CellPosition, CellUV and EdgeDistance
  all linked (summed by Math nodes into the three colour channels);
* ``base``   with --baseline-osl DIR: ``plain`` with the shader of DIR (e.g. the osl/ of an
  earlier commit: ``git archive HEAD osl | tar -x -C /tmp/base``), and whether its PPTBF
  and Random are the same bits as the current shader's;
* ``eval``   the bake engine's ``OslEvaluator.grid`` for the whole image, ``cells=False``
  vs ``cells=True`` (three bakes: docs/osl.md, "Per-cell outputs").

Usage: python bench/bench_osl_cells.py [SIZE] [--files a,b] [--reps N] [--baseline-osl DIR]
Record the ratios in docs/benchmarks.md ("Per-cell outputs").
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _all_outputs_builder(osl_bake, path, inputs, size):
    """Every output linked: R = PPTBF + CellID, G = Random + EdgeDistance,
    B = x + y of CellPosition + CellUV."""
    def build(nt, uv):
        s = osl_bake._script_node(nt, osl_bake._snap_uv(nt, uv, size), path, inputs)

        def add(a, b, vector=False):
            n = nt.nodes.new('ShaderNodeVectorMath' if vector else 'ShaderNodeMath')
            n.operation = 'ADD'
            nt.links.new(a, n.inputs[0])
            nt.links.new(b, n.inputs[1])
            return n.outputs[0]

        vec = add(s.outputs['CellPosition'], s.outputs['CellUV'], vector=True)
        sep = nt.nodes.new('ShaderNodeSeparateXYZ')
        nt.links.new(vec, sep.inputs[0])
        comb = nt.nodes.new('ShaderNodeCombineXYZ')
        nt.links.new(add(s.outputs['PPTBF'], s.outputs['CellID']), comb.inputs[0])
        nt.links.new(add(s.outputs['Random'], s.outputs['EdgeDistance']), comb.inputs[1])
        nt.links.new(add(sep.outputs['X'], sep.outputs['Y']), comb.inputs[2])
        return comb.outputs[0]
    return build


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("size", nargs="?", type=int, default=512)
    ap.add_argument("--files", default=None)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--baseline-osl", default=None)
    args = ap.parse_args(argv)

    import numpy as np
    try:
        import bpy  # noqa: F401
    except ImportError:
        print("bench_osl_cells: bpy not available, skipped")
        return 0
    from addon.blender import osl_bake
    from addon.core import evaluator, params_io

    shared = Path(os.environ.get("PPTBF_SHARED", ROOT.parent / "shared")) / "reference"
    keys = (args.files.split(",") if args.files
            else json.loads((shared / "bench.json").read_text())["files"])
    n = args.size
    print(f"OSL per-cell outputs, {n}x{n}, uv domain, Cycles CPU, {os.cpu_count()} cores, "
          f"best of {args.reps} (interleaved)")
    shader = os.path.join(osl_bake.OSL_DIR, osl_bake.SHADER_FILE)
    base = os.path.join(args.baseline_osl, osl_bake.SHADER_FILE) if args.baseline_osl else None
    print(f"{'file':52s} {'plain s':>7s} {'all s':>7s} {'all/pl':>6s}"
          + (f" {'base s':>7s} {'pl/base':>7s} {'same':>5s}" if base else "")
          + f" {'eval s':>7s} {'cells s':>7s} {'ratio':>6s}")
    r_all, r_base, r_eval = [], [], []
    for key in keys:
        params = params_io.read_params(str(shared / "params" / (key + ".txt")))
        zoom = evaluator.domain_zoom(params, n, "uv")
        inputs = {k: params[k] for k in osl_bake.PARAM_SOCKETS}
        inputs.update(domain_scale=osl_bake.domain_scale_for(zoom, params["resolution"]))
        jobs = {"plain": lambda: osl_bake.bake_script(shader, inputs, ("PPTBF", "Random"), n),
                "all": lambda: {"seconds": osl_bake._bake_material(
                    n, _all_outputs_builder(osl_bake, shader, inputs, n))[1]}}
        if base:
            jobs["base"] = lambda: osl_bake.bake_script(base, inputs, ("PPTBF", "Random"), n)
        for cells in (False, True):
            def run(cells=cells):
                with osl_bake.OslEvaluator(params, zoom, cells=cells) as ev:
                    t0 = time.perf_counter()
                    ev.grid(n, 0, n, 0.5)
                    return {"seconds": time.perf_counter() - t0}
            jobs[f"eval{int(cells)}"] = run
        best, cpu, last = {}, {}, {}
        for _ in range(args.reps):
            for name, fn in jobs.items():
                c0 = _cpu()
                r = fn()
                c = _cpu() - c0     # (includes the read-back and, for eval, the set-up)
                last[name] = r
                best[name] = min(best.get(name, np.inf), r["seconds"])
                cpu[name] = min(cpu.get(name, np.inf), c)
        ra = best["all"] / best["plain"]
        re = best["eval1"] / best["eval0"]
        r_all.append((ra, cpu["all"] / cpu["plain"]))
        r_eval.append(re)
        line = f"{key[:52]:52s} {best['plain']:7.2f} {best['all']:7.2f} {ra:6.2f}"
        if base:
            rb = best["plain"] / best["base"]
            r_base.append((rb, cpu["plain"] / cpu["base"]))
            same = all(np.array_equal(last["plain"][k].view(np.uint32), last["base"][k].view(np.uint32))
                       for k in ("PPTBF", "Random"))
            line += f" {best['base']:7.2f} {rb:7.3f} {str(same):>5s}"
        line += f" {best['eval0']:7.2f} {best['eval1']:7.2f} {re:6.2f}"
        line += "  cpu " + " ".join(f"{k} {v:.2f}" for k, v in cpu.items())
        print(line, flush=True)

    def med(rows, i):
        return statistics.median(r[i] for r in rows)
    out = (f"median: render all outputs / PPTBF+Random only {med(r_all, 0):.2f}x wall, "
           f"{med(r_all, 1):.2f}x cpu; bake engine cells / no cells "
           f"{statistics.median(r_eval):.2f}x wall")
    if base:
        out += (f"; PPTBF+Random only, this shader / baseline {med(r_base, 0):.3f}x wall, "
                f"{med(r_base, 1):.3f}x cpu")
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
