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

`prestart()` starts the forkserver (its imports and the warm-up) at once, so that it runs while the
caller still imports and builds its jobs (`./hhbus compare` calls it before the CLI builds its parser);
`StudyPool` keeps one pool open for several rounds of jobs (compare's runs, then its figures).
"""
from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import os
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Callable

from hhbus_common.errors import ArgumentError

POOL_CONTEXT = "forkserver"  # no fork of a process with threads; the server imports PRELOAD once
# the modules the forkserver imports once for every worker; pool_warmup loads the compiled loop's kernels
# in the server, so a worker forked from it does not load (or compile) them again
PRELOAD = ("hhbus_analysis.simulation", "hhbus_analysis.compiled_loop", "hhbus_analysis.compare",
           "hhbus_analysis.batch", "hhbus_analysis.sweep", "hhbus_driver.driver", "hhbus_hst_ctrl.strategies",
           "hhbus_plant.dynamic_plant", "hhbus_analysis.pool_warmup")
# with figures drawn in the workers too (`prestart(figures=True)`): pyplot imported once, in the server
FIGURE_PRELOAD = ("hhbus_analysis.compare_plots", "matplotlib.pyplot")


def prestart(figures: bool = False) -> None:
    """Start the pool's forkserver now (PRELOAD, and FIGURE_PRELOAD with `figures`, imported and the
    kernels warmed in it while this process goes on); the pools of this process then fork from it. The
    preload is fixed when the server starts: call this before any pool of the process. matplotlib takes
    its backend from $MPLBACKEND as the server starts (the CLI sets Agg)."""
    multiprocessing.get_context(POOL_CONTEXT).set_forkserver_preload(
        list(PRELOAD + (FIGURE_PRELOAD if figures else ())))
    multiprocessing.forkserver.ensure_running()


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
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ArgumentError(f"argument --workers: {workers!r} is not a positive number of processes")
    return workers


class StudyPool:
    """`workers` processes (None: one per core; 1: none, the jobs run in this process) forked from the
    forkserver, kept for several `run`s; `initializer(*initargs)` once in each worker (here, with one
    worker). Started at its first `run`, with no more workers than that run has jobs. A context manager:
    `close()` (shutdown, pending jobs cancelled) at the end."""

    def __init__(self, workers: int | None = None, initializer: Callable | None = None, initargs: tuple = ()):
        self.workers = check_workers(workers)
        self.initializer, self.initargs = initializer, initargs
        self._pool = None
        self._initialized = False

    def run(self, jobs, progress: Callable | None = None, follow: Callable | None = None,
            here: Callable | None = None) -> list:
        """Every job's result in the jobs' order, the costliest first; `progress(job, result, seconds)` as
        each finishes. `follow(i, result)`, as job i's result is in: more jobs (or none) for the same pool,
        started at once behind those waiting (compare's figures, each as soon as the runs it draws are in);
        their results follow the jobs' in the returned list, in the order they were given. `here(job)`:
        True for a job this process runs itself once the others are on their way (compare's DP bounds,
        which need none of the loop's kernels, while the workers still start). A failed job raises here,
        and the rest of this run is cancelled."""
        jobs = list(jobs)
        order = sorted(range(len(jobs)), key=lambda i: -jobs[i].cost)
        results: list = [None] * len(jobs)
        extra: list = []  # the follow-up jobs, then their results
        if self._pool is None and (self.workers == 1 or len(jobs) <= 1):
            if self.initializer is not None and not self._initialized:
                self.initializer(*self.initargs)
                self._initialized = True
            for i in order:
                results[i], seconds = _timed(jobs[i])
                if progress is not None:
                    progress(jobs[i], results[i], seconds)
                extra += list(follow(i, results[i]) or ()) if follow is not None else []
            extra_results = []
            for job in extra:
                result, seconds = _timed(job)
                extra_results.append(result)
                if progress is not None:
                    progress(job, result, seconds)
            return results + extra_results
        if self._pool is None:
            context = multiprocessing.get_context(POOL_CONTEXT)
            context.set_forkserver_preload(list(PRELOAD))  # no effect once prestart() started the server
            self._pool = ProcessPoolExecutor(max_workers=min(self.workers, len(jobs)), mp_context=context,
                                             initializer=self.initializer, initargs=self.initargs)
        mine = [i for i in order if here is not None and here(jobs[i])]
        index: dict = {}

        def submit_all():  # the first submits wait for the forkserver to fork the workers
            for i in order:
                if i not in mine:
                    index[self._pool.submit(_timed, jobs[i])] = i

        submitting = threading.Thread(target=submit_all, name="study-pool-submit", daemon=True)
        submitting.start()
        mine_results, mine_error = [], None
        try:  # this process's own jobs meanwhile (their follow-ups once every job is submitted)
            for i in mine:
                results[i], seconds = _timed(jobs[i])
                mine_results.append(i)
                if progress is not None:
                    progress(jobs[i], results[i], seconds)
        except BaseException as exc:  # noqa: BLE001 - raised below, once the submitting thread is done
            mine_error = exc
        submitting.join()
        rank = {i: r for r, i in enumerate(order)}
        pending = set(index)
        extra_index: dict = {}
        extra_results: dict = {}
        if mine_error is not None:
            for future in pending:
                future.cancel()
            raise mine_error

        def followed(i):
            for job in (follow(i, results[i]) or ()) if follow is not None else ():
                f = self._pool.submit(_timed, job)
                extra_index[f] = len(extra)
                extra.append(job)
                pending.add(f)

        try:
            for i in mine_results:
                followed(i)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=lambda f: rank.get(index.get(f), len(order) + extra_index.get(f, 0))):
                    if future in extra_index:
                        k = extra_index[future]
                        extra_results[k], seconds = future.result()
                        if progress is not None:
                            progress(extra[k], extra_results[k], seconds)
                        continue
                    i = index[future]
                    results[i], seconds = future.result()
                    if progress is not None:
                        progress(jobs[i], results[i], seconds)
                    followed(i)
        except BaseException:
            for future in pending:
                future.cancel()
            raise
        return results + [extra_results[k] for k in range(len(extra))]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> "StudyPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_jobs(jobs, workers: int | None = None, progress: Callable | None = None,
             initializer: Callable | None = None, initargs: tuple = ()) -> list:
    """Every job's result in the jobs' order, `workers` processes at once (None: one per core; 1: in
    this process), the costliest first; `progress(job, result, seconds)` as each finishes;
    `initializer(*initargs)` once in each worker (and here, with one worker). A failed job raises
    here, and the rest is cancelled. (One StudyPool for one round of jobs.)"""
    with StudyPool(workers, initializer, initargs) as pool:
        return pool.run(jobs, progress)


__all__ = ["Job", "run_jobs", "StudyPool", "prestart", "Progress", "check_workers", "POOL_CONTEXT", "PRELOAD",
           "FIGURE_PRELOAD"]
