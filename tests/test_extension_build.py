# SPDX-License-Identifier: GPL-3.0-or-later
"""The repository is a valid Blender extension: validate, build, install, enable, disable."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import run_python

pytestmark = pytest.mark.blender

# Shipped directories: every file under them (less Python caches) must be in the zip.
SHIPPED_DIRS = ("addon", "osl", "glsl", "presets")
SHIPPED_FILES = ("blender_manifest.toml", "__init__.py", "LICENSE", "NOTICE")
# Top-level entries that must never be in the zip.
FORBIDDEN_TOP = (
    "tests", "bench", "docs", ".venv", "out", "build", "dist", ".ci", ".git", ".gitignore",
    "Makefile", "requirements.txt", "pytest.ini", "README.md", ".pytest_cache",
)
REPO_MODULE = "pptbf_test_repo"


def _blender_ext() -> Path:
    spec = importlib.util.find_spec("bpy")  # locate the wheel without importing bpy
    assert spec is not None and spec.origin, "bpy is not installed"
    found = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    assert found, f"blender_ext.py not found in {Path(spec.origin).parent}"
    return found[-1]


def _ext(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, str(_blender_ext()), *args],
        cwd=cwd, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, f"blender_ext {args[0]} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


def _repo_files(root: Path, top: str) -> set[str]:
    out = set()
    for p in (root / top).rglob("*"):
        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc":
            out.add(p.relative_to(root).as_posix())
    return out


@pytest.fixture(scope="module")
def built_zip(repo_root: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    _ext("build", "--source-dir", str(repo_root), "--output-dir", str(out), cwd=repo_root)
    zips = list(out.glob("*.zip"))
    assert len(zips) == 1, f"expected one zip in {out}, found {zips}"
    return zips[0]


def test_validate(repo_root: Path):
    proc = _ext("validate", str(repo_root), cwd=repo_root)
    assert "Success" in proc.stdout


def test_zip_contents(built_zip: Path, repo_root: Path):
    assert built_zip.name == "pptbf-0.1.0.zip"
    with zipfile.ZipFile(built_zip) as zf:
        names = set(zf.namelist())
        manifest = zf.read("blender_manifest.toml")
    files = {n for n in names if not n.endswith("/")}

    for f in SHIPPED_FILES:
        assert f in files, f"{f} missing from the zip"
    assert manifest == (repo_root / "blender_manifest.toml").read_bytes()

    for top in SHIPPED_DIRS:
        expected = _repo_files(repo_root, top)
        shipped = {n for n in files if n.startswith(top + "/")}
        assert expected <= shipped, f"{top}/ files missing from the zip: {sorted(expected - shipped)}"
    assert any(n.startswith("addon/core/") and n.endswith(".py") for n in files)
    assert "addon/blender/__init__.py" in files
    assert any(n.startswith("osl/") for n in files), "no osl/ file in the zip"

    tops = {n.split("/", 1)[0] for n in names}
    for bad in FORBIDDEN_TOP:
        assert bad not in tops, f"{bad} must not be in the zip"
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    assert not [n for n in tops if n.startswith("requirements")]


def test_install_enable_disable(built_zip: Path, tmp_path: Path):
    local = tmp_path / "extensions" / REPO_MODULE
    local.mkdir(parents=True)
    _ext("install-files", "--local-dir", str(local), str(built_zip), cwd=tmp_path)
    assert (local / "pptbf" / "blender_manifest.toml").is_file()
    assert (local / "pptbf" / "__init__.py").is_file()

    proc = run_python(
        f"""
        import sys
        import bpy, addon_utils

        bpy.ops.wm.read_factory_settings(use_empty=True)
        repos = bpy.context.preferences.extensions.repos
        repo = repos.new(name="PPTBF test", module={REPO_MODULE!r},
                         custom_directory={str(local)!r}, source='USER')
        mod = "bl_ext.{REPO_MODULE}.pptbf"

        def fail(ex):
            raise ex

        m = addon_utils.enable(mod, default_set=True, handle_error=fail)
        assert m is not None, "enable returned None"
        assert m.__file__.startswith({str(local)!r}), m.__file__
        assert mod in bpy.context.preferences.addons, "not in preferences.addons"
        assert addon_utils.check(mod) == (True, True), addon_utils.check(mod)
        assert mod + ".addon.blender" in sys.modules
        assert "addon" not in sys.modules, "top-level 'addon' imported: use relative imports"

        addon_utils.disable(mod, default_set=True, handle_error=fail)
        assert mod not in bpy.context.preferences.addons, "still in preferences.addons"
        assert addon_utils.check(mod) == (False, False), addon_utils.check(mod)
        print("EXTENSION-OK")
        """,
        cwd=tmp_path,
        isolate_blender=tmp_path / "blender_user",
    )
    assert "EXTENSION-OK" in proc.stdout


def test_installed_zip_node_renders_cycles_osl_and_eevee(built_zip: Path, tmp_path: Path, repo_root: Path):
    """The node of the built and installed zip bakes in Cycles (OSL) = numpy, and renders in EEVEE."""
    local = tmp_path / "extensions" / REPO_MODULE
    local.mkdir(parents=True)
    _ext("install-files", "--local-dir", str(local), str(built_zip), cwd=tmp_path)
    proc = run_python(
        f"""
        import sys, json
        import numpy as np
        import bpy, addon_utils
        sys.path.insert(0, {str(repo_root / "tests")!r})
        import node_helpers as H

        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.context.preferences.extensions.repos.new(name="PPTBF test", module={REPO_MODULE!r},
                                                     custom_directory={str(local)!r}, source='USER')
        H.MODULE = "bl_ext.{REPO_MODULE}.pptbf"
        H.enable(preview_resolution=256)
        bpy.context.preferences.system.anisotropic_filter = "FILTER_0"  # llvmpipe blurs 1:1 lookups
        pio = H.sub("addon.core.params_io"); ev = H.sub("addon.core.evaluator")
        params = pio.read_preset({str(local / "pptbf" / "presets" / "cells.json")!r})
        bs = H.BakeScene(size=48, osl=True)
        node = bs.add_node()
        H.set_params(node, params)
        bs.connect(node.outputs["PPTBF"], node.outputs["Random"], node.outputs["Mask"])
        px = bs.bake()
        u, v = H.uv_grid(48)
        ref, rnd = ev.evaluate(params, u, v, ev.domain_zoom(params, 48, "uv"))
        ok = float(np.mean(np.abs(px[..., 0] - ref) <= 1e-4 * ref.max()))
        ok_r = float(np.mean(np.abs(px[..., 1] - rnd) <= 1e-4))

        sc = bpy.context.scene
        cam = bpy.data.cameras.new("cam"); cam.type = "ORTHO"; cam.ortho_scale = 2.0
        co = bpy.data.objects.new("cam", cam); co.location = (0, 0, 5)
        sc.collection.objects.link(co); sc.camera = co
        r = sc.render
        engines = [e.identifier for e in r.bl_rna.properties["engine"].enum_items]
        r.engine = "BLENDER_EEVEE" if "BLENDER_EEVEE" in engines else "BLENDER_EEVEE_NEXT"
        r.resolution_x = r.resolution_y = 64
        r.resolution_percentage = 100
        sc.eevee.taa_render_samples = 1
        sc.view_settings.view_transform = "Raw"
        bpy.ops.render.render(write_still=False)
        ee = H.render_result_pixels(sc)
        pink = float(np.mean((ee[..., 0] > 0.9) & (ee[..., 1] < 0.1) & (ee[..., 2] > 0.9)))
        print("RESULT " + json.dumps(dict(ok=ok, ok_r=ok_r, pink=pink, std=float(ee[..., 0].std()),
                                           mask=float(np.mean(ee[..., 2] > 0.5)), coverage=params["threshold"])))
        """,
        cwd=tmp_path,
        isolate_blender=tmp_path / "blender_user",
    )
    line = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")][-1]
    res = json.loads(line[len("RESULT "):])
    assert res["ok"] >= 0.999 and res["ok_r"] >= 0.999, res
    assert res["pink"] < 0.01 and res["std"] > 0.01, res
    assert abs(res["mask"] - res["coverage"]) < 0.05, res
