# SPDX-License-Identifier: GPL-3.0-or-later
"""Previews that travel (issue 11), in one fresh bpy process (background mode, numpy previews):

* the preference's Auto resolution follows the render size (``preferences.auto_resolution``:
  next power of two >= the larger rendered dimension, clamped to [1024, 4096]);
* a file built and saved by a script (``bpy.ops.wm.save_as_mainfile``) carries full-resolution
  previews -- both images, the values of the numpy reference (with the cell channels) --
  never the 128² sample it had before the save;
* a render of scene A prepares only the nodes A uses (material slots, world, lights,
  nested node groups; ``preview.render_counts``), not the one used only in scene B, nor an
  unused one; a second render re-renders nothing; a render of B then prepares B's node;
* a Noise -> Jitter link prints the one-line warning in a render that shows the preview,
  not in Cycles with OSL; also when render_pre runs outside the main thread (a UI render),
  where nothing is rendered.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import result_json, run_python

pytestmark = [pytest.mark.blender]

TESTS_DIR = Path(__file__).resolve().parent
WARNING = ("PPTBF: Material A/PPTBF Texture: linked Jitter -- evaluated only by Cycles with OSL; "
           "this render uses their unlinked values")


def _code(repo_root, blend):
    return f"""
import json, sys
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
H.enable({str(repo_root)!r}, preview_resolution=256)
pv = H.sub("addon.blender.preview"); prefs_mod = H.sub("addon.blender.preferences")
pio = H.sub("addon.core.params_io")
prefs = bpy.context.preferences.addons[H.MODULE].preferences
PEBBLES = pio.read_preset({str(repo_root / "presets" / "pebbles.json")!r})
res = {{}}

# --- Auto resolution: a pure function of the render size, and the preference using it
cases = [(1920, 1080, 100), (1920, 1080, 50), (1024, 768, 100), (1025, 10, 100),
         (3000, 2000, 100), (8000, 100, 100), (64, 64, 100), (4096, 4096, 200)]
res["auto"] = [prefs_mod.auto_resolution(*c) for c in cases]
sc = bpy.context.scene
sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 3000, 2000, 100
prefs.preview_resolution = "AUTO"
res["pref_auto"] = prefs_mod.preview_resolution(sc)
sc.render.resolution_percentage = 50
res["pref_auto_half"] = prefs_mod.preview_resolution(sc)
prefs.preview_resolution = "4096"
res["pref_4096"] = prefs_mod.preview_resolution(sc)
prefs.preview_resolution = "256"

def new_tree(kind, name):
    idb = getattr(bpy.data, kind).new(name) if kind != "lights" else bpy.data.lights.new(name, "POINT")
    if idb.node_tree is None:
        idb.use_nodes = True
    for n in list(idb.node_tree.nodes):
        idb.node_tree.nodes.remove(n)
    return idb

def pptbf(tree):
    node = tree.nodes.new(H.NODE)
    H.set_params(node, PEBBLES)
    return node

def camera(scene):
    cam = bpy.data.objects.new(scene.name + " cam", bpy.data.cameras.new(scene.name + " cam"))
    cam.location = (0, 0, 5)
    scene.collection.objects.link(cam)
    scene.camera = cam

def cycles(scene, osl):
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.shading_system = osl
    scene.cycles.samples = 1
    scene.render.resolution_x = scene.render.resolution_y = 8
    scene.render.resolution_percentage = 100

def images(node):
    nt = H.sub("addon.blender.node_tree")
    return nt.inner_image(node.node_tree), nt.inner_cells_image(node.node_tree)

# --- a script-built file saved in background carries full-size previews
mat = new_tree("materials", "Material A")
mat.use_fake_user = True            # (no object yet: kept in the file)
na = pptbf(mat.node_tree)
pv.flush(full=False)
res["before_save"] = [list(i.size) for i in images(na)]
blend = {str(blend)!r}
bpy.ops.wm.save_as_mainfile(filepath=blend)
res["after_save"] = [list(i.size) for i in images(na)]
bpy.ops.wm.open_mainfile(filepath=blend)
mat = bpy.data.materials["Material A"]       # (the file's data was replaced)
na = mat.node_tree.nodes["PPTBF Texture"]
prev, cimg = images(na)
res["reopened"] = dict(sizes=[list(prev.size), list(cimg.size)],
                       packed=[prev.packed_file is not None, cimg.packed_file is not None],
                       signature=na.preview_signature.rsplit("|", 1)[1])
v, r, c = pv.numpy_preview(pv.node_params(na), 256, cells=True)
P, C = H.image_pixels(prev), H.image_pixels(cimg)
ch = {{n: k for k, n in enumerate(H.sub("addon.core.evaluators").CELL_CHANNELS)}}
res["reopened"]["equal"] = dict(
    pptbf=bool(np.array_equal(P[..., 0], v)), random=bool(np.array_equal(C[..., 0], r)),
    cell_id=bool(np.array_equal(C[..., 1], c[ch["cell_id"]])),
    cell_position=bool(np.array_equal(C[..., 2], c[ch["cell_position_x"]])
                       and np.array_equal(C[..., 3], c[ch["cell_position_y"]])),
    cell_uv=bool(np.array_equal(P[..., 1], c[ch["cell_uv_x"]])
                 and np.array_equal(P[..., 2], c[ch["cell_uv_y"]])),
    edge_distance=bool(np.array_equal(P[..., 3], c[ch["edge_distance"]])))

# --- render scope: scene A uses Material A (Noise -> Jitter), its world and a light;
# scene B a node inside a node group; one node nobody uses
scene_a = bpy.context.scene
scene_a.name = "A"
scene_b = bpy.data.scenes.new("B")
ta = na.node_tree.name
na.inputs["Rotation"].default_value += 0.01      # stale again: the render must update it
noise = mat.node_tree.nodes.new("ShaderNodeTexNoise")
mat.node_tree.links.new(noise.outputs["Fac"], na.inputs["Jitter"])
ob = bpy.data.objects.new("plane A", H.plane("plane A"))
ob.data.materials.append(mat)
scene_a.collection.objects.link(ob)
world = new_tree("worlds", "World A")
nw = pptbf(world.node_tree)
scene_a.world = world
light = new_tree("lights", "Light A")
nl = pptbf(light.node_tree)
scene_a.collection.objects.link(bpy.data.objects.new("light A", light))
group = bpy.data.node_groups.new("Group B", "ShaderNodeTree")
ng = pptbf(group)
mat_b = new_tree("materials", "Material B")
gnode = mat_b.node_tree.nodes.new("ShaderNodeGroup")
gnode.node_tree = group
ob_b = bpy.data.objects.new("plane B", H.plane("plane B"))
ob_b.data.materials.append(mat_b)
scene_b.collection.objects.link(ob_b)
unused = new_tree("materials", "Unused")
unused.use_fake_user = True
nx = pptbf(unused.node_tree)
for s in (scene_a, scene_b):
    camera(s)
    cycles(s, osl=False)
pv.flush(full=False)
names = dict(a=ta, world=nw.node_tree.name, light=nl.node_tree.name, group=ng.node_tree.name,
             unused=nx.node_tree.name)
res["used_a"] = sorted(p for p, _n in H.sub("addon.blender.scene_nodes").used_nodes(scene_a, H.NODE))
res["used_b"] = sorted(p for p, _n in H.sub("addon.blender.scene_nodes").used_nodes(scene_b, H.NODE))

def full_counts():
    return {{k: pv.render_counts.get("full:" + t, 0) for k, t in names.items()}}

def render(scene):
    before = full_counts()
    print("RENDER " + scene.name, flush=True)
    bpy.ops.render.render(write_still=False, scene=scene.name)
    print("RENDERED " + scene.name, flush=True)
    after = full_counts()
    return {{k: after[k] - before[k] for k in after}}

res["render_a"] = render(scene_a)
res["sizes_after_a"] = {{k: images(n)[0].size[0] for k, n in
                         dict(a=na, world=nw, light=nl, group=ng, unused=nx).items()}}
res["render_a_again"] = render(scene_a)
res["render_b"] = render(scene_b)
cycles(scene_a, osl=True)
res["render_a_osl"] = render(scene_a)
# a UI (F12) render calls render_pre in its own thread: the warning only, nothing rendered
import threading
cycles(scene_a, osl=False)
na.preview_signature = ""           # stale: a main-thread render_pre would render it
before = dict(pv.render_counts)
print("RENDER thread", flush=True)
th = threading.Thread(target=pv._on_render_pre, args=(scene_a,))
th.start()
th.join()
print("RENDERED thread", flush=True)
res["thread_counts_same"] = dict(pv.render_counts) == before
res["thread_signature"] = na.preview_signature
print("RESULT " + json.dumps(res))
"""


def _blocks(stdout):
    """The lines printed between the RENDER and RENDERED markers of each render."""
    out, cur = [], None
    for line in stdout.splitlines():
        if line.startswith("RENDER "):
            cur = []
        elif line.startswith("RENDERED "):
            out.append(cur)
            cur = None
        elif cur is not None:
            cur.append(line)
    return out


def test_previews_travel(repo_root, tmp_path):
    blend = tmp_path / "scripted.blend"
    proc = run_python(_code(repo_root, blend), cwd=tmp_path,
                      isolate_blender=tmp_path / "blender_user", timeout=900)
    r = result_json(proc)
    print(json.dumps(r, indent=1))
    assert r["auto"] == [2048, 1024, 1024, 2048, 4096, 4096, 1024, 4096], r["auto"]
    assert (r["pref_auto"], r["pref_auto_half"], r["pref_4096"]) == (4096, 2048, 4096), r

    assert r["before_save"] == [[128, 128], [128, 128]], r
    assert r["after_save"] == [[256, 256], [256, 256]], r
    ro = r["reopened"]
    assert ro["sizes"] == [[256, 256], [256, 256]] and ro["packed"] == [True, True], ro
    assert ro["signature"] == "256", ro
    assert all(ro["equal"].values()), ro

    assert r["used_a"] == ["Light A/PPTBF Texture", "Material A/PPTBF Texture",
                           "World A/PPTBF Texture"], r["used_a"]
    assert r["used_b"] == ["Material B/Group/PPTBF Texture"], r["used_b"]
    assert r["render_a"] == dict(a=1, world=1, light=1, group=0, unused=0), r
    assert r["sizes_after_a"] == dict(a=256, world=256, light=256, group=128, unused=128), r
    assert r["render_a_again"] == dict(a=0, world=0, light=0, group=0, unused=0), r
    assert r["render_b"] == dict(a=0, world=0, light=0, group=1, unused=0), r
    assert r["render_a_osl"] == dict(a=0, world=0, light=0, group=0, unused=0), r

    blocks = _blocks(proc.stdout)
    assert len(blocks) == 5, proc.stdout[-4000:]
    warn = [[ln for ln in b if ln.startswith("PPTBF: ") and "linked" in ln] for b in blocks]
    assert warn[0] == [WARNING], warn     # scene A without OSL: the Jitter link, once
    assert warn[1] == [WARNING], warn     # every render that shows the preview says it
    assert warn[2] == [] and warn[3] == [], warn   # scene B (no link); A with OSL
    assert warn[4] == [WARNING], warn     # render_pre outside the main thread (UI render)
    assert r["thread_counts_same"] and r["thread_signature"] == "", r   # nothing rendered
