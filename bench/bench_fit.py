# SPDX-License-Identifier: GPL-3.0-or-later
"""Fit quality and time on shared oracle binaries (docs/fitting.md, docs/benchmarks.md).

    .venv/bin/python bench/bench_fit.py [--every K] [--budget S] [--max-evals N] [FILES...]

For each exemplar ``../shared/reference/oracle/<cat>/<name>.png`` (256x256, the authors'
generator, paper domain) with true parameters ``../shared/reference/params/<cat>/<name>.txt``:
the structural distance of the fit to the exemplar, the floor (the true parameters at
shift (37, 53): a second realization), their ratio, the best built-in preset's distance,
and the fit's wall time. Default subset: every 10th file of the sorted list (11 files).
Prints a markdown table and the medians.
"""
from __future__ import annotations

import argparse
import glob
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from addon.core import params_io                      # noqa: E402
from addon.core.fit import binarize, database, fit, quality   # noqa: E402

REF = os.path.join(os.path.dirname(ROOT), "shared", "reference")


def oracle_files(every: int):
    files = sorted(glob.glob(os.path.join(REF, "oracle", "*", "*.png")))
    files = [f for f in files if os.path.basename(os.path.dirname(f)) != "400x400"]
    return files[::every]


def true_params(png: str) -> dict:
    cat = os.path.basename(os.path.dirname(png))
    name = os.path.splitext(os.path.basename(png))[0]
    return params_io.read_paper(os.path.join(REF, "params", cat, name + ".txt"))


def one(png, db, budget, max_evals):
    pixels, channels = binarize.read_exemplar(png)
    t0 = time.monotonic()
    r = fit(pixels, channels, size=256, mask=True, time_budget=budget, db=db,
            max_evals=max_evals)
    seconds = time.monotonic() - t0
    fl = quality.floor(true_params(png), r.binary)
    preset, pname = quality.best_preset(r.binary)
    return r, seconds, fl, preset, pname


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="*")
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--budget", type=float, default=60.0)
    ap.add_argument("--max-evals", type=int, default=None)
    args = ap.parse_args(argv)
    files = args.files or oracle_files(args.every)
    db = database.load()
    print(f"database: {len(db)} entries; budget {args.budget:g} s; "
          f"max evals {args.max_evals}; {len(files)} files", flush=True)
    print("| file | fit | floor | ratio | best preset | beats preset | renders | time (s) |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for png in files:
        r, s, fl, pd, pn = one(png, db, args.budget, args.max_evals)
        name = f"{os.path.basename(os.path.dirname(png))}/{os.path.basename(png)[:-4]}"
        ratio = r.distance / fl if fl > 0 else float("inf")
        rows.append((ratio, r.distance < pd, s))
        print(f"| {name} | {r.distance:.3f} | {fl:.3f} | {ratio:.2f} | {pd:.3f} ({pn}) | "
              f"{'yes' if r.distance < pd else 'no'} | {r.evaluations} | {s:.1f} |", flush=True)
    ratios = np.array([x[0] for x in rows])
    print(f"\nmedian ratio {np.median(ratios):.2f}; beats the best preset on "
          f"{sum(x[1] for x in rows)}/{len(rows)} "
          f"({100 * np.mean([x[1] for x in rows]):.0f} %); time per fit median "
          f"{np.median([x[2] for x in rows]):.1f} s, max {max(x[2] for x in rows):.1f} s")


if __name__ == "__main__":
    main()
