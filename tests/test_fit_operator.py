# SPDX-License-Identifier: GPL-3.0-or-later
"""``pptbf.fit_image`` (addon/blender/operators/fit.py) in fresh bpy processes.

* a shared oracle binary loaded as an image data-block, fitted synchronously (background
  mode runs ``INVOKE_DEFAULT`` synchronously, as ``pptbf.bake`` does): the node gets the
  parameters of the saved user preset, whose structure is within 2x the floor and closer
  than the best built-in preset (computed here, outside Blender);
* the modal path's worker job (``FitJob``), cancelled half way: no result, node unchanged;
* errors: a missing data-block or file is a one-line report, nothing saved.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import result_json as _result, run_python

pytestmark = pytest.mark.blender

TESTS_DIR = Path(__file__).resolve().parent
REPO = TESTS_DIR.parent
sys.path.insert(0, str(REPO))

from addon.core.fit import binarize, quality                    # noqa: E402
from addon.core import params_io                                 # noqa: E402

CASE = ("cells", "111357_seg_scrop")


def _run(code, tmp_path, timeout=900):
    prelude = f"""
import json, os, sys, time
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
H.enable({str(REPO)!r}, preview_resolution=256)
P = H.sub("addon.blender.params")
F = H.sub("addon.blender.operators.fit")
lib = H.sub("addon.blender.preset_library")

def material_with_node(name="Mat", preset="bricks"):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:
        mat.use_nodes = True
    node = mat.node_tree.nodes.new(H.NODE)
    mat.node_tree.nodes.active = node
    bpy.ops.pptbf.preset_apply(material=name, preset=preset)
    return mat, node

def user_presets():
    return sorted(p.name for p in lib.list_presets(lib.USER))

def op_error(**kw):
    try:
        bpy.ops.pptbf.fit_image(**kw)
    except RuntimeError as ex:
        return str(ex).strip()
    return None
"""
    return run_python(prelude + code, cwd=tmp_path, isolate_blender=tmp_path / "blender_user",
                      timeout=timeout)


def test_fit_operator_applies_and_saves(oracle_dir, shared_dir, tmp_path):
    cat, name = CASE
    png = oracle_dir / cat / f"{name}.png"
    code = f"""
r = {{}}
mat, node = material_with_node()
img = bpy.data.images.load({str(png)!r})
res = bpy.ops.pptbf.fit_image('INVOKE_DEFAULT', material="Mat", image=img.name, is_mask=True,
                              max_evals=100, time_budget=400, preset_name="Fitted cells")
r["result"] = sorted(res)
r["node"] = P.node_params(node)
r["presets"] = user_presets()
pr = [p for p in lib.list_presets(lib.USER) if p.name == "Fitted cells"][0]
r["preset"] = lib.load(pr)
print("RESULT " + json.dumps(r))
"""
    r = _result(_run(code, tmp_path))
    assert r["result"] == ["FINISHED"]
    assert r["presets"] == ["Fitted cells"]
    assert r["node"] == pytest.approx(r["preset"])
    pix, ch = binarize.read_exemplar(png)
    exemplar = binarize.grey(pix, ch) > 0.5
    fitted = r["preset"]
    assert fitted["threshold"] == pytest.approx(exemplar.mean(), abs=1e-6)
    from addon.core.fit import search
    from addon.core.evaluators import NumpyEvaluator
    mask = search.render_mask(fitted, 256, fitted["threshold"], NumpyEvaluator)
    d_fit = quality.structure_distance(exemplar, mask)
    floor = quality.floor(params_io.read_paper(
        shared_dir / "reference" / "params" / cat / f"{name}.txt"), exemplar)
    preset, _ = quality.best_preset(exemplar)
    assert d_fit / floor <= 2.0 and d_fit < preset, (d_fit, floor, preset)


def test_fit_job_cancel_and_errors(oracle_dir, tmp_path):
    png = oracle_dir / "tilings" / "bricks_seg_scrop.png"
    code = f"""
r = {{}}
mat, node = material_with_node()
before = P.node_params(node)
img = bpy.data.images.load({str(png)!r})
job = F.FitJob(F.image_pixels(img), ("R", "G", "B", "A"), img.name, mask=True,
               backend="numpy", time_budget=300).start()
t0 = time.time()
while job.fraction < 0.1 and not job.done and time.time() - t0 < 120:
    time.sleep(0.05)
r["fraction_at_cancel"] = job.fraction
job.cancel()
job.wait(120)
r["state"] = [job.done, job.cancelled, job.result is None, repr(job.error)]
r["unchanged"] = P.node_params(node) == before
r["missing_image"] = op_error(material="Mat", image="nope")
r["missing_file"] = op_error(material="Mat", filepath=os.path.join(TMP, "missing.png"))
r["presets"] = user_presets()
print("RESULT " + json.dumps(r))
""".replace("TMP", repr(str(tmp_path)))
    r = _result(_run(code, tmp_path))
    assert 0.0 < r["fraction_at_cancel"] < 1.0
    assert r["state"] == [True, True, True, "None"]
    assert r["unchanged"]
    assert "no image data-block named 'nope'" in r["missing_image"]
    assert "\n" not in r["missing_image"]
    assert "missing.png" in r["missing_file"] and "does not exist" in r["missing_file"]
    assert r["presets"] == []
