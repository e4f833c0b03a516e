# SPDX-License-Identifier: GPL-3.0-or-later
"""Fitting PPTBF parameters to an exemplar (addon/core/fit, ``python -m addon fit``).

End to end through the CLI on shared oracle binaries (true parameters known): the fit's
structural distance over the floor (a second realization of the true parameters,
shift (37, 53)) is at most 2 and below the best built-in preset's; the written preset
renders (``render FIT.json --size 256``, uv domain) to the exemplar's white fraction and
the fit's distance. Bad inputs give one-line errors and write nothing. The database
contract: chunks through ``map_fn``, same seed -> same bytes.
"""
from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from addon.core import params_io                                  # noqa: E402
from addon.core.fit import binarize, database, quality            # noqa: E402
from addon.core.fit import descriptors                            # noqa: E402

# (category, name): structures the shipped database fits within the aim (docs/fitting.md)
CASES = [
    ("cells", "111357_seg_scrop"),
    ("cells", "TexturesCom_SoilCracked0146_2_S_seg_scrop"),
]
MAX_EVALS = 120


def _cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "addon", *map(str, args)], cwd=str(REPO),
                          capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def _one_line_error(proc, *fragments):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pptbf: error: "), proc.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


def _mask_of_png(path) -> np.ndarray:
    pix, ch = binarize.read_exemplar(path)
    return binarize.grey(pix, ch) > 0.5


@pytest.mark.parametrize("cat,name", CASES)
def test_fit_cli_beats_presets_near_floor(cat, name, oracle_dir, shared_dir, tmp_path):
    png = oracle_dir / cat / f"{name}.png"
    out = tmp_path / "fit.json"
    proc = _cli("fit", png, "--out", out, "--mask", "--backend", "numpy",
                "--max-evals", MAX_EVALS, "--time-budget", 400)
    assert proc.returncode == 0, proc.stderr
    assert "pptbf fit:" in proc.stderr                      # progress on stderr
    fitted = params_io.read_preset(out)
    exemplar = _mask_of_png(png)
    assert fitted["threshold"] == pytest.approx(exemplar.mean(), abs=1e-6)

    # the preset as the user sees it: render --size W (uv domain), the exemplar's coverage
    rendered = tmp_path / "fit.npz"
    proc = _cli("render", out, "--size", 256, "--out", rendered)
    assert proc.returncode == 0, proc.stderr
    mask = np.load(rendered)["binary"] > 0
    assert mask.mean() == pytest.approx(exemplar.mean(), abs=1 / 256 ** 2)
    d_fit = quality.structure_distance(exemplar, mask)

    true = params_io.read_paper(shared_dir / "reference" / "params" / cat / f"{name}.txt")
    floor = quality.floor(true, exemplar)
    preset, preset_name = quality.best_preset(exemplar)
    assert floor > 0 and preset > 0
    assert d_fit / floor <= 2.0, (d_fit, floor)
    assert d_fit < preset, (d_fit, preset, preset_name)


def _write_grey(path, a):
    import OpenImageIO as oiio
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(a.shape[1], a.shape[0], 1, "uint8"))
    out.write_image(np.ascontiguousarray(a[..., None]))
    out.close()


def test_bad_inputs_one_line_nothing_written(tmp_path):
    out = tmp_path / "fit.json"
    proc = _cli("fit", tmp_path / "missing.png", "--out", out)
    _one_line_error(proc, "missing.png", "does not exist")
    text = tmp_path / "text.png"
    text.write_text("not an image\n")
    _one_line_error(_cli("fit", text, "--out", out), "text.png", "cannot read")
    uniform = tmp_path / "uniform.png"
    _write_grey(uniform, np.full((64, 64), 128, np.uint8))
    _one_line_error(_cli("fit", uniform, "--out", out), "uniform.png", "uniform")
    blank = tmp_path / "blank.png"
    a = np.zeros((64, 64), np.uint8)
    a[3, 5] = 255                                           # one speck: blank after clean-up
    _write_grey(blank, a)
    _one_line_error(_cli("fit", blank, "--out", out), "blank.png", "blank")
    _one_line_error(_cli("fit", blank, "--out", tmp_path / "x.txt"), "x.txt", ".json")
    _one_line_error(_cli("fit", blank, "--out", out, "--time-budget", "-1"), "time budget")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blank.png", "text.png",
                                                          "uniform.png"]


def test_binarize_otsu_and_resample():
    # a photo-like exemplar: two grey levels with noise -> Otsu splits them exactly
    rng = np.random.default_rng(1)
    truth = np.zeros((300, 300), bool)
    truth[:, ::30] = True
    truth[:, 1::30] = True
    truth = np.repeat(np.repeat(truth[::3, ::3], 3, 0), 3, 1)
    g = np.where(truth, 0.8, 0.3) + rng.normal(0, 0.05, truth.shape)
    grey, b, t = binarize.prepare((np.clip(g, 0, 1) * 255).astype(np.uint8), 300)
    assert 0.35 < t < 0.75
    assert np.mean(b != truth) < 0.01
    box = binarize.resample(g, 150)
    assert np.allclose(box, g.reshape(150, 2, 150, 2).mean((1, 3)))


def test_descriptor_distance_is_shift_invariant_and_separates():
    yy, xx = np.mgrid[0:128, 0:128]
    stripes = (xx % 16) < 8
    shifted = np.roll(stripes, 5, axis=1)
    turned = stripes.T
    d = descriptors.describe
    assert descriptors.distance(d(stripes, 64), d(shifted, 64)) < 1e-6
    assert descriptors.distance(d(stripes, 64), d(turned, 64)) > 0.5   # the angular spectrum
    dots = ((xx % 16 - 8) ** 2 + (yy % 16 - 8) ** 2) < 20
    assert descriptors.distance(d(stripes, 64), d(dots, 64)) > 0.3


def test_database_contract(tmp_path):
    calls = []

    def map_fn(func, chunks):
        calls.append(len(chunks))
        assert pickle.loads(pickle.dumps(func)) is database.render_chunk
        return [func(c) for c in chunks]

    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    sa = database.build(6, a, seed=3, size=32, map_fn=map_fn)
    sb = database.build(6, b, seed=3, size=32)
    assert calls == [1] and sa["entries"] == sb["entries"] == 6 + len(database.presets())
    assert a.read_bytes() == b.read_bytes()
    db = database.load(a)
    assert db.desc.shape[1:] == (len(database.LEVELS), descriptors.SIZE)
    assert set(db.names) >= {"bricks", ""}
    # an entry's stored descriptor is the one of its render
    k = db.names.index("bricks")
    p = db.entry(k)
    values = database.render_values(p, 32)
    mask = next(database.level_masks(values, (0.45,)))
    assert np.allclose(db.at_coverage(0.45)[k], descriptors.describe(mask, 16), atol=2e-2)


def test_shipped_database():
    db = database.load()
    assert len(db) >= 1500
    assert {db.discrete(k)[0] for k in range(len(db))} == set(range(18))
    assert {db.discrete(k)[1] for k in range(len(db))} == set(range(4))
    assert {db.discrete(k)[2] for k in range(len(db))} == set(range(6))
    assert os.path.getsize(database.default_path()) < 8e6


def test_bad_database(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"nope")
    proc = _cli("fit", REPO / "presets" / "bricks.json", "--out", tmp_path / "f.json",
                "--database", bad)
    assert proc.returncode == 2
    png = tmp_path / "ok.png"
    a = np.zeros((64, 64), np.uint8)
    a[:, ::8] = 255
    _write_grey(png, a)
    _one_line_error(_cli("fit", png, "--out", tmp_path / "f.json", "--database", bad),
                    "bad.npz", "fit database")
    assert not (tmp_path / "f.json").exists()
