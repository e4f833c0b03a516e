# SPDX-License-Identifier: GPL-3.0-or-later
"""The parameter schema (addon/core/schema.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from addon.core import schema
from addon.core.errors import ParamError
from addon.core.schema import ALL_PARAMS, BY_NAME, PARAMS, THRESHOLD, defaults, validate

# docs/architecture.md, "Parameters"
FILE_ORDER = [
    "tiling_type", "jittering", "resolution", "rotation", "aspect_ratio", "turbulence_amplitude",
    "turbulence_gain", "turbulence_frequency", "window_shape", "window_arity", "window_larp",
    "window_norm", "window_smoothness", "window_blend", "window_sigwcell", "feature_bombing",
    "feature_norm", "feature_correlation", "feature_aniso", "feature_min_kernels",
    "feature_max_kernels", "feature_sigcos", "feature_sigcosvar", "feature_frequency",
    "feature_phase", "feature_thickness", "feature_curvature", "feature_orientation",
]
INTEGER = {"tiling_type": "enum", "resolution": "int", "window_shape": "enum",
           "feature_bombing": "enum", "feature_min_kernels": "int", "feature_max_kernels": "int",
           "feature_frequency": "int"}


def test_names_order_and_indices():
    assert [p.name for p in PARAMS] == FILE_ORDER
    assert [p.index for p in PARAMS] == list(range(28))
    assert THRESHOLD.name == "threshold" and THRESHOLD.index is None
    assert ALL_PARAMS == PARAMS + (THRESHOLD,) and len(ALL_PARAMS) == 29
    assert list(BY_NAME) == FILE_ORDER + ["threshold"]
    assert schema.NAMES == tuple(FILE_ORDER) + ("threshold",)


def test_kinds():
    for p in ALL_PARAMS:
        assert p.kind == INTEGER.get(p.name, "float"), p.name
        assert p.is_integer == (p.name in INTEGER)


def test_enum_choices():
    tiling = BY_NAME["tiling_type"].choices
    assert [c[0] for c in tiling] == list(range(18))
    ids = {c[0]: c[1] for c in tiling}
    assert ids[0] == "REGULAR" and ids[1] == "REGULAR_SUB"
    assert ids[6] == "IRREGULAR" and ids[7] == "IRREGULAR_SUB"
    assert ids[8] == "IRREGULARX" and ids[9] == "IRREGULARX_SUB"
    assert all("CROSS" in ids[k] for k in (10, 11, 12, 13))
    assert "2" in ids[10] and "3" in ids[12]
    assert ids[14] == "BISQUARE" and ids[15] == "BISQUARE_SUB"
    assert ids[16] == "APAVEMENT" and ids[17] == "APAVEMENT_SUB"
    assert "RELAX" in ids[2] and "RELAX" in ids[3]
    win = {c[0]: c[1] for c in BY_NAME["window_shape"].choices}
    assert win == {0: "EXP_NORMALIZED", 1: "EXP", 2: "TRIANGULAR", 3: "RECTANGULAR"}
    feat = {c[0]: c[1] for c in BY_NAME["feature_bombing"].choices}
    assert feat == {0: "CONSTANT", 1: "SIGNED_SUM", 2: "SUM", 3: "PRIORITY", 4: "MAXIMUM",
                    5: "CONSTANT_PHASE"}
    for p in ALL_PARAMS:
        if p.kind != "enum":
            assert p.choices == ()
            continue
        assert (p.min, p.max) == (p.choices[0][0], p.choices[-1][0])
        identifiers = [c[1] for c in p.choices]
        assert len(set(identifiers)) == len(identifiers)
        for value, ident, label, desc in p.choices:
            assert isinstance(value, int) and ident.isupper() and ident.isidentifier()
            assert label and desc and "\n" not in desc


def test_ranges_ordered_and_defaults_inside():
    for p in ALL_PARAMS:
        assert p.min <= p.soft_min <= p.default <= p.soft_max <= p.max, p.name
        assert p.label and p.description and "\n" not in p.description
        assert p.group in schema.GROUPS


def test_hard_limits_keep_the_kernel_finite():
    assert BY_NAME["window_sigwcell"].min == pytest.approx(0.01) and BY_NAME["window_sigwcell"].min > 0
    for name in ("window_norm", "feature_norm"):
        assert (BY_NAME[name].min, BY_NAME[name].max) == (1.0, 3.0)
    assert BY_NAME["aspect_ratio"].min >= 0.01
    assert (BY_NAME["resolution"].min, BY_NAME["resolution"].max) == (1, 1000)
    assert BY_NAME["feature_max_kernels"].max <= 20 and BY_NAME["feature_min_kernels"].max <= 20
    assert 5 in BY_NAME["feature_bombing"].choice_values
    assert (THRESHOLD.min, THRESHOLD.max) == (0.0, 1.0)


def test_soft_ranges_are_the_documented_ones():
    # PPTBF_file_format.txt ranges (spec §1.2), clipped to the hard range for the norms
    doc = {"jittering": (0, 1), "resolution": (1, 1000), "rotation": (0, 2),
           "aspect_ratio": (0.01, 10), "turbulence_amplitude": (0, 0.25),
           "turbulence_gain": (0, 4), "turbulence_frequency": (0, 1), "window_arity": (2, 10),
           "window_larp": (0, 1), "window_smoothness": (0, 2), "window_blend": (0, 1),
           "window_sigwcell": (0.01, 4), "feature_correlation": (0, 1),
           "feature_aniso": (0, 5), "feature_min_kernels": (0, 8), "feature_max_kernels": (0, 8),
           "feature_sigcos": (0, 10), "feature_sigcosvar": (0, 1), "feature_frequency": (0, 16),
           "feature_phase": (0, 1), "feature_thickness": (0.001, 1),
           "feature_curvature": (0, 1), "feature_orientation": (0, 0.5)}
    for name, (lo, hi) in doc.items():
        p = BY_NAME[name]
        assert (p.soft_min, p.soft_max) == (lo, hi), name


def test_groups_and_symbols():
    groups = {p.name: p.group for p in ALL_PARAMS}
    assert groups["tiling_type"] == groups["jittering"] == "Point process"
    assert all(groups[n] == "Window" for n in FILE_ORDER[8:15])
    assert all(groups[n] == "Feature" for n in FILE_ORDER[15:])
    assert all(groups[n] == "Transform and turbulence" for n in FILE_ORDER[2:8])
    assert groups["threshold"] == "Threshold"
    sym = {p.name: p.symbol for p in ALL_PARAMS}
    assert sym["tiling_type"] == "v_T" and sym["jittering"] == "jit"
    assert sym["window_blend"] == "ω" and sym["window_larp"] == "λ"
    assert sym["window_smoothness"] == "l_c" and sym["window_sigwcell"] == "σ_j"
    assert sym["feature_sigcos"] == "σ_f" and sym["feature_sigcosvar"] == "σ_fvar"
    assert sym["feature_min_kernels"] == "J_min" and sym["feature_max_kernels"] == "J_max"
    assert sym["feature_frequency"] == "ϕ" and sym["feature_thickness"] == "τ"
    assert sym["feature_curvature"] == "κ" and sym["feature_orientation"] == "θ"
    assert sym["feature_aniso"] == "η" and sym["feature_bombing"] == "f_t"
    assert sym["rotation"] == sym["feature_phase"] == ""
    # not in the paper's Table 1: R is the kernel's name (spec §1.2), shown in the tooltip
    assert sym["resolution"] == "R"
    res = next(p for p in ALL_PARAMS if p.name == "resolution")
    assert res.label == "Cell Size" and "bigger" in res.description


def _raw_rows(shared_dir):
    files = sorted((shared_dir / "reference" / "params").rglob("*.txt"))
    rows = []
    for f in files:
        lines = f.read_text().splitlines()
        rows.append([float(lines[0])] + [float(x) for x in lines[1].split()])
    return files, np.array(rows)


def test_hard_ranges_cover_every_shared_file(shared_dir):
    files, rows = _raw_rows(shared_dir)
    assert len(files) == 147 and rows.shape == (147, 29)
    for k, p in enumerate((THRESHOLD,) + PARAMS):
        col = rows[:, k]
        lo, hi = np.float32(p.min), np.float32(p.max)
        assert lo <= np.float32(col.min()) and np.float32(col.max()) <= hi, (p.name, col.min(),
                                                                             col.max())
    # the observed extremes the brief names
    assert rows[:, 1 + 3].min() == -0.5
    assert rows[:, 1 + 19].max() == 12 and rows[:, 1 + 20].max() == 12
    assert rows[:, 1 + 23].max() == 16 and rows[:, 1 + 0].max() == 17


def test_defaults():
    d = defaults()
    assert list(d) == list(schema.NAMES)
    assert validate(d) == d
    for p in ALL_PARAMS:
        assert type(d[p.name]) is (int if p.is_integer else float)
    assert d["jittering"] == float(np.float32(0.8))
    assert d is not defaults()


def test_validate_normalises():
    d = defaults()
    raw = dict(d, tiling_type=np.int64(6), resolution=55.0, jittering=0.1,
               window_arity=np.float32(3.3), feature_frequency=np.float64(2.0), rotation=1)
    out = validate(raw)
    assert out["tiling_type"] == 6 and type(out["tiling_type"]) is int
    assert out["resolution"] == 55 and type(out["resolution"]) is int
    assert out["jittering"] == float(np.float32(0.1)) != 0.1
    assert out["window_arity"] == float(np.float32(3.3))
    assert out["feature_frequency"] == 2 and type(out["feature_frequency"]) is int
    assert out["rotation"] == 1.0 and type(out["rotation"]) is float
    assert raw["jittering"] == 0.1  # input untouched


def _bad(**kw):
    return dict(defaults(), **kw)


@pytest.mark.parametrize("change, field, fragment", [
    ({"window_norm": 0.0}, "window_norm", "value 0.0 outside [1, 3]"),
    ({"window_norm": 3.5}, "window_norm", "outside [1, 3]"),
    ({"window_sigwcell": 0.0099}, "window_sigwcell", "outside [0.01, 10]"),
    ({"resolution": 0}, "resolution", "value 0 outside [1, 1000]"),
    ({"resolution": 55.5}, "resolution", "not an integer"),
    ({"feature_max_kernels": 21}, "feature_max_kernels", "outside [0, 20]"),
    ({"tiling_type": 18}, "tiling_type", "not one of the codes 0..17"),
    ({"window_shape": 4}, "window_shape", "not one of the codes 0..3"),
    ({"feature_bombing": -1}, "feature_bombing", "not one of the codes 0..5"),
    ({"jittering": math.nan}, "jittering", "not a finite number"),
    ({"rotation": math.inf}, "rotation", "not a finite number"),
    ({"rotation": 1e39}, "rotation", "float32 range"),
    ({"threshold": 1.5}, "threshold", "outside [0, 1]"),
    ({"jittering": "0.5"}, "jittering", "expected a number"),
    ({"window_shape": True}, "window_shape", "expected a number"),
    ({"jittering": None}, "jittering", "expected a number"),
])
def test_validate_errors(change, field, fragment):
    with pytest.raises(ParamError) as ei:
        validate(_bad(**change), source="my.json")
    e = ei.value
    assert e.field == field and e.file == "my.json" and e.line is None
    assert fragment in str(e)
    assert "\n" not in str(e)
    assert str(e).startswith(f"my.json: field '{field}'")


def test_error_str_format():
    with pytest.raises(ParamError) as ei:
        validate(_bad(window_norm=0.0), source="path/to/file.txt")
    assert str(ei.value) == "path/to/file.txt: field 'window_norm' (#11): value 0.0 outside [1, 3]"
    e = ParamError("value 0.0 outside [1, 3]", file="path/to/file.txt", line=2,
                   field="window_norm", index=11)
    assert str(e) == "path/to/file.txt:2: field 'window_norm' (#11): value 0.0 outside [1, 3]"
    assert isinstance(e, ValueError) and (e.file, e.line, e.field) == ("path/to/file.txt", 2,
                                                                        "window_norm")


def test_float32_boundaries_accepted():
    # '0.01' parses to float32 0.0099999998: the bound is compared in float32
    assert validate(_bad(window_sigwcell=float(np.float32(0.01))))["window_sigwcell"] == \
        float(np.float32(0.01))
    assert validate(_bad(window_sigwcell=0.01))["window_sigwcell"] == float(np.float32(0.01))


def test_missing_and_unknown_keys():
    d = defaults()
    del d["window_blend"]
    with pytest.raises(ParamError) as ei:
        validate(d, "x")
    assert ei.value.field == "window_blend" and "missing" in str(ei.value)
    assert "(#13)" in str(ei.value)
    d = defaults()
    del d["threshold"], d["jittering"]
    with pytest.raises(ParamError) as ei:
        validate(d, "x")
    assert ei.value.field == "jittering" and "threshold" in str(ei.value)
    with pytest.raises(ParamError) as ei:
        validate(dict(defaults(), window_blnd=1.0), "x")
    assert ei.value.field == "window_blnd" and "unknown" in str(ei.value)
    with pytest.raises(ParamError):
        validate([1, 2, 3], "x")
