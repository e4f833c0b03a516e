# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m addon ...``: the command line interface (no bpy needed)."""

from .cli import main

raise SystemExit(main())
