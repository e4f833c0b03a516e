# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line interface: ``python -m addon render PARAMS --size N --out OUT`` and
``python -m addon bake (--preset NAME | --params FILE | --jobs FILE) ...``.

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
BACKEND_NAMES = ("auto", "numpy", "glsl", "osl")


def _open_backend(name, params, zoom, tables, where="--backend"):
    """``(evaluator, backend name)`` of ``backends.resolve(name)``; a one-line ParamError when
    the backend cannot run here."""
    from . import backends
    try:
        cls, chosen = backends.resolve(name)
        return cls(params, zoom, tables), chosen
    except backends.BackendUnavailable as ex:
        raise ParamError(str(ex), file=where) from None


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


MAX_ERROR = 1000   # characters of an error line (a huge bad token must not flood the terminal)


def _fail(message: str):
    msg = " ".join(str(message).split())
    if len(msg) > MAX_ERROR:
        msg = msg[:MAX_ERROR - 3] + "..."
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


def _bake_size(text: str) -> int:
    from .core.bake import MAX_SIZE as BAKE_MAX
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid size {text!r} (an integer)") from None
    if not 1 <= n <= BAKE_MAX:
        raise argparse.ArgumentTypeError(f"size {n} outside [1, {BAKE_MAX}]")
    return n


BAKE_HELP = """\
outputs (--outputs, comma separated; one file each, single-channel unless noted):
  pptbf        the raw PPTBF value (integer formats: value / max, max in 'PPTBF:scale')
  random       the per-cell random value in [0, 1]
  equalized    rank of each value in the image's distribution, in [0, 1]
  mask         binary structure, white fraction = the params' threshold
  mask@C       ... at coverage C (0..1): file label mask_030 for 0.3
  mask_aa[@C]  anti-aliased mask (2x2 supersamples per edge pixel, averaged)
  cell_id        the cell's integer id (float formats; png/tif 16: id mod 65536;
                 refused in 8-bit and half)
  cell_position  the cell's point in UV space, RGB = (x, y, 0) (integer: mod 1)
  cell_uv        the pixel relative to its cell's point, RGB = (x, y, 0)
  edge_distance  distance to the cell's border in Cell UV units, 0 on it
  (the cell outputs: docs/cells.md)

formats and depths: exr half|float (default float), png 8|16 (default 8),
tif 8|16|float (default 16). Files: OUT/TEMPLATE.EXT, TEMPLATE fields {name},
{output}, {size} (default {name}_{output}). Top row first (v = 0 is the bottom
row). EXR files carry colorInteropID "data" (Blender loads them as Non-Color);
set PNG/TIFF images to Non-Color in Blender.

--seamless snaps rotation (90 degree steps), zoom, aspect ratio and turbulence
frequency so that the UV square is one period, and prints what moved. A preset
saved with "tileable": true (the node's Tileable option) bakes seamless unless
--no-seamless is given.

--jobs FILE: a JSON list of jobs, each an object with the fields preset | params,
size, outputs, out and optionally backend, seamless, format, depth, template,
name, domain, tables, tile_rows, aa_samples (relative paths are relative to the
jobs file). Every job is baked even when another fails; the exit status is 2 if
any failed. See docs/baking.md.

--scheduler tcp://HOST:PORT runs each job as a task on that Dask cluster; --scheduler
local --workers N on a local one (paths on storage the workers share; docs/cluster.md).
"""

JOB_FIELDS = ("preset", "params", "size", "outputs", "out", "backend", "seamless", "format",
              "depth", "template", "name", "domain", "tables", "tile_rows", "aa_samples")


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
    r.add_argument("--backend", choices=BACKEND_NAMES, default="auto",
                   help="evaluator: auto (default: glsl where an OpenGL 4.3 context is "
                        "available, else numpy), numpy, glsl or osl")
    r.add_argument("--out", required=True, metavar="OUT",
                   help="output file: " + ", ".join(FORMATS))
    r.set_defaults(func=cmd_render)

    b = sub.add_parser("bake", help="bake PPTBF maps (masks, equalized, random, ...) to image files",
                       description="Bake a preset or parameter file to one image file per output, "
                                   "in bounded memory (up to 16384x16384).",
                       epilog=BAKE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = b.add_mutually_exclusive_group(required=True)
    src.add_argument("--preset", metavar="NAME",
                     help="a built-in preset (presets/NAME.json) or one saved from Blender's "
                          "PPTBF panel (see 'presets')")
    src.add_argument("--params", metavar="FILE", help="parameter file (.json preset or the "
                                                      "paper's two-line .txt)")
    src.add_argument("--jobs", metavar="FILE", help="JSON file with a list of bake jobs")
    b.add_argument("--size", type=_bake_size, metavar="N", help="output size N x N pixels")
    b.add_argument("--outputs", metavar="LIST", help="comma-separated outputs, e.g. "
                                                     "mask,mask@0.3,random,cell_id (all: "
                                                     "see below)")
    b.add_argument("--out", metavar="DIR", help="output folder (created if missing)")
    b.add_argument("--backend", metavar="NAME", default=None,
                   help="evaluator: auto (default: glsl where an OpenGL 4.3 context is "
                        "available, else numpy), numpy, glsl or osl")
    b.add_argument("--seamless", action=argparse.BooleanOptionalAction, default=None,
                   help="tileable maps: snap the parameters to the nearest periodic ones "
                        "(default: on for a preset saved with \"tileable\": true)")
    b.add_argument("--format", metavar="FMT", default=None, help="exr (default), png or tif")
    b.add_argument("--depth", metavar="D", default=None, help="8, 16, half or float")
    b.add_argument("--template", metavar="T", default=None,
                   help="file name template (default {name}_{output})")
    b.add_argument("--name", metavar="NAME", default=None,
                   help="{name} in the template (default: the preset or file name)")
    b.add_argument("--domain", choices=DOMAINS, default=None,
                   help="uv (default): pattern fixed on UV; paper: zoom N/resolution")
    b.add_argument("--tables", metavar="DIR", default=None,
                   help="folder with permutation.txt and noise.txt (default: project tables)")
    b.add_argument("--tile-rows", type=int, metavar="R", default=None,
                   help="rows per band (default: 262144 pixels per band)")
    b.add_argument("--aa-samples", type=int, choices=(2, 4), default=None,
                   help="mask_aa supersamples per axis (default 2)")
    b.add_argument("--quiet", action="store_true", help="no progress on stderr")
    b.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="with --jobs: run each job as a task on the Dask cluster at ADDRESS "
                        "(tcp://HOST:8786), or 'local' for a local cluster (docs/cluster.md)")
    b.add_argument("--workers", type=int, metavar="N", default=None,
                   help="worker processes of --scheduler local (default: one per CPU)")
    b.set_defaults(func=cmd_bake)

    ls = sub.add_parser("presets", help="list the presets --preset finds (built-in and user)",
                        description="List the built-in presets and those saved from Blender's "
                                    "PPTBF panel (the extension's user folder of every Blender "
                                    "version, newest first; $PPTBF_PRESETS folders first).")
    ls.set_defaults(func=cmd_presets)
    from . import fit_cli
    fit_cli.add_parsers(sub)          # fit, database (docs/fitting.md)
    return parser


def _check_output(path: str):
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise OutputError(f"cannot write '{path}': unsupported format '{ext or '(none)'}' "
                          f"(use {', '.join(FORMATS)})", path)
    folder = os.path.dirname(path) or "."
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise OutputError(f"cannot write '{path}': '{folder}' is not a folder", path)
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


def _params_source(text: str) -> str:
    """A parameter file path, or -- when no such file exists and it looks like a name -- the
    preset of that name (``render bricks``), by the same rule as ``--preset``."""
    if os.path.exists(text) or os.sep in text or "/" in text:
        return text
    from .core import preset_paths
    return preset_paths.find(text) or text


def cmd_render(args) -> int:
    from .core import image_io, threshold as thr
    from .core.params_io import read_params
    from .core.tables import load_tables, project_tables

    out = os.fspath(args.out)
    ext = _check_output(out)
    params = read_params(_params_source(args.params))
    t = _threshold_value(args, params)
    tables = load_tables(args.tables) if args.tables else project_tables()
    from .core.evaluator import domain_zoom
    from .core.evaluators import render_grid
    ev, backend = _open_backend(args.backend, params, domain_zoom(params, args.size, args.domain),
                                tables)
    try:
        result = render_grid(ev, args.size, 0.0)     # the reference sampler: (i/N, j/N)
    finally:
        ev.close()
    pptbf, random = result["pptbf"], result["random"]
    if args.threshold_rule == "paper":
        binary = thr.binary_paper(pptbf, t)[0]
    else:
        binary = thr.binary_quantile(pptbf, t)
    with _out_folder(os.path.dirname(out) or "."):
        image_io.write_outputs(out, output_arrays(ext, pptbf, random, binary))
    white = float(np.count_nonzero(binary)) / binary.size
    print(f"{PROG}: wrote {out} ({args.size}x{args.size}, {backend}, domain {args.domain}, "
          f"{args.threshold_rule} threshold {t:.6g}: white fraction {white:.6f})")
    return 0


# ----------------------------------------------------------------------------------- bake

def preset_dirs() -> list:
    """Folders searched by ``--preset NAME``, in order: the project's presets/, then the
    folders of the presets saved from Blender's PPTBF panel (``core.preset_paths``)."""
    from .core import preset_paths
    return preset_paths.preset_dirs()


def find_preset(name: str, where: str = "--preset") -> str:
    """Path of preset NAME (built-in ``presets/NAME.json``, else a user preset of that file
    stem or display name); ParamError (located at ``where``) listing the known ones."""
    from .core import preset_paths
    from .core.errors import token
    n = str(name).strip()
    if n.lower().endswith(".json"):
        n = n[:-5]
    if not n or any(sep in n for sep in ("/", "\\", os.sep)) or n in (".", ".."):
        raise ParamError(f"invalid preset name {token(name)} (a name like 'bricks'; use --params "
                         f"for a file)", file=where)
    path = preset_paths.find(n)
    if path is not None:
        return path
    listing = ", ".join(sorted({stem for stem, _src, _p in preset_paths.list_presets()})) or "none"
    raise ParamError(f"preset {token(n)} not found in {', '.join(preset_dirs())} (available: "
                     f"{listing})", file=where)


def cmd_presets(args) -> int:
    """``presets``: every preset the CLI can bake, with where it comes from."""
    from .core import preset_paths
    rows = preset_paths.list_presets()
    width = max([len(stem) for stem, _s, _p in rows] + [4])
    for stem, source, path in rows:
        print(f"{stem:{width}s}  {source:7s}  {path}")
    return 0


class _JobError(Exception):
    """A bad job description (one line)."""


def _bake_backend(name):
    """``(evaluator class, chosen name)`` for a job's backend (None: auto)."""
    from . import backends
    try:
        return backends.resolve(name)
    except backends.BackendUnavailable as ex:
        raise _JobError(str(ex)) from None


class _ProgressPrinter:
    """progress(fraction, message) -> 'pptbf: NAME: 35% evaluating ...' lines on stderr."""

    def __init__(self, label: str, quiet: bool = False, step: int = 5):
        self.label, self.quiet, self.step = label, quiet, step
        self.last = -step
        self.word = None

    def __call__(self, fraction, message):
        if self.quiet:
            return
        pct = int(fraction * 100 + 1e-9)
        word = str(message).split(" ")[0]
        if pct >= self.last + self.step or (word != self.word and pct > self.last) or \
                (pct == 100 and self.last < 100):
            self.last, self.word = pct, word
            sys.stderr.write(f"{PROG}: {self.label}: {pct:3d}% {message}\n")
            sys.stderr.flush()


def _job_value(job, key, kind, where):
    v = job.get(key)
    if v is None:
        return None
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            if isinstance(v, str) and v.strip().isdigit():
                return int(v)
            raise _JobError(f"{where}: '{key}' must be an integer, got {v!r}")
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise _JobError(f"{where}: '{key}' must be true or false, got {v!r}")
        return v
    if kind == "str":
        if not isinstance(v, (str, int)) or isinstance(v, bool):
            raise _JobError(f"{where}: '{key}' must be a string, got {v!r}")
        return str(v)
    if kind == "outputs":
        if isinstance(v, str) or (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            return v
        raise _JobError(f"{where}: 'outputs' must be a list of names or a comma-separated "
                        f"string, got {v!r}")
    raise AssertionError(kind)


def run_bake_job(job: dict, where: str = "bake", base_dir: str | None = None,
                 quiet: bool = False, cancel=None):
    """Run one job dict (fields JOB_FIELDS); returns the BakeResult. Errors: _JobError and
    the core's ParamError / OutputError / BakeError."""
    from .core import bake as bk
    from .core.params_io import read_params, read_tileable
    from .core.tables import load_tables, project_tables

    if not isinstance(job, dict):
        raise _JobError(f"{where}: a job must be a JSON object, got {type(job).__name__}")
    unknown = [k for k in job if k not in JOB_FIELDS]
    if unknown:
        raise _JobError(f"{where}: unknown field '{unknown[0]}' (fields: {', '.join(JOB_FIELDS)})")

    def path(p):
        return p if base_dir is None or os.path.isabs(p) else os.path.join(base_dir, p)

    preset = _job_value(job, "preset", "str", where)
    pfile = _job_value(job, "params", "str", where)
    if (preset is None) == (pfile is None):
        raise _JobError(f"{where}: give exactly one of 'preset' and 'params'")
    for key in ("size", "outputs", "out"):
        if job.get(key) is None:
            raise _JobError(f"{where}: missing '{key}'")
    size = _job_value(job, "size", "int", where)
    outputs = _job_value(job, "outputs", "outputs", where)
    out = path(_job_value(job, "out", "str", where))
    at = "--preset" if where == "bake" else f"{where}: 'preset'"
    source = find_preset(preset, at) if preset is not None else path(pfile)
    params = read_params(source)
    seamless = _job_value(job, "seamless", "bool", where)
    if seamless is None:     # a preset saved with "tileable": true bakes seamless by default
        seamless = read_tileable(source)
    name = _job_value(job, "name", "str", where)
    if name is None:     # the file's stem: --preset Bricks / bricks.json both name files "bricks"
        stem = os.path.splitext(os.path.basename(source))[0]
        name = "".join("_" if ord(ch) < 32 or ord(ch) == 127 else ch for ch in stem)
    backend, backend_name = _bake_backend(_job_value(job, "backend", "str", where))
    tables_dir = _job_value(job, "tables", "str", where)
    tables = load_tables(path(tables_dir)) if tables_dir else project_tables()
    kw = dict(name=name)
    for key, kind in (("domain", "str"), ("tile_rows", "int"), ("aa_samples", "int")):
        val = _job_value(job, key, kind, where)
        if val is not None:
            kw[key] = val
    label = where if where != "bake" else name
    with _out_folder(out):
        result = bk.bake(params, size, outputs, out,
                         template=_job_value(job, "template", "str", where) or bk.DEFAULT_TEMPLATE,
                         fmt=_job_value(job, "format", "str", where) or "exr",
                         depth=_job_value(job, "depth", "str", where),
                         seamless=seamless,
                         backend=backend, tables=tables,
                         progress=_ProgressPrinter(label, quiet), cancel=cancel, **kw)
    result.backend = backend_name
    return result


class _out_folder:
    """Create a missing output folder (and its parents) for a bake; remove the folders it made
    again if the bake fails, so that a failed bake leaves nothing behind."""

    def __init__(self, folder):
        self.folder = os.fspath(folder)
        self.made = []

    def __enter__(self):
        missing, d = [], os.path.abspath(self.folder) if self.folder else ""
        while d and not os.path.exists(d):
            missing.append(d)
            d = os.path.dirname(d)
        for m in reversed(missing):
            try:
                os.mkdir(m)
            except OSError as ex:
                self.__exit__(OSError, ex, None)
                raise OutputError(f"cannot create output folder '{self.folder}': "
                                  f"{ex.strerror or ex}", self.folder, ex.errno) from None
            self.made.append(m)
        return self

    def __exit__(self, kind, value, tb):
        if kind is not None:
            for m in reversed(self.made):
                try:
                    os.rmdir(m)
                except OSError:
                    break
        return False


def _report(result, name):
    moved = result.moved
    if result.seamless:
        if moved:
            parts = [f"{k} {_num(a)} -> {_num(b)}" for k, (a, b) in moved.items()]
            print(f"{PROG}: {name}: seamless: moved " + ", ".join(parts))
        else:
            print(f"{PROG}: {name}: seamless: no parameter moved")
    for label, path in result.files.items():
        st = result.stats.get(label, {})
        extra = ""
        if "white_fraction" in st:
            extra = f" (coverage {st['coverage']:.6g}: white fraction {st['white_fraction']:.6f})"
        elif "mean" in st:
            extra = f" (coverage {st['coverage']:.6g}: mean {st['mean']:.6f})"
        print(f"{PROG}: wrote {path}{extra}")
    depth = result.depth if isinstance(result.depth, str) else f"{result.depth}-bit"
    print(f"{PROG}: baked {name} ({result.size}x{result.size}, {result.backend}, {result.format} "
          f"{depth}, {len(result.files)} files) in {result.seconds:.1f} s")
    sys.stdout.flush()


def _num(x) -> str:
    return f"{float(x):.6g}"


def _args_job(args) -> dict:
    job = {}
    for key in JOB_FIELDS:
        val = getattr(args, key, None)
        if val is not None:
            job[key] = val
    return job


def _load_jobs(path):
    import json
    try:
        with open(path, encoding="utf-8-sig") as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise ParamError("cannot read jobs file: no such file", file=path) from None
    except IsADirectoryError:
        raise ParamError("cannot read jobs file: it is a folder", file=path) from None
    except json.JSONDecodeError as ex:
        raise ParamError(f"not valid JSON: {ex.msg} (column {ex.colno})", file=path,
                         line=ex.lineno) from None
    except (OSError, UnicodeDecodeError) as ex:
        raise ParamError(f"cannot read jobs file: {getattr(ex, 'strerror', None) or ex}",
                         file=path) from None
    if isinstance(doc, dict) and set(doc) == {"jobs"}:
        doc = doc["jobs"]
    if not isinstance(doc, list):
        raise ParamError("a jobs file holds a JSON list of jobs", file=path)
    if not doc:
        raise ParamError("the jobs list is empty", file=path)
    return doc


def job_tag(i: int, job) -> str:
    """'job 3 (bricks)': how job i of a jobs file is named in every line about it."""
    label = None
    if isinstance(job, dict):
        label = job.get("name") or job.get("preset")
        if not label and job.get("params"):
            label = os.path.splitext(os.path.basename(str(job["params"])))[0]
    return f"job {i} ({label})" if label else f"job {i}"


def job_error_message(tag: str, ex: Exception) -> str:
    """The one-line error of a failed job (also for jobs run on a cluster worker)."""
    from .core.bake import BakeError
    msg = " ".join(str(ex).split())
    if not isinstance(ex, (_JobError, BakeError, ParamError, OutputError, ValueError)):
        return f"{tag}: {type(ex).__name__}: {msg}"
    return msg if msg.startswith(tag) else f"{tag}: {msg}"


def _check_cluster_args(args):
    if args.workers is not None and args.scheduler != "local":
        _fail("--workers needs --scheduler local (a running cluster has its own workers)")
    if args.workers is not None and args.workers < 1:
        _fail(f"--workers must be at least 1, got {args.workers}")
    if args.scheduler is not None and args.jobs is None:
        _fail("--scheduler needs --jobs (a jobs file; each job becomes one task)")


def cmd_bake(args) -> int:
    from .core.bake import BakeCancelled, BakeError
    errors = (_JobError, BakeError, ParamError, OutputError, ValueError)
    _check_cluster_args(args)
    if args.jobs is None:
        missing = [f"--{k}" for k in ("size", "outputs", "out") if getattr(args, k) is None]
        if missing:
            _fail(f"bake needs {', '.join(missing)} (see 'python -m addon bake --help')")
        job = _args_job(args)
        source = args.params if args.preset is None else args.preset
        name = args.name or os.path.splitext(os.path.basename(source))[0] or source
        try:
            result = run_bake_job(job, quiet=args.quiet)
        except BakeCancelled:
            _fail("bake cancelled")
        except errors as ex:
            _fail(str(ex))
        _report(result, name)
        return 0

    given = [f"--{k.replace('_', '-')}" for k in JOB_FIELDS
             if k not in ("preset", "params") and getattr(args, k, None) is not None]
    if given:
        _fail(f"--jobs cannot be combined with {', '.join(given)} (put them in the jobs file)")
    jobs = _load_jobs(args.jobs)
    base = os.path.dirname(os.path.abspath(args.jobs))
    if args.scheduler is not None:
        from . import cluster
        try:
            failed = cluster.bake_jobs(jobs, base, args.scheduler, args.workers)
        except cluster.ClusterError as ex:
            _fail(str(ex))
        jobs_done(jobs, failed)
        return 0
    failed = []
    for i, job in enumerate(jobs, 1):
        tag = job_tag(i, job)
        try:
            result = run_bake_job(job, where=tag, base_dir=base, quiet=args.quiet)
        except (BakeCancelled, KeyboardInterrupt):
            raise
        except Exception as ex:   # noqa: BLE001 - a failing job must not stop the others
            sys.stderr.write(f"{PROG}: error: {job_error_message(tag, ex)}\n")
            sys.stderr.flush()
            failed.append(i)
            continue
        _report(result, tag)
    jobs_done(jobs, failed)
    return 0


def jobs_done(jobs, failed):
    """The last line of a jobs run; exit status 2 when any job failed."""
    if failed:
        _fail(f"{len(failed)} of {len(jobs)} jobs failed (job {', '.join(map(str, failed))})")
    print(f"{PROG}: {len(jobs)} jobs baked")
    return 0


class _Signalled(KeyboardInterrupt):
    """SIGTERM / SIGHUP, raised where the process is so that the same cleanup as Ctrl-C runs."""


def _on_signal(signum, frame):
    import signal
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)   # a second signal must not cut the cleanup short
    raise _Signalled(signal.Signals(signum).name)


def _install_signal_handlers() -> dict:
    """SIGTERM and SIGHUP -> ``_Signalled``; returns the previous handlers."""
    import signal
    old = {}
    try:
        for s in (signal.SIGTERM, signal.SIGHUP):
            old[s] = signal.signal(s, _on_signal)
    except ValueError:   # not the main thread (main() called from a thread): keep the defaults
        pass
    return old


def main(argv=None) -> int:
    import signal
    old = _install_signal_handlers()
    try:
        return _main(argv)
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _main(argv=None) -> int:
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
    except _Signalled as ex:
        _fail(f"interrupted by {ex}")
    except KeyboardInterrupt:
        _fail("interrupted")
    except Exception as ex:  # noqa: BLE001 - the bake engine's own errors
        from .core.bake import BakeCancelled, BakeError
        if isinstance(ex, (BakeError, BakeCancelled)):
            _fail(str(ex))
        if os.environ.get("PPTBF_DEBUG"):
            raise
        _fail(f"internal error: {type(ex).__name__}: {ex} (set PPTBF_DEBUG=1 for the traceback)")
