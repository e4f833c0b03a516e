# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake jobs and database chunks on a Dask distributed cluster (docs/cluster.md).

``python -m addon bake --jobs FILE --scheduler tcp://HOST:8786`` submits one task per
job to a running scheduler; ``--scheduler local --workers N`` starts a local cluster of
N single-threaded worker processes. No bpy here, and ``distributed`` is imported only
when a cluster is asked for, so the rest of the CLI never needs it.

Cancelling (Ctrl-C or SIGTERM on the client): Dask cannot stop a task that is already
running in a worker thread (``Future.cancel`` only forgets its result), and a task
that ran on would still rename its files into place. So every task polls a
``distributed.Event`` (one per run, named ``pptbf-cancel-<uuid>``) through the bake
engine's ``cancel()`` hook; the client sets it, and waits for the running tasks to end
with ``BakeCancelled`` (the engine removes its temporary files on any exception) before
it closes the cluster. Tasks not started yet see the event first thing and return at
once. A worker *process* that is killed mid-bake (``kill -9``, machine lost) can leave
``.NAME.PID-XXXX.tmp.EXT`` files in the output folder; never a final file half written.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import sys
import time
import uuid

PROG = "pptbf"
CONNECT_TIMEOUT = 5.0      # seconds to reach a scheduler before giving up
CANCEL_WAIT = 60.0         # seconds the client waits for running tasks to stop on cancel
CANCEL_POLL = 0.25         # seconds between two looks at the cancel event on a worker
PATH_FIELDS = ("params", "out", "tables")   # job fields that are paths

_ADDRESS = re.compile(r"^(tcp|tls|ucx|inproc)://\S+$|^[^\s/:]+:\d+$")


class ClusterError(Exception):
    """A cluster that cannot be used (one line, naming the address)."""


def _distributed():
    try:
        import distributed
    except ImportError:
        raise ClusterError("--scheduler needs the 'distributed' package (install "
                           "requirements.txt into the environment)") from None
    return distributed


# ------------------------------------------------------------------------ connecting

def _quiet_logs():
    # distributed logs every worker start/stop at INFO on stderr; keep the CLI's own lines
    import logging
    for name in ("distributed", "distributed.scheduler", "distributed.worker",
                 "distributed.nanny", "distributed.core", "distributed.http.proxy"):
        logging.getLogger(name).setLevel(logging.WARNING)


def _local_cluster(workers: int | None):
    distributed = _distributed()
    n = workers if workers else max(1, os.cpu_count() or 1)
    _quiet_logs()
    # one thread per process: the numpy evaluator is single threaded and holds the GIL
    return distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                    host="127.0.0.1", dashboard_address=None,
                                    silence_logs=40, preload=[__name__])


@contextlib.contextmanager
def client_for(scheduler: str, workers: int | None = None, timeout: float = CONNECT_TIMEOUT):
    """A connected ``distributed.Client``: ``scheduler`` is an address (``tcp://host:8786``)
    or ``local`` (a local cluster of ``workers`` processes, stopped on exit)."""
    distributed = _distributed()
    address = str(scheduler).strip()
    cluster = None
    if address == "local":
        cluster = _local_cluster(workers)
        target = cluster
    else:
        if workers is not None:
            raise ClusterError("--workers needs --scheduler local (a running cluster has "
                               "its own workers)")
        if not _ADDRESS.match(address):
            raise ClusterError(f"invalid scheduler address '{address}' (expected "
                               f"tcp://HOST:PORT or 'local')")
        target = address
    try:
        try:
            client = distributed.Client(target, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError) as ex:
            raise ClusterError(f"cannot reach the Dask scheduler at {address} within "
                               f"{timeout:g} s ({type(ex).__name__})") from None
        except Exception as ex:   # noqa: BLE001 - something answered, not a scheduler
            raise ClusterError(f"no Dask scheduler at {address} ({type(ex).__name__}: "
                               f"{' '.join(str(ex).split())[:120]})") from None
        try:
            _check_environment(client, address)
            yield client
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def _check_environment(client, address: str):
    """The scheduler and every worker must import the addon package (the scheduler
    unpickles the tasks too): a worker that cannot dies on its first task, and the jobs
    would wait for ever. Also: at least one worker."""
    from importlib.util import find_spec   # pickled by reference: any Python has it
    if not client.scheduler_info()["workers"]:
        raise ClusterError(f"the Dask scheduler at {address} has no workers")
    hint = ("start 'dask scheduler' and 'dask worker' in the checkout with PYTHONPATH set "
            "to it (docs/cluster.md)")
    if client.run_on_scheduler(find_spec, "addon") is None:
        raise ClusterError(f"the Dask scheduler at {address} cannot import the addon "
                           f"package: {hint}")
    missing = sorted(w for w, spec in client.run(find_spec, "addon").items() if spec is None)
    if missing:
        names = ", ".join(missing[:3]) + (", ..." if len(missing) > 3 else "")
        raise ClusterError(f"{len(missing)} workers of {address} cannot import the addon "
                           f"package ({names}): {hint}")


# ------------------------------------------------------------------------ worker side

def dask_setup(worker):
    """Preload hook of the local cluster's workers (``preload=["addon.cluster"]``): Ctrl-C
    in a terminal signals the whole process group, and a worker process killed by it would
    leave its running bake's temporary files; the client cancels the tasks instead."""
    import threading
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_address() -> str:
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return "local"


class _EventCancel:
    """``cancel()`` for the bake engine: True once the run's cancel event is set
    (looked at most every CANCEL_POLL seconds: each look is a scheduler round trip)."""

    def __init__(self, event_name: str | None):
        self.name, self.event, self.next, self.set = event_name, None, 0.0, False

    def __call__(self) -> bool:
        if self.name is None or self.set:
            return self.set
        now = time.monotonic()
        if now >= self.next:
            if self.event is None:
                from distributed import Event
                self.event = Event(self.name)
            self.set = bool(self.event.is_set())
            self.next = now + CANCEL_POLL
        return self.set


def run_job(job: dict, tag: str, cancel_event: str | None = None) -> dict:
    """One bake job on a worker (module level: pickled by reference). Returns a small
    record: tag, worker, seconds, and either ``result`` (the BakeResult: files, stats)
    or ``error`` (the one-line message the local run prints) or ``cancelled``."""
    from . import cli
    from .core.bake import BakeCancelled
    t0 = time.perf_counter()
    record = {"tag": tag, "worker": _worker_address(), "result": None, "error": None,
              "cancelled": False}
    cancel = _EventCancel(cancel_event)
    try:
        if cancel():
            raise BakeCancelled("bake cancelled")
        record["result"] = cli.run_bake_job(job, where=tag, base_dir=None, quiet=True,
                                            cancel=cancel)
    except BakeCancelled:
        record["cancelled"] = True
    except Exception as ex:   # noqa: BLE001 - reported as the job's error, others go on
        record["error"] = cli.job_error_message(tag, ex)
    record["seconds"] = time.perf_counter() - t0
    return record


# ------------------------------------------------------------------------ client side

def absolute_job(job, base_dir: str):
    """The job with its relative paths made absolute against ``base_dir`` (on the client:
    workers may run in another folder or on another machine)."""
    if not isinstance(job, dict):
        return job
    out = dict(job)
    for key in PATH_FIELDS:
        val = out.get(key)
        if isinstance(val, str) and val and not os.path.isabs(val):
            out[key] = os.path.normpath(os.path.join(base_dir, val))
    return out


def _future_error(tag: str, ex: BaseException) -> str:
    """A task that failed outside ``run_job`` (the worker could not load it, died...)."""
    msg = " ".join(str(ex).split())
    if isinstance(ex, ModuleNotFoundError) and "addon" in msg:
        return (f"{tag}: the worker cannot import the addon package ({msg}); start workers "
                f"in the checkout with PYTHONPATH set to it (docs/cluster.md)")
    return f"{tag}: {type(ex).__name__}: {msg}"


def _print_record(rec: dict, report) -> bool:
    """Print one finished job like the local run; True when it succeeded."""
    if rec["error"] is not None:
        sys.stderr.write(f"{PROG}: error: {rec['error']} (worker {rec['worker']})\n")
        sys.stderr.flush()
        return False
    if rec["cancelled"]:
        sys.stderr.write(f"{PROG}: error: {rec['tag']}: cancelled\n")
        sys.stderr.flush()
        return False
    report(rec["result"], rec["tag"])
    print(f"{PROG}: {rec['tag']}: ran on worker {rec['worker']} in {rec['seconds']:.2f} s")
    sys.stdout.flush()
    return True


def _cancel(client, futures, event):
    """Tell the running tasks to stop, wait for them (their temp files go), forget the rest."""
    distributed = _distributed()
    pending = [f for f in futures if not f.done()]
    sys.stderr.write(f"{PROG}: cancelling {len(pending)} outstanding jobs\n")
    sys.stderr.flush()
    event.set()
    try:
        client.sync(distributed.client._wait, pending, timeout=CANCEL_WAIT)
    except (TimeoutError, KeyboardInterrupt):
        pass
    stuck = [f for f in pending if not f.done()]
    if stuck:
        sys.stderr.write(f"{PROG}: {len(stuck)} jobs did not stop within {CANCEL_WAIT:g} s: "
                         f"their temporary files may remain in the output folders\n")
        sys.stderr.flush()
    client.cancel(pending)


def bake_jobs(jobs: list, base_dir: str, scheduler: str, workers: int | None = None,
              tags: list | None = None, report=None) -> list:
    """Bake ``jobs`` (the jobs file's list) on the cluster; print each result as it
    comes back; return the 1-based numbers of the failed jobs. KeyboardInterrupt (the
    CLI raises one for SIGTERM / SIGHUP too) cancels the outstanding jobs, re-raised."""
    from . import cli
    distributed = _distributed()
    report = report or cli._report
    tags = tags or [cli.job_tag(i, job) for i, job in enumerate(jobs, 1)]
    with client_for(scheduler, workers) as client:
        event_name = f"pptbf-cancel-{uuid.uuid4().hex}"
        event = distributed.Event(event_name, client=client)
        index, futures, failed = {}, [], []
        try:
            for i, (job, tag) in enumerate(zip(jobs, tags), 1):
                fut = client.submit(run_job, absolute_job(job, base_dir), tag, event_name,
                                    key=f"pptbf-job-{i}-{uuid.uuid4().hex[:8]}", pure=False)
                index[fut.key] = i
                futures.append(fut)
            for fut in distributed.as_completed(futures, loop=client.loop):
                i = index[fut.key]
                try:
                    rec = fut.result()
                except KeyboardInterrupt:
                    raise
                except BaseException as ex:   # noqa: BLE001 - also CancelledError; others finish
                    sys.stderr.write(f"{PROG}: error: {_future_error(tags[i - 1], ex)}\n")
                    sys.stderr.flush()
                    failed.append(i)
                    continue
                if not _print_record(rec, report):
                    failed.append(i)
        except KeyboardInterrupt:
            _cancel(client, futures, event)
            raise
    return sorted(failed)


def dask_map(client):
    """``map_fn(func, items)`` for the database builder: one task per item (func must be
    picklable by reference: a module-level function of the addon package). It submits
    every item at once and returns an iterator over the results in the order of
    ``items``, each as soon as it and those before it are back. An error, Ctrl-C or
    closing the iterator early cancels the outstanding tasks."""
    def map_fn(func, items):
        futures = client.map(func, list(items), pure=False)
        return _in_order(client, futures)
    return map_fn


def _in_order(client, futures):
    try:
        for fut in futures:
            yield fut.result()
    except BaseException:   # KeyboardInterrupt, a failed chunk, GeneratorExit
        client.cancel(futures)
        raise
