# SPDX-License-Identifier: GPL-3.0-or-later
"""Error types of the core (no bpy).

``ParamError`` is raised for every bad parameter input (files, presets, dicts).
Its ``str()`` is one line naming the file, the line (1-based, when known) and
the field, e.g.::

    path/to/file.txt:2: field 'window_norm' (#11): value 0.0 outside [1, 3]
"""

from __future__ import annotations

MAX_REASON = 600   # characters: an echoed 60 MB token must not make a 60 MB error line
MAX_TOKEN = 40


def clip(text: str, limit: int = MAX_REASON) -> str:
    """``text`` cut to ``limit`` characters (marked with '...')."""
    text = str(text)
    return text if len(text) <= limit else text[:max(limit - 3, 0)] + "..."


def token(value, limit: int = MAX_TOKEN) -> str:
    """repr of a user's token for an error message, at most ``limit`` characters."""
    if isinstance(value, str) and len(value) > 4 * limit:
        value = value[:4 * limit]   # repr of a huge string is only cut after it was built
    if isinstance(value, int) and value.bit_length() > 4 * limit:   # str() refuses > 4300 digits
        return f"{'-' if value < 0 else ''}<integer of {int(value.bit_length() * 0.30103) + 1} digits>"
    return clip(repr(value), limit)


class ParamError(ValueError):
    """A bad parameter value or parameter file.

    Attributes
    ----------
    file : str or None
        The file (or other source, e.g. ``"<params>"``) the value came from.
    line : int or None
        1-based line number in ``file`` when known.
    field : str or None
        The parameter name (``"window_norm"``, ``"threshold"``) when the error
        concerns one parameter.
    index : int or None
        The parameter's position in the paper file (0..27), if it has one.
    reason : str
        The message without the location prefix.
    """

    def __init__(self, reason: str, *, file: str | None = None, line: int | None = None,
                 field: str | None = None, index: int | None = None):
        self.reason = clip(" ".join(str(reason).split()))  # always one line, bounded
        self.file = None if file is None else clip(" ".join(str(file).split()))
        self.line = line
        self.field = None if field is None else clip(field, 2 * MAX_TOKEN)
        self.index = index
        super().__init__(self._format())

    def _format(self) -> str:
        parts = []
        if self.file is not None:
            loc = self.file
            if self.line is not None:
                loc += f":{self.line}"
            parts.append(loc + ":")
        elif self.line is not None:
            parts.append(f"line {self.line}:")
        if self.field is not None:
            f = f"field '{self.field}'"
            if self.index is not None and self.index >= 0:
                f += f" (#{self.index})"
            parts.append(f + ":")
        parts.append(self.reason)
        return " ".join(parts)

    def __str__(self) -> str:  # keep str() in sync if attributes are edited
        return self._format()

    def located(self, file=None, line=None) -> "ParamError":
        """A copy with the file/line filled in where they are missing."""
        return ParamError(self.reason,
                          file=self.file if self.file is not None else file,
                          line=self.line if self.line is not None else line,
                          field=self.field, index=self.index)


class TableError(ParamError):
    """A bad permutation/noise table file (``file``/``line`` name the entry)."""


class OutputError(OSError):
    """A file could not be written; ``str()`` is one line naming ``path``."""

    def __init__(self, message: str, path=None, errno_: int | None = None):
        super().__init__(errno_ if errno_ is not None else 0, message)
        self.message = clip(" ".join(str(message).split()), 2 * MAX_REASON)
        self.path = None if path is None else str(path)

    def __str__(self) -> str:
        return self.message
