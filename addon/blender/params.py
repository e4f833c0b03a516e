# SPDX-License-Identifier: GPL-3.0-or-later
"""Parameter sets <-> "PPTBF Texture" nodes, and finding the node an operator works on.

* :func:`node_params` (``preview.node_params``, reused): the node's schema parameter set
  (enums from its properties, the rest from its unlinked socket values; Coverage is the
  schema's ``threshold``).
* :func:`apply_params`: the inverse — validates a parameter set (``schema.validate``) and
  writes it into the node (enum properties + socket default values).
* :func:`find_node`: the node an operator acts on — given by material / node group and
  node name (scripts, ``blender -b``), else the context's active PPTBF node, else the only
  PPTBF node of the file. Errors are :class:`NodeNotFound` with a one-line message.
"""

from __future__ import annotations

import bpy

from ..core import schema
from . import node_tree as nt
from . import preview

__all__ = ["node_params", "apply_params", "find_node", "NodeRef", "NodeNotFound", "is_pptbf",
           "active_pptbf_node", "owner_of", "default_bake_name"]

node_params = preview.node_params


def is_pptbf(node) -> bool:
    return node is not None and getattr(node, "bl_idname", "") == preview.NODE_IDNAME


def apply_params(node, params, source: str = "<params>") -> dict:
    """Write the schema parameter set ``params`` into ``node``; returns the validated set.

    Raises ``ParamError`` (naming ``source``) before touching the node when ``params``
    is not a complete, valid parameter set. Socket values first, then the enum
    properties that change (each enum change refreshes the node's inner group), then the
    curve and preview are brought up to date (synchronously without a UI).
    """
    values = schema.validate(params, source)
    for p in nt.SOCKET_PARAMS:
        sock = node.inputs.get(p.label)
        if sock is None:
            continue
        v = values[p.name]
        sock.default_value = int(v) if p.kind == "int" else float(v)
    for p in nt.ENUM_PARAMS:
        ident = p.choice(int(values[p.name]))[1]
        if getattr(node, p.name) != ident:
            setattr(node, p.name, ident)
    preview.mark_dirty()
    if not preview.ui_mode():
        preview.request(node, sync=True, full=False)
    return values


# --- which node -----------------------------------------------------------------------------

class NodeNotFound(LookupError):
    """No (unambiguous) PPTBF node for an operator; ``str()`` is one line."""


class NodeRef:
    """A PPTBF node with the data-block owning its tree (``kind``: MATERIAL, NODE_GROUP,
    WORLD, LIGHT, LINESTYLE; ``owner_name``: that data-block's name)."""

    def __init__(self, node, kind, owner_name):
        self.node, self.kind, self.owner_name = node, kind, owner_name

    def __repr__(self):
        return f"NodeRef({self.kind} {self.owner_name!r}, node {self.node.name!r})"


_OWNERS = (("MATERIAL", "materials"), ("NODE_GROUP", "node_groups"), ("WORLD", "worlds"),
           ("LIGHT", "lights"), ("LINESTYLE", "linestyles"))


def owner_of(tree):
    """(kind, name) of the data-block whose node tree is ``tree`` (None, None if unknown)."""
    for kind, attr in _OWNERS:
        for idb in getattr(bpy.data, attr):
            t = idb if kind == "NODE_GROUP" else getattr(idb, "node_tree", None)
            if t is not None and t == tree:
                return kind, idb.name
    return None, None


def active_pptbf_node(context):
    """The active node of the context's shader editor when it is a PPTBF node, else None."""
    node = getattr(context, "active_node", None)
    if node is None:
        space = getattr(context, "space_data", None)
        if space is not None and getattr(space, "type", "") == 'NODE_EDITOR':
            tree = getattr(space, "edit_tree", None)
            node = tree.nodes.active if tree is not None else None
    return node if is_pptbf(node) else None


def _pptbf_in(tree):
    return [n for n in tree.nodes if is_pptbf(n)]


def _pick(tree, node_name, where):
    if node_name:
        node = tree.nodes.get(node_name)
        if node is None:
            raise NodeNotFound(f"{where} has no node named '{node_name}'")
        if not is_pptbf(node):
            raise NodeNotFound(f"node '{node_name}' of {where} is not a PPTBF Texture node")
        return node
    if is_pptbf(tree.nodes.active):
        return tree.nodes.active
    nodes = _pptbf_in(tree)
    if not nodes:
        raise NodeNotFound(f"{where} has no PPTBF Texture node")
    if len(nodes) > 1:
        raise NodeNotFound(f"{where} has {len(nodes)} PPTBF Texture nodes "
                           f"({', '.join(repr(n.name) for n in nodes)}): give the node's name")
    return nodes[0]


def find_node(context=None, material: str = "", node_group: str = "", node: str = "") -> NodeRef:
    """The PPTBF node to work on (see the module doc); raises :class:`NodeNotFound`."""
    if material and node_group:
        raise NodeNotFound("give a material or a node group, not both")
    if material:
        mat = bpy.data.materials.get(material)
        if mat is None:
            raise NodeNotFound(f"no material named '{material}'")
        if mat.node_tree is None:
            raise NodeNotFound(f"material '{material}' does not use nodes")
        return NodeRef(_pick(mat.node_tree, node, f"material '{material}'"), "MATERIAL", mat.name)
    if node_group:
        grp = bpy.data.node_groups.get(node_group)
        if grp is None:
            raise NodeNotFound(f"no node group named '{node_group}'")
        return NodeRef(_pick(grp, node, f"node group '{node_group}'"), "NODE_GROUP", grp.name)
    if context is not None:
        n = active_pptbf_node(context)
        if n is not None and (not node or n.name == node):
            kind, name = owner_of(n.id_data)
            return NodeRef(n, kind, name or n.id_data.name)
        ob = getattr(context, "active_object", None)
        mat = getattr(ob, "active_material", None) if ob is not None else None
        if mat is not None and mat.node_tree is not None:
            try:
                return NodeRef(_pick(mat.node_tree, node, f"material '{mat.name}'"),
                               "MATERIAL", mat.name)
            except NodeNotFound:
                pass
    found = []
    for tree, n in preview.iter_nodes():
        if node and n.name != node:
            continue
        found.append((tree, n))
    if len(found) == 1:
        tree, n = found[0]
        kind, name = owner_of(tree)
        return NodeRef(n, kind, name or tree.name)
    what = f"PPTBF Texture node named '{node}'" if node else "PPTBF Texture node"
    if not found:
        raise NodeNotFound(f"no {what} found (select one in the Shader Editor, or give a "
                           f"material and node name)")
    where = ", ".join(f"{(owner_of(t)[1] or t.name)!r}/{n.name!r}" for t, n in found[:6])
    raise NodeNotFound(f"{len(found)} PPTBF Texture nodes in the file ({where}"
                       f"{', ...' if len(found) > 6 else ''}): make one active in the Shader "
                       f"Editor or give a material (or node group) and node name")


def default_bake_name(ref: NodeRef) -> str:
    """``{name}`` of a bake: the node's label, else its owner's name (plus the node's name
    when the tree holds several PPTBF nodes), made safe for file names."""
    node = ref.node
    if node.label:
        base = node.label
    else:
        base = ref.owner_name or "pptbf"
        if len(_pptbf_in(node.id_data)) > 1:
            base = f"{base}_{node.name}"
    return bpy.path.clean_name(base) or "pptbf"
