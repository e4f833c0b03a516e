# SPDX-License-Identifier: GPL-3.0-or-later
"""The GLSL PPTBF inside Blender's ``gpu`` module (addon/blender/gpu_glsl.py) and the node's
GPU-rendered preview (addon/blender/preview.py), each scenario in a fresh bpy process on
Mesa llvmpipe.

(a) before the GPU is initialised (background mode) the module is unavailable and the
    preview is the numpy reference; after one EEVEE render it runs: GLSL in the gpu module
    = numpy on 24 shared files at 128² (PPTBF, Random within 1e-4·max on >= 99.9 % of the
    pixels, Mask >= 99.5 % equal), and = the authors' kernel (oracle) on 3 files at 256²;
(b) the UI refresh path (simulated: the test drives the timer): a parameter change
    updates the preview by GPU bands -- its pixels change and equal the numpy image of the
    new parameters, the cell channels of the "Cells" and "Preview" images too; an EEVEE
    render then shows it (PPTBF = numpy at the render's pixel centres, Random = one of the
    nearest texels' values, never a blend: the Cells image is looked up Closest);
    with the preference "CPU (numpy)" the worker thread renders it instead, and after a
    shader the driver rejects (a real compile error) the CPU reference takes over.
The refresh latency is printed (it is a measurement, not asserted: bench/bench_preview.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import param_files, result_json as _result, run_python

pytestmark = [pytest.mark.blender, pytest.mark.slow]

TESTS_DIR = Path(__file__).resolve().parent
N_FILES = 24

def _run(code: str, tmp_path: Path, repo_root: Path, timeout=1500):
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


def test_gpu_module_matches_numpy_and_oracle(repo_root, shared_dir, tmp_path, oracle_index):
    files = param_files(shared_dir, N_FILES)
    entries = [e for e in oracle_index["files"] if e.get("has_npz")][::36][:3]
    ref = shared_dir / "reference"
    oracle = [(str(ref / "params" / e["category"] / (e["name"] + ".txt")),
               str(ref / "oracle" / e["files"]["npz"])) for e in entries]
    code = f"""
H.enable(REPO, preview_resolution=256)
gg = H.sub("addon.blender.gpu_glsl"); pv = H.sub("addon.blender.preview")
ev = H.sub("addon.core.evaluator"); pio = H.sub("addon.core.params_io")
thr = H.sub("addon.core.threshold"); tabs = H.sub("addon.core.tables")
scene, node = H.eevee_scene(8)
r = scene.render
res = dict(before=gg.available(), uses_gpu_before=pv.uses_gpu())
H.set_params(node, pio.read_paper({files[0]!r}))
pv.flush(full=True)
img = node.node_tree.nodes["Preview"].image
ref, ref_r = pv.numpy_preview(pv.node_params(node), img.size[0])
px = H.image_pixels(img)
cpx = H.image_pixels(node.node_tree.nodes["Cells"].image)
res["preview_before_is_numpy"] = bool(np.array_equal(px[..., 0], ref) and np.array_equal(cpx[..., 0], ref_r))
t0 = time.perf_counter()
bpy.ops.render.render(write_still=False)        # initialises the GPU (background mode)
res["eevee_init_s"] = round(time.perf_counter() - t0, 1)
res["after"] = gg.available()
res["uses_gpu_after"] = pv.uses_gpu()
res["backend"] = gg.backend_info()
def stats(g, n, coverage):
    m = float(np.max(n["pptbf"]))
    tol = 1e-4 * max(m, 1e-30)
    mg = thr.binary_quantile(g["pptbf"], coverage)
    mn = thr.binary_quantile(n["pptbf"], coverage)
    return dict(
        within=float(np.mean(np.abs(g["pptbf"] - n["pptbf"]) <= tol)),
        random=float(np.mean(np.abs(g["random"] - n["random"]) <= 1e-4)),
        mask=float(np.mean(mg == mn)), nan=int(np.isnan(g["pptbf"]).sum()),
        bitwise=float(np.mean(g["pptbf"] == n["pptbf"])))
rows = []
for f in {files!r}:
    p = pio.read_paper(f)
    t0 = time.perf_counter()
    g = gg.render(p, 128, "paper")
    secs = time.perf_counter() - t0
    n = ev.render(p, 128, "paper")
    rows.append(dict(file=os.path.basename(f), seconds=round(secs, 2), **stats(g, n, p["threshold"])))
res["rows"] = rows
# the pixel-centre variant the preview uses = numpy_preview
p = pio.read_paper({files[3]!r})
g = gg.render(p, 64, "uv", offset=0.5)
n, n_r = pv.numpy_preview(p, 64)
res["centres"] = stats(g, dict(pptbf=n, random=n_r), p["threshold"])
# the authors' tables against the oracle (the kernel's own output)
authors = tabs.load_tables({str(shared_dir / "reference" / "tables")!r})
orows = []
for pf, npz in {oracle!r}:
    p = pio.read_paper(pf)
    g = gg.render(p, 256, "paper", tables=authors)
    ov = np.load(npz)["pptbf"]
    m = float(np.max(ov))
    orows.append(dict(file=os.path.basename(pf),
                      within=float(np.mean(np.abs(g["pptbf"] - ov) <= 1e-4 * m))))
res["oracle"] = orows
print("RESULT " + json.dumps(res))
"""
    r = _result(_run(code, tmp_path, repo_root))
    print(json.dumps(r, indent=1))
    assert r["before"] is False and r["uses_gpu_before"] is False, r
    assert r["preview_before_is_numpy"], r
    assert r["after"] is True and r["uses_gpu_after"] is True, r
    assert len(r["rows"]) == N_FILES
    for row in r["rows"]:
        assert row["nan"] == 0, row
        assert row["within"] >= 0.999 and row["random"] >= 0.999, row
        assert row["mask"] >= 0.995, row
    c = r["centres"]
    assert c["within"] >= 0.999 and c["random"] >= 0.999 and c["mask"] >= 0.995, c
    assert len(r["oracle"]) == 3
    for row in r["oracle"]:
        assert row["within"] >= 0.999, row


def test_preview_refreshes_on_the_gpu(repo_root, shared_dir, tmp_path):
    files = param_files(shared_dir, N_FILES)
    code = f"""
SIZE = 128
H.enable(REPO, preview_resolution=256)
gg = H.sub("addon.blender.gpu_glsl"); pv = H.sub("addon.blender.preview")
pio = H.sub("addon.core.params_io"); eq = H.sub("addon.core.equalize")
prefs = bpy.context.preferences.addons[H.MODULE].preferences
scene, node = H.eevee_scene(SIZE)
r = scene.render
H.set_params(node, pio.read_paper({files[2]!r}))
bpy.ops.render.render(write_still=False)        # the first render initialises the GPU
assert gg.available()
pv.simulate_ui(True)

def event_loop(timeout=600):
    # what Blender's event loop does with the timer: call it, wait what it returns
    t0 = time.perf_counter(); ticks = []
    while pv.pending() and time.perf_counter() - t0 < timeout:
        a = time.perf_counter()
        delay = pv.tick()
        ticks.append(time.perf_counter() - a)
        if delay is None:
            break
        time.sleep(min(delay, 0.05))
    return dict(latency=round(time.perf_counter() - t0, 3), ticks=len(ticks),
                worst_tick=round(max(ticks or [0]), 3))

CH = {{n: k for k, n in enumerate(H.sub("addon.core.evaluators").CELL_CHANNELS)}}
def change(f):
    img = node.node_tree.nodes["Preview"].image
    before = H.image_pixels(img).copy()
    counts = dict(pv.render_counts)
    H.set_params(node, pio.read_paper(f))
    bpy.context.view_layer.update()              # depsgraph_update_post -> debounced refresh
    dirty = bool(pv._dirty)
    loop = event_loop()
    img = node.node_tree.nodes["Preview"].image
    after = H.image_pixels(img)
    cells = H.image_pixels(node.node_tree.nodes["Cells"].image)
    ref, ref_r, ref_c = pv.numpy_preview(pv.node_params(node), img.size[0], cells=True)
    m = float(np.max(ref))
    near = lambda a, b: float(np.mean(np.abs(a - b) <= 1e-4))
    new = {{k: pv.render_counts[k] - counts.get(k, 0) for k in pv.render_counts}}
    return dict(file=os.path.basename(f), dirty=dirty, size=list(img.size), renders=new,
                changed=float(np.mean(after[..., 0] != before[..., 0])),
                within=float(np.mean(np.abs(after[..., 0] - ref) <= 1e-4 * m)),
                random=near(cells[..., 0], ref_r),
                cell_id=float(np.mean(cells[..., 1] == ref_c[CH["cell_id"]])),
                cell_position=min(near(cells[..., 2], ref_c[CH["cell_position_x"]]),
                                  near(cells[..., 3], ref_c[CH["cell_position_y"]])),
                cell_uv=min(near(after[..., 1], ref_c[CH["cell_uv_x"]]),
                            near(after[..., 2], ref_c[CH["cell_uv_y"]])),
                edge_distance=near(after[..., 3], ref_c[CH["edge_distance"]]),
                signature_current=node.preview_signature.endswith("|256"), **loop)

res = dict(gpu=[change(f) for f in {files[5:8]!r}])
prefs.preview_backend = "NUMPY"
res["numpy"] = change({files[9]!r})
prefs.preview_backend = "AUTO"
res["gpu_again"] = change({files[11]!r})
pv.simulate_ui(False)
# EEVEE shows the GPU-rendered preview: = numpy at the render's pixel centres
bpy.ops.render.render(write_still=False)
px = H.render_result_pixels(scene)
img = node.node_tree.nodes["Preview"].image
ref, ref_r = pv.numpy_preview(pv.node_params(node), img.size[0])
def at_centres(a):   # the 256² image sampled (bilinear) at (i + 0.5)/128: mean of 2 x 2 texels
    return 0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2])
def closest_candidates(a):   # Closest at (i + 0.5)/128 = a texel corner: one of the 2 x 2 texels
    return np.stack([a[0::2, 0::2], a[1::2, 0::2], a[0::2, 1::2], a[1::2, 1::2]])
ref_raw, ref_rnd = at_centres(ref), closest_candidates(ref_r)
params = pv.node_params(node)
segs = eq.segments(*eq.curve_points(pv._samples[pv.params_signature(params)][0], params["threshold"]))
ref_mask = eq.mask(eq.apply(segs, ref_raw), params["threshold"])
tol = lambda a: 1e-3 * np.maximum(1.0, np.abs(a))     # the render buffer is half float
res["eevee"] = dict(
    raw_ok=float(np.mean(np.abs(px[..., 0] - ref_raw) <= tol(ref_raw))),
    random_ok=float(np.mean(np.any(np.abs(px[..., 1] - ref_rnd) <= tol(ref_rnd), axis=0))),
    mask_equal=float(np.mean((px[..., 2] > 0.5) == (ref_mask > 0.5))),
    mask_white=float(np.mean(px[..., 2] > 0.5)), ref_white=float(np.mean(ref_mask > 0.5)))
# a shader the driver rejects (a real compile error): GPUUnavailable, then numpy from there on
try:
    gg.shader({{"PPTBF_SPEC_TILING": "("}})
    res["bad_shader"] = "compiled"
except gg.GPUUnavailable as ex:
    res["bad_shader"] = "unavailable"
res["available_after_failure"] = gg.available()
pv.simulate_ui(True)
res["after_failure"] = change({files[13]!r})
print("RESULT " + json.dumps(res))
"""
    r = _result(_run(code, tmp_path, repo_root))
    print(json.dumps(r, indent=1))
    for row in r["gpu"] + [r["gpu_again"]]:
        assert row["dirty"], row
        # one 128² sample and one 256² image, both on the GPU
        assert row["renders"].get("glsl", 0) == 2 and row["renders"].get("numpy", 0) == 0, row
        assert row["size"] == [256, 256] and row["signature_current"], row
        assert row["changed"] > 0.5, row
        assert row["within"] >= 0.999 and row["random"] >= 0.999, row
        assert row["cell_id"] >= 0.999 and row["cell_position"] >= 0.999, row
        assert row["cell_uv"] >= 0.999 and row["edge_distance"] >= 0.999, row
    row = r["numpy"]
    assert row["renders"].get("numpy", 0) == 2 and row["renders"].get("glsl", 0) == 0, row
    assert row["changed"] > 0.5 and row["within"] == 1.0 and row["random"] == 1.0, row
    assert row["cell_id"] == 1.0 and row["cell_uv"] == 1.0 and row["edge_distance"] == 1.0, row
    assert r["bad_shader"] == "unavailable" and r["available_after_failure"] is False, r
    row = r["after_failure"]      # never pink, never black: the CPU reference takes over
    assert row["renders"].get("numpy", 0) == 2 and row["renders"].get("glsl", 0) == 0, row
    assert row["changed"] > 0.5 and row["within"] == 1.0, row
    e = r["eevee"]
    assert e["raw_ok"] >= 0.999 and e["random_ok"] >= 0.999, e
    assert e["mask_equal"] >= 0.995, e
    assert abs(e["mask_white"] - e["ref_white"]) <= 0.005, e
