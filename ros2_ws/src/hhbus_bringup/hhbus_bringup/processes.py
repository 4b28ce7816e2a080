"""The node processes of a run: their environment, start (realtime: reniced), stop sequence and logs."""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
from pathlib import Path


def child_environment(extra: dict | None = None) -> dict:
    """The environment every node process of a run gets: the launcher's own (tools/env.sh's, so
    ros_wheels_bootstrapper does not re-exec and pids stay put), unbuffered output, and `extra`
    (the place for per-run settings such as ROS_DOMAIN_ID)."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra or {})
    return env


# realtime mode: the handshake nodes (plant, cycle, driver, controller) get a larger CPU share
# than the recorder and the rest of the machine. Measured on the 2-core bench machine, 65 s at
# 100 Hz: with it the stale-command watchdog no longer tripped (it did after 17-54 s without);
# SCHED_FIFO was tried and starved the nodes' discovery (their waits poll), so it is not offered.
REALTIME_NICE = -10


def raise_priority(nice: int):
    """preexec_fn: renice the child where permitted (root, CAP_SYS_NICE), else keep the default."""
    def apply():
        try:
            os.nice(nice)
        except (PermissionError, OSError):
            pass
    return apply


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _end_with_parent():
    """In the child: SIGTERM when the launcher dies (even by SIGKILL), so no node of a killed run
    lives on in its domain (prctl PR_SET_PDEATHSIG; Linux)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


class Process:
    def __init__(self, name: str, argv: list[str], log: Path, env: dict, preexec=None, pass_fds=()):
        """Start `argv`; `pass_fds`: descriptors the child keeps (the run's domain lock: the domain
        stays leased while any node of the run lives, hhbus_bringup.domains)."""
        self.name = name
        self.log_path = log
        self.log = open(log, "wb")

        def setup():
            _end_with_parent()
            if preexec is not None:
                preexec()
        self.popen = subprocess.Popen(argv, stdout=self.log, stderr=subprocess.STDOUT, env=env,
                                      stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=setup,
                                      pass_fds=tuple(pass_fds))
        self.expected_exit = False

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self):
        return self.popen.poll()

    def stop(self, timeouts=(5.0, 3.0, 2.0)) -> int:
        """SIGINT, then SIGTERM, then SIGKILL, each after its timeout; returns the exit status."""
        for sig, timeout in zip((signal.SIGINT, signal.SIGTERM, signal.SIGKILL), timeouts):
            if self.popen.poll() is not None:
                break
            try:
                self.popen.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        rc = self.popen.wait()
        self.log.close()
        return rc

    def describe_exit(self) -> str:
        rc = self.popen.returncode
        if rc is None:
            return "running"
        if rc < 0:
            return f"killed by {signal.Signals(-rc).name}"
        return f"exit status {rc}"

    def tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])
