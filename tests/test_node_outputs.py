# SPDX-License-Identifier: GPL-3.0-or-later
"""The node's per-cell outputs (issue 12): Cell ID, Cell Position, Cell UV, Edge Distance.

(a) Cycles + OSL bakes of the four outputs equal ``evaluator.evaluate(..., cells=True)`` at
    the bake's UVs ((i + 0.501)/N, (j + 0.502)/N, see tests/node_helpers.py): ids equal on
    >= 99.9 % of the pixels, positions / UVs / edge distances within 1e-4 (same fraction);
    Random unchanged. Without OSL (Cycles SVM) the node reads its fallback images: Cell ID,
    Random and Cell Position looked up without interpolation (Closest), so they equal numpy
    at the centre of the Cells texel each pixel falls in (whatever the preview's size).
(b) an inner group saved by the previous version (one image, no cell outputs, a
    "Resolution" socket) is upgraded on load: Cell Size keeps the value, the outputs and
    the Cells image exist, and the bake equals a fresh node's.
Each scenario in a fresh bpy (subprocess, as tests/test_node.py).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from conftest import param_files, result_json as _result, run_python

pytestmark = pytest.mark.blender

TESTS_DIR = Path(__file__).resolve().parent
# the last commit whose node had one fallback image and no cell outputs
PREVIOUS_VERSION = "af971b1"


def _run(code: str, tmp_path: Path, repo_root: Path, user="blender_user", timeout=600):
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
    return run_python(prelude + code, cwd=tmp_path, isolate_blender=tmp_path / user,
                      timeout=timeout)


# Bakes the four outputs of `node` in three bakes (R, G, B floats each) -> dict of arrays.
_BAKE_CELLS = """
def bake_cells(S, node):
    tree = S.tree
    sp = tree.nodes.new("ShaderNodeSeparateXYZ"); su = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(node.outputs["Cell Position"], sp.inputs[0])
    tree.links.new(node.outputs["Cell UV"], su.inputs[0])
    S.connect(node.outputs["Cell ID"], node.outputs["Random"], node.outputs["Edge Distance"])
    a = S.bake()
    S.connect(sp.outputs[0], sp.outputs[1], sp.outputs[2])
    b = S.bake()
    S.connect(su.outputs[0], su.outputs[1], su.outputs[2])
    c = S.bake()
    tree.nodes.remove(sp); tree.nodes.remove(su)
    return dict(cell_id=a[..., 0], random=a[..., 1], edge_distance=a[..., 2],
                cell_position_x=b[..., 0], cell_position_y=b[..., 1], pos_z=b[..., 2],
                cell_uv_x=c[..., 0], cell_uv_y=c[..., 1], uv_z=c[..., 2])

def agreement(baked, rnd, ch):
    names = H.sub("addon.core.evaluators").CELL_CHANNELS
    out = dict(random=float(np.mean(np.abs(baked["random"] - rnd) <= 1e-4)),
               z_zero=bool(np.all(baked["pos_z"] == 0) and np.all(baked["uv_z"] == 0)))
    for k, name in enumerate(names):
        if name == "cell_id":
            out[name] = float(np.mean(baked[name] == ch[k]))
        else:
            out[name] = float(np.mean(np.abs(baked[name] - ch[k]) <= 1e-4))
    out["ids_distinct"] = int(np.unique(ch[0]).size)
    return out
"""


# --- (a) ------------------------------------------------------------------------------------

def test_cell_outputs_match_numpy(repo_root, shared_dir, tmp_path):
    files = param_files(shared_dir, 40)[5::12]          # 3 files of different families
    code = f"""
H.enable(REPO, preview_resolution=256)
ev = H.sub("addon.core.evaluator"); pio = H.sub("addon.core.params_io")
{_BAKE_CELLS}
N = 128
S = H.BakeScene(N, osl=True)
node = S.add_node()
u, v = H.uv_grid(N)
nt = H.sub("addon.blender.node_tree")

def texel_centres(size):
    # Cycles without OSL, Closest lookup: the bake's UV falls in texel floor(uv * size) of
    # the Cells image, whose value the preview evaluated at that texel's centre
    return [((np.floor(np.float64(t) * size) + 0.5) / size).astype(np.float32) for t in (u, v)]
rows = []
files = {files!r} + [os.path.join(REPO, "presets", "bricks.json")]
for f in files:
    p = pio.read_params(f)
    H.set_params(node, p)
    S.scene.cycles.shading_system = True
    baked = bake_cells(S, node)
    zoom = ev.domain_zoom(p, N, "uv")
    _val, rnd, ch = ev.evaluate(p, u, v, zoom, cells=True)
    row = dict(file=os.path.basename(f), osl=agreement(baked, rnd, ch))
    S.scene.cycles.shading_system = False
    fb = bake_cells(S, node)
    size = nt.inner_cells_image(node.node_tree).size[0]
    _v2, rnd2, ch2 = ev.evaluate(p, *texel_centres(size), zoom, cells=True)
    row["fallback"] = agreement(fb, rnd2, ch2)
    row["cells_image_size"] = size
    rows.append(row)
    print("ROW", json.dumps(row), flush=True)
print("RESULT " + json.dumps(rows))
"""
    rows = _result(_run(code, tmp_path, repo_root))
    bad = []
    for r in rows:
        o, fb = r["osl"], r["fallback"]
        print(r["file"], json.dumps(o), json.dumps(fb))
        if o["ids_distinct"] < 20:
            bad.append(f"{r['file']}: only {o['ids_distinct']} cells in view")
        for name in ("random", "cell_id", "cell_position_x", "cell_position_y", "cell_uv_x",
                     "cell_uv_y", "edge_distance"):
            if o[name] < 0.999:
                bad.append(f"{r['file']}: OSL {name} agrees on {o[name]:.5f}")
        if not o["z_zero"]:
            bad.append(f"{r['file']}: OSL vectors have z != 0")
        for name in ("random", "cell_id", "cell_position_x", "cell_position_y"):
            if fb[name] < 0.999:
                bad.append(f"{r['file']}: fallback {name} agrees on {fb[name]:.5f}")
    assert not bad, "\n".join(bad)


# --- (b) ------------------------------------------------------------------------------------

def _previous_version(repo_root: Path, dest: Path) -> Path:
    """The add-on as of PREVIOUS_VERSION, exported into ``dest`` (read-only git commands)."""
    try:
        archive = subprocess.run(["git", "-C", str(repo_root), "archive", PREVIOUS_VERSION,
                                  "__init__.py", "blender_manifest.toml", "addon", "osl",
                                  "glsl", "presets"], capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as ex:
        pytest.skip(f"git unavailable ({ex}): cannot build the previous version's file")
    if archive.returncode != 0:
        pytest.skip(f"commit {PREVIOUS_VERSION} not in this checkout (shallow clone?): "
                    f"{archive.stderr.decode(errors='replace').strip()}")
    dest.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    return dest


def test_file_of_previous_version_upgrades(repo_root, shared_dir, tmp_path):
    old = _previous_version(repo_root, tmp_path / "previous")
    param_file = param_files(shared_dir, 20)[9]
    blend = tmp_path / "previous.blend"
    first = _run(f"""
H.enable({str(old)!r}, preview_resolution=256)
pio = H.sub("addon.core.params_io")
S = H.BakeScene(64, osl=True)
node = S.add_node()
p = pio.read_paper({param_file!r})
H.set_params(node, p)
node.inputs["Resolution"].default_value = 37
S.connect(node.outputs["PPTBF"], node.outputs["Random"], node.outputs["Mask"])
S.bake()
S.image.use_fake_user = False
bpy.ops.wm.save_as_mainfile(filepath={str(blend)!r})
print("RESULT " + json.dumps(dict(outputs=[o.name for o in node.outputs],
                                  inputs=[i.name for i in node.inputs])))
""", tmp_path, repo_root, user="blender_user_old")
    r1 = _result(first)
    assert "Resolution" in r1["inputs"] and "Cell ID" not in r1["outputs"], r1

    second = _run(f"""
H.enable(REPO, preview_resolution=256)
ev = H.sub("addon.core.evaluator"); pio = H.sub("addon.core.params_io")
nt = H.sub("addon.blender.node_tree"); pv = H.sub("addon.blender.preview")
{_BAKE_CELLS}
bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
S = H.BakeScene.reopened(64)
node = H.pptbf_nodes()[0]
tree = node.node_tree
px = S.bake()                     # saved with PPTBF, Random, Mask connected
p = dict(pio.read_paper({param_file!r}), resolution=37)
u, v = H.uv_grid(64)
val, rnd, ch = ev.evaluate(p, u, v, ev.domain_zoom(p, 64, "uv"), cells=True)
baked = bake_cells(S, node)
pv.flush()
print("RESULT " + json.dumps(dict(
    outputs=[o.name for o in node.outputs], inputs=[i.name for i in node.inputs],
    cell_size=node.inputs["Cell Size"].default_value,
    params_equal=pv.node_params(node) == p,
    cells_image=nt.inner_cells_image(tree) is not None,
    cells_interpolation=tree.nodes["Cells"].interpolation,
    cells_image_size=list(nt.inner_cells_image(tree).size),
    pptbf_ok=float(np.mean(np.abs(px[..., 0] - val) <= 1e-4 * float(np.max(np.abs(val))))),
    random_ok=float(np.mean(np.abs(px[..., 1] - rnd) <= 1e-4)),
    agreement=agreement(baked, rnd, ch))))
""", tmp_path, repo_root)
    r = _result(second)
    want = ["PPTBF", "Equalized", "Mask", "Random", "Cell ID", "Cell Position", "Cell UV",
            "Edge Distance"]
    assert r["outputs"] == want, r
    assert "Cell Size" in r["inputs"] and "Resolution" not in r["inputs"], r
    assert r["cell_size"] == 37 and r["params_equal"], r
    assert r["cells_image"] and r["cells_interpolation"] == "Closest", r
    assert r["cells_image_size"] == [256, 256], r      # rendered again after the upgrade
    assert r["pptbf_ok"] >= 0.999 and r["random_ok"] >= 0.999, r
    a = r["agreement"]
    assert a["cell_id"] >= 0.999 and a["cell_uv_x"] >= 0.999 and a["edge_distance"] >= 0.999, r
