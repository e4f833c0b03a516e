# SPDX-License-Identifier: GPL-3.0-or-later
"""Paper parameter files and JSON presets (addon/core/params_io.py)."""

from __future__ import annotations

import json
import math
import os
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from addon.core import params_io
from addon.core.errors import OutputError, ParamError
from addon.core.params_io import (load_preset, parse_float32, read_paper, read_params,
                                  read_preset, write_paper, write_params, write_preset)
from addon.core.schema import BY_NAME, NAMES, PARAMS, defaults

REPO = Path(__file__).resolve().parents[1]


def _shared_files(shared_dir):
    files = sorted((shared_dir / "reference" / "params").rglob("*.txt"))
    assert len(files) == 147
    return files


def _naive(path):
    """Independent reading: float32 of each token, ints truncated."""
    lines = Path(path).read_text().splitlines()
    vals = [np.float32(float(t)) for t in lines[1].split()]
    out = {}
    for p, v in zip(PARAMS, vals):
        out[p.name] = int(v) if p.is_integer else float(v)
    out["threshold"] = float(np.float32(float(lines[0])))
    return out


def test_read_all_shared_files(shared_dir):
    for f in _shared_files(shared_dir):
        assert b"\r\n" in f.read_bytes()   # the shipped files are CRLF
        d = read_paper(f)
        assert list(d) == list(NAMES)
        assert d == _naive(f), f
        for p in PARAMS:
            assert type(d[p.name]) is (int if p.is_integer else float)


def test_paper_and_preset_round_trips(shared_dir, tmp_path):
    for f in _shared_files(shared_dir):
        d = read_paper(f)
        out = tmp_path / "p.txt"
        write_paper(out, d)
        data = out.read_bytes()
        assert b"\r" not in data and data.count(b"\n") == 2
        assert read_paper(out) == d, f
        js = tmp_path / "p.json"
        write_preset(js, d)
        assert read_preset(js) == d, f
        write_paper(out, read_preset(js))
        assert read_paper(out) == d
    assert sorted(os.listdir(tmp_path)) == ["p.json", "p.txt"]   # no temporary files left


def test_values_match_the_oracle_index(shared_dir, oracle_index):
    files = oracle_index["files"]
    assert len(files) == 108
    for entry in files:
        path = shared_dir / "reference" / "params" / entry["category"] / (entry["name"] + ".txt")
        d = read_paper(path)
        assert d["threshold"] == entry["threshold"]
        for p, v in zip(PARAMS, entry["params"]):
            assert d[p.name] == (int(v) if p.is_integer else v), (entry["name"], p.name)


def test_written_format_is_shortest(tmp_path):
    d = dict(defaults(), rotation=0.359, jittering=1.0, resolution=55, window_arity=10.0,
             threshold=0.892735, feature_thickness=0.0844974)
    out = tmp_path / "x.txt"
    write_paper(out, d)
    line1, line2 = out.read_text().splitlines()
    assert line1 == "0.892735"
    toks = line2.split()
    assert len(toks) == 28
    assert toks[0] == "0" and toks[1] == "1" and toks[2] == "55" and toks[3] == "0.359"
    assert toks[9] == "10" and toks[25] == "0.0844974"


def test_crlf_lf_and_trailing_blank_lines(tmp_path, shared_dir):
    src = _shared_files(shared_dir)[0]
    text = src.read_bytes().decode().replace("\r\n", "\n")
    ref = read_paper(src)
    for i, variant in enumerate([text, text.replace("\n", "\r\n"), text.rstrip("\n"),
                                 text + "\n\n  \n", text.replace(" ", "\t  ")]):
        p = tmp_path / f"v{i}.txt"
        p.write_bytes(variant.encode())
        assert read_paper(p) == ref


def _paper(tmp_path, line2, line1="0.5", name="bad.txt", extra=""):
    p = tmp_path / name
    p.write_bytes((line1 + "\n" + line2 + "\n" + extra).encode())
    return p


GOOD = "5 1 55 0.359 0.850971 0.034 0.872 0.547 1 10 0 2 0 0.812 0.01 0 2 0 5 1 1 0.855 " \
       "0.855 1 1 0.0844974 1 0"


def _with(k, tok):
    t = GOOD.split()
    t[k] = tok
    return " ".join(t)


def test_integer_truncation(tmp_path):
    d = read_paper(_paper(tmp_path, _with(0, "5.0")))
    assert d["tiling_type"] == 5
    d = read_paper(_paper(tmp_path, _with(0, "5.9")))          # static_cast<int>
    assert d["tiling_type"] == 5
    d = read_paper(_paper(tmp_path, _with(2, "55.999")))
    assert d["resolution"] == 55
    d = read_paper(_paper(tmp_path, _with(19, "-0.5")))         # toward zero
    assert d["feature_min_kernels"] == 0
    d = read_paper(_paper(tmp_path, _with(3, "-0.5")))
    assert d["rotation"] == -0.5
    d = read_paper(_paper(tmp_path, _with(3, "+1.5e-1")))
    assert d["rotation"] == float(np.float32(0.15))


def test_parse_float32_is_correctly_rounded():
    # a decimal just above the midpoint between 1 and 1 + 2^-23, closer to the midpoint than half
    # a double ulp: double rounding (decimal -> double -> float32) gives 1.0, strtof gives 1+2^-23
    exact = 1 + Fraction(1, 2 ** 24) + Fraction(1, 2 ** 60)
    digits = 70
    tok = str(exact.numerator * 10 ** digits // exact.denominator)
    tok = tok[0] + "." + tok[1:]
    assert np.float32(float(tok)) == np.float32(1.0)            # the naive way is wrong here
    assert parse_float32(tok) == np.nextafter(np.float32(1), np.float32(2))
    # ties go to even
    mid = 1 + Fraction(1, 2 ** 24)
    tok = str(mid.numerator * 10 ** 30 // mid.denominator)
    assert parse_float32(tok[0] + "." + tok[1:]) == np.float32(1.0)
    rng = np.random.default_rng(1)
    for x in rng.standard_normal(2000).astype(np.float32):
        s = repr(float(x))
        assert parse_float32(s) == x
        assert parse_float32(f"{float(x):.9g}") == x
    assert parse_float32("1e-60") == 0 and parse_float32("-0") == 0
    assert parse_float32("3.4028235e38") == np.float32(3.4028235e38)


def _err(path, **expect):
    with pytest.raises(ParamError) as ei:
        read_params(path)
    e = ei.value
    for k, v in expect.items():
        assert getattr(e, k) == v, (k, getattr(e, k), v, str(e))
    assert "\n" not in str(e)
    assert str(e).startswith(os.fspath(path))
    return e


@pytest.mark.parametrize("k, tok, fragment", [
    (11, "abc", "'abc' is not a number"),
    (11, "1_0", "not a number"),        # Python's float() accepts it, C++ does not
    (11, "0x1p1", "not a number"),
    (11, "2,5", "not a number"),
    (4, "nan", "NaN/inf"),
    (4, "NaN", "NaN/inf"),
    (4, "inf", "NaN/inf"),
    (4, "-Infinity", "NaN/inf"),
    (4, "1e39", "NaN/inf"),
])
def test_bad_tokens(tmp_path, k, tok, fragment):
    p = _paper(tmp_path, _with(k, tok))
    e = _err(p, line=2, field=PARAMS[k].name, file=os.fspath(p))
    assert fragment in str(e)
    assert f":2: field '{PARAMS[k].name}' (#{k}):" in str(e)


def test_out_of_range_message(tmp_path):
    p = _paper(tmp_path, _with(11, "0"))
    e = _err(p, line=2, field="window_norm")
    assert str(e) == f"{p}:2: field 'window_norm' (#11): value 0.0 outside [1, 3]"


@pytest.mark.parametrize("k, tok, fragment", [
    (0, "18", "not one of the codes 0..17"),
    (0, "-1", "not one of the codes"),
    (8, "4", "not one of the codes 0..3"),
    (15, "6", "not one of the codes 0..5"),
    (2, "0", "outside [1, 1000]"),
    (2, "1001", "outside [1, 1000]"),
    (14, "0", "outside [0.01, 10]"),
    (20, "21", "outside [0, 20]"),
    (16, "0.5", "outside [1, 3]"),
])
def test_enum_and_range_errors(tmp_path, k, tok, fragment):
    e = _err(_paper(tmp_path, _with(k, tok)), line=2, field=PARAMS[k].name, index=k)
    assert fragment in str(e)


@pytest.mark.parametrize("n", [1, 27, 29, 56])
def test_wrong_count(tmp_path, n):
    toks = (GOOD.split() * 3)[:n]
    e = _err(_paper(tmp_path, " ".join(toks)), line=2, field=None)
    assert f"expected 28 numbers, found {n}" in str(e)


def test_threshold_line_errors(tmp_path):
    e = _err(_paper(tmp_path, GOOD, line1="1.5"), line=1, field="threshold")
    assert "outside [0, 1]" in str(e)
    e = _err(_paper(tmp_path, GOOD, line1="0.5 0.2"), line=1, field="threshold")
    assert "expected 1 number (the threshold), found 2" in str(e)
    e = _err(_paper(tmp_path, GOOD, line1="x"), line=1, field="threshold")
    assert "not a number" in str(e)
    e = _err(_paper(tmp_path, GOOD, line1="nan"), line=1, field="threshold")
    assert "NaN/inf" in str(e)


def test_file_structure_errors(tmp_path):
    empty = tmp_path / "empty.txt"
    empty.write_bytes(b"\r\n\n")
    assert "empty file" in str(_err(empty, line=1))
    one = tmp_path / "one.txt"
    one.write_bytes(b"0.5\n")
    assert "missing line 2" in str(_err(one, line=2))
    blank2 = _paper(tmp_path, "", extra="\n")
    assert "missing line 2" in str(_err(blank2, line=2))
    gap = _paper(tmp_path, "", extra=GOOD + "\n")
    assert "expected 28 numbers, found 0" in str(_err(gap, line=2))
    three = _paper(tmp_path, GOOD, extra="1 2 3\n")
    assert "after line 2" in str(_err(three, line=3))
    missing = tmp_path / "nope.txt"
    e = _err(missing, file=os.fspath(missing), line=None, field=None)
    assert "no such file" in str(e)
    e = _err(tmp_path, file=os.fspath(tmp_path))
    assert "folder" in str(e)
    binary = tmp_path / "bin.txt"
    binary.write_bytes(b"0.5\n\xff\xfe 1 2\n")
    assert "UTF-8" in str(_err(binary, line=2))


# ----------------------------------------------------------------------------- presets

def _preset(tmp_path, doc=None, text=None, name="p.json"):
    p = tmp_path / name
    if text is None:
        text = json.dumps(doc, indent=2)
    p.write_text(text, encoding="utf-8")
    return p


def _doc(**params):
    return {"format": "pptbf-preset", "version": 1, "name": "N", "description": "D",
            "parameters": dict(defaults(), **params)}


def test_preset_round_trip_and_layout(tmp_path):
    d = dict(defaults(), rotation=0.359, tiling_type=6, threshold=0.3)
    p = tmp_path / "my cells.json"
    write_preset(p, d, description="some cells")
    doc = json.loads(p.read_text())
    assert doc["format"] == "pptbf-preset" and doc["version"] == 1
    assert doc["name"] == "my cells" and doc["description"] == "some cells"
    assert list(doc["parameters"]) == list(NAMES)
    assert doc["parameters"]["rotation"] == 0.359             # shortest float32 decimal
    assert type(doc["parameters"]["tiling_type"]) is int
    full = load_preset(p)
    assert full["name"] == "my cells" and full["description"] == "some cells"
    assert full["parameters"] == read_preset(p) == validate_copy(d)
    write_preset(p, d, name="Other")
    assert load_preset(p)["name"] == "Other"


def validate_copy(d):
    from addon.core.schema import validate
    return validate(d)


def test_preset_optional_name_description(tmp_path):
    doc = _doc()
    del doc["name"], doc["description"]
    full = load_preset(_preset(tmp_path, doc))
    assert full["name"] is None and full["description"] == ""
    assert read_preset(_preset(tmp_path, _doc(resolution=55.0)))["resolution"] == 55


def test_preset_errors(tmp_path):
    p = _preset(tmp_path, text='{\n  "format": "pptbf-preset",\n  "version": 1,\n  oops\n}')
    e = _err(p, line=4)
    assert "invalid JSON" in str(e) and f"{p}:4:" in str(e)
    doc = _doc()
    doc["format"] = "other"
    assert "not a pptbf preset" in str(_err(_preset(tmp_path, doc), line=2))
    for bad in (2, "1", True, 1.0):
        doc = _doc()
        doc["version"] = bad
        assert "unsupported preset version" in str(_err(_preset(tmp_path, doc), line=3))
    doc = _doc()
    del doc["parameters"]
    assert "missing key 'parameters'" in str(_err(_preset(tmp_path, doc)))
    doc = _doc()
    doc["colour"] = 1
    assert "unknown key 'colour'" in str(_err(_preset(tmp_path, doc)))
    doc = _doc()
    doc["name"] = 3
    _err(_preset(tmp_path, doc), line=4)
    assert "expected a JSON object" in str(_err(_preset(tmp_path, text="[1, 2]")))


def test_preset_parameter_errors_name_field_and_line(tmp_path):
    doc = _doc()
    del doc["parameters"]["window_blend"]
    e = _err(_preset(tmp_path, doc), field="window_blend")
    assert "missing" in str(e)
    doc = _doc()
    doc["parameters"]["windw_blend"] = 1.0
    text = json.dumps(doc, indent=2)
    line = text.splitlines().index('    "windw_blend": 1.0') + 1
    e = _err(_preset(tmp_path, text=text), field="windw_blend", line=line)
    assert "unknown parameter" in str(e)
    doc = _doc(window_norm=0.0)
    text = json.dumps(doc, indent=2)
    line = text.splitlines().index('    "window_norm": 0.0,') + 1
    p = _preset(tmp_path, text=text)
    e = _err(p, field="window_norm", line=line)
    assert str(e) == f"{p}:{line}: field 'window_norm' (#11): value 0.0 outside [1, 3]"
    e = _err(_preset(tmp_path, _doc(tiling_type=20)), field="tiling_type")
    assert "not one of the codes" in str(e)
    e = _err(_preset(tmp_path, _doc(resolution=55.5)), field="resolution")
    assert "not an integer" in str(e)
    e = _err(_preset(tmp_path, _doc(jittering="0.5")), field="jittering")
    assert "expected a number" in str(e)
    text = json.dumps(_doc(jittering=0.5), indent=2).replace('"jittering": 0.5', '"jittering": NaN')
    e = _err(_preset(tmp_path, text=text))
    assert "NaN" in str(e) and e.line == text.splitlines().index('    "jittering": NaN,') + 1
    text = json.dumps(_doc(jittering=0.25), indent=2).replace(
        '"jittering": 0.25,', '"jittering": 0.25,\n    "jittering": 0.5,')
    e = _err(_preset(tmp_path, text=text), field="jittering")
    assert "duplicate" in str(e)
    assert e.line == text.splitlines().index('    "jittering": 0.5,') + 1


def test_read_params_dispatch(tmp_path, shared_dir):
    src = _shared_files(shared_dir)[3]
    d = read_params(src)
    js = tmp_path / "x.JSON"
    write_params(js, d, name="x")
    assert js.read_text().lstrip().startswith("{")
    assert read_params(js) == d
    txt = tmp_path / "x.pptbf"
    write_params(txt, d)
    assert read_params(txt) == d and len(txt.read_text().splitlines()) == 2
    # a JSON preset named .txt is read as a paper file -> a clear error, not a crash
    bad = tmp_path / "preset.txt"
    bad.write_text(js.read_text())
    with pytest.raises(ParamError):
        read_params(bad)


def test_writes_are_atomic_and_validated(tmp_path, monkeypatch):
    d = defaults()
    with pytest.raises(OutputError) as ei:
        write_paper(tmp_path / "no" / "x.txt", d)
    assert "no" in str(ei.value) and "x.txt" in str(ei.value)
    assert not (tmp_path / "no").exists()
    with pytest.raises(ParamError) as ei:
        write_paper(tmp_path / "y.txt", dict(d, window_norm=0.0))
    assert ei.value.field == "window_norm"
    assert not (tmp_path / "y.txt").exists()
    target = tmp_path / "keep.txt"
    write_paper(target, d)
    before = target.read_bytes()

    def boom(src, dst):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OutputError) as ei:
        write_paper(target, dict(d, jittering=0.1))
    assert "No space left" in str(ei.value) and str(target) in str(ei.value)
    with pytest.raises(OutputError):
        write_preset(tmp_path / "keep.json", d)
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["keep.txt"]


def test_project_presets_are_valid():
    presets = sorted((REPO / "presets").glob("*.json"))
    names = {p.stem for p in presets}
    assert {"cells", "bricks", "dots"} <= names
    for p in presets:
        full = load_preset(p)
        assert full["name"] and full["description"]
        d = full["parameters"]
        # our own designs, in the documented (slider) ranges
        for name, v in d.items():
            prm = BY_NAME[name]
            assert prm.soft_min <= v <= prm.soft_max, (p.name, name)
        # written by write_preset: re-writing gives the same text
        text = params_io.preset_text(d, full["name"], full["description"])
        assert p.read_text(encoding="utf-8") == text
    cells = read_preset(REPO / "presets" / "cells.json")
    assert cells["tiling_type"] == 6 and cells["window_norm"] == 2.0
    assert math.isclose(cells["window_blend"], 0.8, rel_tol=1e-6)
    bricks = read_preset(REPO / "presets" / "bricks.json")
    assert bricks["tiling_type"] in (4, 5) and bricks["jittering"] == 0.0
    dots = read_preset(REPO / "presets" / "dots.json")
    assert dots["window_shape"] == 1 and dots["feature_bombing"] == 2
    assert dots["feature_max_kernels"] > 1


def test_presets_are_not_copies_of_the_paper_files(shared_dir):
    shipped = [tuple(read_paper(f)[n] for n in NAMES[:-1]) for f in _shared_files(shared_dir)]
    for p in (REPO / "presets").glob("*.json"):
        d = read_preset(p)
        mine = tuple(d[n] for n in NAMES[:-1])
        for s in shipped:
            assert sum(a != b for a, b in zip(mine, s)) >= 5
