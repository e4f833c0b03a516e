"""`python -m addon render --backend ...`: every backend writes the same maps as numpy."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from addon import cli

FILES = ["cells/111357_seg_scrop", "tilings/bricks_seg_scrop", "dots/TexturesCom_ConcreteFloors0082_2_S_seg_scrop"]


def _render(repo_root, params, out, *extra):
    cmd = [sys.executable, "-m", "addon", "render", str(params), "--size", "96", "--out", str(out), *extra]
    proc = subprocess.run(cmd, cwd=repo_root, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return dict(np.load(out))


@pytest.mark.blender
@pytest.mark.parametrize("backend", [b for b in cli.BACKENDS if b != "numpy"])
@pytest.mark.parametrize("name", FILES)
def test_backend_equals_numpy(backend, name, shared_dir, repo_root, tmp_path):
    params = shared_dir / "reference" / "params" / f"{name}.txt"
    ref = _render(repo_root, params, tmp_path / "numpy.npz")
    got = _render(repo_root, params, tmp_path / f"{backend}.npz", "--backend", backend)
    mx = float(ref["pptbf"].max())
    assert np.mean(np.abs(got["pptbf"] - ref["pptbf"]) <= 1e-4 * mx) >= 0.999
    assert np.mean(np.abs(got["random"] - ref["random"]) <= 1e-4) >= 0.999
    assert np.mean(got["binary"] == ref["binary"]) >= 0.995


@pytest.mark.blender
def test_glsl_inside_blender_uses_the_gpu_module(shared_dir, repo_root, tmp_path):
    """Run inside Blender (the bpy module, background mode), `render`/`bake --backend glsl`
    evaluate in Blender's gpu module (the GPU context comes from a Workbench render) and
    write the same maps as numpy."""
    from conftest import result_json, run_python
    params = shared_dir / "reference" / "params" / f"{FILES[0]}.txt"
    code = f"""
import json, os, runpy, sys
sys.path.insert(0, {str(repo_root)!r})
import bpy
import numpy as np
from addon import cli
fn = cli.BACKENDS["glsl"]()
res = dict(entry=fn.glsl_entry)
def run(argv):
    sys.argv = ["addon", *argv]
    try:
        runpy.run_module("addon", run_name="__main__")
    except SystemExit as ex:
        return ex.code
    return 0
out = {str(tmp_path)!r}
os.makedirs(os.path.join(out, "bake_glsl")); os.makedirs(os.path.join(out, "bake_np"))
res["render_rc"] = run(["render", {str(params)!r}, "--size", "96", "--backend", "glsl",
                        "--out", os.path.join(out, "glsl.npz")])
res["bake_rc"] = run(["bake", "--params", {str(params)!r}, "--size", "96", "--outputs",
                      "pptbf,mask", "--backend", "glsl", "--format", "exr", "--out",
                      os.path.join(out, "bake_glsl"), "--quiet"])
res["bake_np_rc"] = run(["bake", "--params", {str(params)!r}, "--size", "96", "--outputs",
                         "pptbf,mask", "--format", "exr", "--out", os.path.join(out, "bake_np"),
                         "--quiet"])
print("RESULT " + json.dumps(res))
"""
    r = result_json(run_python(code, cwd=tmp_path, isolate_blender=tmp_path / "bu", timeout=900))
    assert r == {"entry": "blender-gpu", "render_rc": 0, "bake_rc": 0, "bake_np_rc": 0}, r
    ref = _render(repo_root, params, tmp_path / "numpy.npz")
    got = dict(np.load(tmp_path / "glsl.npz"))
    mx = float(ref["pptbf"].max())
    assert np.mean(np.abs(got["pptbf"] - ref["pptbf"]) <= 1e-4 * mx) >= 0.999
    assert np.mean(np.abs(got["random"] - ref["random"]) <= 1e-4) >= 0.999
    assert np.mean(got["binary"] == ref["binary"]) >= 0.995
    from addon.core import image_io
    for name in ("pptbf", "mask"):
        a = sorted((tmp_path / "bake_glsl").glob(f"*{name}*.exr"))
        b = sorted((tmp_path / "bake_np").glob(f"*{name}*.exr"))
        assert len(a) == 1 and len(b) == 1, (a, b)
        ia, ib = image_io.read_image(str(a[0]))[0], image_io.read_image(str(b[0]))[0]
        tol = 1e-4 * float(np.max(ib)) if name == "pptbf" else 0.5
        assert np.mean(np.abs(ia - ib) <= tol) >= (0.999 if name == "pptbf" else 0.995), name
