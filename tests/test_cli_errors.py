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
        (["render", p, "--size", 8, "--out", tmp_path / "no" / "o.npz"], "does not exist"),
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
    def __init__(self):
        self.calls = []

    def __call__(self, params, size, domain="uv", tables=None):
        self.calls.append((params, size, domain, tables))
        j, i = np.mgrid[0:size, 0:size].astype(np.float32)
        pptbf = (i + np.float32(size) * j) / np.float32(size * size)   # increasing in C order
        random = np.full((size, size), 0.25, np.float32)
        return {"pptbf": pptbf.astype(np.float32), "random": random}


@pytest.fixture
def fake(monkeypatch):
    backend = FakeBackend()
    monkeypatch.setitem(cli.BACKENDS, "numpy", lambda: backend)
    return backend


def test_backends_defined_in_one_place():
    assert list(cli.BACKENDS)[0] == "numpy"
    parser = cli.build_parser()
    render = parser._subparsers._group_actions[0].choices["render"]
    (backend,) = [a for a in render._actions if a.dest == "backend"]
    assert tuple(backend.choices) == tuple(cli.BACKENDS) and backend.default == "numpy"


def test_render_npz_with_fake_backend(fake, tmp_path, capsys):
    p = tmp_path / "p.txt"
    write_paper(p, dict(defaults(), threshold=0.3))
    out = tmp_path / "o.npz"
    assert cli.main(["render", str(p), "--size", "16", "--out", str(out)]) == 0
    (params, size, domain, tables), = fake.calls
    assert size == 16 and domain == "uv" and tables.name == "project"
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
    (params, size, domain, tables), = fake.calls
    assert (size, domain) == (20, "paper") and tables.perm[0] == 673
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
    def missing():
        raise ImportError("no module named evaluator")
    monkeypatch.setitem(cli.BACKENDS, "numpy", missing)
    p = tmp_path / "p.txt"
    write_paper(p, defaults())
    with pytest.raises(SystemExit) as ei:
        cli.main(["render", str(p), "--size", "4", "--out", str(tmp_path / "o.npz")])
    assert ei.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "backend 'numpy' is not available" in err[0]
    assert not (tmp_path / "o.npz").exists()
