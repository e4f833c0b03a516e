# SPDX-License-Identifier: GPL-3.0-or-later
"""Threshold rules (addon/core/threshold.py), incl. the authors' host side against the oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from addon.core.threshold import (binary_mask, binary_paper, binary_quantile,
                                  threshold_for_coverage)


def _f32(x):
    return np.float32(x)


def test_paper_rule_reproduces_the_oracle(oracle_dir, oracle_index):
    files = oracle_index["files"]
    assert len(files) == 108
    identical = 0
    mismatches = []
    for entry in files:
        with np.load(oracle_dir / entry["files"]["npz"]) as z:
            pptbf, expected = z["pptbf"], z["binary"]
        assert pptbf.dtype == np.float32 and pptbf.shape == (256, 256)
        binary, info = binary_paper(pptbf, _f32(entry["threshold"]))
        eq = entry["equalization"]
        same = (binary.dtype == np.uint8 and np.array_equal(binary, expected)
                and info["hist_stop_index"] == eq["hist_stop_index"]
                and _f32(info["rangea"]) == _f32(eq["rangea"])
                and _f32(info["ratio"]) == _f32(eq["ratio"])
                and _f32(info["avg"]) == _f32(eq["f_avg"])
                and _f32(info["lo"]) == _f32(eq["f_min"])
                and _f32(info["hi"]) == _f32(eq["f_max"])
                and _f32(info["percent"]) == _f32(eq["percent"])
                and _f32(info["max_value"]) == _f32(eq["max_value"])
                and info["count_finite"] == eq["count_finite"]
                and np.count_nonzero(binary) / binary.size == entry["foreground_fraction"])
        if same:
            identical += 1
        else:
            mismatches.append((entry["name"], int((binary != expected).sum()),
                               info["hist_stop_index"], eq["hist_stop_index"]))
    assert identical == 108, mismatches


def test_paper_rule_at_400(oracle_dir, oracle_index):
    done = 0
    for entry in oracle_index["files"]:
        npz = entry["files"].get("npz_400x400")
        if not npz or not (oracle_dir / npz).is_file():
            continue
        with np.load(oracle_dir / npz) as z:
            pptbf, expected = z["pptbf"], z["binary"]
        binary, info = binary_paper(pptbf, _f32(entry["threshold"]))
        eq = entry["at_400x400"]["equalization"]
        assert np.array_equal(binary, expected)
        assert info["hist_stop_index"] == eq["hist_stop_index"]
        assert _f32(info["rangea"]) == _f32(eq["rangea"])
        assert _f32(info["avg"]) == _f32(eq["f_avg"])
        done += 1
    assert done >= 1


def test_paper_rule_reads_past_the_histogram_as_zero(oracle_index):
    (entry,) = [e for e in oracle_index["files"] if e["name"] == "TexturesCom_Fur0005_1_M_seg_scrop"]
    assert entry["equalization"]["hist_stop_index"] == 100
    assert _f32(entry["equalization"]["rangea"]) == _f32(0.99)   # h[100] taken as 0 -> ratio 0


def test_paper_rule_off_by_one_bin():
    # a squared ramp: bins of unequal counts (so h[k] != h[k-1]); the mean maps to 0.5
    v = (np.arange(1, 10001, dtype=np.float32) / np.float32(10000)) ** 2
    b, info = binary_paper(v.reshape(100, 100), 0.5)
    assert info["hist_stop_index"] == 38
    assert info["hist"][info["hist_stop_index"]] != info["hist"][info["hist_stop_index"] - 1]
    h = info["hist"]
    assert h.dtype == np.float32 and h.shape == (100,)
    assert np.isclose(h.sum(dtype=np.float64), 1.0, atol=1e-5)
    k = info["hist_stop_index"]
    S = np.float32(0)
    for i in range(k):
        S = np.float32(S + h[i])
    pct = np.float32(np.float32(1) - np.float32(0.5))
    ratio = np.float32(np.float32(pct - np.float32(S - h[k])) / h[k])   # h[k], not h[k-1]
    assert np.float32(info["ratio"]) == ratio
    assert np.float32(info["rangea"]) == np.float32(np.float32(k - 1) / np.float32(100)
                                                    + np.float32(ratio / np.float32(100)))
    assert abs(np.count_nonzero(b) / b.size - 0.5) < 0.02


def test_paper_rule_degenerate_inputs():
    # constant image: the remap divides 0 by 0 -> every pixel NaN -> black, search runs to 100
    b, info = binary_paper(np.full((8, 8), 0.3, np.float32), 0.5)
    assert np.count_nonzero(b) == 0 and info["hist_stop_index"] == 100
    # NaN pixels are black and left out of the statistics
    rng = np.random.default_rng(3)
    v = rng.random((64, 64), dtype=np.float32)
    v[5, 7] = np.nan
    v[30, :] = np.nan
    b, info = binary_paper(v, 0.4)
    assert info["count_finite"] == 64 * 64 - 64 - 1
    assert b[5, 7] == 0 and not b[30].any()
    assert abs(np.count_nonzero(b) / b.size - 0.4) < 0.03
    # a NaN first pixel makes the running max NaN: everything is NaN, all black
    v[0, 0] = np.nan
    b, info = binary_paper(v, 0.4)
    assert np.count_nonzero(b) == 0 and math.isnan(info["max_value"])


def test_paper_rule_sums_in_float32_buffer_order():
    # float32 running sum differs from a float64 / pairwise sum here; the rule must use the former
    rng = np.random.default_rng(7)
    v = (rng.random(300 * 300) ** 3).astype(np.float32).reshape(300, 300)
    _, info = binary_paper(v, 0.5)
    w = (v / v.max()).astype(np.float32) * np.float32(255)
    seq = np.float32(0)
    for x in w.ravel():
        seq = np.float32(seq + x)
    assert np.float32(info["avg"]) == np.float32(seq / np.float32(w.size))
    assert np.float32(np.float32(w.sum(dtype=np.float64)) / np.float32(w.size)) != \
        np.float32(info["avg"])


@pytest.mark.parametrize("shape", [(257, 263), (64, 64), (1, 17), (400, 400)])
def test_quantile_exact_coverage(shape):
    rng = np.random.default_rng(sum(shape))
    v = rng.random(shape, dtype=np.float32)
    n = v.size
    for c in [0.0, 1e-6, 0.01, 0.1, 0.25, 0.3333, 0.5, 0.7, 0.892735, 0.999, 1.0]:
        b = binary_quantile(v, c)
        assert b.dtype == np.uint8 and b.shape == shape
        assert set(np.unique(b)) <= {0, 255}
        k = int(math.floor(c * n + 0.5))
        assert np.count_nonzero(b) == k, (c, shape)
        if 0 < k < n:
            assert v[b == 255].min() >= v[b == 0].max()
            t = threshold_for_coverage(v, c)
            assert t == v[b == 255].min()
            assert np.array_equal(v >= t, b == 255)   # no ties in random floats


def test_quantile_ties_are_deterministic():
    v = np.zeros((10, 10), np.float32)
    b = binary_quantile(v, 0.25)
    flat = b.ravel()
    assert np.count_nonzero(flat) == 25 and flat[:25].all() and not flat[25:].any()
    levels = np.array([[1, 2, 2, 1], [2, 2, 1, 0]], np.float32)   # four 2s, three 1s, one 0
    b = binary_quantile(levels, 5 / 8)
    # the four 2s (flat 1, 2, 4, 5), then the first 1 in buffer order (flat 0)
    assert b.tolist() == [[255, 255, 255, 0], [255, 255, 0, 0]]
    assert threshold_for_coverage(levels, 5 / 8) == 1.0
    assert np.array_equal(binary_quantile(levels, 5 / 8), b)


def test_quantile_nan_is_black():
    v = np.linspace(0, 1, 100, dtype=np.float32).reshape(10, 10)
    v[0, :5] = np.nan
    b = binary_quantile(v, 1.0)
    assert not b[0, :5].any() and np.count_nonzero(b) == 95
    b = binary_quantile(v, 0.5)
    assert np.count_nonzero(b) == 50 and not b[0, :5].any()
    assert threshold_for_coverage(v, 0.0) == math.inf
    with pytest.raises(ValueError):
        binary_quantile(v, 1.5)
    with pytest.raises(ValueError):
        binary_quantile(v, float("nan"))


def test_binary_mask_dispatch():
    v = np.random.default_rng(0).random((32, 32), dtype=np.float32)
    assert np.array_equal(binary_mask(v, 0.3, "quantile"), binary_quantile(v, 0.3))
    assert np.array_equal(binary_mask(v, 0.3, "paper"), binary_paper(v, 0.3)[0])
    with pytest.raises(ValueError):
        binary_mask(v, 0.3, "otsu")
