# SPDX-License-Identifier: GPL-3.0-or-later
"""Render-time cost of the fallback previews: what a render that shows them (EEVEE, Cycles
without OSL) spends per PPTBF node before it starts, when the node's previews are stale.

Per preset and size (1024, 2048, 4096 by default): the seconds to render the two images
(``preview.render_preview``: PPTBF, Random and the six cell channels) and to write and pack
them (``preview.write_image``), on the GPU path (GLSL in Blender's gpu module) and with the
numpy reference. Baseline in the same process: the GPU render of PPTBF and Random alone
(the preview before the cell channels), so ``cells x`` is the cost of the new outputs.
numpy runs only up to ``--numpy-max`` (default 2048; 4096 takes minutes on a CPU).

Usage: python bench/bench_fallback.py [--sizes 1024,2048,4096] [--presets a,b] [--numpy-max N]
Record the figures in docs/benchmarks.md ("Fallback previews").
"""
from __future__ import annotations

import argparse
import os
import time

import blender_env

ROOT = blender_env.ROOT

blender_env.isolate_user()                # before bpy is imported
MODULE = blender_env.MODULE


def _timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1024,2048,4096")
    ap.add_argument("--presets", default="bricks,pebbles")
    ap.add_argument("--numpy-max", type=int, default=2048)
    args = ap.parse_args(argv)
    try:
        import bpy
    except ImportError:
        print("bench_fallback: bpy not available, skipped")
        return 0
    import importlib

    blender_env.enable_addon(bpy)
    pv = importlib.import_module(MODULE + ".addon.blender.preview")
    gg = importlib.import_module(MODULE + ".addon.blender.gpu_glsl")
    pio = importlib.import_module(MODULE + ".addon.core.params_io")
    schema = importlib.import_module(MODULE + ".addon.core.schema")

    mat = bpy.data.materials.new("bench")
    if mat.node_tree is None:
        mat.use_nodes = True
    node = mat.node_tree.nodes.new(pv.NODE_IDNAME)
    gg.ensure_context()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"fallback preview cost per node; GPU: {gg.backend_info()['renderer']}; "
          f"{os.cpu_count()} cores")
    print(f"{'preset':10s} {'size':>5s} {'gpu s':>7s} {'gpu plain s':>11s} {'cells x':>7s} "
          f"{'write s':>7s} {'numpy s':>8s} {'numpy/gpu':>9s}")
    for name in args.presets.split(","):
        params = pio.read_preset(str(ROOT / "presets" / f"{name}.json"))
        for p in schema.ALL_PARAMS:
            if p.kind == "enum":
                setattr(node, p.name, p.choice(int(params[p.name]))[1])
            else:
                node.inputs[p.label].default_value = params[p.name]
        spec = pv.preview_spec(pv.node_params(node))
        pv.render_preview(spec, 128, gpu=True)            # warm-up: shader compile
        for size in sizes:
            res, gpu_s = _timed(pv.render_preview, spec, size, gpu=True)
            ev = gg.BlenderGpuEvaluator(spec.params, spec.zoom)   # baseline: no cell channels
            _, plain_s = _timed(lambda: [ev.grid(size, j, min(size, j + 256), 0.5)
                                         for j in range(0, size, 256)])
            ev.close()
            _, write_s = _timed(pv.write_image, node, *res)
            np_s = None
            if size <= args.numpy_max:
                _, np_s = _timed(pv.render_preview, spec, size)
            np_txt = f"{np_s:8.2f} {np_s / gpu_s:9.1f}" if np_s else f"{'-':>8s} {'-':>9s}"
            print(f"{name:10s} {size:5d} {gpu_s:7.2f} {plain_s:11.2f} {gpu_s / plain_s:7.2f} "
                  f"{write_s:7.2f} {np_txt}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
