# SPDX-License-Identifier: GPL-3.0-or-later
"""Pictures for docs/user-guide.md, rendered headless with the bpy module.

    .venv/bin/python docs/screenshots.py [--size 512] [--samples 16] [--only NAME ...]

Writes into docs/images/user-guide/:

* ``material-cycles.png`` — a small scene using the "PPTBF Texture" node (bricks on a
  plane, cells on a sphere), rendered by Cycles with OSL (the exact PPTBF);
* ``material-eevee.png`` — the same scene in EEVEE (the node's preview image fallback);
* ``bake-outputs.png`` — the maps of one ``pptbf.bake`` run, side by side: PPTBF
  (value / max), Equalized, Mask, Anti-aliased Mask, Random.

The extension is installed for the run only (a symlink in a temporary Blender user
directory) and enabled; nothing of the user's Blender configuration is read or written.
Real screenshots of Blender's interface (the sidebar panel, the node editor) cannot be
made headless: the bpy module has no window system.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(REPO, "docs", "images", "user-guide")
MODULE = "bl_ext.user_default.pptbf"


def _isolate():
    """A throw-away Blender user directory with the extension linked in (before bpy)."""
    base = tempfile.mkdtemp(prefix="pptbf-screenshots-")
    for var, sub in (("BLENDER_USER_RESOURCES", "resources"), ("BLENDER_USER_CONFIG", "config"),
                     ("BLENDER_USER_SCRIPTS", "scripts"), ("BLENDER_USER_EXTENSIONS", "extensions"),
                     ("BLENDER_USER_DATAFILES", "datafiles")):
        os.makedirs(os.path.join(base, sub), exist_ok=True)
        os.environ[var] = os.path.join(base, sub)
    ext = os.path.join(base, "extensions", "user_default")
    os.makedirs(ext, exist_ok=True)
    os.symlink(REPO, os.path.join(ext, "pptbf"), target_is_directory=True)
    return base


def _enable(preview_resolution):
    import addon_utils
    import bpy

    def fail(ex):
        raise ex
    addon_utils.enable(MODULE, default_set=True, handle_error=fail)
    bpy.context.preferences.addons[MODULE].preferences.preview_resolution = str(preview_resolution)


def _reset(bpy):
    """An empty file, the extension enabled (factory settings disable it)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    _enable(preview_resolution=512)


def _material(bpy, name, preset, colour_a, colour_b, bump=0.6, roughness=(0.7, 0.45)):
    """Principled material: Mask mixes two colours, Equalized drives a bump."""
    mat = bpy.data.materials.new(name)
    tree = mat.node_tree
    nodes, links = tree.nodes, tree.links
    bsdf = nodes.get("Principled BSDF")
    node = nodes.new("ShaderNodePPTBFTexture")
    node.location = (-700, 200)
    tree.nodes.active = node
    bpy.ops.pptbf.preset_apply(material=name, preset=preset)
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = 'RGBA'
    mix.location = (-350, 300)
    mix.inputs["A"].default_value = colour_b
    mix.inputs["B"].default_value = colour_a
    links.new(node.outputs["Mask"], mix.inputs["Factor"])
    links.new(mix.outputs["Result"], bsdf.inputs["Base Color"])
    rough = nodes.new("ShaderNodeMapRange")
    rough.location = (-350, 0)
    rough.inputs["To Min"].default_value = roughness[1]
    rough.inputs["To Max"].default_value = roughness[0]
    links.new(node.outputs["Mask"], rough.inputs["Value"])
    links.new(rough.outputs["Result"], bsdf.inputs["Roughness"])
    bmp = nodes.new("ShaderNodeBump")
    bmp.location = (-350, -250)
    bmp.inputs["Strength"].default_value = bump
    bmp.inputs["Distance"].default_value = 0.02
    links.new(node.outputs["Equalized"], bmp.inputs["Height"])
    links.new(bmp.outputs["Normal"], bsdf.inputs["Normal"])
    return mat


def _scene(bpy, size):
    import math
    _reset(bpy)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_plane_add(size=4.0, location=(0, 0, 0))
    plane = bpy.context.active_object
    plane.data.materials.append(_material(bpy, "Bricks", "bricks", (0.42, 0.12, 0.07, 1),
                                          (0.55, 0.53, 0.5, 1)))
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.75, location=(0.55, -0.35, 0.75),
                                         segments=64, ring_count=32)
    sphere = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    sphere.data.materials.append(_material(bpy, "Cells", "cells", (0.85, 0.75, 0.45, 1),
                                           (0.08, 0.06, 0.05, 1), bump=0.4))
    cam = bpy.data.cameras.new("Camera")
    cam.lens = 40
    co = bpy.data.objects.new("Camera", cam)
    co.location = (3.6, -4.3, 3.3)
    co.rotation_euler = (math.radians(58), 0, math.radians(40))
    scene.collection.objects.link(co)
    scene.camera = co
    sun = bpy.data.lights.new("Sun", 'SUN')
    sun.energy = 3.0
    sun.angle = math.radians(8)
    so = bpy.data.objects.new("Sun", sun)
    so.rotation_euler = (math.radians(50), math.radians(10), math.radians(-30))
    scene.collection.objects.link(so)
    world = bpy.data.worlds.new("World")
    world.color = (0.35, 0.4, 0.5)
    scene.world = world
    r = scene.render
    r.resolution_x = r.resolution_y = size
    r.resolution_percentage = 100
    r.image_settings.file_format = 'PNG'
    r.image_settings.color_mode = 'RGB'
    r.image_settings.compression = 90
    scene.view_settings.view_transform = 'AgX' if 'AgX' in [
        i.identifier for i in scene.view_settings.bl_rna.properties["view_transform"].enum_items
    ] else 'Filmic'
    return scene


def render_cycles(bpy, size, samples):
    scene = _scene(bpy, size)
    scene.render.engine = 'CYCLES'
    cyc = scene.cycles
    cyc.device = 'CPU'
    cyc.shading_system = True          # OSL: the exact PPTBF
    cyc.samples = samples
    cyc.use_denoising = False
    cyc.max_bounces = 4
    path = os.path.join(OUT, "material-cycles.png")
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    return path


def render_eevee(bpy, size, samples):
    scene = _scene(bpy, size)
    engines = [e.identifier for e in scene.render.bl_rna.properties["engine"].enum_items]
    scene.render.engine = "BLENDER_EEVEE" if "BLENDER_EEVEE" in engines else "BLENDER_EEVEE_NEXT"
    scene.eevee.taa_render_samples = max(samples, 16)
    path = os.path.join(OUT, "material-eevee.png")
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)     # render_pre brings the preview images up
    return path


def bake_outputs(bpy, size):
    """One pptbf.bake run (EXR float), assembled into a strip with labels-free tiles."""
    import numpy as np
    _reset(bpy)
    mat = bpy.data.materials.new("Pebbles")
    node = mat.node_tree.nodes.new("ShaderNodePPTBFTexture")
    mat.node_tree.nodes.active = node
    bpy.ops.pptbf.preset_apply(material="Pebbles", preset="pebbles")
    tmp = tempfile.mkdtemp(prefix="pptbf-bake-")
    tile = max(64, size // 3)
    outputs = "pptbf,equalized,mask,mask_aa,random"
    bpy.ops.pptbf.bake(material="Pebbles", outputs=outputs, resolution=tile, directory=tmp,
                       file_format='EXR_FLOAT', bake_name="pebbles", load_images=False)
    import OpenImageIO as oiio        # (after the bake: Blender's bundled module, see bake.py)
    gap = 6
    labels = ["pptbf", "equalized", "mask", "mask_aa", "random"]
    strip = np.full((tile, len(labels) * tile + (len(labels) - 1) * gap), 0.5, np.float32)
    for k, lab in enumerate(labels):
        buf = oiio.ImageBuf(os.path.join(tmp, f"pebbles_{lab}.exr"))
        a = buf.get_pixels(oiio.FLOAT)[..., 0]
        if lab == "pptbf":
            a = a / max(float(np.nanmax(a)), 1e-30)
        strip[:, k * (tile + gap): k * (tile + gap) + tile] = np.clip(a, 0, 1)
    path = os.path.join(OUT, "bake-outputs.png")
    spec = oiio.ImageSpec(strip.shape[1], strip.shape[0], 1, oiio.UINT8)
    out = oiio.ImageOutput.create(path)
    out.open(path, spec)
    out.write_image(np.ascontiguousarray(np.round(strip * 255).astype(np.uint8)[..., None]))
    out.close()
    for f in os.listdir(tmp):
        os.remove(os.path.join(tmp, f))
    os.rmdir(tmp)
    return path


JOBS = {"cycles": render_cycles, "eevee": render_eevee, "bake": None}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=512, help="image size in pixels (512)")
    ap.add_argument("--samples", type=int, default=16, help="render samples (16)")
    ap.add_argument("--only", nargs="*", choices=tuple(JOBS), help="render only these")
    args = ap.parse_args(argv)
    _isolate()
    import bpy                                          # after the user directories are set
    if hasattr(bpy.utils, "expose_bundled_modules"):   # Blender's OpenImageIO (see bake.py)
        bpy.utils.expose_bundled_modules()
    os.makedirs(OUT, exist_ok=True)
    for name in args.only or JOBS:
        if name == "bake":
            path = bake_outputs(bpy, args.size)
        else:
            path = JOBS[name](bpy, args.size, args.samples)
        print(f"wrote {os.path.relpath(path, REPO)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
