# SPDX-License-Identifier: GPL-3.0-or-later
"""The command line interface: argument handling and one-line errors (addon/cli.py).

The bad-input paths run ``python -m addon`` in a subprocess; the argument handling
of a successful render uses a fake backend (the real end-to-end render is tested
with the evaluator).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from addon import cli
from addon.core.evaluators import Evaluator
from addon.core import image_io
from addon.core.params_io import write_paper
from addon.core.schema import defaults
from addon.core.threshold import binary_paper, binary_quantile

REPO = Path(__file__).resolve().parents[1]
GOOD = ("5 1 55 0.359 0.850971 0.034 0.872 0.547 1 10 0 2 0 0.812 0.01 0 2 0 5 1 1 0.855 "
        "0.855 1 1 0.0844974 1 0")


def _run(*args, cwd=REPO):
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return subprocess.run([sys.executable, "-m", "addon", *map(str, args)], cwd=str(cwd),
                          env=env, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)


def _paper(tmp_path, line2, line1="0.5", name="p.txt"):
    p = tmp_path / name
    p.write_bytes((line1 + "\r\n" + line2 + "\r\n").encode())
    return p


def _with(k, tok):
    t = GOOD.split()
    t[k] = tok
    return " ".join(t)


def _assert_one_line_error(proc, *fragments):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("pptbf: error: "), lines[0]
    assert "Traceback" not in proc.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


BAD_INPUTS = [
    ("non-numeric", lambda: _with(11, "abc"), ":2: field 'window_norm' (#11):", "not a number"),
    ("nan", lambda: _with(4, "nan"), ":2: field 'aspect_ratio' (#4):", "NaN"),
    ("enum", lambda: _with(0, "18"), ":2: field 'tiling_type' (#0):", "not one of the codes"),
    ("range", lambda: _with(11, "0"), ":2: field 'window_norm' (#11):",
     "value 0.0 outside [1, 3]"),
    ("count", lambda: " ".join(GOOD.split()[:27]), ":2:", "expected 28 numbers, found 27"),
]


@pytest.mark.parametrize("case, line2, where, what", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
@pytest.mark.parametrize("ext", [".npz", ".png"])
def test_bad_parameter_files(tmp_path, case, line2, where, what, ext):
    p = _paper(tmp_path, line2())
    outdir = tmp_path / "out"
    outdir.mkdir()
    out = outdir / ("o" + ext)
    proc = _run("render", p, "--size", 8, "--out", out)
    line = _assert_one_line_error(proc, str(p) + where, what)
    assert line.startswith(f"pptbf: error: {p}:2:")
    assert not out.exists() and os.listdir(outdir) == []


def test_bad_threshold_line(tmp_path):
    p = _paper(tmp_path, GOOD, line1="1.5")
    out = tmp_path / "o.npz"
    _assert_one_line_error(_run("render", p, "--size", 8, "--out", out),
                           f"{p}:1: field 'threshold':", "outside [0, 1]")
    assert not out.exists()


def test_missing_file(tmp_path):
    p = tmp_path / "absent.txt"
    out = tmp_path / "o.npz"
    _assert_one_line_error(_run("render", p, "--size", 8, "--out", out), str(p), "no such file")
    assert not out.exists()
    pj = tmp_path / "absent.json"
    _assert_one_line_error(_run("render", pj, "--size", 8, "--out", out), str(pj))
    assert os.listdir(tmp_path) == []


def test_bad_preset(tmp_path):
    p = tmp_path / "p.json"
    p.write_text('{"format": "pptbf-preset",\n "version": 1,\n "parameters": {\n "x": 1}}')
    out = tmp_path / "o.npz"
    _assert_one_line_error(_run("render", p, "--size", 8, "--out", out), str(p), "field 'x'")
    p.write_text('{"format": "pptbf-preset", \n"version": 1,,}')
    _assert_one_line_error(_run("render", p, "--size", 8, "--out", out), f"{p}:2:",
                           "invalid JSON")
    assert not out.exists()


def test_bad_arguments(tmp_path):
    p = _paper(tmp_path, GOOD)
    out = tmp_path / "o.npz"
    cases = [
        (["render", p, "--size", 8], "--out"),                       # missing --out
        (["render", p, "--out", out], "--size"),
        (["render", p, "--size", 0, "--out", out], "size 0 outside [1, 8192]"),
        (["render", p, "--size", "x", "--out", out], "invalid size"),
        (["render", p, "--size", 8, "--out", out, "--backend", "cuda"], "invalid choice: 'cuda'"),
        (["render", p, "--size", 8, "--out", out, "--domain", "xy"], "invalid choice"),
        (["render", p, "--size", 8, "--out", out, "--threshold-rule", "otsu"], "invalid choice"),
        (["render", p, "--size", 8, "--out", out, "--bogus"], "unrecognized arguments"),
        (["render", p, "--size", 8, "--out", out, "--threshold", "1.5"],
         "--threshold: field 'threshold': value 1.5 outside [0, 1]"),
        (["render", p, "--size", 8, "--out", out, "--threshold", "nan"], "field 'threshold'"),
        (["render", p, "--size", 8, "--out", tmp_path / "o.jpg"], "unsupported format '.jpg'"),
        (["render", p, "--size", 8, "--out", tmp_path / "p.txt" / "o.npz"], "is not a folder"),
        (["render", p, "--size", 8, "--out", out, "--tables", tmp_path / "none"],
         "tables folder does not exist"),
        (["frobnicate"], "invalid choice"),
    ]
    for args, fragment in cases:
        _assert_one_line_error(_run(*args), fragment)
    assert sorted(os.listdir(tmp_path)) == ["p.txt"]


def test_bad_tables_folder(tmp_path):
    p = _paper(tmp_path, GOOD)
    tabs = tmp_path / "tabs"
    tabs.mkdir()
    (tabs / "permutation.txt").write_text("# a\n# b\n" + "\n".join(["0"] * 1024) + "\n")
    (tabs / "noise.txt").write_text("# a\n# b\n" + "\n".join(["0.5"] * 1024) + "\n")
    out = tmp_path / "o.npz"
    _assert_one_line_error(_run("render", p, "--size", 8, "--out", out, "--tables", tabs),
                           f"{tabs / 'permutation.txt'}:4:", "not a permutation")
    assert not out.exists()


def test_help_and_no_command():
    proc = _run("render", "--help")
    assert proc.returncode == 0
    for word in (".npz", ".exr", ".tif", ".png", "quantile", "paper", "--tables", "numpy"):
        assert word in proc.stdout
    proc = _run()
    assert proc.returncode == 2 and "usage" in proc.stderr


# ------------------------------------------------------------------ argument handling (fake)

class FakeBackend:
    """An evaluator class standing in for every backend: records what the CLI asks of it."""

    def __init__(self):
        self.calls = []
        rec = self

        class Fake(Evaluator):
            name = "fake"

            def grid(self, size, j0, j1, offset=0.0):
                rec.calls.append((self.params, size, float(self.zoom), self.tables, offset))
                j, i = np.mgrid[j0:j1, 0:size].astype(np.float32)
                pptbf = (i + np.float32(size) * j) / np.float32(size * size)  # increasing, C order
                return pptbf.astype(np.float32), np.full(pptbf.shape, 0.25, np.float32)

        self.cls = Fake


@pytest.fixture
def fake(monkeypatch):
    from addon import backends
    backend = FakeBackend()
    monkeypatch.setattr(backends, "resolve", lambda name: (backend.cls, "fake"))
    return backend


def test_backends_defined_in_one_place():
    from addon import backends
    parser = cli.build_parser()
    render = parser._subparsers._group_actions[0].choices["render"]
    (backend,) = [a for a in render._actions if a.dest == "backend"]
    assert tuple(backend.choices) == backends.NAMES and backend.default == "auto"


def test_render_npz_with_fake_backend(fake, tmp_path, capsys):
    p = tmp_path / "p.txt"
    write_paper(p, dict(defaults(), threshold=0.3))
    out = tmp_path / "o.npz"
    assert cli.main(["render", str(p), "--size", "16", "--out", str(out)]) == 0
    (params, size, zoom, tables, offset), = fake.calls
    assert size == 16 and zoom == 400 / params["resolution"] and tables.name == "project"
    assert offset == 0.0     # render: the reference sampler (i/N, j/N)
    assert params["threshold"] == pytest.approx(0.3)
    with np.load(out) as z:
        assert z["pptbf"].dtype == np.float32 and z["pptbf"].shape == (16, 16)
        assert z["binary"].dtype == np.uint8
        assert np.count_nonzero(z["binary"]) == round(0.3 * 256)   # quantile rule
        assert np.array_equal(z["binary"], binary_quantile(z["pptbf"], np.float32(0.3)))
        assert z["binary"][15, 15] == 255 and z["binary"][0, 0] == 0  # row j = y index j
        assert np.all(z["random"] == np.float32(0.25))
    assert "wrote" in capsys.readouterr().out
    assert sorted(os.listdir(tmp_path)) == ["o.npz", "p.txt"]


def test_render_options_with_fake_backend(fake, tmp_path, shared_dir):
    p = tmp_path / "p.txt"
    write_paper(p, dict(defaults(), threshold=0.3))
    out = tmp_path / "o.npz"
    tabs = shared_dir / "reference" / "tables"
    assert cli.main(["render", str(p), "--size", "20", "--domain", "paper", "--tables", str(tabs),
                     "--threshold-rule", "paper", "--threshold", "0.6", "--out", str(out)]) == 0
    (params, size, zoom, tables, offset), = fake.calls
    assert (size, zoom) == (20, np.float32(20) / np.float32(params["resolution"]))
    assert tables.perm[0] == 673
    with np.load(out) as z:
        expect, _ = binary_paper(z["pptbf"], np.float32(0.6))
        assert np.array_equal(z["binary"], expect)


def test_render_image_outputs_with_fake_backend(fake, tmp_path):
    p = tmp_path / "p.json"
    from addon.core.params_io import write_preset
    write_preset(p, dict(defaults(), threshold=0.5))
    for ext in (".png", ".tif", ".exr"):
        out = tmp_path / ("o" + ext)
        assert cli.main(["render", str(p), "--size", "8", "--out", str(out)]) == 0
    pix, names = image_io.read_image(tmp_path / "o.png")
    assert pix.dtype == np.uint8 and names == ("Y",)
    assert np.count_nonzero(pix) == 32 and pix[7, 7, 0] == 255 and pix[0, 0, 0] == 0
    pix, _ = image_io.read_image(tmp_path / "o.tif")
    assert pix.dtype == np.uint16 and pix[7, 7, 0] == 65535 and pix[0, 0, 0] == 0
    pix, names = image_io.read_image(tmp_path / "o.exr")
    ch = {n: pix[..., k] for k, n in enumerate(names)}
    assert set(ch) == {"pptbf", "random", "binary"}
    assert ch["pptbf"][7, 7] == np.float32(63 / 64) and np.all(ch["random"] == 0.25)
    assert set(np.unique(ch["binary"])) == {0.0, 1.0}


def test_backend_failure_is_one_line(monkeypatch, tmp_path, capsys):
    from addon import backends

    def missing():
        raise ImportError("no module named evaluator")
    monkeypatch.setitem(backends._LOADERS, "numpy", missing)
    p = tmp_path / "p.txt"
    write_paper(p, defaults())
    with pytest.raises(SystemExit) as ei:
        cli.main(["render", str(p), "--size", "4", "--out", str(tmp_path / "o.npz"),
                  "--backend", "numpy"])
    assert ei.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "backend 'numpy' is not available" in err[0]
    assert not (tmp_path / "o.npz").exists()


# ------------------------------------------------- issue 10: tracebacks, unclear errors, names

def _preset_json(params_text: str) -> str:
    return ('{"format": "pptbf-preset", "version": 1, "parameters": ' + params_text + "}")


def _defaults_with(name, raw) -> str:
    import json
    body = json.dumps(defaults())
    return body.replace(f'"{name}": {json.dumps(defaults()[name])}', f'"{name}": {raw}', 1)


def test_huge_json_integer_is_out_of_range(tmp_path):
    p = tmp_path / "big.json"
    p.write_text(_preset_json(_defaults_with("jittering", "1" + "0" * 400)))
    line = _assert_one_line_error(_run("render", p, "--size", "4", "--out", tmp_path / "o.npz"),
                                  str(p), "field 'jittering'", "outside the float32 range")
    assert len(line) < 200
    p.write_text(_preset_json(_defaults_with("resolution", "-1" + "0" * 400)))
    _assert_one_line_error(_run("render", p, "--size", "4", "--out", tmp_path / "o.npz"),
                           str(p), "field 'resolution'", "<integer of 401 digits> outside [1, 1000]")


def test_deeply_nested_preset(tmp_path):
    p = tmp_path / "deep.json"
    p.write_text(_preset_json("[" * 100000 + "]" * 100000))
    _assert_one_line_error(_run("bake", "--params", p, "--size", "4", "--outputs", "mask",
                                "--out", tmp_path / "o"), str(p), "nested too deeply")
    assert not (tmp_path / "o").exists()


def test_empty_preset_name(tmp_path):
    _assert_one_line_error(_run("bake", "--preset", "", "--size", "4", "--outputs", "mask",
                                "--out", tmp_path / "o"), "--preset: invalid preset name ''")


def test_huge_token_gives_a_short_error(tmp_path):
    """A 6 MB token (the issue's 60 MB works the same way) is cut in the error line."""
    tok = "7" * 3_000_000 + "x" * 3_000_000
    p = _paper(tmp_path, _with(9, tok))
    line = _assert_one_line_error(_run("render", p, "--size", "4", "--out", tmp_path / "o.npz"),
                                  f"{p}:2: field 'window_arity' (#9): value '777", "is too long (6000000 characters)")
    assert len(line) < 300
    j = tmp_path / "key.json"
    j.write_text('{"format": "pptbf-preset", "version": 1, "' + "k" * 1_000_000 + '": 1, '
                 '"parameters": {}}')
    line = _assert_one_line_error(_run("render", j, "--size", "4", "--out", tmp_path / "o.npz"),
                                  str(j), "unknown key 'kkk")
    assert len(line) < 400


def test_job_preset_error_names_the_job(tmp_path):
    import json
    jf = tmp_path / "jobs.json"
    jf.write_text(json.dumps([{"preset": 5, "size": 4, "outputs": "mask", "out": "o"}]))
    proc = _run("bake", "--jobs", jf)
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2 and len(lines) == 2, proc.stderr
    assert lines[0].startswith("pptbf: error: job 1 (5): 'preset': preset '5' not found"), lines[0]
    assert "--preset" not in lines[0]
    assert lines[1] == "pptbf: error: 1 of 1 jobs failed (job 1)"


def _bake(tmp_path, *args):
    out = tmp_path / "o"
    proc = _run("bake", *args, "--size", "8", "--backend", "numpy", "--format", "png",
                "--out", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    return sorted(os.listdir(out))


def test_output_names(tmp_path):
    assert _bake(tmp_path / "a", "--preset", "bricks.json", "--outputs", "mask") == ["bricks_mask.png"]
    # coverages that differ get different labels (1e-9 was '_000', the label of 0)
    assert _bake(tmp_path / "b", "--preset", "bricks", "--outputs", "mask_aa@1e-9,mask_aa@0") == \
        ["bricks_mask_aa_000.png", "bricks_mask_aa_0000000001.png"]
    # a control character of a file name does not reach the output's name
    src = tmp_path / "br\x01icks.json"
    src.write_bytes((REPO / "presets" / "bricks.json").read_bytes())
    assert _bake(tmp_path / "c", "--params", src, "--outputs", "mask") == ["br_icks_mask.png"]
    _assert_one_line_error(_run("bake", "--preset", "bricks", "--name", "a\x07b", "--size", "8",
                                "--outputs", "mask", "--out", tmp_path / "d"),
                           "control character", "'a\\x07b'")
    assert not (tmp_path / "d").exists()


def _limit_file_size(limit):
    def pre():
        import resource
        import signal
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # a write past the limit: EFBIG instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


def test_write_failure_names_the_file(tmp_path):
    """A write that fails part way (file-size limit: EFBIG, like a full disk's ENOSPC) names
    the scratch file's folder or the output file, and leaves nothing behind."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    out = tmp_path / "o"
    base = [sys.executable, "-m", "addon", "bake", "--preset", "bricks", "--size", "256",
            "--backend", "numpy", "--out", str(out), "--quiet"]
    for outputs, fmt, where in (("mask", "png", "scratch file in '{out}'"),
                                ("pptbf", "exr", "cannot write '{out}/bricks_pptbf.exr'"),
                                ("pptbf", "tif", "cannot write '{out}/bricks_pptbf.tif'")):
        depth = "8" if fmt == "png" else "float"
        proc = subprocess.run(base + ["--outputs", outputs, "--format", fmt, "--depth", depth],
                              cwd=str(REPO),
                              env=env, capture_output=True, text=True, timeout=120,
                              preexec_fn=_limit_file_size(20_000))
        _assert_one_line_error(proc, where.format(out=out))
        assert not out.exists() or os.listdir(out) == []


def test_full_disk_names_the_file(tmp_path):
    """A real full disk (a 256 KiB tmpfs; skipped where mounting is not allowed)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        (mnt / "fill").write_bytes(b"\0" * 258_048)   # 4 KiB left
        out = mnt / "o"
        for outputs, fmt, where in (("mask", "png", f"scratch file in '{out}'"),
                                    ("random", "png", f"cannot write '{out}/cells_random.png'")):
            proc = _run("bake", "--preset", "cells", "--size", "512", "--backend", "numpy",
                        "--outputs", outputs, "--format", fmt, "--depth", "16", "--out", out,
                        "--quiet")
            _assert_one_line_error(proc, where, "No space left on device")
            assert not out.exists() or os.listdir(out) == []
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
