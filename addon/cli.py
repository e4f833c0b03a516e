# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line interface: ``python -m addon render PARAMS --size N --out OUT``.

No bpy needed. Every error is printed on one line to stderr as
``pptbf: error: <message>`` and the exit status is 2 (also for usage errors).
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from .core.errors import OutputError, ParamError
from .core.image_io import FORMATS

PROG = "pptbf"
EXIT_ERROR = 2
MAX_SIZE = 8192
DOMAINS = ("uv", "paper")
THRESHOLD_RULES = ("quantile", "paper")


def _numpy_backend():
    from .core import evaluator
    return evaluator.render


# The one list of render backends: name -> loader returning
# render(params, size, domain=..., tables=...) -> {"pptbf": ..., "random": ...}.
# Later issues add "osl" and "glsl" here.
BACKENDS = {
    "numpy": _numpy_backend,
}

OUTPUTS_HELP = """\
output format (by the extension of --out):
  .npz   float32 'pptbf', float32 'random', uint8 'binary' (0/255), each (N, N);
         row j = y index j, column i: value at (u, v) = (i/N, j/N); not flipped
  .exr   float32 channels 'pptbf', 'random', 'binary' (0.0/1.0)
  .tif   16-bit grey: pptbf / max(pptbf) (like the authors' grey image; NaN -> 0)
  .png   8-bit grey: the binary mask (0/255)
Images are written with the top row first, so row j = 0 (v = 0) is the bottom row
(as Blender's images and the authors' PNGs). Data is non-colour.

threshold rules (the white fraction target is the params' threshold, or --threshold):
  quantile  exactly round(threshold * N * N) white pixels (the largest values)
  paper     the authors' generator post-processing (max normalisation,
            mean-centred remap, 100-bin histogram search; spec section 1.5)
"""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``pptbf: error: ...``, exit status 2)."""

    def error(self, message):  # noqa: D401 - argparse API
        _fail(f"{message} (see '{self.prog} --help')")


def _fail(message: str):
    msg = " ".join(str(message).split())
    sys.stderr.write(f"{PROG}: error: {msg}\n")
    sys.stderr.flush()
    raise SystemExit(EXIT_ERROR)


def _size(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid size {text!r} (an integer)") from None
    if not 1 <= n <= MAX_SIZE:
        raise argparse.ArgumentTypeError(f"size {n} outside [1, {MAX_SIZE}]")
    return n


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m addon",
                     description="PPTBF (Point Process Texture Basis Functions) tools.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    r = sub.add_parser("render", help="render a parameter file to an image or .npz",
                       description="Render a PPTBF parameter file (the paper's 2-line .txt "
                                   "or a .json preset) and its binary structure.",
                       epilog=OUTPUTS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("params", metavar="PARAMS", help="parameter file (.json preset, else the "
                                                    "paper's two-line format)")
    r.add_argument("--size", type=_size, required=True, metavar="N",
                   help="output size N x N pixels")
    r.add_argument("--domain", choices=DOMAINS, default="uv",
                   help="uv: the pattern is fixed on UV [0,1]^2 (zoom 400/resolution); paper: "
                        "like the authors' generator at this size (zoom N/resolution). "
                        "Default: uv")
    r.add_argument("--tables", metavar="DIR",
                   help="folder with permutation.txt and noise.txt (default: the project's "
                        "own tables)")
    r.add_argument("--threshold-rule", choices=THRESHOLD_RULES, default="quantile",
                   help="how the binary mask is made (default: quantile)")
    r.add_argument("--threshold", metavar="T",
                   help="target white fraction in [0, 1] (overrides the params' threshold)")
    r.add_argument("--backend", choices=tuple(BACKENDS), default="numpy",
                   help="evaluator (default: numpy)")
    r.add_argument("--out", required=True, metavar="OUT",
                   help="output file: " + ", ".join(FORMATS))
    r.set_defaults(func=cmd_render)
    return parser


def _check_output(path: str):
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise OutputError(f"cannot write '{path}': unsupported format '{ext or '(none)'}' "
                          f"(use {', '.join(FORMATS)})", path)
    folder = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        why = "is not a folder" if os.path.exists(folder) else "does not exist"
        raise OutputError(f"cannot write '{path}': '{folder}' {why}", path)
    if os.path.isdir(path):
        raise OutputError(f"cannot write '{path}': it is a folder", path)
    return ext


def _threshold_value(args, params) -> float:
    from .core.schema import THRESHOLD, validate_value
    from .core.params_io import NonFiniteError, NotANumberError, parse_float32
    if args.threshold is None:
        return params["threshold"]
    try:
        value = float(parse_float32(args.threshold.strip()))
    except (NonFiniteError, NotANumberError):
        raise ParamError(f"value {args.threshold!r} is not a finite number", file="--threshold",
                         field=THRESHOLD.name) from None
    return validate_value(THRESHOLD, value, "--threshold")


def output_arrays(ext: str, pptbf: np.ndarray, random: np.ndarray, binary: np.ndarray) -> dict:
    """What each output format holds (see ``OUTPUTS_HELP``)."""
    if ext == ".npz":
        return {"pptbf": pptbf, "random": random, "binary": binary}
    if ext == ".exr":
        return {"pptbf": pptbf, "random": random,
                "binary": (binary > 0).astype(np.float32)}
    if ext in (".tif", ".tiff"):
        with np.errstate(all="ignore"):
            finite = np.isfinite(pptbf)
            m = float(pptbf[finite].max()) if finite.any() else 0.0
            grey = pptbf.astype(np.float64) / m if m > 0 else np.zeros(pptbf.shape)
        return {"pptbf": np.where(finite, grey, 0.0)}
    return {"binary": binary}   # .png


def cmd_render(args) -> int:
    from .core import image_io, threshold as thr
    from .core.params_io import read_params
    from .core.tables import load_tables, project_tables

    out = os.fspath(args.out)
    ext = _check_output(out)
    params = read_params(args.params)
    t = _threshold_value(args, params)
    tables = load_tables(args.tables) if args.tables else project_tables()
    try:
        render = BACKENDS[args.backend]()
    except ImportError as ex:
        raise ParamError(f"backend '{args.backend}' is not available ({ex})",
                         file="--backend") from None
    result = render(params, args.size, domain=args.domain, tables=tables)
    pptbf = np.asarray(result["pptbf"], dtype=np.float32)
    random = np.asarray(result["random"], dtype=np.float32)
    if pptbf.shape != (args.size, args.size) or random.shape != pptbf.shape:
        raise RuntimeError(f"backend '{args.backend}' returned shapes {pptbf.shape}, "
                           f"{random.shape}; expected {(args.size, args.size)}")
    if args.threshold_rule == "paper":
        binary = thr.binary_paper(pptbf, t)[0]
    else:
        binary = thr.binary_quantile(pptbf, t)
    image_io.write_outputs(out, output_arrays(ext, pptbf, random, binary))
    white = float(np.count_nonzero(binary)) / binary.size
    print(f"{PROG}: wrote {out} ({args.size}x{args.size}, {args.backend}, domain {args.domain}, "
          f"{args.threshold_rule} threshold {t:.6g}: white fraction {white:.6f})")
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_ERROR
    try:
        return args.func(args)
    except (ParamError, OutputError) as ex:
        _fail(str(ex))
    except OSError as ex:
        where = f"{ex.filename}: " if getattr(ex, "filename", None) else ""
        _fail(f"{where}{ex.strerror or ex}")
    except KeyboardInterrupt:
        _fail("interrupted")
