# SPDX-License-Identifier: GPL-3.0-or-later
"""SIGTERM / SIGHUP during a real CLI bake: one line on stderr, exit status 2, and the output
folder exactly as it was (no final, temporary or scratch file); stale files of killed bakes
are removed by the next bake in that folder (addon/cli.py, core/atomic.py, core/bake.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from addon.core import atomic

REPO = Path(__file__).resolve().parents[1]
BAKE = ("--preset", "bricks", "--size", "384", "--outputs", "random,mask,mask_aa",
        "--backend", "numpy", "--format", "png", "--tile-rows", "32")


def _env():
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _popen(*args):
    return subprocess.Popen([sys.executable, "-m", "addon", "bake", *map(str, args)],
                            cwd=str(REPO), env=_env(), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _signal_at(proc, word: str, sig) -> tuple:
    """Send ``sig`` when a progress line containing ``word`` appears; (stdout, stderr lines)."""
    seen = []
    deadline = time.monotonic() + 120
    try:
        for line in proc.stderr:
            seen.append(line.rstrip("\n"))
            if word in line:
                proc.send_signal(sig)
                break
            assert time.monotonic() < deadline, seen
        else:
            pytest.fail(f"the bake ended before '{word}': {seen}")
        stdout, rest = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return stdout, seen + rest.splitlines()


def _snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


# pass A (streamed temp files open), pass B (scratch file), pass D (every temp file open)
MOMENTS = ("evaluating rows", "thresholds", "writing rows")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT],
                         ids=["SIGTERM", "SIGHUP", "SIGINT"])
@pytest.mark.parametrize("moment", MOMENTS)
def test_signal_leaves_folder_as_it_was(tmp_path, sig, moment):
    out = tmp_path / "out"
    out.mkdir()
    (out / "bricks_mask.png").write_bytes(b"an older bake")   # must survive untouched
    before = _snapshot(out)
    stdout, err = _signal_at(_popen(*BAKE, "--out", out), moment, sig)
    why = "interrupted" if sig == signal.SIGINT else f"interrupted by {signal.Signals(sig).name}"
    assert err[-1] == f"pptbf: error: {why}", err
    assert not [ln for ln in err if "Traceback" in ln or not ln.startswith("pptbf: ")], err
    assert "wrote" not in stdout
    assert _snapshot(out) == before


def test_sigterm_in_jobs_run_removes_created_folder(tmp_path):
    """The batch runner (--jobs): the first job is done, SIGTERM in the second one keeps the
    first job's files and removes the second's folder, which the bake created."""
    jobs = [dict(preset="dots", size=64, outputs="random", out="a", backend="numpy", format="png"),
            dict(preset="bricks", size=384, outputs="random,mask", out="b/c", backend="numpy",
                 format="png", tile_rows=32)]
    jf = tmp_path / "jobs.json"
    jf.write_text(json.dumps(jobs))
    proc = _popen("--jobs", jf)
    stdout, err = _signal_at(proc, "job 2 (bricks):", signal.SIGTERM)
    assert proc.returncode == 2
    assert err[-1] == "pptbf: error: interrupted by SIGTERM", err
    assert sorted(os.listdir(tmp_path)) == ["a", "jobs.json"]
    assert sorted(os.listdir(tmp_path / "a")) == ["dots_random.png"]


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_bake_removes_stale_files_of_dead_processes(tmp_path):
    dead, alive = _dead_pid(), os.getpid()
    stale = [f".bricks_mask.{dead}-0123abcd.tmp.png", f".pptbf-bake-{dead}-89abcdef.scratch",
             f".pptbf-probe-{dead}-00ff00ff"]
    keep = [f".bricks_mask.{alive}-0123abcd.tmp.png",    # a live process: still writing it
            f".pptbf-bake-{dead}-xyz.scratch",          # not our name pattern
            "notes.txt"]
    for n in stale + keep:
        (tmp_path / n).write_bytes(b"x" * 10)
    proc = subprocess.run([sys.executable, "-m", "addon", "bake", "--preset", "dots", "--size", "32",
                           "--outputs", "random", "--backend", "numpy", "--format", "png",
                           "--out", str(tmp_path)], cwd=str(REPO), env=_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert sorted(os.listdir(tmp_path)) == sorted(keep + ["dots_random.png"])


def test_remove_stale_reports_what_it_removed(tmp_path):
    dead = _dead_pid()
    (tmp_path / f".x.{dead}-0123abcd.tmp.exr").write_bytes(b"")
    (tmp_path / f".x.{os.getpid()}-0123abcd.tmp.exr").write_bytes(b"")   # ours: in use
    assert atomic.remove_stale(tmp_path) == [f".x.{dead}-0123abcd.tmp.exr"]
    assert atomic.remove_stale(tmp_path / "missing") == []
