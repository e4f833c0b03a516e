"""`python -m addon render --backend ...`: every backend writes the same maps as numpy."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from addon import cli

FILES = ["cells/111357_seg_scrop", "tilings/bricks_seg_scrop", "dots/TexturesCom_ConcreteFloors0082_2_S_seg_scrop"]


def _render(repo_root, params, out, *extra):
    cmd = [sys.executable, "-m", "addon", "render", str(params), "--size", "96", "--out", str(out), *extra]
    proc = subprocess.run(cmd, cwd=repo_root, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return dict(np.load(out))


@pytest.mark.blender
@pytest.mark.parametrize("backend", [b for b in cli.BACKENDS if b != "numpy"])
@pytest.mark.parametrize("name", FILES)
def test_backend_equals_numpy(backend, name, shared_dir, repo_root, tmp_path):
    params = shared_dir / "reference" / "params" / f"{name}.txt"
    ref = _render(repo_root, params, tmp_path / "numpy.npz")
    got = _render(repo_root, params, tmp_path / f"{backend}.npz", "--backend", backend)
    mx = float(ref["pptbf"].max())
    assert np.mean(np.abs(got["pptbf"] - ref["pptbf"]) <= 1e-4 * mx) >= 0.999
    assert np.mean(np.abs(got["random"] - ref["random"]) <= 1e-4) >= 0.999
    assert np.mean(got["binary"] == ref["binary"]) >= 0.995
