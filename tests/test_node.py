# SPDX-License-Identifier: GPL-3.0-or-later
"""The "PPTBF Texture" shader node (addon/blender/node.py), each scenario in a fresh bpy.

(a) Cycles + OSL bake of the node against the numpy reference on 20 shared parameter
    files (project tables), and the Mask's white fraction at Coverage 0.3 / 0.7.
    Where the bake samples: pixel (i, j) of an N x N EMIT bake is evaluated at UV
    ((i + 0.501)/N, (j + 0.502)/N) — the pixel centre plus the (0.001, 0.002) pixel nudge
    of Blender's bake rasteriser (see addon/blender/osl_bake.py); numpy is evaluated at
    exactly these UVs (the test also shows that the plain centres do not match).
(b) a saved .blend reopened in a fresh process bakes identically and references no path;
    also in a process without the add-on (Blender 5.x; 4.x renders an undefined node as nothing).
(c) copy / delete / group / ungroup / revert around the node; no datablock left over.
(d) enabling / disabling the extension three times leaves nothing behind.
(e) EEVEE renders the preview images (not pink, not black), equal to their content (Random
    from the Cells image, not interpolated).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import param_files, result_json as _result, run_python

pytestmark = pytest.mark.blender

TESTS_DIR = Path(__file__).resolve().parent
N_FILES = 20


def _param_files(shared_dir: Path):
    return param_files(shared_dir, N_FILES)


def _run(code: str, tmp_path: Path, repo_root: Path, timeout=900):
    prelude = f"""
import json, os, sys, time
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
REPO = {str(repo_root)!r}
TMP = {str(tmp_path)!r}
"""
    return run_python(prelude + code, cwd=tmp_path, isolate_blender=tmp_path / "blender_user",
                      timeout=timeout)


# --- (a) ------------------------------------------------------------------------------------

@pytest.mark.slow
def test_cycles_osl_bake_matches_numpy(repo_root, shared_dir, tmp_path):
    files = _param_files(shared_dir)
    code = f"""
H.enable(REPO, preview_resolution=256)
ev = H.sub("addon.core.evaluator"); pio = H.sub("addon.core.params_io")
thr = H.sub("addon.core.threshold"); eq = H.sub("addon.core.equalize")
N = 128
S = H.BakeScene(N, osl=True)
node = S.add_node()
node2 = S.add_node()
u, v = H.uv_grid(N)
uc, vc = H.uv_grid(N, (0.5, 0.5))
rows = []
for k, f in enumerate({files!r}):
    t0 = time.perf_counter()
    p = pio.read_paper(f)
    H.set_params(node, p)            # no explicit refresh: the bake handler brings it up to date
    S.connect(node.outputs["PPTBF"], node.outputs["Random"], node.outputs["Mask"])
    px = S.bake()
    zoom = ev.domain_zoom(p, N, "uv")
    val, rnd = ev.evaluate(p, u, v, zoom)
    tol = 1e-4 * float(np.nanmax(np.abs(val)))
    row = dict(file=os.path.relpath(f, {str(shared_dir / "reference" / "params")!r}),
               threshold=p["threshold"])
    row["pptbf_ok"] = float(np.mean(np.abs(px[..., 0] - val) <= tol))
    row["pptbf_maxdiff_rel"] = float(np.nanmax(np.abs(px[..., 0] - val)) / max(float(np.nanmax(np.abs(val))), 1e-30))
    row["random_ok"] = float(np.mean(np.abs(px[..., 1] - rnd) <= 1e-4))
    qmask = thr.binary_quantile(val, p["threshold"]) > 0
    row["mask_equal"] = float(np.mean((px[..., 2] > 0.5) == qmask))
    row["mask_white"] = float(np.mean(px[..., 2] > 0.5))
    if k == 0:
        valc, rndc = ev.evaluate(p, uc, vc, zoom)
        row["pptbf_ok_at_plain_centres"] = float(np.mean(np.abs(px[..., 0] - valc) <= tol))
        # Vector linked: (floor(UV * N) + 0.5) / N, i.e. exactly the float32 pixel centres
        tc = S.tree.nodes.new("ShaderNodeTexCoord")
        mul = S.tree.nodes.new("ShaderNodeVectorMath"); mul.operation = "MULTIPLY"
        mul.inputs[1].default_value = (N, N, 1.0)
        flo = S.tree.nodes.new("ShaderNodeVectorMath"); flo.operation = "FLOOR"
        add = S.tree.nodes.new("ShaderNodeVectorMath"); add.operation = "ADD"
        add.inputs[1].default_value = (0.5, 0.5, 0.0)
        div = S.tree.nodes.new("ShaderNodeVectorMath"); div.operation = "DIVIDE"
        div.inputs[1].default_value = (N, N, 1.0)
        S.tree.links.new(tc.outputs["UV"], mul.inputs[0])
        S.tree.links.new(mul.outputs[0], flo.inputs[0])
        S.tree.links.new(flo.outputs[0], add.inputs[0])
        S.tree.links.new(add.outputs[0], div.inputs[0])
        vlink = S.tree.links.new(div.outputs[0], node.inputs["Vector"])
        pxl = S.bake()
        row["linked_vector_pptbf_ok"] = float(np.mean(np.abs(pxl[..., 0] - valc) <= tol))
        row["linked_vector_random_ok"] = float(np.mean(np.abs(pxl[..., 1] - rndc) <= 1e-4))
        S.tree.links.remove(vlink)
    # Coverage 0.3 (node) and 0.7 (node2), and Equalized against the curve's emulation.
    H.set_params(node, dict(p, threshold=0.3))
    H.set_params(node2, dict(p, threshold=0.7))
    S.connect(node.outputs["Mask"], node2.outputs["Mask"], node.outputs["Equalized"])
    px2 = S.bake()
    for c, ch in ((0.3, 0), (0.7, 1)):
        white = px2[..., ch] > 0.5
        row[f"white_{{c}}"] = float(np.mean(white))
        row[f"quantile_equal_{{c}}"] = float(np.mean(white == (thr.binary_quantile(val, c) > 0)))
        # an atom (run of equal values) at the cut cannot be split by any threshold
        t = thr.threshold_for_coverage(val, c)
        row[f"tie_at_cut_{{c}}"] = float(np.mean(val == t)) if np.isfinite(t) else 0.0
        row[f"best_white_{{c}}"] = float(np.mean(val > t)) if np.isfinite(t) else 0.0
    segs = node.node_tree  # the curve the node holds, read back from its Map Range nodes
    xs = []
    for kk in range(H.sub("addon.blender.node_tree").N_RAMP_NODES):
        mr = segs.nodes[f"Ramp {{kk:02d}}"]
        ins = {{s.identifier: tuple(s.default_value) for s in mr.inputs
               if s.identifier.endswith("FLOAT3")}}
        for lane in range(3):
            xs.append((ins["From_Min_FLOAT3"][lane], ins["From_Max_FLOAT3"][lane],
                       ins["To_Max_FLOAT3"][lane]))
    e_emul = eq.apply(np.array(xs, np.float32), px[..., 0])
    row["equalized_vs_emulation_ok"] = float(np.mean(np.abs(px2[..., 2] - e_emul) <= 1e-5))
    row["seconds"] = round(time.perf_counter() - t0, 2)
    rows.append(row)
    print("ROW", json.dumps(row), flush=True)
print("RESULT " + json.dumps(rows))
"""
    rows = _result(_run(code, tmp_path, repo_root))
    print({k: v for k, v in rows[0].items() if k.startswith(("linked", "pptbf_ok_at"))})
    for r in rows:   # shown with pytest -s / -rP
        print(f"{r['file'][:46]:46s} pptbf {r['pptbf_ok']:.5f} (max {r['pptbf_maxdiff_rel']:.1e}) "
              f"random {r['random_ok']:.5f} mask {r['mask_equal']:.5f} "
              f"white@0.3 {r['white_0.3']:.4f} white@0.7 {r['white_0.7']:.4f} {r['seconds']}s")
    assert len(rows) == N_FILES
    assert rows[0]["pptbf_ok_at_plain_centres"] < 0.9, "the bake no longer samples the nudged centres"
    assert rows[0]["linked_vector_pptbf_ok"] >= 0.999 and rows[0]["linked_vector_random_ok"] >= 0.999, rows[0]
    bad = []
    for r in rows:
        if r["pptbf_ok"] < 0.999 or r["random_ok"] < 0.999:
            bad.append(f"{r['file']}: pptbf {r['pptbf_ok']:.5f} random {r['random_ok']:.5f}")
        if r["mask_equal"] < 0.995:
            bad.append(f"{r['file']}: mask equal {r['mask_equal']:.5f}")
        if r["equalized_vs_emulation_ok"] < 0.999:
            bad.append(f"{r['file']}: equalized vs emulation {r['equalized_vs_emulation_ok']:.5f}")
        for c in (0.3, 0.7):
            if r[f"tie_at_cut_{c}"] > 0.001:
                # a value shared by many pixels at the cut: the best any threshold can do
                target = r[f"best_white_{c}"]
            else:
                target = c
                if r[f"quantile_equal_{c}"] < 0.995:
                    bad.append(f"{r['file']}: mask at {c} vs quantile {r[f'quantile_equal_{c}']:.5f}")
            if abs(r[f"white_{c}"] - target) > 0.005:
                bad.append(f"{r['file']}: white fraction {r[f'white_{c}']:.4f} at coverage {c} "
                           f"(expected {target:.4f})")
    assert not bad, "\n".join(bad)


# --- (b) ------------------------------------------------------------------------------------

def test_saved_blend_reopens_identically(repo_root, shared_dir, tmp_path):
    param_file = _param_files(shared_dir)[3]
    blend = tmp_path / "saved.blend"
    first = _run(f"""
H.enable(REPO, preview_resolution=256)
pio = H.sub("addon.core.params_io")
S = H.BakeScene(64, osl=True)
node = S.add_node()
H.set_params(node, pio.read_paper({param_file!r}))
node.inputs["Coverage"].default_value = 0.45
S.connect(node.outputs["PPTBF"], node.outputs["Equalized"], node.outputs["Mask"])
px = S.bake()
rnd = (S.connect(node.outputs["Random"]), S.bake())[1]
np.save(os.path.join(TMP, "first.npy"), np.stack([px, rnd]))
S.image.use_fake_user = False
bpy.ops.wm.save_as_mainfile(filepath={str(blend)!r})
print("RESULT " + json.dumps(dict(ok=True)))
""", tmp_path, repo_root)
    assert _result(first)["ok"]

    second = _run(f"""
H.enable(REPO, preview_resolution=256)
bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
repo = os.path.realpath(REPO)
paths = [p for p in bpy.utils.blend_paths(absolute=True)]
texts = [(t.name, t.filepath, t.is_in_memory) for t in bpy.data.texts]
images = [(i.name, i.filepath, i.packed_file is not None) for i in bpy.data.images]
under_repo = [p for p in paths + [t[1] for t in texts] + [i[1] for i in images]
              if p and os.path.realpath(bpy.path.abspath(p)).startswith(repo)]
S = H.BakeScene.reopened(64)
node = H.pptbf_nodes()[0]
rnd = S.bake()          # saved with Random connected
S.connect(node.outputs["PPTBF"], node.outputs["Equalized"], node.outputs["Mask"])
px = S.bake()
first = np.load(os.path.join(TMP, "first.npy"))
second = np.stack([px, rnd])
same = bool(np.array_equal(first, second, equal_nan=True))
diff = [[float(np.nanmax(np.abs(first[b, ..., c] - second[b, ..., c]))) for c in range(3)]
        for b in range(2)]
script = bpy.data.node_groups[".PPTBF OSL"].nodes["PPTBF Script"]
print("RESULT " + json.dumps(dict(same=same, diff=diff, under_repo=under_repo, texts=texts, images=images,
      paths=paths, script_mode=script.mode, has_bytecode=bool(script.bytecode),
      includes=[l for l in script.script.as_string().splitlines() if l.lstrip().startswith("#include")])))
""", tmp_path, repo_root)
    r = _result(second)
    assert r["same"], f"the reopened file bakes differently: {r}"
    assert not r["under_repo"], r
    assert r["script_mode"] == "INTERNAL" and r["has_bytecode"], r
    assert not r["includes"], r["includes"]
    assert all(packed for _n, _p, packed in r["images"] if _n.startswith(".PPTBF")), r["images"]


def test_saved_blend_renders_without_the_addon(repo_root, shared_dir, tmp_path):
    """A file saved with the node bakes the same in a bpy that has no PPTBF add-on (the node
    is undefined there): PPTBF and Random equal, the Mask's white fraction the Coverage."""
    param_file = _param_files(shared_dir)[7]
    blend = tmp_path / "self_contained.blend"
    first = _run(f"""
H.enable(REPO, preview_resolution=256)
pio = H.sub("addon.core.params_io")
S = H.BakeScene(128, osl=True)
node = S.add_node()
params = dict(pio.read_paper({param_file!r}), threshold=0.7)
H.set_params(node, params)
S.connect(node.outputs["PPTBF"], node.outputs["Random"], node.outputs["Mask"])
px = S.bake()
np.save(os.path.join(TMP, "with_addon.npy"), px)
S.image.use_fake_user = False
bpy.ops.wm.save_as_mainfile(filepath={str(blend)!r})
print("RESULT " + json.dumps(dict(white=float(np.mean(px[..., 2] > 0.5)), params=params)))
""", tmp_path, repo_root)
    r1 = _result(first)

    # a fresh bpy with its own (empty) user folders: the extension is not even installed
    second = run_python(f"""
import json, os, sys
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
import node_helpers as H
S = H.BakeScene.reopened(128)
px = S.bake()
first = np.load(os.path.join({str(tmp_path)!r}, "with_addon.npy"))
print("RESULT " + json.dumps(dict(
    version=list(bpy.app.version),
    node_types=sorted({{n.bl_idname for n in S.tree.nodes}}),
    addon_loaded=any("pptbf" in m for m in sys.modules),
    white=float(np.mean(px[..., 2] > 0.5)),
    maxdiff=[float(np.max(np.abs(px[..., c] - first[..., c]))) for c in range(3)],
    mask_equal=float(np.mean((px[..., 2] > 0.5) == (first[..., 2] > 0.5))))))
""", cwd=tmp_path, isolate_blender=tmp_path / "blender_user_bare", timeout=600)
    r2 = _result(second)
    assert "NodeUndefined" in r2["node_types"] and not r2["addon_loaded"], r2
    if tuple(r2["version"][:2]) < (5, 0):
        pytest.skip(f"Blender {r2['version']} renders a node of an unregistered type as nothing "
                    f"(white {r2['white']:.4f}); 5.0 evaluates its group")
    assert abs(r1["white"] - 0.7) <= 0.005, r1["white"]
    assert abs(r2["white"] - 0.7) <= 0.005, r2
    assert abs(r2["white"] - r1["white"]) <= 0.005, (r1["white"], r2)
    assert r2["maxdiff"][0] <= 1e-5 and r2["maxdiff"][1] <= 1e-5, r2
    assert r2["mask_equal"] >= 0.999, r2


# --- (c) ------------------------------------------------------------------------------------

def test_node_lifecycle(repo_root, tmp_path):
    code = """
H.enable(REPO, preview_resolution=256)
pv = H.sub("addon.blender.preview")
base = H.datablock_counts()
S = H.BakeScene(32, osl=True)
after_scene = H.datablock_counts()
node = S.add_node()
checks = {}
# parameters live on the node: sockets and enum properties
node.inputs["Jitter"].default_value = 0.25
node.tiling_type = "IRREGULAR"
node.window_shape = "TRIANGULAR"
bpy.context.view_layer.update()
osl_node = node.node_tree.nodes["PPTBF OSL"]
checks["enum_to_script"] = (osl_node.inputs["tiling_type"].default_value == 6
                            and osl_node.inputs["window_shape"].default_value == 2)
checks["preview_exists"] = node.node_tree.nodes["Preview"].image is not None
checks["cells_image_exists"] = node.node_tree.nodes["Cells"].image is not None
checks["inner_hidden"] = node.node_tree.name.startswith(".")
# Vector: unlinked = UV, linked = the group input
tc = S.tree.nodes.new("ShaderNodeTexCoord")
link = S.tree.links.new(tc.outputs["Object"], node.inputs["Vector"])
checks["vector_linked"] = osl_node.inputs["Vector"].links[0].from_node.bl_idname == "NodeGroupInput"
S.tree.links.remove(link)
checks["vector_unlinked"] = osl_node.inputs["Vector"].links[0].from_node.name == "UV"

# duplicate (the copy callback, as node duplication and material copies call it)
mat2 = S.material.copy()
mat2.use_fake_user = True     # kept in the saved file below (no object uses it)
node2 = next(n for n in mat2.node_tree.nodes if n.bl_idname == H.NODE)
checks["copy_independent_tree"] = node2.node_tree != node.node_tree
checks["copy_independent_image"] = (node2.node_tree.nodes["Preview"].image
                                    != node.node_tree.nodes["Preview"].image)
checks["copy_independent_cells_image"] = (node2.node_tree.nodes["Cells"].image
                                          != node.node_tree.nodes["Cells"].image)
checks["copy_keeps_values"] = (node2.tiling_type == "IRREGULAR"
                               and abs(node2.inputs["Jitter"].default_value - 0.25) < 1e-7)
node2.tiling_type = "REGULAR"
checks["copy_enum_independent"] = (node.node_tree.nodes["PPTBF OSL"].inputs["tiling_type"].default_value == 6
    and node2.node_tree.nodes["PPTBF OSL"].inputs["tiling_type"].default_value == 0)

# a node group containing the node, used in the material; then "ungroup" it by hand
grp = bpy.data.node_groups.new("User Group", "ShaderNodeTree")
grp.interface.new_socket("Mask", in_out="OUTPUT", socket_type="NodeSocketFloat")
gnode = grp.nodes.new(H.NODE)
gout = grp.nodes.new("NodeGroupOutput")
grp.links.new(gnode.outputs["Mask"], gout.inputs[0])
user = S.tree.nodes.new("ShaderNodeGroup")
user.node_tree = grp
S.connect(user.outputs[0], node.outputs["PPTBF"])
px_grouped = S.bake()
grp2 = grp.copy()     # duplicating the group duplicates its PPTBF node's inner group
checks["group_copy_independent"] = (next(n for n in grp2.nodes if n.bl_idname == H.NODE).node_tree
                                    != gnode.node_tree)
bpy.data.node_groups.remove(grp2)
ungrouped = S.tree.nodes.new(H.NODE)          # ungroup: the node back in the material
H.set_params(ungrouped, pv.node_params(gnode))
S.tree.nodes.remove(user)
bpy.data.node_groups.remove(grp)
S.connect(ungrouped.outputs["Mask"], node.outputs["PPTBF"])
px_ungrouped = S.bake()
checks["ungroup_same_render"] = bool(np.array_equal(px_grouped, px_ungrouped))

# revert (what undo does: the whole file state replaced; Python references go stale)
path = os.path.join(TMP, "lifecycle.blend")
bpy.ops.wm.save_as_mainfile(filepath=path)
ungrouped.inputs["Coverage"].default_value = 0.2
bpy.context.view_layer.update()
bpy.ops.wm.revert_mainfile()
pv.flush()
nodes = H.pptbf_nodes()
checks["revert_nodes"] = len(nodes) == 3
checks["revert_restored_value"] = any(abs(n.inputs["Coverage"].default_value - 0.7) < 1e-6 for n in nodes)

# delete everything: the inner groups, images, the shared OSL group and its text go
freed = []
for mat in list(bpy.data.materials):
    for n in [n for n in mat.node_tree.nodes if n.bl_idname == H.NODE]:
        inner, image = n.node_tree.name, n.node_tree.nodes["Preview"].image.name
        cells = n.node_tree.nodes["Cells"].image.name
        mat.node_tree.nodes.remove(n)     # the free callback removes its group and images
        freed.append(inner not in bpy.data.node_groups and image not in bpy.data.images
                     and cells not in bpy.data.images)
checks["free_removes_inner"] = len(freed) == 3 and all(freed)
after_delete = H.datablock_counts()
bpy.data.orphans_purge(do_local_ids=True, do_linked_ids=True, do_recursive=True)
after_purge = H.datablock_counts()
print("RESULT " + json.dumps(dict(checks=checks, after_scene=after_scene, after_delete=after_delete,
                                  after_purge=after_purge)))
"""
    r = _result(_run(code, tmp_path, repo_root))
    failed = [k for k, ok in r["checks"].items() if not ok]
    assert not failed, r
    # material / group removals (no free callback) leave orphans, gone after the purge
    expected = {k: [n for n in v if not n.startswith("PPTBF test")] for k, v in r["after_scene"].items()}
    got = {k: [n for n in v if not n.startswith("PPTBF test")] for k, v in r["after_purge"].items()}
    assert got == expected, r


# --- (d) ------------------------------------------------------------------------------------

def test_enable_disable_leaves_nothing(repo_root, tmp_path):
    code = """
import threading
H.install(REPO)
menus = ("NODE_MT_category_shader_texture", "NODE_MT_shader_node_texture_swap")
HANDLERS = ("depsgraph_update_post", "load_post", "undo_post", "redo_post", "render_pre",
            "object_bake_pre")
def state():
    draw = {m: len(getattr(bpy.types, m)._dyn_ui_initialize()) for m in menus if hasattr(bpy.types, m)}
    return dict(
        handlers={h: len(getattr(bpy.app.handlers, h)) for h in HANDLERS},
        menus=draw,
        node_class=bpy.types.Node.bl_rna_get_subclass_py("ShaderNodePPTBFTexture") is not None,
        threads=sorted(t.name for t in threading.enumerate()),
        data=H.datablock_counts(),
        addons=sorted(a.module for a in bpy.context.preferences.addons if "pptbf" in a.module),
    )
before = state()
states = []
timers = []
for i in range(3):
    H.enable()
    pv = H.sub("addon.blender.preview")
    on = state()
    classes = [H.sub("addon.blender.node").ShaderNodePPTBFTexture,
               H.sub("addon.blender.preferences").PPTBFPreferences]
    on["registered"] = [c.is_registered for c in classes]
    # use it a little in between: a node, an async refresh, the worker thread
    mat = bpy.data.materials.new("tmp")
    if mat.node_tree is None:   # Blender < 5.0
        mat.use_nodes = True
    node = mat.node_tree.nodes.new(H.NODE)
    node.inputs["Jitter"].default_value = 0.1 + 0.2 * i
    pv.request(node, sync=False, full=True)
    pv.flush(timeout=120)
    mat.node_tree.nodes.remove(node)
    bpy.data.materials.remove(mat)
    H.disable()
    timers.append(bpy.app.timers.is_registered(pv.tick))
    off = state()
    off["registered"] = [c.is_registered for c in classes]
    states.append(dict(on=on, off=off))
print("RESULT " + json.dumps(dict(before=before, states=states, timers=timers)))
"""
    r = _result(_run(code, tmp_path, repo_root))
    before = r["before"]
    for i, s in enumerate(r["states"]):
        assert s["on"]["node_class"] and s["on"]["registered"] == [True, True], s["on"]
        assert s["on"]["menus"]["NODE_MT_category_shader_texture"] == \
            before["menus"]["NODE_MT_category_shader_texture"] + 1, s["on"]
        off = s["off"]
        assert off["handlers"] == before["handlers"], (i, off["handlers"], before["handlers"])
        assert off["menus"] == before["menus"], (i, off["menus"])
        assert not off["node_class"] and off["registered"] == [False, False], (i, off)
        assert off["addons"] == [], (i, off["addons"])
        assert "PPTBF preview" not in off["threads"], (i, off["threads"])
        assert off["data"] == before["data"], (i, off["data"], before["data"])
    assert r["timers"] == [False, False, False]


# --- (e) ------------------------------------------------------------------------------------

def test_eevee_renders_preview(repo_root, shared_dir, tmp_path):
    param_file = _param_files(shared_dir)[5]
    code = f"""
SIZE = 128
H.enable(REPO, preview_resolution=256)
pio = H.sub("addon.core.params_io"); eq = H.sub("addon.core.equalize")
pv = H.sub("addon.blender.preview")
scene, node = H.eevee_scene(SIZE)
r = scene.render
params = pio.read_paper({param_file!r})
H.set_params(node, params)
t0 = time.perf_counter()
bpy.ops.render.render(write_still=False)     # render_pre brings the preview to 256 x 256
seconds = time.perf_counter() - t0
px = H.render_result_pixels(scene)
img = node.node_tree.nodes["Preview"].image
prev = H.image_pixels(img)
cells = H.image_pixels(node.node_tree.nodes["Cells"].image)
# the preview image at 256 sampled (bilinear) at the render's pixel centres (i + 0.5)/128:
# exactly between texels 2i and 2i + 1 -> the mean of 2 x 2 texels
def at_centres(a):
    return 0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2])
ref_raw = at_centres(prev[..., 0])
# Random: the Cells image (R), Closest: one of those 2 x 2 texels (the centre is on their
# common corner), never a blend of them
rnd_candidates = [cells[dj::2, di::2, 0] for dj in (0, 1) for di in (0, 1)]
segs = eq.segments(*eq.curve_points(pv._samples[pv.params_signature(pv.node_params(node))][0],
                                     params["threshold"]))
ref_mask = eq.mask(eq.apply(segs, ref_raw), params["threshold"])
# the preview is the numpy reference at its pixel centres
ref_np, ref_np_rnd = pv.numpy_preview(pv.node_params(node), img.size[0])
tol = lambda a: 1e-3 * np.maximum(1.0, np.abs(a))     # the render buffer is half float
res = dict(
    engine=r.engine, seconds=round(seconds, 1), preview_size=list(img.size),
    preview_is_numpy=bool(np.allclose(prev[..., 0], ref_np, atol=0, rtol=0)
                          and np.allclose(cells[..., 0], ref_np_rnd, atol=0, rtol=0)),
    pink=bool(np.mean((px[..., 0] > 0.9) & (px[..., 1] < 0.1) & (px[..., 2] > 0.9)) > 0.5),
    black=bool(np.max(px[..., :3]) == 0.0),
    raw_ok=float(np.mean(np.abs(px[..., 0] - ref_raw) <= tol(ref_raw))),
    random_ok=float(np.mean(np.any([np.abs(px[..., 1] - c) <= tol(c) for c in rnd_candidates],
                                   axis=0))),
    mask_equal=float(np.mean((px[..., 2] > 0.5) == (ref_mask > 0.5))),
    mask_white=float(np.mean(px[..., 2] > 0.5)), coverage=params["threshold"],
)
print("RESULT " + json.dumps(res))
"""
    r = _result(_run(code, tmp_path, repo_root))
    print(json.dumps(r))
    assert r["engine"] in ("BLENDER_EEVEE", "BLENDER_EEVEE_NEXT")
    assert not r["pink"] and not r["black"], json.dumps(r)
    assert r["preview_size"] == [256, 256], json.dumps(r)
    assert r["preview_is_numpy"], json.dumps(r)
    assert r["raw_ok"] >= 0.999 and r["random_ok"] >= 0.999, json.dumps(r)
    assert r["mask_equal"] >= 0.999, json.dumps(r)
    assert abs(r["mask_white"] - r["coverage"]) <= 0.005, json.dumps(r)
