"""Realtime plumbing without ROS (issue 29): a fixed-bin histogram, the OS settings of a periodic
thread, and the period loop itself (sleep, then a short spin to the deadline, monotonic clock).

What each OS setting buys (docs/realtime.md has the measurements):

- ``SCHED_FIFO`` (priority 1..99) for the period thread: it preempts every normal (SCHED_OTHER)
  thread the moment its sleep ends, so a busy machine delays a tick by the scheduler's wake-up
  latency (microseconds) instead of a CFS time slice (milliseconds). Needs root or CAP_SYS_NICE
  (RLIMIT_RTPRIO); refused otherwise, and said so. Linux throttles real-time threads to 95 % of a
  core (sched_rt_runtime_us), so a runaway thread cannot lock the machine.
- ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault (first touch, reclaim) in the hot path.
  Needs RLIMIT_MEMLOCK above the process' size (root: unlimited); refused otherwise.
- CPU affinity: the whole loop (the period thread, the executor's, the middleware's threads, in a
  process of their own the nodes answering the plant) on one CPU, the last one by default: warm
  caches, no migration, and above all (``pin_process_threads``) a vCPU taken away by the
  hypervisor freezes the whole loop rather than half of it (a late period, not stale commands).
- timer slack 1 ns (``PR_SET_TIMERSLACK``): a normal thread's sleep ends within microseconds of the
  request instead of up to the default 50 us slack (a SCHED_FIFO thread has no slack anyway).
"""
from __future__ import annotations

import ctypes
import math
import os
import time

import numpy as np

_MCL_CURRENT, _MCL_FUTURE = 1, 2
_PR_SET_TIMERSLACK = 29


class Histogram:
    """Counts of non-negative values (s) in bins of ``resolution_s`` up to ``limit_s`` (larger values
    in one overflow bin, whose percentile is the maximum, kept exactly): percentiles at any time
    (a cumulative sum of 50,000 bins, ~50 us, at each 1 Hz status), no allocation per value (a list of every period grows by 8.6 MB per 10 min at 1 kHz and its sort at each 1 Hz
    status took the executor's time)."""

    def __init__(self, resolution_s: float = 1e-6, limit_s: float = 0.05):
        self.resolution_s = float(resolution_s)
        self.n_bins = int(math.ceil(limit_s / resolution_s))
        self.counts = np.zeros(self.n_bins + 1, dtype=np.int64)
        self.count = 0
        self.max = float("nan")

    def add(self, value: float) -> None:
        i = int(value / self.resolution_s)
        if i > self.n_bins:
            i = self.n_bins
        elif i < 0:
            i = 0
        self.counts[i] += 1
        self.count += 1
        if not value <= self.max:  # also the first (max NaN)
            self.max = value

    def percentile(self, q: float) -> float:
        """The q-th percentile (nearest rank), as the upper edge of its bin (within one resolution
        above the exact value; the overflow bin gives the maximum); NaN when empty."""
        if not self.count:
            return float("nan")
        rank = min(self.count, max(1, int(math.ceil(q / 100.0 * self.count))))
        i = int(np.searchsorted(np.cumsum(self.counts), rank))
        return self.max if i >= self.n_bins else min(self.max, (i + 1) * self.resolution_s)


def _libc():
    return ctypes.CDLL(None, use_errno=True)


def apply_realtime_settings(priority: int = 0, cpu: int = -1, lock_memory: bool = False) -> dict[str, str]:
    """Apply to the calling thread (Linux: scheduling and affinity are per thread) what the OS allows;
    returns what each setting did (``"on ..."`` or ``"refused: ..."``/``"off"``), for the diagnostics."""
    out: dict[str, str] = {}
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
            out["sched"] = f"SCHED_FIFO {int(priority)}"
        except (PermissionError, OSError, AttributeError) as exc:
            out["sched"] = f"refused: SCHED_FIFO {int(priority)} ({exc.__class__.__name__})"
    else:
        out["sched"] = "off"
    if cpu >= 0:
        try:
            os.sched_setaffinity(0, {int(cpu)})
            out["affinity"] = f"cpu {int(cpu)}"
        except (OSError, ValueError) as exc:
            out["affinity"] = f"refused: cpu {int(cpu)} ({exc.__class__.__name__})"
    else:
        out["affinity"] = "off"
    if lock_memory:
        try:
            libc = _libc()
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
                raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
            out["mlockall"] = "on"
        except (OSError, AttributeError) as exc:
            out["mlockall"] = f"refused: {exc}"
    else:
        out["mlockall"] = "off"
    try:
        _libc().prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)
        out["timer_slack"] = "1 ns"
    except (OSError, AttributeError):
        out["timer_slack"] = "default"
    return out


def raise_process_threads(priority: int, pid: int | str = "self") -> str:
    """SCHED_FIFO ``priority`` for every thread of process ``pid`` (default this one) that still runs
    SCHED_OTHER (the middleware's event and receive threads, a node's executor): a normal thread that
    holds a lock or the GIL a real-time thread waits for is then never preempted by the rest of the
    machine (priority inversion). Returns what it did, for the diagnostics."""
    raised, refused = 0, 0
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError as exc:
        return f"refused: {exc.__class__.__name__}"
    for tid in tids:
        try:
            if os.sched_getscheduler(int(tid)) == os.SCHED_OTHER:
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(int(priority)))
                raised += 1
        except (OSError, ValueError):
            refused += 1
    return f"SCHED_FIFO {int(priority)}: {raised} threads" + (f", {refused} refused" if refused else "")


def pin_process_threads(cpu: int, pid: int | str = "self") -> str:
    """Pin every thread of process ``pid`` (default this one) to ``cpu`` (threads created later
    inherit it from their creator). On a virtual machine whose host takes a vCPU away for tens of
    ms at a time (steal time), a loop spread over two vCPUs sees one half run on while the other is
    frozen: the plant ticks on and the commands go stale. On one vCPU the loop freezes as a whole,
    and a freeze is a late period, not a stale command."""
    pinned, refused = 0, 0
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError as exc:
        return f"refused: {exc.__class__.__name__}"
    for tid in tids:
        try:
            os.sched_setaffinity(int(tid), {int(cpu)})
            pinned += 1
        except (OSError, ValueError):
            refused += 1
    return f"cpu {int(cpu)}: {pinned} threads" + (f", {refused} refused" if refused else "")


def loop_cpu(setting: int) -> int | None:
    """The CPU a realtime loop is pinned to: ``setting`` -1 = the machine's last CPU, -2 = none."""
    if setting == -2:
        return None
    return (os.cpu_count() or 1) - 1 if setting == -1 else int(setting)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_CLOCK_MONOTONIC, _TIMER_ABSTIME = 1, 1
try:
    _clock_nanosleep = _libc().clock_nanosleep
    _clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
except (OSError, AttributeError):  # not Linux/glibc: time.sleep below
    _clock_nanosleep = None


def sleep_until(deadline: float) -> None:
    """Sleep until ``deadline`` (time.monotonic s, CLOCK_MONOTONIC) with an absolute
    clock_nanosleep: no drift from computing the remaining time, and the GIL is released while it
    sleeps (a ctypes call), so the executor's thread answers the commands meanwhile."""
    if _clock_nanosleep is None:
        remaining = deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
        return
    sec = int(deadline)
    ts = _Timespec(sec, int((deadline - sec) * 1e9))
    while _clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) == 4:  # EINTR
        pass


def wait_until(deadline: float, spin_s: float) -> float:
    """Sleep until ``spin_s`` before ``deadline`` (time.monotonic s), then spin on the clock to it;
    returns the time reached (>= deadline). The spin is what makes the tick land within a few us
    when the wake-up latency is not small (a normal thread, a loaded machine); it holds the GIL, so
    keep it short (other threads of the process, e.g. the executor answering the commands, wait
    meanwhile)."""
    if deadline - time.monotonic() > spin_s:
        sleep_until(deadline - spin_s)
    now = time.monotonic()
    while now < deadline:
        now = time.monotonic()
    return now
