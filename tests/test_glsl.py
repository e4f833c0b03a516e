# SPDX-License-Identifier: GPL-3.0-or-later
"""The GLSL library (glsl/pptbf_lib.glsl): compiles for OpenGL and Vulkan, reproduces the
spec's test vectors exactly and the authors' kernel (the oracle maps) per file.

GPU tests run the library on the local OpenGL 4.3+ implementation through moderngl (EGL,
headless; Mesa llvmpipe on the reference machines) and are skipped when moderngl or a context
is unavailable; the glslang tests are skipped without ``glslangValidator``. Per-file agreement
figures are printed (``pytest -s``) and summarised by ``test_oracle_summary``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import glsl_helpers

from addon.core import glsl_params
from addon.core.params_io import read_paper

REPO = Path(__file__).resolve().parent.parent
GLSL = REPO / "glsl"
HERE = Path(__file__).resolve().parent

TOL_REL = 1e-4       # |d pptbf| <= 1e-4 * max(oracle)
TOL_RANDOM = 1e-4    # |d random| <= 1e-4
MIN_FRACTION = 0.999  # per file

F32 = np.float32


# ---------------------------------------------------------------------------------- helpers

def _oracle_files(oracle_index):
    return [e for e in oracle_index["files"] if e.get("has_npz")]


def _key(e):
    return f"{e['category']}/{e['name']}"


def _index_entries():
    import os
    shared = Path(os.environ.get("PPTBF_SHARED", REPO.parent / "shared"))  # as conftest.py
    path = shared / "reference" / "oracle" / "index.json"
    if not path.is_file():
        return []
    with open(path, encoding="utf-8") as f:
        return [e for e in json.load(f)["files"] if e.get("has_npz")]


ORACLE = _index_entries()
ORACLE_IDS = [_key(e) for e in ORACLE]


@pytest.fixture(scope="session")
def authors_tables(shared_dir):
    from addon.core.tables import load_tables
    return load_tables(shared_dir / "reference" / "tables")


@pytest.fixture(scope="session")
def gl():
    """The moderngl harness (skip when no OpenGL 4.3 context can be made)."""
    pytest.importorskip("moderngl")
    from addon import gpu_harness
    try:
        info = gpu_harness.gl_info()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"no OpenGL 4.3 context: {exc}")
    print(f"\nGL: {info['GL_RENDERER']} / {info['GL_VERSION']}")
    return gpu_harness


def _glslang():
    exe = shutil.which("glslangValidator")
    if exe is None:
        pytest.skip("glslangValidator not installed")
    return exe


def _validate(tmp_path, source, args, name):
    src = tmp_path / f"{name}.comp"
    src.write_text(source, encoding="utf-8")
    out = tmp_path / f"{name}.spv"
    proc = subprocess.run([_glslang(), *args, "-o", str(out), str(src)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"glslangValidator {' '.join(args)}:\n{proc.stdout}\n{proc.stderr}"
    assert out.stat().st_size > 0


# ---------------------------------------------------------------------------------- (a) compile

# every compile-time specialisation class used by the shipped files, plus the generic build
_SPECS = [
    {},
    {"PPTBF_PRECISE": ""},
    {"PPTBF_SPEC_TILING": "0", "PPTBF_SPEC_RELAX": "1", "PPTBF_SPEC_CELLULAR": "1",
     "PPTBF_SPEC_BOMB": "1"},
    {"PPTBF_SPEC_TILING": "1", "PPTBF_SPEC_RELAX": "0", "PPTBF_SPEC_CELLULAR": "0",
     "PPTBF_SPEC_BOMB": "3"},
    {"PPTBF_SPEC_TILING": "2", "PPTBF_SPEC_RELAX": "0", "PPTBF_SPEC_CELLULAR": "1",
     "PPTBF_SPEC_BOMB": "4"},
    {"PPTBF_SPEC_TILING": "3", "PPTBF_SPEC_RELAX": "0", "PPTBF_SPEC_CELLULAR": "0",
     "PPTBF_SPEC_BOMB": "0", "PPTBF_SPEC_SUBDIV": "0"},
]
_SPEC_IDS = ["generic", "no-precise", "pave-relax-cell-sum", "paved-prio", "paveb-cell-max",
             "pavec-none"]


@pytest.mark.parametrize("defines", _SPECS, ids=_SPEC_IDS)
def test_glslang_opengl(tmp_path, defines):
    from addon import gpu_harness
    src = gpu_harness.assemble((GLSL / "pptbf_harness.comp").read_text(encoding="utf-8"), defines)
    _validate(tmp_path, src, ["-G", "--target-env", "opengl"], "gl")
    tex = dict(defines, PPTBF_TABLES_TEXTURE="1")
    src = gpu_harness.assemble((GLSL / "pptbf_harness.comp").read_text(encoding="utf-8"), tex)
    _validate(tmp_path, src, ["-G", "--target-env", "opengl"], "gl_tex")


@pytest.mark.parametrize("defines", _SPECS, ids=_SPEC_IDS)
def test_glslang_vulkan(tmp_path, defines):
    from addon import gpu_harness
    entry = (HERE / "glsl" / "pptbf_vulkan_check.comp").read_text(encoding="utf-8")
    src = gpu_harness.assemble(entry, defines, version="#version 450")
    _validate(tmp_path, src, ["-V", "--target-env", "vulkan1.0"], "vk")


@pytest.mark.parametrize("vulkan", [False, True], ids=["opengl", "vulkan"])
@pytest.mark.parametrize("defines", _SPECS, ids=_SPEC_IDS)
def test_glslang_blender_entry(tmp_path, defines, vulkan):
    """The Blender gpu-module entry (glsl/pptbf_blender.comp) with the resources its
    GPUShaderCreateInfo declares compiles for OpenGL and Vulkan; push constants fit 128 bytes."""
    from addon.core import glsl_params as gp
    sizes = {"IVEC2": 8, "VEC2": 8}
    push = sum(sizes[a[0]] for kind, *a in gp.BLENDER_RESOURCES if kind == "push_constant")
    assert push <= 128 - 0, push
    src = glsl_helpers.blender_entry_source(gp.BLENDER_BLOCK_TYPEDEF, gp.BLENDER_RESOURCES,
                                            defines, vulkan)
    if vulkan:
        _validate(tmp_path, src, ["-V", "--target-env", "vulkan1.0"], "bl_vk")
    else:
        _validate(tmp_path, src, ["-G", "--target-env", "opengl"], "bl_gl")


def test_library_has_no_io_declarations():
    """The library is pure: no #version, layout, uniform, buffer, in/out variables."""
    lib = (GLSL / "pptbf_lib.glsl").read_text(encoding="utf-8")
    code = "\n".join(ln.split("//")[0] for ln in lib.splitlines())
    import re
    code = re.sub(r"/\*.*?\*/", "", code, flags=re.S)
    for word in ("#version", "layout", "uniform", "buffer", "imageStore", "texelFetch",
                 "gl_GlobalInvocationID", "gl_FragCoord"):
        assert word not in code, word
    assert "double" not in code and "dvec" not in code


# ---------------------------------------------------------------------------------- packing

def test_pack_layout_and_size():
    assert glsl_params.NBYTES == 128
    names = list(glsl_params.kernel_values(_any_params(), F32(1)).keys())
    assert len(names) == 32 and names[:4] == ["tt", "jitter", "zoom", "alpha"]
    assert names[28:30] == ["shiftX", "shiftY"]


def _any_params():
    from addon.core import schema
    return schema.defaults()


@pytest.mark.skipif(not ORACLE, reason="oracle index missing")
def test_pack_matches_the_oracle_uniforms(shared_dir, oracle_index):
    """Host conversions (spec §1.2): the packed values equal the uniforms the authors' generator
    uploaded, bitwise, for every oracle file (zoom = 256 / R)."""
    names = {"tt": "uPointProcessTilingType", "jitter": "uPointProcessJitter",
             "alpha": "uRotation", "sx": "uRescaleX", "turbA": "uTurbulenceAmplitude_0",
             "turbG": "uTurbulenceAmplitude_1", "turbF": "uTurbulenceAmplitude_2",
             "winshape": "uWindowShape", "arity": "uWindowArity", "larp": "uWindowLarp",
             "pw": "uWindowNorm", "lc": "uWindowSmooth", "omega": "uWindowBlend",
             "sigw": "uWindowSigwcell", "bomb": "uFeatureBomb", "pf": "uFeatureNorm",
             "wc": "uFeatureWinfeatcorrel", "eta": "uFeatureAniso", "jmin": "uFeatureNpmin",
             "jmax": "uFeatureNpmax", "sigf": "uFeatureSigcos", "sigv": "uFeatureSigcosvar",
             "freq": "uFeatureFreq", "phase": "uFeaturePhase", "tau": "uFeatureThickness",
             "kappa": "uFeatureCourbure", "theta": "uFeatureDeltaorient", "shiftX": "uShiftX",
             "shiftY": "uShiftY"}
    order = list(glsl_params.kernel_values(_any_params(), F32(1)).keys())
    for e in _oracle_files(oracle_index):
        p = read_paper(shared_dir / "reference" / "params" / f"{_key(e)}.txt")
        zoom = glsl_params.zoom_for(p, 256, "paper")
        assert zoom == F32(256) / F32(e["uniforms"]["uResolution"])
        block = glsl_params.pack(p, zoom)
        assert block.dtype == np.float32 and block.shape == (32,)
        assert len(glsl_params.pack_bytes(p, zoom)) == 128
        u = e["uniforms"]
        for i, n in enumerate(order):
            if n in names:
                want = F32(u[names[n]])
                assert block[i].view(np.uint32) == want.view(np.uint32), (_key(e), n)
        assert block[2] == zoom


def test_spec_defines_cover_the_parameters():
    p = dict(_any_params())
    p.update(tiling_type=3, window_blend=0.5, feature_bombing=2)
    d = glsl_params.spec_defines(p)
    assert d == {"PPTBF_SPEC_TILING": "0", "PPTBF_SPEC_RELAX": "1", "PPTBF_SPEC_SUBDIV": "1",
                 "PPTBF_SPEC_CELLULAR": "1", "PPTBF_SPEC_BOMB": "1"}
    p.update(tiling_type=16, window_blend=0.5, feature_bombing=4)
    assert glsl_params.spec_defines(p) == {"PPTBF_SPEC_TILING": "3", "PPTBF_SPEC_RELAX": "0",
                                           "PPTBF_SPEC_SUBDIV": "0", "PPTBF_SPEC_CELLULAR": "0",
                                           "PPTBF_SPEC_BOMB": "4"}
    assert set(glsl_params.GENERIC_SPEC) == set(d)


# ---------------------------------------------------------------------------------- (c) vectors

_DEBUG_ENTRY = """
layout(local_size_x = 1, local_size_y = 1, local_size_z = 1) in;
layout(std430, binding = 0) readonly buffer PptbfPermBuf { int pptbf_perm_tab[1024]; };
layout(std430, binding = 1) readonly buffer PptbfNoiseBuf { float pptbf_noise_tab[1024]; };
layout(std430, binding = 2) buffer DebugOut { uint o[]; };
int pptbf_perm(int i) { return pptbf_perm_tab[i]; }
float pptbf_noise(int i) { return pptbf_noise_tab[i]; }
#pragma pptbf_lib
uniform float uZero; /* 0.0, so that the compiler cannot fold the test inputs */
void put_state(inout int n, uint s)
{
  o[n++] = s;
  for (int k = 0; k < 4; k++) {
    o[n++] = floatBitsToUint(pptbf_next(s));
  }
}
void main()
{
  int phi0 = pptbf_perm(0);
  int z = int(uZero);
  int n = 0;
  o[n++] = uint(pptbf_phi(z + 0));
  o[n++] = uint(pptbf_phi(z + 1));
  o[n++] = uint(pptbf_phi(z + 1023));
  o[n++] = uint(pptbf_phi(z + 1024));
  o[n++] = uint(pptbf_phi(z - 1));
  o[n++] = uint(pptbf_phi(z - 1025));
  put_state(n, pptbf_seed(uint(z), uint(z), phi0));
  put_state(n, pptbf_seed(uint(z + 105), uint(z + 110), phi0));
  put_state(n, pptbf_seed(uint(z + 3), uint(z + 110), phi0));
  put_state(n, pptbf_window_seed(vec2(100.5 + uZero, 100.5), phi0));
  put_state(n, pptbf_feature_seed(vec2(100.5 + uZero, 100.5), phi0));
  o[n++] = pptbf_U(-0.5 + uZero);
  o[n++] = pptbf_U(-1.0 + uZero);
  o[n++] = pptbf_U(-37.2 + uZero);
  o[n++] = pptbf_U(7.9 + uZero);
  o[n++] = pptbf_U(uZero / uZero); /* NaN */
  o[n++] = uint(pptbf_rem(z - 5, 3));
  o[n++] = uint(pptbf_rem(z - 1, 3));
  o[n++] = uint(pptbf_rem(z - 7, 2));
  o[n++] = uint(pptbf_rem(z - 1025, 1024));
  o[n++] = floatBitsToUint(pptbf_inoise(z, z, phi0));
  o[n++] = floatBitsToUint(pptbf_cnoise2(2.25 + uZero, 0.75, phi0));
  o[n++] = floatBitsToUint(pptbf_cnoise2(12.5 + uZero, 5.5, phi0));
  o[n++] = floatBitsToUint(pptbf_cnoise2(-0.5 + uZero, 3.25, phi0));
  PptbfPave pv = pptbf_pave(vec2(105.5 + uZero, 110.5), 1, 0.8, 0.8, phi0);
  o[n++] = floatBitsToUint(pv.c[4].x);
  o[n++] = floatBitsToUint(pv.c[4].y);
  o[n++] = floatBitsToUint(pv.h[4].x);
  o[n++] = floatBitsToUint(pv.h[4].y);
  uint s = pptbf_pointset_seed(pv.c[4], phi0);
  o[n++] = s;
  o[n++] = floatBitsToUint(0.5 * pptbf_next(s) + 0.5);
  s = pptbf_pointset_seed(vec2(105.5 + uZero, 110.5), phi0);
  for (int k = 0; k < 5; k++) {
    o[n++] = floatBitsToUint(pptbf_next(s));
  }
  o[n++] = floatBitsToUint(pptbf_acos(0.3 + uZero));
  o[n++] = floatBitsToUint(acos(0.3 + uZero));
}
"""


def _f(x):
    return int(F32(x).view(np.uint32))


def _expected_vectors():
    """Appendix C of the spec (floats: the decimals given there, read as float32)."""
    exp = [673, 514, 1023, 673, 1023, 1023]
    seeds = [
        (26870580, (0.0881531239, 0.0608124733, 0.821807623, -0.929524183)),
        (16810393, (-0.958995759, 0.728084207, 0.356665254, -0.344673097)),
        (3670284, (-0.241741776, -0.201752901, -0.076554656, -0.707228899)),
        (10322159, (0.0192584991, -0.90610379, 0.227968574, -0.0249407887)),
        (30212524, (-0.942766368, 0.148197889, 0.700765967, 0.109445214)),
    ]
    for s, d in seeds:
        exp.append(s)
        exp.extend(_f(x) for x in d)
    exp += [0, 4294967295, 4294967295, 7, 4294967295]
    exp += [2, 0, 1, 1023]
    exp += [_f(0.559465), _f(-0.155474156), _f(0.0822554976), _f(0.130577207)]
    exp += [_f(105.588608), _f(110.542412), _f(0.708191335), _f(0.157282203)]
    exp += [17236747, _f(0.967963755)]
    exp += [_f(x) for x in (-0.0344465375, 0.187000632, 0.98297739, 0.0124317408, -0.543586671)]
    return exp


def test_appendix_c_vectors(gl, authors_tables):
    ctx = gl.context()
    src = gl.assemble(_DEBUG_ENTRY, {})
    prog = gl.compute_program(src)
    perm_buf, noise_buf = gl._table_buffers(authors_tables)
    perm_buf.bind_to_storage_buffer(0)
    noise_buf.bind_to_storage_buffer(1)
    out = ctx.buffer(reserve=4 * 128)
    out.bind_to_storage_buffer(2)
    if "uZero" in prog:
        prog["uZero"].value = 0.0
    prog.run(1, 1, 1)
    ctx.finish()
    got = np.frombuffer(out.read(), dtype=np.uint32)
    exp = _expected_vectors()
    labels = (["phi"] * 6 + [f"seed{i}" for i in range(5) for _ in range(5)] + ["U"] * 5 +
              ["rem"] * 4 + ["inoise", "cnoise a", "cnoise b", "cnoise c"] +
              ["pave cx", "pave cy", "pave hx", "pave hy", "pointset s", "zeta"] + ["draw"] * 5)
    bad = [(lab, int(g), e) for lab, g, e in zip(labels, got, exp) if int(g) != e]
    assert not bad, bad
    # the written-out Mesa acos equals the platform's acos where that is Mesa's (llvmpipe)
    if "llvmpipe" in gl.gl_info()["GL_RENDERER"]:
        assert got[len(exp)] == got[len(exp) + 1]


# ---------------------------------------------------------------------------------- (b) oracle

_RESULTS: dict = {}


@pytest.mark.skipif(not ORACLE, reason="oracle index missing")
@pytest.mark.parametrize("entry", ORACLE, ids=ORACLE_IDS)
def test_oracle_agreement(gl, shared_dir, authors_tables, entry):
    key = _key(entry)
    p = read_paper(shared_dir / "reference" / "params" / f"{key}.txt")
    out = gl.render_glsl(p, 256, domain="paper", tables=authors_tables)
    ref = np.load(shared_dir / "reference" / "oracle" / f"{key}.npz")
    a, b = out["pptbf"], ref["pptbf"]
    mx = float(np.nanmax(b))
    d = np.abs(a.astype(np.float64) - b.astype(np.float64))
    both_nan = np.isnan(a) & np.isnan(b)
    ok = float(np.mean((d <= TOL_REL * mx) | both_nan))
    bit = float(np.mean(a.view(np.uint32) == b.view(np.uint32)))
    ra, rb = out["random"], ref["random"]
    rok = float(np.mean(np.abs(ra.astype(np.float64) - rb) <= TOL_RANDOM))
    rbit = float(np.mean(ra.view(np.uint32) == rb.view(np.uint32)))
    worst = float(np.nanmax(np.where(both_nan, 0.0, d)) / mx) if mx > 0 else 0.0
    _RESULTS[key] = (ok, bit, rok, rbit, worst)
    print(f"\n{key}: within 1e-4*max {ok * 100:.4f}%  bitwise {bit * 100:.3f}%  "
          f"random within 1e-4 {rok * 100:.4f}% (bitwise {rbit * 100:.3f}%)  "
          f"max |d|/max {worst:.2e}")
    assert ok >= MIN_FRACTION, f"{key}: {ok * 100:.4f}% of pixels within 1e-4 * max"
    assert rok >= MIN_FRACTION, f"{key}: random value {rok * 100:.4f}% within 1e-4"


def test_oracle_summary(gl):
    if not _RESULTS:
        pytest.skip("no oracle comparison ran")
    rows = sorted(_RESULTS.items(), key=lambda kv: (kv[1][0], kv[1][1]))
    print(f"\nGLSL vs oracle, {len(rows)} files at 256x256: "
          f"mean bitwise {np.mean([r[1] for _, r in rows]) * 100:.2f}%, "
          f"files at 100% within tolerance: {sum(r[0] == 1.0 for _, r in rows)}")
    print("worst 5 (within 1e-4*max, bitwise, random within 1e-4, max |d|/max):")
    for k, r in rows[:5]:
        print(f"  {k}: {r[0] * 100:.4f}%  {r[1] * 100:.3f}%  {r[2] * 100:.4f}%  {r[4]:.2e}")
    assert all(r[0] >= MIN_FRACTION and r[2] >= MIN_FRACTION for _, r in rows)


# ---------------------------------------------------------------------------------- harness

def test_render_orientation_and_domains(gl, authors_tables):
    """[j, i] = value at (i/size, j/size); "uv" at 400 equals "paper" at 400; a specialised
    build equals the generic one; rendering in several bands equals one band."""
    from addon.core import schema
    p = dict(schema.defaults())
    p.update(tiling_type=7, resolution=30, turbulence_amplitude=0.05, window_blend=0.5,
             feature_bombing=2, feature_max_kernels=3)
    a = gl.render_glsl(p, 64, domain="uv", tables=authors_tables)
    assert a["pptbf"].shape == (64, 64) and a["pptbf"].dtype == np.float32
    g = gl.render_glsl(p, 64, domain="uv", tables=authors_tables, specialize=False)
    assert np.array_equal(a["pptbf"].view(np.uint32), g["pptbf"].view(np.uint32))
    assert np.array_equal(a["random"].view(np.uint32), g["random"].view(np.uint32))
    old = gl.BAND_PIXELS
    try:
        gl.BAND_PIXELS = 64 * 8
        b = gl.render_glsl(p, 64, domain="uv", tables=authors_tables)
    finally:
        gl.BAND_PIXELS = old
    assert np.array_equal(a["pptbf"].view(np.uint32), b["pptbf"].view(np.uint32))
    # a specialised build refuses parameters outside its class (NaN), it never lies
    wrong = gl.render_glsl(p, 8, domain="uv", tables=authors_tables,
                           defines={"PPTBF_SPEC_BOMB": "4"})
    assert np.isnan(wrong["pptbf"]).all()


def test_uv_domain_at_400_matches_the_400px_oracle(gl, authors_tables, shared_dir):
    """"uv" (zoom = 400/R) is the paper's 400x400 image: compared with the oracle's full 400x400
    map of cells/111357_seg_scrop."""
    path = shared_dir / "reference" / "oracle" / "400x400" / "cells" / "111357_seg_scrop.npz"
    if not path.is_file():
        pytest.skip("no 400x400 oracle map")
    p = read_paper(shared_dir / "reference" / "params" / "cells" / "111357_seg_scrop.txt")
    assert glsl_params.zoom_for(p, 123, "uv") == F32(400) / F32(p["resolution"])
    out = gl.render_glsl(p, 400, domain="uv", tables=authors_tables)
    ref = np.load(path)
    d = np.abs(out["pptbf"].astype(np.float64) - ref["pptbf"])
    ok = float(np.mean(d <= TOL_REL * float(ref["pptbf"].max())))
    print(f"\n400x400 cells/111357_seg_scrop: {ok * 100:.4f}% within 1e-4*max, bitwise "
          f"{np.mean(out['pptbf'].view(np.uint32) == ref['pptbf'].view(np.uint32)) * 100:.3f}%")
    assert ok >= MIN_FRACTION
