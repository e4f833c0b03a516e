# SPDX-License-Identifier: GPL-3.0-or-later
"""Atomic file writes: write a temporary file in the target's folder, then ``os.replace``.

A reader never sees a half-written file and a failed write leaves no file behind
(the temporary file is removed). Errors are ``OutputError`` naming the target path.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets

from .errors import OutputError

__all__ = ["atomic_target", "write_bytes_atomic", "temp_name_for", "remove_stale", "pid_alive"]

# The hidden files a run of this process leaves only if it is killed: atomic temporaries
# (temp_name_for), the bake's scratch file and its folder probe. Group 1 is the writer's PID.
STALE_PATTERNS = (
    re.compile(r"^\..+\.(\d+)-[0-9a-f]{8}\.tmp(\.[A-Za-z0-9]+)?$"),
    re.compile(r"^\.pptbf-bake-(\d+)-[0-9a-f]{8}\.scratch$"),
    re.compile(r"^\.pptbf-probe-(\d+)-[0-9a-f]{8}$"),
)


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


def check_target(path) -> str:
    """``path`` as a string if a file can be written there (its folder exists, it is not a
    folder itself); else ``OutputError`` naming it."""
    path = os.fspath(path)
    folder = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        why = "is not a folder" if os.path.exists(folder) else "does not exist"
        raise OutputError(f"cannot write '{path}': '{folder}' {why}", path)
    if os.path.isdir(path):
        raise OutputError(f"cannot write '{path}': it is a folder", path)
    return path


@contextlib.contextmanager
def atomic_target(path):
    """Context manager yielding a temporary path; on success it is renamed to ``path``.

    The body writes the temporary path (which does not exist yet). Any exception
    removes the temporary file and is re-raised as ``OutputError`` naming ``path``
    (``OutputError``s raised by the body keep their message).
    """
    path = check_target(path)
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


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT/SIGTERM/SIGHUP back for a few renames that must happen all or none."""
    import signal
    sigs = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    except (AttributeError, OSError, ValueError):   # no pthread_sigmask (Windows)
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def stderr_silenced():
    """fd 2 to /dev/null: closing an aborted file makes libpng print 'No IDATs written'."""
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 2)
        os.close(null)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (on this machine); unknown counts as alive."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True   # exists but not ours, or cannot tell: keep its files
    return True


def remove_stale(folder) -> list:
    """Remove the temporaries and scratch files of dead processes in ``folder``.

    A file is stale when its name has one of ``STALE_PATTERNS`` and the PID in it is
    not a running process (a PID reused since then keeps its file: never wrong, only
    late). Returns the names removed; files that cannot be removed are left alone.
    """
    me = os.getpid()
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        for pat in STALE_PATTERNS:
            m = pat.match(name)
            if m is None:
                continue
            pid = int(m.group(1)) if len(m.group(1)) < 12 else -1
            path = os.path.join(folder, name)
            if pid != me and not pid_alive(pid) and os.path.isfile(path) and not os.path.islink(path):
                try:
                    os.remove(path)
                    removed.append(name)
                except OSError:
                    pass
            break
    return removed
