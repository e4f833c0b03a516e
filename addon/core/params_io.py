# SPDX-License-Identifier: GPL-3.0-or-later
"""Parameter files: the paper's two-line format and the project's JSON presets.

Paper format (spec §1.1)::

    0.892735
    5 1 55 0.359 0.850971 ... 0

line 1 is the threshold, line 2 the 28 parameters in file order (``schema.PARAMS``),
whitespace separated; LF or CRLF; blank trailing lines are accepted. Every number
is parsed like C++ ``stream >> float`` (decimal correctly rounded to float32) and
integer parameters are then truncated toward zero (``static_cast<int>``), so
``5.0`` and ``5.7`` both give 5.

Preset format (JSON, UTF-8)::

    {"format": "pptbf-preset", "version": 1, "name": "...", "description": "...",
     "parameters": {"tiling_type": 6, ..., "threshold": 0.7}}

All 29 parameters are required; unknown keys are errors; ``name`` and
``description`` are optional.

Every bad input raises ``ParamError`` naming the file, the line (when known) and
the field. All writes are atomic.
"""

from __future__ import annotations

import json
import math
import os
import re
from fractions import Fraction

import numpy as np

from .atomic import write_bytes_atomic
from .errors import ParamError, token as _tok
from .schema import BY_NAME, NAMES, PARAMS, THRESHOLD, format_float32, validate, validate_value

__all__ = [
    "read_paper", "write_paper", "read_preset", "load_preset", "write_preset", "read_params",
    "write_params", "parse_float32", "format_paper", "preset_text", "PRESET_FORMAT",
    "PRESET_VERSION", "NotANumberError", "NonFiniteError", "read_tileable",
]

PRESET_FORMAT = "pptbf-preset"
PRESET_VERSION = 1
_PRESET_KEYS = ("format", "version", "name", "description", "tileable", "parameters")

# unambiguous (no nested repetition), so a failing match is linear in the token's length
_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE]([+-]?\d+))?\Z", re.ASCII)
MAX_TOKEN_CHARS = 1000   # longer numbers are refused (exact parsing of them is quadratic)
_NONFINITE = re.compile(r"[+-]?(?:nan|inf|infinity)\Z", re.IGNORECASE)
_F32_MAX_HALF_ULP = Fraction(2) ** 128 - Fraction(2) ** 103   # values >= this round to inf


class NotANumberError(ValueError):
    """``parse_float32``: the token is not a plain decimal number."""


class NonFiniteError(ValueError):
    """``parse_float32``: NaN/inf, or beyond the float32 range."""


def _f32_nearest(exact: Fraction, approx: float) -> np.float32:
    """The float32 nearest to ``exact`` (ties to even), starting from a close guess."""
    c = np.float32(approx)
    best = c
    best_err = abs(Fraction(float(c)) - exact)
    with np.errstate(over="ignore"):
        neighbours = (np.nextafter(c, np.float32(np.inf)), np.nextafter(c, np.float32(-np.inf)))
    for cand in neighbours:
        if not np.isfinite(cand):
            continue
        err = abs(Fraction(float(cand)) - exact)
        if err < best_err or (err == best_err and
                              int(cand.view(np.uint32)) % 2 == 0 and
                              int(best.view(np.uint32)) % 2 == 1):
            best, best_err = cand, err
    return best


def parse_float32(token: str) -> np.float32:
    """Parse a decimal number to the nearest float32, as C's ``strtof`` (C++ ``>> float``).

    Raises ``NonFiniteError`` for NaN/inf spellings or values beyond the float32 range
    and ``NotANumberError`` for anything that is not a plain decimal number.
    """
    if _NONFINITE.match(token):
        raise NonFiniteError(token)
    m = _NUMBER.match(token)
    if not m:
        raise NotANumberError(token)
    approx = float(token)          # correctly rounded to double
    if approx == 0.0:              # zero, or far below float32's smallest subnormal
        return np.float32(approx)
    if math.isinf(approx) or abs(approx) > 1e39:
        raise NonFiniteError(token)
    if abs(approx) < 1e-50:        # below half the smallest float32 subnormal
        return np.float32(math.copysign(0.0, approx))
    exact = Fraction(token)
    if abs(exact) >= _F32_MAX_HALF_ULP:
        raise NonFiniteError(token)
    return _f32_nearest(exact, approx)


def format_paper(x) -> str:
    """Shortest decimal of a float32/int that ``parse_float32`` reads back exactly."""
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    f = np.float32(x)
    s = format_float32(f, trim="-")
    if s == "-0":
        s = "-0.0"
    if parse_float32(s) != f or (f == 0 and math.copysign(1, float(parse_float32(s))) !=
                                 math.copysign(1, float(f))):   # pragma: no cover - safety net
        s = repr(float(f))
    return s


def _read_text(path) -> str:
    name = os.fspath(path)
    try:
        with open(name, "rb") as f:
            data = f.read()
    except IsADirectoryError:
        raise ParamError("cannot read file: it is a folder", file=name) from None
    except FileNotFoundError:
        raise ParamError("cannot read file: no such file", file=name) from None
    except OSError as ex:
        raise ParamError(f"cannot read file: {ex.strerror or ex}", file=name) from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as ex:
        line = data[:ex.start].count(b"\n") + 1
        raise ParamError(f"not a text file (invalid UTF-8 byte 0x{data[ex.start]:02x})",
                         file=name, line=line) from None


def _parse_value(p, token: str, file: str, line: int):
    if len(token) > MAX_TOKEN_CHARS:
        raise ParamError(f"value {_tok(token)} is too long ({len(token)} characters)",
                         file=file, line=line, field=p.name, index=p.index)
    try:
        f = parse_float32(token)
    except NonFiniteError:
        raise ParamError(f"value {_tok(token)} is not a finite float32 number (NaN/inf)",
                         file=file, line=line, field=p.name, index=p.index) from None
    except NotANumberError:
        raise ParamError(f"value {_tok(token)} is not a number", file=file, line=line,
                         field=p.name, index=p.index) from None
    if p.is_integer:
        value = int(math.trunc(float(f)))   # static_cast<int>(float), spec §1.1
    else:
        value = float(f)
    return validate_value(p, value, file, line)


def read_paper(path) -> dict:
    """Read the paper's two-line parameter file; returns the validated 29-entry dict."""
    name = os.fspath(path)
    text = _read_text(name)
    lines = text.split("\n")
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in lines]
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise ParamError("empty file (expected line 1: threshold, line 2: 28 parameters)",
                         file=name, line=1)
    t_tokens = lines[0].split()
    if len(t_tokens) != 1:
        raise ParamError(f"expected 1 number (the threshold), found {len(t_tokens)}",
                         file=name, line=1, field=THRESHOLD.name)
    threshold = _parse_value(THRESHOLD, t_tokens[0], name, 1)
    if len(lines) < 2:
        raise ParamError("missing line 2 (the 28 parameters)", file=name, line=2)
    tokens = lines[1].split()
    if len(tokens) != len(PARAMS):
        raise ParamError(f"expected {len(PARAMS)} numbers, found {len(tokens)}",
                         file=name, line=2)
    out = {p.name: _parse_value(p, tok, name, 2) for p, tok in zip(PARAMS, tokens)}
    if len(lines) > 2:
        raise ParamError(f"unexpected content after line 2 (expected 2 lines, found "
                         f"{len(lines)})", file=name, line=3)
    out[THRESHOLD.name] = threshold
    return out


def write_paper(path, params) -> None:
    """Write ``params`` in the paper's format (LF); ``read_paper`` gives back the same dict."""
    name = os.fspath(path)
    params = validate(params, name)
    text = (format_paper(params[THRESHOLD.name]) + "\n"
            + " ".join(format_paper(params[p.name]) for p in PARAMS) + "\n")
    write_bytes_atomic(name, text.encode("ascii"))


# ----------------------------------------------------------------------------- presets

def _key_line(text: str, key: str, nth: int = 0):
    """1-based line of the ``nth`` ``"key":`` in a JSON text (None if not found)."""
    ms = list(re.finditer(r'"' + re.escape(key) + r'"\s*:', text))
    if len(ms) <= nth:
        return None
    return text.count("\n", 0, ms[nth].start()) + 1


class _Duplicate(ValueError):
    pass


class _NonFiniteJSON(ValueError):
    pass


def _no_duplicates(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _Duplicate(k)
        out[k] = v
    return out


def _reject_constant(word):
    raise _NonFiniteJSON(word)


def load_preset(path) -> dict:
    """Read a JSON preset: returns ``{"name", "description", "parameters"}`` (validated)."""
    name = os.fspath(path)
    text = _read_text(name)
    try:
        doc = json.loads(text, object_pairs_hook=_no_duplicates,
                         parse_constant=_reject_constant)
    except json.JSONDecodeError as ex:
        raise ParamError(f"invalid JSON: {ex.msg} (column {ex.colno})", file=name,
                         line=ex.lineno) from None
    except _NonFiniteJSON as ex:
        raise ParamError(f"invalid JSON: {ex.args[0]} is not allowed (NaN/inf)",
                         file=name, line=_line_of_word(text, ex.args[0])) from None
    except RecursionError:
        raise ParamError("invalid JSON: nested too deeply", file=name) from None
    except _Duplicate as ex:
        key = ex.args[0]
        p = BY_NAME.get(key)
        raise ParamError(f"duplicate key {_tok(key)}", file=name, line=_key_line(text, key, 1),
                         field=None if p is None else p.name,
                         index=None if p is None else p.index) from None
    except ValueError as ex:   # e.g. an integer of more than 4300 digits
        raise ParamError(f"invalid JSON: {ex}", file=name) from None
    if not isinstance(doc, dict):
        raise ParamError(f"not a pptbf preset: expected a JSON object, found "
                         f"{type(doc).__name__}", file=name, line=1)
    for key in doc:
        if key not in _PRESET_KEYS:
            raise ParamError(f"unknown key {_tok(key)} (expected {', '.join(_PRESET_KEYS)})",
                             file=name, line=_key_line(text, key))
    for key in ("format", "version", "parameters"):
        if key not in doc:
            raise ParamError(f"not a pptbf preset: missing key '{key}'", file=name)
    if doc["format"] != PRESET_FORMAT:
        raise ParamError(f"not a pptbf preset: 'format' is {_tok(doc['format'])}, expected "
                         f"'{PRESET_FORMAT}'", file=name, line=_key_line(text, "format"))
    version = doc["version"]
    if type(version) is not int or version != PRESET_VERSION:
        raise ParamError(f"unsupported preset version {_tok(version)} (this program reads "
                         f"version {PRESET_VERSION})", file=name,
                         line=_key_line(text, "version"))
    pname = doc.get("name")
    if pname is not None and not isinstance(pname, str):
        raise ParamError("'name' must be a string", file=name, line=_key_line(text, "name"))
    desc = doc.get("description", "")
    if desc is None:
        desc = ""
    if not isinstance(desc, str):
        raise ParamError("'description' must be a string", file=name,
                         line=_key_line(text, "description"))
    tileable = doc.get("tileable", False)
    if type(tileable) is not bool:
        raise ParamError(f"'tileable' must be true or false, found {_tok(tileable)}", file=name,
                         line=_key_line(text, "tileable"))
    raw = doc["parameters"]
    if not isinstance(raw, dict):
        raise ParamError("'parameters' must be an object of name: value", file=name,
                         line=_key_line(text, "parameters"))
    try:
        params = validate(raw, name)
    except ParamError as ex:
        line = _key_line(text, ex.field) if ex.field and ex.field in raw else None
        raise ex.located(line=line) from None
    return {"name": pname, "description": desc, "tileable": tileable, "parameters": params}


def _line_of_word(text, word):
    m = re.search(r"(?<![\"\w])" + re.escape(word) + r"(?![\"\w])", text)
    return None if m is None else text.count("\n", 0, m.start()) + 1


def read_preset(path) -> dict:
    """Read a JSON preset; returns the validated 29-entry parameter dict."""
    return load_preset(path)["parameters"]


def _json_number(p, v):
    if p.is_integer:
        return int(v)
    s = format_float32(v, trim="0")
    f = float(s)
    if np.float32(f) != np.float32(v):   # pragma: no cover - safety net
        f = float(v)
    return f


def preset_text(params, name: str, description: str = "", tileable: bool = False) -> str:
    """The JSON text of a preset (validated parameters in file order, LF, final newline).
    ``"tileable": true`` (the node's Tileable mode, the bake's seamless default) is written
    only when set, so presets without it keep their text."""
    params = validate(params, "<preset>")
    doc = {
        "format": PRESET_FORMAT,
        "version": PRESET_VERSION,
        "name": name,
        "description": description,
    }
    if tileable:
        doc["tileable"] = True
    doc["parameters"] = {n: _json_number(BY_NAME[n], params[n]) for n in NAMES}
    return json.dumps(doc, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def write_preset(path, params, name: str | None = None, description: str = "",
                 tileable: bool = False) -> None:
    """Write a JSON preset atomically (``name`` defaults to the file's stem)."""
    fname = os.fspath(path)
    params = validate(params, fname)
    if name is None:
        name = os.path.splitext(os.path.basename(fname))[0]
    write_bytes_atomic(fname, preset_text(params, name, description or "", tileable).encode("utf-8"))


def read_tileable(path) -> bool:
    """The preset's ``tileable`` flag (False for the paper's files, which have none)."""
    return load_preset(path)["tileable"] if _is_json(path) else False


def _is_json(path) -> bool:
    return os.fspath(path).lower().endswith(".json")


def read_params(path) -> dict:
    """Read a parameter file: ``.json`` → preset, anything else → the paper's format."""
    return read_preset(path) if _is_json(path) else read_paper(path)


def write_params(path, params, **kw) -> None:
    """Write a parameter file, choosing the format like ``read_params``."""
    if _is_json(path):
        write_preset(path, params, **kw)
    else:
        write_paper(path, params)
