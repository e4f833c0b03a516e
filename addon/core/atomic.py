# SPDX-License-Identifier: GPL-3.0-or-later
"""Atomic file writes: write a temporary file in the target's folder, then ``os.replace``.

A reader never sees a half-written file and a failed write leaves no file behind
(the temporary file is removed). Errors are ``OutputError`` naming the target path.
"""

from __future__ import annotations

import contextlib
import os
import secrets

from .errors import OutputError

__all__ = ["atomic_target", "write_bytes_atomic", "temp_name_for"]


def temp_name_for(path) -> str:
    """A fresh temporary name next to ``path`` that keeps its extension (for format detection)."""
    path = os.fspath(path)
    folder, base = os.path.split(path)
    stem, ext = os.path.splitext(base)
    return os.path.join(folder, f".{stem}.{os.getpid()}-{secrets.token_hex(4)}.tmp{ext}")


def _remove_quietly(p):
    try:
        os.remove(p)
    except OSError:
        pass


def _reason(ex: BaseException) -> str:
    if isinstance(ex, OSError) and ex.strerror and not isinstance(ex, OutputError):
        return ex.strerror
    return str(ex) or type(ex).__name__


@contextlib.contextmanager
def atomic_target(path):
    """Context manager yielding a temporary path; on success it is renamed to ``path``.

    The body writes the temporary path (which does not exist yet). Any exception
    removes the temporary file and is re-raised as ``OutputError`` naming ``path``
    (``OutputError``s raised by the body keep their message).
    """
    path = os.fspath(path)
    folder = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        why = "is not a folder" if os.path.exists(folder) else "does not exist"
        raise OutputError(f"cannot write '{path}': '{folder}' {why}", path)
    if os.path.isdir(path):
        raise OutputError(f"cannot write '{path}': it is a folder", path)
    tmp = temp_name_for(path)
    try:
        yield tmp
        if not os.path.isfile(tmp):
            raise OutputError(f"cannot write '{path}': the writer produced no file", path)
        os.replace(tmp, path)
    except OutputError:
        _remove_quietly(tmp)
        raise
    except Exception as ex:
        _remove_quietly(tmp)
        raise OutputError(f"cannot write '{path}': {_reason(ex)}", path,
                          getattr(ex, "errno", None)) from ex
    except BaseException:
        _remove_quietly(tmp)
        raise


def write_bytes_atomic(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (file mode from the umask, like ``open``)."""
    with atomic_target(path) as tmp:
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
