# SPDX-License-Identifier: GPL-3.0-or-later
"""The pixel-centre convention of uv-domain bakes against Blender's own bake (issue 9).

Cycles' EMIT bake of the PPTBF Texture node (OSL) evaluates pixel (i, j) at the pixel centre
(plus a 0.001-pixel nudge of its rasteriser); the extension's bake samples ((i + 0.5)/N,
(j + 0.5)/N) in the uv domain. A baked map applied as an Image Texture then sits on the
procedural: both bakes agree pixel for pixel, where the old i/N convention was half a texel
off.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from addon.core import bake, evaluator, evaluators, image_io, params_io, threshold
from conftest import result_json, run_python

pytestmark = pytest.mark.blender

TESTS_DIR = Path(__file__).resolve().parent
N = 128
PRESETS = ("bricks", "cells")


def _cycles_bakes(repo_root, tmp_path):
    """{preset: (PPTBF, Mask) of the node's Cycles EMIT bake}, via a bpy process."""
    code = f"""
import json, sys
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
H.enable({str(repo_root)!r})
pio = H.sub("addon.core.params_io"); pp = H.sub("addon.core.preset_paths")
S = H.BakeScene({N}, osl=True)
node = S.add_node()
for name in {PRESETS!r}:
    H.set_params(node, pio.read_preset(pp.find(name)))
    S.connect(node.outputs["PPTBF"], node.outputs["Mask"])
    px = S.bake()
    np.save({str(tmp_path)!r} + "/" + name + ".npy", px[..., :2])
print("RESULT " + json.dumps(dict(ok=True)))
"""
    result_json(run_python(code, cwd=tmp_path, isolate_blender=tmp_path / "bu", timeout=900))
    return {name: np.load(tmp_path / f"{name}.npy") for name in PRESETS}


def test_uv_bake_sits_on_cycles_own_bake(repo_root, tmp_path):
    from addon.core import preset_paths
    cycles = _cycles_bakes(repo_root, tmp_path)
    for name in PRESETS:
        p = params_io.read_preset(preset_paths.find(name))
        out = tmp_path / name
        out.mkdir()
        r = bake.bake(p, N, "pptbf,mask", out, backend="numpy")
        raw = image_io.read_image(r.files["pptbf"])[0][..., 0]
        mask = image_io.read_image(r.files["mask"])[0][..., 0] > 0.5
        node_raw, node_mask = cycles[name][..., 0], cycles[name][..., 1] > 0.5
        tol = 1e-3 * float(raw.max())    # Cycles' 0.001-0.002 pixel nudge moves values slightly
        raw_ok = float(np.mean(np.abs(node_raw - raw) <= tol))
        mask_ok = float(np.mean(node_mask == mask))
        # the old convention, (i/N, j/N): half a texel off
        old = evaluators.render_grid(evaluators.NumpyEvaluator(p, evaluator.domain_zoom(p, N)), N)
        old_mask = threshold.binary_quantile(old["pptbf"], p["threshold"]) > 0
        old_ok = float(np.mean(node_mask == old_mask))
        print(f"{name}: raw within 1e-3*max {raw_ok:.4f}, mask equal {mask_ok:.4f} "
              f"(i/N convention: {old_ok:.4f})")
        assert raw_ok >= 0.999, (name, raw_ok)
        assert mask_ok >= 0.995, (name, mask_ok)
        assert old_ok < mask_ok, (name, old_ok, mask_ok)
