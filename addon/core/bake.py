# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake engine: PPTBF maps to image files, in bounded memory (no bpy).

``bake(params, size, outputs, out_dir, ...) -> BakeResult`` evaluates the PPTBF over
the UV square in bands of full rows ("rows of tiles"), streams every output to its
own single-channel image file, and renames all files into place only when every
output succeeded (see ``docs/baking.md``).

Outputs (``parse_outputs``)
---------------------------
``pptbf``          the raw value (float formats); integer formats store value / max
                   (the max is in the file's ``PPTBF:scale`` attribute)
``random``         the per-cell random value in [0, 1] (spec §6.6)
``equalized``      E(x): the fraction of the image's values strictly below x, in [0, 1)
                   (the empirical CDF; ties share a value; as the node's Equalized output)
``mask``           binary mask, white fraction = the params' threshold (coverage)
``mask@C``         ... at coverage C in [0, 1]; file label ``mask_030`` for 0.3
``mask_aa[@C]``    anti-aliased mask: 2x2 (or 4x4) supersamples per pixel thresholded
                   at the value of the full-resolution mask and averaged
``cell_id``        the cell's integer id (< 2^24; float formats; 16-bit: id mod 65536)
``cell_position``  the cell's point in UV space (x, y, 0: three channels; integer formats:
                   the position mod 1, the UV square's repeat)
``cell_uv``        the pixel relative to its cell's point, (0.5, 0.5) there (x, y, 0)
``edge_distance``  the distance to the cell's border in Cell UV units (0 on it)

The cell outputs (``docs/cells.md``) make the engine open its evaluator with
``cells=True``; no other output does, so other bakes are unchanged.

Distribution-dependent outputs (masks, equalized, mask_aa, pptbf in integer
formats) need the whole image first: pass A evaluates and keeps the raw values in
a scratch file next to the outputs plus a 2^24-bin histogram of their float32 bit
patterns; pass B refines the threshold bins to the exact float32 value; pass D
reads the scratch band by band and writes those outputs. The masks are bitwise the
masks of ``threshold.binary_quantile`` on the whole image (same ties rule).
"""
from __future__ import annotations

import math
import os
import secrets
import string
import time
from dataclasses import dataclass, field

import numpy as np

from . import atomic, periodic
from .errors import OutputError
from .evaluators import Evaluator, NumpyEvaluator, check_result

F32 = np.float32

__all__ = ["bake", "iter_bake", "open_backend", "pixel_offset", "BakeResult", "BakeError", "BakeCancelled", "Output", "parse_outputs",
           "check_template", "check_cell_formats", "takes_cells", "CELL_OUTPUTS", "OUTPUT_KINDS",
           "FORMATS", "TEMPLATE_FIELDS", "MAX_SIZE",
           "DEFAULT_TEMPLATE", "output_files"]

OUTPUT_KINDS = ("pptbf", "equalized", "mask", "mask_aa", "random",
                "cell_id", "cell_position", "cell_uv", "edge_distance")
# cell output -> its channels in evaluators.CELL_CHANNELS (two-channel ones are written as
# R, G, B = 0: a 2-channel PNG is grey + alpha, and Blender loads 3 channels as a colour)
CELL_OUTPUTS = {"cell_id": (0,), "cell_position": (1, 2), "cell_uv": (3, 4), "edge_distance": (5,)}
# format -> (depths, default depth, extension)
FORMATS = {
    "exr": (("half", "float"), "float", ".exr"),
    "png": ((8, 16), 8, ".png"),
    "tif": ((8, 16, "float"), 16, ".tif"),
}
_FORMAT_ALIASES = {"tiff": "tif", "openexr": "exr"}
TEMPLATE_FIELDS = ("name", "output", "size")
DEFAULT_TEMPLATE = "{name}_{output}"
MAX_SIZE = 16384
TILE_PIXELS = 1 << 18          # pixels per band (rows of tiles) by default
AA_SAMPLES = (2, 4)            # supersamples per axis for mask_aa
COLOR_SPACE = "Non-Color"      # oiio:ColorSpace written into every file
EXR_INTEROP_ID = "data"        # OpenEXR colorInteropID: Blender 5 loads such files as Non-Color
_HIST_BITS = 24                # histogram of the top 24 bits of the sortable float32 key


class BakeError(ValueError):
    """A bad bake request (outputs, template, format/depth, size, backend): one line."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


class BakeCancelled(Exception):
    """Raised by ``bake`` when ``cancel()`` returned True; no file was left behind."""


# ------------------------------------------------------------------------------ outputs

@dataclass(frozen=True)
class Output:
    kind: str                   # one of OUTPUT_KINDS
    coverage: float | None = None   # masks: target white fraction (None: the params' threshold)
    text: str = ""              # as written by the user

    @property
    def label(self) -> str:
        """The output's part of the file name: ``mask``, ``mask_030``, ``mask_aa_0125``."""
        if self.coverage is None:
            return self.kind
        return f"{self.kind}_{coverage_label(self.coverage)}"

    @property
    def is_mask(self) -> bool:
        return self.kind in ("mask", "mask_aa")

    @property
    def is_cell(self) -> bool:
        return self.kind in CELL_OUTPUTS


def coverage_label(c: float) -> str:
    """0.3 -> '030', 0.125 -> '0125', 1 -> '100', 0.05 -> '005', 1e-9 -> '0000000001':
    the shortest decimal of the float32 coverage, so different coverages never share a label."""
    s = np.format_float_positional(F32(c), unique=True, trim="-")
    whole, _, dec = s.partition(".")
    dec = dec.rstrip("0")
    dec = dec + "0" * (2 - len(dec)) if len(dec) < 2 else dec
    return whole + dec


def _parse_coverage(text: str, spec: str) -> float:
    try:
        c = float(text)
    except ValueError:
        raise BakeError(f"output '{spec}': coverage '{text}' is not a number "
                        f"(write e.g. mask@0.3)") from None
    if not (0.0 <= c <= 1.0):     # rejects NaN too
        raise BakeError(f"output '{spec}': coverage {text} outside [0, 1]")
    return float(F32(c))


def parse_outputs(outputs) -> list:
    """``"mask,mask@0.3,random"`` or a list of such names -> list of ``Output``.

    Raises ``BakeError`` for unknown names, bad coverages and duplicates.
    """
    if isinstance(outputs, str):
        items = [s.strip() for s in outputs.split(",")]
    else:
        try:
            items = [str(s).strip() for s in outputs]
        except TypeError:
            raise BakeError(f"outputs must be a list of names, got {outputs!r}") from None
    items = [s for s in items if s]
    if not items:
        raise BakeError(f"no outputs given (choose from {', '.join(OUTPUT_KINDS)}; masks take "
                        f"an optional coverage: mask@0.3)")
    out, seen = [], {}
    for spec in items:
        kind, at, cov = spec.partition("@")
        kind = kind.strip().lower()
        if kind not in OUTPUT_KINDS:
            raise BakeError(f"unknown output '{spec}' (choose from {', '.join(OUTPUT_KINDS)}; "
                            f"masks take an optional coverage: mask@0.3)")
        coverage = None
        if at:
            if kind not in ("mask", "mask_aa"):
                raise BakeError(f"output '{spec}': only mask and mask_aa take a coverage")
            coverage = _parse_coverage(cov.strip(), spec)
        o = Output(kind, coverage, spec)
        if o.label in seen:
            raise BakeError(f"outputs '{seen[o.label]}' and '{spec}' give the same file label "
                            f"'{o.label}'")
        seen[o.label] = spec
        out.append(o)
    return out


# ----------------------------------------------------------------------- format, template

def _format(fmt, depth):
    f = str(fmt).strip().lower().lstrip(".")
    f = _FORMAT_ALIASES.get(f, f)
    if f not in FORMATS:
        raise BakeError(f"unknown format '{fmt}' (choose from {', '.join(FORMATS)})")
    depths, default, ext = FORMATS[f]
    if depth is None or depth == "":
        return f, default, ext
    d = str(depth).strip().lower()
    d = {"32": "float", "f": "float", "float32": "float", "h": "half", "float16": "half"}.get(d, d)
    if d.isdigit():
        d = int(d)
    if d not in depths:
        raise BakeError(f"format {f} has no depth '{depth}' (choose from "
                        f"{', '.join(str(x) for x in depths)})")
    return f, d, ext


def check_cell_formats(outs, fmt, depth) -> None:
    """cell_id needs 16 integer bits or float32: refuse 8-bit and half (11-bit mantissa)."""
    for o in outs:
        if o.kind == "cell_id" and depth in (8, "half"):
            d = "8-bit" if depth == 8 else "half float"
            raise BakeError(f"output 'cell_id' cannot be written as {fmt} {d} (ids need 16 "
                            f"bits: use png/tif 16 (id mod 65536) or exr/tif float)")


def check_template(template: str) -> None:
    """Raise ``BakeError`` (naming the template) unless it is a usable file-name template."""
    if not isinstance(template, str) or not template.strip():
        raise BakeError(f"template {template!r} is empty")
    for sep in {"/", "\\", os.sep, os.altsep} - {None}:
        if sep in template:
            raise BakeError(f"template '{template}' contains a path separator '{sep}' "
                            f"(it names files inside the output folder)")
    if "\0" in template:
        raise BakeError(f"template {template!r} contains a NUL character")
    try:
        parsed = list(string.Formatter().parse(template))
    except ValueError as ex:
        raise BakeError(f"template '{template}': {ex}") from None
    for _, fld, spec, conv in parsed:
        if fld is None:
            continue
        if fld not in TEMPLATE_FIELDS:
            what = "a positional field '{}'" if fld == "" else f"unknown field '{{{fld}}}'"
            raise BakeError(f"template '{template}': {what} (use "
                            f"{', '.join('{' + f + '}' for f in TEMPLATE_FIELDS)})")
    try:
        template.format(name="x", output="mask", size=1)
    except (ValueError, KeyError, IndexError) as ex:
        raise BakeError(f"template '{template}': {ex}") from None


def _file_name(template, name, label, size, ext) -> str:
    try:
        stem = template.format(name=name, output=label, size=size)
    except (ValueError, KeyError, IndexError) as ex:
        raise BakeError(f"template '{template}': {ex}") from None
    bad = [s for s in {"/", "\\", os.sep, os.altsep} - {None} if s in stem]
    if bad:
        raise BakeError(f"template '{template}' gives '{stem}' with a path separator "
                        f"(from the name '{name}')")
    if not stem.strip() or stem in (".", ".."):
        raise BakeError(f"template '{template}' gives an empty file name for output '{label}'")
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in stem):
        raise BakeError(f"template {template!r} gives {stem!r} with a control character "
                        f"(from the name {name!r})")
    return stem + ext


def output_files(out_dir, outputs, name, size, fmt="exr", template=DEFAULT_TEMPLATE) -> dict:
    """label -> final path of each output (validating the template and uniqueness)."""
    check_template(template)
    _, _, ext = _format(fmt, None)
    files, seen = {}, {}
    for o in outputs:
        fn = _file_name(template, name, o.label, size, ext)
        if fn in seen:
            raise BakeError(f"template '{template}' gives the same file '{fn}' for outputs "
                            f"'{seen[fn]}' and '{o.label}' (put {{output}} in it)")
        seen[fn] = o.label
        files[o.label] = os.path.join(os.fspath(out_dir), fn)
    return files


def _check_folder(out_dir) -> str:
    folder = os.fspath(out_dir)
    if not folder:
        raise OutputError("cannot write to output folder '': empty path", folder)
    if not os.path.exists(folder):
        raise OutputError(f"cannot write to output folder '{folder}': it does not exist", folder)
    if not os.path.isdir(folder):
        raise OutputError(f"cannot write to output folder '{folder}': it is not a folder", folder)
    probe = os.path.join(folder, f".pptbf-probe-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
        os.close(fd)
        os.remove(probe)
    except OSError as ex:
        raise OutputError(f"cannot write to output folder '{folder}': "
                          f"{ex.strerror or ex}", folder, ex.errno) from None
    atomic.remove_stale(folder)   # temp/scratch files of killed bakes (their PID is gone)
    return folder


# ------------------------------------------------------------------------------- result

@dataclass
class BakeResult:
    files: dict                  # label -> final path, in output order
    size: int
    format: str
    depth: object
    seamless: bool
    backend: str
    zoom: float                  # the zoom evaluated at (snapped when seamless)
    moved: dict = field(default_factory=dict)    # seamless: {param: (old, new)}
    period: object = None        # periodic.Period of a seamless bake
    stats: dict = field(default_factory=dict)    # label -> {...} (white fraction, threshold)
    seconds: float = 0.0
    params: dict = field(default_factory=dict)   # the parameters baked (snapped when seamless)


# ------------------------------------------------------------------------------ backends

class _LegacyPoints(Evaluator):
    """An object with ``evaluate(params, u, v, zoom, tables=None, period=None)`` (point API)."""

    def __init__(self, obj, params, zoom, tables, period):
        super().__init__(params, zoom, tables, period)
        self.name = getattr(obj, "name", type(obj).__name__)
        self._obj = obj

    def points(self, u, v):
        kw = {"period": self.period} if self.period is not None else {}
        return self._obj.evaluate(self.params, u, v, self.zoom, tables=self.tables, **kw)


def takes_cells(fn) -> bool:
    """Whether a class or factory accepts the ``cells`` keyword (named or ``**kw``)."""
    import inspect
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    return any(p.name == "cells" or p.kind is p.VAR_KEYWORD for p in sig.parameters.values())


def _no_cells(name) -> BakeError:
    return BakeError(f"backend '{name}' cannot compute the cell outputs (cell_id, cell_position, "
                     f"cell_uv, edge_distance); use the numpy backend")


def open_backend(backend, params, zoom, tables, period, cells=False):
    """``(evaluator, name)`` for ``backend``: a name (numpy, glsl, osl, auto; see
    ``addon/backends.py``), an ``Evaluator`` subclass or factory ``f(params, zoom, tables,
    period)``, or an object with the point API ``evaluate(params, u, v, zoom, tables, period)``.
    ``cells``: open it with ``cells=True`` (the cell outputs); a backend without the keyword
    gives a ``BakeError``. Without cells the evaluator is opened exactly as before."""
    kw = {"cells": True} if cells else {}
    if backend is None or isinstance(backend, str):
        if backend is None or backend.strip().lower() == "numpy":
            return NumpyEvaluator(params, zoom, tables, period, **kw), "numpy"
        from .. import backends     # lazy: the GPU and OSL backends live outside core
        try:
            cls, name = backends.resolve(backend)
        except backends.BackendUnavailable as ex:
            raise BakeError(str(ex)) from None
        if cells and not takes_cells(cls):
            raise _no_cells(name)
        return cls(params, zoom, tables, period, **kw), name
    if isinstance(backend, Evaluator):
        raise BakeError("pass an evaluator class or factory, not an instance (the engine binds "
                        "it to the baked parameters, zoom and period)")
    if hasattr(backend, "evaluate") and not isinstance(backend, type):
        if cells:
            raise _no_cells(getattr(backend, "name", type(backend).__name__))
        ev = _LegacyPoints(backend, params, zoom, tables, period)
        return ev, ev.name
    if callable(backend):
        if cells and not takes_cells(backend):
            raise _no_cells(getattr(backend, "name", getattr(backend, "__name__", repr(backend))))
        ev = backend(params, zoom, tables, period, **kw)
        if not hasattr(ev, "grid") or not hasattr(ev, "points"):
            raise BakeError(f"backend {backend!r} did not return an evaluator (grid, points)")
        return ev, getattr(ev, "name", type(ev).__name__)
    raise BakeError(f"backend {backend!r} is neither a backend name nor an evaluator")


# ------------------------------------------------------------------------- float32 keys

def _keys(v):
    """Order-preserving uint32 keys of float32 values (-0 and +0 share one key)."""
    v = np.asarray(v, dtype=F32) + F32(0.0)
    b = v.view(np.uint32)
    neg = (b >> np.uint32(31)).astype(bool)
    return np.where(neg, ~b, b | np.uint32(0x80000000))


def _key_value(key: int) -> np.float32:
    key = np.uint32(key)
    bits = key ^ np.uint32(0x80000000) if key & np.uint32(0x80000000) else ~key
    return np.array([bits], np.uint32).view(F32)[0]


class _Distribution:
    """Histogram of the top 24 key bits over the whole image, with per-bin low-bit extremes."""

    def __init__(self, equalize: bool):
        nb = 1 << _HIST_BITS
        self.count = np.zeros(nb, np.uint32)
        self.lo_min = np.full(nb, 255, np.uint8) if equalize else None
        self.lo_max = np.zeros(nb, np.uint8) if equalize else None
        self.n = 0
        self.n_valid = 0
        self.vmax = -math.inf

    def add(self, band):
        v = band.ravel()
        self.n += v.size
        ok = ~np.isnan(v)
        v = v[ok]
        self.n_valid += v.size
        if not v.size:
            return
        fin = v[np.isfinite(v)]
        if fin.size:
            self.vmax = max(self.vmax, float(fin.max()))
        k = np.sort(_keys(v))
        hi = k >> np.uint32(32 - _HIST_BITS)
        starts = np.concatenate(([0], np.flatnonzero(np.diff(hi)) + 1))
        ends = np.concatenate((starts[1:], [k.size]))
        bins = hi[starts]
        self.count[bins] += (ends - starts).astype(np.uint32)
        if self.lo_min is not None:
            lo = (k & np.uint32(0xFF)).astype(np.uint8)
            self.lo_min[bins] = np.minimum(self.lo_min[bins], lo[starts])
            self.lo_max[bins] = np.maximum(self.lo_max[bins], lo[ends - 1])

    def kth_largest_bin(self, k: int):
        """(bin, count of values in higher bins) holding the k-th largest value (k >= 1)."""
        nz = np.flatnonzero(self.count)[::-1]
        cum = np.cumsum(self.count[nz].astype(np.int64))
        i = int(np.searchsorted(cum, k))
        b = int(nz[i])
        return b, int(cum[i] - self.count[b])

    def equalizer(self):
        """The per-bin tables of ``equalize``: exclusive cumulative counts (uint32)."""
        below = np.cumsum(self.count, dtype=np.uint32)
        below -= self.count
        return below

    def rank_error_bound(self) -> float:
        """Largest error of ``equalize``: only bins holding more than one distinct value err."""
        if self.lo_min is None or self.n_valid < 1:
            return 0.0
        mixed = (self.count > 1) & (self.lo_max > self.lo_min)
        if not mixed.any():
            return 0.0
        return float(self.count[mixed].max() - 1) / self.n_valid

    def equalize(self, band, below):
        """E(x) = fraction of the image's (non-NaN) values strictly smaller than x; NaN -> 0.

        The definition of the Blender node's Equalized output (``equalize.py``): ties
        share one value, a background of zeros stays 0. Exact for every histogram bin
        holding one distinct value; within a bin of several distinct values (relative
        spread < 2^-15) the count is interpolated linearly between the bin's extremes.
        """
        v = band.ravel()
        out = np.zeros(v.size, np.float64)
        ok = ~np.isnan(v)
        if self.n_valid < 1 or not ok.any():
            return out.reshape(band.shape).astype(F32)
        k = _keys(v[ok])
        hi = (k >> np.uint32(32 - _HIST_BITS)).astype(np.intp)
        lo = (k & np.uint32(0xFF)).astype(np.float64)
        cnt = self.count[hi].astype(np.float64)
        lmin = self.lo_min[hi].astype(np.float64)
        lmax = self.lo_max[hi].astype(np.float64)
        span = lmax - lmin
        with np.errstate(invalid="ignore", divide="ignore"):
            within = np.where(span > 0, (cnt - 1.0) * (lo - lmin) / span, 0.0)
        out[ok] = (below[hi].astype(np.float64) + within) / float(self.n_valid)
        return np.clip(out, 0.0, 1.0).reshape(band.shape).astype(F32)


@dataclass
class _Threshold:
    coverage: float
    k: int                      # white pixel count (binary_quantile's round(c n), capped)
    bin: int = -1
    above: int = 0              # values in higher bins
    key: int = 0
    value: float = math.inf     # the k-th largest value (+inf: no white pixel)
    need_ties: int = 0          # white pixels among those equal to value
    band_ties: list = field(default_factory=list)   # ties per band, file order
    all_ties_white: bool = True

    def prepare_bands(self):
        # ties in the bands *below* each band in the image (smaller j = later in file order)
        t = np.asarray(self.band_ties, dtype=np.int64)
        self.ties_after = np.concatenate((np.cumsum(t[::-1])[::-1][1:], [0])) if t.size else t


def _mask_band(v, thr: _Threshold, band_index: int):
    """uint8 0/1 of a band (file order rows) exactly as binary_quantile on the whole image."""
    if thr.k == 0:
        return np.zeros(v.shape, np.uint8)
    t = F32(thr.value)
    white = v > t
    tie = v == t
    if thr.all_ties_white:
        white |= tie
    elif tie.any():
        # ties go white in buffer order n = j N + i: rows of smaller j first (= bottom of the band)
        tj = tie[::-1].ravel()
        rank = thr.ties_after[band_index] + np.cumsum(tj) - 1
        wj = (tj & (rank < thr.need_ties)).reshape(tie.shape)[::-1]
        white |= wj
    return white.astype(np.uint8)


# ------------------------------------------------------------------------------ writing

def _cell_band(kind, cells, depth):
    """(values, convert kind) of a cell output's band: (h, N), or (h, N, 3) with B = 0."""
    chans = CELL_OUTPUTS[kind]
    integer = depth in (8, 16)
    if len(chans) == 1:
        return cells[chans[0]], ("id" if kind == "cell_id" and integer else "float")
    h, n = cells.shape[1:]
    rgb = np.zeros((h, n, 3), F32)
    rgb[..., 0], rgb[..., 1] = cells[chans[0]], cells[chans[1]]
    return rgb, ("wrap" if kind == "cell_position" and integer else "float")


def _cell_attrs(kind, depth) -> dict:
    """What a cell file holds, for the reader (docs/cells.md)."""
    chans = CELL_OUTPUTS[kind]
    a = {"PPTBF:channels": "x, y, 0" if len(chans) == 2 else "value"}
    if depth in (8, 16):
        a["PPTBF:encoding"] = {"cell_id": "id mod 65536 (integer, not scaled)",
                               "cell_position": "position mod 1, x top (top = 2^bits - 1)"}.get(
            kind, "value clamped to [0, 1], x top (top = 2^bits - 1)")
    return a


class _Writer:
    """One image (1 channel, or 3 for the two-channel cell outputs) written band by band
    (top row first) to a temp file."""

    def __init__(self, final, size, fmt, depth, attrs, channels=1):
        from .image_io import _oiio
        oiio = _oiio()
        self.final = final
        self.tmp = atomic.temp_name_for(final)
        self.size = size
        self.fmt, self.depth = fmt, depth
        self.out = None
        td = {8: oiio.UINT8, 16: oiio.UINT16, "half": oiio.HALF, "float": oiio.FLOAT}[depth]
        spec = oiio.ImageSpec(size, size, channels, td)
        spec.channelnames = ("Y",) if channels == 1 else ("R", "G", "B")
        spec.attribute("oiio:ColorSpace", COLOR_SPACE)
        if fmt == "exr":
            spec.attribute("colorInteropID", EXR_INTEROP_ID)
            spec.attribute("compression", "zip")
        elif fmt == "tif":
            spec.attribute("compression", "zip")
        spec.attribute("Software", "pptbf bake")
        desc = ", ".join(f"{k.split(':', 1)[-1]} {v}" for k, v in attrs.items())
        spec.attribute("ImageDescription", f"PPTBF bake ({desc}); non-colour data ({COLOR_SPACE})")
        for k, v in attrs.items():
            # PNG text chunks hold strings only
            spec.attribute(k, str(v) if fmt == "png" else v)
        out = oiio.ImageOutput.create(self.tmp)
        if out is None:
            raise OutputError(f"cannot write '{final}': {oiio.geterror() or 'no writer'}", final)
        if not out.open(self.tmp, spec):
            msg = out.geterror() or oiio.geterror() or "cannot open"
            _remove(self.tmp)
            raise OutputError(f"cannot write '{final}': {msg.replace(self.tmp, final)}", final)
        self.out = out

    def _convert(self, values, kind):
        if self.depth in ("half", "float"):
            return np.ascontiguousarray(values, dtype=F32)
        top = 255 if self.depth == 8 else 65535
        dt = np.uint8 if self.depth == 8 else np.uint16
        if kind == "binary":
            return (values.astype(dt) * dt(top))
        if kind == "id":     # cell_id in 16 bits: the integer id mod 65536, not scaled
            return np.mod(values.astype(np.int64), 65536).astype(dt)
        f = np.asarray(values, dtype=np.float64)
        if kind == "wrap":   # cell_position: mod 1, as a repeating image lookup sees it
            f = np.mod(f, 1.0)
        f = np.where(np.isnan(f), 0.0, np.clip(f, 0.0, 1.0))
        return np.rint(f * top).astype(dt)

    def write(self, row0: int, values, kind="float"):
        pix = self._convert(values, kind)
        pix = np.ascontiguousarray(pix[..., None] if pix.ndim == 2 else pix)
        if not self.out.write_scanlines(row0, row0 + pix.shape[0], 0, pix):
            msg = self.out.geterror() or "write failed"
            raise OutputError(f"cannot write '{self.final}': {msg.replace(self.tmp, self.final)}",
                              self.final)

    def close(self):
        if self.out is None:
            return
        out, self.out = self.out, None
        if not out.close():
            msg = out.geterror() or "close failed"
            raise OutputError(f"cannot write '{self.final}': {msg.replace(self.tmp, self.final)}",
                              self.final)
        from .image_io import check_written
        check_written(self.tmp, self.final)   # a full disk can truncate a PNG without an error

    def abort(self):
        try:
            if self.out is not None:
                with atomic.stderr_silenced():
                    self.out.close()
        except Exception:   # noqa: BLE001 - already failing
            pass
        self.out = None
        _remove(self.tmp)


def _remove(path):
    try:
        os.remove(path)
    except OSError:
        pass


class _Scratch:
    """Raw float32 values of the whole image, file order, in a hidden file of out_dir."""

    def __init__(self, folder, size):
        self.path = os.path.join(folder, f".pptbf-bake-{os.getpid()}-{secrets.token_hex(4)}.scratch")
        self.size = size
        self.fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o600)

    def write(self, row0, band):
        data = np.ascontiguousarray(band, dtype=F32).tobytes()
        off = row0 * self.size * 4
        try:
            while data:
                n = os.pwrite(self.fd, data, off)
                data, off = data[n:], off + n
        except OSError as ex:   # e.g. a full disk: name the folder and what the bake needs there
            folder = os.path.dirname(self.path) or "."
            need = self.size * self.size * 4 / 2 ** 20
            raise OutputError(f"cannot write the bake's scratch file in '{folder}' ({need:.1f} MiB "
                              f"besides the outputs): {ex.strerror or ex}", self.path,
                              ex.errno) from None

    def read(self, row0, row1):
        n = (row1 - row0) * self.size * 4
        buf = bytearray()
        off = row0 * self.size * 4
        while len(buf) < n:
            chunk = os.pread(self.fd, n - len(buf), off + len(buf))
            if not chunk:
                raise OSError(f"scratch file {self.path} is short")
            buf += chunk
        return np.frombuffer(bytes(buf), F32).reshape(row1 - row0, self.size)

    def rows(self, rows):
        """Rows by index (any order, repeats allowed)."""
        rows = np.asarray(rows)
        lo, hi = int(rows.min()), int(rows.max()) + 1
        block = self.read(lo, hi)
        return block[rows - lo]

    def close(self):
        try:
            os.close(self.fd)
        except OSError:
            pass
        _remove(self.path)


# ---------------------------------------------------------------------------------- bake

class _Progress:
    def __init__(self, fn, cancel, weights):
        self.fn, self.cancel = fn, cancel
        total = float(sum(weights.values())) or 1.0
        self.spans, acc = {}, 0.0
        for k, w in weights.items():
            self.spans[k] = (acc / total, (acc + w) / total)
            acc += w
        self.last = 0.0

    def check(self):
        if self.cancel is not None and self.cancel():
            raise BakeCancelled("bake cancelled")

    def __call__(self, phase, frac, message):
        a, b = self.spans[phase]
        f = min(max(a + (b - a) * frac, self.last), 1.0)
        self.last = f
        if self.fn is not None:
            self.fn(f, message)


def _band_rows(size, tile_rows, band_pixels=TILE_PIXELS):
    """Bands of file rows (r0, r1), top row first: ``tile_rows`` rows each, else about
    ``band_pixels`` pixels (the evaluator's preferred batch)."""
    if tile_rows is None:
        tile_rows = max(1, int(band_pixels) // size)
    tile_rows = int(tile_rows)
    if tile_rows < 1:
        raise BakeError(f"tile_rows must be >= 1, got {tile_rows}")
    return [(r, min(r + tile_rows, size)) for r in range(0, size, tile_rows)]


def pixel_offset(domain: str) -> float:
    """Where a bake samples pixel (i, j): ``((i + o) / N, (j + o) / N)``. The uv domain uses
    pixel centres (o = 0.5), as Blender's bake and image lookup do, so a baked map sits on
    the procedural; the paper domain keeps the authors' i / N (o = 0)."""
    return 0.5 if domain == "uv" else 0.0


@dataclass
class _Plan:
    """A checked bake request."""
    params: dict
    size: int
    outs: list
    fmt: str
    depth: object
    files: dict
    folder: str
    tables: object
    zoom: object
    moved: dict
    period: object
    seamless: bool
    offset: float
    aa_samples: int
    tile_rows: object

    def coverage(self, o) -> float:
        return float(self.params["threshold"]) if o.coverage is None else o.coverage


def _plan(params, size, outputs, out_dir, template, fmt, depth, seamless, tables, name, domain,
          tile_rows, aa_samples, offset) -> _Plan:
    from . import evaluator
    from .schema import validate
    from .tables import project_tables

    if isinstance(size, bool) or not isinstance(size, (int, np.integer)):
        raise BakeError(f"size must be an integer, got {size!r}")
    size = int(size)
    if not 1 <= size <= MAX_SIZE:
        raise BakeError(f"size {size} outside [1, {MAX_SIZE}]")
    outs = parse_outputs(outputs)
    fmt, depth, _ = _format(fmt, depth)
    check_cell_formats(outs, fmt, depth)
    if aa_samples not in AA_SAMPLES:
        raise BakeError(f"aa_samples must be one of {AA_SAMPLES}, got {aa_samples!r}")
    if domain not in ("uv", "paper"):
        raise BakeError(f"unknown domain '{domain}' (expected uv or paper)")
    params = validate(params)
    files = output_files(out_dir, outs, name, size, fmt, template)
    folder = _check_folder(out_dir)
    for path in files.values():
        if os.path.isdir(path):
            raise OutputError(f"cannot write '{path}': it is a folder", path)
    _band_rows(size, tile_rows)     # validates tile_rows
    tables = project_tables() if tables is None else tables
    zoom = evaluator.domain_zoom(params, size, domain)
    moved, period = {}, None
    if seamless:
        params, zoom, moved = periodic.snap_seamless(params, zoom)
        if "zoom" in moved:
            base = 400.0 if domain == "uv" else float(size)
            moved["resolution"] = (float(params["resolution"]), base / float(zoom))
        period = periodic.uv_period(params, zoom)
    offset = pixel_offset(domain) if offset is None else float(offset)
    return _Plan(params, size, outs, fmt, depth, files, folder, tables, zoom, moved, period,
                 bool(seamless), offset, aa_samples, tile_rows)


def bake(params, size, outputs, out_dir, template=DEFAULT_TEMPLATE, fmt="exr", depth=None,
         seamless=False, backend="numpy", tables=None, progress=None, cancel=None, *,
         name="pptbf", domain="uv", tile_rows=None, aa_samples=2, offset=None) -> BakeResult:
    """Bake ``outputs`` of ``params`` at ``size`` x ``size`` into ``out_dir``.

    ``outputs``: list or comma-separated names (see the module doc); ``template``: file
    name without extension, fields ``{name}``, ``{output}``, ``{size}``; ``fmt``: exr |
    png | tif; ``depth``: exr half|float (float), png 8|16 (8), tif 8|16|float (16);
    ``seamless``: snap the parameters to the nearest periodic ones and evaluate in the
    periodic mode (``BakeResult.moved`` says what moved); ``backend``: a backend name
    (numpy, glsl, osl, auto), an ``Evaluator`` class or a factory (``open_backend``);
    ``progress(fraction, message)``; ``cancel()`` returning True stops the bake with
    ``BakeCancelled``. ``tile_rows``: rows per band (default: the evaluator's
    ``band_pixels``); ``aa_samples``: mask_aa supersamples per axis (2, 4); ``offset``:
    pixel sampling offset (default ``pixel_offset(domain)``).

    Every file goes to a temporary name in ``out_dir``; all are renamed into place
    when every output succeeded; on failure or cancel no file is left behind.
    """
    steps = iter_bake(params, size, outputs, out_dir, template, fmt, depth, seamless, backend,
                      tables, progress, cancel, name=name, domain=domain, tile_rows=tile_rows,
                      aa_samples=aa_samples, offset=offset)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def iter_bake(params, size, outputs, out_dir, template=DEFAULT_TEMPLATE, fmt="exr", depth=None,
              seamless=False, backend="numpy", tables=None, progress=None, cancel=None, *,
              name="pptbf", domain="uv", tile_rows=None, aa_samples=2, offset=None):
    """``bake`` one band at a time: a generator that yields the progress fraction after each
    band and returns the ``BakeResult``, so that a caller (Blender's timer) can spread a bake
    over event-loop ticks. ``close()`` on it cancels the bake (no file left behind).
    Request errors are raised at once, before the first step."""
    t_start = time.perf_counter()
    plan = _plan(params, size, outputs, out_dir, template, fmt, depth, seamless, tables, name,
                 domain, tile_rows, aa_samples, offset)
    return _steps(plan, backend, progress, cancel, t_start)


def _steps(plan, backend, progress, cancel, t_start):
    ev = None
    try:
        _Progress(None, cancel, {"A": 1.0}).check()
        ev, be_name = open_backend(backend, plan.params, plan.zoom, plan.tables, plan.period,
                                   cells=any(o.is_cell for o in plan.outs))
        result = BakeResult(files=dict(plan.files), size=plan.size, format=plan.fmt,
                            depth=plan.depth, seamless=plan.seamless, backend=be_name,
                            zoom=float(plan.zoom), moved=plan.moved, period=plan.period,
                            params=plan.params)
        yield from _Run(plan, ev, progress, cancel, result).steps()
    finally:
        if ev is not None:
            ev.close()
    result.seconds = time.perf_counter() - t_start
    if progress is not None:
        progress(1.0, "done")
    return result


class _Run:
    """The passes of one bake: A evaluates (streamed outputs, scratch, histogram), B finds the
    exact thresholds, D writes the distribution outputs; then every file is renamed into place."""

    def __init__(self, plan, ev, progress, cancel, result):
        self.p, self.ev, self.result = plan, ev, result
        self.bands = _band_rows(plan.size, plan.tile_rows, getattr(ev, "band_pixels", TILE_PIXELS))
        integer = plan.depth in (8, 16)
        self.cells = any(o.is_cell for o in plan.outs)
        self.streamed = [o for o in plan.outs
                         if o.kind == "random" or o.is_cell or (o.kind == "pptbf" and not integer)]
        self.deferred = [o for o in plan.outs if o not in self.streamed]
        self.need_aa = any(o.kind == "mask_aa" for o in plan.outs)
        self.coverages = sorted({plan.coverage(o) for o in plan.outs if o.is_mask})
        d = (0.05 + (0.6 if self.need_aa else 0.0)) if self.deferred else 0.0
        self.prog = _Progress(progress, cancel, {"A": 1.0, "B": 0.03 if self.deferred else 0.0,
                                                 "D": d})
        self.writers, self.scratch, self.dist = {}, None, None

    def open_writer(self, o, extra=None):
        p = self.p
        attrs = {"PPTBF:size": p.size, "PPTBF:seamless": int(p.seamless),
                 "PPTBF:zoom": float(p.zoom), "PPTBF:offset": float(p.offset),
                 "PPTBF:output": o.label}
        if o.is_cell:
            attrs.update(_cell_attrs(o.kind, p.depth))
        attrs.update(extra or {})
        channels = 3 if len(CELL_OUTPUTS.get(o.kind, ())) == 2 else 1
        self.writers[o.label] = _Writer(p.files[o.label], p.size, p.fmt, p.depth, attrs, channels)

    def steps(self):
        committed = False
        try:
            self.prog.check()
            for o in self.streamed:
                self.open_writer(o)
            if self.deferred:
                self.dist = _Distribution(any(o.kind == "equalized" for o in self.deferred))
                self.scratch = _Scratch(self.p.folder, self.p.size)
            yield from self.pass_a()
            if self.deferred:
                thr = yield from self.pass_b()
                yield from self.pass_d(thr)
            for w in self.writers.values():
                w.close()
            self.prog.check()
            with atomic.signals_deferred():   # all files renamed into place, or none
                for o in self.p.outs:
                    w = self.writers[o.label]
                    os.replace(w.tmp, w.final)
                committed = True
        except BaseException:
            for w in self.writers.values():
                w.abort()
            raise
        finally:
            if self.scratch is not None:
                self.scratch.close()
            if not committed:
                for w in self.writers.values():
                    _remove(w.tmp)

    def band(self, r0, r1):
        """(value, random, cells or None) of file rows r0..r1-1 (file order: top row first)."""
        n = self.p.size
        got = self.ev.grid(n, n - r1, n - r0, self.p.offset)
        if self.cells and len(got) != 3:
            raise _no_cells(self.result.backend)
        got = check_result(self.result.backend, (r1 - r0, n), *got)
        return got[0][::-1], got[1][::-1], (got[2][:, ::-1] if self.cells else None)

    def pass_a(self):
        n = self.p.size
        for r0, r1 in self.bands:
            self.prog.check()
            self.prog("A", r0 / n, f"evaluating rows {r0}-{r1 - 1} of {n}")
            val, rnd, cells = self.band(r0, r1)
            for o in self.streamed:
                w = self.writers[o.label]
                if o.is_cell:
                    w.write(r0, *_cell_band(o.kind, cells, w.depth))
                else:
                    w.write(r0, val if o.kind == "pptbf" else rnd)
            if self.scratch is not None:
                self.scratch.write(r0, val)
                self.dist.add(val)
            yield self.prog.last
        self.prog("A", 1.0, "evaluated")

    def pass_b(self):
        """Exact float32 k-th largest value per coverage (a generator returning the thresholds)."""
        dist, n = self.dist, self.p.size
        thr = {}
        for c in self.coverages:
            t = _Threshold(c, min(int(math.floor(c * dist.n + 0.5)), dist.n_valid))
            if t.k > 0:
                t.bin, t.above = dist.kth_largest_bin(t.k)
            thr[c] = t
        targets = sorted({t.bin for t in thr.values() if t.k > 0})
        sub = {b: np.zeros(256, np.int64) for b in targets}
        sub_band = {b: [] for b in targets}
        for r0, r1 in (self.bands if targets else []):
            self.prog.check()
            self.prog("B", r0 / n, "thresholds")
            val = self.scratch.read(r0, r1).ravel()
            key = _keys(val[~np.isnan(val)])
            hi = key >> np.uint32(32 - _HIST_BITS)
            for b in targets:
                h = np.bincount((key[hi == b] & np.uint32(0xFF)).astype(np.intp), minlength=256)
                sub[b] += h
                sub_band[b].append(h)
            yield self.prog.last
        for t in thr.values():
            if t.k > 0:
                _refine(t, sub[t.bin], sub_band[t.bin])
        self.prog("B", 1.0, "thresholds")
        return thr

    def open_deferred(self, thr):
        p = self.p
        for o in self.deferred:
            extra = {}
            if o.is_mask:
                t = thr[p.coverage(o)]
                extra = {"PPTBF:coverage": float(t.coverage), "PPTBF:threshold": float(t.value)}
                if o.kind == "mask_aa":
                    extra["PPTBF:aa_samples"] = int(p.aa_samples)
            elif o.kind == "pptbf":
                extra = {"PPTBF:scale": float(self.scale())}
            self.open_writer(o, extra)

    def scale(self):
        vmax = self.dist.vmax
        return vmax if vmax > 0 and math.isfinite(vmax) else 1.0

    def pass_d(self, thr):
        p, n = self.p, self.p.size
        self.open_deferred(thr)
        below = self.dist.equalizer() if any(o.kind == "equalized" for o in self.deferred) else None
        mask_cov = sorted({p.coverage(o) for o in self.deferred if o.is_mask})
        aa_cov = sorted({p.coverage(o) for o in self.deferred if o.kind == "mask_aa"})
        sums = {o.label: 0.0 for o in self.deferred if o.is_mask}
        n_super = 0
        for bi, (r0, r1) in enumerate(self.bands):
            self.prog.check()
            self.prog("D", r0 / n, f"writing rows {r0}-{r1 - 1} of {n}")
            val = self.scratch.read(r0, r1)
            masks = {c: _mask_band(val, thr[c], bi) for c in mask_cov}
            aa = {}
            if aa_cov:
                aa, ns = _aa_band(self.ev, self.scratch, val, r0, r1, p,
                                  {c: thr[c] for c in aa_cov}, masks)
                n_super += ns
            for o in self.deferred:
                w = self.writers[o.label]
                if o.kind == "pptbf":
                    w.write(r0, val.astype(np.float64) / self.scale())
                elif o.kind == "equalized":
                    w.write(r0, self.dist.equalize(val, below))
                elif o.kind == "mask":
                    m = masks[p.coverage(o)]
                    sums[o.label] += int(m.sum())
                    w.write(r0, m, "binary")
                else:   # mask_aa
                    a = aa[p.coverage(o)]
                    sums[o.label] += float(a.sum(dtype=np.float64))
                    w.write(r0, a)
            yield self.prog.last
        self.prog("D", 1.0, "written")
        self.record_stats(thr, sums, n_super)

    def record_stats(self, thr, sums, n_super):
        n = float(self.p.size) ** 2
        for o in self.deferred:
            if o.is_mask:
                t = thr[self.p.coverage(o)]
                s = {"coverage": t.coverage, "threshold": t.value}
                if o.kind == "mask":
                    s["white_fraction"] = sums[o.label] / n
                else:
                    s["mean"] = sums[o.label] / n
                    s["supersampled_pixels"] = n_super
                self.result.stats[o.label] = s
            elif o.kind == "equalized":
                self.result.stats[o.label] = {"rank_error_bound": self.dist.rank_error_bound()}
            elif o.kind == "pptbf":
                self.result.stats[o.label] = {"scale": self.dist.vmax}


def _refine(t: _Threshold, h, band_hists):
    """Exact threshold value inside its histogram bin from the bin's low-bit histogram ``h``."""
    cum = np.cumsum(h[::-1])        # counts of lo >= 255, >= 254, ...
    i = int(np.searchsorted(cum, t.k - t.above))
    lo_t = 255 - i
    t.key = (t.bin << 8) | lo_t
    t.value = float(_key_value(t.key))
    greater = t.above + int(h[lo_t + 1:].sum())
    t.need_ties = t.k - greater
    t.band_ties = [int(hb[lo_t]) for hb in band_hists]
    t.all_ties_white = t.need_ties >= int(h[lo_t])
    t.prepare_bands()


def _edge_pixels(ext, thrs, h, size):
    """Pixels whose 3x3 neighbourhood straddles a threshold: (any coverage, per coverage)."""
    need = np.zeros((h, size), bool)
    per = {}
    for c, t in thrs.items():
        tv = F32(t.value)
        cls = np.where(ext > tv, 1, np.where(ext == tv, 0, -1)).astype(np.int8)   # NaN -> -1
        lo = np.full((h, size), 2, np.int8)
        hi = np.full((h, size), -2, np.int8)
        for dy in range(3):
            for dx in range(3):
                s = cls[dy:dy + h, dx:dx + size]
                lo = np.minimum(lo, s)
                hi = np.maximum(hi, s)
        per[c] = lo != hi
        need |= per[c]
    return need, per


def _aa_band(ev, scratch, val, r0, r1, plan, thrs, masks):
    """mask_aa of a band: mask value where the 3x3 neighbourhood is on one side of the threshold,
    else the mean of S x S supersamples (ties with the threshold take the pixel's mask value)."""
    size, S, seamless = plan.size, plan.aa_samples, plan.seamless
    h = r1 - r0
    rows = np.arange(r0 - 1, r1 + 1)
    rows = np.mod(rows, size) if seamless else np.clip(rows, 0, size - 1)
    ext = scratch.rows(rows)                   # (h + 2, N) with halo rows
    edge = (ext[:, -1:], ext[:, :1]) if seamless else (ext[:, :1], ext[:, -1:])
    ext = np.concatenate((edge[0], ext, edge[1]), axis=1)
    need, per = _edge_pixels(ext, thrs, h, size)
    out = {c: masks[c].astype(F32) for c in thrs}
    idx = np.flatnonzero(need)
    if not idx.size:
        return out, 0
    rr, ii = np.divmod(idx, size)
    j = (size - 1 - (r0 + rr)).astype(np.float64) + plan.offset
    offs = (np.arange(S) + 0.5) / S - 0.5
    ox, oy = np.meshgrid(offs, offs)
    u = ((ii[:, None] + plan.offset + ox.ravel()[None, :]) / size).astype(F32)
    v = ((j[:, None] + oy.ravel()[None, :]) / size).astype(F32)
    sv = check_result(getattr(ev, "name", "evaluator"), u.shape, *ev.points(u, v))[0]
    sv = sv.reshape(idx.size, S * S)
    for c, t in thrs.items():
        tv = F32(t.value)
        mpx = masks[c].ravel()[idx].astype(F32)[:, None]
        b = np.where(sv > tv, F32(1), np.where(sv == tv, mpx, F32(0)))
        a = b.mean(axis=1, dtype=np.float64).astype(F32)
        sel = per[c].ravel()[idx]
        flat = out[c].ravel()
        flat[idx[sel]] = a[sel]
        out[c] = flat.reshape(h, size)
    return out, int(idx.size)
