# SPDX-License-Identifier: GPL-3.0-or-later
"""The figure of docs/fitting.md: exemplar | binarised | fitted mask | fitted node render.

    python docs/fitting_figure.py [--budget 30] [--out docs/images/fitting/fits.png]

Rows: shared oracle binaries (``../shared/reference/oracle``, taken as masks) and
*synthetic photos*: a PPTBF structure of our own presets painted as a shaded, noisy,
blurred colour image (no real photo ships with the project or can be fetched offline),
fitted through the photo path (luminance, Otsu, clean-up). Every tile is 256 x 256; the
node render is the fitted PPTBF's raw value (uv domain) normalised by its maximum. 8-bit
RGB PNG; row j = 0 (v = 0) is the bottom row, as the fit sees the image, so the rows are
stacked bottom-up: the first exemplar listed is the bottom row of the file.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from addon.core import params_io                                      # noqa: E402
from addon.core.fit import binarize, database, fit                    # noqa: E402
from addon.core.image_io import _oiio                                 # noqa: E402

SHARED = REPO.parent / "shared" / "reference" / "oracle"
ORACLE = ("cells/111357_seg_scrop", "tilings/bricks_seg_scrop",
          "dots/TexturesCom_Snow0067_2_S_seg_scrop")
PHOTOS = ("cobblestones", "cracks")
N = 256
GAP = 4


def synthetic_photo(preset: str, seed: int = 1) -> np.ndarray:
    """float RGB [j, i, 3]: stones lit from the top left, mortar darker, noise, 3x3 blur."""
    p = params_io.read_preset(REPO / "presets" / f"{preset}.json")
    value = database.render_values(p, N)
    from addon.core.threshold import binary_quantile
    m = binary_quantile(value, p["threshold"]) > 0
    rng = np.random.default_rng(seed)
    shade = 0.55 + 0.35 * (value / np.nanmax(value))
    base = np.where(m, shade, 0.18)[..., None] * np.array([0.85, 0.72, 0.58])
    img = base + rng.normal(0, 0.06, base.shape)
    pad = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    img = sum(pad[j:j + N, i:i + N] for j in range(3) for i in range(3)) / 9
    return np.clip(img, 0, 1)


def tile(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return np.repeat(a[..., None], 3, axis=2) if a.ndim == 2 else a[..., :3]


def row(exemplar_rgb, r) -> np.ndarray:
    from addon.core.evaluators import NumpyEvaluator
    from addon.core.evaluator import domain_zoom
    ev = NumpyEvaluator(r.params, domain_zoom(r.params, N, "uv"))
    value = np.nan_to_num(ev.grid(N, 0, N)[0])
    tiles = [exemplar_rgb, r.binary, r.fitted, value / max(value.max(), 1e-12)]
    gap = np.ones((N, GAP, 3))
    out = []
    for t in tiles:
        out += [tile(t), gap]
    return np.concatenate(out[:-1], axis=1)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=30.0)
    ap.add_argument("--out", default=str(REPO / "docs" / "images" / "fitting" / "fits.png"))
    args = ap.parse_args(argv)
    db = database.load()
    rows = []
    for name in ORACLE:
        pix, ch = binarize.read_exemplar(SHARED / f"{name}.png")
        r = fit(pix, ch, mask=True, time_budget=args.budget, db=db)
        rows.append(row(binarize.grey(pix, ch), r))
        print(f"{name}: distance {r.distance:.3f}", flush=True)
    for name in PHOTOS:
        photo = synthetic_photo(name)
        r = fit(photo, ("R", "G", "B"), time_budget=args.budget, db=db)
        rows.append(row(photo, r))
        print(f"synthetic photo of {name}: distance {r.distance:.3f}", flush=True)
    sheet = []
    for rw in rows:
        sheet += [rw, np.ones((GAP, rw.shape[1], 3))]
    img = np.concatenate(sheet[:-1], axis=0)[::-1]        # row 0 = top of the file
    u8 = np.ascontiguousarray((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8))
    oiio = _oiio()
    out = oiio.ImageOutput.create(args.out)
    out.open(args.out, oiio.ImageSpec(u8.shape[1], u8.shape[0], 3, "uint8"))
    out.write_image(u8)
    out.close()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
