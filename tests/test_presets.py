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


# ------------------------------------------------------------- user presets for the command line

def _cli(*args, env=None, cwd=REPO):
    import os
    full = dict(os.environ)
    for k in ("PYTHONPATH", "PPTBF_PRESETS", "BLENDER_USER_EXTENSIONS", "BLENDER_USER_SCRIPTS"):
        full.pop(k, None)
    full.update(env or {})
    return subprocess.run([sys.executable, "-m", "addon", *map(str, args)], cwd=str(cwd),
                          env=full, capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)


def _user_preset(folder: Path, name: str, **changes):
    from addon.core.params_io import write_preset
    from addon.core.preset_paths import slug
    folder.mkdir(parents=True, exist_ok=True)
    p = dict(read_preset(str(REPO / "presets" / "cells.json")), **changes)
    write_preset(folder / f"{slug(name)}.json", p, name=name)
    return p


def test_preset_paths_search_order(tmp_path):
    """Built-in first, then $PPTBF_PRESETS, Blender's overrides, then every Blender version's
    extension folder newest first; display names find their slugged files."""
    from addon.core import preset_paths as pp
    cfg = tmp_path / "config"
    ext = lambda v: cfg / "blender" / v / "extensions" / ".user" / "user_default" / "pptbf" / "presets"  # noqa: E731
    _user_preset(ext("4.2"), "Old Cells", jittering=0.1)
    _user_preset(ext("4.2"), "Shared", jittering=0.2)
    _user_preset(ext("5.0"), "Shared", jittering=0.3)
    _user_preset(cfg / "blender" / "4.5" / "scripts" / "presets" / "pptbf", "Legacy", jittering=0.4)
    first = tmp_path / "first"
    _user_preset(first, "Shared", jittering=0.5)
    _user_preset(first, "bricks", jittering=0.6)     # a built-in's name: the built-in wins
    env = {"XDG_CONFIG_HOME": str(cfg), "HOME": str(tmp_path)}
    dirs = pp.user_preset_dirs(env, "linux")
    assert dirs == [str(ext("5.0")), str(cfg / "blender" / "4.5" / "scripts" / "presets" / "pptbf"),
                    str(ext("4.2"))]
    assert pp.find("Shared", env, "linux") == str(ext("5.0") / "shared.json")
    assert pp.find("old_cells", env, "linux") == str(ext("4.2") / "old_cells.json")
    assert pp.find("Legacy", env, "linux").endswith("legacy.json")
    assert pp.find("nope", env, "linux") is None
    env2 = dict(env, PPTBF_PRESETS=str(first))
    assert pp.find("shared", env2, "linux") == str(first / "shared.json")
    assert pp.find("bricks", env2, "linux") == str(REPO / "presets" / "bricks.json")
    listed = pp.list_presets(env2, "linux")
    assert ("bricks", "builtin", str(REPO / "presets" / "bricks.json")) in listed
    assert ("bricks", "user", str(first / "bricks.json")) in listed
    # macOS and Windows roots
    mac = tmp_path / "Library" / "Application Support" / "Blender" / "4.2" / "extensions" / ".user" / "r" / "pptbf" / "presets"
    _user_preset(mac, "Mac Cells")
    assert pp.user_preset_dirs({"HOME": str(tmp_path)}, "darwin") == [str(mac)]
    win = tmp_path / "AppData" / "Blender Foundation" / "Blender" / "4.5" / "extensions" / ".user" / "r" / "pptbf" / "presets"
    _user_preset(win, "Win Cells")
    assert pp.user_preset_dirs({"APPDATA": str(tmp_path / "AppData")}, "win32") == [str(win)]


def test_cli_bakes_a_user_preset(tmp_path):
    """`bake --preset NAME` finds a preset saved in a Blender user folder; `presets` lists it;
    an unknown name lists the user presets too."""
    cfg = tmp_path / "config"
    folder = cfg / "blender" / "5.0" / "extensions" / ".user" / "user_default" / "pptbf" / "presets"
    p = _user_preset(folder, "My Cells", threshold=0.25, jittering=0.125)
    env = {"XDG_CONFIG_HOME": str(cfg), "HOME": str(tmp_path)}
    out = tmp_path / "out"
    out.mkdir()
    proc = _cli("bake", "--preset", "My Cells", "--size", 48, "--outputs", "mask,pptbf",
                "--format", "exr", "--out", out, "--quiet", env=env)
    assert proc.returncode == 0, proc.stderr
    # named by the preset's file stem
    assert sorted(f.name for f in out.iterdir()) == ["my_cells_mask.exr", "my_cells_pptbf.exr"]
    raw = sorted(out.glob("*pptbf.exr"))[0]
    got = read_image(str(raw))[0][..., 0]
    from addon.core import evaluator, evaluators
    vp = validate(p, "p")
    ev = evaluators.NumpyEvaluator(vp, evaluator.domain_zoom(vp, 48))
    want = evaluators.render_grid(ev, 48, 0.5)["pptbf"]     # uv bakes sample pixel centres
    assert np.mean(np.abs(got - want) <= 1e-4 * float(want.max())) >= 0.999
    lst = _cli("presets", env=env)
    assert lst.returncode == 0 and any(ln.split()[:2] == ["my_cells", "user"]
                                       for ln in lst.stdout.splitlines()), lst.stdout
    bad = _cli("bake", "--preset", "nope", "--size", 16, "--outputs", "mask", "--out", out, env=env)
    assert bad.returncode == 2 and "my_cells" in bad.stderr and "bricks" in bad.stderr, bad.stderr


def test_tileable_preset_round_trip_and_bake_default(tmp_path):
    """``"tileable": true`` round-trips, is written only when set, is refused when not a
    bool (one line naming the file and field), and makes the CLI bake seamless by default
    (``--no-seamless`` overrides): the file's PPTBF:seamless attribute says which ran."""
    from addon.core.errors import ParamError
    from addon.core.params_io import preset_text, write_preset
    import OpenImageIO as oiio
    p = read_preset(str(REPO / "presets" / "bricks.json"))
    assert '"tileable"' not in preset_text(p, "x")
    path = tmp_path / "tiles.json"
    write_preset(path, p, name="Tiles", tileable=True)
    doc = load_preset(path)
    assert doc["tileable"] is True and doc["parameters"] == p
    assert load_preset(REPO / "presets" / "bricks.json")["tileable"] is False
    bad = tmp_path / "bad.json"
    bad.write_text(path.read_text().replace('"tileable": true', '"tileable": "yes"'))
    with pytest.raises(ParamError) as ex:
        load_preset(bad)
    msg = str(ex.value)
    assert "bad.json" in msg and "tileable" in msg and "\n" not in msg

    def seamless_of(*extra):
        out = tmp_path / ("out" + "".join(extra))
        proc = _cli("bake", "--params", path, "--size", 32, "--outputs", "pptbf", "--out", out,
                    "--backend", "numpy", "--quiet", *extra)
        assert proc.returncode == 0, proc.stderr
        spec = oiio.ImageInput.open(str(next(out.glob("*.exr")))).spec()
        return int(spec.get_int_attribute("PPTBF:seamless")), proc.stdout
    on, text = seamless_of()
    assert on == 1 and "seamless" in text
    assert seamless_of("--no-seamless")[0] == 0
