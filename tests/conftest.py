# SPDX-License-Identifier: GPL-3.0-or-later
"""Shared pytest fixtures.

The reference data lives in ``../shared`` (a sibling of the repository, never
copied into it); it is required, so a missing directory is an error, not a skip.
``PPTBF_SHARED`` may point elsewhere.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


def _shared_dir() -> Path:
    return Path(os.environ.get("PPTBF_SHARED", REPO_ROOT.parent / "shared")).resolve()


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    path = _shared_dir()
    if not (path / "reference").is_dir():
        pytest.fail(
            f"test data missing: {path}/reference not found (expected ../shared beside the "
            f"repository, or set PPTBF_SHARED)",
            pytrace=False,
        )
    return path


@pytest.fixture(scope="session")
def oracle_dir(shared_dir: Path) -> Path:
    return shared_dir / "reference" / "oracle"


@pytest.fixture(scope="session")
def oracle_index(oracle_dir: Path) -> dict:
    index = oracle_dir / "index.json"
    if not index.is_file():
        pytest.fail(f"test data missing: {index}", pytrace=False)
    with open(index, encoding="utf-8") as f:
        return json.load(f)


def param_files(shared_dir: Path, n: int) -> list:
    """``n`` of the shared parameter files, spread evenly over the sorted list (paths as str)."""
    files = sorted((Path(shared_dir) / "reference" / "params").rglob("*.txt"))
    assert len(files) >= n, f"only {len(files)} parameter files in {shared_dir}"
    step = max(1, len(files) // n)
    return [str(f) for f in files[::step][:n]]


def run_python(
    code: str,
    *,
    cwd: Path | str | None = None,
    env: dict | None = None,
    timeout: float = 600,
    check: bool = True,
    isolate_blender: Path | str | None = None,
) -> subprocess.CompletedProcess:
    """Run ``code`` (dedented) in a fresh process of this interpreter (the venv's python).

    ``env`` entries are added to a copy of the current environment. With
    ``isolate_blender=DIR``, Blender's user configuration, scripts and
    extensions directories are redirected under DIR, so that a bpy process
    neither reads nor writes the user's real preferences. With ``check`` (the
    default) a non-zero exit fails the calling test, showing stdout/stderr.
    """
    full_env = dict(os.environ)
    full_env.pop("PYTHONPATH", None)
    full_env["PYTHONDONTWRITEBYTECODE"] = "1"
    if isolate_blender is not None:
        base = Path(isolate_blender)
        for var, sub in (
            ("BLENDER_USER_RESOURCES", "resources"),
            ("BLENDER_USER_CONFIG", "config"),
            ("BLENDER_USER_SCRIPTS", "scripts"),
            ("BLENDER_USER_EXTENSIONS", "extensions"),
            ("BLENDER_USER_DATAFILES", "datafiles"),
        ):
            (base / sub).mkdir(parents=True, exist_ok=True)
            full_env[var] = str(base / sub)
    if env:
        full_env.update(env)
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=str(cwd) if cwd is not None else None,
        env=full_env,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        pytest.fail(
            f"subprocess exited with {proc.returncode}\n--- stdout ---\n{proc.stdout[-8000:]}"
            f"\n--- stderr ---\n{proc.stderr[-8000:]}",
            pytrace=False,
        )
    return proc


@pytest.fixture(scope="session")
def python_subprocess():
    """The :func:`run_python` helper: ``python_subprocess(code, ...) -> CompletedProcess``."""
    return run_python


def result_json(proc, tag="RESULT "):
    """The JSON of the first ``RESULT `` line a subprocess printed (else fail with its output)."""
    import json
    for line in proc.stdout.splitlines():
        if line.startswith(tag):
            return json.loads(line[len(tag):])
    raise AssertionError(f"no {tag!r} line\n--- stdout ---\n{proc.stdout[-6000:]}"
                         f"\n--- stderr ---\n{proc.stderr[-6000:]}")
