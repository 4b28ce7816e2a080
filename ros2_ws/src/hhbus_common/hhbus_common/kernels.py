"""Scalar helpers for the numba kernels of every package (issue 25: neutral ground, no package's
kernel imports another package's private helpers).

Python's `max(a, b)`/`min(a, b)` keep the first argument on a tie (so a signed zero or a NaN comes
out as in Python); numba's built-ins and `np.maximum` do not promise that. A kernel that must agree
bit for bit with a Python oracle uses these. Compiled with `cache=True`: a caller in another file
does not see a change of this file in its own cache, so tools/setup.sh's kernel stamp covers it.
"""
from __future__ import annotations

from numba import njit


@njit(cache=True)
def _max(a, b):
    """Python's max(a, b): the first unless the second is larger."""
    return b if b > a else a


@njit(cache=True)
def _min(a, b):
    """Python's min(a, b): the first unless the second is smaller."""
    return b if b < a else a


py_max, py_min = _max, _min   # the public names

__all__ = ["_max", "_min", "py_max", "py_min"]
