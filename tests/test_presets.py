# SPDX-License-Identifier: GPL-3.0-or-later
"""The project's presets (presets/*.json), their gallery script and their documentation.

The range, layout and "not a copy of a paper file" checks of the presets live in
tests/test_params_io.py (test_project_presets_are_valid,
test_presets_are_not_copies_of_the_paper_files); they cover every presets/*.json.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from addon.core.evaluator import render
from addon.core.image_io import read_image
from addon.core.params_io import load_preset, read_preset
from addon.core.schema import validate
from addon.core.threshold import binary_quantile, threshold_for_coverage

REPO = Path(__file__).resolve().parents[1]
PRESETS = sorted((REPO / "presets").glob("*.json"))
STEMS = [p.stem for p in PRESETS]

# every structure of issue #5 has at least one preset (file stems)
STRUCTURES = (
    "cells", "cracks", "dots", "stains", "bricks", "tiles", "hexagons", "scales", "pebbles",
    "grains", "fibres", "networks", "waves", "folds",
)


def test_there_are_enough_presets():
    assert len(PRESETS) >= 16, STEMS
    missing = [s for s in STRUCTURES if s not in STEMS]
    assert not missing, f"no preset for {missing}"


def test_names_and_descriptions():
    names = []
    for p in PRESETS:
        full = load_preset(p)
        assert isinstance(full["name"], str) and full["name"].strip() == full["name"] != "", p
        desc = full["description"]
        assert desc.strip() == desc and 20 <= len(desc) <= 120 and "\n" not in desc, (p, desc)
        names.append(full["name"].casefold())
    assert len(set(names)) == len(names), sorted(names)
    assert len({s.casefold() for s in STEMS}) == len(STEMS)


@pytest.mark.parametrize("path", PRESETS, ids=STEMS)
def test_preset_validates(path):
    d = read_preset(path)
    assert validate(d, str(path)) == d
    assert 0.0 < d["threshold"] < 1.0


@pytest.mark.parametrize("path", PRESETS, ids=STEMS)
def test_preset_renders_and_thresholds(path):
    d = read_preset(path)
    v = render(d, 64, domain="uv")["pptbf"]
    assert v.shape == (64, 64) and v.dtype == np.float32
    assert np.isfinite(v).all(), path.stem
    assert float(v.max()) > float(v.min()), f"{path.stem}: constant output"
    cov = d["threshold"]
    mask = binary_quantile(v, cov)
    assert abs(float((mask == 255).mean()) - cov) <= 0.01
    # the mask is decided by the values, not by ties: thresholding at the quantile value
    # gives the coverage too (a plateau at the threshold would give a striped mask)
    t = threshold_for_coverage(v, cov)
    assert abs(float((v >= t).mean()) - cov) <= 0.01, f"{path.stem}: plateau at the threshold"


def test_gallery_script(tmp_path):
    size = 12
    proc = subprocess.run(
        [sys.executable, str(REPO / "docs" / "gallery.py"), "--size", str(size),
         "--out", str(tmp_path)],
        cwd=tmp_path, capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    thumbs = sorted(p.stem for p in (tmp_path / "presets").glob("*.png"))
    assert thumbs == STEMS
    pix, _ = read_image(tmp_path / "presets" / f"{STEMS[0]}.png")
    assert pix.dtype == np.uint8 and pix.shape[0] == size and pix.shape[1] > 2 * size
    sheet, _ = read_image(tmp_path / "gallery.png")
    rows = (len(STEMS) + 3) // 4
    assert sheet.dtype == np.uint8
    assert sheet.shape[0] == rows * (size + 4) and sheet.shape[1] == 4 * (size + 4)


def test_gallery_images_and_docs_are_in_sync():
    doc = (REPO / "docs" / "presets.md").read_text(encoding="utf-8")
    assert (REPO / "docs" / "images" / "gallery.png").is_file()
    for p in PRESETS:
        thumb = REPO / "docs" / "images" / "presets" / f"{p.stem}.png"
        assert thumb.is_file(), f"missing {thumb.relative_to(REPO)}: run `make gallery`"
        assert thumb.stat().st_size < 100_000
        assert f"images/presets/{p.stem}.png" in doc, f"{p.stem} missing from docs/presets.md"
        assert load_preset(p)["name"] in doc
