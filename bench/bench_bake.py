# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake engine: peak memory (RSS) and time of a mask bake at growing sizes.

Each bake runs in its own child process (``python -m addon bake``); its peak RSS
is the child's ``ru_maxrss`` from ``os.wait4``, its time the wall clock of the
child, and its CPU time (user + system, from the same ``wait4``: less sensitive to
other load on a shared machine). Prints Mpx/s and MB per size, and the ratios to the
smallest size (time linear in pixels <=> s/Mpx constant; memory bounded <=> MB
nearly constant).

Usage: python bench/bench_bake.py [SIZE ...] [--preset NAME] [--outputs LIST]
                                 [--backends numpy,glsl,osl]
Default sizes 1024 2048 4096 (8192 takes minutes with numpy: pass it explicitly). With
several backends every size is baked by each, one after the other, and the throughput
ratio to the first backend is printed per size (the same machine, the same minute). The
peak RSS is the largest of the CLI process and its waited-for children (the OSL worker).
Record the figures in docs/benchmarks.md ("Bake: memory and time").
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_one(size: int, preset: str, outputs: str, fmt: str, workdir: str, backend="numpy"):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    out = tempfile.mkdtemp(prefix=f"bake{size}-", dir=workdir)
    cmd = [sys.executable, "-m", "addon", "bake", "--preset", preset, "--size", str(size),
           "--outputs", outputs, "--out", out, "--format", fmt, "--quiet", "--backend", backend]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    stdout, stderr = proc.stdout.read().decode(), proc.stderr.read().decode()
    proc.stdout.close()
    proc.stderr.close()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"bake {size} failed ({proc.returncode}):\n{stdout}\n{stderr}")
    for f in os.listdir(out):
        os.remove(os.path.join(out, f))
    os.rmdir(out)
    rss_mb = usage.ru_maxrss / 1024.0          # Linux: kilobytes
    cpu = usage.ru_utime + usage.ru_stime
    return wall, rss_mb, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sizes", nargs="*", type=int, default=[1024, 2048, 4096])
    ap.add_argument("--preset", default="cells")
    ap.add_argument("--outputs", default="mask")
    ap.add_argument("--format", default="png")
    ap.add_argument("--backends", default="numpy", help="comma-separated backends")
    ap.add_argument("--workdir", default=None, help="where the temporary output folders go")
    args = ap.parse_args(argv)
    workdir = args.workdir or tempfile.gettempdir()
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    print(f"bake of preset '{args.preset}', outputs {args.outputs}, {args.format}; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    print(f"{'backend':>8s} {'size':>6s} {'Mpx':>7s} {'wall s':>8s} {'Mpx/s':>7s} {'cpu s':>8s} "
          f"{'cpu s/Mpx':>9s} {'peak MB':>8s}")
    rows = {b: [] for b in backends}
    for n in sorted(args.sizes):
        for b in backends:
            wall, mb, cpu = run_one(n, args.preset, args.outputs, args.format, workdir, b)
            mpx = n * n / 1e6
            rows[b].append((n, mpx, wall, mb, cpu))
            print(f"{b:>8s} {n:6d} {mpx:7.2f} {wall:8.1f} {mpx / wall:7.3f} {cpu:8.1f} "
                  f"{cpu / mpx:9.2f} {mb:8.0f}", flush=True)
        base = rows[backends[0]][-1]
        for b in backends[1:]:
            r = rows[b][-1]
            print(f"{n}^2: {b} throughput x{base[2] / r[2]:.2f} of {backends[0]} (wall), "
                  f"peak RSS {r[3]:.0f} vs {base[3]:.0f} MB", flush=True)
    for b in backends:
        n0, mpx0, wall0, mb0, cpu0 = rows[b][0]
        for n, mpx, wall, mb, cpu in rows[b][1:]:
            print(f"{b}: {n}^2 vs {n0}^2: pixels x{mpx / mpx0:.0f}, wall x{wall / wall0:.2f}, "
                  f"cpu x{cpu / cpu0:.2f}, peak RSS x{mb / mb0:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
