# SPDX-License-Identifier: GPL-3.0-or-later
"""register()/unregister() of the extension entry, repeated, in a pristine bpy process."""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import run_python

pytestmark = pytest.mark.blender


def test_register_unregister_cycles(repo_root: Path, tmp_path: Path):
    pkg_parent = tmp_path / "pkgs"
    pkg_parent.mkdir()
    (pkg_parent / "pptbf").symlink_to(repo_root, target_is_directory=True)

    proc = run_python(
        f"""
        import sys
        sys.path.insert(0, {str(pkg_parent)!r})
        import bpy
        bpy.ops.wm.read_factory_settings(use_empty=True)

        import pptbf
        assert pptbf.__file__.startswith({str(pkg_parent)!r}), pptbf.__file__
        for _ in range(3):
            pptbf.register()
            pptbf.unregister()
        from pptbf.addon import blender
        assert blender.__name__ == "pptbf.addon.blender"
        assert "addon" not in sys.modules, "top-level 'addon' imported: use relative imports"

        # Order and roll-back of addon.blender's module list, with stand-in modules.
        calls = []
        class Mod:
            def __init__(self, name, fail=False):
                self.name, self.fail = name, fail
            def register(self):
                if self.fail:
                    raise RuntimeError("boom")
                calls.append("+" + self.name)
            def unregister(self):
                calls.append("-" + self.name)

        real = blender._modules
        blender._modules = [Mod("a"), Mod("b")]
        pptbf.register(); pptbf.unregister()
        assert calls == ["+a", "+b", "-b", "-a"], calls

        calls.clear()
        blender._modules = [Mod("a"), Mod("b", fail=True)]
        try:
            pptbf.register()
        except RuntimeError:
            pass
        else:
            raise AssertionError("register() swallowed the error")
        assert calls == ["+a", "-a"], calls
        pptbf.unregister()  # nothing left registered: no call
        assert calls == ["+a", "-a"], calls
        blender._modules = real

        # The real modules once more after the failures.
        pptbf.register()
        pptbf.unregister()
        print("REGISTER-OK")
        """,
        cwd=tmp_path,
        isolate_blender=tmp_path / "blender_user",
    )
    assert "REGISTER-OK" in proc.stdout
