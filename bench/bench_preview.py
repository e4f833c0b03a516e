# SPDX-License-Identifier: GPL-3.0-or-later
"""Refresh latency of the PPTBF Texture node's preview image in the UI path.

The add-on's refresh runs as in the UI (``preview.simulate_ui``: debounced timer, GPU bands
in timer ticks; this script plays Blender's event loop: call the timer, sleep what it asks).
For each file of shared/reference/bench.json: the node takes the file's parameters once
(warm-up: compiles the shader's specialisation), then a slightly different rotation; that
second change is timed, from the parameter change to

* ``quick``: the 128² quick preview applied (includes the 0.15 s debounce),
* ``full``:  the full-resolution preview applied (default 1024²),

and the longest timer tick (how long the UI is held at once). Baseline in the same process:
the same with the preference "CPU (numpy)" (numpy in a worker thread). Background mode gets
its GPU context from one Workbench render first.

Usage: python bench/bench_preview.py [SIZE] [--files a,b,...]
Record the figures in docs/benchmarks.md ("Preview refresh").
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import blender_env

ROOT = blender_env.ROOT

blender_env.isolate_user()                # before bpy is imported
MODULE = blender_env.MODULE


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("size", nargs="?", type=int, default=1024)
    ap.add_argument("--files", default=None)
    args = ap.parse_args(argv)
    try:
        import bpy
    except ImportError:
        print("bench_preview: bpy not available, skipped")
        return 0
    import importlib

    blender_env.enable_addon(bpy)
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.preview_resolution = str(args.size)
    pv = importlib.import_module(MODULE + ".addon.blender.preview")
    gg = importlib.import_module(MODULE + ".addon.blender.gpu_glsl")
    pio = importlib.import_module(MODULE + ".addon.core.params_io")
    schema = importlib.import_module(MODULE + ".addon.core.schema")

    shared = Path(os.environ.get("PPTBF_SHARED", ROOT.parent / "shared")) / "reference"
    keys = (args.files.split(",") if args.files
            else json.loads((shared / "bench.json").read_text())["files"])

    mat = bpy.data.materials.new("bench")
    if mat.node_tree is None:
        mat.use_nodes = True
    node = mat.node_tree.nodes.new(pv.NODE_IDNAME)
    gg.ensure_context()
    pv.flush(full=False)
    pv.simulate_ui(True)

    def set_params(params):
        for p in schema.ALL_PARAMS:
            if p.kind == "enum":
                setattr(node, p.name, p.choice(int(params[p.name]))[1])
            else:
                node.inputs[p.label].default_value = params[p.name]
        bpy.context.view_layer.update()     # depsgraph_update_post: the add-on's handler

    def refresh(params):
        t0 = time.perf_counter()
        set_params(params)
        quick = full = None
        worst = 0.0
        while pv.pending():
            a = time.perf_counter()
            delay = pv.tick()
            worst = max(worst, time.perf_counter() - a)
            now = time.perf_counter() - t0
            sig = node.preview_signature
            if quick is None and sig.endswith("|128"):
                quick = now
            if sig.endswith(f"|{args.size}"):
                full = now
            if delay is None:
                break
            time.sleep(min(delay, 0.05))
        return quick, full, worst

    print(f"preview refresh {args.size}x{args.size} (UI path, simulated event loop); "
          f"GPU: {gg.backend_info()['renderer']}; {os.cpu_count()} cores")
    print(f"{'file':56s} {'gpu quick':>9s} {'gpu full':>8s} {'tick':>5s} "
          f"{'cpu quick':>9s} {'cpu full':>8s} {'tick':>5s} {'x':>5s}")
    ratios, fulls = [], []
    for key in keys:
        params = pio.read_paper(str(shared / "params" / f"{key}.txt"))
        other = dict(params, rotation=params["rotation"] + 0.01)
        row = []
        for backend in ("AUTO", "NUMPY"):
            prefs.preview_backend = backend
            refresh(params)                   # warm-up (shader compile, caches)
            row.append(refresh(other))
        (gq, gf, gt), (cq, cf, ct) = row
        ratios.append(cf / gf)
        fulls.append(gf)
        print(f"{key[:56]:56s} {gq:9.2f} {gf:8.2f} {gt:5.2f} {cq:9.2f} {cf:8.2f} {ct:5.2f} "
              f"{cf / gf:5.1f}", flush=True)
    print(f"median: GPU full preview {statistics.median(fulls):.2f} s after the change, "
          f"{statistics.median(ratios):.1f}x faster than the numpy worker")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
