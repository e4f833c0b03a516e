# SPDX-License-Identifier: GPL-3.0-or-later
"""The OSL PPTBF (osl/pptbf.osl) baked with Cycles against the spec's test vectors, the
authors' kernel (oracle maps) and the numpy evaluator.

Every bpy session runs in a fresh subprocess of the venv's python (no state bleeds into
pytest); it writes its arrays to an npz that the test then checks. Per-file agreement
figures are printed (``pytest -s``) and repeated in failure messages.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from addon.core import osl_tables, schema

F32 = np.float32
REPO = Path(__file__).resolve().parent.parent
TEST_SHADER = REPO / "tests" / "osl" / "pptbf_rng_test.osl"

# Oracle files baked by test_osl_matches_oracle: the greedy cover (see _FEATURES) of
# categories, tiling codes, window shapes, mixture modes, cellular-window smoothness
# classes, larp, fractional/L1/L-infinity norms, turbulence, rotation, orientation, phase,
# stripes, jitter 0 / intermediate, the negative-domain file Snow0067, plus the benchmark
# set (shared/reference/bench.json).
ORACLE_FILES = (
    "dots/TexturesCom_Snow0067_2_S_seg_scrop",
    "waves/TexturesCom_Rubber0050_1_seamless_S_seg_scrop",
    "piles/TexturesCom_MetalBare0186_M_seg_scrop",
    "cells/TexturesCom_BrickRound0116_3_S_seg_scrop",
    "lines/TexturesCom_MetalScratches0105_1_S_seg_scrop",
    "tilings/TexturesCom_FloorsMixedSize0019_S_seg_scrop",
    "tilings/TexturesCom_FloorsVarious0030_S_seg_scrop",
    "dots/TexturesCom_MarbleGranite0018_1_S_seg_scrop",
    "maps/TexturesCom_PlasterPaintWorn0114_1_S_seg_scrop",
    "grains/Woodbig_seg_scrop",
    "networks/dotted_cracked_concrete_9290255_seg_scrop",
    "tilings/wicker_seg_scrop",
    "tilings/TexturesCom_WoodBamboo0043_3_seamless_S_seg_scrop",
    "cells/TexturesCom_Camouflage0011_seamless_M_seg_scrop",
    "cells/TexturesCom_FloorsPortuguese0087_S_seg_scrop",
    "tilings/TexturesCom_FloorsPortuguese0052_S_seg_scrop",
    "cells/111357_seg_scrop",
    "cells/bark_c_seg_scrop",
    "cells/TexturesCom_FloorsRounded0112_S_seg_scrop",
    "dots/TexturesCom_ConcreteFloors0082_2_S_seg_scrop",
    "grains/TexturesCom_PlywoodOld0027_1_M_seg_scrop__OtherPossibilities",
    "lines/TexturesCom_SoilMud0040_1_seamless_S_seg_scrop",
    "maps/TexturesCom_Grungemaps0102_S_seg_scrop",
    "networks/paint_262665_seg_scrop",
    "tilings/bricks_seg_scrop",
)
# Files for OSL = numpy (project tables, the "uv" domain, 128x128).
NUMPY_FILES = (
    "cells/111357_seg_scrop",
    "cells/TexturesCom_FloorsRounded0112_S_seg_scrop",
    "dots/TexturesCom_ConcreteFloors0082_2_S_seg_scrop",
    "lines/TexturesCom_SoilMud0040_1_seamless_S_seg_scrop",
    "piles/TexturesCom_MetalBare0186_M_seg_scrop",
    "tilings/TexturesCom_FloorsVarious0030_S_seg_scrop",
    "tilings/TexturesCom_FloorsMixedSize0019_S_seg_scrop",
    "dots/TexturesCom_Snow0067_2_S_seg_scrop",
)
MIN_FRACTION = 0.999          # pixels within tolerance, per file
REL_TOL = 1e-4                # |delta pptbf| <= REL_TOL * max(reference)
RANDOM_TOL = 1e-4


def _params(entry) -> dict:
    """Parameter dict (schema names, file values) of an oracle index entry."""
    out = {}
    for p, v in zip(schema.PARAMS, entry["params"]):
        out[p.name] = int(math.trunc(float(F32(v)))) if p.is_integer else float(F32(v))
    return out


def _bake_subprocess(python_subprocess, tmp_path, body: str, timeout=900):
    """Run ``body`` after a common bpy prologue in a fresh process; returns the npz."""
    out = tmp_path / "out.npz"
    code = f"""
import json, os, shutil, sys
import numpy as np
sys.path.insert(0, {str(REPO)!r})
import bpy
from addon.blender import osl_bake
from addon.core import tables as T
OUT = {str(out)!r}
AUTHORS = {str(REPO.parent / 'shared' / 'reference' / 'tables')!r}
if 'PPTBF_SHARED' in os.environ:
    AUTHORS = os.path.join(os.environ['PPTBF_SHARED'], 'reference', 'tables')
{body}
"""
    python_subprocess(code, cwd=REPO, timeout=timeout, isolate_blender=tmp_path / "blender")
    return np.load(out)


# --- table header -----------------------------------------------------------------------

def test_table_header_is_generated_from_project_tables():
    """osl/pptbf_tables.h is exactly tables_header(project tables)."""
    assert osl_tables.check_header(), (
        "osl/pptbf_tables.h is stale: run `python -m addon.core.osl_tables`")


def test_table_header_round_trips(shared_dir):
    from addon.core import tables as T
    t = T.load_tables(shared_dir / "reference" / "tables", name="authors")
    text = osl_tables.tables_header(t)
    body_p = text.split("int PPTBF_P[1024] = {")[1].split("};")[0]
    body_t = text.split("float PPTBF_T[1024] = {")[1].split("};")[0]
    perm = np.array([int(x) for x in body_p.replace("\n", " ").split(",")], dtype=np.int32)
    noise = np.array([F32(float(x)) for x in body_t.replace("\n", " ").split(",")], dtype=F32)
    assert np.array_equal(perm, t.perm)
    assert np.array_equal(noise.view(np.uint32), t.noise.view(np.uint32))


# --- PRNG / helpers through OSL (spec Appendix C) ---------------------------------------

_VECTOR_BODY = """
auth = T.load_tables(AUTHORS, name='authors')
d = osl_bake.prepare_osl_dir(auth)
shutil.copy({shader!r}, d)
path = os.path.join(d, 'pptbf_rng_test.osl')
res = {{}}
for mode, size in ((0, 16), (1, 64), (2, 64)):
    r = osl_bake.bake_script(path, dict(size=size, mode=mode), ('R', 'G', 'B'), size)
    for c in 'RGB':
        res['m%d%s' % (mode, c)] = r[c]
# pixel sampling: the raw UV, and the snapped one that bake_osl feeds the shader
for snap in (0, 1):
    r = osl_bake.bake_script(path, dict(size=32, mode=3), ('R', 'G', 'B'), 32, snap=bool(snap))
    res['uv%d_u' % snap] = r['R']
    res['uv%d_v' % snap] = r['G']
# the PPTBF node's sockets
mat = bpy.data.materials.new('sockets')
mat.use_nodes = True
node = mat.node_tree.nodes.new('ShaderNodeScript')
osl_bake._compile_script_node(node, os.path.join(osl_bake.OSL_DIR, 'pptbf.osl'))
res['inputs'] = np.array([s.identifier + ':' + s.bl_idname for s in node.inputs])
res['outputs'] = np.array([s.identifier + ':' + s.bl_idname for s in node.outputs])
res['defaults'] = np.array([float(s.default_value) for s in node.inputs if s.identifier != 'Vector'])
shutil.rmtree(d)
np.savez(OUT, **res)
"""


@pytest.fixture(scope="module")
def vectors(tmp_path_factory, python_subprocess):
    tmp = tmp_path_factory.mktemp("osl_vectors")
    return _bake_subprocess(python_subprocess, tmp,
                            _VECTOR_BODY.format(shader=str(TEST_SHADER)))


def _case(vectors, k, c="R"):
    return vectors["m0" + c].ravel()[k]


def _f(s):
    return F32(float(s))


@pytest.mark.blender
def test_osl_phi_seeding_draws(vectors):
    # φ (spec §2.2)
    assert [int(_case(vectors, k)) for k in range(6)] == [673, 514, 1023, 673, 1023, 1023]
    # seeding → s (limbs) and the first four draws (§2.3-§2.4, Appendix C)
    seeds = [26870580, 16810393, 3670284, 10322159, 30212524]
    draws = [
        ("0.0881531239", "0.0608124733", "0.821807623", "-0.929524183"),
        ("-0.958995759", "0.728084207", "0.356665254", "-0.344673097"),
        ("-0.241741776", "-0.201752901", "-0.076554656", "-0.707228899"),
        ("0.0192584991", "-0.90610379", "0.227968574", "-0.0249407887"),
        ("-0.942766368", "0.148197889", "0.700765967", "0.109445214"),
    ]
    for p, s in enumerate(seeds):
        sh, sl = int(_case(vectors, 6 + p, "R")), int(_case(vectors, 6 + p, "G"))
        assert sh * 65536 + sl == s, (p, sh, sl)
        for d in range(4):
            assert _case(vectors, 11 + 4 * p + d) == _f(draws[p][d]), (p, d)
    # next() saturation: successor states 4294967168 -> 1.0, 4294967167 -> just below
    assert _case(vectors, 43, "R") == F32(1.0)
    s = 4294967167
    assert _case(vectors, 43, "G") == F32(F32(F32(s) / F32(2 ** 32)) * F32(2) - F32(1))


@pytest.mark.blender
def test_osl_noise_conversions_remainder(vectors):
    assert _case(vectors, 31) == _f("0.559465")                  # inoise(0,0,0) = T[937]
    for k, v in zip((32, 33, 34), ("-0.155474156", "0.0822554976", "0.130577207")):
        assert _case(vectors, k) == _f(v), k                     # cnoise2D, llvmpipe mix
    # U(-0.5) = 0, U(-1) = U(-37.2) = 0xFFFFFFFF (int -1), U(7.9) = 7 (§9.1)
    assert [float(_case(vectors, k)) for k in (35, 36, 37, 38)] == [0.0, -1.0, -1.0, 7.0]
    # unsigned remainder (§9.2): rem(-5,3)=2, rem(-1,3)=0, rem(-7,2)=1, rem(-1025,1024)=1023
    assert [int(_case(vectors, k)) for k in (39, 40, 41, 42)] == [2, 0, 1, 1023]


@pytest.mark.blender
def test_osl_pavement_and_pointset_vectors(vectors):
    # IRREGULAR pave cell (105, 110): centre, half-size; its point-set seed and zeta
    assert _case(vectors, 44, "R") == _f("105.588608")
    assert _case(vectors, 44, "G") == _f("110.542412")
    assert _case(vectors, 45, "R") == _f("0.708191335")
    assert _case(vectors, 45, "G") == _f("0.157282203")
    assert int(_case(vectors, 46, "R")) * 65536 + int(_case(vectors, 46, "G")) == 17236747
    assert _case(vectors, 46, "B") == _f("0.967963755")
    # REGULAR cell centre (105.5, 110.5): seed args (1592, 1108), first five draws, zeta
    got = [_case(vectors, 47, c) for c in "RGB"] + [_case(vectors, 48, c) for c in "RG"]
    want = ["-0.0344465375", "0.187000632", "0.98297739", "0.0124317408", "-0.543586671"]
    assert got == [_f(w) for w in want]
    assert _case(vectors, 48, "B") == _f("0.48277673")
    # REGULAR pave: unit cells, centre (105.5, 110.5), half-size 0.5 + 0.5
    assert [_case(vectors, 49, c) for c in "RGB"] == [F32(105.5), F32(110.5), F32(1.0)]


def _acos_mesa(x):
    """Spec §5.4.1 polynomial in float32 (numpy scalars)."""
    x = F32(x)
    ax = F32(abs(x))
    t = F32(0.08132463) + ax * F32(-0.02363318)
    t = F32(np.pi / 4 - 1) + ax * t
    t = F32(np.pi / 2) + ax * t
    r = F32(np.pi / 2) - F32(np.sqrt(F32(1) - ax)) * t
    return F32(np.pi / 2) - F32(np.sign(x)) * r


@pytest.mark.blender
def test_osl_acos_and_host_products(vectors):
    for k in range(50, 64):
        x = F32(k - 57) / F32(7)
        assert _case(vectors, k, "R") == _acos_mesa(x), k
        assert _case(vectors, k, "G") == _acos_mesa(x * F32(0.999)), k
        assert _case(vectors, k, "B") == _acos_mesa(-x * F32(0.37)), k
    # host products fl(v*pi) in double (§1.2) reproduced in float32 arithmetic
    bad = []
    for k in range(64, 256):
        v = F32(F32(k - 64) * F32(0.0137))
        w = F32(-v * F32(0.77))
        exp = (F32(float(v) * math.pi), F32(float(v) * math.pi * 0.5), F32(float(w) * math.pi))
        got = tuple(_case(vectors, k, c) for c in "RGB")
        if got != exp:
            bad.append((k, got, exp))
    assert not bad, bad[:5]


@pytest.mark.blender
def test_osl_elementary_functions_accuracy(vectors):
    """The shader's own cos/sin/exp are within 1 ULP, pow/log within a few ULP."""
    n = 64 * 64
    k = np.arange(n)
    x = (F32(-10) + F32(20) * (k.astype(F32) / F32(n))).astype(F32)
    t = (k.astype(F32) / F32(n)).astype(F32)

    def ulps(got, exact):
        exact32 = exact.astype(F32)
        sp = np.spacing(np.abs(exact32)).astype(np.float64)
        return np.abs(got.astype(np.float64) - exact32.astype(np.float64)) / sp

    xd = x.astype(np.float64)
    assert ulps(vectors["m1R"].ravel(), np.cos(xd)).max() <= 1
    assert ulps(vectors["m1G"].ravel(), np.sin(xd)).max() <= 1
    e_arg = (x / F32(2) - F32(4)).astype(F32).astype(np.float64)
    assert ulps(vectors["m1B"].ravel(), np.exp(e_arg)).max() <= 1
    p1 = np.power((t * F32(3)).astype(F32).astype(np.float64), float(F32(2.7)))
    p2 = np.power(t.astype(np.float64), 90.0)
    lg = np.log((t * F32(5) + F32(0.01)).astype(F32).astype(np.float64))
    r1 = np.abs(vectors["m2R"].ravel() - p1) / np.maximum(p1, 1e-30)
    assert r1[p1 > 1e-30].max() < 4e-6
    assert np.abs(vectors["m2G"].ravel() - p2).max() < 1e-7        # absolute (values <= 1)
    assert ulps(vectors["m2B"].ravel(), lg).max() <= 2


@pytest.mark.blender
def test_bake_samples_exact_pixel_positions(vectors):
    """A 1-sample bake hits (i + 0.501, j + 0.502)/N; bake_osl's snap gives exactly i/N, j/N."""
    n = 32
    i = np.arange(n, dtype=np.float64)
    raw_u, raw_v = vectors["uv0_u"], vectors["uv0_v"]
    assert np.abs(raw_u - ((i + 0.501) / n)[None, :]).max() < 1e-6
    assert np.abs(raw_v - ((i + 0.502) / n)[:, None]).max() < 1e-6
    exact = (np.arange(n, dtype=F32) / F32(n)).astype(F32)
    assert np.array_equal(vectors["uv1_u"], np.broadcast_to(exact[None, :], (n, n)))
    assert np.array_equal(vectors["uv1_v"], np.broadcast_to(exact[:, None], (n, n)))


@pytest.mark.blender
def test_osl_node_sockets(vectors):
    inputs = [s.split(":") for s in vectors["inputs"]]
    outputs = [s.split(":") for s in vectors["outputs"]]
    names = [n for n, _ in inputs]
    # periodic-mode inputs (docs/osl.md, "Periodic mode"): int, default 0 = not periodic
    periodic = ["period_x", "period_y", "period_ox", "period_oy"] + [
        f"noise_{k}{m}" for m in range(4) for k in ("l", "ox", "oy")]
    assert names == ["Vector"] + [p.name for p in schema.PARAMS] + [
        "domain_scale", "shift_x", "shift_y"] + periodic
    kinds = dict(inputs)
    for p in schema.PARAMS:
        want = "NodeSocketInt" if p.is_integer else "NodeSocketFloat"
        assert kinds[p.name] == want, p.name
    assert all(kinds[n] == "NodeSocketInt" for n in periodic)
    # the per-cell outputs (issue 12, docs/osl.md "Per-cell outputs") before OSLActive
    assert outputs == [["PPTBF", "NodeSocketFloat"], ["Random", "NodeSocketFloat"],
                       ["CellID", "NodeSocketFloat"], ["CellPosition", "NodeSocketVector"],
                       ["CellUV", "NodeSocketVector"], ["EdgeDistance", "NodeSocketFloat"],
                       ["OSLActive", "NodeSocketFloat"]]
    # socket defaults = the schema's defaults (file values), then domain 400, shift (10, 10)
    want = [float(F32(schema.defaults()[p.name])) for p in schema.PARAMS] + [400.0, 10.0, 10.0]
    assert [float(F32(v)) for v in vectors["defaults"]] == want + [0.0] * len(periodic)


# --- against the authors' kernel ---------------------------------------------------------

def _features(entry):
    p = entry["params"]
    bomb = int(p[15])
    s = {"cat:" + entry["category"], "tt:%d" % int(p[0]), "shape:%d" % int(p[8]),
         "bomb:%d" % bomb}
    if p[13] > 0 and bomb not in (3, 4):
        lc = p[12]
        s.add("cellular:lc" + ("0" if lc == 0 else "<1" if lc < 1 else "<2" if lc < 2 else ">=2"))
    return s


_ORACLE_BODY = """
auth = T.load_tables(AUTHORS, name='authors')
jobs = json.loads({jobs!r})
res = {{}}
for n, (key, params) in enumerate(jobs):
    r = osl_bake.bake_osl(params, 256, 256, tables=auth)
    res['p%d' % n] = r['pptbf']
    res['r%d' % n] = r['random']
    res['t%d' % n] = np.float64(r['seconds'])
np.savez(OUT, **res)
"""


@pytest.mark.blender
def test_osl_matches_oracle(oracle_dir, oracle_index, tmp_path, python_subprocess):
    entries = {e["category"] + "/" + e["name"]: e for e in oracle_index["files"]}
    # the selection covers every category, tiling code, window shape, mixture mode and
    # cellular-window class of the oracle set
    have = set().union(*(_features(entries[k]) for k in ORACLE_FILES))
    every = set().union(*(_features(e) for e in entries.values()
                          if (oracle_dir / (e["category"] + "/" + e["name"] + ".npz")).is_file()))
    assert have == every, sorted(every - have)

    jobs = [(k, _params(entries[k])) for k in ORACLE_FILES]
    out = _bake_subprocess(python_subprocess, tmp_path,
                           _ORACLE_BODY.format(jobs=json.dumps(jobs)))
    lines, failures = [], []
    for n, key in enumerate(ORACLE_FILES):
        ref = np.load(oracle_dir / (key + ".npz"))
        vmax = float(ref["pptbf"].max())
        dv = np.abs(out["p%d" % n] - ref["pptbf"])
        dr = np.abs(out["r%d" % n] - ref["random"])
        fv = float(np.mean(dv <= REL_TOL * vmax))
        fr = float(np.mean(dr <= RANDOM_TOL))
        line = (f"{key:72s} pptbf {100 * fv:8.4f}%  random {100 * fr:8.4f}%  "
                f"max|d|/max {dv.max() / vmax:.2e}  bake {float(out['t%d' % n]):.2f}s")
        lines.append(line)
        if fv < MIN_FRACTION or fr < MIN_FRACTION:
            failures.append(line)
    print("\nOSL vs oracle (256x256, authors' tables, shift (10, 10)):\n" + "\n".join(lines))
    assert not failures, "\n".join(failures)


# --- against the numpy evaluator -----------------------------------------------------------

_NUMPY_BODY = """
jobs = json.loads({jobs!r})
res = {{}}
for n, (key, params) in enumerate(jobs):
    r = osl_bake.bake_osl(params, 128, 400.0)
    res['p%d' % n] = r['pptbf']
    res['r%d' % n] = r['random']
np.savez(OUT, **res)
"""


@pytest.mark.blender
def test_osl_matches_numpy_evaluator(oracle_index, tmp_path, python_subprocess):
    evaluator = pytest.importorskip("addon.core.evaluator")
    entries = {e["category"] + "/" + e["name"]: e for e in oracle_index["files"]}
    jobs = [(k, _params(entries[k])) for k in NUMPY_FILES]
    out = _bake_subprocess(python_subprocess, tmp_path,
                           _NUMPY_BODY.format(jobs=json.dumps(jobs)))
    lines, failures = [], []
    for n, (key, params) in enumerate(jobs):
        ref = evaluator.render(params, 128, domain="uv")
        vmax = max(float(np.nanmax(ref["pptbf"])), 1e-30)
        dv = np.abs(out["p%d" % n] - ref["pptbf"])
        dr = np.abs(out["r%d" % n] - ref["random"])
        fv = float(np.mean(dv <= REL_TOL * vmax))
        fr = float(np.mean(dr <= RANDOM_TOL))
        line = (f"{key:72s} pptbf {100 * fv:8.4f}%  random {100 * fr:8.4f}%  "
                f"max|d|/max {np.nanmax(dv) / vmax:.2e}")
        lines.append(line)
        if fv < MIN_FRACTION or fr < MIN_FRACTION:
            failures.append(line)
    print("\nOSL vs numpy evaluator (128x128, project tables, uv domain):\n" + "\n".join(lines))
    assert not failures, "\n".join(failures)
