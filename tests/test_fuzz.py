# SPDX-License-Identifier: GPL-3.0-or-later
"""Property-based tests (hypothesis): random valid parameter sets give finite values that the
backends agree on, and random bytes / JSON / arguments through every reader give a valid
result or one bounded line naming the file -- never a traceback.

Profiles (environment variable ``PPTBF_FUZZ``): ``ci`` (default; derandomized, so every run
tries the same examples) and ``long`` (``make fuzz``: random seeds, many more examples).
"""

from __future__ import annotations

import json
import os
import string
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, Phase, given, settings, strategies as st  # noqa: E402

from addon import cli  # noqa: E402
from addon.core import evaluator, params_io, schema, tables  # noqa: E402
from addon.core.errors import MAX_REASON, ParamError  # noqa: E402

F32 = np.float32
REPO = Path(__file__).resolve().parents[1]

_COMMON = dict(deadline=None, suppress_health_check=list(HealthCheck), print_blob=True)
settings.register_profile("ci", derandomize=True, database=None, **_COMMON)
settings.register_profile("long", **_COMMON)
PROFILE = os.environ.get("PPTBF_FUZZ", "ci")
settings.load_profile(PROFILE)
COUNT = {"ci": dict(numpy=100, glsl=10, osl=3, files=100, cli=12),
         "long": dict(numpy=5000, glsl=400, osl=30, files=3000, cli=600)}[PROFILE]

NO_SHRINK = (Phase.explicit, Phase.reuse, Phase.generate)   # a backend call per try: report as found
TOL = 1e-4          # |d| <= TOL * max(1, max |numpy|): the oracle tests' tolerance
MIN_AGREE = 0.99    # fraction of pixels per set


# ------------------------------------------------------------------ valid parameter sets

def _value(p):
    if p.kind == "enum":
        return st.sampled_from(p.choice_values)
    if p.kind == "int":
        lo, hi = int(p.min), int(p.max)
        return st.one_of(st.sampled_from([lo, hi]), st.integers(lo, hi))
    ends = st.sampled_from([p.min, p.max])
    return st.one_of(ends, st.floats(p.min, p.max)).map(lambda x: float(F32(x)))


def _valid(d):
    if d["feature_min_kernels"] > d["feature_max_kernels"]:
        d["feature_min_kernels"], d["feature_max_kernels"] = \
            d["feature_max_kernels"], d["feature_min_kernels"]
    return schema.validate(d)


# resolution 1 (the largest coordinates) is where most former NaN were: drawn a third of the time
_FIELDS = {p.name: _value(p) for p in schema.ALL_PARAMS}
_FIELDS["resolution"] = st.one_of(st.just(1), _value(schema.BY_NAME["resolution"]))
PARAM_SETS = st.fixed_dictionaries(_FIELDS).map(_valid)


def _check_finite(name, value, random):
    assert np.all(np.isfinite(value)), f"{name}: {int((~np.isfinite(value)).sum())} non-finite"
    assert np.all(value >= 0)
    assert np.all(np.isfinite(random)) and np.all((random >= 0) & (random <= 1))


def _agreement(a, b) -> float:
    mx = max(1.0, float(np.abs(a).max()))
    return float(np.mean(np.abs(a - b) <= TOL * mx))


@settings(max_examples=COUNT["numpy"])
@given(PARAM_SETS)
def test_numpy_finite(params):
    out = evaluator.render(params, 12)
    _check_finite("numpy", out["pptbf"], out["random"])


@pytest.fixture(scope="module")
def glsl():
    harness = pytest.importorskip("addon.gpu_harness")
    try:
        harness.context()
    except harness.HarnessError as ex:
        pytest.skip(str(ex))
    return harness


def test_glsl_fuzz(glsl):
    @settings(max_examples=COUNT["glsl"], phases=NO_SHRINK)
    @given(PARAM_SETS)
    def check(params):
        ours = evaluator.render(params, 16)
        theirs = glsl.render_glsl(params, 16, specialize=False)   # one program for all sets
        _check_finite("glsl", theirs["pptbf"], theirs["random"])
        agree = (_agreement(ours["pptbf"], theirs["pptbf"]), _agreement(ours["random"], theirs["random"]))
        assert min(agree) >= MIN_AGREE, (agree, params)
    check()


def test_glsl_defined_value_at_former_nan():
    """The defaults at resolution 1, aspect ratio 0.01 (28 NaN pixels at 64² before): finite,
    equal to GLSL, and 0 exactly where the kernel's arithmetic is 0/0 (docs/reference.md)."""
    p = dict(schema.defaults(), resolution=1, aspect_ratio=0.01)
    out = evaluator.render(p, 64)
    _check_finite("numpy", out["pptbf"], out["random"])
    try:
        from addon import gpu_harness
        g = gpu_harness.render_glsl(p, 64, specialize=False)
    except Exception as ex:   # noqa: BLE001 - no OpenGL 4.3 here
        pytest.skip(f"no GLSL: {ex}")
    assert np.array_equal(out["random"], g["random"])
    assert _agreement(out["pptbf"], g["pptbf"]) == 1.0


@pytest.mark.slow
def test_osl_fuzz():
    """A few sets through the OSL backend (a Cycles bake per set in a bpy worker)."""
    osl_client = pytest.importorskip("addon.osl_client")
    pytest.importorskip("bpy")

    @settings(max_examples=COUNT["osl"], phases=NO_SHRINK)
    @given(PARAM_SETS)
    def check(params):
        zoom = evaluator.domain_zoom(params, 16)
        from addon.core.evaluators import grid_coords
        u, v = (np.ascontiguousarray(a) for a in grid_coords(16, 0, 16))
        ev = osl_client.OslWorkerEvaluator(params, zoom)
        try:
            value, random = ev.points(u, v)
        finally:
            ev.close()
        ours = evaluator.evaluate(params, u, v, zoom)
        _check_finite("osl", value, random)
        agree = (_agreement(ours[0], value), _agreement(ours[1], random))
        assert min(agree) >= MIN_AGREE, (agree, params)
    check()


# ------------------------------------------------------------------------------ readers

def _one_line(ex: Exception, path) -> None:
    msg = str(ex)
    assert "\n" not in msg and len(msg) <= 3 * MAX_REASON, msg[:500]
    assert str(path) in msg, msg


_TOKENS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10 ** 30, 10 ** 30).map(str),
    st.text(string.printable, max_size=12),
    st.sampled_from(["1e400", "-0", "nan", "0x10", "1_0", "٣", "1e-50", "", " "]),
)
_PAPER = st.builds(lambda t, ps, sep: t + sep + " ".join(ps) + sep, _TOKENS,
                   st.lists(_TOKENS, min_size=26, max_size=30), st.sampled_from(["\n", "\r\n", "\r"]))
_JSON = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False) |
                     st.integers(-10 ** 400, 10 ** 400) | st.text(max_size=10),
                     lambda kids: st.lists(kids, max_size=4) |
                     st.dictionaries(st.text(max_size=8), kids, max_size=4), max_leaves=12)


def _preset_doc(draw_params):
    return st.fixed_dictionaries({"format": st.sampled_from(["pptbf-preset", "x"]),
                                  "version": st.sampled_from([1, 2, "1", 1.0]),
                                  "parameters": draw_params})


_PARAM_VALUES = st.dictionaries(st.sampled_from(schema.NAMES + ("bogus",)), _JSON, max_size=30)
_FULL = st.builds(lambda base, over: dict(base, **over),
                  st.just({n: schema.defaults()[n] for n in schema.NAMES}), _PARAM_VALUES)


def _read(reader, path):
    try:
        return reader(path)
    except ParamError as ex:
        _one_line(ex, path)
        return None


@settings(max_examples=COUNT["files"])
@given(st.one_of(st.binary(max_size=400), _PAPER.map(lambda s: s.encode("utf-8", "surrogatepass"))))
def test_paper_reader(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("paper") / "p.txt"
    path.write_bytes(data)
    got = _read(params_io.read_paper, path)
    if got is not None:
        assert schema.validate(got) == got


@settings(max_examples=COUNT["files"])
@given(st.one_of(st.binary(max_size=400), _JSON.map(json.dumps),
                 st.one_of(_preset_doc(_PARAM_VALUES), _preset_doc(_FULL)).map(json.dumps),
                 st.integers(1, 3000).map(lambda n: "[" * n + "]" * n)))
def test_preset_reader(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("preset") / "p.json"
    path.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8", "surrogatepass"))
    got = _read(params_io.read_preset, path)
    if got is not None:
        assert schema.validate(got) == got


@settings(max_examples=COUNT["files"] // 3)
@given(st.binary(max_size=200), st.binary(max_size=200))
def test_tables_reader(tmp_path_factory, perm, noise):
    folder = tmp_path_factory.mktemp("tables")
    (folder / "permutation.txt").write_bytes(perm)
    (folder / "noise.txt").write_bytes(noise)
    try:
        tables.load_tables(folder)
    except ParamError as ex:
        msg = str(ex)
        assert "\n" not in msg and len(msg) <= 3 * MAX_REASON and str(folder) in msg, msg


@settings(max_examples=COUNT["files"])
@given(st.one_of(st.binary(max_size=300), _JSON.map(json.dumps)))
def test_jobs_reader(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("jobs") / "jobs.json"
    path.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8", "surrogatepass"))
    jobs = _read(cli._load_jobs, path)
    assert jobs is None or (isinstance(jobs, list) and jobs)


# ------------------------------------------------------------------------------ the CLI

_FLAGS = ["--preset", "--params", "--size", "--outputs", "--out", "--backend", "--format",
          "--depth", "--template", "--name", "--domain", "--tile-rows", "--aa-samples",
          "--jobs", "--tables", "--seamless"]
_ARG = st.one_of(st.sampled_from(_FLAGS), st.sampled_from(["bricks", "bricks.json", "", "0", "-1",
                                                         "8", "1e9", "mask@2", "mask_aa@1e-9",
                                                         "png", "{x}", "numpy", "osl"]),
                 st.text(max_size=8).filter(lambda s: "\0" not in s))


@settings(max_examples=COUNT["cli"])
@given(st.lists(_ARG, max_size=8))
def test_cli_arguments(tmp_path_factory, args):
    """Random ``bake`` argument lists (output folder fixed in a temp dir, size capped by the
    vocabulary): exit 0, or status 2 with exactly one 'pptbf: error:' line and no traceback."""
    out = tmp_path_factory.mktemp("cli")
    argv = [sys.executable, "-m", "addon", "bake", *args, "--out", str(out / "o"), "--quiet"]
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop("PYTHONPATH", None)
    proc = subprocess.run(argv, cwd=str(REPO), env=env, capture_output=True, text=True,
                          timeout=300, stdin=subprocess.DEVNULL)
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    if proc.returncode != 0:
        lines = proc.stderr.splitlines()
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
        assert lines[0].startswith("pptbf: error: ") and len(lines[0]) <= 1000, lines[0][:1100]
