# SPDX-License-Identifier: GPL-3.0-or-later
"""Permutation and noise tables (addon/core/tables.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from addon.core import tables as T
from addon.core.errors import ParamError, TableError

DATA = Path(T.DATA_DIR)


def test_splitmix64_reference_vectors():
    g = T.splitmix64(0)
    assert [next(g) for _ in range(3)] == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4,
                                           0x06C45D188009454F]
    g = T.splitmix64(1234567)
    assert [next(g) for _ in range(2)] == [6457827717110365317, 3203168211198807973]


def _documented_procedure():
    """The procedure of the module docstring, re-implemented independently."""
    m = (1 << 64) - 1

    def stream(seed):
        s = seed
        while True:
            s = (s + 0x9E3779B97F4A7C15) & m
            z = s
            z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & m
            z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & m
            yield z ^ (z >> 31)
    g = stream(int.from_bytes(b"pptbf_p1", "big"))
    a = list(range(1024))
    for i in range(1023, 0, -1):
        j = next(g) % (i + 1)
        a[i], a[j] = a[j], a[i]
    g = stream(int.from_bytes(b"pptbf_n1", "big"))
    noise = [np.float32((next(g) % 2000001 - 1000000) / 1e6) for _ in range(1024)]
    return np.array(a, np.int32), np.array(noise, np.float32)


def test_committed_files_equal_the_derivation():
    made = T.make_project_tables()
    texts = T.tables_text(made)
    for name in ("permutation.txt", "noise.txt"):
        assert (DATA / name).read_text(encoding="ascii") == texts[name], name
    lines = (DATA / "noise.txt").read_text().splitlines()
    assert len(lines) == 1026 and lines[0].startswith("#") and lines[1].startswith("#")
    perm, noise = _documented_procedure()
    assert np.array_equal(made.perm, perm)
    assert np.array_equal(made.noise, noise)   # k/1e6 in double then float32: same here
    assert T.project_tables().equals(made)
    assert T.project_tables() is T.project_tables()


def test_project_tables_properties():
    t = T.project_tables()
    assert t.name == "project"
    assert t.perm.dtype == np.int32 and t.perm.shape == (1024,)
    assert t.noise.dtype == np.float32 and t.noise.shape == (1024,)
    assert sorted(t.perm.tolist()) == list(range(1024))
    assert np.all(np.isfinite(t.noise)) and t.noise.min() >= -1 and t.noise.max() <= 1
    assert abs(float(t.noise.astype(np.float64).mean())) < 0.05
    assert 0.5 < float(np.std(t.noise)) < 0.65          # uniform on [-1, 1]: 0.577
    k = np.rint(t.noise.astype(np.float64) * 1e6)
    assert np.array_equal(np.float32(k / 1e6), t.noise)  # six decimals
    assert not t.perm.flags.writeable and not t.noise.flags.writeable
    with pytest.raises(ValueError):
        t.perm[0] = 1


def test_authors_tables_checksums(shared_dir):
    a = T.load_tables(shared_dir / "reference" / "tables")
    P, N = a.perm, a.noise
    assert P.dtype == np.int32 and N.dtype == np.float32
    assert P[0] == 673 and P[661] == 0 and P[1023] == 1023
    assert int(P.sum()) == 523776
    assert int((P.astype(np.int64) * np.arange(1024)).sum()) == 281010111
    assert N[0] == np.float32(-0.20707) and N[937] == np.float32(0.559465)
    assert N[1023] == np.float32(-0.233113)
    assert N.min() == np.float32(-0.997772) and N.max() == np.float32(0.998972)
    assert float(N.astype(np.float64).sum()) == pytest.approx(-6.733895, abs=1e-6)
    assert float((N.astype(np.float64) * np.arange(1024)).sum()) == pytest.approx(-3036.852,
                                                                                    abs=1e-3)
    # ours are not the authors'
    ours = T.project_tables()
    assert int((ours.perm == P).sum()) < 10
    assert int((ours.noise == N).sum()) < 10


def _folder(tmp_path, perm=None, noise=None):
    made = T.make_project_tables()
    texts = T.tables_text(made)
    d = tmp_path / "tabs"
    d.mkdir(exist_ok=True)
    (d / "permutation.txt").write_text(perm if perm is not None else texts["permutation.txt"])
    (d / "noise.txt").write_text(noise if noise is not None else texts["noise.txt"])
    return d


def _lines(name):
    return T.tables_text(T.make_project_tables())[name].splitlines()


def _bad(tmp_path, which, edit):
    lines = _lines(which)
    edit(lines)
    text = "\n".join(lines) + "\n"
    d = _folder(tmp_path, **{("perm" if which == "permutation.txt" else "noise"): text})
    with pytest.raises(TableError) as ei:
        T.load_tables(d)
    e = ei.value
    assert isinstance(e, ParamError)
    assert e.file == str(d / which)
    assert "\n" not in str(e)
    return e


def test_load_tables_round_trip(tmp_path):
    d = _folder(tmp_path)
    t = T.load_tables(d)
    assert t.equals(T.project_tables()) and t.name == str(d)
    (tmp_path / "w").mkdir()
    T.write_tables(tmp_path / "w")
    assert T.load_tables(tmp_path / "w").equals(t)
    # CRLF is accepted
    crlf = _folder(tmp_path, noise=T.tables_text(t)["noise.txt"].replace("\n", "\r\n"))
    assert T.load_tables(crlf).equals(t)


def test_load_tables_errors(tmp_path):
    def swap(k, v):
        def f(lines):
            lines[k] = v
        return f
    # line 3 is entry 0 (two header lines)
    e = _bad(tmp_path, "permutation.txt", swap(2 + 5, "3.5"))
    assert e.line == 8 and "not an integer" in str(e) and ":8:" in str(e)
    e = _bad(tmp_path, "permutation.txt", swap(2 + 9, "1024"))
    assert e.line == 12 and "outside [0, 1023]" in str(e)
    first = _lines("permutation.txt")[2]
    e = _bad(tmp_path, "permutation.txt", swap(2 + 10, first))
    assert e.line == 13 and "repeats line 3" in str(e)
    e = _bad(tmp_path, "permutation.txt", lambda ls: ls.pop())
    assert "expected 1024 values, found 1023" in str(e)
    e = _bad(tmp_path, "permutation.txt", lambda ls: ls.append("5"))
    assert "found 1025" in str(e) and e.line == 1027
    e = _bad(tmp_path, "noise.txt", swap(2 + 100, "nan"))
    assert e.line == 103 and "finite" in str(e)
    e = _bad(tmp_path, "noise.txt", swap(2 + 100, "x1"))
    assert e.line == 103 and "not a number" in str(e)
    e = _bad(tmp_path, "noise.txt", swap(2 + 7, "0.1 0.2"))
    assert e.line == 10 and "one value" in str(e)
    with pytest.raises(TableError) as ei:
        T.load_tables(tmp_path / "absent")
    assert "does not exist" in str(ei.value)
    d = _folder(tmp_path)
    (d / "noise.txt").unlink()
    with pytest.raises(TableError) as ei:
        T.load_tables(d)
    assert ei.value.file == str(d / "noise.txt") and "no such file" in str(ei.value)
