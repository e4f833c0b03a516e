"""`python -m addon render|bake --backend ...`: every backend writes the same maps as numpy,
through the same bake engine (bands, seamless, mask_aa, coverage masks)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from addon import backends
from addon.core import image_io

FILES = ["cells/111357_seg_scrop", "tilings/bricks_seg_scrop", "dots/TexturesCom_ConcreteFloors0082_2_S_seg_scrop"]


def _render(repo_root, params, out, *extra):
    cmd = [sys.executable, "-m", "addon", "render", str(params), "--size", "96", "--out", str(out), *extra]
    proc = subprocess.run(cmd, cwd=repo_root, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return dict(np.load(out))


@pytest.mark.blender
@pytest.mark.parametrize("backend", [b for b in backends.NAMES if b not in ("numpy", "auto")])
@pytest.mark.parametrize("name", FILES)
def test_backend_equals_numpy(backend, name, shared_dir, repo_root, tmp_path):
    params = shared_dir / "reference" / "params" / f"{name}.txt"
    ref = _render(repo_root, params, tmp_path / "numpy.npz", "--backend", "numpy")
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
from addon import backends
cls, name = backends.resolve("auto")
res = dict(entry=cls.__name__, name=name)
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
                         "--quiet", "--backend", "numpy"])
print("RESULT " + json.dumps(res))
"""
    r = result_json(run_python(code, cwd=tmp_path, isolate_blender=tmp_path / "bu", timeout=900))
    assert r == {"entry": "BlenderGpuEvaluator", "name": "glsl", "render_rc": 0, "bake_rc": 0,
                 "bake_np_rc": 0}, r
    ref = _render(repo_root, params, tmp_path / "numpy.npz", "--backend", "numpy")
    got = dict(np.load(tmp_path / "glsl.npz"))
    mx = float(ref["pptbf"].max())
    assert np.mean(np.abs(got["pptbf"] - ref["pptbf"]) <= 1e-4 * mx) >= 0.999
    assert np.mean(np.abs(got["random"] - ref["random"]) <= 1e-4) >= 0.999
    assert np.mean(got["binary"] == ref["binary"]) >= 0.995
    for name in ("pptbf", "mask"):
        a = sorted((tmp_path / "bake_glsl").glob(f"*{name}*.exr"))
        b = sorted((tmp_path / "bake_np").glob(f"*{name}*.exr"))
        assert len(a) == 1 and len(b) == 1, (a, b)
        ia, ib = image_io.read_image(str(a[0]))[0], image_io.read_image(str(b[0]))[0]
        tol = 1e-4 * float(np.max(ib)) if name == "pptbf" else 0.5
        assert np.mean(np.abs(ia - ib) <= tol) >= (0.999 if name == "pptbf" else 0.995), name


ENGINE_OUTPUTS = "pptbf,random,mask@0.4,mask_aa@0.6"


def _bake(repo_root, params, out, backend, *extra):
    cmd = [sys.executable, "-m", "addon", "bake", "--params", str(params), "--size", "64",
           "--outputs", ENGINE_OUTPUTS, "--out", str(out), "--tile-rows", "24", "--quiet",
           "--backend", backend, "--name", "x", *extra]
    proc = subprocess.run(cmd, cwd=repo_root, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert f", {backend}, " in proc.stdout, proc.stdout      # the backend that baked is printed
    return {f.name[2:].split(".")[0]: image_io.read_image(str(f))[0][..., 0]
            for f in sorted(out.iterdir())}


@pytest.mark.blender
@pytest.mark.parametrize("seamless", [False, True])
@pytest.mark.parametrize("backend", ["glsl", "osl"])
def test_engine_bakes_every_output_on_every_backend(backend, seamless, shared_dir, repo_root,
                                                    tmp_path):
    """The same pixels (pixel centres, bands of 24 rows, periodic mode, mask_aa supersamples)
    through the one engine: every backend's maps equal numpy's."""
    params = shared_dir / "reference" / "params" / f"{FILES[1]}.txt"
    extra = ("--seamless",) if seamless else ()
    ref = _bake(repo_root, params, tmp_path / "numpy", "numpy", *extra)
    got = _bake(repo_root, params, tmp_path / backend, backend, *extra)
    assert sorted(got) == sorted(ref) == ["mask_040", "mask_aa_060", "pptbf", "random"]
    mx = float(ref["pptbf"].max())
    assert np.mean(np.abs(got["pptbf"] - ref["pptbf"]) <= 1e-4 * mx) >= 0.999
    assert np.mean(np.abs(got["random"] - ref["random"]) <= 1e-4) >= 0.999
    assert np.mean(got["mask_040"] == ref["mask_040"]) >= 0.995
    assert np.mean(np.abs(got["mask_aa_060"] - ref["mask_aa_060"]) <= 0.25) >= 0.995
