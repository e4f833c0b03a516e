# SPDX-License-Identifier: GPL-3.0-or-later
"""The PPTBF operators, one module per topic; each module lists its classes in ``CLASSES``.

* ``presets``       ``pptbf.preset_apply``, ``pptbf.preset_add``, ``pptbf.preset_remove``
* ``import_export`` ``pptbf.import_params``, ``pptbf.export_params``
* ``bake``          ``pptbf.bake``
* ``fit``           ``pptbf.fit_image``
"""

from __future__ import annotations

import bpy

from . import bake, fit, import_export, presets

_MODULES = (presets, import_export, bake, fit)
_registered = []


def register():
    try:
        for mod in _MODULES:
            for cls in mod.CLASSES:
                bpy.utils.register_class(cls)
                _registered.append(cls)
        for mod in _MODULES:
            if hasattr(mod, "register_extra"):
                mod.register_extra()
    except Exception:
        unregister()
        raise


def unregister():
    for mod in reversed(_MODULES):
        if hasattr(mod, "unregister_extra"):
            mod.unregister_extra()     # idempotent
    while _registered:
        bpy.utils.unregister_class(_registered.pop())
