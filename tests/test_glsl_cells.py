# SPDX-License-Identifier: GPL-3.0-or-later
"""The per-cell outputs of the GLSL library (``PPTBF_CELLS 1``; issue 12, the definition in
docs/cells.md) on the standalone harness (``gpu_harness.HarnessEvaluator(..., cells=True)``,
moderngl / EGL; Mesa llvmpipe on the reference machines):

(a) against ``evaluator.evaluate(..., cells=True)`` (numpy) on shared files of every tiling
    family (pave, paved, paveb, pavec), with cellular windows, larp 0 - 1 and window norms 1,
    2 and 2.09, plain and periodic (``periodic.tileable``): grid bands at pixel offsets 0 and
    0.5 and random points; Cell ID equal on >= 99.9 % of the pixels, Cell Position, Cell UV
    and Edge Distance within 1e-4 on >= 99.9 %; the Cell ID changes between neighbouring
    pixels exactly where Random does; periodic: Cell ID and Cell Position the same across
    the wrap (u vs u + 1);
(b) the value and random outputs of the CELLS build = the plain build's, bit for bit; the bake
    engine with the harness writes the numpy backend's cell images, seamless and not;
(c) without ``PPTBF_CELLS`` the preprocessed library has no cell code, and the Blender CELLS
    variants compile under glslang for OpenGL and Vulkan.
"""

from __future__ import annotations

import numpy as np
import pytest

import glsl_helpers

pytestmark = pytest.mark.gpu

F32 = np.float32
N = 64
ROWS = (9, 29)          # a band of rows of the N x N grid
NPOINTS = 600
MIN_FRACTION = 0.999
TOL = 1e-4
# family, why: every pavement family, cellular windows (blend 0.81 / 1), larp 0 - 1, norms 1 - 2.09
FILES = {
    "pave": "cells/111357_seg_scrop",                               # D = 3, blend 0.81, turbulence
    "pave-L1": "cells/TexturesCom_BrickRound0116_3_S_seg_scrop",    # norm 1, larp 0.13
    "paved": "tilings/wicker_seg_scrop",                            # larp 0.6
    "paveb": "tilings/TexturesCom_FloorsVarious0030_S_seg_scrop",   # larp 1, norm 2.09
    "pavec": "tilings/TexturesCom_BrickOldMixedSize0026_S_seg_scrop",  # larp 1, kernels
}
# (pavec FloorsMixedSize0019, norm 3, agrees as well but takes llvmpipe ~15 s per compile)


@pytest.fixture(scope="module")
def harness():
    pytest.importorskip("moderngl")
    from addon import gpu_harness
    try:
        gpu_harness.gl_info()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"no OpenGL 4.3 context: {exc}")
    return gpu_harness


def _params(shared_dir, family):
    from addon.core.params_io import read_paper
    path = shared_dir / "reference" / "params" / (FILES[family] + ".txt")
    assert path.is_file(), f"shared parameter file missing: {path}"
    return read_paper(str(path))


def _setup(shared_dir, family, periodic_mode):
    """(params, zoom, period) of a file, plain or as the node's Tileable mode."""
    from addon.core import periodic
    from addon.core.glsl_params import zoom_for
    p = _params(shared_dir, family)
    z = zoom_for(p, N, "uv")
    if not periodic_mode:
        return p, z, None
    p2, z2, per, _moved = periodic.tileable(p, z)
    return p2, z2, per


def _agreement(got, ref):
    """[id fraction equal, per other channel (fraction within TOL, max |error|)]."""
    gc, nc = got[2], ref[2]
    assert gc.shape == nc.shape and gc.dtype == F32 and not np.isnan(gc).any()
    rows = [float(np.mean(gc[0] == nc[0]))]
    for c in range(1, 6):
        err = np.abs(gc[c] - nc[c])
        rows.append((float(np.mean(err <= TOL)), float(err.max())))
    return rows


def _uv(seed):
    rng = np.random.default_rng(seed)
    return rng.random(NPOINTS, dtype=F32), rng.random(NPOINTS, dtype=F32)


# pavec has feature kernels (the one build that takes llvmpipe ~40 s to compile): plain only
CASES = [(f, m) for f in FILES for m in (False, True) if not (f == "pavec" and m)]


@pytest.mark.parametrize("family,periodic_mode", CASES,
                         ids=[f"{f}-{'periodic' if m else 'plain'}" for f, m in CASES])
def test_cells_match_numpy(harness, shared_dir, family, periodic_mode):
    from addon.core import evaluator
    from addon.core.evaluators import CELL_CHANNELS, grid_coords
    p, z, per = _setup(shared_dir, family, periodic_mode)
    ev = harness.HarnessEvaluator(p, z, period=per, cells=True)
    report = {}
    for off in (0.0, 0.5):
        got = ev.grid(N, *ROWS, off)
        assert len(got) == 3 and got[2].shape == (6, ROWS[1] - ROWS[0], N)
        u, v = grid_coords(N, *ROWS, off)
        report[f"grid {off}"] = _agreement(got, evaluator.evaluate(p, u, v, z, period=per,
                                                                   cells=True))
        # Cell ID constant exactly where Random is (neighbours along rows and columns)
        cid, rnd = got[2][0], got[1]
        for a, b in ((cid[:, 1:] == cid[:, :-1], rnd[:, 1:] == rnd[:, :-1]),
                     (cid[1:] == cid[:-1], rnd[1:] == rnd[:-1])):
            assert float(np.mean(a == b)) >= MIN_FRACTION, (family, off)
    u, v = _uv(5)
    got = ev.points(u, v)
    assert got[2].shape == (len(CELL_CHANNELS), NPOINTS)
    report["points"] = _agreement(got, evaluator.evaluate(p, u, v, z, period=per, cells=True))
    if periodic_mode:   # across the wrap (u + 1: exact for multiples of 1/4096): same cells
        u, v = (np.floor(t * 4096) / F32(4096) for t in (u, v))
        a, b = ev.points(u, v)[2], ev.points(u + F32(1), v)[2]
        assert float(np.mean(a[0] == b[0])) >= MIN_FRACTION, family
        assert float(np.mean(np.abs(a[1:3] - b[1:3]).max(axis=0) <= TOL)) >= MIN_FRACTION, family
    for what, (ids, *chans) in report.items():
        print(f"{family} {'periodic' if periodic_mode else 'plain'} {what}: id {ids:.5f} "
              + " ".join(f"{n} {f:.5f}/{m:.1e}" for n, (f, m) in zip(CELL_CHANNELS[1:], chans)))
        assert ids >= MIN_FRACTION, (family, what, ids)
        for name, (frac, _max) in zip(CELL_CHANNELS[1:], chans):
            assert frac >= MIN_FRACTION, (family, what, name, frac)


@pytest.mark.parametrize("periodic_mode", [False, True], ids=["plain", "periodic"])
def test_cells_build_keeps_value_and_random(harness, shared_dir, periodic_mode):
    """The CELLS build's value and random = the plain build's, bitwise (grid and points)."""
    p, z, per = _setup(shared_dir, "pave", periodic_mode)
    plain = harness.HarnessEvaluator(p, z, period=per)
    cells = harness.HarnessEvaluator(p, z, period=per, cells=True)
    assert plain._prog is not cells._prog
    a, b = plain.grid(N, *ROWS, 0.5), cells.grid(N, *ROWS, 0.5)
    assert len(a) == 2 and len(b) == 3
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    u, v = _uv(6)
    a, b = plain.points(u, v), cells.points(u, v)
    assert len(a) == 2 and len(b) == 3
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


@pytest.mark.parametrize("seamless", [False, True], ids=["plain", "seamless"])
def test_bake_engine_cell_outputs_with_the_harness(harness, shared_dir, tmp_path, seamless):
    """``bake.bake(..., backend=HarnessEvaluator)`` writes the numpy backend's cell images
    (float EXR): ids equal on >= 99.9 %, the other channels within 1e-4 on >= 99.9 %."""
    from addon.core import bake, image_io
    p = _params(shared_dir, "pave")
    outs = {}
    for name, backend in (("glsl", harness.HarnessEvaluator), ("numpy", "numpy")):
        (tmp_path / name).mkdir()
        res = bake.bake(p, N, "random,cell_id,cell_position,cell_uv,edge_distance",
                        tmp_path / name, fmt="exr", depth="float", seamless=seamless,
                        backend=backend, tile_rows=24)
        outs[name] = {lab: image_io.read_image(path)[0] for lab, path in res.files.items()}
    assert outs["glsl"].keys() == outs["numpy"].keys() and len(outs["glsl"]) == 5
    for lab, g in outs["glsl"].items():
        n = outs["numpy"][lab]
        assert g.shape == n.shape and g.shape[:2] == (N, N)
        ok = (g == n) if lab == "cell_id" else (np.abs(g.astype(F32) - n.astype(F32)) <= TOL)
        print(f"bake {lab} seamless={seamless}: {float(np.mean(ok)):.5f}")
        assert float(np.mean(ok)) >= MIN_FRACTION, (lab, seamless)


# ------------------------------------------------------------------ sources under glslang

def _glslang():
    import shutil
    exe = shutil.which("glslangValidator")
    if exe is None:
        pytest.skip("glslangValidator not installed")
    return exe


def test_plain_library_has_no_cell_code(tmp_path):
    """Without PPTBF_CELLS (or with it 0) the preprocessed harness has no cell token; with it
    1 it has them (the test can fail)."""
    import re
    import subprocess
    from addon import gpu_harness
    exe = _glslang()
    toks = {}
    for name, defs in (("none", {}), ("zero", {"PPTBF_CELLS": "0"}), ("one", {"PPTBF_CELLS": "1"})):
        path = tmp_path / f"{name}.comp"
        path.write_text(gpu_harness.harness_source(defs), encoding="utf-8")
        proc = subprocess.run([exe, "-E", str(path)], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        toks[name] = re.findall(r"\w+|\S", proc.stdout)
    assert toks["none"] == toks["zero"]
    for word in ("pptbf_cells", "cell0", "uCell0", "pptbf_cell_results"):
        assert word not in toks["none"] and word in toks["one"], word


def _blender_cells_source(points: bool, periodic: bool, vulkan: bool) -> str:
    """The Blender entry with what GPUShaderCreateInfo declares for a CELLS variant."""
    from addon.core import glsl_params as gp
    defs = {"PPTBF_CELLS": "1"}
    if points:
        defs["PPTBF_POINTS"] = "1"
    if periodic:
        defs["PPTBF_PERIODIC"] = "1"
    return glsl_helpers.blender_entry_source(*gp.blender_resources(points, periodic, cells=True),
                                             defs, vulkan)


@pytest.mark.parametrize("vulkan", [False, True], ids=["opengl", "vulkan"])
@pytest.mark.parametrize("points,periodic", [(False, False), (True, True)],
                         ids=["grid", "points-periodic"])
def test_glslang_cells_variants(tmp_path, points, periodic, vulkan):
    """The Blender CELLS variants compile for OpenGL and Vulkan (the harness one for OpenGL)."""
    import subprocess
    from addon import gpu_harness
    exe = _glslang()
    sources = {"blender": _blender_cells_source(points, periodic, vulkan)}
    if not vulkan:
        sources["harness"] = gpu_harness.harness_source(
            {"PPTBF_CELLS": "1", **({"PPTBF_PERIODIC": "1"} if periodic else {})})
    for name, src in sources.items():
        path = tmp_path / f"{name}.comp"
        path.write_text(src, encoding="utf-8")
        env = ["-V", "--target-env", "vulkan1.0"] if vulkan else ["-G", "--target-env", "opengl"]
        proc = subprocess.run([exe, *env, "-o", str(tmp_path / f"{name}.spv"), str(path)],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"{name}:\n{proc.stdout}\n{proc.stderr}"
