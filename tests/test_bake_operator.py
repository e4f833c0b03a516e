# SPDX-License-Identifier: GPL-3.0-or-later
"""``pptbf.bake`` (addon/blender/operators/bake.py) in fresh bpy processes.

* outputs, names, formats and bit depths; images loaded as Non-Color; masks with the
  asked coverage (exact: equal to the quantile mask of the numpy reference);
* cancel: the worker-thread job of the modal path (``BakeJob``, built from the same
  settings by ``build_request``), cancelled half way, leaves no file behind and leaves an
  existing file of the same name untouched. The modal operator itself (timer events, Esc)
  needs a window event loop, which the bpy module does not have: in background mode
  ``INVOKE_DEFAULT`` runs the synchronous path (checked);
* the GPU path (after one render initialised the GPU): the modal path's ``GpuBakeJob``,
  ticked here as the operator's timer does, bakes files equal to the numpy worker's bake of
  the same request (masks bitwise on >= 99.9 % of the pixels, raw values within 1e-4·max),
  in several ticks; cancelled half way it leaves the folder as it was; the operator reports
  backend glsl, and numpy with the preference "CPU (numpy)"; after a shader the driver
  rejects, the GPU job fails cleanly (no file) and the numpy fallback bakes, reported;
* errors: one-line reports (unwritable folder, bad template, ...), nothing written;
* headless: a saved .blend reopened in a fresh process and baked as in docs/baking.md.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from conftest import result_json as _result, run_python

pytestmark = pytest.mark.blender

TESTS_DIR = Path(__file__).resolve().parent


def _run(code: str, tmp_path: Path, repo_root: Path, timeout=600, enable=True):
    prelude = f"""
import json, os, sys, time
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
REPO = {str(repo_root)!r}
TMP = {str(tmp_path)!r}
if {enable!r}:
    H.enable(REPO, preview_resolution=256)
    pio = H.sub("addon.core.params_io")
    ev = H.sub("addon.core.evaluator")
    thr = H.sub("addon.core.threshold")
    P = H.sub("addon.blender.params")
    B = H.sub("addon.blender.operators.bake")

def material_with_node(name="Mat", preset="cells"):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:   # Blender < 5.0
        mat.use_nodes = True
    tree = mat.node_tree
    node = tree.nodes.new(H.NODE)
    tree.nodes.active = node
    if preset:
        bpy.ops.pptbf.preset_apply(material=name, preset=preset)
    return mat, node

def op_error(**kw):
    try:
        bpy.ops.pptbf.bake(**kw)
    except RuntimeError as ex:
        return str(ex).strip()
    return None

def spec(path):
    import OpenImageIO as oiio
    inp = oiio.ImageInput.open(path)
    s = inp.spec()
    out = dict(w=s.width, h=s.height, nch=s.nchannels, fmt=str(s.format))
    inp.close()
    return out
"""
    return run_python(prelude + code, cwd=tmp_path, isolate_blender=tmp_path / "blender_user",
                      timeout=timeout)


def test_bake_outputs_formats_and_colour_space(repo_root, tmp_path):
    code = """
r = {}
mat, node = material_with_node("Rock", "cells")
params = P.node_params(node)
out = os.path.join(TMP, "out"); os.makedirs(out)
N = 256
res = bpy.ops.pptbf.bake('INVOKE_DEFAULT', material="Rock", directory=out, resolution=N,
                         use_mask=True, use_mask_aa=True, mask_coverages="0.3, 0.55",
                         use_equalized=True, use_pptbf=True, use_random=True,
                         file_format='PNG_16', filename_template="{name}_{size}_{output}")
r["invoke_result"] = sorted(res)
r["files"] = sorted(os.listdir(out))
r["specs"] = {f: spec(os.path.join(out, f)) for f in r["files"]}
imgs = {i.name: i for i in bpy.data.images if i.filepath}
r["colour"] = {n: i.colorspace_settings.name for n, i in imgs.items()}
# masks: white fraction and equality with the quantile mask of the numpy reference, at the
# engine's sampling positions (uv domain: pixel centres)
E = H.sub("addon.core.evaluators")
off = H.sub("addon.core.bake").pixel_offset("uv")
val = E.render_grid(E.NumpyEvaluator(params, ev.domain_zoom(params, N, "uv")), N, off)["pptbf"]
r["white"], r["equal"] = {}, {}
for c, lab in ((0.3, "030"), (0.55, "055")):
    px = H.image_pixels(imgs[f"Rock_256_mask_{lab}.png"])[..., 0]
    r["white"][lab] = float(np.mean(px > 0.5))
    r["equal"][lab] = float(np.mean((px > 0.5) == (thr.binary_quantile(val, c) > 0)))
aa = H.image_pixels(imgs["Rock_256_mask_aa_030.png"])[..., 0]
r["aa_mean"] = float(aa.mean())
r["aa_levels"] = int(len(np.unique(np.round(aa * 65535))))
last = B.last_result
r["last"] = [last.size, last.format, last.depth, sorted(last.files)]

# every file format: extension, pixel format, one channel, Non-Color once loaded
r["formats"] = {}
for ident in B.FILE_FORMATS:
    d = os.path.join(TMP, "fmt_" + ident); os.makedirs(d)
    bpy.ops.pptbf.bake(material="Rock", directory=d, resolution=64, outputs="mask@0.4,pptbf",
                       file_format=ident)
    files = sorted(os.listdir(d))
    mask = [f for f in files if "mask" in f][0]
    img = bpy.data.images[mask]
    r["formats"][ident] = dict(files=files, spec=spec(os.path.join(d, mask)),
                              colour=img.colorspace_settings.name,
                              white=float(np.mean(H.image_pixels(img)[..., 0] > 0.5)))

# load_images off: nothing loaded; the default name is the material's
d = os.path.join(TMP, "noload"); os.makedirs(d)
n_before = len(bpy.data.images)
bpy.ops.pptbf.bake(material="Rock", directory=d, resolution=32, load_images=False)
r["noload"] = [sorted(os.listdir(d)), len(bpy.data.images) - n_before]
# re-baking to the same files reloads the loaded images (no duplicates)
bpy.ops.pptbf.bake(material="Rock", directory=out, resolution=N, outputs="mask@0.3",
                   file_format='PNG_16', filename_template="{name}_{size}_{output}")
r["n_mask030_images"] = sum(1 for i in bpy.data.images if i.name.startswith("Rock_256_mask_030"))
# seamless: what moved is reported
d = os.path.join(TMP, "seamless"); os.makedirs(d)
bpy.ops.pptbf.preset_apply(material="Rock", preset="hexagons")
bpy.ops.pptbf.bake(material="Rock", directory=d, resolution=64, outputs="mask", seamless=True)
r["seamless"] = [B.last_result.seamless, sorted(B.last_result.moved)]
# the bake imported Blender's own OpenImageIO: a node added afterwards still compiles its OSL
import OpenImageIO
r["oiio_bundled"] = os.sep + "bpy" + os.sep in OpenImageIO.__file__
mat2, node2 = material_with_node("After", "bricks")
r["node_after_bake"] = P.node_params(node2) == pio.read_preset(os.path.join(REPO, "presets", "bricks.json"))
print("RESULT " + json.dumps(r))
"""
    proc = _run(code, tmp_path, repo_root)
    r = _result(proc)
    assert r["invoke_result"] == ["FINISHED"]     # background: INVOKE_DEFAULT runs synchronously
    expected = sorted(f"Rock_256_{o}.png" for o in (
        "mask_030", "mask_055", "mask_aa_030", "mask_aa_055", "equalized", "pptbf", "random"))
    assert r["files"] == expected
    for f, s in r["specs"].items():
        assert (s["w"], s["h"], s["nch"], s["fmt"]) == (256, 256, 1, "uint16"), (f, s)
    assert set(r["colour"]) >= set(expected)
    assert all(r["colour"][f] == "Non-Color" for f in expected), r["colour"]
    assert r["white"]["030"] == pytest.approx(0.3, abs=0.01)
    assert r["white"]["055"] == pytest.approx(0.55, abs=0.01)
    assert r["equal"] == {"030": 1.0, "055": 1.0}       # the exact quantile mask
    assert r["aa_mean"] == pytest.approx(0.3, abs=0.01) and r["aa_levels"] > 2
    assert r["last"][:3] == [256, "png", 16] and len(r["last"][3]) == 7
    want = {"EXR_HALF": (".exr", "half"), "EXR_FLOAT": (".exr", "float"),
            "PNG_8": (".png", "uint8"), "PNG_16": (".png", "uint16"),
            "TIFF_8": (".tif", "uint8"), "TIFF_16": (".tif", "uint16"),
            "TIFF_FLOAT": (".tif", "float")}
    assert set(r["formats"]) == set(want)
    for ident, f in r["formats"].items():
        ext, fmt = want[ident]
        assert f["files"] == [f"Rock_mask_040{ext}", f"Rock_pptbf{ext}"], (ident, f)
        assert f["spec"]["nch"] == 1 and f["spec"]["fmt"] == fmt, (ident, f)
        assert f["colour"] == "Non-Color", (ident, f)
        assert f["white"] == pytest.approx(0.4, abs=0.01), (ident, f)
    assert r["noload"] == [["Rock_mask.png"], 0]
    assert r["n_mask030_images"] == 1
    assert r["seamless"][0] is True and r["seamless"][1]
    assert "PPTBF: baked 7 files (256x256, png 16-bit)" in proc.stdout + proc.stderr
    assert "pptbf: Rock:" in proc.stdout                 # background progress lines
    assert r["oiio_bundled"] and r["node_after_bake"]
    assert "Python script error" not in proc.stdout + proc.stderr


def test_bake_cancel_leaves_nothing(repo_root, tmp_path):
    code = """
r = {}
mat, node = material_with_node("Mat", "bricks")
out = os.path.join(TMP, "out"); os.makedirs(out)
keep = os.path.join(out, "keep_mask.png")
with open(keep, "wb") as f:
    f.write(b"an older bake")
s = bpy.context.scene.pptbf_bake          # the panel's settings
s.directory = out
s.resolution = 1024
s.use_mask = True
s.use_equalized = True
s.file_format = 'EXR_HALF'
s.bake_name = "keep"
ref = P.find_node(bpy.context, material="Mat")
req = B.build_request(s, ref)
r["request"] = [req.size, req.outputs, req.fmt, req.depth, sorted(os.path.basename(p) for p in req.files().values())]
job = B.BakeJob(req).start()
r["running"] = len(B.running_jobs())
t0 = time.time()
seen = set()
while job.fraction <= 0.0 and not job.done and time.time() - t0 < 120:
    seen |= set(os.listdir(out))
    time.sleep(0.02)
seen |= set(os.listdir(out))
r["fraction_at_cancel"] = job.fraction
r["temp_files_seen"] = sorted(f for f in seen if f.startswith("."))
job.cancel()
job.wait(120)
r["state"] = [job.done, job.cancelled, job.result is None, repr(job.error)]
r["after"] = sorted(os.listdir(out))
r["keep"] = open(keep, "rb").read().decode()
r["running_after"] = len(B.running_jobs())
# the same job run to the end writes the files
job2 = B.BakeJob(B.build_request(s, ref)).start()
job2.wait(600)
r["second"] = [job2.done, job2.cancelled, sorted(os.listdir(out))]
print("RESULT " + json.dumps(r))
"""
    r = _result(_run(code, tmp_path, repo_root))
    assert r["request"] == [1024, ["equalized", "mask"], "exr", "half",
                            ["keep_equalized.exr", "keep_mask.exr"]]
    assert r["running"] == 1
    assert 0.0 < r["fraction_at_cancel"] < 0.9
    assert r["temp_files_seen"], "the engine wrote no temporary file before the cancel"
    assert r["state"] == [True, True, True, "None"]
    assert r["after"] == ["keep_mask.png"]              # no output, no temporary, no scratch
    assert r["keep"] == "an older bake"
    assert r["running_after"] == 0
    assert r["second"][:2] == [True, False]
    assert r["second"][2] == ["keep_equalized.exr", "keep_mask.exr", "keep_mask.png"]


def test_bake_errors(repo_root, tmp_path):
    readonly = tmp_path / "readonly"
    readonly.mkdir()
    if os.geteuid() == 0:          # root writes anywhere: sysfs refuses new files even to root
        readonly = Path("/sys")
    else:
        os.chmod(readonly, 0o555)
    afile = tmp_path / "a_file"
    afile.write_text("x")
    code = f"""
r = {{}}
mat, node = material_with_node("Mat", "cells")
out = os.path.join(TMP, "out"); os.makedirs(out)
ok = dict(material="Mat", resolution=32)
r["readonly"] = op_error(directory={str(readonly)!r}, **ok)
r["not_folder"] = op_error(directory={str(afile)!r}, **ok)
r["cannot_create"] = op_error(directory=os.path.join({str(afile)!r}, "sub"), **ok)
r["unsaved_relative"] = op_error(directory="//textures/", **ok)
r["empty_folder"] = op_error(directory="", **ok)
r["unknown_field"] = op_error(directory=out, filename_template="{{name}}_{{bogus}}", **ok)
r["separator"] = op_error(directory=out, filename_template="sub/{{output}}", **ok)
r["same_file"] = op_error(directory=out, filename_template="{{name}}", use_random=True, **ok)
r["empty_template"] = op_error(directory=out, filename_template="", **ok)
r["unbalanced"] = op_error(directory=out, filename_template="{{name", **ok)
r["no_output"] = op_error(directory=out, use_mask=False, **ok)
r["bad_coverage"] = op_error(directory=out, mask_coverages="0.3, abc", **ok)
r["coverage_range"] = op_error(directory=out, mask_coverages="1.5", **ok)
r["bad_outputs"] = op_error(directory=out, outputs="mask,bogus", **ok)
r["no_material"] = op_error(directory=out, material="Nope")
r["no_node_name"] = op_error(directory=out, material="Mat", node="Nope")
mat2, node2 = material_with_node("Other", None)
r["ambiguous"] = op_error(directory=out)                 # no context, two PPTBF nodes
r["left"] = sorted(os.listdir(out))
print("RESULT " + json.dumps(r))
"""
    proc = _run(code, tmp_path, repo_root)
    r = _result(proc)
    assert r["readonly"] == f"Error: cannot write to output folder '{readonly}': Permission denied"
    assert r["not_folder"] == f"Error: cannot write to output folder '{afile}': it is not a folder"
    assert r["cannot_create"].startswith(f"Error: cannot create output folder '{afile}/sub': ")
    assert "relative to the .blend file, which has not been saved" in r["unsaved_relative"]
    assert r["empty_folder"] == "Error: no output folder given"
    assert r["unknown_field"] == ("Error: template '{name}_{bogus}': unknown field '{bogus}' "
                                  "(use {name}, {output}, {size})")
    assert "contains a path separator" in r["separator"]
    assert "gives the same file" in r["same_file"] and "{output}" in r["same_file"]
    assert "is empty" in r["empty_template"]
    assert r["unbalanced"].startswith("Error: template '{name': ")
    assert r["no_output"].startswith("Error: no output chosen")
    assert r["bad_coverage"] == "Error: mask coverage 'abc' is not a number (write e.g. 0.3, 0.5)"
    assert r["coverage_range"] == "Error: mask coverage 1.5 is outside [0, 1]"
    assert r["bad_outputs"].startswith("Error: unknown output 'bogus'")
    assert r["no_material"] == "Error: no material named 'Nope'"
    assert r["no_node_name"] == "Error: material 'Mat' has no node named 'Nope'"
    assert r["ambiguous"].startswith("Error: 2 PPTBF Texture nodes in the file")
    assert all("\n" not in v for v in r.values() if isinstance(v, str))
    assert r["left"] == []
    assert "Traceback" not in proc.stderr


def test_headless_bake_of_a_saved_file(repo_root, tmp_path):
    """The bpy-module form of ``blender -b scene.blend --python-expr "bpy.ops.pptbf.bake(...)"``
    (docs/user-guide.md): a file saved in one process, baked in another."""
    blend = tmp_path / "scene.blend"
    _run(f"""
mat, node = material_with_node("Bricks", "bricks")
mat.use_fake_user = True              # (a material without users is not saved)
node.inputs["Coverage"].default_value = 0.6
bpy.ops.wm.save_as_mainfile(filepath={str(blend)!r})
""", tmp_path, repo_root)
    code = f"""
import addon_utils
addon_utils.enable("bl_ext.user_default.pptbf", default_set=True)   # (installed by H.enable before)
bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
bpy.ops.pptbf.bake(material="Bricks", outputs="mask,random", resolution=128,
                   directory="//textures/", file_format='PNG_8')
import importlib
bk = importlib.import_module("bl_ext.user_default.pptbf.addon.core.bake")
pio = importlib.import_module("bl_ext.user_default.pptbf.addon.core.params_io")
ref = os.path.join(TMP, "ref"); os.makedirs(ref)
p = dict(pio.read_preset(os.path.join(REPO, "presets", "bricks.json")), threshold=0.6)
bk.bake(p, 128, "mask,random", ref, fmt="png", name="Bricks")
tex = os.path.join(TMP, "textures")
same = {{f: open(os.path.join(tex, f), "rb").read() == open(os.path.join(ref, f), "rb").read()
        for f in sorted(os.listdir(ref))}}
print("RESULT " + json.dumps(dict(files=sorted(os.listdir(tex)), same=same)))
"""
    # the extension is installed (symlink) but not enabled: the bpy module reads no preferences
    r = _result(_run("H.install(REPO)\n" + code, tmp_path, repo_root, enable=False))
    assert r["files"] == ["Bricks_mask.png", "Bricks_random.png"]
    assert r["same"] == {"Bricks_mask.png": True, "Bricks_random.png": True}


# --- the GPU path (issue 9): GLSL in Blender's gpu module, band by band in timer ticks -------

GPU_BAKE_CODE = """
r = {}
gg = H.sub("addon.blender.gpu_glsl")
prefs = bpy.context.preferences.addons[H.MODULE].preferences
mat, node = material_with_node("Mat", "cells")
s = bpy.context.scene.pptbf_bake              # the panel's settings
s.use_mask = s.use_pptbf = s.use_random = True
s.file_format = 'EXR_FLOAT'
s.resolution = 512
ref = P.find_node(bpy.context, material="Mat")

def request(sub, name="gpu"):
    folder = os.path.join(TMP, sub)
    os.makedirs(folder, exist_ok=True)
    s.directory, s.bake_name = folder, name
    return B.build_request(s, ref)

def read(path):
    import OpenImageIO as oiio
    inp = oiio.ImageInput.open(path)
    px = inp.read_image("float")
    inp.close()
    return np.asarray(px, np.float32)[..., 0]

def ticked(job):
    # the modal operator's timer, played here: one step per tick, the event loop in between;
    # budget 0 = one band per tick (what a tick does on a slow GPU; any GPU takes several)
    fractions, t0 = [], time.time()
    while not job.done and time.time() - t0 < 600:
        job.step(0.0)
        fractions.append(job.fraction)
        time.sleep(0.002)
    return fractions

# background mode before the GPU is initialised: numpy, whatever the preference
r["before"] = [prefs.bake_backend, B.gpu_backend() is None, type(B.new_job(request("x"))).__name__]
gg.ensure_context()
r["gpu_backend"] = B.gpu_backend() is gg.BlenderGpuEvaluator

# the modal path's GPU job, ticked with the operator's budget
job = B.new_job(request("gpu")).start()
r["job"] = [type(job).__name__, len(B.running_jobs())]
fr = ticked(job)
r["ticks"], r["monotonic"] = job.ticks, all(a <= b for a, b in zip(fr, fr[1:]))
r["mid_tick"] = any(0.0 < f < 1.0 for f in fr)
r["gpu_state"] = [job.done, job.cancelled, repr(job.error), job.gpu_error,
                  job.result.backend if job.result else None, len(B.running_jobs())]
# the numpy worker thread of the same request
njob = B.BakeJob(request("numpy")).start()
njob.wait(600)
r["numpy_state"] = [njob.done, repr(njob.error), njob.result.backend]
r["files"] = [sorted(os.listdir(os.path.join(TMP, d))) for d in ("gpu", "numpy")]
r["agree"] = {}
for out in ("mask", "pptbf", "random"):
    g, n = (read(os.path.join(TMP, d, f"gpu_{out}.exr")) for d in ("gpu", "numpy"))
    same = (g == n) if out == "mask" else (np.abs(g - n) <= 1e-4 * float(np.max(n)))
    r["agree"][out] = [float(np.mean(same)), int(np.isnan(g).sum()), list(g.shape)]
r["mask_white"] = [float(np.mean(read(os.path.join(TMP, "gpu", "gpu_mask.exr")) > 0.5)),
                   P.node_params(node)["threshold"]]

# cancel half way (Esc): the generator is closed, the folder is as it was
keep = os.path.join(TMP, "cancel", "keep_mask.exr")
os.makedirs(os.path.dirname(keep))
with open(keep, "wb") as f:
    f.write(b"an older bake")
job = B.new_job(request("cancel", "keep")).start()
seen = set()
while job.fraction < 0.3 and not job.done:
    job.step(0.0)                                # one band per tick
    seen |= set(os.listdir(os.path.dirname(keep)))
r["cancel_at"] = [job.fraction, job.ticks, sorted(f for f in seen if f.startswith("."))]
job.cancel()
r["cancelled"] = [job.done, job.cancelled, job.result is None, len(B.running_jobs()),
                  sorted(os.listdir(os.path.dirname(keep))), open(keep, "rb").read().decode()]

# the operator (synchronous here) bakes on the GPU and says so; "CPU (numpy)" keeps numpy
for pref in ('AUTO', 'NUMPY'):
    prefs.bake_backend = pref
    d = os.path.join(TMP, "op_" + pref); os.makedirs(d)
    bpy.ops.pptbf.bake(material="Mat", directory=d, resolution=64, outputs="mask",
                       bake_name="op", load_images=False)
    r["op_" + pref] = [B.last_result.backend, sorted(os.listdir(d))]
prefs.bake_backend = 'AUTO'

# a GPU failure (a shader the driver rejects: the GPU is off for the session) falls back to
# the numpy worker with a one-line report; the GPU job left nothing behind
try:
    gg.shader({"PPTBF_SPEC_TILING": "("})
except gg.GPUUnavailable:
    pass
r["after_reject"] = B.gpu_backend() is None
failed = B.GpuBakeJob(request("fail"), gg.BlenderGpuEvaluator).run()
r["failed"] = [failed.done, bool(failed.gpu_error), "\\n" not in (failed.gpu_error or ""),
               repr(failed.error), sorted(os.listdir(os.path.join(TMP, "fail")))]
reports = []
back = B.fallback(failed, lambda kind, msg: reports.append([sorted(kind), msg])).start()
back.wait(600)
r["fallback"] = [type(back).__name__, back.result.backend, reports,
                 sorted(os.listdir(os.path.join(TMP, "fail")))]
print("RESULT " + json.dumps(r))
"""


def test_gpu_bake_in_ticks_matches_numpy(repo_root, tmp_path):
    proc = _run(GPU_BAKE_CODE, tmp_path, repo_root)
    r = _result(proc)
    assert r["before"] == ["AUTO", True, "BakeJob"]
    assert r["gpu_backend"]
    assert r["job"] == ["GpuBakeJob", 1]
    assert r["ticks"] >= 3 and r["monotonic"] and r["mid_tick"], r
    assert r["gpu_state"] == [True, False, "None", None, "glsl", 0]
    assert r["numpy_state"] == [True, "None", "numpy"]
    want = ["gpu_mask.exr", "gpu_pptbf.exr", "gpu_random.exr"]
    assert r["files"] == [want, want]                    # no temporary, no scratch left
    for out, (frac, nans, shape) in r["agree"].items():
        assert frac >= 0.999 and nans == 0 and shape == [512, 512], (out, frac, nans)
    assert r["mask_white"][0] == pytest.approx(r["mask_white"][1], abs=0.01)   # the coverage
    frac, ticks, temps = r["cancel_at"]
    assert 0.0 < frac < 0.9 and ticks >= 2 and temps, r["cancel_at"]
    assert r["cancelled"] == [True, True, True, 0, ["keep_mask.exr"], "an older bake"]
    assert r["op_AUTO"] == ["glsl", ["op_mask.png"]]
    assert r["op_NUMPY"] == ["numpy", ["op_mask.png"]]
    reports = [line.rsplit(", ", 1)[-1] for line in (proc.stdout + proc.stderr).splitlines()
               if "PPTBF: baked 1 file (64x64, png 16-bit)" in line]
    assert reports == ["backend glsl", "backend numpy"]      # the operator says which baked
    assert r["after_reject"]
    assert r["failed"] == [True, True, True, "None", []]
    kind, msg = r["fallback"][2][0]
    assert r["fallback"][:2] == ["BakeJob", "numpy"] and kind == ["WARNING"]
    assert msg.startswith("PPTBF: the GPU bake failed (") and "\n" not in msg
    assert r["fallback"][3] == want
    assert "Traceback" not in proc.stderr
