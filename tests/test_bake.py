# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake engine (addon/core/bake.py), the periodic mode (addon/core/periodic.py) and
``python -m addon bake`` (addon/cli.py). Small sizes; the memory bound test is slow."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from addon.core import bake, evaluator, evaluators, image_io, periodic, schema, threshold
from addon.core.errors import OutputError
from addon.core.params_io import write_preset

REPO = Path(__file__).resolve().parents[1]
F32 = np.float32
ALL = "pptbf,random,mask@0.3,equalized,mask_aa"


def _params(**kw):
    p = schema.defaults()
    p.update(tiling_type=4, jittering=0.3, resolution=40, aspect_ratio=2.0,
             turbulence_amplitude=0.02, turbulence_frequency=0.5, window_smoothness=1.0,
             window_larp=0.5, threshold=0.7)
    p.update(kw)
    return schema.validate(p)


@pytest.fixture(scope="module")
def params():
    return _params()


def _centres(p, size, domain="uv"):
    """The uv-domain bake's samples: pixel centres ((i + 0.5)/N, (j + 0.5)/N), [j, i]."""
    ev = evaluators.NumpyEvaluator(p, evaluator.domain_zoom(p, size, domain))
    return evaluators.render_grid(ev, size, 0.5)


@pytest.fixture(scope="module")
def ref(params):
    return _centres(params, 64)


def _read(path):
    import OpenImageIO as oiio
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    attrs = {a.name: a.value for a in spec.extra_attribs}
    raw = inp.read_image(spec.format)
    inp.close()
    return spec, attrs, np.asarray(raw)


def _pix(path):
    return image_io.read_image(path)[0][..., 0]


def _listing(folder):
    return sorted(os.listdir(folder))


# ------------------------------------------------------------------------------- outputs

FORMATS = [("exr", "half", "half"), ("exr", "float", "float"), ("png", 8, "uint8"),
           ("png", 16, "uint16"), ("tif", 8, "uint8"), ("tif", 16, "uint16"),
           ("tif", "float", "float")]


@pytest.mark.parametrize("fmt,depth,stored", FORMATS)
def test_outputs_format_depth_channels_colorspace(tmp_path, params, ref, fmt, depth, stored):
    r = bake.bake(params, 64, ALL, tmp_path, fmt=fmt, depth=depth, name="t")
    ext = {"exr": ".exr", "png": ".png", "tif": ".tif"}[fmt]
    labels = ["pptbf", "random", "mask_030", "equalized", "mask_aa"]
    assert list(r.files) == labels
    assert _listing(tmp_path) == sorted(f"t_{lab}{ext}" for lab in labels)  # nothing else left
    top = {"uint8": 255, "uint16": 65535}.get(stored)
    for lab, path in r.files.items():
        spec, attrs, raw = _read(path)
        assert str(spec.format) == stored
        assert spec.nchannels == 1 and tuple(spec.channelnames) == ("Y",)
        assert (spec.width, spec.height) == (64, 64)
        assert "Non-Color" in attrs["ImageDescription"]
        if fmt == "exr":
            assert attrs["colorInteropID"] == "data"     # Blender 5 loads this as Non-Color
        if fmt == "png":
            assert attrs["oiio:ColorSpace"] == "Non-Color"
        # top row first: the file's first row is v = (N-1)/N
        img = raw[::-1, :, 0].astype(np.float64) / (top or 1)
        if lab == "random":
            tol = {None: 1e-3, 255: 0.5 / 255 + 1e-9, 65535: 0.5 / 65535 + 1e-9}[top]
            if stored == "float":
                tol = 0
            assert np.abs(img - ref["random"]).max() <= tol
        if lab == "pptbf":
            scale = 1.0 if top is None else r.stats["pptbf"]["scale"]
            want = ref["pptbf"] / scale
            if stored == "float":
                assert np.array_equal(img.astype(F32), ref["pptbf"])
            else:
                assert np.abs(img - want).max() <= (1e-3 * want.max() if top is None else 0.5 / top + 1e-7)
        if lab == "mask_030":
            assert set(np.unique(img)) <= {0.0, 1.0}
            assert abs(img.mean() - 0.3) <= 0.01
            assert np.array_equal(img > 0.5, threshold.binary_quantile(ref["pptbf"], 0.3) > 0)
        if lab == "mask_aa":
            assert 0 <= img.min() and img.max() <= 1
            assert abs(img.mean() - 0.7) < 0.03


def test_masks_equal_binary_quantile_with_ties(tmp_path):
    # rectangular classical window only: the value takes few distinct levels (massive ties),
    # so the quantile rule has to split a tied level by buffer order
    p = _params(tiling_type=0, window_shape=3, window_blend=0.0, jittering=0.9,
                turbulence_amplitude=0.0)
    v = _centres(p, 80)["pptbf"]
    assert np.unique(v).size < 50
    covs = [0.0, 0.1, 0.37, 0.5, 0.9, 1.0]
    r = bake.bake(p, 80, [f"mask@{c}" for c in covs] + ["mask"], tmp_path, fmt="png", tile_rows=7)
    for c in covs:
        m = _pix(r.files[f"mask_{bake.coverage_label(c)}"]) > 0
        assert np.array_equal(m, threshold.binary_quantile(v, F32(c)) > 0), c
        assert r.stats[f"mask_{bake.coverage_label(c)}"]["white_fraction"] == m.mean()
    assert np.array_equal(_pix(r.files["mask"]) > 0, threshold.binary_quantile(v, p["threshold"]) > 0)


def test_equalized_is_the_empirical_cdf(tmp_path, params, ref):
    r = bake.bake(params, 64, "equalized", tmp_path, fmt="exr", depth="float", tile_rows=5)
    eq = _pix(r.files["equalized"]).astype(np.float64)
    v = ref["pptbf"].ravel().astype(np.float64)
    uniq, inv, cnt = np.unique(v, return_inverse=True, return_counts=True)
    less = np.concatenate(([0], np.cumsum(cnt)[:-1]))     # values strictly smaller
    exact = (less / v.size)[inv].reshape(64, 64)
    bound = r.stats["equalized"]["rank_error_bound"]
    assert bound < 1e-3
    assert np.abs(eq - exact).max() <= bound + 1e-6
    assert eq.min() == 0 and eq.max() < 1
    # ties get equal rank, order is kept
    o = np.argsort(v, kind="stable")
    assert np.all(np.diff(eq.ravel()[o]) >= 0)
    for k in np.flatnonzero(cnt > 1)[:20]:
        assert np.unique(eq.ravel()[inv == k]).size == 1


def test_equalized_zero_background_stays_zero(tmp_path):
    p = _params(tiling_type=0, window_shape=3, window_blend=0.0, jittering=0.9, turbulence_amplitude=0.0)
    v = _centres(p, 48)["pptbf"]
    r = bake.bake(p, 48, "equalized", tmp_path)
    eq = _pix(r.files["equalized"])
    assert np.all(eq[v == v.min()] == 0)
    assert r.stats["equalized"]["rank_error_bound"] == 0.0     # few distinct levels: exact
    lv = np.unique(v)
    for x in lv:
        assert np.all(eq[v == x] == F32(np.count_nonzero(v < x) / v.size))


def test_coverage_labels():
    assert [bake.coverage_label(c) for c in (0.3, 0.125, 1.0, 0.05, 0.0, 0.5)] == \
        ["030", "0125", "100", "005", "000", "050"]
    outs = bake.parse_outputs(" mask, mask@0.3 ,mask_aa@0.125,random")
    assert [o.label for o in outs] == ["mask", "mask_030", "mask_aa_0125", "random"]


# -------------------------------------------------------------------------------- tiling

@pytest.mark.parametrize("seamless", [False, True])
def test_small_tiles_equal_one_tile_bitwise(tmp_path, params, seamless):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    ra = bake.bake(params, 48, ALL, a, tile_rows=1, seamless=seamless)
    rb = bake.bake(params, 48, ALL, b, tile_rows=5, seamless=seamless)
    rc = bake.bake(params, 48, ALL, tmp_path, tile_rows=10 ** 6, seamless=seamless)
    for lab in ra.files:
        one = _pix(rc.files[lab])
        assert np.array_equal(_pix(ra.files[lab]), one, equal_nan=True), lab
        assert np.array_equal(_pix(rb.files[lab]), one, equal_nan=True), lab


def test_progress_is_monotone_and_ends_at_one(tmp_path, params):
    seen = []
    bake.bake(params, 40, "mask,random", tmp_path, tile_rows=8,
              progress=lambda f, m: seen.append((f, m)))
    fr = [f for f, _ in seen]
    assert fr == sorted(fr) and fr[-1] == 1.0 and 0 <= fr[0] < 0.5
    assert any("evaluating" in m for _, m in seen)


# ----------------------------------------------------------------- cancel, failure, errors

def test_cancel_after_first_tile_leaves_nothing(tmp_path, params):
    calls = []

    def cancel():
        calls.append(1)
        return len(calls) >= 3     # 1: before the bake, 2: first band, 3: second band

    with pytest.raises(bake.BakeCancelled):
        bake.bake(params, 64, ALL, tmp_path, tile_rows=8, cancel=cancel)
    assert len(calls) == 3
    assert _listing(tmp_path) == []


class _Failing:
    """A point backend that fails on its n-th evaluation."""

    name = "failing"

    def __init__(self, n):
        self.n, self.calls = n, 0

    def evaluate(self, params, u, v, zoom, tables=None, period=None):
        self.calls += 1
        if self.calls == self.n:
            raise RuntimeError("simulated failure")
        return evaluator.evaluate(params, u, v, zoom, tables, period=period)


@pytest.mark.parametrize("n", [2, 9])     # 2: pass A (evaluation); 9: pass D (mask_aa supersamples)
def test_failure_leaves_nothing(tmp_path, params, n):
    (tmp_path / "keep.txt").write_text("x")
    be = _Failing(n)
    with pytest.raises(RuntimeError, match="simulated"):
        bake.bake(params, 64, ALL, tmp_path, tile_rows=8, backend=be)
    assert be.calls == n
    assert _listing(tmp_path) == ["keep.txt"]


def test_failed_bake_keeps_previous_files(tmp_path, params):
    r = bake.bake(params, 32, "mask", tmp_path, fmt="png", name="x")
    before = Path(r.files["mask"]).read_bytes()
    with pytest.raises(RuntimeError):
        bake.bake(params, 32, "mask", tmp_path, fmt="png", name="x", tile_rows=4, backend=_Failing(2))
    assert Path(r.files["mask"]).read_bytes() == before
    assert _listing(tmp_path) == ["x_mask.png"]


def test_unwritable_output_folder(tmp_path, params):
    (tmp_path / "file").write_text("x")
    for folder, why in ((tmp_path / "missing", "does not exist"), (tmp_path / "file", "not a folder"),
                        ("/proc", "")):
        with pytest.raises(OutputError) as ei:
            bake.bake(params, 16, "mask", folder)
        assert str(folder) in str(ei.value) and why in str(ei.value)
        assert "\n" not in str(ei.value)


@pytest.mark.parametrize("template,fragment", [
    ("{nam}_{output}", "unknown field '{nam}'"),
    ("sub/{output}", "path separator"),
    ("..\\{output}", "path separator"),
    ("", "empty"),
    ("{}", "positional field"),
    ("{name}", "same file"),
    ("{output", "template '{output'"),
])
def test_bad_template(tmp_path, params, template, fragment):
    with pytest.raises(bake.BakeError) as ei:
        bake.bake(params, 16, "mask,random", tmp_path, template=template)
    assert fragment in str(ei.value)
    assert _listing(tmp_path) == []


def test_empty_name_from_template(tmp_path, params):
    with pytest.raises(bake.BakeError, match="empty file name"):
        bake.bake(params, 16, "mask", tmp_path, template="{name}", name="")


@pytest.mark.parametrize("outputs,fragment", [
    ("foo", "unknown output 'foo'"), ("mask@1.5", "outside [0, 1]"), ("mask@x", "not a number"),
    ("random@0.3", "only mask and mask_aa"), ("mask@0.3,mask@0.30", "same file label"), ("", "no outputs"),
])
def test_bad_outputs(tmp_path, params, outputs, fragment):
    with pytest.raises(bake.BakeError) as ei:
        bake.bake(params, 16, outputs, tmp_path)
    assert fragment in str(ei.value)


@pytest.mark.parametrize("fmt,depth", [("png", "half"), ("png", "float"), ("exr", 8), ("exr", 16),
                                       ("tif", "half"), ("jpg", None)])
def test_bad_format_depth(tmp_path, params, fmt, depth):
    with pytest.raises(bake.BakeError, match="format|depth"):
        bake.bake(params, 16, "mask", tmp_path, fmt=fmt, depth=depth)


def test_pixel_centres_in_uv_and_i_over_n_in_paper(tmp_path, params):
    (tmp_path / "uv").mkdir()
    r = bake.bake(params, 32, "pptbf", tmp_path / "uv", fmt="exr")
    assert np.array_equal(_pix(r.files["pptbf"]), _centres(params, 32)["pptbf"])
    (tmp_path / "paper").mkdir()
    r = bake.bake(params, 32, "pptbf", tmp_path / "paper", domain="paper")
    assert np.array_equal(_pix(r.files["pptbf"]), evaluator.render(params, 32, "paper")["pptbf"])
    assert r.params is not None and bake.pixel_offset("paper") == 0.0


class _Counting(evaluators.NumpyEvaluator):
    """A numpy evaluator class that counts its calls (the engine instantiates it)."""

    calls = []

    def grid(self, size, j0, j1, offset=0.0):
        self.calls.append(("grid", j1 - j0, offset))
        return super().grid(size, j0, j1, offset)

    def points(self, u, v):
        self.calls.append(("points", u.size))
        return super().points(u, v)


@pytest.mark.parametrize("seamless", [False, True])
def test_evaluator_class_backend_has_every_feature(tmp_path, params, seamless):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    _Counting.calls = []
    ra = bake.bake(params, 40, ALL, a, backend=_Counting, seamless=seamless, tile_rows=9)
    rb = bake.bake(params, 40, ALL, b, seamless=seamless)
    assert ra.backend == "numpy" and {c[0] for c in _Counting.calls} == {"grid", "points"}
    assert [c[1] for c in _Counting.calls if c[0] == "grid"] == [9, 9, 9, 9, 4]
    assert all(c[2] == 0.5 for c in _Counting.calls if c[0] == "grid")
    for lab in ra.files:
        assert np.array_equal(_pix(ra.files[lab]), _pix(rb.files[lab]), equal_nan=True), lab


def test_unknown_or_unavailable_backend(tmp_path, params):
    with pytest.raises(bake.BakeError, match="unknown backend 'cuda'"):
        bake.bake(params, 16, "mask", tmp_path, backend="cuda")
    with pytest.raises(bake.BakeError, match="instance"):
        bake.bake(params, 16, "mask", tmp_path, backend=evaluators.NumpyEvaluator(params, 10.0))
    assert _listing(tmp_path) == []


def test_iter_bake_steps_by_band_and_close_cancels(tmp_path, params):
    steps = bake.iter_bake(params, 32, "mask,random", tmp_path, tile_rows=8)
    fr = [next(steps) for _ in range(3)]
    assert fr == sorted(fr) and 0 <= fr[0] < fr[2] < 1
    assert any(n.endswith(".tmp.exr") or ".tmp" in n for n in _listing(tmp_path))
    steps.close()
    assert _listing(tmp_path) == []
    done = list(bake.iter_bake(params, 32, "mask", tmp_path, tile_rows=8))
    assert len(done) >= 8 and _listing(tmp_path) == ["pptbf_mask.exr"]


# ----------------------------------------------------------------------- periodic, seamless

def _random_params(seed, code):
    r = np.random.default_rng(seed)
    p = schema.defaults()
    p.update(tiling_type=code, jittering=float(F32(r.uniform(0, 1))), resolution=int(r.integers(15, 60)),
             window_blend=float(F32(r.uniform(0, 1))), feature_bombing=int(r.integers(0, 6)),
             feature_max_kernels=int(r.integers(1, 4)), window_smoothness=float(F32(r.uniform(0, 2))),
             turbulence_amplitude=float(F32(r.uniform(0, 0.05))),
             turbulence_frequency=float(F32(r.uniform(0, 1))), rotation=float(F32(r.uniform(0, 2))),
             aspect_ratio=float(F32(r.uniform(0.5, 2))))
    return schema.validate(p)


def test_period_none_is_the_reference():
    u, v = evaluator.pixel_grid(24)
    for code in (0, 3, 6, 12, 15, 17):
        p = _random_params(code, code)
        z = evaluator.domain_zoom(p, 24)
        a = evaluator.evaluate(p, u, v, z)
        b = evaluator.evaluate(p, u, v, z, period=None)
        assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b))


def test_periodic_mode_is_the_reference_where_it_does_not_wrap():
    # pave tilings, positive domain, a period far larger than the region: the wrap is the
    # identity and the periodic path must give the reference bit for bit
    u, v = evaluator.pixel_grid(32)
    for code in (0, 1, 3, 4, 5, 6, 7, 9):
        p = _random_params(code + 50, code)
        p["rotation"] = 0.0
        z = evaluator.domain_zoom(p, 32)
        a = evaluator.evaluate(p, u, v, z)
        b = evaluator.evaluate(p, u, v, z, period=periodic.Period(10 ** 6, 10 ** 6))
        assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b)), code


@pytest.mark.parametrize("code", range(18))
def test_periodic_mode_repeats_over_the_uv_square(code):
    p = _random_params(code + 7, code)
    z = evaluator.domain_zoom(p, 32)
    p2, Z, moved = periodic.snap_seamless(p, z)
    assert periodic.check_periodic(p2, Z) == []
    per = periodic.uv_period(p2, Z)
    u, v = evaluator.pixel_grid(32)
    a, ra = evaluator.evaluate(p2, u, v, Z, period=per)
    for du, dv in ((1, 0), (0, 1), (-1, 2)):
        b, rb = evaluator.evaluate(p2, u + F32(du), v + F32(dv), Z, period=per)
        assert np.mean(ra == rb) > 0.99             # the cells' random values repeat exactly
        d = np.abs(a - b)
        assert np.nanmax(d) < 0.05 and np.mean(d > 1e-3) < 0.01   # values up to float32 geometry


def test_snap_seamless_reports_what_moved():
    p = _params(rotation=0.3, aspect_ratio=1.7, turbulence_frequency=0.33, resolution=55)
    p2, Z, moved = periodic.snap_seamless(p, evaluator.domain_zoom(p, 64))
    assert moved["rotation"] == (pytest.approx(0.3), 0.5)
    assert moved["zoom"] == (pytest.approx(400 / 55), 8.0)     # 7.27 -> 8 (a multiple of D = 2)
    assert Z == 8 and p2["aspect_ratio"] == float(F32(8 / 5))
    assert p2["turbulence_frequency"] * 8 * 0.5 == pytest.approx(1.0)
    assert set(moved) == {"rotation", "zoom", "aspect_ratio", "turbulence_frequency"}
    q, Zq, none = periodic.snap_seamless(p2, Z)
    assert none == {} and Zq == Z and q == p2


def _steps(img):
    """Mean |step| between neighbouring columns: interior ones and the wrap (N-1 -> 0)."""
    inner = np.nanmean(np.abs(np.diff(img, axis=1)), axis=0)
    wrap = np.nanmean(np.abs(img[:, 0] - img[:, -1]))
    return inner, wrap


@pytest.mark.parametrize("kw", [dict(), dict(tiling_type=16, rotation=0.4, jittering=0.8),
                                dict(tiling_type=7, turbulence_amplitude=0.08, resolution=33)])
def test_seamless_edges(tmp_path, kw):
    N = 192
    p = _params(**kw)
    seam = bake.bake(p, N, "pptbf", tmp_path, name="s", seamless=True)
    plain = bake.bake(p, N, "pptbf", tmp_path, name="p")
    assert seam.seamless and seam.period is not None and plain.moved == {}
    s, n = _pix(seam.files["pptbf"]), _pix(plain.files["pptbf"])
    wraps, plain_wraps = [], []
    for img_s, img_n in ((s, n), (s.T, n.T)):        # columns N-1 -> 0, then rows N-1 -> 0
        inner, wrap = _steps(img_s)
        assert 0.8 * inner.min() <= wrap <= 1.2 * inner.max(), (inner.min(), wrap, inner.max())
        wraps.append(wrap)
        plain_wraps.append(_steps(img_n)[1])
    assert sum(plain_wraps) > 2 * sum(wraps), (plain_wraps, wraps)
    # the wrap step is an ordinary step of the periodic function: column/row -1 is column/row N-1
    t = (np.arange(N, dtype=F32) + F32(0.5)) / F32(N)     # pixel centres (uv domain)
    m1 = np.full(N, F32(-0.5) / F32(N))
    kp, Z = seam.params, F32(seam.zoom)
    col, _ = evaluator.evaluate(kp, m1, t, Z, period=seam.period)
    row, _ = evaluator.evaluate(kp, t, m1, Z, period=seam.period)
    assert np.abs(col - s[:, -1]).max() < 1e-3 and np.abs(row - s[-1, :]).max() < 1e-3


# ------------------------------------------------------------------------------------ CLI

def _run(*args, cwd=REPO, timeout=300):
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return subprocess.run([sys.executable, "-m", "addon", *map(str, args)], cwd=str(cwd), env=env,
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def _one_line_error(proc, *fragments):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if "error" in ln]
    assert len(lines) == 1 and lines[0].startswith("pptbf: error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])


def test_cli_bake_preset(tmp_path):
    proc = _run("bake", "--preset", "bricks", "--size", 48, "--outputs", "mask@0.3,random",
                "--out", tmp_path, "--format", "png", "--seamless", "--tile-rows", 8)
    assert proc.returncode == 0, proc.stderr
    assert _listing(tmp_path) == ["bricks_mask_030.png", "bricks_random.png"]
    import re
    white = float(re.search(r"white fraction ([0-9.]+)", proc.stdout).group(1))
    assert abs(white - 0.3) <= 0.01 and "seamless: moved" in proc.stdout
    assert "%" in proc.stderr and "evaluating" in proc.stderr          # progress on stderr
    assert abs((_pix(tmp_path / "bricks_mask_030.png") > 0).mean() - 0.3) <= 0.01


def test_cli_bake_errors(tmp_path):
    pf = tmp_path / "p.json"
    write_preset(pf, _params(), name="p")
    _one_line_error(_run("bake", "--params", pf, "--size", 16, "--outputs", "mask", "--out", tmp_path,
                         "--backend", "cuda"), "unknown backend 'cuda'")
    _one_line_error(_run("bake", "--params", pf, "--size", 16, "--outputs", "mask", "--out", tmp_path,
                         "--template", "a/{output}"), "path separator")
    (tmp_path / "file").write_text("x")
    _one_line_error(_run("bake", "--params", pf, "--size", 16, "--outputs", "mask",
                         "--out", tmp_path / "file" / "sub"), "cannot create output folder")
    _one_line_error(_run("bake", "--params", pf, "--outputs", "mask", "--out", tmp_path), "--size")
    _one_line_error(_run("bake", "--preset", "no-such-preset", "--size", 16, "--outputs", "mask",
                         "--out", tmp_path), "preset 'no-such-preset' not found", "bricks")
    _one_line_error(_run("bake", "--params", pf, "--size", 16, "--outputs", "mask@2",
                         "--out", tmp_path), "outside [0, 1]")
    _one_line_error(_run("bake", "--params", pf, "--size", 16, "--outputs", "mask", "--out", tmp_path,
                         "--format", "png", "--depth", "half"), "depth")
    assert _listing(tmp_path) == ["file", "p.json"]


def test_cli_jobs_file_with_a_bad_job(tmp_path):
    pf = tmp_path / "p.json"
    write_preset(pf, _params(), name="p")
    (tmp_path / "out").mkdir()
    jobs = [
        {"params": "p.json", "size": 32, "outputs": ["mask", "random"], "out": "out", "format": "png"},
        {"params": "p.json", "size": 32, "outputs": "mask,bogus", "out": "out", "name": "bad"},
        {"preset": "bricks", "size": 32, "outputs": "pptbf", "out": "out", "seamless": True,
         "depth": "half", "template": "{name}-{size}-{output}"},
        {"params": "p.json", "size": 32, "outputs": "mask", "out": "p.json/sub", "name": "nowhere"},
    ]
    jf = tmp_path / "jobs.json"
    jf.write_text(json.dumps(jobs))
    proc = _run("bake", "--jobs", jf)
    assert proc.returncode == 2, proc.stderr
    assert _listing(tmp_path / "out") == ["bricks-32-pptbf.exr", "p_mask.png", "p_random.png"]
    err = [ln for ln in proc.stderr.splitlines() if "error" in ln]
    assert any("job 2 (bad)" in ln and "unknown output 'bogus'" in ln for ln in err), proc.stderr
    assert any("job 4 (nowhere)" in ln and "cannot create output folder" in ln for ln in err), \
        proc.stderr
    assert err[-1] == "pptbf: error: 2 of 4 jobs failed (job 2, 4)"
    assert "%" in proc.stderr
    assert "wrote" in proc.stdout and "seamless" in proc.stdout
    _one_line_error(_run("bake", "--jobs", jf, "--size", 8), "--jobs cannot be combined")
    (tmp_path / "bad.json").write_text("{")
    _one_line_error(_run("bake", "--jobs", tmp_path / "bad.json"), "not valid JSON")


def test_cli_bake_with_a_backend_from_the_table(tmp_path, monkeypatch, capsys):
    """Backends come from addon.backends (evaluator classes); the engine drives them by bands."""
    from addon import backends, cli

    class Probe(evaluators.NumpyEvaluator):
        name = "osl"
        calls = []

        def grid(self, size, j0, j1, offset=0.0):
            self.calls.append((size, j1 - j0, offset))
            return super().grid(size, j0, j1, offset)

    monkeypatch.setitem(backends._LOADERS, "osl", lambda: Probe)
    pf = tmp_path / "p.json"
    write_preset(pf, _params(), name="p")
    out = tmp_path / "new" / "maps"
    assert cli.main(["bake", "--params", str(pf), "--size", "24", "--outputs", "mask", "--out",
                     str(out), "--backend", "osl", "--quiet", "--tile-rows", "10"]) == 0
    assert Probe.calls == [(24, 10, 0.5), (24, 10, 0.5), (24, 4, 0.5)]
    assert "osl" in capsys.readouterr().out and _listing(out) == ["p_mask.exr"]


def test_cli_failed_bake_removes_the_folder_it_made(tmp_path):
    proc = _run("bake", "--preset", "bricks", "--size", 16, "--outputs", "mask", "--out",
                tmp_path / "a" / "b", "--template", "{nope}")
    _one_line_error(proc, "template")
    assert _listing(tmp_path) == []


@pytest.mark.parametrize("name", ["bricks", "Bricks", "BRICKS.json", "Herringbone"])
def test_preset_names_work_the_same_everywhere(tmp_path, name):
    proc = _run("bake", "--preset", name, "--size", 16, "--outputs", "mask", "--out", tmp_path,
                "--format", "png", "--backend", "numpy")
    assert proc.returncode == 0, proc.stderr
    stem = name.lower().replace(".json", "")
    assert _listing(tmp_path) == [f"{stem}_mask.png"]
    proc = _run("render", name, "--size", 16, "--out", tmp_path / "r" / "x.png", "--backend", "numpy")
    assert proc.returncode == 0, proc.stderr
    jobs = tmp_path / "jobs.json"
    jobs.write_text(json.dumps([{"preset": name, "size": 8, "outputs": "mask", "out": "j",
                                 "backend": "numpy"}]))
    proc = _run("bake", "--jobs", jobs)
    assert proc.returncode == 0, proc.stderr
    assert _listing(tmp_path / "j") == [f"{stem}_mask.exr"]


# ------------------------------------------------------------------------------ memory

@pytest.mark.slow
def test_memory_bound_scaled(tmp_path):
    """2048^2 mask bake: peak RSS growth over a tiny bake below 1/16 of the 8192^2 budget."""
    sys.path.insert(0, str(REPO / "bench"))
    try:
        import bench_bake
    finally:
        sys.path.pop(0)
    _, small, _ = bench_bake.run_one(64, "bricks", "mask", "png", str(tmp_path))
    _, big, _ = bench_bake.run_one(2048, "bricks", "mask", "png", str(tmp_path))
    budget = 1500.0
    assert big < small + (budget - small) * (2048 ** 2 / 8192 ** 2), (small, big)
