# SPDX-License-Identifier: GPL-3.0-or-later
"""The panel's Bake on the GPU against the numpy worker thread (issue 9), in one bpy process.

The same bake -- the node of a project preset, 1024² mask + random, PNG 16-bit, the panel's
settings (``scene.pptbf_bake``) through ``build_request`` -- on both paths of the modal
``pptbf.bake`` operator, with Blender's event loop played by this script:

* ``gpu``:   ``GpuBakeJob`` (``iter_bake`` with Blender's GLSL evaluator, main thread), one
  ``step(TICK_BUDGET_S)`` per timer tick and the operator's timer step slept in between;
* ``numpy``: ``BakeJob`` in its worker thread, polled every ``POLL_TIMER_S`` as the timer does.

Time = from the start of the job to the tick that sees it done. Per preset a warm-up bake
of 64² on the GPU first (compiles the shader's specialisation; printed, not counted).
Background mode gets its GPU context from one Workbench render first.

Usage: python bench/bench_panel_bake.py [SIZE] [--presets a,b,...] [--runs N]
Record the figures in docs/benchmarks.md ("Bake: the panel's Bake on the GPU").
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import blender_env

ROOT = blender_env.ROOT

blender_env.isolate_user()                # before bpy is imported
MODULE = blender_env.MODULE
DEFAULT_PRESETS = "cells,bricks,hexagons,pebbles"


def _setup(bpy):
    blender_env.enable_addon(bpy)


def _gpu_bake(B, req):
    """The modal operator's GPU path: (seconds, ticks, longest tick, backend)."""
    t0 = time.perf_counter()
    job = B.new_job(req).start()
    worst = 0.0
    while not job.done:
        a = time.perf_counter()
        job.step(B.TICK_BUDGET_S)
        worst = max(worst, time.perf_counter() - a)
        if not job.done:
            time.sleep(B.GPU_TIMER_S)
    seconds = time.perf_counter() - t0
    _check(job, "glsl")
    return seconds, job.ticks, worst


def _numpy_bake(B, req):
    """The modal operator's worker path, polled at the timer's step: seconds."""
    t0 = time.perf_counter()
    job = B.BakeJob(req).start()
    while not job.done:
        time.sleep(B.POLL_TIMER_S)
    seconds = time.perf_counter() - t0
    _check(job, "numpy")
    return seconds


def _check(job, backend):
    if job.result is None or job.result.backend != backend:
        raise SystemExit(f"bench_panel_bake: the {backend} bake failed: "
                         f"{job.error or getattr(job, 'gpu_error', None) or 'cancelled'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("size", nargs="?", type=int, default=1024)
    ap.add_argument("--presets", default=DEFAULT_PRESETS)
    ap.add_argument("--runs", type=int, default=1, help="runs per path (median)")
    args = ap.parse_args(argv)
    try:
        import bpy
    except ImportError:
        print("bench_panel_bake: bpy not available, skipped")
        return 0
    import importlib
    _setup(bpy)
    B = importlib.import_module(MODULE + ".addon.blender.operators.bake")
    P = importlib.import_module(MODULE + ".addon.blender.params")
    gg = importlib.import_module(MODULE + ".addon.blender.gpu_glsl")
    gg.ensure_context()
    if B.gpu_backend() is None:
        print("bench_panel_bake: Blender's GPU module cannot bake here, skipped")
        return 0

    mat = bpy.data.materials.new("bench")
    if mat.node_tree is None:
        mat.use_nodes = True
    node = mat.node_tree.nodes.new("ShaderNodePPTBFTexture")
    mat.node_tree.nodes.active = node
    s = bpy.context.scene.pptbf_bake
    s.use_mask, s.use_random, s.file_format = True, True, 'PNG_16'
    out = tempfile.mkdtemp(prefix="pptbf_bench_bake_")
    s.directory = out

    def request(size, name):
        s.resolution, s.bake_name = size, name
        return B.build_request(s, P.find_node(bpy.context, material="bench"))

    print(f"panel bake {args.size}x{args.size} mask + random PNG 16 (operator paths, simulated "
          f"event loop); GPU: {gg.backend_info()['renderer']}; {os.cpu_count()} cores")
    print(f"{'preset':12s} {'compile s':>9s} {'gpu s':>7s} {'ticks':>5s} {'tick s':>6s} "
          f"{'numpy s':>7s} {'numpy/gpu':>9s}")
    ratios = []
    for preset in args.presets.split(","):
        bpy.ops.pptbf.preset_apply(material="bench", preset=preset)
        t0 = time.perf_counter()
        _gpu_bake(B, request(64, "warmup"))
        compile_s = time.perf_counter() - t0
        gpu, cpu = [], []
        for _ in range(args.runs):          # interleaved: the load moves both alike
            gpu.append(_gpu_bake(B, request(args.size, preset)))
            cpu.append(_numpy_bake(B, request(args.size, preset)))
        g = statistics.median(x[0] for x in gpu)
        c = statistics.median(cpu)
        ratios.append(c / g)
        print(f"{preset:12s} {compile_s:9.2f} {g:7.2f} {gpu[0][1]:5d} "
              f"{max(x[2] for x in gpu):6.3f} {c:7.2f} {c / g:9.2f}", flush=True)
    print(f"median numpy worker / GPU: {statistics.median(ratios):.2f}x "
          f"(min {min(ratios):.2f}x) over {len(ratios)} presets")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
