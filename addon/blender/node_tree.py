# SPDX-License-Identifier: GPL-3.0-or-later
"""The node groups behind the "PPTBF Texture" node (see docs/node.md).

* ``.PPTBF OSL`` — one per .blend, shared by every PPTBF node: a Script node in INTERNAL
  mode running the Text ``.pptbf.osl`` (``osl/pptbf.osl`` with every ``#include`` inlined,
  so the file needs nothing outside itself), compiled once per file (the bytecode is
  stored in the node and saved with the file). Its ``OSLActive`` output defaults to 0:
  where the Script node does not run (EEVEE, Cycles SVM) its links are dropped (5.x) or
  its own output defaults are read (4.x; set to 0 after compiling), and the group
  output reads 0.
* ``.PPTBF Texture`` — one per node (the node's ``node_tree``): the sockets generated from
  the schema, the shared OSL group, the two fallback images ("Preview", bilinear by four
  Closest lookups: pptbf and the smooth per-pixel channels; "Cells", Closest: the per-cell
  channels), the fallback
  mixes, the equalisation curve (sum of clamped ramps, three per vector Map Range node)
  and the mask; Tileable (``apply_tileable``) sets the OSL group node's periodic inputs.
"""

from __future__ import annotations

import hashlib
import os
import re

import bpy

import numpy as np

from ..core import equalize, periodic, schema
from . import osl_bake

__all__ = [
    "shader_source", "ensure_osl_group", "build_inner_group", "set_enum_inputs",
    "set_vector_linked", "set_curve", "inner_image", "set_inner_image", "set_preview_size",
    "inner_cells_image",
    "set_inner_cells_image", "fallback_images", "new_fallback_image", "apply_tileable",
    "tileable_params", "moved_text", "linked_params", "linked_warning", "upgrade_osl_groups",
    "upgrade_inner_groups", "SOCKET_PARAMS", "ENUM_PARAMS", "OUTPUTS", "OSL_GROUP_NAME",
    "INNER_GROUP_NAME", "TEXT_NAME", "N_RAMP_NODES", "PERIOD_INPUTS",
]

OSL_GROUP_NAME = ".PPTBF OSL"
INNER_GROUP_NAME = ".PPTBF Texture"
TEXT_NAME = ".pptbf.osl"
TAG = "pptbf"                    # custom property on our datablocks: their role
SOURCE_HASH = "pptbf_source_hash"

DOMAIN_SCALE = 400.0             # the project's uv domain: zoom = 400 / resolution
SHIFT = (10.0, 10.0)

# Parameters shown as sockets (float and int kinds, file order), then the threshold.
SOCKET_PARAMS = tuple(p for p in schema.PARAMS if p.kind in ("float", "int")) + (schema.THRESHOLD,)
# Parameters shown as dropdowns in the node body.
ENUM_PARAMS = tuple(p for p in schema.PARAMS if p.kind == "enum")
# The node's outputs, in this order: (name, socket type, tooltip).
OUTPUTS = (
    ("PPTBF", "NodeSocketFloat", "Raw PPTBF value"),
    ("Equalized", "NodeSocketFloat",
     "Rank of the value in this structure's value distribution (0..1)"),
    ("Mask", "NodeSocketFloat",
     "1 inside the structure at the given Coverage (white fraction = Coverage)"),
    ("Random", "NodeSocketFloat", "Random value per cell of the point process (0..1)"),
    ("Cell ID", "NodeSocketFloat",
     "A stable integer per cell (as a float), the same in every engine; changes exactly "
     "where Random does"),
    ("Cell Position", "NodeSocketVector",
     "The cell's point in the Vector input's space (UV when unlinked; z = 0): feed a "
     "texture with it for one colour per cell"),
    ("Cell UV", "NodeSocketVector",
     "The shading point in the cell's own frame (rotation and aspect of the tiling; z = 0): "
     "(0.5, 0.5) at the cell's point, a unit square covers the cell"),
    ("Edge Distance", "NodeSocketFloat",
     "Distance to the cell's boundary (0 on it), in Cell UV units"),
)
# Which script output and which fallback channel feeds each per-node output
# (contract: "Preview" RGBA = pptbf, cell_uv_x, cell_uv_y, edge_distance; "Cells" RGBA =
# random, cell_id, cell_position_x, cell_position_y).
PREVIEW_NODE, CELLS_NODE = "Preview", "Cells"
_OSL_OF = {"PPTBF": "PPTBF", "Random": "Random", "Cell ID": "CellID",
           "Cell Position": "CellPosition", "Cell UV": "CellUV", "Edge Distance": "EdgeDistance"}
N_SEGMENTS = equalize.MAX_POINTS - 1
N_RAMP_NODES = -(-N_SEGMENTS // 3)

# Panels of the node, in this order (schema groups); Coverage stays on top with Vector.
_PANELS = (schema.G_PP, schema.G_WIN, schema.G_FEAT, schema.G_TRANS)

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')


# --- the shader source ----------------------------------------------------------------------

def shader_source(osl_dir: str | None = None) -> str:
    """``pptbf.osl`` with every ``#include "..."`` replaced by the file (each file once)."""
    folder = osl_bake.OSL_DIR if osl_dir is None else os.fspath(osl_dir)
    seen = set()

    def inline(name, depth):
        if depth > 16:
            raise RuntimeError(f"#include nesting too deep at {name}")
        path = os.path.join(folder, name)
        with open(path, encoding="utf-8") as f:
            text = f.read()
        out = []
        for line in text.splitlines(keepends=True):
            m = _INCLUDE.match(line)
            if not m:
                out.append(line)
                continue
            inc = m.group(1)
            key = os.path.normpath(inc)
            if key in seen:
                out.append(f"// (#include \"{inc}\": already inlined)\n")
                continue
            seen.add(key)
            out.append(f"// ---- begin #include \"{inc}\"\n")
            body = inline(inc, depth + 1)
            out.append(body if body.endswith("\n") else body + "\n")
            out.append(f"// ---- end #include \"{inc}\"\n")
        return "".join(out)

    seen.add(osl_bake.SHADER_FILE)
    return inline(osl_bake.SHADER_FILE, 0)


def _source_hash(src: str) -> str:
    return hashlib.sha1(src.encode("utf-8")).hexdigest()


_source_cache = {}


def _current_source():
    try:
        st = tuple(os.stat(os.path.join(osl_bake.OSL_DIR, n)).st_mtime_ns
                   for n in sorted(os.listdir(osl_bake.OSL_DIR)) if n.endswith((".osl", ".h")))
    except OSError:
        st = None
    cached = _source_cache.get("key")
    if cached is not None and cached == st:
        return _source_cache["src"], _source_cache["hash"]
    src = shader_source()
    _source_cache.update(key=st, src=src, hash=_source_hash(src))
    return src, _source_cache["hash"]


def _compile(script_node) -> bool:
    """Compile the INTERNAL script node with Cycles' OSL compiler; False when unavailable."""
    try:
        osl_bake._expose()
        import cycles.osl  # noqa: F401  (needs the bundled oslquery / OpenImageIO)
    except Exception as ex:   # Cycles disabled or OSL not built in: the fallback renders
        print(f"PPTBF: OSL compiler unavailable ({ex}); the node renders its preview image")
        return False
    messages = []
    ok = cycles.osl.update_script_node(script_node, lambda kind, msg: messages.append((kind, msg)))
    errors = [m for k, m in messages if "ERROR" in k]
    if errors or not ok:
        print("PPTBF: OSL compilation failed: " + "; ".join(errors or ["see the console"]))
        return False
    return True


# --- the shared OSL group -------------------------------------------------------------------

def _new_socket(tree, name, in_out, socket_type, description="", parent=None):
    if parent is None:
        return tree.interface.new_socket(name, description=description, in_out=in_out,
                                         socket_type=socket_type)
    return tree.interface.new_socket(name, description=description, in_out=in_out,
                                     socket_type=socket_type, parent=parent)


# Periodic-mode inputs of the script (osl_bake.period_inputs; 0 = not periodic).
PERIOD_INPUTS = ("period_x", "period_y", "period_ox", "period_oy") + tuple(
    f"noise_{k}{m}" for m in range(4) for k in ("l", "ox", "oy"))
# Script outputs the shared group passes on: name -> socket type (OSLActive last).
OSL_OUTPUTS = (("PPTBF", "NodeSocketFloat"), ("Random", "NodeSocketFloat"),
               ("CellID", "NodeSocketFloat"), ("CellPosition", "NodeSocketVector"),
               ("CellUV", "NodeSocketVector"), ("EdgeDistance", "NodeSocketFloat"),
               ("OSLActive", "NodeSocketFloat"))


def _interface_sockets(tree, in_out):
    return {i.name: i for i in tree.interface.items_tree
            if i.item_type == 'SOCKET' and i.in_out == in_out}


def _osl_interface(tree) -> bool:
    """Vector, the 28 file parameters (schema names), domain_scale, shift, the period ints
    -> the script's outputs. Adds what is missing (groups of older versions); whether
    anything was added."""
    have_in, have_out = _interface_sockets(tree, "INPUT"), _interface_sockets(tree, "OUTPUT")
    added = False

    def add_in(name, stype, value):
        nonlocal added
        if name in have_in:
            return None
        it = _new_socket(tree, name, "INPUT", stype)
        if value is not None:
            it.default_value = value
        added = True
        return it

    it = add_in("Vector", "NodeSocketVector", None)
    if it is not None:
        it.hide_value = True
    for p in schema.PARAMS:
        add_in(p.name, "NodeSocketInt" if p.is_integer else "NodeSocketFloat",
               int(p.default) if p.is_integer else float(p.default))
    for name, value in (("domain_scale", DOMAIN_SCALE), ("shift_x", SHIFT[0]),
                        ("shift_y", SHIFT[1])):
        add_in(name, "NodeSocketFloat", value)
    for name in PERIOD_INPUTS:
        add_in(name, "NodeSocketInt", 0)
    for name, stype in OSL_OUTPUTS:
        if name in have_out:
            continue
        it = _new_socket(tree, name, "OUTPUT", stype)
        # what the group gives where the script does not run
        it.default_value = (0.0, 0.0, 0.0) if stype == "NodeSocketVector" else 0.0
        added = True
    if added:      # OSLActive stays the last output (groups of older versions: appended)
        items = list(tree.interface.items_tree)
        act = _interface_sockets(tree, "OUTPUT").get("OSLActive")
        if act is not None and items.index(act) != len(items) - 1:
            tree.interface.move(act, len(items))
    return added


def _wire_osl_group(tree, script):
    links = tree.links
    for link in list(links):
        links.remove(link)
    gi = tree.nodes["Group Input"]
    go = tree.nodes["Group Output"]
    for sock in gi.outputs:
        if sock.name and sock.name in script.inputs:
            links.new(sock, script.inputs[sock.name])
    for sock in go.inputs:
        if sock.name and sock.name in script.outputs:
            links.new(script.outputs[sock.name], sock)


def _osl_groups():
    return [g for g in bpy.data.node_groups if g.get(TAG) == "osl" and g.library is None]


def ensure_osl_group():
    """The file's shared OSL group, created (and compiled) if missing, recompiled when the
    installed shader source differs from the one it holds."""
    src, h = _current_source()
    groups = _osl_groups()
    for g in groups:
        if g.get(SOURCE_HASH) == h:
            if _osl_interface(g):          # a group of an older version: new sockets
                script = g.nodes.get("PPTBF Script")
                if script is not None:
                    _wire_osl_group(g, script)
            return g
    if groups:
        tree = groups[0]
        _osl_interface(tree)
    else:
        tree = bpy.data.node_groups.new(OSL_GROUP_NAME, "ShaderNodeTree")
        tree[TAG] = "osl"
        _osl_interface(tree)
    _update_osl_group(tree, src, h)
    return tree


def _update_osl_group(tree, src, h):
    """(Re)build the Script node of a shared OSL group with the source ``src``."""
    # Before the Script node is touched: setting its mode / text makes Blender call the
    # render engine's ``update_script_node`` (Cycles imports ``oslquery`` there), which
    # needs the bundled modules on sys.path (bpy as a module, 4.2 .. 5.x).
    osl_bake._expose()
    nodes = tree.nodes
    if "Group Input" not in nodes:
        nodes.new("NodeGroupInput").location = (-400, 0)
    if "Group Output" not in nodes:
        nodes.new("NodeGroupOutput").location = (400, 0)
    script = nodes.get("PPTBF Script")
    if script is None:
        script = nodes.new("ShaderNodeScript")
        script.name = "PPTBF Script"
    text = script.script
    if text is None:
        text = bpy.data.texts.new(TEXT_NAME)
        text.use_fake_user = False      # texts get one by default: let it go with the group
        text[TAG] = "osl"
    if text.as_string() != src:
        text.from_string(src)
    # (the text holds the source before the node gets it: assigning it may compile it)
    if script.script != text:
        script.script = text
    if script.mode != 'INTERNAL':
        script.mode = 'INTERNAL'
    _compile(script)
    _zero_script_outputs(script)
    _wire_osl_group(tree, script)
    tree[SOURCE_HASH] = h


def _zero_script_outputs(script):
    """Output sockets of the Script node default to 0 (the compiler gives them the
    shader's defaults, OSLActive = 1). Where the script does not run, Blender 4.x
    (EEVEE, Cycles SVM) reads these values instead of dropping the links: with
    OSLActive = 1 the fallback mixes would pick the (then 0) script outputs, not the
    preview image, and the node would render black."""
    for sock in script.outputs:
        if not hasattr(sock, "default_value"):
            continue
        if isinstance(sock.default_value, float):
            if sock.default_value != 0.0:
                sock.default_value = 0.0
        elif any(x != 0.0 for x in sock.default_value):
            sock.default_value = (0.0,) * len(sock.default_value)


def collect_garbage():
    """Remove the shared OSL groups and Texts nobody uses (Texts are never purged)."""
    for g in _osl_groups():
        if g.users == 0:
            bpy.data.node_groups.remove(g)
    for t in list(bpy.data.texts):
        if t.get(TAG) == "osl" and t.library is None and t.users == 0:
            bpy.data.texts.remove(t)


def upgrade_osl_groups():
    """File load: recompile the shared OSL groups whose source is not the installed one,
    add the sockets of newer versions, and upgrade the inner groups (``upgrade_inner_groups``)."""
    groups = _osl_groups()
    if groups:
        src, h = _current_source()
        for g in groups:
            added = _osl_interface(g)
            if g.get(SOURCE_HASH) != h:
                _update_osl_group(g, src, h)
                continue
            script = g.nodes.get("PPTBF Script")
            if script is not None:
                _zero_script_outputs(script)     # files saved before outputs defaulted to 0
                if added:
                    _wire_osl_group(g, script)
    upgrade_inner_groups()


# --- the per-node group ---------------------------------------------------------------------

def _float_subtype(p):
    return "FACTOR" if (p.kind == "float" and p.min == 0.0 and p.max == 1.0) else None


def param_tooltip(p) -> str:
    """A parameter's tooltip: the schema description and the paper's symbol."""
    return p.description + (f" (paper: {p.symbol})" if p.symbol else "")


def _inner_interface(tree):
    it = _new_socket(tree, "Vector", "INPUT", "NodeSocketVector",
                     "Texture coordinate (unlinked: the object's UV map, the pattern's domain)")
    it.hide_value = True
    panels = {}
    for group in _PANELS:
        panels[group] = tree.interface.new_panel(group, default_closed=True)
    for p in SOCKET_PARAMS:
        desc = param_tooltip(p)
        parent = panels.get(p.group)
        stype = "NodeSocketInt" if p.kind == "int" else "NodeSocketFloat"
        it = _new_socket(tree, p.label, "INPUT", stype, desc, parent)
        sub = _float_subtype(p)
        if sub and hasattr(it, "subtype"):
            try:
                it.subtype = sub
            except TypeError:
                pass
        if p.kind == "int":
            it.min_value, it.max_value = int(p.min), int(p.max)
            it.default_value = int(p.default)
        else:
            it.min_value, it.max_value = float(p.min), float(p.max)
            it.default_value = float(p.default)
    # Coverage first after Vector (the panels follow).
    cov = next(i for i in tree.interface.items_tree
               if i.item_type == 'SOCKET' and i.in_out == 'INPUT' and i.name == schema.THRESHOLD.label)
    tree.interface.move(cov, 1)
    _inner_outputs(tree)


def _inner_outputs(tree) -> bool:
    """The node's outputs (OUTPUTS), those missing appended in order; tooltips kept current."""
    have = _interface_sockets(tree, "OUTPUT")
    added = False
    for name, stype, desc in OUTPUTS:
        it = have.get(name)
        if it is None:
            it = _new_socket(tree, name, "OUTPUT", stype, desc)
            it.default_value = (0.0, 0.0, 0.0) if stype == "NodeSocketVector" else 0.0
            added = True
        elif it.description != desc:
            it.description = desc
    return added


def _upgrade_inner_interface(tree) -> bool:
    """Groups saved by older versions: the "Resolution" socket is now "Cell Size" (same
    socket, so values and links stay), tooltips current, the per-cell outputs added."""
    changed = False
    have = _interface_sockets(tree, "INPUT")
    for p in SOCKET_PARAMS:
        it = have.get(p.label)
        if it is None and p.name == "resolution":
            it = have.get("Resolution")
            if it is not None:
                it.name = p.label
                changed = True
        if it is not None and it.description != param_tooltip(p):
            it.description = param_tooltip(p)
    return _inner_outputs(tree) or changed


def _sock(sockets, identifier):
    """The socket with this identifier (``sockets[...]`` looks names up)."""
    for s in sockets:
        if s.identifier == identifier:
            return s
    raise KeyError(identifier)


def _node(tree, idname, name, location, label=None):
    n = tree.nodes.new(idname)
    n.name = name
    if label:
        n.label = label
    n.location = location
    return n


IMAGE_ROLES = ("preview", "cells")      # TAG of the fallback images (node.free removes them)


def new_fallback_image(name, size=128, role="preview"):
    """A float fallback image as the contract wants it (Non-Color, channel-packed, full
    float on the GPU), tagged so that the node's free() removes it."""
    img = bpy.data.images.new(name, size, size, alpha=True, float_buffer=True)
    img[TAG] = role
    img.colorspace_settings.name = 'Non-Color'
    img.alpha_mode = 'CHANNEL_PACKED'
    if hasattr(img, "use_half_precision"):
        img.use_half_precision = False   # full float on the GPU: ids and positions stay exact
    return img


def _new_cells_image(size):
    """An all-zero Cells image, packed (the file carries it until the preview fills it)."""
    img = new_fallback_image(".PPTBF Cells", size, "cells")
    img.pixels.foreach_set([0.0] * (size * size * 4))
    img.update()
    img.pack()
    return img


def build_inner_group(image, cells_image=None):
    """A new ``.PPTBF Texture`` group using the shared OSL group, ``image`` (the "Preview"
    fallback) and ``cells_image`` (the "Cells" fallback; None: a new, empty one)."""
    osl = ensure_osl_group()
    tree = bpy.data.node_groups.new(INNER_GROUP_NAME, "ShaderNodeTree")
    tree[TAG] = "inner"
    _inner_interface(tree)
    nodes, links = tree.nodes, tree.links
    gi = _node(tree, "NodeGroupInput", "Group Input", (-900, 0))
    go = _node(tree, "NodeGroupOutput", "Group Output", (1700, 0))
    _node(tree, "ShaderNodeTexCoord", "UV", (-900, 400))

    og = _node(tree, "ShaderNodeGroup", "PPTBF OSL", (-500, 0), "PPTBF (OSL)")
    og.node_tree = osl
    ensure_param_nodes(tree)
    og.inputs["domain_scale"].default_value = DOMAIN_SCALE
    og.inputs["shift_x"].default_value = SHIFT[0]
    og.inputs["shift_y"].default_value = SHIFT[1]

    img = _node(tree, "ShaderNodeTexImage", PREVIEW_NODE, (-500, 500), "Preview (fallback)")
    img.image = image
    img.extension = 'REPEAT'
    _ensure_fallback(tree, cells_image)
    raw = nodes["Mix PPTBF"]

    # Equalisation: E(x) = sum of clamped ramps, 3 per vector Map Range.
    comb = _node(tree, "ShaderNodeCombineXYZ", "Curve Input", (250, 200))
    for c in range(3):
        links.new(_sock(raw.outputs, "Result_Float"), comb.inputs[c])
    acc = None
    for k in range(N_RAMP_NODES):
        mr = _node(tree, "ShaderNodeMapRange", f"Ramp {k:02d}", (450 + 40 * k, 200 - 120 * k))
        mr.data_type = 'FLOAT_VECTOR'
        mr.interpolation_type = 'LINEAR'
        mr.clamp = True
        _sock(mr.inputs, "From_Min_FLOAT3").default_value = (0.0, 0.0, 0.0)
        _sock(mr.inputs, "From_Max_FLOAT3").default_value = (1.0, 1.0, 1.0)
        _sock(mr.inputs, "To_Min_FLOAT3").default_value = (0.0, 0.0, 0.0)
        _sock(mr.inputs, "To_Max_FLOAT3").default_value = (0.0, 0.0, 0.0)
        mr.hide = True
        links.new(comb.outputs[0], _sock(mr.inputs, "Vector"))
        # EEVEE ignores the clamp of a vector Map Range: clamp to [0, dy] explicitly
        lo = _node(tree, "ShaderNodeVectorMath", f"Ramp Max {k:02d}", (450 + 40 * k, 160 - 120 * k))
        lo.operation = 'MAXIMUM'
        lo.inputs[1].default_value = (0.0, 0.0, 0.0)
        lo.hide = True
        links.new(_sock(mr.outputs, "Vector"), lo.inputs[0])
        hi = _node(tree, "ShaderNodeVectorMath", f"Ramp Min {k:02d}", (450 + 40 * k, 120 - 120 * k))
        hi.operation = 'MINIMUM'
        hi.inputs[1].default_value = (0.0, 0.0, 0.0)
        hi.hide = True
        links.new(lo.outputs["Vector"], hi.inputs[0])
        ramp = hi.outputs["Vector"]
        if acc is None:
            acc = ramp
        else:
            add = _node(tree, "ShaderNodeVectorMath", f"Ramp Sum {k:02d}",
                        (650 + 40 * k, 200 - 120 * k))
            add.operation = 'ADD'
            add.hide = True
            links.new(acc, add.inputs[0])
            links.new(ramp, add.inputs[1])
            acc = add.outputs["Vector"]
    dot = _node(tree, "ShaderNodeVectorMath", "Curve Sum", (1300, 100))
    dot.operation = 'DOT_PRODUCT'
    dot.inputs[1].default_value = (1.0, 1.0, 1.0)
    links.new(acc, dot.inputs[0])
    links.new(dot.outputs["Value"], go.inputs["Equalized"])

    one_minus = _node(tree, "ShaderNodeMath", "One Minus Coverage", (1300, -150))
    one_minus.operation = 'SUBTRACT'
    one_minus.use_clamp = False
    one_minus.inputs[0].default_value = 1.0
    links.new(gi.outputs[schema.THRESHOLD.label], one_minus.inputs[1])
    gt = _node(tree, "ShaderNodeMath", "Mask", (1500, -100))
    gt.operation = 'GREATER_THAN'
    links.new(dot.outputs["Value"], gt.inputs[0])
    links.new(one_minus.outputs[0], gt.inputs[1])
    links.new(gt.outputs[0], go.inputs["Mask"])

    set_vector_linked(tree, False)
    return tree


# nodes of older versions' groups that nothing reads any more
_OBSOLETE_NODES = ("Preview Channels", "Preview Bilinear", "Preview Bilinear Row 0",
                   "Preview Bilinear Row 1")


def _remove_nodes(tree, names) -> bool:
    """Remove the nodes called ``names`` that ``tree`` has; whether there were any."""
    found = [tree.nodes[n] for n in names if n in tree.nodes]
    for n in found:
        tree.nodes.remove(n)
    return bool(found)


def _mix(tree, name, location, kind):
    m = _node(tree, "ShaderNodeMix", name, location)
    m.data_type = kind
    if kind == 'VECTOR':
        m.factor_mode = 'UNIFORM'
    m.clamp_factor = True
    _sock(m.inputs, "Factor_Float").default_value = 0.0
    return m


def _ensure_fallback(tree, cells_image=None) -> bool:
    """The "Cells" image (Closest: per-cell values never blended across cell borders) and
    one mix per output: script output where OSL runs (OSLActive = 1), else the fallback
    images' channels (see OUTPUTS). Creates what is missing (groups of older versions have
    one image and two mixes), relinks what differs; whether anything changed."""
    nodes, links = tree.nodes, tree.links
    og, go, prev = nodes.get("PPTBF OSL"), nodes.get("Group Output"), nodes.get(PREVIEW_NODE)
    if og is None or go is None or prev is None:
        return False
    vec = _vector_source(tree)
    changed = False
    cells = nodes.get(CELLS_NODE)
    if cells is None:
        cells = _node(tree, "ShaderNodeTexImage", CELLS_NODE, (-500, 850), "Cells (fallback)")
        size = prev.image.size[0] if prev.image is not None and prev.image.size[0] else 128
        cells.image = cells_image if cells_image is not None else _new_cells_image(size)
        cells.extension = 'REPEAT'
        if vec is not None:
            links.new(vec, cells.inputs["Vector"])
        changed = True
    if cells.interpolation != 'Closest':
        cells.interpolation = 'Closest'
    csep = nodes.get("Cells Channels")
    if csep is None:
        csep = _node(tree, "ShaderNodeSeparateColor", "Cells Channels", (-200, 850))
        changed = True
    changed |= _relink(links, cells.outputs["Color"], csep.inputs[0])
    own = (csep.outputs[2], cells.outputs["Alpha"])      # the point's Cell Position
    pptbf, alpha, cell_color, bil_changed = _ensure_bilinear(tree, vec, cells, own)
    changed |= bil_changed | _remove_nodes(tree, _OBSOLETE_NODES)
    usep = nodes.get(CELL_UV_SEP)
    if usep is None:
        usep = _node(tree, "ShaderNodeSeparateColor", CELL_UV_SEP, (-200, 700))
        usep.hide = True
        changed = True
    changed |= _relink(links, cell_color, usep.inputs[0])
    vec2 = {}
    for name, x, y, loc in (("Cell Position", csep.outputs[2], cells.outputs["Alpha"], 950),
                            ("Cell UV", usep.outputs[1], usep.outputs[2], 650)):
        comb = nodes.get(name + " Channels")
        if comb is None:
            comb = _node(tree, "ShaderNodeCombineXYZ", name + " Channels", (-50, loc))
            comb.inputs[2].default_value = 0.0
            comb.hide = True
            changed = True
        changed |= _relink(links, x, comb.inputs[0])
        changed |= _relink(links, y, comb.inputs[1])
        vec2[name] = comb.outputs[0]
    fallback = {"PPTBF": pptbf, "Random": csep.outputs[0], "Cell ID": csep.outputs[1],
                "Cell Position": vec2["Cell Position"], "Cell UV": vec2["Cell UV"],
                "Edge Distance": alpha}
    for k, (name, stype, _desc) in enumerate(o for o in OUTPUTS if o[0] in _OSL_OF):
        kind = 'VECTOR' if stype == "NodeSocketVector" else 'FLOAT'
        suffix = "Vector" if kind == 'VECTOR' else "Float"
        m = nodes.get("Mix " + name)
        if m is None:
            m = _mix(tree, "Mix " + name, (0, 200 - 200 * k), kind)
            changed = True
        changed |= _relink(links, og.outputs["OSLActive"], _sock(m.inputs, "Factor_Float"))
        changed |= _relink(links, fallback[name], _sock(m.inputs, "A_" + suffix))
        src = og.outputs.get(_OSL_OF[name])
        if src is not None:
            changed |= _relink(links, src, _sock(m.inputs, "B_" + suffix))
        dst = go.inputs.get(name)
        if dst is not None:
            changed |= _relink(links, _sock(m.outputs, "Result_" + suffix), dst)
    return changed


# The Preview image is filtered here, not by the engine: four Closest lookups at the texel
# centres around the point, weighted by its fractions -- exactly Cycles' bilinear. EEVEE
# samples a Linear image through mipmaps (a minified preview is averaged, where Cycles
# point-samples); its Closest lookups have none, so every non-OSL engine shows the same.
#   t = Vector * S - 0.5, f = t - floor(t); tap (dx, dy) at (floor(t) + (dx, dy) + 0.5) / S
#   Color = mix(mix(c00, c10, f.x), mix(c01, c11, f.x), f.y); the same for Alpha
# Cell UV (G, B) is per cell: it jumps at every cell border, so its filter keeps only the
# taps of the point's own cell (the Cells image, Closest, at the same texel centres, Cell
# Position == the point's Cells lookup): sum(w_k c_k) / sum(w_k) over them (the nearest
# texel if none is). Edge distance is continuous across borders (0 at a border): bilinear.
# PPTBF is continuous at cell borders (the windows) but may jump *inside* a cell: priority
# bombing cuts each kernel at d = 1, where it is still e^-1, and the indicator window is
# a step. A bilinear blend smears each jump over a texel (pebbles at 1024²: 0.974 of the
# pixels within 2 %, numpy model), so its filter keeps only the taps within J ("Preview
# Jump", 5 % of the image's largest PPTBF) of the nearest texel, the point's side of a
# jump (0.990; 0.995 at 2048², Auto's size for such patterns). For the other patterns J
# is unlimited (the bilinear): a steep continuous slope must keep all four taps.
# S ("Preview Size") is the image's size, set with it (``set_preview_size``).
PREVIEW_SIZE_NODE, TEXEL_NODE = "Preview Size", "Preview Texel"
NEAREST_NODE = "Preview Nearest"     # Closest at the point: used where no tap is kept
JUMP_NODE, PPTBF_MIX = "Preview Jump", "Preview PPTBF"
JUMP_FRACTION = 0.05                 # J / the Preview's largest PPTBF
NO_JUMP = 1.0e30                     # J of a pattern without jumps: every tap is kept
CELL_UV_MIX, CELL_UV_SEP = "Preview Cell UV", "Preview Cell UV Channels"
_TAPS = ((0, 0), (1, 0), (0, 1), (1, 1))


def _tap_name(dx, dy):
    return PREVIEW_NODE if (dx, dy) == (0, 0) else f"{PREVIEW_NODE} {dx}{dy}"


def _cells_tap_name(dx, dy):
    return f"{CELLS_NODE} {dx}{dy}"


def _vector_source(tree):
    """The socket feeding the pattern its Vector (the UV or the group's Vector), or None."""
    for dst in _vector_inputs(tree):
        if dst.links:
            return dst.links[0].from_socket
    return None


def _get_or_new(tree, idname, name, location, setup=None):
    """(node named ``name``, whether it was created); ``setup`` configures a new one."""
    n = tree.nodes.get(name)
    if n is not None:
        return n, False
    n = _node(tree, idname, name, location)
    n.hide = True
    if setup is not None:
        setup(n)
    return n, True


def _operation(op, b=None, c=None):
    """Set-up of a new Math / Vector Math node: ``op``, inputs 1 and 2 preset if given."""
    def setup(n):
        n.operation = op
        for i, v in ((1, b), (2, c)):
            if v is not None:
                n.inputs[i].default_value = v
    return setup


def _lerp(kind):
    def setup(n):
        n.data_type = kind
        if kind == 'VECTOR':
            n.factor_mode = 'UNIFORM'
        n.clamp_factor = False
    return setup


class _Wiring:
    """Get-or-create nodes near the Preview node and relink sockets, noting any change."""

    def __init__(self, tree):
        self.tree, self.changed = tree, False
        self.x0, self.y0 = tree.nodes[PREVIEW_NODE].location

    def get(self, idname, name, dx, dy, setup=None):
        n, new = _get_or_new(self.tree, idname, name, (self.x0 + dx, self.y0 + dy), setup)
        self.changed |= new
        return n

    def link(self, src, dst):
        self.changed |= _relink(self.tree.links, src, dst)


def _ensure_bilinear(tree, vec, cells, own):
    """Create / wire the bilinear filter of the Preview image and its cell-aware twin for
    Cell UV (above); ``vec`` the Vector source (None: left to ``set_vector_linked``),
    ``cells`` the Cells node and ``own`` its Cell Position (x, y sockets: the shading
    point's cell).
    (PPTBF, Alpha, cell-aware Color, changed)."""
    w = _Wiring(tree)
    prev = tree.nodes[PREVIEW_NODE]
    size = w.get("ShaderNodeValue", PREVIEW_SIZE_NODE, -800, 150)
    if prev.image is not None:      # groups of older versions: their image's size
        set_preview_size(tree, prev.image.size[0])
    texel = w.get("ShaderNodeVectorMath", TEXEL_NODE, -600, 150,
                  _operation('MULTIPLY_ADD', None, (-0.5, -0.5, -0.5)))
    near = w.get("ShaderNodeTexImage", NEAREST_NODE, 0, -400)
    for dst in (texel.inputs[0], near.inputs["Vector"]):
        if vec is not None and not dst.links:
            w.link(vec, dst)
    w.link(size.outputs[0], texel.inputs[1])
    flo = w.get("ShaderNodeVectorMath", "Preview Floor", -600, 110, _operation('FLOOR'))
    w.link(texel.outputs[0], flo.inputs[0])
    frac = w.get("ShaderNodeVectorMath", "Preview Fraction", -600, 70, _operation('SUBTRACT'))
    w.link(texel.outputs[0], frac.inputs[0])
    w.link(flo.outputs[0], frac.inputs[1])
    weights = w.get("ShaderNodeSeparateXYZ", "Preview Weights", -400, 70)
    w.link(frac.outputs[0], weights.inputs[0])
    _closest(near, prev.image)
    taps = {tap: _bilinear_tap(w, tap, k, flo, size) for k, tap in enumerate(_TAPS)}
    alpha = _bilinear_alpha(w, taps, weights)
    kept = {tap: _kept_weight(w, tap, k, weights, cells, own) for k, tap in enumerate(_TAPS)}
    pptbf = _pptbf_mix(w, taps, weights, near)
    return pptbf, alpha, _cell_weighted_mix(w, taps, kept, near), w.changed


def _bilinear_alpha(w, taps, weights):
    """mix(mix(a00, a10, f.x), mix(a01, a11, f.x), f.y) of the taps' Alpha (edge
    distance); its output socket."""
    rows = []
    for dy in (0, 1):
        m = w.get("ShaderNodeMix", f"Preview Alpha Row {dy}", 250, -120 + 40 * dy,
                  _lerp('FLOAT'))
        w.link(taps[(0, dy)].outputs["Alpha"], _sock(m.inputs, "A_Float"))
        w.link(taps[(1, dy)].outputs["Alpha"], _sock(m.inputs, "B_Float"))
        w.link(weights.outputs[0], _sock(m.inputs, "Factor_Float"))
        rows.append(_sock(m.outputs, "Result_Float"))
    m = w.get("ShaderNodeMix", "Preview Alpha", 250, -40, _lerp('FLOAT'))
    w.link(rows[0], _sock(m.inputs, "A_Float"))
    w.link(rows[1], _sock(m.inputs, "B_Float"))
    w.link(weights.outputs[1], _sock(m.inputs, "Factor_Float"))
    return _sock(m.outputs, "Result_Float")


def _closest(img, image):
    """An Image Texture node reading ``image`` unfiltered (Closest, Repeat)."""
    if img.image != image:
        img.image = image
    for attr, v in (("interpolation", 'Closest'), ("extension", 'REPEAT')):
        if getattr(img, attr) != v:
            setattr(img, attr, v)


def _bilinear_tap(w, tap, k, flo, size):
    """The Closest lookup of texel ``floor(t) + tap`` (its centre, over S)."""
    dx, dy = tap
    prev = w.tree.nodes[PREVIEW_NODE]
    ctr = w.get("ShaderNodeVectorMath", f"Preview Centre {dx}{dy}", -400, 30 - 80 * k,
                _operation('ADD', (dx + 0.5, dy + 0.5, 0.0)))
    w.link(flo.outputs[0], ctr.inputs[0])
    uv = w.get("ShaderNodeVectorMath", f"Preview UV {dx}{dy}", -400, -10 - 80 * k,
               _operation('DIVIDE'))
    w.link(ctr.outputs[0], uv.inputs[0])
    w.link(size.outputs[0], uv.inputs[1])
    img = prev if tap == (0, 0) else w.get("ShaderNodeTexImage", _tap_name(dx, dy),
                                           0, -240 - 40 * k)
    _closest(img, prev.image)
    w.link(uv.outputs[0], img.inputs["Vector"])
    return img


def _kept_weight(w, tap, k, weights, cells, own):
    """The tap's bilinear weight times (its cell == the shading point's): the Cells image
    looked up Closest at the tap's texel centre (same UV as its Preview lookup). Cells are
    told apart by their Cell Position, not their id: EEVEE of Blender 4.5 uploads float
    images as half floats (a texel of 9811763 reads 65504 there, whatever
    ``use_half_precision`` says), which keeps positions of different cells apart but
    clamps ids."""
    dx, dy = tap
    uv = w.tree.nodes[f"Preview UV {dx}{dy}"].outputs[0]
    img = w.get("ShaderNodeTexImage", _cells_tap_name(dx, dy), 0, -560 - 40 * k)
    _closest(img, cells.image)
    w.link(uv, img.inputs["Vector"])
    sep = w.get("ShaderNodeSeparateColor", f"Cells Tap {dx}{dy} Channels", 200, -560 - 40 * k)
    w.link(img.outputs["Color"], sep.inputs[0])
    same = []       # one cell, one position: equal bit for bit (a half float each in 4.5)
    taps_pos = ((sep.outputs[2], "Same"), (img.outputs["Alpha"], "Same Y"))
    for axis, (src, name) in enumerate(taps_pos):
        c = w.get("ShaderNodeMath", f"Cells Tap {dx}{dy} {name}", 350,
                  -560 - 40 * k - 20 * axis, _operation('COMPARE'))
        c.inputs[2].default_value = 0.0     # (Blender's least, 1e-5); groups before: 0.5 on ids
        w.link(src, c.inputs[0])
        w.link(own[axis], c.inputs[1])
        same.append(c.outputs[0])
    both = _gate(w, f"Cells Tap {dx}{dy} Same Cell", (420, -560 - 40 * k), same[0], same[1])
    return _gate(w, f"Preview Kept {dx}{dy}", (500, -560 - 40 * k),
                 _tap_weight(w, tap, k, weights), both)


def _tap_weight(w, tap, k, weights):
    """The tap's bilinear weight, (f or 1 - f) in x times (f or 1 - f) in y; its socket."""
    dx, dy = tap
    fac = []
    for axis, d in ((0, dx), (1, dy)):      # f (d = 1) or 1 - f (d = 0)
        if d:
            fac.append(weights.outputs[axis])
            continue
        one_minus = w.get("ShaderNodeMath", f"Preview Weight {'xy'[axis]}0", -250, 70 - 40 * axis,
                          _operation('SUBTRACT'))
        one_minus.inputs[0].default_value = 1.0
        w.link(weights.outputs[axis], one_minus.inputs[1])
        fac.append(one_minus.outputs[0])
    wxy = w.get("ShaderNodeMath", f"Preview Weight {dx}{dy}", -100, 30 - 80 * k,
                _operation('MULTIPLY'))
    w.link(fac[0], wxy.inputs[0])
    w.link(fac[1], wxy.inputs[1])
    return wxy.outputs[0]


def _gate(w, name, location, weight, keep):
    """weight x keep (1 or 0) through a Math node named ``name``; its socket."""
    kept = w.get("ShaderNodeMath", name, *location, _operation('MULTIPLY'))
    w.link(weight, kept.inputs[0])
    w.link(keep, kept.inputs[1])
    return kept.outputs[0]


def _sum(w, name, socks, node, y):
    """Left-to-right sum of ``socks`` through ``node`` (Math / Vector Math) ADD nodes."""
    acc = socks[0]
    for k, s in enumerate(socks[1:]):
        a = w.get(node, f"{name} Sum {k}", 650 + 100 * k, y, _operation('ADD'))
        w.link(acc, a.inputs[0])
        w.link(s, a.inputs[1])
        acc = a.outputs[0]
    return acc


def _weighted_mix(w, names, values, kept, nearest, kind, y):
    """sum(kept_k * v_k) / sum(kept_k) of the taps' ``values`` (sockets, Color: VECTOR or
    PPTBF: FLOAT); none kept (rounding at a texel edge): ``nearest``, the Closest lookup at
    the point. ``names``: (weights, any kept, values) node-name prefixes. Its socket."""
    wname, any_name, vname = names
    total = _sum(w, wname, [kept[t] for t in _TAPS], "ShaderNodeMath", y - 420)
    inv = w.get("ShaderNodeMath", f"{wname} Inverse", 950, y - 420, _operation('DIVIDE'))
    inv.inputs[0].default_value = 1.0
    w.link(total, inv.inputs[1])            # Math DIVIDE by 0 gives 0
    any_kept = w.get("ShaderNodeMath", any_name, 950, y - 460, _operation('GREATER_THAN', 0.0))
    w.link(total, any_kept.inputs[0])
    node, op, scale = (("ShaderNodeVectorMath", 'SCALE', "Scale") if kind == 'VECTOR'
                       else ("ShaderNodeMath", 'MULTIPLY', 1))
    terms = []
    for k, t in enumerate(_TAPS):
        m = w.get(node, f"{vname} Term {t[0]}{t[1]}", 500, y - 20 * k, _operation(op))
        w.link(values[t], m.inputs[0])
        w.link(kept[t], m.inputs[scale])
        terms.append(m.outputs[0])
    nrm = w.get(node, f"{vname} Normalised", 950, y, _operation(op))
    w.link(_sum(w, vname, terms, node, y), nrm.inputs[0])
    w.link(inv.outputs[0], nrm.inputs[scale])
    m = w.get("ShaderNodeMix", vname, 1100, y, _lerp(kind))
    suffix = "Vector" if kind == 'VECTOR' else "Float"
    w.link(nearest, _sock(m.inputs, "A_" + suffix))
    w.link(nrm.outputs[0], _sock(m.inputs, "B_" + suffix))
    w.link(any_kept.outputs[0], _sock(m.inputs, "Factor_Float"))
    return _sock(m.outputs, "Result_" + suffix)


def _cell_weighted_mix(w, taps, kept, near):
    """Cell UV's filter: the taps of the shading point's cell only (``kept``), so the
    per-cell UV is never blended across a cell border. Its output socket (Color)."""
    values = {t: taps[t].outputs["Color"] for t in _TAPS}
    return _weighted_mix(w, ("Preview Kept", "Preview Any Kept", CELL_UV_MIX), values, kept,
                         near.outputs["Color"], 'VECTOR', -300)


def _pptbf_mix(w, taps, weights, near):
    """PPTBF's filter: the taps within J of the nearest texel's PPTBF (the point's side of a
    jump), bilinear weights. Its output socket (Float)."""
    jump = w.get("ShaderNodeValue", JUMP_NODE, -800, 110, _no_jump)
    nsep = w.get("ShaderNodeSeparateColor", f"{NEAREST_NODE} Channels", 200, -400)
    w.link(near.outputs["Color"], nsep.inputs[0])
    values, kept = {}, {}
    for k, t in enumerate(_TAPS):
        y = -1000 - 40 * k
        sep = w.get("ShaderNodeSeparateColor", f"Preview Tap {t[0]}{t[1]} Channels", 200, y)
        w.link(taps[t].outputs["Color"], sep.inputs[0])
        near_side = w.get("ShaderNodeMath", f"Preview Tap {t[0]}{t[1]} Near Side", 350, y,
                          _operation('COMPARE'))    # |tap - nearest| <= J
        w.link(sep.outputs[0], near_side.inputs[0])
        w.link(nsep.outputs[0], near_side.inputs[1])
        w.link(jump.outputs[0], near_side.inputs[2])
        values[t] = sep.outputs[0]
        kept[t] = _gate(w, f"Preview Side {t[0]}{t[1]}", (500, y),
                        _tap_weight(w, t, k, weights), near_side.outputs[0])
    return _weighted_mix(w, ("Preview Side", "Preview Any Side", PPTBF_MIX), values, kept,
                         nsep.outputs[0], 'FLOAT', -1200)


def _no_jump(node):
    """A new "Preview Jump" (a group of an older version): the bilinear until the next
    preview sets J."""
    node.outputs[0].default_value = NO_JUMP


def preview_jump(pptbf_max, jumps):
    """J for a Preview whose largest PPTBF is ``pptbf_max``: a fraction of it where the
    pattern jumps inside its cells (``core.discontinuities``), else no limit (bilinear:
    a steep but continuous slope keeps all four taps)."""
    return JUMP_FRACTION * max(float(pptbf_max), 0.0) if jumps else NO_JUMP


def set_preview_jump(tree, pptbf_max, jumps):
    """Tell the PPTBF filter J (``preview_jump``; ``write_image``)."""
    node = tree.nodes.get(JUMP_NODE) if tree is not None else None
    j = preview_jump(pptbf_max, jumps)
    if node is not None and node.outputs[0].default_value != j:
        node.outputs[0].default_value = j


def set_preview_size(tree, size):
    """Tell the bilinear filter the Preview image's size (``write_image``, image changes)."""
    node = tree.nodes.get(PREVIEW_SIZE_NODE) if tree is not None else None
    size = float(size)
    if node is not None and size > 0 and node.outputs[0].default_value != size:
        node.outputs[0].default_value = size


# --- parameter values held in the inner group (a file that renders without the add-on) -------
#
# The parameter values live on the node's sockets, which only the registered node type
# passes on. Where the add-on is not installed the node is undefined; Blender 5.x still
# evaluates its group, but without its inputs: a link from the Group Input is dropped and
# the socket it fed reads its own default value; for an int input read through a float
# socket (the implicit conversion) that is 0; into a nested group (the OSL group) the
# drop is passed on down to the Script node, whose defaults are shared by all nodes.
# (Blender 4.x renders an undefined node as nothing at all.) So each file parameter goes
# to the OSL group through a node of this group that holds the value as a default of its
# own (written before every save, :func:`store_socket_values`):
#   float: Group Input -> "Param <name>" (Math x + 0: exact) -> OSL group
#   int:   Group Input -> "Param <name>" (Mix: A = input, B = saved value,
#          factor = "Add-on Absent") -> OSL group
# "Add-on Absent" is Coverage < -1e29 with the default -1e30: 0 wherever the node's
# inputs arrive (Coverage is in [0, 1]), 1 where they are dropped. The Mask's
# "One Minus Coverage" holds the saved Coverage the same way. With the add-on the links
# win and the held values are never read.
PARAM_NODE = "Param {}"          # the node passing parameter {schema name} on
ABSENT_NODE = "Add-on Absent"
_ABSENT_DEFAULT, _ABSENT_LIMIT = -1.0e30, -1.0e29


def _relink(links, src, dst):
    if dst.links and dst.links[0].from_socket == src:
        return False
    for link in list(dst.links):
        links.remove(link)
    links.new(src, dst)
    return True


def ensure_param_nodes(tree) -> bool:
    """Create / wire the parameter-holding nodes (see above); whether anything changed
    (groups from older versions link the Group Input to the OSL group directly)."""
    nodes, links = tree.nodes, tree.links
    gi, og = nodes.get("Group Input"), nodes.get("PPTBF OSL")
    cov = gi.outputs.get(schema.THRESHOLD.label) if gi is not None else None
    if og is None or cov is None:
        return False
    changed = False
    held = held_constants(tree)
    x0, y0 = og.location.x - 170, og.location.y + 240
    absent = nodes.get(ABSENT_NODE)
    if absent is None:
        absent = _node(tree, "ShaderNodeMath", ABSENT_NODE, (x0 - 180, y0 + 40))
        absent.operation = 'LESS_THAN'
        absent.use_clamp = False
        absent.hide = True
        absent.inputs[0].default_value = _ABSENT_DEFAULT
        absent.inputs[1].default_value = _ABSENT_LIMIT
        changed = True
    changed |= _relink(links, cov, absent.inputs[0])
    for k, p in enumerate(q for q in SOCKET_PARAMS if q.index is not None):
        src, dst = gi.outputs.get(p.label), og.inputs.get(p.name)
        if src is None or dst is None:
            continue
        name = PARAM_NODE.format(p.name)
        m = nodes.get(name)
        if m is None:
            if p.kind == "int":
                m = _node(tree, "ShaderNodeMix", name, (x0, y0 - 24 * k))
                m.data_type = 'FLOAT'
                m.clamp_factor = True
                _sock(m.inputs, "B_Float").default_value = float(p.default)
            else:
                m = _node(tree, "ShaderNodeMath", name, (x0, y0 - 24 * k))
                m.operation = 'ADD'
                m.use_clamp = False
                m.inputs[0].default_value = float(p.default)
                m.inputs[1].default_value = 0.0
            m.hide = True
            changed = True
        if p.kind == "int":
            changed |= _relink(links, absent.outputs[0], _sock(m.inputs, "Factor_Float"))
            changed |= _relink(links, src, _sock(m.inputs, "A_Float"))
            out = _sock(m.outputs, "Result_Float")
        else:
            changed |= _relink(links, src, m.inputs[0])
            out = m.outputs[0]
        if p.name not in held:           # Tileable holds it as a constant (apply_tileable)
            changed |= _relink(links, out, dst)
    return changed


def store_socket_values(tree, node) -> int:
    """Write the parameter values of ``node`` (its unlinked-or-not socket values) into the
    nodes of its inner group that hold them (see above); returns how many changed."""
    if tree is None or tree.library is not None:
        return 0
    changed = 0

    def put(sock, value):
        nonlocal changed
        if sock is not None and sock.default_value != value:
            sock.default_value = value
            changed += 1

    for p in SOCKET_PARAMS:
        sock = node.inputs.get(p.label)
        if sock is None:
            continue
        value = float(sock.default_value)
        if p.index is None:           # Coverage
            om = tree.nodes.get("One Minus Coverage")
            put(om.inputs[1] if om is not None else None, value)
            continue
        m = tree.nodes.get(PARAM_NODE.format(p.name))
        if m is None:
            continue
        put(_sock(m.inputs, "B_Float") if m.bl_idname == "ShaderNodeMix" else m.inputs[0], value)
    return changed


def set_enum_inputs(tree, values: dict):
    """Set the enum parameters (schema name -> int) on the OSL group node of ``tree``."""
    og = tree.nodes.get("PPTBF OSL")
    if og is None:
        return
    for name, value in values.items():
        sock = og.inputs.get(name)
        if sock is not None and sock.default_value != int(value):
            sock.default_value = int(value)


def vector_is_linked(tree) -> bool:
    """Whether the script reads the group's Vector input (else the UV)."""
    og = tree.nodes.get("PPTBF OSL")
    if og is None or not og.inputs["Vector"].links:
        return False
    return og.inputs["Vector"].links[0].from_node.bl_idname == "NodeGroupInput"


def _vector_inputs(tree):
    """The sockets reading the Vector: the script's, the Preview filter's (a group not yet
    upgraded: the Preview image's own) and the Cells image's."""
    nodes = tree.nodes
    texel = nodes.get(TEXEL_NODE)
    prev = nodes.get(PREVIEW_NODE)
    socks = [n.inputs["Vector"] for n in (nodes.get("PPTBF OSL"), nodes.get(CELLS_NODE))
             if n is not None]
    if texel is not None:
        socks.append(texel.inputs[0])
        near = nodes.get(NEAREST_NODE)
        if near is not None:
            socks.append(near.inputs["Vector"])
    elif prev is not None:
        socks.append(prev.inputs["Vector"])
    return socks


def set_vector_linked(tree, linked: bool):
    """Feed the script and the fallback images with the group's Vector (linked) or the UV."""
    nodes, links = tree.nodes, tree.links
    if nodes.get("PPTBF OSL") is None or nodes.get(PREVIEW_NODE) is None:
        return
    src = nodes["Group Input"].outputs["Vector"] if linked else nodes["UV"].outputs["UV"]
    for dst in _vector_inputs(tree):
        _relink(links, src, dst)


def relink_vector(tree):
    """Remove and add again the links feeding the script and the fallback images their
    Vector (same wiring): makes Blender take note of them (see ``node.commit_rewired``)."""
    links = tree.links
    for dst in _vector_inputs(tree):
        if not dst.links:
            continue
        src = dst.links[0].from_socket
        for link in list(dst.links):
            links.remove(link)
        links.new(src, dst)


def set_curve(tree, segs):
    """Write the ramps (array (k, 3) of x0, x1, dy; k <= N_SEGMENTS) into the Map Ranges."""
    import numpy as np
    segs = np.asarray(segs, dtype=np.float32)
    if segs.shape[0] > N_SEGMENTS:
        raise ValueError(f"{segs.shape[0]} segments, at most {N_SEGMENTS}")
    pad = N_RAMP_NODES * 3 - segs.shape[0]
    filler = np.tile(np.array([[0.0, 1.0, 0.0]], np.float32), (pad, 1))
    segs = np.concatenate([segs, filler]) if pad else segs
    for k in range(N_RAMP_NODES):
        mr = tree.nodes.get(f"Ramp {k:02d}")
        if mr is None:
            continue
        lanes = segs[3 * k: 3 * k + 3]
        vals = {
            "From_Min_FLOAT3": tuple(float(x) for x in lanes[:, 0]),
            "From_Max_FLOAT3": tuple(float(x) for x in lanes[:, 1]),
            "To_Max_FLOAT3": tuple(float(x) for x in lanes[:, 2]),
        }
        for ident, v in vals.items():
            sock = _sock(mr.inputs, ident)
            if tuple(sock.default_value) != v:
                sock.default_value = v
        hi = tree.nodes.get(f"Ramp Min {k:02d}")
        if hi is not None and tuple(hi.inputs[1].default_value) != vals["To_Max_FLOAT3"]:
            hi.inputs[1].default_value = vals["To_Max_FLOAT3"]


def _image_of(tree, name):
    node = tree.nodes.get(name) if tree is not None else None
    return node.image if node is not None else None


def _set_image_of(tree, name, image):
    node = tree.nodes.get(name) if tree is not None else None
    if node is not None and node.image != image:
        node.image = image


def inner_image(tree):
    """The "Preview" image: RGBA = (pptbf, cell_uv_x, cell_uv_y, edge_distance), bilinear."""
    return _image_of(tree, PREVIEW_NODE)


def set_inner_image(tree, image):
    """Point the Preview lookups (all four taps of the filter) at ``image``."""
    for dx, dy in _TAPS:
        _set_image_of(tree, _tap_name(dx, dy), image)
    _set_image_of(tree, NEAREST_NODE, image)
    if image is not None:
        set_preview_size(tree, image.size[0])


def inner_cells_image(tree):
    """The "Cells" image: RGBA = (random, cell_id, cell_position_x, cell_position_y), Closest."""
    return _image_of(tree, CELLS_NODE)


def set_inner_cells_image(tree, image):
    """Point the Cells lookups (the point's and the filter's four taps) at ``image``."""
    _set_image_of(tree, CELLS_NODE, image)
    for dx, dy in _TAPS:
        _set_image_of(tree, _cells_tap_name(dx, dy), image)


def fallback_images(tree) -> list:
    """Both fallback images of an inner group (those it has)."""
    return [img for img in (inner_image(tree), inner_cells_image(tree)) if img is not None]


# --- files of older versions ------------------------------------------------------------------

def upgrade_inner_group(tree) -> bool:
    """Bring an inner group saved by an older version up to date (the "Cell Size" name,
    the per-cell outputs, the Cells image and its mixes, the period inputs); values kept.
    Whether anything changed."""
    if tree is None or tree.library is not None or tree.get(TAG) != "inner":
        return False
    changed = _upgrade_inner_interface(tree)
    changed |= _ensure_fallback(tree)
    changed |= ensure_param_nodes(tree)
    return changed


def _pptbf_nodes():
    """(tree, node) of every PPTBF node in local data (no import of ``preview``: it imports us)."""
    for coll in (bpy.data.materials, bpy.data.node_groups, bpy.data.worlds, bpy.data.lights,
                 bpy.data.linestyles):
        for idb in coll:
            if idb.library is not None:
                continue
            t = idb if isinstance(idb, bpy.types.NodeTree) else getattr(idb, "node_tree", None)
            if t is None or t.get(TAG) is not None:
                continue
            for n in t.nodes:
                if n.bl_idname == NODE_IDNAME:
                    yield t, n


def upgrade_inner_groups() -> list:
    """Upgrade every inner group of the file (see ``upgrade_inner_group``); the nodes of
    upgraded groups get their previews rendered again (their images hold the old layout)."""
    done = [g.name for g in bpy.data.node_groups if upgrade_inner_group(g)]
    if done:
        for _t, n in _pptbf_nodes():
            if n.node_tree is not None and n.node_tree.name in done:
                n.preview_signature = ""
    return done


# --- Tileable ---------------------------------------------------------------------------------
#
# The node's Tileable mode evaluates the periodic version of its parameters
# (``periodic.tileable``): rotation, aspect and distortion frequency are snapped, the zoom
# is made an integer through ``domain_scale`` (OSL's zoom = domain_scale / resolution) and
# the period ints are set. The snapped values go to the OSL group node as constants instead
# of the links from their "Param" nodes -- only for unlinked sockets (a linked value can't
# be snapped; the node says so). The tree remembers which inputs it holds as constants, so
# that ``ensure_param_nodes`` (before every save) leaves them alone.
SNAPPED = ("rotation", "aspect_ratio", "turbulence_frequency")
TILE_CONSTANTS = "pptbf_tile_constants"    # tree property: "name,name" held as constants
NODE_IDNAME = "ShaderNodePPTBFTexture"


def _zoom_of(params):
    return np.float32(DOMAIN_SCALE) / np.float32(int(params["resolution"]))


def tileable_params(params):
    """``periodic.tileable`` of a node parameter set on UV: (params2, zoom2, period, moved);
    ``moved`` also gives the Cell Size the integer zoom means (as the seamless bake does)."""
    params2, zoom2, period, moved = periodic.tileable(params, _zoom_of(params), SHIFT)
    if "zoom" in moved:
        moved["resolution"] = (float(params["resolution"]), DOMAIN_SCALE / float(zoom2))
    return params2, zoom2, period, moved


def _put(sock, value) -> bool:
    if sock is None or sock.default_value == value:
        return False
    sock.default_value = value
    return True


def _owner_node(tree):
    for _t, n in _pptbf_nodes():
        if n.node_tree == tree:
            return n
    return None


def _linked_names(tree) -> set:
    node = _owner_node(tree)
    return {p.name for p in SOCKET_PARAMS if node is not None and p.index is not None
            and node.inputs.get(p.label) is not None and node.inputs[p.label].is_linked}


def apply_tileable(tree, params: dict, on: bool, linked=None) -> dict:
    """Set the OSL group node of ``tree`` to the Tileable version of ``params`` (``on``) or
    back to the normal wiring; returns ``moved`` ({} when off). Idempotent, writes only what
    differs. ``linked``: schema names of the node's linked sockets (None: looked up)."""
    og = tree.nodes.get("PPTBF OSL") if tree is not None else None
    if og is None:
        return {}
    if not on:
        if tree.get(TILE_CONSTANTS) is not None:
            del tree[TILE_CONSTANTS]
        ensure_param_nodes(tree)           # the snapped inputs linked again
        _put(og.inputs.get("domain_scale"), DOMAIN_SCALE)
        for name in PERIOD_INPUTS:
            _put(og.inputs.get(name), 0)
        return {}
    try:
        params2, zoom2, period, moved = tileable_params(params)
    except ValueError:       # no periodic version (the node body says why): plain wiring
        return apply_tileable(tree, params, False)
    if linked is None:
        linked = _linked_names(tree)
    constants = [n for n in SNAPPED if n not in linked]
    if tree.get(TILE_CONSTANTS) != ",".join(constants):
        tree[TILE_CONSTANTS] = ",".join(constants)
    ensure_param_nodes(tree)               # linked snapped inputs: their links stay
    for name in constants:
        sock = og.inputs[name]
        for link in list(sock.links):
            tree.links.remove(link)
        _put(sock, float(params2[name]))
    _put(og.inputs.get("domain_scale"),
         osl_bake.domain_scale_for(zoom2, int(params2["resolution"])))
    for name, value in osl_bake.period_inputs(period).items():
        _put(og.inputs.get(name), value)
    return moved


def held_constants(tree) -> set:
    """Names of the snapped inputs that Tileable holds as constants in ``tree``."""
    s = tree.get(TILE_CONSTANTS) if tree is not None else None
    return set(s.split(",")) if s else set()


def moved_text(moved: dict) -> list:
    """What the Tileable snapping moved, one line each: "Cell Size 37 -> 36.36 (zoom 11)"."""
    lines = []
    for name, (a, b) in moved.items():
        if name == "zoom":
            continue
        if name == "resolution":
            lines.append(f"{schema.BY_NAME[name].label} {a:.4g} -> {b:.4g} "
                         f"(zoom {moved['zoom'][1]:g})")
        else:
            lines.append(f"{schema.BY_NAME[name].label} {a:.4g} -> {b:.4g}")
    return lines


def linked_params(node) -> list:
    """Labels of the node's linked parameter sockets (not Vector, not Coverage: the fallback
    handles those): values only Cycles with OSL evaluates per point."""
    out = []
    for p in SOCKET_PARAMS:
        sock = node.inputs.get(p.label) if p.index is not None else None
        if sock is not None and sock.is_linked:
            out.append(p.label)
    return out


def linked_warning(node) -> list:
    """The node's warning lines (empty: nothing to say): linked parameters are evaluated by
    Cycles with OSL only; with Tileable, linked snapped parameters are not snapped."""
    labels = linked_params(node)
    if not labels:
        return []
    lines = ["Linked: " + ", ".join(labels) + " -- Cycles OSL only"]
    if getattr(node, "tileable", False):
        unsnapped = [schema.BY_NAME[n].label for n in SNAPPED + ("resolution",)
                     if schema.BY_NAME[n].label in labels]
        if unsnapped:
            lines.append("Tileable: " + ", ".join(unsnapped) + " linked, not snapped "
                         "(not periodic)")
    return lines
