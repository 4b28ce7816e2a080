"""Ending a process without the interpreter's finalization, once its outputs are closed."""
from __future__ import annotations

import atexit
import os
import sys


def exit_process(code: int) -> None:
    """End this process with `code`: the atexit handlers run and stdout and stderr are flushed, then
    os._exit, without the interpreter's finalization. For a process whose outputs are all written and
    closed by then: the finalization only tears down native objects, numba's and LLVM's (0.5 s at the
    end of compare and results) or rclpy's and Fast DDS's (a loaded realtime composed graph died by
    SIGSEGV there once in about 30-75 runs, after its stats were written: docs/realtime.md)."""
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said on it
            pass
    os._exit(code)
