# SPDX-License-Identifier: GPL-3.0-or-later
"""Package layout rules of docs/architecture.md (fast, no bpy)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

from conftest import run_python


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, 0, alias.name
        elif isinstance(node, ast.ImportFrom):
            yield node.lineno, node.level, node.module or ""


def _py_files(root: Path):
    return [p for p in sorted(root.rglob("*.py")) if "__pycache__" not in p.parts]


def test_core_never_imports_bpy(repo_root: Path):
    bad = [
        f"{p.relative_to(repo_root)}:{line}: {mod}"
        for p in _py_files(repo_root / "addon" / "core")
        for line, level, mod in _imports(p)
        if level == 0 and mod.split(".")[0] in ("bpy", "bmesh", "mathutils", "gpu", "bl_ui", "addon_utils")
    ]
    assert not bad, "addon/core must not import Blender modules:\n" + "\n".join(bad)


def test_addon_uses_relative_imports(repo_root: Path):
    # Inside the extension the package is bl_ext.<repo>.pptbf.addon: an absolute
    # `import addon...` would only work from the repository root.
    files = _py_files(repo_root / "addon") + [repo_root / "__init__.py"]
    bad = [
        f"{p.relative_to(repo_root)}:{line}: {mod}"
        for p in files
        for line, level, mod in _imports(p)
        if level == 0 and mod.split(".")[0] in ("addon", "pptbf")
    ]
    assert not bad, "use relative imports inside addon/:\n" + "\n".join(bad)


def test_import_addon_without_bpy(repo_root: Path):
    proc = run_python(
        """
        import sys
        import addon, addon.core
        assert "bpy" not in sys.modules
        print("NO-BPY-OK")
        """,
        cwd=repo_root,
    )
    assert "NO-BPY-OK" in proc.stdout
