# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m addon fit EXEMPLAR --out FIT.json`` and ``python -m addon database --out DB``.

``add_parsers(subparsers)`` registers both subcommands on the CLI of ``addon.cli``; errors
are ``ParamError``/``OutputError``, which ``cli.main`` prints on one line (docs/fitting.md).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from .core.errors import OutputError, ParamError

__all__ = ["add_parsers", "cmd_fit", "cmd_database"]

FIT_HELP = """\
The exemplar (any image OpenImageIO reads; grey or colour, alpha ignored) is cropped to
its central square and resampled to --size; the structure is white. FIT.json is a
preset: 'python -m addon render FIT.json --size W --out x.png' (uv domain) shows the
structure over UV [0,1]^2, with the exemplar's white fraction as threshold (Coverage).
Progress goes to stderr; nothing is written when the fit fails.
"""


def _int_in(lo, hi, what):
    def parse(text):
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid {what} {text!r} (an integer)") from None
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"{what} {n} outside [{lo}, {hi}]")
        return n
    return parse


def _seconds(text):
    try:
        s = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid time budget {text!r} (seconds)") from None
    if not 0 < s <= 86400:
        raise argparse.ArgumentTypeError(f"time budget {s:g} outside (0, 86400] seconds")
    return s


def _threshold(text):
    t = str(text).strip().lower()
    if t == "auto":
        return "auto"
    try:
        v = float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid threshold {text!r} (a number in [0, 1] "
                                         f"or 'auto')") from None
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"threshold {v:g} outside [0, 1]")
    return v


def add_parsers(sub) -> None:
    f = sub.add_parser("fit", help="fit PPTBF parameters to an exemplar image (a JSON preset)",
                       description="Estimate a PPTBF preset whose binary structure matches an "
                                   "exemplar image: retrieval from a database of renders, "
                                   "then CMA-ES refinement.",
                       epilog=FIT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("exemplar", metavar="EXEMPLAR", help="image file (PNG, JPEG, EXR, TIFF, ...)")
    f.add_argument("--out", required=True, metavar="FIT.json", help="preset file to write")
    f.add_argument("--size", type=_int_in(32, 2048, "size"), default=256, metavar="N",
                   help="working resolution N x N (default 256)")
    f.add_argument("--mask", action="store_true",
                   help="the image is a binary structure: used as is (> 0.5), no clean-up")
    f.add_argument("--threshold", type=_threshold, default="auto", metavar="T|auto",
                   help="grey level in [0, 1] separating structure from background "
                        "(default auto: Otsu)")
    f.add_argument("--backend", choices=("auto", "numpy", "glsl"), default="auto",
                   help="evaluator of the refinement (default auto: glsl where available)")
    f.add_argument("--time-budget", type=_seconds, default=60.0, metavar="S",
                   help="wall-clock budget of the fit in seconds (default 60)")
    f.add_argument("--max-evals", type=_int_in(1, 10 ** 6, "max-evals"), default=None,
                   metavar="N", help="cap on refinement renders (a result independent of the "
                                     "machine's speed)")
    f.add_argument("--seed", type=_int_in(0, 2 ** 31 - 1, "seed"), default=0,
                   help="seed of CMA-ES (default 0)")
    f.add_argument("--database", metavar="DB", default=None,
                   help="fit database (default: the one shipped with the extension)")
    f.add_argument("--quiet", action="store_true", help="no progress on stderr")
    f.set_defaults(func=cmd_fit)

    d = sub.add_parser("database", help="build the fit database (descriptors of PPTBF renders)",
                       description="Render sampled parameter sets (every tiling, window shape "
                                   "and feature mode) and the built-in presets, and store their "
                                   "descriptors for 'fit'. Same seed, count and size: the same "
                                   "file.")
    d.add_argument("--count", type=_int_in(0, 10 ** 7, "count"), default=2000, metavar="N",
                   help="sampled parameter sets (default 2000, as shipped; the presets are added)")
    d.add_argument("--out", required=True, metavar="DB", help="output file (.npz)")
    d.add_argument("--seed", type=_int_in(0, 2 ** 31 - 1, "seed"), default=0,
                   help="seed of the sampler (default 0)")
    d.add_argument("--size", type=_int_in(16, 1024, "size"), default=None, metavar="N",
                   help="render size N x N (default 64)")
    d.add_argument("--jobs", type=_int_in(1, 256, "jobs"), default=1, metavar="J",
                   help="local worker processes (default 1)")
    d.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="render the chunks as tasks on the Dask cluster at ADDRESS "
                        "(tcp://HOST:8786), or 'local' (docs/cluster.md)")
    d.add_argument("--workers", type=_int_in(1, 4096, "workers"), default=None, metavar="N",
                   help="worker processes of --scheduler local (default: one per CPU)")
    d.add_argument("--quiet", action="store_true", help="no progress on stderr")
    d.set_defaults(func=cmd_database)


def _check_out(path: str, ext: str) -> str:
    path = os.fspath(path)
    if not path.lower().endswith(ext):
        raise OutputError(f"cannot write '{path}': the output must be a {ext} file", path)
    from .core.atomic import check_target
    return check_target(path)


class _Progress:
    """One stderr line per message, at most every half second (and the last one)."""

    def __init__(self, quiet):
        self.quiet, self.t0, self.last = quiet, time.monotonic(), -1.0

    def __call__(self, fraction, message):
        now = time.monotonic()
        if self.quiet or (now - self.last < 0.5 and fraction < 1.0):
            return
        self.last = now
        sys.stderr.write(f"pptbf fit: {100 * fraction:5.1f} % {now - self.t0:6.1f} s  {message}\n")
        sys.stderr.flush()


def cmd_fit(args) -> int:
    from .core import params_io
    from .core.fit import binarize, fit
    out = _check_out(args.out, ".json")
    pixels, channels = binarize.read_exemplar(args.exemplar)
    r = fit(pixels, channels, size=args.size, mask=args.mask, threshold=args.threshold,
            backend=args.backend, time_budget=args.time_budget, seed=args.seed,
            db=args.database, progress=_Progress(args.quiet), max_evals=args.max_evals,
            where=os.fspath(args.exemplar))
    name = os.path.splitext(os.path.basename(out))[0]
    desc = (f"Fitted to {os.path.basename(os.fspath(args.exemplar))}: structural distance "
            f"{r.distance:.4f} at {args.size}x{args.size}")
    params_io.write_preset(out, r.params, name=name, description=desc)
    print(f"pptbf: wrote {out} (distance {r.distance:.4f}, coverage {r.coverage:.4f}, "
          f"{r.evaluations} renders on {r.backend}, {r.seconds:.1f} s)")
    return 0


def cmd_database(args) -> int:
    from .core.fit import database
    out = _check_out(args.out, ".npz")
    size = args.size or database.DEFAULT_SIZE
    t0 = time.monotonic()

    def progress(done, total):
        if not args.quiet:
            sys.stderr.write(f"pptbf database: {done}/{total} renders, "
                             f"{time.monotonic() - t0:.1f} s\n")
            sys.stderr.flush()

    if args.scheduler is not None or args.workers is not None:
        summary = _database_on_cluster(args, out, size, progress)
    elif args.jobs > 1:
        import multiprocessing
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            summary = database.build(args.count, out, args.seed, size, pool.imap, progress)
    else:
        summary = database.build(args.count, out, args.seed, size, None, progress)
    print(f"pptbf: wrote {out} ({summary['valid']} of {summary['entries']} entries usable, "
          f"{summary['bytes'] / 1e6:.2f} MB, {time.monotonic() - t0:.1f} s)")
    return 0


def _database_on_cluster(args, out, size, progress) -> dict:
    """The chunks as Dask tasks (addon/cluster.py); cluster problems are one-line errors."""
    from . import cluster
    from .core.fit import database
    if args.workers is not None and args.scheduler != "local":
        raise ParamError("needs --scheduler local (a running cluster has its own workers)",
                         file="--workers")
    if args.jobs > 1:
        raise ParamError("local processes cannot be combined with --scheduler", file="--jobs")
    try:
        with cluster.client_for(args.scheduler, args.workers) as client:
            return database.build(args.count, out, args.seed, size, cluster.dask_map(client),
                                  progress)
    except cluster.ClusterError as ex:
        raise ParamError(str(ex), file="--scheduler") from None
