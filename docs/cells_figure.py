# SPDX-License-Identifier: GPL-3.0-or-later
"""The pictures of docs/cells.md, from the numpy evaluator's cell outputs:

    python docs/cells_figure.py [--size 320] [--out docs/images/cells]

* ``palette.png``: a tile floor -- preset Tiles, each tile coloured from a six-colour palette
  picked by a hash of its Cell ID, grout and a bevel from Edge Distance (what a White Noise ->
  Color Ramp on Cell ID and a Map Range on Edge Distance do in a material);
* ``bombing.png``: image bombing -- preset Pebbles, a small drawn picture (an arrow and the
  letter F) placed in every cell by Cell UV, turned by the cell's Random and scaled to fit,
  over the cell's Edge Distance as a faint background.

8-bit RGB PNGs; row j = 0 (v = 0) is the bottom row, so the arrays are flipped on writing.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from addon.core import evaluator, params_io                          # noqa: E402
from addon.core.evaluators import grid_coords                       # noqa: E402
from addon.core.image_io import _oiio                               # noqa: E402

PALETTE = np.array([[0.80, 0.45, 0.30], [0.70, 0.62, 0.50], [0.55, 0.35, 0.25],
                    [0.85, 0.75, 0.60], [0.45, 0.50, 0.52], [0.65, 0.30, 0.22]])
GROUT = np.array([0.85, 0.84, 0.80])


def cells_of(preset: str, size: int):
    p = params_io.read_preset(REPO / "presets" / f"{preset}.json")
    u, v = grid_coords(size, 0, size, 0.5)
    _, random, ch = evaluator.evaluate(p, u, v, evaluator.domain_zoom(p, size), cells=True)
    return random, ch


def smoothstep(a, b, x):
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def mix32(k):
    """A 32-bit integer hash (murmur3's finaliser): neighbouring ids get unrelated values,
    as Blender's White Noise gives them."""
    h = (k.astype(np.uint64) * np.uint64(0x9E3779B1)) & np.uint64(0xFFFFFFFF)
    h ^= h >> np.uint64(16)
    h = (h * np.uint64(0x85EBCA6B)) & np.uint64(0xFFFFFFFF)
    h ^= h >> np.uint64(13)
    h = (h * np.uint64(0xC2B2AE35)) & np.uint64(0xFFFFFFFF)
    h ^= h >> np.uint64(16)
    return h.astype(np.int64)


def palette_floor(size: int) -> np.ndarray:
    _, ch = cells_of("tiles", size)
    cell_id, edge = ch[0].astype(np.int64), ch[5]
    pick = mix32(cell_id) % len(PALETTE)                     # a hash of the id -> colour
    colour = PALETTE[pick]
    bevel = 0.75 + 0.25 * smoothstep(0.02, 0.10, edge)       # darker towards the joint
    tile = smoothstep(0.012, 0.02, edge)[..., None]          # grout where the edge is near
    return tile * colour * bevel[..., None] + (1 - tile) * GROUT


def picture(n: int = 64) -> np.ndarray:
    """An RGBA n x n drawing: a red arrow pointing up-right and a blue F (asymmetric, so the
    turn and any mirror show)."""
    y, x = (np.mgrid[0:n, 0:n] + 0.5) / n
    img = np.zeros((n, n, 4))
    shaft = (np.abs(y - x) < 0.06) & (x > 0.15) & (x < 0.7)
    head = (x < 0.85) & (y < 0.85) & (x + y > 1.25) & (np.abs(x - y) < 0.85 - np.maximum(x, y) + 0.2)
    arrow = shaft | head
    F = ((x > 0.12) & (x < 0.2) & (y > 0.45) & (y < 0.88)) | \
        ((y > 0.8) & (y < 0.88) & (x > 0.12) & (x < 0.42)) | \
        ((y > 0.63) & (y < 0.7) & (x > 0.12) & (x < 0.34))
    img[arrow] = [0.85, 0.15, 0.10, 1.0]
    img[F & ~arrow] = [0.10, 0.25, 0.80, 1.0]
    return img


def bombing(size: int) -> np.ndarray:
    random, ch = cells_of("pebbles", size)
    img = picture()
    n = img.shape[0]
    a = 2 * np.pi * random                                    # turn per cell from Random
    du, dv = ch[3] - 0.5, ch[4] - 0.5
    scale = 1.6                                               # picture: 1/1.6 of the cell's box
    x = 0.5 + scale * (np.cos(a) * du + np.sin(a) * dv)
    y = 0.5 + scale * (-np.sin(a) * du + np.cos(a) * dv)
    inside = (x >= 0) & (x < 1) & (y >= 0) & (y < 1)
    i = np.clip((x * n).astype(int), 0, n - 1)
    j = np.clip((y * n).astype(int), 0, n - 1)
    texel = np.where(inside[..., None], img[j, i], 0.0)
    ground = 0.55 + 0.4 * smoothstep(0.0, 0.25, ch[5])[..., None] * np.array([1.0, 0.95, 0.85])
    alpha = texel[..., 3:]
    return alpha * texel[..., :3] + (1 - alpha) * ground


def write_png(path: Path, rgb: np.ndarray) -> None:
    oiio = _oiio()
    u8 = np.ascontiguousarray(np.clip(np.rint(rgb[::-1] * 255), 0, 255).astype(np.uint8))
    path.parent.mkdir(parents=True, exist_ok=True)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(u8.shape[1], u8.shape[0], 3, "uint8"))
    out.write_image(u8)
    out.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=320)
    ap.add_argument("--out", default=str(REPO / "docs" / "images" / "cells"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    write_png(out / "palette.png", palette_floor(args.size))
    write_png(out / "bombing.png", bombing(args.size))
    print(f"wrote {out / 'palette.png'} and {out / 'bombing.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
