"""The numpy reference against the authors' kernel (the oracle, ../shared/reference/oracle).

Every oracle file is rendered at 256x256 in the `paper` domain with the authors' tables
and the authors' threshold rule, exactly as the oracle was made, and must agree:
>= 99.9 % of pixels with |dPPTBF| <= 1e-4 * max(oracle), >= 99.5 % of binary pixels equal.
No file is exempt: all 108 reach it (worst figures are printed with -s).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from addon.core import evaluator, params_io, tables, threshold

TOL = 1e-4
MIN_PPTBF = 0.999
MIN_BINARY = 0.995


@pytest.fixture(scope="module")
def authors_tables(shared_dir):
    return tables.load_tables(shared_dir / "reference" / "tables")


def _oracle_files():
    from conftest import _shared_dir  # same resolution as the fixtures
    index = json.loads((_shared_dir() / "reference" / "oracle" / "index.json").read_text())
    return index["files"]


FILES = _oracle_files()


def _agreement(ours, oracle):
    mx = float(oracle["pptbf"].max())
    dv = np.abs(ours["pptbf"] - oracle["pptbf"])
    return (float(np.mean(dv <= TOL * mx)), float(np.mean(np.abs(ours["random"] - oracle["random"]) <= TOL)),
            float(np.nanmax(dv) / mx))


@pytest.mark.slow
@pytest.mark.parametrize("entry", FILES, ids=[f"{f['category']}/{f['name']}" for f in FILES])
def test_oracle_agreement(entry, shared_dir, oracle_dir, authors_tables):
    path = shared_dir / "reference" / "params" / entry["category"] / f"{entry['name']}.txt"
    params = params_io.read_paper(path)
    oracle = np.load(oracle_dir / entry["files"]["npz"])
    size = oracle["pptbf"].shape[0]
    ours = evaluator.render(params, size, domain="paper", tables=authors_tables)
    assert ours["pptbf"].dtype == np.float32 and ours["pptbf"].shape == (size, size)
    frac, frac_random, worst = _agreement(ours, oracle)
    binary, _ = threshold.binary_paper(ours["pptbf"], params["threshold"])
    frac_binary = float(np.mean(binary == oracle["binary"]))
    print(f"\n{entry['category']}/{entry['name']}: pptbf {frac:.5%} random {frac_random:.5%} "
          f"binary {frac_binary:.5%} max|d|/max {worst:.2e}")
    assert frac >= MIN_PPTBF
    assert frac_random >= MIN_PPTBF
    assert frac_binary >= MIN_BINARY


def test_uv_domain_equals_paper_at_400(shared_dir, oracle_dir, authors_tables):
    """The `uv` domain at 400x400 is the authors' generator at its published size."""
    params = params_io.read_paper(shared_dir / "reference" / "params" / "cells" / "111357_seg_scrop.txt")
    oracle = np.load(oracle_dir / "400x400" / "cells" / "111357_seg_scrop.npz")
    ours = evaluator.render(params, 400, domain="uv", tables=authors_tables)
    frac, frac_random, _ = _agreement(ours, oracle)
    assert frac >= MIN_PPTBF and frac_random >= MIN_PPTBF
    paper = evaluator.render(params, 400, domain="paper", tables=authors_tables)
    assert np.array_equal(paper["pptbf"], ours["pptbf"])


def test_uv_domain_is_resolution_independent(shared_dir, authors_tables):
    """In the `uv` domain a 2x image samples the same pattern: every other pixel is identical."""
    params = params_io.read_paper(shared_dir / "reference" / "params" / "cells" / "111357_seg_scrop.txt")
    small = evaluator.render(params, 64, domain="uv", tables=authors_tables)["pptbf"]
    big = evaluator.render(params, 128, domain="uv", tables=authors_tables)["pptbf"]
    assert np.array_equal(big[::2, ::2], small)
    # while the paper domain changes the pattern with the size
    paper = evaluator.render(params, 128, domain="paper", tables=authors_tables)["pptbf"]
    assert not np.allclose(paper[::2, ::2], small, atol=1e-3)


@pytest.mark.parametrize("name", ["cells/111357_seg_scrop", "tilings/bricks_seg_scrop",
                                  "dots/TexturesCom_Snow0067_2_S_seg_scrop"])
def test_cli_paper_render_matches_oracle(name, shared_dir, oracle_dir, tmp_path, repo_root):
    """The documented CLI call reproduces the oracle's npz (pptbf, random and binary)."""
    import subprocess
    import sys
    out = tmp_path / "o.npz"
    cmd = [sys.executable, "-m", "addon", "render", str(shared_dir / "reference" / "params" / f"{name}.txt"),
           "--size", "256", "--domain", "paper", "--tables", str(shared_dir / "reference" / "tables"),
           "--threshold-rule", "paper", "--out", str(out)]
    subprocess.run(cmd, cwd=repo_root, check=True, capture_output=True)
    ours = dict(np.load(out))
    oracle = np.load(oracle_dir / f"{name}.npz")
    assert ours["pptbf"].dtype == np.float32 and ours["binary"].dtype == np.uint8
    frac, frac_random, _ = _agreement(ours, oracle)
    assert frac >= MIN_PPTBF and frac_random >= MIN_PPTBF
    assert np.mean(ours["binary"] == oracle["binary"]) >= MIN_BINARY
