# SPDX-License-Identifier: GPL-3.0-or-later
"""addon/core/equalize.py: the equalisation curve of the PPTBF Texture node (no bpy)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from addon.core import equalize as eq
from addon.core import evaluator, schema, threshold


def _check_curve(xs, ys):
    assert xs.dtype == np.float32 and ys.dtype == np.float32
    assert xs.size <= eq.MAX_POINTS
    assert np.all(np.diff(xs.astype(np.float64)) > 0)
    assert np.all(np.diff(ys) >= 0)
    assert ys[0] == 0 and ys[-1] == 1
    # no knot, no step width in the denormal range (GPUs flush those to zero)
    tiny = np.finfo(np.float32).tiny
    assert np.all((xs == 0) | (np.abs(xs) >= tiny))
    assert np.all(np.diff(xs.astype(np.float64)) >= tiny)


@pytest.mark.parametrize("coverage", [0.05, 0.3, 0.5, 0.7, 0.95])
def test_mask_of_the_sample_is_the_quantile_rule(coverage):
    rng = np.random.default_rng(1)
    values = rng.gamma(2.0, 0.2, size=(128, 128)).astype(np.float32)
    xs, ys = eq.curve_points(values, coverage)
    _check_curve(xs, ys)
    e = eq.apply(eq.segments(xs, ys), values)
    assert np.all((e >= 0) & (e <= 1))
    m = eq.mask(e, coverage) > 0
    assert np.array_equal(m, threshold.binary_quantile(values, coverage) > 0)
    # Equalized is the rank: uniform on the sample within the knot spacing
    ranks = np.argsort(np.argsort(values.ravel(), kind="stable"), kind="stable") / values.size
    assert np.max(np.abs(e.ravel() - ranks)) < 1.5 / (eq.MAX_POINTS - 3)


def test_atoms_are_steps():
    rng = np.random.default_rng(2)
    values = rng.random(10000).astype(np.float32)
    values[:4000] = 0.0          # a background of zeros
    values[4000:4500] = 0.75     # a plateau
    xs, ys = eq.curve_points(values, 0.3)
    _check_curve(xs, ys)
    e = eq.apply(eq.segments(xs, ys), values)
    assert np.all(e[:4000] == 0)                        # strictly smaller: none
    assert np.all(np.abs(e[4000:4500] - np.mean(values < 0.75)) < 1e-6)
    assert np.mean(eq.mask(e, 0.3)) == pytest.approx(0.3, abs=1e-4)
    # a coverage inside the zero atom cannot split it: all non-zero pixels are white
    xs, ys = eq.curve_points(values, 0.8)
    e = eq.apply(eq.segments(xs, ys), values)
    assert np.mean(eq.mask(e, 0.8)) == pytest.approx(0.6, abs=1e-4)


def test_degenerate_samples():
    for values in (np.zeros(100, np.float32), np.full(50, 2.5, np.float32),
                   np.array([np.nan, 1.0, np.nan], np.float32), np.array([], np.float32),
                   np.array([1e-40, 0.0, 1e-39, 0.5], np.float32)):
        xs, ys = eq.curve_points(values, 0.5)
        _check_curve(xs, ys)
        assert eq.segments(xs, ys).shape[0] <= eq.MAX_POINTS - 1


def test_default_structure_is_fast_and_exact():
    p = schema.defaults()
    u, v = eq.sample_grid(eq.SAMPLE_SIZE)
    val, _ = evaluator.evaluate(p, u, v, evaluator.domain_zoom(p, eq.SAMPLE_SIZE, "uv"))
    t0 = time.perf_counter()
    xs, ys = eq.curve_points(val, p["threshold"])
    assert time.perf_counter() - t0 < 0.5
    _check_curve(xs, ys)
    m = eq.mask(eq.apply(eq.segments(xs, ys), val), p["threshold"]) > 0
    assert np.array_equal(m, threshold.binary_quantile(val, p["threshold"]) > 0)
