"""Scalar helpers for the numba kernels of every package (issue 25: neutral ground, no package's
kernel imports another package's private helpers), the key of a kernel's sources and its
uncompiled form.

Python's `max(a, b)`/`min(a, b)` keep the first argument on a tie (so a signed zero or a NaN comes
out as in Python); numba's built-ins and `np.maximum` do not promise that. A kernel that must agree
bit for bit with a Python oracle uses these. Compiled with `cache=True`: a caller in another file
does not see a change of this file in its own cache, so tools/setup.sh's kernel stamp covers it.
"""
from __future__ import annotations

import sys
import types
import zlib

from numba import njit
from numba.core.dispatcher import Dispatcher


@njit(cache=True)
def _max(a, b):
    """Python's max(a, b): the first unless the second is larger."""
    return b if b > a else a


@njit(cache=True)
def _min(a, b):
    """Python's min(a, b): the first unless the second is smaller."""
    return b if b < a else a


py_max, py_min = _max, _min   # the public names


def sources_key(*modules) -> int:
    """crc32 of the source files of `modules` (modules, or functions and njit dispatchers: their
    module's file). numba's cache follows a function's own file only, so a kernel module compiles
    this key of the files it calls into and recompiles itself when they changed since."""
    files = set()
    for m in modules:
        if not isinstance(m, types.ModuleType):
            m = sys.modules[getattr(m, "py_func", m).__module__]
        files.add(m.__file__)
    key = 0
    for name in sorted(files):
        with open(name, "rb") as source:
            key = zlib.crc32(source.read(), key)
    return key


def uncompiled(function):
    """The Python source of an njit `function` with every njit function it calls, through every
    module, uncompiled too: NUMBA_DISABLE_JIT=1 for one call tree, in a process that compiles the
    rest (the same source run as Python: the compiled kernel's oracle and its debugging mode)."""
    return _uncompiled(function, {})


def _uncompiled(function, namespaces: dict):
    py = function.py_func if isinstance(function, Dispatcher) else function
    home = py.__globals__
    namespace = namespaces.get(id(home))
    if namespace is None:   # the module's globals with its dispatchers as their Python functions
        namespace = namespaces[id(home)] = dict(home)
        for name, value in home.items():
            if isinstance(value, Dispatcher):
                namespace[name] = _uncompiled(value, namespaces)
    return types.FunctionType(py.__code__, namespace, py.__name__, py.__defaults__, py.__closure__)


__all__ = ["_max", "_min", "py_max", "py_min", "sources_key", "uncompiled"]
