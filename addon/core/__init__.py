# SPDX-License-Identifier: GPL-3.0-or-later
"""Pure Python/numpy core of PPTBF (schema, file formats, tables, evaluator).

Nothing in this package may import ``bpy``.
"""
