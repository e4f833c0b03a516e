# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender integration of PPTBF (everything that imports ``bpy`` lives here).

``_modules`` lists the submodules (module objects) to register, in order; each
one defines ``register()`` and ``unregister()``. They are unregistered in
reverse order. To add one::

    from . import nodes
    _modules = [nodes]
"""

from . import node, operators, panel, preferences, preview

_modules = [preferences, preview, node, operators, panel]

# Modules registered by the last register() call, in registration order.
_registered = []


def register():
    if _registered:
        # Already registered (e.g. a previous unregister() failed half-way):
        # start from a clean state.
        unregister()
    for module in _modules:
        try:
            module.register()
        except Exception:
            # Roll back what was registered so that a later enable can succeed.
            unregister()
            raise
        _registered.append(module)


def unregister():
    errors = []
    while _registered:
        module = _registered.pop()
        try:
            module.unregister()
        except Exception as ex:  # keep unregistering the others
            errors.append(ex)
    if errors:
        raise errors[0]
