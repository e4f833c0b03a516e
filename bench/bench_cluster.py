# SPDX-License-Identifier: GPL-3.0-or-later
"""Batch bakes on a Dask cluster: throughput against one process, and per-task overhead.

Starts a real ``dask scheduler`` and N ``dask worker`` processes (one thread each, on
127.0.0.1), then runs the same jobs file through ``python -m addon bake --jobs`` twice:
in one process (the baseline) and with ``--scheduler ADDR``. Both runs are CLI processes
timed by wall clock; the cluster is started (and its workers import the addon) before, and
stopped after: its start-up time is printed apart, as a farm's cluster is long-lived.

1. throughput: COUNT jobs of SIZE^2 (a preset's mask), ratio one process / cluster;
2. overhead: 64 and 1 tiny jobs (16^2) each way; the slope (T64 - T1) / 63 is the cost
   of one more job, in process and on the cluster (the connection is in T1 of both), in
   wall time and in CPU time (the CLI process plus the scheduler and workers: CPU time
   does not depend much on what else the machine runs). The idle cluster's own CPU rate
   (heartbeats, system monitors: measured for --idle seconds first) times the run's wall
   time is subtracted as "net" CPU. --count 0 skips the throughput run.

Usage: python bench/bench_cluster.py [--count 16] [--size 1024] [--workers 2] [--tiny 64]
Record the figures in docs/benchmarks.md ("Batch bakes on a Dask cluster").
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).with_name("dask")
PRESETS = ("bricks", "cells", "hexagons", "cobblestones")


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT)
    return env


def start_cluster(tmp: Path, workers: int):
    """(address, processes): a scheduler and ``workers`` workers, all connected."""
    from distributed import Client
    sfile = tmp / "scheduler.json"
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sfile)],
                              cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    while not sfile.exists() or not sfile.read_text().strip():
        if procs[0].poll() is not None:
            raise SystemExit("the scheduler did not start")
        time.sleep(0.1)
    address = json.loads(sfile.read_text())["address"]
    for k in range(workers):
        procs.append(subprocess.Popen([str(DASK), "worker", address, "--nworkers", "1",
                                       "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1",
                                       "--no-dashboard", "--name", f"w{k}"],
                                      cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
    with Client(address, timeout=30, set_as_default=False) as client:
        client.wait_for_workers(workers, timeout=120)
        # warm, like a farm's long-lived workers: the addon and numpy are imported
        client.run(lambda: importlib.import_module("addon.cli") and None)
    return address, procs


def stop(procs):
    for p in reversed(procs):
        p.terminate()
    for p in reversed(procs):
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def jobs_file(tmp: Path, tag: str, count: int, size: int) -> Path:
    out = tmp / tag
    out.mkdir()
    jobs = [{"preset": PRESETS[i % len(PRESETS)], "name": f"j{i:03d}", "size": size,
             "outputs": "mask", "out": str(out), "format": "png", "backend": "numpy"}
            for i in range(count)]
    path = tmp / f"{tag}.json"
    path.write_text(json.dumps(jobs))
    return path


def _cpu(procs) -> float:
    """user + system CPU seconds of the cluster's processes so far."""
    import psutil
    return sum(sum(psutil.Process(p.pid).cpu_times()[:2]) for p in procs)


def run_cli(jobs: Path, scheduler: str | None, workers=()) -> tuple:
    """(wall s, CPU s of the CLI process + the workers) of one jobs run."""
    cmd = [sys.executable, "-m", "addon", "bake", "--jobs", str(jobs), "--quiet"]
    if scheduler:
        cmd += ["--scheduler", scheduler]
    cpu0 = _cpu(workers)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read()
    proc.stdout.close()
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{err[-3000:]}")
    return wall, usage.ru_utime + usage.ru_stime + _cpu(workers) - cpu0


def same_files(a: Path, b: Path) -> bool:
    names = sorted(os.listdir(a))
    return names == sorted(os.listdir(b)) and all(
        (a / n).read_bytes() == (b / n).read_bytes() for n in names)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=16, help="jobs of the throughput run")
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tiny", type=int, default=64, help="tiny jobs of the overhead run")
    ap.add_argument("--idle", type=float, default=20.0,
                    help="seconds of idle cluster CPU measured first (subtracted as 'net')")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench-cluster-"))
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}; load average {os.getloadavg()[0]:.1f}")
    try:
        t0 = time.perf_counter()
        address, procs = start_cluster(tmp, args.workers)
        print(f"cluster start-up (scheduler + {args.workers} workers connected): "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
        try:
            cpu0 = _cpu(procs)
            time.sleep(args.idle)
            idle = (_cpu(procs) - cpu0) / args.idle
            print(f"idle cluster: {idle * 100:.1f} % of a core (scheduler + {args.workers} "
                  f"workers: heartbeats, monitors); subtracted below as 'net'", flush=True)
            rows = {}
            runs = (("big", args.count, args.size), ("tiny", args.tiny, 16), ("one", 1, 16))
            for tag, count, size in runs if args.count else runs[1:]:
                local = run_cli(jobs_file(tmp, f"{tag}-local", count, size), None)
                remote = run_cli(jobs_file(tmp, f"{tag}-dask", count, size), address, procs)
                remote = (remote[0], remote[1], remote[1] - idle * remote[0])
                same = same_files(tmp / f"{tag}-local", tmp / f"{tag}-dask")
                rows[tag] = (count, size, local, remote)
                print(f"{count:3d} jobs at {size}^2: one process {local[0]:7.2f} s "
                      f"(CPU {local[1]:6.2f} s), cluster {remote[0]:7.2f} s (CPU client + "
                      f"scheduler + workers {remote[1]:6.2f} s, net {remote[2]:6.2f} s): "
                      f"throughput x{local[0] / remote[0]:.2f}"
                      f"{'' if same else '  (FILES DIFFER)'}", flush=True)
        finally:
            stop(procs)
        n, _, (l64, c64), (r64, _, q64) = rows["tiny"]
        _, _, (l1, c1), (r1, _, q1) = rows["one"]
        per = [(a - b) / (n - 1) for a, b in ((l64, l1), (r64, r1), (c64, c1), (q64, q1))]
        print(f"one more 16^2 job (slope of {n} vs 1 jobs): one process {per[0] * 1e3:.0f} ms "
              f"wall / {per[2] * 1e3:.0f} ms CPU; cluster {per[1] * 1e3:.0f} ms wall "
              f"({args.workers} workers side by side) / {per[3] * 1e3:.0f} ms net CPU")
        print(f"cluster overhead per task: {(per[3] - per[2]) * 1e3:.0f} ms net CPU; fixed cost "
              f"of a cluster run (import distributed, connect; 1 tiny job) {r1:.2f} s vs "
              f"{l1:.2f} s wall, {q1:.2f} s vs {c1:.2f} s net CPU")
        if args.count:
            count, size, (lw, lc), (rw, rc, rn) = rows["big"]
            print(f"throughput {count} x {size}^2 masks: x{lw / rw:.2f} with {args.workers} "
                  f"workers (wall {lw:.1f} s -> {rw:.1f} s; CPU {lc:.1f} s -> {rc:.1f} s, "
                  f"net {rn:.1f} s)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
