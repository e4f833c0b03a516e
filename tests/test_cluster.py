# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake jobs on a real Dask cluster (addon/cluster.py, docs/cluster.md).

A `dask scheduler` and two `dask worker` processes (one thread each, --no-nanny so that
the process ids are the workers themselves) run on 127.0.0.1 for the module; a jobs file
with one bad job goes through `python -m addon bake --jobs ... --scheduler ADDR` and its
maps are compared with a local run (byte for byte; EXR files with their capDate header
blanked, OpenImageIO stamps the time of writing).
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).with_name("dask")


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO)    # workers import the addon package from the checkout
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _stop(procs):
    for p in reversed(procs):
        if p.poll() is None:
            p.terminate()
    for p in reversed(procs):
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=15)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """(scheduler address, [worker addresses]) of a scheduler + 2 workers on 127.0.0.1."""
    from distributed import Client
    tmp = tmp_path_factory.mktemp("dask")
    sfile = tmp / "scheduler.json"
    procs = []
    logs = []

    def start(args, name):
        log = open(tmp / f"{name}.log", "w")
        logs.append(log)
        procs.append(subprocess.Popen([str(DASK), *args], cwd=str(REPO), env=_env(),
                                      stdin=subprocess.DEVNULL, stdout=log,
                                      stderr=subprocess.STDOUT))

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
               "--scheduler-file", str(sfile)], "scheduler")
        deadline = time.monotonic() + 60
        while not sfile.exists() or not sfile.read_text().strip():
            assert procs[0].poll() is None, (tmp / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "the scheduler did not start in 60 s"
            time.sleep(0.2)
        address = json.loads(sfile.read_text())["address"]
        for k in (1, 2):
            start(["worker", address, "--nworkers", "1", "--nthreads", "1", "--no-nanny",
                   "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{k}"], f"worker{k}")
        with Client(address, timeout=30, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=90)
            workers = sorted(client.scheduler_info()["workers"])
        yield address, workers
    finally:
        _stop(procs)
        for log in logs:
            log.close()


def _bake(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "addon", "bake", *map(str, args)],
                          cwd=str(REPO), env=_env(), capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


_CAPDATE = re.compile(rb"capDate\x00string\x00.{4}\d{4}:\d\d:\d\d \d\d:\d\d:\d\d", re.S)


def _content(path: Path) -> bytes:
    data = path.read_bytes()
    if path.suffix == ".exr":   # the write time is the one header field that may differ
        data, n = _CAPDATE.subn(b"capDate", data)
        assert n == 1, f"{path}: expected one capDate header"
    return data


def _jobs(folder: Path, out: str) -> Path:
    jobs = [
        {"preset": "bricks", "size": 96, "outputs": "mask,random", "out": out,
         "backend": "numpy"},
        {"preset": "bricks", "size": 96, "outputs": "mask@0.5", "out": out,
         "backend": "numpy", "format": "bogus", "name": "bad"},
        {"preset": "cells", "size": 80, "outputs": "mask@0.3,equalized", "out": out,
         "backend": "numpy", "format": "png", "depth": "16"},
        {"params": "cobbles.json", "size": 64, "outputs": "pptbf,mask_aa", "out": out,
         "backend": "numpy", "seamless": True},
    ]
    (folder / out).mkdir()
    (folder / "cobbles.json").write_bytes((REPO / "presets" / "cobblestones.json").read_bytes())
    path = folder / f"jobs_{out}.json"
    path.write_text(json.dumps(jobs))
    return path


def _compare(a: Path, b: Path):
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    assert len(names) == 6, names
    for n in names:
        assert _content(a / n) == _content(b / n), n


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """(folder, CompletedProcess) of the jobs file run in one process (the reference)."""
    tmp = tmp_path_factory.mktemp("local")
    proc = _bake("--jobs", _jobs(tmp, "local"))
    assert proc.returncode == 2, proc.stderr
    assert "pptbf: error: 1 of 4 jobs failed (job 2)" in proc.stderr
    return tmp / "local", proc


def test_jobs_on_scheduler_match_local_run(dask_cluster, local_run, tmp_path):
    address, workers = dask_cluster
    remote = _bake("--jobs", _jobs(tmp_path, "remote"), "--scheduler", address)
    assert remote.returncode == 2, remote.stderr
    assert "pptbf: error: 1 of 4 jobs failed (job 2)" in remote.stderr
    assert re.search(r"pptbf: error: job 2 \(bad\): .*bogus.* \(worker tcp://127\.0\.0\.1:\d+\)",
                     remote.stderr), remote.stderr
    ran = dict(re.findall(r"pptbf: (job \d) \(\w+\): ran on worker (\S+) in", remote.stdout))
    assert sorted(ran) == ["job 1", "job 3", "job 4"], remote.stdout
    assert set(ran.values()) <= set(workers), (ran, workers)
    assert len(set(ran.values())) == 2, f"one worker ran every job: {ran}"
    _compare(tmp_path / "remote", local_run[0])
    # the same white fractions are reported
    fractions = re.compile(r"wrote \S+/(\w+\.\w+) \(coverage .*?white fraction ([\d.]+)\)")
    assert sorted(fractions.findall(remote.stdout)) == \
        sorted(fractions.findall(local_run[1].stdout))


def test_local_cluster_matches_local_run(local_run, tmp_path):
    cl = _bake("--jobs", _jobs(tmp_path, "cl"), "--scheduler", "local", "--workers", "2")
    assert cl.returncode == 2 and "1 of 4 jobs failed (job 2)" in cl.stderr, cl.stderr
    assert len(set(re.findall(r"ran on worker (tcp://127\.0\.0\.1:\d+)", cl.stdout))) >= 1
    assert "Traceback" not in cl.stderr, cl.stderr
    _compare(tmp_path / "cl", local_run[0])


def _interrupt_run(tmp_path, scheduler_args, group: bool):
    """Start a jobs run of three 1024² bakes, SIGINT it once a bake has its temporary
    files (to the process only, or to its whole process group like Ctrl-C in a terminal);
    return (returncode, stdout, stderr, files left in the output folder)."""
    out = tmp_path / "out"
    out.mkdir()
    jobs = [{"preset": p, "size": 1024, "outputs": "random,mask", "out": str(out),
             "backend": "numpy", "tile_rows": 64} for p in ("bricks", "cells", "hexagons")]
    jf = tmp_path / "jobs.json"
    jf.write_text(json.dumps(jobs))
    proc = subprocess.Popen([sys.executable, "-m", "addon", "bake", "--jobs", str(jf),
                             *scheduler_args], cwd=str(REPO), env=_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=group)
    try:
        deadline = time.monotonic() + 180
        while not any(p.name.startswith(".") for p in out.iterdir()):   # a bake started
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no bake started in 180 s"
            time.sleep(0.05)
        if group:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, stdout, stderr, sorted(os.listdir(out))


def _assert_cancelled(rc, stdout, stderr, left):
    assert rc == 2, stderr
    assert "pptbf: cancelling 3 outstanding jobs" in stderr, stderr
    assert "did not stop" not in stderr, stderr     # every running bake saw the event
    assert stderr.rstrip().endswith("pptbf: error: interrupted"), stderr
    assert "wrote" not in stdout
    assert left == []     # no map, no temporary file, no scratch folder


def test_cancel_leaves_no_files(dask_cluster, tmp_path):
    """SIGINT while the workers bake: they stop (cancel event), nothing is left."""
    address, _ = dask_cluster
    _assert_cancelled(*_interrupt_run(tmp_path, ["--scheduler", address], group=False))


def test_ctrl_c_on_local_cluster_leaves_no_files(tmp_path):
    """Ctrl-C signals the local cluster's worker processes too: they ignore it (preload
    hook) and stop their bakes when the client tells them."""
    _assert_cancelled(*_interrupt_run(tmp_path, ["--scheduler", "local", "--workers", "2"],
                                      group=True))


def test_dask_map_keeps_order(dask_cluster):
    from distributed import Client
    from addon.cluster import dask_map
    address, _ = dask_cluster
    with Client(address, timeout=30, set_as_default=False) as client:
        items = list(range(40, 0, -1))
        assert list(dask_map(client)(math.factorial, items)) == [math.factorial(n) for n in items]


def test_database_build_on_cluster_is_identical(dask_cluster, tmp_path, monkeypatch):
    """database.build with dask_map (and `database --scheduler`): the same file as the
    in-process build, byte for byte."""
    from distributed import Client
    from addon.cluster import dask_map
    from addon.core.fit import database
    address, _ = dask_cluster
    monkeypatch.setattr(database, "CHUNK", 7)    # the client cuts the chunks: 4 of them
    seen = []
    with Client(address, timeout=30, set_as_default=False) as client:
        database.build(2, tmp_path / "dask.npz", seed=5, size=16, map_fn=dask_map(client),
                       progress=lambda done, total: seen.append((done, total)))
    database.build(2, tmp_path / "local.npz", seed=5, size=16)
    total = len(database.presets()) + 2
    assert [t for _, t in seen] == [total] * len(seen) and seen[-1][0] == total
    assert len(seen) == -(-total // 7)
    assert (tmp_path / "dask.npz").read_bytes() == (tmp_path / "local.npz").read_bytes()
    # the CLI: python -m addon database --scheduler ADDR (one chunk at the real CHUNK)
    proc = subprocess.run([sys.executable, "-m", "addon", "database", "--count", "2", "--size",
                           "16", "--seed", "5", "--out", str(tmp_path / "cli.npz"), "--quiet",
                           "--scheduler", address], cwd=str(REPO), env=_env(),
                          capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "cli.npz").read_bytes() == (tmp_path / "local.npz").read_bytes()
    proc = subprocess.run([sys.executable, "-m", "addon", "database", "--count", "2", "--out",
                           str(tmp_path / "x.npz"), "--workers", "2"], cwd=str(REPO),
                          env=_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.strip() == (
        "pptbf: error: --workers: needs --scheduler local (a running cluster has its own "
        "workers)"), proc.stderr


def test_scheduler_without_workers_or_addon(tmp_path):
    """A scheduler with no workers, then with a worker that cannot import the addon
    (started outside the checkout, no PYTHONPATH): one-line errors, nothing submitted."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    sfile = tmp_path / "s.json"
    procs = []
    try:
        procs.append(subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port",
                                       "0", "--no-dashboard", "--scheduler-file", str(sfile)],
                                      cwd=str(tmp_path), env=_env(), stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not sfile.exists() or not sfile.read_text().strip():
            assert procs[0].poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        address = json.loads(sfile.read_text())["address"]
        jf = _jobs(tmp_path, "x")
        proc = _bake("--jobs", jf, "--scheduler", address, timeout=60)
        assert proc.returncode == 2 and proc.stderr == (
            f"pptbf: error: the Dask scheduler at {address} has no workers\n"), proc.stderr
        procs.append(subprocess.Popen([str(DASK), "worker", address, "--nthreads", "1",
                                       "--no-nanny", "--host", "127.0.0.1", "--no-dashboard"],
                                      cwd=str(tmp_path), env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        from distributed import Client
        with Client(address, timeout=30, set_as_default=False) as client:
            client.wait_for_workers(1, timeout=90)
        proc = _bake("--jobs", jf, "--scheduler", address, timeout=60)
        assert proc.returncode == 2, proc.stderr
        assert re.fullmatch(rf"pptbf: error: 1 workers of {re.escape(address)} cannot import "
                            rf"the addon package \(tcp://127\.0\.0\.1:\d+\): start "
                            rf"'dask scheduler' and 'dask worker' in the checkout with "
                            rf"PYTHONPATH set to it "
                            rf"\(docs/cluster\.md\)\n", proc.stderr), proc.stderr
        assert os.listdir(tmp_path / "x") == []
    finally:
        _stop(procs)


def test_cluster_argument_errors(tmp_path, capsys):
    """Bad cluster options and an unreachable scheduler: one line each, exit status 2
    (in process: the CLI's main())."""
    from addon import cli
    jf = _jobs(tmp_path, "x")
    with socket.socket() as s:   # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    job = ["--jobs", str(jf)]
    one = ["--preset", "bricks", "--size", "8", "--outputs", "mask", "--out", str(tmp_path)]
    cases = [
        (job + ["--workers", "2"], "--workers needs --scheduler local"),
        (job + ["--scheduler", "local", "--workers", "0"], "--workers must be at least 1, got 0"),
        (job + ["--scheduler", "not an address"], "invalid scheduler address 'not an address'"),
        (job + ["--scheduler", f"tcp://127.0.0.1:{port}"],
         f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port} within 5 s"),
        (one + ["--scheduler", "local"], "--scheduler needs --jobs"),
    ]
    for args, message in cases:
        t0 = time.monotonic()
        with pytest.raises(SystemExit) as exit_info:
            cli.main(["bake", *args])
        err = capsys.readouterr().err
        assert exit_info.value.code == 2, (args, err)
        assert err.count("\n") == 1 and err.startswith("pptbf: error: ") and message in err, \
            (args, err)
        assert time.monotonic() - t0 < 30
    assert os.listdir(tmp_path / "x") == []
