# SPDX-License-Identifier: GPL-3.0-or-later
"""Which nodes of a kind a scene's render uses: through the material slots of its objects
(collection instances included), its lights' and its world's node trees, and every node
group nested in those. What a render before it must prepare (``preview.prepare_render``),
rather than every node of the file."""

from __future__ import annotations

__all__ = ["used_trees", "used_nodes"]


def _object_trees(obj, seen_collections):
    for slot in obj.material_slots:
        mat = slot.material
        if mat is not None and mat.node_tree is not None:
            yield mat.name, mat.node_tree
    if obj.type == 'LIGHT' and obj.data is not None and obj.data.node_tree is not None:
        yield obj.data.name, obj.data.node_tree
    coll = obj.instance_collection if obj.instance_type == 'COLLECTION' else None
    if coll is not None and coll.as_pointer() not in seen_collections:
        seen_collections.add(coll.as_pointer())
        for inner in coll.all_objects:
            yield from _object_trees(inner, seen_collections)


def used_trees(scene):
    """(owner name, node tree) of the materials, lights and world that ``scene`` renders,
    each tree once."""
    seen, seen_collections = set(), set()
    pairs = []
    if scene.world is not None and scene.world.node_tree is not None:
        pairs.append((scene.world.name, scene.world.node_tree))
    for obj in scene.objects:
        pairs.extend(_object_trees(obj, seen_collections))
    out = []
    for name, tree in pairs:
        if tree.as_pointer() not in seen:
            seen.add(tree.as_pointer())
            out.append((name, tree))
    return out


def _walk(path, tree, idname, stack, out, seen):
    for node in tree.nodes:
        if node.bl_idname == idname:
            if node.as_pointer() not in seen:
                seen.add(node.as_pointer())
                out.append((f"{path}/{node.name}", node))
        elif node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
            sub = node.node_tree
            if sub.as_pointer() not in stack:      # (Blender forbids cycles; be safe)
                _walk(f"{path}/{node.name}", sub, idname, stack | {sub.as_pointer()}, out, seen)


def used_nodes(scene, idname):
    """(path, node) of every node of type ``idname`` that a render of ``scene`` uses, each
    once; path = "<material, light or world>/<group node>/.../<node>"."""
    out, seen = [], set()
    for name, tree in used_trees(scene):
        _walk(name, tree, idname, {tree.as_pointer()}, out, seen)
    return out
