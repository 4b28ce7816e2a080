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

from numba import config as numba_config, njit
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


def call_tree(function) -> list:
    """The njit dispatchers `function` (one) calls, directly or through others, through every module,
    each after the ones it calls (callees first), `function` last. Read from the Python source's code
    objects: a global name or a module attribute that is a dispatcher, and a closure's dispatchers."""
    order, seen = [], set()

    def visit(dispatcher):
        if id(dispatcher) in seen:
            return
        seen.add(id(dispatcher))
        for callee in _callees(dispatcher):
            visit(callee)
        order.append(dispatcher)

    visit(function)
    return order


def _is_kernel(value) -> bool:
    """An njit dispatcher; with NUMBA_DISABLE_JIT (njit then returns the function) a function of hhbus."""
    if isinstance(value, Dispatcher):
        return True
    return (numba_config.DISABLE_JIT and isinstance(value, types.FunctionType)
            and getattr(value, "__module__", "").startswith("hhbus"))


def _callees(dispatcher) -> list:
    py = getattr(dispatcher, "py_func", dispatcher)
    names, codes = [], [py.__code__]
    while codes:   # the function's code and any nested code (comprehensions, inner functions)
        code = codes.pop()
        names += [n for n in code.co_names if n not in names]
        codes += [c for c in code.co_consts if isinstance(c, types.CodeType)]
    found = [cell.cell_contents for cell in py.__closure__ or () if _is_kernel(cell.cell_contents)]
    for name in names:
        value = py.__globals__.get(name)
        if _is_kernel(value):
            found.append(value)
        elif isinstance(value, types.ModuleType):   # `module.kernel(...)`: the attribute names are in co_names
            found += [v for n in names if _is_kernel(v := getattr(value, n, None))]
    unique = {id(d): d for d in found if d is not dispatcher}
    return list(unique.values())


def recompile_call_tree(*functions) -> int:
    """Recompile `functions` and every njit function they call, once their machine code is stale (a
    key compiled into them differs from their sources' now): numba's cache follows a function's own
    file only, so a caller's cached code, and a callee's loaded with it, keep an old callee after that
    callee's file changed. Every on-disk cache of the call trees is dropped first (a callee with no
    machine code in this process is then compiled afresh as its caller compiles), then those with
    machine code in this process are recompiled, callees first. Returns how many were recompiled."""
    tree = list({id(d): d for f in functions for d in call_tree(f)}.values())
    for dispatcher in tree:
        dispatcher._cache.flush()   # numba's per-function cache (a NullCache without cache=True)
    recompiled = 0
    for dispatcher in tree:
        if dispatcher.signatures:
            dispatcher.recompile()
            recompiled += 1
    return recompiled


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


__all__ = ["_max", "_min", "py_max", "py_min", "sources_key", "call_tree", "recompile_call_tree", "uncompiled"]
