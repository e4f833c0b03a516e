# SPDX-License-Identifier: GPL-3.0-or-later
"""Every command line of README.md's code blocks runs as written (issue 9: the README can't drift).

The ``python -m addon`` lines run literally in a scratch copy of the layout (symlinks to the
project's folders, ``../shared`` beside it), with the README's placeholders replaced by real
files: ``PARAMS.txt`` by a shared parameter file, ``jobs.json`` by a small jobs file. Make
targets that would recurse into the test suite or take long are checked with ``make -n``.
"""
from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
from pathlib import Path

import pytest

from conftest import REPO_ROOT, param_files

LINKED = ("addon", "presets", "glsl", "osl", ".venv")
DRY_RUN = {"test", "test-fast", "fuzz", "test-lts", "bench", "gallery", "demo", "clean", "build",
           "validate"}


def readme_commands() -> list:
    """Commands of README.md's ```sh blocks: continuation lines joined, comments dropped."""
    text = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    cmds = []
    for block in re.findall(r"```sh\n(.*?)```", text, re.S):
        joined = re.sub(r"\\\n\s*", " ", block)
        for line in joined.splitlines():
            line = line.split(" #", 1)[0].strip()
            if line and not line.startswith("#"):
                cmds.append(line)
    return cmds


def test_readme_has_the_commands_we_test():
    cmds = readme_commands()
    assert any(c.startswith("make demo") for c in cmds)
    assert sum(c.startswith(".venv/bin/python -m addon") for c in cmds) >= 5


@pytest.fixture(scope="module")
def layout(tmp_path_factory, shared_dir):
    root = tmp_path_factory.mktemp("readme")
    work = root / "project"
    work.mkdir()
    for name in LINKED:
        os.symlink(REPO_ROOT / name, work / name)
    os.symlink(shared_dir, root / "shared")
    params = Path(param_files(shared_dir, 1)[0])
    (work / "PARAMS.txt").write_bytes(params.read_bytes())
    (work / "jobs.json").write_text(json.dumps([
        {"preset": "bricks", "size": 64, "outputs": "mask,random", "out": "jobs_out"},
        {"params": "PARAMS.txt", "size": 32, "outputs": ["mask@0.4"], "out": "jobs_out",
         "format": "png"}]))
    return work


@pytest.mark.slow
@pytest.mark.parametrize("cmd", [c for c in readme_commands() if c.startswith(".venv/bin/python")])
def test_readme_cli_line_runs_as_written(layout, cmd):
    proc = subprocess.run(shlex.split(cmd), cwd=layout, capture_output=True, text=True,
                          timeout=900, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, (cmd, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr
    for target in re.findall(r"--out (\S+)", cmd):
        assert (layout / target).exists(), (cmd, target)


@pytest.mark.parametrize("cmd", [c for c in readme_commands() if c.startswith("make ")])
def test_readme_make_targets_exist(cmd):
    target = cmd.split()[1]
    assert target in DRY_RUN, f"README shows 'make {target}': add it to this test"
    proc = subprocess.run(["make", "-n", target], cwd=REPO_ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
