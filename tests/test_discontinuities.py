# SPDX-License-Identifier: GPL-3.0-or-later
"""``core.discontinuities.jumps_inside_cells`` says which presets jump (numpy reference).

Every preset is sampled along lines at a spacing of 1e-4 in UV (about 1/80 of a cell of
the finest preset): a true jump keeps its height however fine the spacing (priority
bombing: the kernel's cut at e^-1 = 0.37 x its amplitude), a continuous slope does not.
The flag must hold exactly for the presets with a step above a third of the maximum.
"""
from __future__ import annotations

import numpy as np
import pytest

from addon.core import evaluator, params_io
from addon.core.discontinuities import jumps_inside_cells
from addon.core.evaluators import NumpyEvaluator
from conftest import REPO_ROOT

PRESETS = sorted(p.stem for p in (REPO_ROOT / "presets").glob("*.json"))
STEP = 1e-4
JUMP = 1 / 3            # measured: 0.45 .. 0.58 for the four priority-bombing presets,
                        # <= 0.17 for the others (bpy-free numpy, this spacing)


def _largest_step(params):
    ev = NumpyEvaluator(params, evaluator.domain_zoom(params, 128, "uv"))
    u = np.arange(0.1, 0.9, STEP, dtype=np.float32)
    big = 0.0
    for v in (0.31, 0.52, 0.77):
        val = ev.points(u, np.full_like(u, v))[0]
        big = max(big, float(np.max(np.abs(np.diff(val)))) / max(float(val.max()), 1e-30))
    return big


@pytest.mark.parametrize("name", PRESETS)
def test_flag_matches_the_function(name):
    params = params_io.read_params(REPO_ROOT / "presets" / f"{name}.json")
    step = _largest_step(params)
    assert jumps_inside_cells(params) == (step > JUMP), (name, step)


def test_some_presets_jump_and_some_do_not():
    flags = {n: jumps_inside_cells(params_io.read_params(REPO_ROOT / "presets" / f"{n}.json"))
             for n in PRESETS}
    assert sum(flags.values()) >= 2 and not all(flags.values()), flags
