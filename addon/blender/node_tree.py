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
  the schema, the shared OSL group, the preview image, the fallback mixes, the
  equalisation curve (sum of clamped ramps, three per vector Map Range node) and the mask.
"""

from __future__ import annotations

import hashlib
import os
import re

import bpy

from ..core import equalize, schema
from . import osl_bake

__all__ = [
    "shader_source", "ensure_osl_group", "build_inner_group", "set_enum_inputs",
    "set_vector_linked", "set_curve", "inner_image", "SOCKET_PARAMS", "ENUM_PARAMS",
    "OUTPUTS", "OSL_GROUP_NAME", "INNER_GROUP_NAME", "TEXT_NAME", "N_RAMP_NODES",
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
OUTPUTS = (
    ("PPTBF", "Raw PPTBF value"),
    ("Equalized", "Rank of the value in this structure's value distribution (0..1)"),
    ("Mask", "1 inside the structure at the given Coverage (white fraction = Coverage)"),
    ("Random", "Random value per cell of the point process"),
)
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


def _osl_interface(tree):
    """Vector, the 28 file parameters (schema names), domain_scale, shift -> 3 outputs."""
    it = _new_socket(tree, "Vector", "INPUT", "NodeSocketVector")
    it.hide_value = True
    for p in schema.PARAMS:
        it = _new_socket(tree, p.name, "INPUT",
                         "NodeSocketInt" if p.is_integer else "NodeSocketFloat")
        it.default_value = int(p.default) if p.is_integer else float(p.default)
    for name, value in (("domain_scale", DOMAIN_SCALE), ("shift_x", SHIFT[0]),
                        ("shift_y", SHIFT[1])):
        it = _new_socket(tree, name, "INPUT", "NodeSocketFloat")
        it.default_value = value
    for name in ("PPTBF", "Random", "OSLActive"):
        it = _new_socket(tree, name, "OUTPUT", "NodeSocketFloat")
        it.default_value = 0.0     # what the group gives where the script does not run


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
            return g
    if groups:
        tree = groups[0]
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
        if hasattr(sock, "default_value") and sock.default_value != 0.0:
            sock.default_value = 0.0


def collect_garbage():
    """Remove the shared OSL groups and Texts nobody uses (Texts are never purged)."""
    for g in _osl_groups():
        if g.users == 0:
            bpy.data.node_groups.remove(g)
    for t in list(bpy.data.texts):
        if t.get(TAG) == "osl" and t.library is None and t.users == 0:
            bpy.data.texts.remove(t)


def upgrade_osl_groups():
    """Recompile the shared OSL groups whose source is not the installed one (file load)."""
    groups = _osl_groups()
    if not groups:
        return
    src, h = _current_source()
    for g in groups:
        if g.get(SOURCE_HASH) != h:
            _update_osl_group(g, src, h)
        else:
            script = g.nodes.get("PPTBF Script")
            if script is not None:
                _zero_script_outputs(script)     # files saved before outputs defaulted to 0


# --- the per-node group ---------------------------------------------------------------------

def _float_subtype(p):
    return "FACTOR" if (p.kind == "float" and p.min == 0.0 and p.max == 1.0) else None


def _inner_interface(tree):
    it = _new_socket(tree, "Vector", "INPUT", "NodeSocketVector",
                     "Texture coordinate (unlinked: the object's UV map, the pattern's domain)")
    it.hide_value = True
    panels = {}
    for group in _PANELS:
        panels[group] = tree.interface.new_panel(group, default_closed=True)
    for p in SOCKET_PARAMS:
        desc = p.description + (f" (paper: {p.symbol})" if p.symbol else "")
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
    for name, desc in OUTPUTS:
        it = _new_socket(tree, name, "OUTPUT", "NodeSocketFloat", desc)
        it.default_value = 0.0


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


def build_inner_group(image):
    """A new ``.PPTBF Texture`` group using the shared OSL group and ``image`` (preview)."""
    osl = ensure_osl_group()
    tree = bpy.data.node_groups.new(INNER_GROUP_NAME, "ShaderNodeTree")
    tree[TAG] = "inner"
    _inner_interface(tree)
    nodes, links = tree.nodes, tree.links
    gi = _node(tree, "NodeGroupInput", "Group Input", (-900, 0))
    go = _node(tree, "NodeGroupOutput", "Group Output", (1700, 0))
    uv = _node(tree, "ShaderNodeTexCoord", "UV", (-900, 400))

    og = _node(tree, "ShaderNodeGroup", "PPTBF OSL", (-500, 0), "PPTBF (OSL)")
    og.node_tree = osl
    ensure_param_nodes(tree)
    og.inputs["domain_scale"].default_value = DOMAIN_SCALE
    og.inputs["shift_x"].default_value = SHIFT[0]
    og.inputs["shift_y"].default_value = SHIFT[1]

    img = _node(tree, "ShaderNodeTexImage", "Preview", (-500, 500), "Preview (fallback)")
    img.image = image
    img.interpolation = 'Linear'
    img.extension = 'REPEAT'
    sep = _node(tree, "ShaderNodeSeparateColor", "Preview Channels", (-200, 500))
    links.new(img.outputs["Color"], sep.inputs[0])

    def mix(name, y, a, b):
        m = _node(tree, "ShaderNodeMix", name, (0, y))
        m.data_type = 'FLOAT'
        m.clamp_factor = True
        _sock(m.inputs, "Factor_Float").default_value = 0.0
        links.new(og.outputs["OSLActive"], _sock(m.inputs, "Factor_Float"))
        links.new(a, _sock(m.inputs, "A_Float"))
        links.new(b, _sock(m.inputs, "B_Float"))
        return m

    raw = mix("Mix PPTBF", 200, sep.outputs[0], og.outputs["PPTBF"])
    rnd = mix("Mix Random", -200, sep.outputs[1], og.outputs["Random"])
    links.new(_sock(raw.outputs, "Result_Float"), go.inputs["PPTBF"])
    links.new(_sock(rnd.outputs, "Result_Float"), go.inputs["Random"])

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


def set_vector_linked(tree, linked: bool):
    """Feed the script and the preview with the group's Vector (linked) or the UV."""
    nodes, links = tree.nodes, tree.links
    og, img = nodes.get("PPTBF OSL"), nodes.get("Preview")
    if og is None or img is None:
        return
    src = nodes["Group Input"].outputs["Vector"] if linked else nodes["UV"].outputs["UV"]
    for dst in (og.inputs["Vector"], img.inputs["Vector"]):
        if dst.links and dst.links[0].from_socket == src:
            continue
        for link in list(dst.links):
            links.remove(link)
        links.new(src, dst)


def relink_vector(tree):
    """Remove and add again the links feeding the script and the preview their Vector
    (same wiring): makes Blender take note of them (see ``node.commit_rewired``)."""
    nodes, links = tree.nodes, tree.links
    for dst in (n.inputs["Vector"] for n in (nodes.get("PPTBF OSL"), nodes.get("Preview"))
                if n is not None):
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


def inner_image(tree):
    node = tree.nodes.get("Preview") if tree is not None else None
    return node.image if node is not None else None


def set_inner_image(tree, image):
    node = tree.nodes.get("Preview")
    if node is not None:
        node.image = image
