"""The independent runs of a study on one process pool (issue 26).

`compare`, `results` and the mismatch study are many runs that share nothing: a variant on a cycle
(compare.run_variant), the DP bounds of a cycle (compare.bound_results), a batch scenario (the mismatch study's
plants, batch.run_scenario_here). `run_jobs` puts all of them, of every cycle, on one pool, the
costliest first (so the VECTO cycle does not start last), a progress line per job on stderr
(`Progress`), and returns the results in the jobs' order. One pool for the whole study: each worker
imports the modules once (the forkserver preloads them) and loads the numba kernels and the data
once (hhbus_analysis.pool_warmup: in the forkserver, before any worker is forked), where a pool per
cycle paid that at every cycle. Each job is deterministic, its result the
same on any worker and in this process.
"""
from __future__ import annotations

import multiprocessing
import os
import sys
import time
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Callable

POOL_CONTEXT = "forkserver"  # no fork of a process with threads; the server imports PRELOAD once
# the modules the forkserver imports once for every worker; pool_warmup loads the compiled loop's kernels
# in the server, so a worker forked from it does not load (or compile) them again
PRELOAD = ("hhbus_analysis.simulation", "hhbus_analysis.compiled_loop", "hhbus_analysis.compare",
           "hhbus_analysis.batch", "hhbus_analysis.sweep", "hhbus_driver.driver", "hhbus_hst_ctrl.strategies",
           "hhbus_plant.dynamic_plant", "hhbus_analysis.pool_warmup")


@dataclass(frozen=True)
class Job:
    """One run: `fn(*args, **kwargs)` (a module-level function: it is pickled by name), `label` (the
    progress line), `cost` (the order, larger first: seconds of cycle x the loop's cost)."""
    fn: Callable
    args: tuple
    kwargs: dict = field(default_factory=dict)
    label: str = ""
    cost: float = 0.0


def _timed(job: Job):
    started = time.perf_counter()
    result = job.fn(*job.args, **job.kwargs)
    return result, time.perf_counter() - started


def _loop_of(result) -> str:
    summary = result if isinstance(result, dict) else getattr(result, "summary", None)
    return summary.get("loop") or "" if isinstance(summary, dict) else ""


class Progress:
    """One line per finished job on stderr: done/total, the job, the loop it ran on, its time, the time so far."""

    def __init__(self, total: int, what: str, stream=None):
        self.total, self.what, self.done = total, what, 0
        self.stream = stream if stream is not None else sys.stderr
        self.started = time.perf_counter()

    def __call__(self, job: Job, result, seconds: float) -> None:
        self.done += 1
        loop = _loop_of(result)
        self.stream.write(f"{self.what}: {self.done}/{self.total} {job.label}{' on ' + loop if loop else ''} "
                          f"{seconds:.1f} s ({time.perf_counter() - self.started:.0f} s)\n")
        self.stream.flush()


def check_workers(workers) -> int:
    """`workers` as a positive int (None: one per core); ArgumentError otherwise."""
    from hhbus_common.errors import ArgumentError
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ArgumentError(f"argument --workers: {workers!r} is not a positive number of processes")
    return workers


def run_jobs(jobs, workers: int | None = None, progress: Callable | None = None,
             initializer: Callable | None = None, initargs: tuple = ()) -> list:
    """Every job's result in the jobs' order, `workers` processes at once (None: one per core; 1: in
    this process), the costliest first; `progress(job, result, seconds)` as each finishes;
    `initializer(*initargs)` once in each worker (and here, with one worker). A failed job raises
    here, and the rest is cancelled."""
    jobs = list(jobs)
    workers = min(check_workers(workers), max(1, len(jobs)))
    order = sorted(range(len(jobs)), key=lambda i: -jobs[i].cost)
    results: list = [None] * len(jobs)
    if workers == 1:
        if initializer is not None:
            initializer(*initargs)
        for i in order:
            results[i], seconds = _timed(jobs[i])
            if progress is not None:
                progress(jobs[i], results[i], seconds)
        return results
    context = multiprocessing.get_context(POOL_CONTEXT)
    context.set_forkserver_preload(list(PRELOAD))
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=initializer, initargs=initargs)
    try:
        index = {pool.submit(_timed, jobs[i]): i for i in order}
        pending = set(index)
        while pending:
            done, pending = wait(pending, return_when=FIRST_EXCEPTION)
            for future in done:
                i = index[future]
                results[i], seconds = future.result()
                if progress is not None:
                    progress(jobs[i], results[i], seconds)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return results


__all__ = ["Job", "run_jobs", "Progress", "check_workers", "POOL_CONTEXT", "PRELOAD"]
