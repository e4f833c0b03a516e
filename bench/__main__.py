# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m bench [NAME ...]``: run the benchmark scripts ``bench/bench_*.py``.

Each script runs in its own process from the repository root (so ``import addon``
works) and prints its own results. With NAMEs, only ``bench/bench_NAME.py``.
Exit status: non-zero if a script failed or none was found.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main(argv: list[str]) -> int:
    if argv:
        scripts = [HERE / f"bench_{name.removeprefix('bench_').removesuffix('.py')}.py" for name in argv]
        missing = [s.name for s in scripts if not s.is_file()]
        if missing:
            print(f"bench: not found: {', '.join(missing)}", file=sys.stderr)
            return 2
    else:
        scripts = sorted(HERE.glob("bench_*.py"))
        if not scripts:
            print("bench: no bench/bench_*.py script yet", file=sys.stderr)
            return 1
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    failed = []
    for script in scripts:
        print(f"== {script.relative_to(ROOT)}", flush=True)
        if subprocess.run([sys.executable, str(script)], cwd=ROOT, env=env).returncode != 0:
            failed.append(script.name)
    if failed:
        print(f"bench: failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
