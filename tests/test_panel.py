# SPDX-License-Identifier: GPL-3.0-or-later
"""The PPTBF sidebar (addon/blender/panel.py), presets and parameter import / export
(addon/blender/operators/), each scenario in a fresh bpy process with the extension
installed in an isolated user directory (its user presets go there).

Headless limits: the bpy module has no GPU and no event loop, so a panel cannot be
drawn (``wm.call_panel`` / ``popup_menu`` crash without a display) and no icon is
created (``icon_id`` stays 0). The tests check ``poll`` with a real context override
(a screen area switched to a Shader Editor), and the functions ``draw`` calls:
``panel_rows`` (what is shown, in which group), the ``pptbf_ui`` properties (labels,
tooltips, ranges, reading and writing the node) and the thumbnail pixels.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import result_json as _result, run_python

pytestmark = pytest.mark.blender

TESTS_DIR = Path(__file__).resolve().parent


def _run(code: str, tmp_path: Path, repo_root: Path, timeout=600):
    prelude = f"""
import json, os, sys
sys.path.insert(0, {str(TESTS_DIR)!r})
import numpy as np
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import node_helpers as H
REPO = {str(repo_root)!r}
TMP = {str(tmp_path)!r}
H.enable(REPO, preview_resolution=256)
schema = H.sub("addon.core.schema")
pio = H.sub("addon.core.params_io")
P = H.sub("addon.blender.params")
panel = H.sub("addon.blender.panel")
lib = H.sub("addon.blender.preset_library")

def material_with_node(name="Mat"):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:   # Blender < 5.0
        mat.use_nodes = True
    tree = mat.node_tree
    node = tree.nodes.new(H.NODE)
    tree.nodes.active = node
    return mat, node

def op_error(fn, **kw):
    try:
        fn(**kw)
    except RuntimeError as ex:
        return str(ex)
    return None
"""
    return run_python(prelude + code, cwd=tmp_path, isolate_blender=tmp_path / "blender_user",
                      timeout=timeout)


def test_panel_poll_rows_and_properties(repo_root, tmp_path):
    code = """
r = {}
mat, node = material_with_node()
tree = mat.node_tree
other = tree.nodes.new("ShaderNodeTexNoise")
win = bpy.context.window
area = [a for a in win.screen.areas if a.type == 'VIEW_3D'][0]
view3d = [a for a in win.screen.areas if a.type == 'PROPERTIES'][0]
area.ui_type = 'ShaderNodeTree'
space = area.spaces.active
space.node_tree = tree
region = [g for g in area.regions if g.type == 'UI'][0]
PT = bpy.types.PPTBF_PT_node

def poll(a=area, reg=None):
    reg = reg or [g for g in a.regions if g.type in ('UI', 'WINDOW')][0]
    with bpy.context.temp_override(window=win, area=a, region=reg):
        return [PT.poll(bpy.context)] + [getattr(bpy.types, c.bl_idname).poll(bpy.context)
                                        for c in panel.GROUP_PANELS]
tree.nodes.active = node
r["poll_active"] = poll()
with bpy.context.temp_override(window=win, area=area, region=region):
    r["context_node"] = bpy.context.active_node.name
tree.nodes.active = other
r["poll_other"] = poll()
tree.nodes.active = node
r["poll_properties_editor"] = poll(view3d)[0]
geo = bpy.data.node_groups.new("G", "GeometryNodeTree")
area.ui_type = 'GeometryNodeTree'
area.spaces.active.node_tree = geo
r["poll_geometry_editor"] = poll()[0]
area.ui_type = 'ShaderNodeTree'
area.spaces.active.node_tree = tree
r["poll_back"] = poll()[0]
bpy.data.materials.remove(bpy.data.materials.new("unused"))

r["panels"] = {c: [getattr(bpy.types, c).bl_space_type, getattr(bpy.types, c).bl_region_type,
                   getattr(bpy.types, c).bl_category, getattr(bpy.types, c).bl_label,
                   getattr(getattr(bpy.types, c), "bl_parent_id", "")]
               for c in ["PPTBF_PT_node", "PPTBF_PT_bake"] + [g.bl_idname for g in panel.GROUP_PANELS]}
r["group_labels"] = [g.bl_label for g in panel.GROUP_PANELS]
r["groups"] = list(schema.GROUPS)

rows = panel.panel_rows(node)
r["rows"] = [[g, [p.name for p, _l in rs]] for g, rs in rows]
r["all_params"] = [p.name for p in schema.ALL_PARAMS]
r["param_groups"] = {p.name: p.group for p in schema.ALL_PARAMS}
ui = node.pptbf_ui
props = type(ui).bl_rna.properties
r["descriptions"] = {p.name: props[p.name].description for p in schema.ALL_PARAMS}
r["labels"] = {p.name: props[p.name].name for p in schema.ALL_PARAMS}
r["expected_desc"] = {p.name: p.description + (f" (paper: {p.symbol})" if p.symbol else "")
                      for p in schema.ALL_PARAMS}
r["ranges"] = {p.name: [props[p.name].hard_min, props[p.name].hard_max, props[p.name].soft_min,
                        props[p.name].soft_max] for p in schema.ALL_PARAMS if p.kind != "enum"}
r["schema_ranges"] = {p.name: [p.min, p.max, p.soft_min, p.soft_max] for p in schema.ALL_PARAMS
                      if p.kind != "enum"}
r["enum_items"] = {p.name: [(i.identifier, i.value, i.description) for i in props[p.name].enum_items]
                   for p in schema.ALL_PARAMS if p.kind == "enum"}
r["schema_items"] = {p.name: [(c[1], c[0], c[3]) for c in p.choices] for p in schema.ALL_PARAMS
                     if p.kind == "enum"}
r["node_enum_desc"] = {p.name: type(node).bl_rna.properties[p.name].description
                       for p in schema.ALL_PARAMS if p.kind == "enum"}

# the properties read and write the node itself
ui.jittering = 0.125
ui.resolution = 77
ui.threshold = 0.42
ui.window_shape = 'TRIANGULAR'
r["written"] = [node.inputs["Jitter"].default_value, node.inputs["Cell Size"].default_value,
                node.inputs["Coverage"].default_value, node.window_shape]
node.inputs["Aspect Ratio"].default_value = 2.5
node.feature_bombing = 'PRIORITY'
r["read"] = [ui.aspect_ratio, ui.feature_bombing]
r["params_after"] = {k: P.node_params(node)[k] for k in ("jittering", "resolution", "threshold",
                                                        "window_shape", "feature_bombing")}
ui.jittering = 5.0                      # clamped to the hard range, as the socket
r["clamped"] = node.inputs["Jitter"].default_value

# a linked socket is shown as linked
val = tree.nodes.new("ShaderNodeValue")
tree.links.new(val.outputs[0], node.inputs["Jitter"])
r["linked"] = [p.name for g, rs in panel.panel_rows(node) for p, linked in rs if linked]

# thumbnail: value / max and the quantile mask at the node's coverage, from the preview image
H.sub("addon.blender.preview").flush(full=True)
cov = 0.3
node.inputs["Coverage"].default_value = cov
ids = panel.thumbnail_icons(node)
key = node.node_tree.name
pv_v, pv_m = panel._previews[key + "|value"], panel._previews[key + "|mask"]
r["thumb_size"] = [list(pv_v.image_size), list(pv_m.image_size)]
m = np.empty(128 * 128 * 4, np.float32); pv_m.image_pixels_float.foreach_get(m)
v = np.empty(128 * 128 * 4, np.float32); pv_v.image_pixels_float.foreach_get(v)
r["thumb_white"] = float(np.mean(m.reshape(-1, 4)[:, 0] > 0.5))
r["thumb_value_range"] = [float(v.min()), float(v.max())]
raw = H.image_pixels(H.sub("addon.blender.node_tree").inner_image(node.node_tree))[..., 0]
g, mk = panel.thumbnail_arrays(raw, cov)
# (previews hold 8-bit pixels: the value comes back quantised)
r["thumb_equals_function"] = [float(np.abs(g.ravel() - v).max()), bool(np.array_equal(mk.ravel(), m))]
node.inputs["Coverage"].default_value = 0.6
panel.thumbnail_icons(node)
pv_m.image_pixels_float.foreach_get(m)
r["thumb_white_after"] = float(np.mean(m.reshape(-1, 4)[:, 0] > 0.5))

# what draw() names exists: icons, and the Bake panel's settings
import re
src = open(panel.__file__, encoding="utf-8").read()
icons = {i.identifier for i in bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items}
r["unknown_icons"] = sorted(set(re.findall(r"icon='([A-Z_0-9]+)'", src)) - icons)
settings = bpy.context.scene.pptbf_bake
r["unknown_settings"] = sorted(n for n in re.findall(r'prop[(]s, "([a-z_]+)"', src) if not hasattr(settings, n))
r["n_settings_drawn"] = len(re.findall(r'prop[(]s, "([a-z_]+)"', src))
op_props = bpy.ops.pptbf.bake.get_rna_type().properties.keys()
r["settings_not_on_operator"] = sorted(n for n in H.sub("addon.blender.operators.bake").SETTINGS if n not in op_props)
print("RESULT " + json.dumps(r))
"""
    r = _result(_run(code, tmp_path, repo_root))
    n_sub = len(r["groups"])
    assert r["poll_active"] == [True] * (1 + n_sub), r["poll_active"]
    assert r["context_node"] == "PPTBF Texture"
    assert r["poll_other"] == [False] * (1 + n_sub)
    assert r["poll_properties_editor"] is False
    assert r["poll_geometry_editor"] is False
    assert r["poll_back"] is True
    for name, (space, region, cat, _label, _parent) in r["panels"].items():
        assert (space, region, cat) == ("NODE_EDITOR", "UI", "PPTBF"), name
    assert r["panels"]["PPTBF_PT_bake"][4] == "PPTBF_PT_node"
    assert r["group_labels"] == r["groups"]      # sub-panels = the schema groups, in order
    # every parameter exactly once, in its schema group, in schema order
    assert [g for g, _ in r["rows"]] == r["groups"]
    shown = [n for _, names in r["rows"] for n in names]
    assert sorted(shown) == sorted(r["all_params"]) and len(shown) == len(set(shown)) == 29
    for g, names in r["rows"]:
        assert all(r["param_groups"][n] == g for n in names)
        assert names == [n for n in r["all_params"] if r["param_groups"][n] == g]
    assert r["descriptions"] == r["expected_desc"]
    assert "(paper: σ_j)" in r["descriptions"]["window_sigwcell"]
    assert r["labels"]["threshold"] == "Coverage"
    for name, rng in r["ranges"].items():
        assert rng == pytest.approx(r["schema_ranges"][name], rel=1e-6), name
    for name, items in r["enum_items"].items():
        assert [list(i) for i in r["schema_items"][name]] == [list(i) for i in items], name
    assert all(d for d in r["node_enum_desc"].values())
    assert r["written"][0] == pytest.approx(0.125) and r["written"][1] == 77
    assert r["written"][2] == pytest.approx(0.42) and r["written"][3] == "TRIANGULAR"
    assert r["read"] == [pytest.approx(2.5), "PRIORITY"]
    assert r["params_after"] == {"jittering": 0.125, "resolution": 77,
                                 "threshold": pytest.approx(0.42), "window_shape": 2,
                                 "feature_bombing": 3}
    assert r["clamped"] == 1.0
    assert r["linked"] == ["jittering"]
    assert r["thumb_size"] == [[128, 128], [128, 128]]
    assert r["thumb_white"] == pytest.approx(0.3, abs=1 / 128 ** 2)
    assert r["thumb_white_after"] == pytest.approx(0.6, abs=1 / 128 ** 2)
    assert r["thumb_value_range"][0] >= 0.0 and r["thumb_value_range"][1] == 1.0
    assert r["thumb_equals_function"][0] <= 0.5 / 255 + 1e-6 and r["thumb_equals_function"][1]
    assert r["unknown_icons"] == [] and r["unknown_settings"] == []
    assert r["n_settings_drawn"] >= 14 and r["settings_not_on_operator"] == []


def test_preset_save_apply_remove(repo_root, tmp_path):
    code = """
r = {}
mat, node = material_with_node()
r["user_dir"] = lib.user_dir()
r["builtin"] = sorted(p.stem for p in lib.list_presets(lib.BUILTIN))
bpy.ops.pptbf.preset_apply(material="Mat", preset="hexagons")
hexa = pio.read_preset(os.path.join(REPO, "presets", "hexagons.json"))
r["applied_equal"] = P.node_params(node) == hexa
r["menu_label"] = H.sub("addon.blender.operators.presets").last_applied(node)
# a variant saved as a user preset
node.inputs["Jitter"].default_value = 0.375
node.window_shape = 'RECTANGULAR'
saved = P.node_params(node)
bpy.ops.pptbf.preset_add(material="Mat", name="My Hexagons 2", preset_description="test")
r["user"] = [(p.stem, p.name, p.description, os.path.dirname(p.path)) for p in lib.list_presets(lib.USER)]
r["file"] = json.load(open(os.path.join(lib.user_dir(), "my_hexagons_2.json")))["parameters"]
r["saved"] = saved
# back to another preset, then the user one
bpy.ops.pptbf.preset_apply(material="Mat", preset="bricks")
r["bricks_differs"] = P.node_params(node) != saved
bpy.ops.pptbf.preset_apply(material="Mat", source="USER", preset="my_hexagons_2")
r["user_applied_equal"] = P.node_params(node) == saved
# same name again: replaced, not duplicated
bpy.ops.pptbf.preset_add(material="Mat", name="My Hexagons 2")
r["n_user_after_resave"] = len(lib.list_presets(lib.USER))
# errors
r["remove_builtin"] = op_error(bpy.ops.pptbf.preset_remove, preset="bricks")
r["apply_missing"] = op_error(bpy.ops.pptbf.preset_apply, material="Mat", preset="nope")
r["add_bad_name"] = op_error(bpy.ops.pptbf.preset_add, material="Mat", name=" !!! ")
with open(os.path.join(lib.user_dir(), "broken.json"), "w") as f:
    f.write('{"format": "pptbf-preset", "version": 1, "parameters": {"tiling_type": 99}}')
r["broken_listed"] = [(p.stem, bool(p.error)) for p in lib.list_presets(lib.USER)]
before = P.node_params(node)
r["apply_broken"] = op_error(bpy.ops.pptbf.preset_apply, material="Mat", source="USER", preset="broken")
r["unchanged_after_error"] = P.node_params(node) == before
# remove
bpy.ops.pptbf.preset_remove(preset="my_hexagons_2")
bpy.ops.pptbf.preset_remove(preset="broken")
r["user_after_remove"] = [p.stem for p in lib.list_presets(lib.USER)]
r["remove_again"] = op_error(bpy.ops.pptbf.preset_remove, preset="my_hexagons_2")
r["builtin_intact"] = sorted(p.stem for p in lib.list_presets(lib.BUILTIN)) == r["builtin"]
print("RESULT " + json.dumps(r))
"""
    r = _result(_run(code, tmp_path, repo_root))
    user_root = tmp_path / "blender_user" / "extensions"
    assert Path(r["user_dir"]).is_relative_to(user_root), r["user_dir"]   # isolated: the temp dir
    assert r["builtin"] == sorted(p.stem for p in (repo_root / "presets").glob("*.json"))
    assert r["applied_equal"] and r["menu_label"] == "Hexagons"
    assert r["user"] == [["my_hexagons_2", "My Hexagons 2", "test", r["user_dir"]]]
    assert r["file"] == pytest.approx(r["saved"])
    assert r["bricks_differs"] and r["user_applied_equal"]
    assert r["n_user_after_resave"] == 1
    assert "built-in preset" in r["remove_builtin"] and "only user presets" in r["remove_builtin"]
    assert "no built-in preset 'nope'" in r["apply_missing"] and "bricks" in r["apply_missing"]
    assert "needs at least one letter or digit" in r["add_bad_name"]
    assert ["broken", True] in r["broken_listed"]
    assert "broken.json" in r["apply_broken"] and "missing" in r["apply_broken"]
    assert r["unchanged_after_error"]
    assert r["user_after_remove"] == []
    assert "no user preset 'my_hexagons_2'" in r["remove_again"]
    assert r["builtin_intact"]
    assert all(not p.name.startswith(("my_", "broken")) for p in (repo_root / "presets").iterdir())


def test_cli_bakes_a_preset_saved_in_blender(repo_root, tmp_path):
    """A preset saved from the panel (the extension's user folder) is baked by the command
    line without Blender: `bake --preset "Name"` with Blender's user folders (here the
    isolated ones, through Blender's own $BLENDER_USER_EXTENSIONS)."""
    import os
    import subprocess
    import sys
    code = """
mat, node = material_with_node()
bpy.ops.pptbf.preset_apply(material="Mat", preset="hexagons")
node.inputs["Jitter"].default_value = 0.3125
bpy.ops.pptbf.preset_add(material="Mat", name="Studio Hexagons")
print("RESULT " + json.dumps(dict(params=P.node_params(node), dir=lib.user_dir())))
"""
    r = _result(_run(code, tmp_path, repo_root))
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env["BLENDER_USER_EXTENSIONS"] = str(tmp_path / "blender_user" / "extensions")
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.run([sys.executable, "-m", "addon", "bake", "--preset", "Studio Hexagons",
                           "--size", "32", "--outputs", "pptbf", "--out", str(out), "--quiet"],
                          cwd=str(repo_root), env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert [f.name for f in out.iterdir()] == ["studio_hexagons_pptbf.exr"]   # named by the file stem
    assert Path(r["dir"], "studio_hexagons.json").is_file()
    from addon.core import params_io
    assert params_io.read_preset(str(Path(r["dir"], "studio_hexagons.json"))) == \
        pytest.approx(r["params"])


def test_import_export_round_trip_and_errors(repo_root, shared_dir, tmp_path):
    paper = sorted((shared_dir / "reference" / "params").rglob("*.txt"))[7]
    code = f"""
r = {{}}
mat, node = material_with_node()
src = {str(paper)!r}
bpy.ops.pptbf.import_params(filepath=src, material="Mat")
r["import_equal"] = P.node_params(node) == pio.read_paper(src)
out_txt = os.path.join(TMP, "exported.txt")
bpy.ops.pptbf.export_params(filepath=out_txt, material="Mat")
r["export_equal"] = pio.read_paper(out_txt) == P.node_params(node)
r["export_text_equal"] = open(out_txt).read().split() == [pio.format_paper(pio.read_paper(src)[n])
    for n in ["threshold"] + list(schema.FILE_NAMES)]
out_json = os.path.join(TMP, "exported.json")
bpy.ops.pptbf.export_params(filepath=out_json, material="Mat")        # format from the suffix
r["json_equal"] = pio.read_preset(out_json) == P.node_params(node)
bpy.ops.pptbf.export_params(filepath=os.path.join(TMP, "forced"), material="Mat", file_format='JSON')
r["forced_json"] = os.path.isfile(os.path.join(TMP, "forced.json"))
# round trip through a changed node
bpy.ops.pptbf.preset_apply(material="Mat", preset="cells")
r["changed"] = P.node_params(node) != pio.read_paper(src)
bpy.ops.pptbf.import_params(filepath=out_json, material="Mat")
r["json_import_equal"] = P.node_params(node) == pio.read_paper(src)
# a bad file: a readable one-line message, the node unchanged
bad = os.path.join(TMP, "bad.txt")
with open(bad, "w") as f:
    f.write("0.5\\n" + " ".join(["1"] * 27) + "\\n")
before = P.node_params(node)
r["bad"] = op_error(bpy.ops.pptbf.import_params, filepath=bad, material="Mat")
bad2 = os.path.join(TMP, "bad2.txt")
vals = open(src).read().split("\\n")[1].split()
vals[11] = "0"                                            # window_norm outside [1, 3]
with open(bad2, "w") as f:
    f.write("0.5\\n" + " ".join(vals) + "\\n")
r["bad2"] = op_error(bpy.ops.pptbf.import_params, filepath=bad2, material="Mat")
r["missing"] = op_error(bpy.ops.pptbf.import_params, filepath=os.path.join(TMP, "nope.txt"), material="Mat")
r["unchanged"] = P.node_params(node) == before
r["no_node"] = op_error(bpy.ops.pptbf.import_params, filepath=src, material="Nope")
print("RESULT " + json.dumps(r))
"""
    proc = _run(code, tmp_path, repo_root)
    r = _result(proc)
    assert r["import_equal"] and r["export_equal"] and r["export_text_equal"]
    assert r["json_equal"] and r["forced_json"]
    assert r["changed"] and r["json_import_equal"]
    bad = str(tmp_path / "bad.txt")
    # bpy.ops turns the operator's ERROR report into RuntimeError("Error: <message>")
    assert r["bad"].strip() == f"Error: {bad}:2: expected 28 numbers, found 27", r["bad"]
    assert f"bad2.txt:2: field 'window_norm' (#11): value 0.0 outside [1, 3]" in r["bad2"]
    assert "nope.txt: cannot read file: no such file" in r["missing"]
    assert r["unchanged"]
    assert "no material named 'Nope'" in r["no_node"]
    assert "Traceback" not in proc.stderr


def test_enable_disable_removes_the_ui(repo_root, tmp_path):
    code = """
def state():
    return dict(
        classes=sorted(n for n in ("PPTBF_PT_node", "PPTBF_PT_bake", "PPTBF_MT_presets",
                                   "PPTBF_MT_preset_remove") if hasattr(bpy.types, n)),
        ops=sorted(n for n in dir(bpy.ops.pptbf)),
        scene_prop=hasattr(bpy.types.Scene, "pptbf_bake"),
        load_pre=len(bpy.app.handlers.load_pre),
    )
r = {"on": state()}
node_cls = H.sub("addon.blender.node").ShaderNodePPTBFTexture
r["on"]["node_ui"] = "pptbf_ui" in node_cls.bl_rna.properties
r["on"]["previews"] = panel._previews is not None
mat, node = material_with_node()
panel.thumbnail_icons(node)
H.disable()
r["off"] = state()
r["off"]["node_ui"] = hasattr(node_cls, "pptbf_ui")
r["off"]["previews"] = panel._previews is not None
H.enable()
r["again"] = state()
print("RESULT " + json.dumps(r))
"""
    r = _result(_run(code, tmp_path, repo_root))
    assert r["on"]["classes"] == ["PPTBF_MT_preset_remove", "PPTBF_MT_presets", "PPTBF_PT_bake",
                                  "PPTBF_PT_node"]
    assert {"bake", "preset_apply", "preset_add", "preset_remove", "import_params",
            "export_params"} <= set(r["on"]["ops"])
    assert r["on"]["scene_prop"] and r["on"]["node_ui"] and r["on"]["previews"]
    off = r["off"]
    assert off["classes"] == [] and not off["scene_prop"] and not off["node_ui"]
    assert not off["previews"] and off["load_pre"] == r["on"]["load_pre"] - 1
    assert off["ops"] == []
    assert r["again"] == {k: v for k, v in r["on"].items() if k in r["again"]}
