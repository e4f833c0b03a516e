# SPDX-License-Identifier: GPL-3.0-or-later
"""EEVEE render time with the node group's jump-aware PPTBF filter against the plain
bilinear, in one bpy process (issue 11).

A row of planes (one per preset, 128 x 128 pixels each, UV x1, orthographic camera, 1
sample, no pixel filter), Emission = PPTBF of each plane's node, 1024² previews rendered on
the GPU path. Then, for ``--rounds`` rounds, every node's group is wired:

* ``jump``: as shipped -- PPTBF from the taps on the nearest texel's side of a jump
  (Separate Color, Compare, Multiply per tap; ``node_tree._pptbf_mix``);
* ``bilinear``: PPTBF from mix(mix(c00, c10, f.x), mix(c01, c11, f.x), f.y) of the same
  four Closest taps (the group before the jump filter),

and rendered twice: after the rewire (EEVEE compiles the changed shaders) and again
(compiled: the lookups' own cost). Also printed: the fraction of pebbles pixels on which
the two wirings differ by more than 2 % of the maximum (the filter's effect).

Usage: python bench/bench_filter.py [--presets a,b] [--rounds N]
Record the figures in docs/benchmarks.md ("EEVEE render with the group's own filter").
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

import blender_env

ROOT = blender_env.ROOT
blender_env.isolate_user()                # before bpy is imported
MODULE = blender_env.MODULE
N = 128


def _scene(bpy, H, names, node_idname):
    """One plane per preset in a row (its own material: Emission = PPTBF of its node), an
    orthographic camera framing them, EEVEE point-sampled, Raw view; the nodes."""
    scene = bpy.context.scene
    nodes = []
    for k, name in enumerate(names):
        me = H.plane(name)
        for v in me.vertices:
            v.co.x += 2 * k
        scene.collection.objects.link(bpy.data.objects.new(name, me))
        mat, tree, emit = H.emission_material(name)
        me.materials.append(mat)
        node = tree.nodes.new(node_idname)
        tree.links.new(node.outputs["PPTBF"], emit.inputs["Color"])
        nodes.append(node)
    H.ortho_camera(scene, 2.0 * len(names), (len(names) - 1, 0, 5))
    H.eevee_point_sampled(scene)
    H.raw_view(scene)
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = N * len(names), N, 100
    bpy.context.preferences.system.anisotropic_filter = "FILTER_0"
    return scene, nodes


def _bilinear(tree):
    """The plain bilinear of the four taps' Color (created once per group); its socket."""
    out = tree.nodes.get("Bench Bilinear")
    if out is not None:
        return tree.nodes["Bench Bilinear Channels"].outputs[0]
    w = tree.nodes["Preview Weights"].outputs
    taps = {(dx, dy): tree.nodes["Preview" if (dx, dy) == (0, 0) else f"Preview {dx}{dy}"]
            for dx in (0, 1) for dy in (0, 1)}
    rows = []
    for dy in (0, 1):
        m = _mix(tree, f"Bench Bilinear Row {dy}")
        tree.links.new(taps[(0, dy)].outputs["Color"], _sock(m.inputs, "A_Color"))
        tree.links.new(taps[(1, dy)].outputs["Color"], _sock(m.inputs, "B_Color"))
        tree.links.new(w[0], _sock(m.inputs, "Factor_Float"))
        rows.append(_sock(m.outputs, "Result_Color"))
    m = _mix(tree, "Bench Bilinear")
    tree.links.new(rows[0], _sock(m.inputs, "A_Color"))
    tree.links.new(rows[1], _sock(m.inputs, "B_Color"))
    tree.links.new(w[1], _sock(m.inputs, "Factor_Float"))
    sep = tree.nodes.new("ShaderNodeSeparateColor")
    sep.name = "Bench Bilinear Channels"
    tree.links.new(_sock(m.outputs, "Result_Color"), sep.inputs[0])
    return sep.outputs[0]


def _sock(sockets, identifier):
    return next(x for x in sockets if x.identifier == identifier)


def _mix(tree, name):
    m = tree.nodes.new("ShaderNodeMix")
    m.name, m.data_type, m.clamp_factor = name, 'RGBA', False
    return m


def _wire(nodes, kind):
    for node in nodes:
        tree = node.node_tree
        src = (_sock(tree.nodes["Preview PPTBF"].outputs, "Result_Float") if kind == "jump"
               else _bilinear(tree))
        tree.links.new(src, _sock(tree.nodes["Mix PPTBF"].inputs, "A_Float"))


def _render(bpy, scene, path):
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    seconds = time.perf_counter() - t0
    bpy.data.images["Render Result"].save_render(path, scene=scene)
    return seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", default="bricks,cells,hexagons,pebbles")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    try:
        import bpy
    except ImportError:
        print("bench_filter: bpy not available, skipped")
        return 0
    import importlib
    import numpy as np

    blender_env.enable_addon(bpy)
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.preview_resolution = "1024"
    pv = importlib.import_module(MODULE + ".addon.blender.preview")
    gg = importlib.import_module(MODULE + ".addon.blender.gpu_glsl")
    pio = importlib.import_module(MODULE + ".addon.blender.params")
    io = importlib.import_module(MODULE + ".addon.core.params_io")
    names = args.presets.split(",")
    gg.ensure_context()
    sys.path.insert(0, str(ROOT / "tests"))
    import node_helpers as H        # the tests' scene set-up (needs bpy)
    scene, nodes = _scene(bpy, H, names, pv.NODE_IDNAME)
    for name, node in zip(names, nodes):
        pio.apply_params(node, io.read_preset(str(ROOT / "presets" / f"{name}.json")))
    pv.flush(full=True, size=1024)
    out = tempfile.mkdtemp(prefix="pptbf_bench_filter_")
    times = {"jump": ([], []), "bilinear": ([], [])}
    images = {}
    print(f"EEVEE, {len(names)} planes of {N}², 1024² previews; GPU: "
          f"{gg.backend_info()['renderer']}; {os.cpu_count()} cores")
    for r in range(args.rounds):
        for kind in ("bilinear", "jump"):
            _wire(nodes, kind)
            path = os.path.join(out, f"{kind}.exr")
            first, again = _render(bpy, scene, path), _render(bpy, scene, path)
            times[kind][0].append(first)
            times[kind][1].append(again)
            img = bpy.data.images.load(path)
            images[kind] = np.array(img.pixels[:], np.float32).reshape(N, N * len(names), 4)
            bpy.data.images.remove(img)
            print(f"round {r} {kind:9s} after rewire {first:6.2f} s  again {again:6.2f} s",
                  flush=True)
    med = {k: (statistics.median(v[0]), statistics.median(v[1])) for k, v in times.items()}
    print(f"median after rewire: jump {med['jump'][0]:.2f} s, bilinear {med['bilinear'][0]:.2f} s,"
          f" ratio {med['jump'][0] / med['bilinear'][0]:.3f}")
    print(f"median again:        jump {med['jump'][1]:.2f} s, bilinear {med['bilinear'][1]:.2f} s,"
          f" ratio {med['jump'][1] / med['bilinear'][1]:.3f}")
    for k, name in enumerate(names):
        a, b = (images[kind][:, k * N:(k + 1) * N, 0] for kind in ("jump", "bilinear"))
        tol = 0.02 * max(float(b.max()), 1e-30)
        print(f"{name}: pixels where the filters differ by > 2 %: {float(np.mean(np.abs(a - b) > tol)):.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
