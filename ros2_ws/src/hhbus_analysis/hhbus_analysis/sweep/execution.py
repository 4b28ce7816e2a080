"""Running a sweep (issue 16): `execute` runs the runs not yet stored on dask.distributed (a
LocalCluster on 127.0.0.1 sized to the cores, `local_cluster`, or the cluster at `--scheduler`) or
one by one in this process (`runs.run_one`), rows to the store as they arrive; Ctrl-C and a lost
scheduler keep the rows (`SchedulerLostError`); workers with other model code are refused first
(`check_workers`).
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from concurrent.futures import CancelledError
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable

from hhbus_analysis.sweep.runs import CodeMismatchError, local_code_hash, run_one
from hhbus_analysis.sweep.store import ResultStore
from hhbus_common.errors import HhbusError

class SchedulerLostError(HhbusError):
    """The Dask scheduler went away mid-sweep; the rows that arrived are stored, a rerun resumes."""


class ProgressBar:
    """One line on stderr: done/total, failures, runs per second, time left."""
    def __init__(self, total: int, enabled: bool = True):
        self.total, self.enabled = total, enabled
        self.done = self.failed = 0
        self.start = self.last = time.monotonic()

    def update(self, failed: bool = False, force: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        now = time.monotonic()
        if not self.enabled or (not force and now - self.last < 0.2 and self.done < self.total):
            return
        self.last = now
        rate = self.done / max(now - self.start, 1e-9)
        left = (self.total - self.done) / rate if rate > 0 else 0.0
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        sys.stderr.write(f"\r[{bar}] {self.done}/{self.total} runs, {self.failed} failed, {rate:5.2f} runs/s, "
                         f"{left:5.0f} s left ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


# Dask's nanny exports MALLOC_TRIM_THRESHOLD_=65536 to its workers; a fixed trim threshold also
# freezes glibc's mmap threshold at 128 KiB, so every large numpy temporary of the map search is a
# fresh mmap with its page faults (a run took ~15 % longer with it, measured in one process). The
# workers keep glibc's defaults, like the process that runs a sweep serially. The statistical
# profiler (a stack sample every 10 ms) is off: nobody looks at a dashboard here.
WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                 "distributed.worker.profile.enabled": False}


def local_cluster(workers: int | None = None):
    """A LocalCluster on 127.0.0.1 (worker processes, one thread each, dashboard off). The scheduler's
    HTTP server (its API, which distributed always starts) takes a free port of 127.0.0.1, not 8787:
    two clusters at once (parallel tests, two sweeps) do not collide."""
    import dask  # deferred: dask and distributed, heavy; only a sweep on a cluster needs them
    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    # the worker processes inherit SIGINT ignored: Ctrl-C (sent to the whole process group by a
    # terminal) interrupts only this process, which saves the rows and then stops the cluster
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with dask.config.set(WORKER_CONFIG):
            return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                dashboard_address="127.0.0.1:0", silence_logs=40)
    finally:
        signal.signal(signal.SIGINT, previous)


INTERRUPT_POLL_S = 0.05  # s: how often the Dask loop looks for Ctrl-C (and new results) when none arrived


@contextmanager
def _interrupt_at_safe_points():
    """Ctrl-C (SIGINT) as a flag the Dask loop reads between results (yields its reader), so the
    KeyboardInterrupt is raised in our loop, not wherever the signal lands inside distributed's
    threads and callbacks (one landing there was swallowed: the sweep ran to its end, exit 0). Only
    while SIGINT has Python's default handler (a shell's background job ignores it, and keeps doing
    so), and only in the main thread."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield flag.is_set
        return
    previous = signal.signal(signal.SIGINT, lambda _signum, _frame: flag.set())
    try:
        yield flag.is_set
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass
class SweepOutcome:
    total: int
    skipped: int
    ran: int
    failed: int
    wall_s: float
    store: ResultStore = field(repr=False, default=None)


def execute(runs: list[dict], params, cycles: dict, catalogue, store: ResultStore, client=None,
            progress: bool = True, flush_every_s: float = 1.0, on_row: Callable | None = None) -> SweepOutcome:
    """Run every run not yet in `store` on the Dask `client` (default: in this process, one after
    the other, `runs.run_one`); rows go to the store as they arrive, a part file at most
    every `flush_every_s`, compacted at the end (also when interrupted or the scheduler is lost:
    `SchedulerLostError`). A worker lost mid-run: the scheduler runs its tasks again elsewhere
    (run_id is the task key: one row per run, never two). Workers with other model code than the
    runs' stamps: `CodeMismatchError` before any run (`check_workers`)."""
    todo = [r for r in runs if r["run_id"] not in store.rows]
    outcome = SweepOutcome(total=len(runs), skipped=len(runs) - len(todo), ran=0, failed=0, wall_s=0.0, store=store)
    bar = ProgressBar(len(todo), progress)
    started = last_flush = time.monotonic()

    def take(row):
        nonlocal last_flush
        store.add(row)
        outcome.ran += 1
        outcome.failed += row["status"] != "ok"
        bar.update(row["status"] != "ok")
        if on_row is not None:
            on_row(row)
        if time.monotonic() - last_flush >= flush_every_s:
            store.flush()
            last_flush = time.monotonic()

    try:
        if client is None:  # in this process, one run after the other
            for run in todo:
                take(run_one(run, params, cycles, catalogue))
        elif todo:
            from distributed import as_completed  # deferred: distributed (see local_cluster)

            check_workers(client, todo)
            shared = client.scatter([params, cycles, catalogue], broadcast=True)
            futures = [client.submit(run_one, run, *shared, key=f"hhbus-run-{run['run_id']}", pure=False, retries=3)
                       for run in todo]
            with _interrupt_at_safe_points() as interrupted:
                pending = as_completed(futures)
                while not pending.is_empty():
                    if interrupted():
                        raise KeyboardInterrupt
                    done = pending.next_batch(block=False)
                    if not done:
                        time.sleep(INTERRUPT_POLL_S)
                    for future in done:
                        try:
                            row = future.result()
                        # distributed: "... cancelled for reason: scheduler-connection-lost", or the result's
                        # fetch cut (CommClosedError, an OSError; run_one returns its own errors as rows)
                        except (CancelledError, OSError) as exc:
                            raise SchedulerLostError(
                                f"the Dask scheduler {client.scheduler.address} was lost mid-sweep "
                                f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); "
                                f"{len(store.rows)} rows are stored in {store.directory}: rerun to resume") from None
                        take(row)
                        future.release()
    finally:
        bar.close()
        if outcome.ran or not store.path.is_file() or store.parts.is_dir():
            store.compact()
        outcome.wall_s = time.monotonic() - started
    return outcome


def check_workers(client, runs: list[dict]) -> None:
    """Before any run is submitted: every worker of the cluster must compute with the model code the
    runs' stamps name (`local_code_hash` on each worker); otherwise `CodeMismatchError` naming them.
    A worker that joins later is checked by each run it takes (`check_code`)."""
    expected = {r["stamp"].get("code_hash") for r in runs if isinstance(r.get("stamp"), dict)} - {None}
    if not expected:
        return
    bad = {address: h for address, h in client.run(local_code_hash).items() if h not in expected}
    if bad:
        raise CodeMismatchError(
            f"dask worker(s) {', '.join(f'{a} (code hash {h})' for a, h in sorted(bad.items()))} run other model "
            f"code than the sweep's runs ({', '.join(sorted(expected))}; hhbus_plant.maps.provenance.CODE_MODULES): "
            f"refused; run the sweep's commit on every worker host")
