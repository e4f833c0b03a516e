# SPDX-License-Identifier: GPL-3.0-or-later
"""The node's Tileable option (issue 11) and its linked-parameter warning, in a fresh bpy.

(a) Bricks at Cell Size 37 with a small rotation, Vector = UV scaled by 4 (Mapping node):
    with Tileable the Cycles + OSL bake is seamless (the four UV tiles equal each other within
    1e-4 on >= 99 % of the pixels; without Tileable they don't), equals numpy's periodic
    evaluation (params2 / zoom2 / period of ``periodic.tileable``) and the node reports what
    moved; switching it off restores the plain OSL bake bit for bit.
(b) Noise -> Jitter: ``linked_params`` and the node's warning; a linked snapped parameter
    (Rotation) keeps its link under Tileable and the warning says it is not snapped; a user
    preset saved from a Tileable node has ``"tileable": true`` and turns Tileable on.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import result_json as _result, run_python

pytestmark = pytest.mark.blender

TESTS_DIR = Path(__file__).resolve().parent


def _run(code: str, tmp_path: Path, repo_root: Path, timeout=600):
    prelude = f"""
import json, os, sys, time
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
REPO = {str(repo_root)!r}
"""
    return run_python(prelude + code, cwd=tmp_path, isolate_blender=tmp_path / "blender_user",
                      timeout=timeout)


def test_tileable_bake_is_seamless_and_periodic(repo_root, tmp_path):
    code = """
H.enable(REPO, preview_resolution=256)
ev = H.sub("addon.core.evaluator"); pio = H.sub("addon.core.params_io")
nt = H.sub("addon.blender.node_tree"); pv = H.sub("addon.blender.preview")
N, T = 128, 4                      # bake size, UV scale (tiles per side)
S = H.BakeScene(N, osl=True)
node = S.add_node()
p = dict(pio.read_params(os.path.join(REPO, "presets", "bricks.json")), resolution=37,
         rotation=0.1)
H.set_params(node, p)
tc = S.tree.nodes.new("ShaderNodeTexCoord")
mp = S.tree.nodes.new("ShaderNodeMapping")
mp.inputs["Scale"].default_value = (T, T, 1.0)
S.tree.links.new(tc.outputs["UV"], mp.inputs["Vector"])
S.tree.links.new(mp.outputs["Vector"], node.inputs["Vector"])
S.connect(node.outputs["PPTBF"], node.outputs["Random"], node.outputs["Cell ID"])

def tiles_agree(px):
    # value at u and u + 1 (v and v + 1): pixel i and i + N / T of the bake
    k = N // T
    a = px[:k, :k, :3]
    out = []
    for dj, di in ((0, 1), (1, 0), (1, 1), (2, 3), (3, 3)):
        b = px[dj * k:(dj + 1) * k, di * k:(di + 1) * k, :3]
        tol = np.array([1e-4 * max(1.0, float(np.max(np.abs(px[..., 0])))), 1e-4, 0.0])
        out.append(float(np.mean(np.all(np.abs(a - b) <= tol, axis=-1))))
    return min(out)

plain = S.bake()
node.tileable = True
moved = nt.tileable_params(pv.node_params(node))[3]
tiled = S.bake()
og = node.node_tree.nodes["PPTBF OSL"]
held = sorted(nt.held_constants(node.node_tree))
period_x = og.inputs["period_x"].default_value
node.tileable = False
again = S.bake()
restored = dict(rotation_linked=og.inputs["rotation"].is_linked,
                period_x=og.inputs["period_x"].default_value,
                domain_scale=og.inputs["domain_scale"].default_value)

per = H.sub("addon.core.periodic")
params2, zoom2, period, _m = per.tileable(p, ev.domain_zoom(p, N, "uv"))
u, v = H.uv_grid(N)
uT, vT = u * np.float32(T), v * np.float32(T)
val, rnd, ch = ev.evaluate(params2, uT, vT, zoom2, period=period, cells=True)
tol = 1e-4 * float(np.max(np.abs(val)))
print("RESULT " + json.dumps(dict(
    moved={k: list(map(float, ab)) for k, ab in moved.items()},
    moved_text=nt.moved_text(moved), held=held, period_x=int(period_x), restored=restored,
    plain_tiles=tiles_agree(plain), tiled_tiles=tiles_agree(tiled),
    off_restores=bool(np.array_equal(plain, again)),
    pptbf_ok=float(np.mean(np.abs(tiled[..., 0] - val) <= tol)),
    random_ok=float(np.mean(np.abs(tiled[..., 1] - rnd) <= 1e-4)),
    cell_id_ok=float(np.mean(tiled[..., 2] == ch[0])),
    plain_vs_tiled=float(np.mean(np.abs(plain[..., 0] - tiled[..., 0]) <= tol)))))
"""
    r = _result(_run(code, tmp_path, repo_root))
    print(json.dumps(r))
    assert set(r["moved"]) >= {"rotation", "zoom", "resolution"}, r["moved"]
    z = r["moved"]["zoom"][1]           # 400 / 37 = 10.8 -> 10 (bricks: a multiple of 2)
    assert z == 10 and abs(r["moved"]["zoom"][0] - 400 / 37) < 1e-5, r["moved"]
    assert r["moved"]["resolution"] == [37, 40], r["moved"]
    assert "Cell Size 37 -> 40 (zoom 10)" in r["moved_text"], r["moved_text"]
    assert "Rotation 0.1 -> 0" in r["moved_text"], r["moved_text"]
    assert r["held"] == ["aspect_ratio", "rotation", "turbulence_frequency"], r
    assert r["period_x"] > 0, r
    assert r["plain_tiles"] < 0.9, r          # without Tileable the repeat shows seams
    assert r["tiled_tiles"] >= 0.99, r
    assert r["pptbf_ok"] >= 0.999 and r["random_ok"] >= 0.999 and r["cell_id_ok"] >= 0.999, r
    assert r["plain_vs_tiled"] < 0.9, r       # the snapping did change the pattern
    assert r["off_restores"], r
    assert r["restored"] == dict(rotation_linked=True, period_x=0, domain_scale=400.0), r


def test_linked_parameters_warning(repo_root, tmp_path):
    code = """
H.enable(REPO, preview_resolution=256)
nt = H.sub("addon.blender.node_tree")
S = H.BakeScene(32, osl=True)
node = S.add_node()
before = (nt.linked_params(node), nt.linked_warning(node))
noise = S.tree.nodes.new("ShaderNodeTexNoise")
S.tree.links.new(noise.outputs["Fac"], node.inputs["Jitter"])
jitter = (nt.linked_params(node), nt.linked_warning(node))
S.tree.links.new(noise.outputs["Fac"], node.inputs["Coverage"])     # the fallback handles it
tc = S.tree.nodes.new("ShaderNodeTexCoord")
S.tree.links.new(tc.outputs["Object"], node.inputs["Vector"])      # so does it the Vector
coverage = nt.linked_params(node)
node.tileable = True
S.tree.links.new(noise.outputs["Fac"], node.inputs["Rotation"])
bpy.context.view_layer.update()
og = node.node_tree.nodes["PPTBF OSL"]
rotation = dict(params=nt.linked_params(node), warning=nt.linked_warning(node),
                held=sorted(nt.held_constants(node.node_tree)),
                og_rotation_linked=og.inputs["rotation"].is_linked,
                og_aspect_linked=og.inputs["aspect_ratio"].is_linked)
# a user preset saved from a Tileable node says so, and turns Tileable on when applied
lib = H.sub("addon.blender.preset_library")
name = S.material.name
bpy.ops.pptbf.preset_add(material=name, name="Tiled Test")
doc = json.load(open(os.path.join(lib.user_dir(), "tiled_test.json")))
node.tileable = False
bpy.ops.pptbf.preset_apply(material=name, source="USER", preset="tiled_test")
preset = dict(file_flag=doc.get("tileable"), applied=node.tileable)
# the icons the node's draw (draw_status) names exist (no display to draw it here)
import re
src = open(H.sub("addon.blender.node").__file__, encoding="utf-8").read()
icons = {i.identifier for i in bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items}
used = set(re.findall(r"icon='([A-Z_0-9]+)'", src))
print("RESULT " + json.dumps(dict(before=before, jitter=jitter, coverage=coverage,
                                  rotation=rotation, preset=preset, icons_used=sorted(used),
                                  unknown_icons=sorted(used - icons))))
"""
    r = _result(_run(code, tmp_path, repo_root))
    assert r["before"] == [[], []], r
    assert r["jitter"] == [["Jitter"], ["Linked: Jitter -- Cycles OSL only"]], r
    assert r["coverage"] == ["Jitter"], r
    rot = r["rotation"]
    assert rot["params"] == ["Jitter", "Rotation"], rot
    assert rot["warning"] == ["Linked: Jitter, Rotation -- Cycles OSL only",
                              "Tileable: Rotation linked, not snapped (not periodic)"], rot
    assert rot["held"] == ["aspect_ratio", "turbulence_frequency"], rot
    assert rot["og_rotation_linked"] and not rot["og_aspect_linked"], rot
    assert "ERROR" in r["icons_used"] and r["unknown_icons"] == [], r
    assert r["preset"] == dict(file_flag=True, applied=True), r
