# SPDX-License-Identifier: GPL-3.0-or-later
"""Every operator, property and socket of the add-on has a tooltip (issue 11), in real bpy.

Walks the classes the add-on registers (operators and their properties, the node's
properties, property groups, preferences, panels' menus), the properties it adds to
Blender's own types (Scene, the node) and the node's interface sockets; fails on any empty
description (enum items included), naming each. Hidden properties (never drawn, e.g. the
file browsers' ``filter_glob``) have no tooltip to show and are skipped.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import result_json as _result, run_python

pytestmark = pytest.mark.blender

TESTS_DIR = Path(__file__).resolve().parent

_CODE = """
import json, sys
sys.path.insert(0, {tests!r})
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
H.enable({repo!r})
prefix = H.MODULE + "."
missing, seen = [], []

def own_props(cls):
    base = next((b for b in cls.__mro__[1:] if hasattr(b, "bl_rna")), None)
    inherited = set(base.bl_rna.properties.keys()) if base is not None else set()
    return [p for p in cls.bl_rna.properties
            if p.identifier not in inherited and p.identifier != "rna_type"]

def check_prop(where, p):
    if p.is_hidden:
        return          # never drawn, so never shown a tooltip (e.g. a file browser's filter_glob)
    seen.append(where + "." + p.identifier)
    if not p.description.strip():
        missing.append(f"{{where}}.{{p.identifier}}: no description")
    if p.type == "ENUM" and not p.is_enum_flag:
        for item in p.enum_items:
            if not item.description.strip():
                missing.append(f"{{where}}.{{p.identifier}} item {{item.identifier}}: no description")

classes = set()
for name, mod in list(sys.modules.items()):
    if not name.startswith(prefix) or ".blender" not in name:
        continue
    for obj in vars(mod).values():
        if isinstance(obj, type) and issubclass(obj, bpy.types.bpy_struct) \\
                and obj.__module__ == name and getattr(obj, "is_registered", False):
            classes.add(obj)
for cls in sorted(classes, key=lambda c: c.__name__):
    if issubclass(cls, bpy.types.Operator):
        desc = getattr(cls, "bl_description", "") or (cls.__doc__ or "")
        seen.append(cls.bl_idname)
        if not desc.strip():
            missing.append(f"operator {{cls.bl_idname}}: no description")
        cat, op = cls.bl_idname.split(".")
        for p in getattr(getattr(bpy.ops, cat), op).get_rna_type().properties:
            if p.identifier != "rna_type":
                check_prop(cls.__name__, p)
        continue
    if issubclass(cls, (bpy.types.Panel, bpy.types.Menu)):
        continue
    for p in own_props(cls):
        check_prop(cls.__name__, p)
for p in bpy.types.Scene.bl_rna.properties:
    if p.identifier.startswith("pptbf"):
        check_prop("Scene", p)

mat = bpy.data.materials.new("m")
if mat.node_tree is None:
    mat.use_nodes = True
node = mat.node_tree.nodes.new(H.NODE)
for item in node.node_tree.interface.items_tree:
    if item.item_type == "SOCKET":
        seen.append(f"socket {{item.in_out}} {{item.name}}")
        if not item.description.strip():
            missing.append(f"node socket {{item.in_out.lower()}} '{{item.name}}': no description")
print("RESULT " + json.dumps(dict(missing=missing, seen=seen, classes=sorted(c.__name__ for c in classes))))
"""


def test_every_tooltip_is_set(repo_root, tmp_path):
    proc = run_python(_CODE.format(tests=str(TESTS_DIR), repo=str(repo_root)), cwd=tmp_path,
                      isolate_blender=tmp_path / "blender_user", timeout=300)
    r = _result(proc)
    # the walk saw what it is meant to check (else it proves nothing)
    for want in ("pptbf.preset_apply", "PPTBF_OT_preset_apply.source", "pptbf.bake",
                 "ShaderNodePPTBFTexture.tileable", "socket INPUT Cell Size",
                 "socket OUTPUT Cell UV"):
        assert want in r["seen"], (want, r["classes"])
    assert any(s.startswith("PPTBFPreferences.") for s in r["seen"]), r["classes"]
    assert not r["missing"], "\n".join(r["missing"])
