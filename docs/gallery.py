# SPDX-License-Identifier: GPL-3.0-or-later
"""Render the preset gallery: one thumbnail per preset and a contact sheet of the masks.

    python docs/gallery.py [--size 256] [--presets presets] [--out docs/images] [NAME ...]

For every ``presets/<name>.json`` (or only the NAMEs given) the PPTBF is evaluated with the
numpy evaluator in the ``uv`` domain (the pattern is fixed on UV [0, 1]^2, so every size shows
the same area) and written as

* ``<out>/presets/<name>.png``: the raw PPTBF normalised by its maximum (left) beside the
  binary mask at the preset's coverage (right), 2-pixel grey gap between them, 8-bit grey;
* ``<out>/gallery.png``: the masks of all presets, 4 per row (a 2-pixel grey border around
  each tile), 8-bit grey.

Images are written with ``addon.core.image_io.write_png`` (OpenImageIO, atomic): row ``j = 0``
(v = 0) is the bottom row of the file. No Blender needed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from addon.core.evaluator import render  # noqa: E402
from addon.core.image_io import write_png  # noqa: E402
from addon.core.params_io import load_preset  # noqa: E402
from addon.core.threshold import binary_quantile  # noqa: E402

PER_ROW = 4
BORDER = 2
BORDER_GREY = 128
GAP = 2          # columns between the grey image and the mask in a thumbnail


def preset_files(presets_dir, names=()):
    """The preset files, sorted by name; ``names`` (stems) restricts and orders them."""
    presets_dir = Path(presets_dir)
    files = {p.stem: p for p in sorted(presets_dir.glob("*.json"))}
    if not names:
        return list(files.values())
    missing = [n for n in names if n not in files]
    if missing:
        raise SystemExit(f"gallery: no preset {', '.join(missing)} in {presets_dir}")
    return [files[n] for n in names]


def grey_u8(values):
    """PPTBF values -> uint8 grey, normalised by the maximum (0 stays black)."""
    v = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    m = v.max(initial=0.0)
    if m > 0:
        v = v / m
    return np.rint(np.clip(v, 0.0, 1.0) * 255.0).astype(np.uint8)


def render_preset(path, size):
    """(grey uint8, mask uint8, info dict) of one preset at ``size``² in the uv domain."""
    full = load_preset(path)
    params = full["parameters"]
    t0 = time.perf_counter()
    value = render(params, size, domain="uv")["pptbf"]
    dt = time.perf_counter() - t0
    mask = binary_quantile(value, params["threshold"])
    info = {"name": full["name"], "seconds": dt, "max": float(np.nanmax(value)),
            "white": float((mask > 0).mean())}
    return grey_u8(value), mask, info


def thumbnail(grey, mask):
    """Grey image and mask side by side (a thin grey gap between them)."""
    h = grey.shape[0]
    gap = np.full((h, GAP), BORDER_GREY, np.uint8)
    return np.concatenate([grey, gap, mask], axis=1)


def contact_sheet(masks, per_row=PER_ROW):
    """Grid of equally sized masks, ``per_row`` per row, each framed by a grey border."""
    h, w = masks[0].shape
    th, tw = h + 2 * BORDER, w + 2 * BORDER
    rows = (len(masks) + per_row - 1) // per_row
    sheet = np.full((rows * th, min(per_row, len(masks)) * tw), BORDER_GREY, np.uint8)
    for k, m in enumerate(masks):
        r, c = divmod(k, per_row)
        # row 0 of the sheet is written at the top of the file (see write_grey)
        y0 = (rows - 1 - r) * th + BORDER
        x0 = c * tw + BORDER
        sheet[y0:y0 + h, x0:x0 + w] = m
    return sheet


def write_grey(path, image):
    """8-bit grey PNG (OpenImageIO, atomic); array row 0 (v = 0) becomes the bottom row."""
    write_png(path, np.asarray(image, dtype=np.uint8), bits=8)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="preset file stems (default: all)")
    ap.add_argument("--size", type=int, default=256, help="pixels per side (default 256)")
    ap.add_argument("--presets", default=str(REPO / "presets"), help="preset folder")
    ap.add_argument("--out", default=str(REPO / "docs" / "images"),
                    help="output folder (thumbnails in <out>/presets)")
    ap.add_argument("--no-sheet", action="store_true", help="do not write gallery.png")
    args = ap.parse_args(argv)
    if args.size < 1:
        ap.error("--size must be >= 1")
    files = preset_files(args.presets, args.names)
    if not files:
        raise SystemExit(f"gallery: no presets in {args.presets}")
    out = Path(args.out)
    (out / "presets").mkdir(parents=True, exist_ok=True)
    masks = []
    for f in files:
        grey, mask, info = render_preset(f, args.size)
        write_grey(out / "presets" / f"{f.stem}.png", thumbnail(grey, mask))
        masks.append(mask)
        print(f"{f.stem:16s} {info['seconds']:6.2f}s  max {info['max']:.4g}  "
              f"white {info['white']:.3f}  {info['name']}")
    if not args.no_sheet:
        write_grey(out / "gallery.png", contact_sheet(masks))
        print(f"contact sheet: {out / 'gallery.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
