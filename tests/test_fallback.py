# SPDX-License-Identifier: GPL-3.0-or-later
"""The node looks the same in every engine (issue 11's "done when"), in one fresh bpy process.

One scene, rendered three times: Cycles with OSL (CPU: the exact PPTBF, the reference),
Cycles without OSL (SVM) and EEVEE (both show the fallback images). A 4 x 3 grid of planes
(128 x 128 pixels each, orthographic camera, 1 sample, a 0.01 px pixel filter, Raw view,
float EXR) whose Emission is (PPTBF, Random, Cell UV x + 2) of the plane's PPTBF node:
columns = presets bricks, cells, hexagons, pebbles; rows = UV x1 (Vector unlinked), UV x4 through a Mapping
node with the node's Tileable option, and a close-up (the x1 node seen through a plane whose
UVs cover 1/10 of the square, off the texel grid). Preview resolution: the preference's Auto
(1024 for this render, 2048 for pebbles, whose PPTBF jumps inside its cells), rendered in
render_pre of the first fallback render (GPU path).
A fifth column holds a UV sphere (bricks, Vector = Generated x, y, Tileable on), seen from
above: its covered pixels agree as the planes' (the layout of a linked Vector is OSL's).

Asserted (fractions of a plane's pixels):
* the OSL reference itself tiles in the x4 row (Tileable is periodic);
* no seam: the fallback = OSL on the pixels beside the x4 row's tile edges as everywhere else;
* Random within 1e-3 of OSL (EEVEE's render buffer is half float; two cells' values differ
  far more) on >= RANDOM_MIN of the pixels in every row and engine (the Cells image, Closest:
  only texels straddling a cell border disagree);
* Cell UV x within TOL_CELL_UV of OSL on >= CELL_UV_MIN (its filter keeps only the taps
  of the point's own cell, told by their Cell Position: no blend across a border; also in
  EEVEE of Blender 4.5, whose half-float textures clamp the ids);
* PPTBF within TOL_PPTBF x max of OSL on >= PPTBF_MIN in every row, in both engines: the
  group filters the Preview image itself (four Closest lookups, bilinear weights, the taps
  across a jump from the nearest texel dropped), so EEVEE point-samples a minified preview
  (x1 / x4 rows: 8x / 32x) as Cycles does, without its mipmaps.
The agreement table (engine x scene x preset) and the render times are printed.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import result_json, run_python

pytestmark = [pytest.mark.blender]

TESTS_DIR = Path(__file__).resolve().parent
PRESETS = ("bricks", "cells", "hexagons", "pebbles")
ROWS = ("uv1", "uv4_tileable", "closeup")
N = 128                  # pixels per plane side
TILE = N // 4            # one UV tile of the x4 row
TOL_PPTBF = 0.02         # of the plane's OSL maximum
RANDOM_TOL = 1e-3
RANDOM_MIN = 0.99        # measured 0.9915 .. 1.0 (Cells image, Closest)
# measured 0.9949 .. 0.9971 for pebbles (jumps inside its cells: the filter keeps the
# taps on the nearest texel's side, Auto gives it 2048²), 0.9999 .. 1.0 for the others
TOL_CELL_UV = 0.02       # Cell UV is in [0, 1]
# measured 0.9915 .. 1.0 (= Random's: only the point's own cell lookup errs); the plain
# bilinear blended it across every cell border (0.980 .. 0.988 at uv1, numpy model)
CELL_UV_MIN = 0.99
PPTBF_MIN = 0.99
# Auto for this 640 x 384 render: 1024², 2048² for pebbles (priority bombing jumps)
PREVIEW_SIZE = dict(bricks=1024, cells=1024, hexagons=1024, pebbles=2048)


def _code(repo_root, renders):
    return f"""
import json, sys, time
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
H.enable({str(repo_root)!r})
prefs = bpy.context.preferences.addons[H.MODULE].preferences
prefs.preview_resolution = "AUTO"
bpy.context.preferences.system.anisotropic_filter = "FILTER_0"
gg = H.sub("addon.blender.gpu_glsl"); pv = H.sub("addon.blender.preview")
pio = H.sub("addon.core.params_io")
gg.ensure_context()            # GPU previews (a 4x4 Workbench render)
PRESETS, ROWS, N = {PRESETS!r}, {ROWS!r}, {N}
scene = bpy.context.scene
timing = {{}}

def material(preset, row):
    mat, tree, emit = H.emission_material(f"{{preset}} {{row}}")
    comb = tree.nodes.new("ShaderNodeCombineXYZ")
    node = tree.nodes.new(H.NODE)
    H.set_params(node, pio.read_preset({str(repo_root / "presets")!r} + f"/{{preset}}.json"))
    if row == "sphere":           # Generated (xy), Tileable: the layout must match OSL's
        tc = tree.nodes.new("ShaderNodeTexCoord")
        sx = tree.nodes.new("ShaderNodeSeparateXYZ")
        cx = tree.nodes.new("ShaderNodeCombineXYZ")
        node.tileable = True
        tree.links.new(tc.outputs["Generated"], sx.inputs[0])
        tree.links.new(sx.outputs[0], cx.inputs[0])
        tree.links.new(sx.outputs[1], cx.inputs[1])
        tree.links.new(cx.outputs[0], node.inputs["Vector"])
    if row == "uv4_tileable":
        tc = tree.nodes.new("ShaderNodeTexCoord")
        mp = tree.nodes.new("ShaderNodeMapping")
        mp.inputs["Scale"].default_value = (4.0, 4.0, 1.0)
        node.tileable = True
        tree.links.new(tc.outputs["UV"], mp.inputs["Vector"])
        tree.links.new(mp.outputs["Vector"], node.inputs["Vector"])
    tree.links.new(node.outputs["PPTBF"], comb.inputs[0])
    tree.links.new(node.outputs["Random"], comb.inputs[1])
    sep = tree.nodes.new("ShaderNodeSeparateXYZ")
    tree.links.new(node.outputs["Cell UV"], sep.inputs[0])
    pos = tree.nodes.new("ShaderNodeMath")       # + 2: EEVEE clamps a negative emission
    pos.inputs[1].default_value = 2.0
    tree.links.new(sep.outputs[0], pos.inputs[0])
    tree.links.new(pos.outputs[0], comb.inputs[2])
    tree.links.new(comb.outputs[0], emit.inputs["Color"])
    return mat

for c, preset in enumerate(PRESETS):
    mats = dict(uv1=material(preset, "uv1"), uv4_tileable=material(preset, "uv4_tileable"))
    mats["closeup"] = mats["uv1"]       # the same node, seen through a plane with close-up UVs
    for r, row in enumerate(ROWS):
        me = H.plane(f"{{preset}} {{row}}")
        for v in me.vertices:      # the plane of column c, row r (2 x 2 units each)
            v.co.x += 2 * c - 3
            v.co.y += 2 * r - 2
        if row == "closeup":       # 1/10 of the UV square, off the texel grid
            for loop in me.uv_layers[0].data:
                loop.uv = (0.4137 + 0.1 * loop.uv[0], 0.3719 + 0.1 * loop.uv[1])
        me.materials.append(mats[row])
        scene.collection.objects.link(bpy.data.objects.new(me.name, me))
import bmesh
bm = bmesh.new()              # column 4, row 0: a UV sphere of radius 1, seen from above
bmesh.ops.create_uvsphere(bm, u_segments=64, v_segments=32, radius=1.0)
me = bpy.data.meshes.new("sphere")
bm.to_mesh(me)
bm.free()
me.materials.append(material("bricks", "sphere"))
sph = bpy.data.objects.new("sphere", me)
sph.location = (5.0, -2.0, 0.0)
scene.collection.objects.link(sph)
H.ortho_camera(scene, 10.0, (1, 0, 5))
rs = scene.render
rs.resolution_x, rs.resolution_y, rs.resolution_percentage = 5 * N, 3 * N, 100
rs.film_transparent = True                  # alpha 0 off the objects: the sphere's mask
H.raw_view(scene)
if scene.world is not None:
    scene.world = None                      # black background, no light: emission only

def render(engine, osl=False):
    if engine == "CYCLES":
        H.cycles_point_sampled(scene, osl)
    else:
        H.eevee_point_sampled(scene)
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    timing[engine + ("_osl" if osl else "")] = round(time.perf_counter() - t0, 2)
    return H.render_result_pixels(scene)

svm = render("CYCLES", osl=False)      # render_pre renders the previews (GPU, Auto size)
sizes = {{m.name: pv._preview_size_of(n) for m in bpy.data.materials
         for n in m.node_tree.nodes if n.bl_idname == H.NODE}}
eevee = render("EEVEE")
eevee_again = render("EEVEE_again")   # shaders compiled: the lookups' own cost
osl = render("CYCLES", osl=True)
np.savez({str(renders)!r}, svm=svm, eevee=eevee, osl=osl)
print("RESULT " + json.dumps(dict(timing=timing, preview_sizes=sizes,
                                  version=list(bpy.app.version[:2]),
                                  counts=dict(pv.render_counts))))
"""


def _planes(img):
    """{(preset, row): (N, N, 4) block} of a render of the grid (row 0 of an image = bottom)."""
    return {(p, r): img[ri * N:(ri + 1) * N, ci * N:(ci + 1) * N]
            for ci, p in enumerate(PRESETS) for ri, r in enumerate(ROWS)}


def _sphere(img):
    """The N x N block of the sphere (column 4, row 0)."""
    return img[0:N, 4 * N:5 * N]


def _edge_mask():
    """Pixels next to a tile edge of the x4 row (either side of u or v = k/4)."""
    import numpy as np
    near = [TILE * k + d for k in range(1, 4) for d in (-1, 0)]
    m = np.zeros((N, N), bool)
    m[:, near] = True
    m[near, :] = True
    return m


def _stats(f, o, edges):
    import numpy as np
    tol = TOL_PPTBF * max(float(np.max(o[..., 0])), 1e-30)
    ok = np.abs(f[..., 0] - o[..., 0]) <= tol
    rnd = np.abs(f[..., 1] - o[..., 1]) <= RANDOM_TOL
    uv = np.abs(f[..., 2] - o[..., 2]) <= TOL_CELL_UV
    return dict(pptbf=float(np.mean(ok)), random=float(np.mean(rnd)), cell_uv=float(np.mean(uv)),
                pptbf_edges=float(np.mean(ok[edges])), nan=int(np.isnan(f).sum()))


def _periodic(o):
    """Fraction of x4-row OSL pixels equal (within the PPTBF tolerance) to the pixel one tile
    to the right and one tile up: the reference itself tiles."""
    import numpy as np
    tol = TOL_PPTBF * max(float(np.max(o[..., 0])), 1e-30)
    a = np.abs(o[:, TILE:, 0] - o[:, :-TILE, 0]) <= tol
    b = np.abs(o[TILE:, :, 0] - o[:-TILE, :, 0]) <= tol
    return float(min(np.mean(a), np.mean(b)))


def _table(table):
    print(f"\nagreement with Cycles+OSL (PPTBF within {TOL_PPTBF:g} x the plane's max, Random "
          f"within {RANDOM_TOL:g}; fractions of the 128 x 128 pixels; x4 row: also on the "
          f"pixels beside a tile edge)")
    print("| engine | scene | preset | PPTBF | PPTBF at tile edges | Random | Cell UV x |")
    print("|---|---|---|---:|---:|---:|---:|")
    order = sorted(table, key=lambda k: (k[0], ROWS.index(k[2]), k[1]))
    for engine, preset, row in order:
        s = table[(engine, preset, row)]
        x4 = row == "uv4_tileable"
        e = f"{s['pptbf_edges']:.4f}" if x4 else ""
        print(f"| {engine} | {row} | {preset} | {s['pptbf']:.4f} | {e} | {s['random']:.4f} | {s['cell_uv']:.4f} |")


def test_fallback_matches_osl(repo_root, tmp_path):
    import numpy as np
    proc = run_python(_code(repo_root, tmp_path / "renders.npz"), cwd=tmp_path,
                      isolate_blender=tmp_path / "blender_user", timeout=1200)
    r = result_json(proc)
    data = np.load(tmp_path / "renders.npz")
    osl = _planes(data["osl"])
    edges = _edge_mask()
    table = {}
    for engine in ("svm", "eevee"):
        fb = _planes(data[engine])
        for key in osl:
            table[(engine,) + key] = _stats(fb[key], osl[key], edges)
    periodic = {p: _periodic(osl[(p, "uv4_tileable")]) for p in PRESETS}
    so = _sphere(data["osl"])
    on = so[..., 3] > 0.5                   # covered by the sphere in the OSL render
    sphere = {}
    for engine in ("svm", "eevee"):
        f = _sphere(data[engine])
        st = _stats(f[on], so[on], np.ones(int(on.sum()), bool))
        sphere[engine] = dict(st, covered=float(np.mean(on)),
                              same_cover=float(np.mean((f[..., 3] > 0.5) == on)))
    print(json.dumps(dict(r, periodic=periodic, sphere=sphere), indent=1))
    _table(table)
    assert r["preview_sizes"] == {f"{p} {row}": PREVIEW_SIZE[p] for p in PRESETS
                                  for row in ("uv1", "uv4_tileable")} | {"bricks sphere": 1024}, r
    for engine, s in sphere.items():     # Generated (xy) + Tileable: OSL's layout
        assert s["covered"] > 0.7 and s["same_cover"] > 0.99 and s["nan"] == 0, (engine, s)
        assert s["pptbf"] >= 0.99 and s["random"] >= RANDOM_MIN, (engine, s)
    for p in PRESETS:
        assert periodic[p] >= 0.999, (p, periodic)   # the OSL reference repeats tile to tile
    for (engine, preset, row), s in table.items():
        where = (engine, preset, row, s)
        assert s["nan"] == 0, where
        assert s["random"] >= RANDOM_MIN, where
        assert s["cell_uv"] >= CELL_UV_MIN, where
        assert s["pptbf"] >= PPTBF_MIN, where
        if row == "uv4_tileable":
            assert s["pptbf_edges"] >= PPTBF_MIN, where


# --- a file of the previous commit (one Linear "Preview" lookup) gets the filter on load ----
PREVIOUS_COMMIT = "ee58d71"     # the last commit whose group looked the Preview up Linear
UP_N = 64                       # render size; the 256² preview is minified 4x
# vs OSL: pptbf 0.993, edge distance 0.968 measured (not smooth at cell borders: the
# bilinear preview blends across them within a texel); EEVEE vs Cycles SVM: the same
# lookups, both channels (measured 1.0)
UP_MIN = {"osl pptbf": 0.99, "osl edge_distance": 0.96, "svm pptbf": 0.999,
          "svm edge_distance": 0.999}


def _export(repo_root: Path, commit: str, dest: Path) -> Path:
    """The add-on as of ``commit``, exported into ``dest`` (read-only git commands)."""
    import subprocess
    try:
        archive = subprocess.run(["git", "-C", str(repo_root), "archive", commit, "__init__.py",
                                  "blender_manifest.toml", "addon", "osl", "glsl", "presets"],
                                 capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as ex:
        pytest.skip(f"git unavailable ({ex}): cannot build the previous commit's file")
    if archive.returncode != 0:
        pytest.skip(f"commit {commit} not in this checkout (shallow clone?)")
    dest.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    return dest


def _up_code(repo, body):
    return f"""
import json, sys
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
H.enable({str(repo)!r}, preview_resolution=256)
gg = H.sub("addon.blender.gpu_glsl"); pv = H.sub("addon.blender.preview")
gg.ensure_context()
{body}
"""


def test_previous_commit_file_gets_the_filter(repo_root, tmp_path):
    """Saved by PREVIOUS_COMMIT, opened now: the group gets the four Closest taps and the
    size, and EEVEE and Cycles SVM show PPTBF and Edge Distance as Cycles+OSL does."""
    import numpy as np
    old = _export(repo_root, PREVIOUS_COMMIT, tmp_path / "previous")
    blend, npz = tmp_path / "previous.blend", tmp_path / "up.npz"
    run_python(_up_code(old, f"""
scene, node = H.eevee_scene({UP_N})
tree = bpy.data.materials["m"].node_tree
comb = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeCombineXYZ")
tree.links.new(node.outputs["Edge Distance"], comb.inputs[2])
H.set_params(node, H.sub("addon.core.params_io").read_preset({str(repo_root / "presets")!r} + "/bricks.json"))
pv.flush()
assert node.node_tree.nodes["Preview"].interpolation == "Linear"
bpy.ops.wm.save_as_mainfile(filepath={str(blend)!r})
"""), cwd=tmp_path, isolate_blender=tmp_path / "user_old", timeout=600)
    proc = run_python(_up_code(repo_root, f"""
bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
scene = bpy.context.scene
tree = H.pptbf_nodes()[0].node_tree
def render(engine, osl=False):
    scene.render.engine = engine
    if engine == "CYCLES":
        H.cycles_point_sampled(scene, osl)
    bpy.ops.render.render(write_still=False)
    return H.render_result_pixels(scene)
eevee = render(scene.render.engine)
svm = render("CYCLES")
osl = render("CYCLES", osl=True)
np.savez({str(npz)!r}, eevee=eevee, svm=svm, osl=osl)
taps = [tree.nodes.get(n) for n in ("Preview", "Preview 10", "Preview 01", "Preview 11")]
print("RESULT " + json.dumps(dict(
    taps=[(t.interpolation, t.image == taps[0].image) for t in taps if t is not None],
    size=tree.nodes["Preview Size"].outputs[0].default_value,
    image_size=list(taps[0].image.size))))
"""), cwd=tmp_path, isolate_blender=tmp_path / "user_new", timeout=600)
    r = result_json(proc)
    assert r["taps"] == [["Closest", True]] * 4, r
    assert r["size"] == r["image_size"][0] == 256, r
    d = np.load(npz)
    got = {}
    for engine, ref in (("eevee", "osl"), ("svm", "osl"), ("eevee", "svm")):
        for c, name in ((0, "pptbf"), (2, "edge_distance")):
            o = d[ref][..., c]
            tol = TOL_PPTBF * max(float(np.max(o)), 1e-30)
            got[f"{engine} vs {ref} {name}"] = float(np.mean(np.abs(d[engine][..., c] - o) <= tol))
    print(json.dumps(got, indent=1))
    for k, v in got.items():
        assert v >= UP_MIN[k.split(" vs ")[1]], (k, got)
