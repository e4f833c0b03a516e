# SPDX-License-Identifier: GPL-3.0-or-later
"""Which parameter sets make the PPTBF jump inside a cell (spec §5.2, §6.2-§6.3).

Elsewhere the function is continuous (every window and kernel falls to its cut-off
smoothly) except at neighbourhood changes. Two settings cut at a non-zero value:

* priority bombing (bomb 3): the winning kernel is kept while ``w = 1 - d > 0``, and at
  ``d = 1`` it is still ``2 (s - 0.5) e^-1``;
* the indicator window (window shape 3): ``G`` is 1 up to its footprint, then 0.

A sampled image of such a pattern needs finer texels for the same fidelity at its jumps
(the node's fallback preview: ``blender.preferences.pattern_resolution``).
"""
from __future__ import annotations

__all__ = ["jumps_inside_cells"]

PRIORITY_BOMBING = 3
INDICATOR_WINDOW = 3


def jumps_inside_cells(params: dict) -> bool:
    """Whether ``params`` (schema names) give a PPTBF with jumps inside its cells."""
    return (int(params.get("feature_bombing", 0)) == PRIORITY_BOMBING
            or int(params.get("window_shape", 0)) == INDICATOR_WINDOW)
