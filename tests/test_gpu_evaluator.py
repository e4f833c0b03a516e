# SPDX-License-Identifier: GPL-3.0-or-later
"""The GLSL evaluator of the bake engine in Blender's ``gpu`` module
(``blender.gpu_glsl.BlenderGpuEvaluator``), in a fresh bpy process on Mesa llvmpipe:

(a) ``grid`` at pixel offsets 0 and 0.5 and ``points`` (the ``PPTBF_POINTS`` variant: an RG32F
    coordinate texture) = ``NumpyEvaluator`` on two shared files (pave, paveb): >= 99.9 % of
    the values within 1e-4 * max, Random within 1e-4; the points of ``grid_coords`` = the grid;
(b) the periodic mode (``PPTBF_PERIODIC``, period in a second uniform buffer) = numpy's
    periodic mode, and it repeats over the UV square (u vs u + 1, v vs v + 1: random values
    equal, values within 1e-3 * max on >= 99.5 %, as tests/test_bake.py asks of numpy);
(c) ``bake.bake(..., backend=BlenderGpuEvaluator)`` = the numpy backend's mask, mask_aa and
    random images, seamless and not;
(d) ``cells=True`` (the ``PPTBF_CELLS`` variants) = numpy's per-cell channels on one file.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import result_json, run_python
from test_glsl_evaluator import pick_files

pytestmark = [pytest.mark.blender, pytest.mark.gpu]

TESTS_DIR = Path(__file__).resolve().parent
FAMILIES = ("pave", "paveb")   # test_glsl_evaluator.FILES: two cheap builds
MIN_FRACTION = 0.999


def test_blender_gpu_evaluator(repo_root, shared_dir, tmp_path):
    files = pick_files(shared_dir, FAMILIES)
    code = f"""
import json, os, sys
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
H.enable({str(repo_root)!r})
gg = H.sub("addon.blender.gpu_glsl"); evs = H.sub("addon.core.evaluators")
gp = H.sub("addon.core.glsl_params"); pio = H.sub("addon.core.params_io")
per_mod = H.sub("addon.core.periodic"); bake = H.sub("addon.core.bake")
image_io = H.sub("addon.core.image_io")
gg.ensure_context()
N = 64
F32 = np.float32
def agree(got, ref, rel=1e-4):
    (gv, gr), (nv, nr) = got, ref
    tol = rel * max(float(np.max(nv)), 1e-30)
    return [float(np.mean(np.abs(gv - nv) <= tol)), float(np.mean(np.abs(gr - nr) <= 1e-4)),
            int(np.isnan(gv).sum()), list(gv.shape) == list(nv.shape) and gv.dtype == F32]
rng = np.random.default_rng(3)
# multiples of 1/4096: u + 1 is exact (the repeat checks)
u = (rng.integers(0, 4096, 3000) / 4096).astype(F32); v = (rng.integers(0, 4096, 3000) / 4096).astype(F32)
res = dict(rows=[], bake=[])
for f in {files!r}:
    name = os.path.basename(f)
    p = pio.read_paper(f)
    z = gp.zoom_for(p, N, "uv")
    ev = gg.BlenderGpuEvaluator(p, z); ref = evs.NumpyEvaluator(p, z)
    for off in (0.0, 0.5):
        res["rows"].append([name, f"grid {{off}}", *agree(ev.grid(N, 9, 41, off), ref.grid(N, 9, 41, off))])
    res["rows"].append([name, "points", *agree(ev.points(u, v), ref.points(u, v))])
    gu, gvv = evs.grid_coords(N, 3, 11, 0.5)
    a, b = ev.points(np.ascontiguousarray(gu), np.ascontiguousarray(gvv)), ev.grid(N, 3, 11, 0.5)
    res["rows"].append([name, "points = grid", float(np.mean(a[0] == b[0])), float(np.mean(a[1] == b[1])), 0, a[0].shape == (8, N)])
    p2, z2, _ = per_mod.snap_seamless(p, z)
    per = per_mod.uv_period(p2, z2)
    evp = gg.BlenderGpuEvaluator(p2, z2, period=per); refp = evs.NumpyEvaluator(p2, z2, period=per)
    res["rows"].append([name, "periodic grid", *agree(evp.grid(N, 0, N, 0.5), refp.grid(N, 0, N, 0.5))])
    base = evp.points(u, v)
    res["rows"].append([name, "periodic points", *agree(base, refp.points(u, v))])
    # up to the float32 rounding of the geometry, as numpy's periodic mode (test_bake.py)
    res["rows"].append([name, "repeat u+1", *agree(evp.points(u + F32(1), v), base, 1e-3)])
    res["rows"].append([name, "repeat v+1", *agree(evp.points(u, v + F32(1)), base, 1e-3)])
for seamless in (False, True):
    p = pio.read_paper({files[0]!r})
    imgs = {{}}
    for label, backend in (("glsl", gg.BlenderGpuEvaluator), ("numpy", "numpy")):
        out = os.path.join({str(tmp_path)!r}, f"{{label}}_{{seamless}}")
        os.makedirs(out)
        r = bake.bake(p, N, "mask,mask_aa,random", out, fmt="exr", seamless=seamless,
                      backend=backend, tile_rows=24)
        imgs[label] = {{k: image_io.read_image(path)[0][..., 0].astype(F32) for k, path in r.files.items()}}
    for k in imgs["numpy"]:
        g, n = imgs["glsl"][k], imgs["numpy"][k]
        res["bake"].append([k, seamless, list(g.shape), float(np.mean(np.abs(g - n) <= 1e-3))])
print("RESULT " + json.dumps(res))
"""
    proc = run_python(code, cwd=tmp_path, isolate_blender=tmp_path / "blender_user", timeout=1500)
    r = result_json(proc)
    print(json.dumps(r, indent=1))
    assert len(r["rows"]) == 2 * 8
    for name, what, within, rand, nans, shape_ok in r["rows"]:
        assert nans == 0 and shape_ok, (name, what)
        low = 0.995 if what.startswith("repeat") else MIN_FRACTION   # values within 1e-3 there
        assert within >= low and rand >= MIN_FRACTION, (name, what, within, rand)
        if what == "points = grid":
            assert within == 1.0 and rand == 1.0, (name, what)
    assert len(r["bake"]) == 6
    for label, seamless, shape, same in r["bake"]:
        assert shape == [64, 64] and same >= 0.995, (label, seamless, same)


def test_blender_gpu_evaluator_cells(repo_root, shared_dir, tmp_path):
    """``BlenderGpuEvaluator(..., cells=True)`` (the ``PPTBF_CELLS`` variants: two more images)
    = numpy's per-cell channels on one file (pave, cellular window): grid band at offset 0.5,
    points, and the periodic grid; Cell ID equal on >= 99.9 %, the other channels within 1e-4;
    value and random bitwise those of the plain build."""
    f = pick_files(shared_dir, ("pave",))[0]
    code = f"""
import json, sys
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
H.enable({str(repo_root)!r})
gg = H.sub("addon.blender.gpu_glsl"); evs = H.sub("addon.core.evaluators")
gp = H.sub("addon.core.glsl_params"); pio = H.sub("addon.core.params_io")
per_mod = H.sub("addon.core.periodic")
gg.ensure_context()
N = 64
def agree(got, ref):
    gc, nc = got[2], ref[2]
    head = [list(gc.shape) == list(nc.shape), int(np.isnan(gc).sum()), float(np.mean(gc[0] == nc[0]))]
    return head + [float(np.mean(np.abs(gc[c] - nc[c]) <= 1e-4)) for c in range(1, 6)]
p = pio.read_paper({f!r})
z = gp.zoom_for(p, N, "uv")
rows = []
ev = gg.BlenderGpuEvaluator(p, z, cells=True); ref = evs.NumpyEvaluator(p, z, cells=True)
g = ev.grid(N, 9, 41, 0.5)
rows.append(["grid", len(g)] + agree(g, ref.grid(N, 9, 41, 0.5)))
plain = gg.BlenderGpuEvaluator(p, z).grid(N, 9, 41, 0.5)
same = bool(np.array_equal(plain[0], g[0]) and np.array_equal(plain[1], g[1]))
rng = np.random.default_rng(4)
u, v = rng.random(700, dtype=np.float32), rng.random(700, dtype=np.float32)
pt = ev.points(u, v)
rows.append(["points", len(pt)] + agree(pt, ref.points(u, v)))
p2, z2, per, _ = per_mod.tileable(p, z)
evp = gg.BlenderGpuEvaluator(p2, z2, period=per, cells=True)
refp = evs.NumpyEvaluator(p2, z2, period=per, cells=True)
g = evp.grid(N, 0, 24, 0.5)
rows.append(["periodic grid", len(g)] + agree(g, refp.grid(N, 0, 24, 0.5)))
print("RESULT " + json.dumps(dict(rows=rows, same=same)))
"""
    proc = run_python(code, cwd=tmp_path, isolate_blender=tmp_path / "blender_user", timeout=900)
    r = result_json(proc)
    print(json.dumps(r, indent=1))
    assert r["same"], "value / random of the CELLS build differ from the plain build"
    assert len(r["rows"]) == 3
    for what, n, shape_ok, nans, ids, *chans in r["rows"]:
        assert n == 3 and shape_ok and nans == 0, what
        assert ids >= MIN_FRACTION and min(chans) >= MIN_FRACTION, (what, ids, chans)
