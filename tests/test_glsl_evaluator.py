# SPDX-License-Identifier: GPL-3.0-or-later
"""The GLSL evaluator of the bake engine on the standalone harness
(``gpu_harness.HarnessEvaluator``, moderngl / EGL; Mesa llvmpipe on the reference machines).

(a) ``grid`` at pixel offsets 0 and 0.5 (a band of rows) and ``points`` at random
    coordinates = ``NumpyEvaluator`` on shared parameter files (>= 99.9 % of the values
    within 1e-4 * max, Random within 1e-4);
(b) the periodic mode (``PPTBF_PERIODIC``) = numpy's periodic mode on the same files, snapped
    as ``bake --seamless`` does, and it repeats over the UV square (u vs u + 1, v vs v + 1);
(c) through the engine: ``bake.bake(..., backend=HarnessEvaluator)`` writes the same mask,
    mask_aa and random images as the numpy backend, seamless and not;
(d) the period slots of ``glsl_params.pack`` and, under glslang, the Blender variants
    (points, periodic) for OpenGL and Vulkan and the periodic harness.

Few files and small sizes: llvmpipe compiles each specialisation once (seconds to a minute).
"""

from __future__ import annotations

import numpy as np
import pytest

import glsl_helpers

pytestmark = pytest.mark.gpu

F32 = np.float32
N = 64
MIN_FRACTION = 0.999
# Shared files without feature kernels (the cheapest builds to compile on llvmpipe), one per
# pavement family: pave with row offset D = 3 and turbulence, paved (CROSS), paveb (BISQUARE).
# (The first paved file, FloorHerringbone0070_2, is a jitter-0 lattice whose plain build
# differs from numpy by up to 1.5e-4 * max on 0.1-0.2 % of the pixels, the known ulp-level
# window arithmetic, glsl/README.md; this test is about the evaluator, not that.)
FILES = {"pave": "cells/111357_seg_scrop", "paved": "tilings/wicker_seg_scrop",
         "paveb": "tilings/TexturesCom_FloorsVarious0030_S_seg_scrop"}


def pick_files(shared_dir, families=tuple(FILES)):
    """Paths of the shared parameter files of ``families`` (keys of FILES)."""
    out = []
    for fam in families:
        path = shared_dir / "reference" / "params" / (FILES[fam] + ".txt")
        assert path.is_file(), f"shared parameter file missing: {path}"
        out.append(str(path))
    return out


@pytest.fixture(scope="module")
def harness():
    pytest.importorskip("moderngl")
    from addon import gpu_harness
    try:
        gpu_harness.gl_info()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"no OpenGL 4.3 context: {exc}")
    return gpu_harness


@pytest.fixture(scope="module")
def files(shared_dir):
    return pick_files(shared_dir)


def _agreement(got, ref):
    """(fraction of values within 1e-4 * max, fraction of random values within 1e-4)."""
    (gv, gr), (nv, nr) = got, ref
    assert gv.shape == nv.shape and gv.dtype == np.float32
    assert not np.isnan(gv).any()
    tol = 1e-4 * max(float(np.max(nv)), 1e-30)
    return float(np.mean(np.abs(gv - nv) <= tol)), float(np.mean(np.abs(gr - nr) <= 1e-4))


def _periodic(params, zoom):
    from addon.core import periodic
    p2, z2, _moved = periodic.snap_seamless(params, zoom)
    return p2, z2, periodic.uv_period(p2, z2)


def _uv(n, seed):
    rng = np.random.default_rng(seed)
    return rng.random(n, dtype=F32), rng.random(n, dtype=F32)


def test_grid_and_points_match_numpy(harness, files):
    from addon.core.evaluators import NumpyEvaluator, grid_coords
    from addon.core.glsl_params import zoom_for
    from addon.core.params_io import read_paper
    rows = []
    for f in files:
        p = read_paper(f)
        z = zoom_for(p, N, "uv")
        ev, ref = harness.HarnessEvaluator(p, z), NumpyEvaluator(p, z)
        for off in (0.0, 0.5):
            got = ev.grid(N, 9, 41, off)
            assert got[0].shape == (32, N)
            rows.append((f, off, *_agreement(got, ref.grid(N, 9, 41, off))))
        u, v = _uv(2000, 1)
        rows.append((f, "points", *_agreement(ev.points(u, v), ref.points(u, v))))
        # a grid is the points of grid_coords, bit for bit (same program, same coordinates)
        gu, gv = grid_coords(N, 3, 11, 0.5)
        pts = ev.points(np.ascontiguousarray(gu), np.ascontiguousarray(gv))
        grd = ev.grid(N, 3, 11, 0.5)
        assert np.array_equal(pts[0], grd[0]) and np.array_equal(pts[1], grd[1])
    print("\n".join(f"{r[0].rsplit('/', 1)[-1]} {r[1]}: {r[2]:.5f} {r[3]:.5f}" for r in rows))
    for r in rows:
        assert r[2] >= MIN_FRACTION and r[3] >= MIN_FRACTION, r


def test_offset_zero_is_render_glsl(harness, files):
    """offset 0 is the kernel's i / W: the evaluator's bands = render_glsl's image."""
    from addon.core.glsl_params import zoom_for
    from addon.core.params_io import read_paper
    p = read_paper(files[0])
    img = harness.render_glsl(p, N, "uv")
    v, r = harness.HarnessEvaluator(p, zoom_for(p, N, "uv")).grid(N, 20, 50, 0.0)
    assert np.array_equal(v, img["pptbf"][20:50]) and np.array_equal(r, img["random"][20:50])


def test_periodic_mode_matches_numpy_and_repeats(harness, files):
    from addon.core.evaluators import NumpyEvaluator
    from addon.core.glsl_params import zoom_for
    from addon.core.params_io import read_paper
    rows, repeats = [], []
    for f in files:
        p2, z2, per = _periodic(read_paper(f), zoom_for(read_paper(f), N, "uv"))
        ev, ref = harness.HarnessEvaluator(p2, z2, period=per), NumpyEvaluator(p2, z2, period=per)
        grid = ev.grid(N, 0, N, 0.5)
        rows.append((f, "grid", *_agreement(grid, ref.grid(N, 0, N, 0.5))))
        u, v = _uv(2000, 2)
        a = ev.points(u, v)
        rows.append((f, "points", *_agreement(a, ref.points(u, v))))
        # u -> u + 1, v -> v + 1: the same cells and values up to the float32 rounding of the
        # geometry (and of the noise coordinates), as numpy's own periodic mode
        # (tests/test_bake.py): random values equal, values within 1e-3 * max. Multiples of
        # 1/4096, so that u + 1 itself is exact.
        u, v = (np.floor(t * 4096) / F32(4096) for t in (u, v))
        a = ev.points(u, v)
        for du, dv in ((1, 0), (0, 1)):
            b = ev.points(u + F32(du), v + F32(dv))
            same = float(np.mean(b[1] == a[1]))
            close = float(np.mean(np.abs(b[0] - a[0]) <= 1e-3 * float(np.max(a[0]))))
            repeats.append((f, f"repeat {du},{dv}", close, same))
        # and the non-periodic build differs there: the test can fail
        plain = harness.HarnessEvaluator(p2, z2)
        c, d = plain.points(u, v), plain.points(u + F32(1), v)
        assert _agreement(d, c)[1] < 0.9
    print("\n".join(f"{r[0].rsplit('/', 1)[-1]} {r[1]}: {r[2]:.5f} {r[3]:.5f}"
                     for r in rows + repeats))
    for r in rows:
        assert r[2] >= MIN_FRACTION and r[3] >= MIN_FRACTION, r
    for r in repeats:
        assert r[2] >= 0.995 and r[3] >= MIN_FRACTION, r


@pytest.mark.parametrize("seamless", [False, True], ids=["plain", "seamless"])
def test_bake_engine_with_the_harness(harness, files, tmp_path, seamless):
    """The engine with the harness evaluator class: bands, mask_aa supersamples (points),
    seamless = the numpy backend's files (masks: quantile thresholds of nearly equal values)."""
    from addon.core import bake, image_io
    from addon.core.params_io import read_paper
    p = read_paper(files[0])
    outs = {}
    for name, backend in (("glsl", harness.HarnessEvaluator), ("numpy", "numpy")):
        (tmp_path / name).mkdir()
        res = bake.bake(p, N, "mask,mask_aa,random", tmp_path / name, fmt="exr",
                        seamless=seamless, backend=backend, tile_rows=24)
        assert res.seamless is seamless and (res.period is not None) is seamless
        outs[name] = {lab: image_io.read_image(path)[0][..., 0] for lab, path in res.files.items()}
    assert outs["glsl"].keys() == outs["numpy"].keys() and len(outs["glsl"]) == 3
    for lab, g in outs["glsl"].items():
        n = outs["numpy"][lab]
        assert g.shape == n.shape == (N, N)
        same = float(np.mean(np.abs(g.astype(F32) - n.astype(F32)) <= 1e-3))
        print(f"{lab} seamless={seamless}: {same:.5f}")
        assert same >= 0.995, (lab, same)



def test_pack_period_slots():
    """The period slots after the 128-byte block: (px, py, ox, oy), then (L, ox, oy, 0) per
    octave; none without a period; integers that float32 cannot hold are refused."""
    from addon.core import glsl_params, periodic, schema
    p = schema.defaults()
    assert glsl_params.pack(p, 4.0).shape == (32,)
    per = periodic.Period(7, 6, 23, 160, ((2, 20, 21), (4, 40, 41), (8, 80, 81), (16, 160, 161)))
    a = glsl_params.pack(p, 4.0, period=per)
    assert a.shape == (32 + 4 * glsl_params.PERIOD_SLOTS,)
    assert np.array_equal(a[:32], glsl_params.pack(p, 4.0))
    assert a[32:].tolist() == [7, 6, 23, 160, 2, 20, 21, 0, 4, 40, 41, 0, 8, 80, 81, 0,
                               16, 160, 161, 0]
    assert glsl_params.pack(p, 4.0, period=(3, 5))[32:].tolist() == [3, 5] + [0] * 18
    with pytest.raises(ValueError, match="not exactly representable"):
        glsl_params.pack(p, 4.0, period=periodic.Period(3, 5, (1 << 24) + 1, 0))

# ------------------------------------------------------------------ the variants under glslang

def _blender_variant_source(points: bool, periodic: bool, vulkan: bool) -> str:
    """The Blender entry with what GPUShaderCreateInfo declares for a variant."""
    from addon.core import glsl_params as gp
    defs = {"PPTBF_POINTS": "1"} if points else {}
    if periodic:
        defs["PPTBF_PERIODIC"] = "1"
    return glsl_helpers.blender_entry_source(*gp.blender_resources(points, periodic), defs, vulkan)


@pytest.mark.parametrize("vulkan", [False, True], ids=["opengl", "vulkan"])
@pytest.mark.parametrize("points,periodic", [(True, False), (False, True), (True, True)],
                         ids=["points", "periodic", "points-periodic"])
def test_glslang_variants(tmp_path, points, periodic, vulkan):
    """The Blender variants and the periodic harness compile for OpenGL (and Vulkan)."""
    import shutil
    import subprocess
    from addon import gpu_harness
    exe = shutil.which("glslangValidator")
    if exe is None:
        pytest.skip("glslangValidator not installed")
    sources = {"blender": _blender_variant_source(points, periodic, vulkan)}
    if periodic and not vulkan:
        sources["harness"] = gpu_harness.harness_source({"PPTBF_PERIODIC": "1"})
    for name, src in sources.items():
        path = tmp_path / f"{name}.comp"
        path.write_text(src, encoding="utf-8")
        env = ["-V", "--target-env", "vulkan1.0"] if vulkan else ["-G", "--target-env", "opengl"]
        proc = subprocess.run([exe, *env, "-o", str(tmp_path / f"{name}.spv"), str(path)],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"{name}:\n{proc.stdout}\n{proc.stderr}"
