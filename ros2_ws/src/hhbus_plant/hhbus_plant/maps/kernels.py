"""The compiled scalar lookup of the optimal map (numba, issue 15): what the ideal and the fuzzy
strategies ask every step (thesis section 7.4: the optimal e-motor speed, Dm and Dp at the
demanded tractive torque and speed, section 7.1's map).

``lookup_kernel`` is `OptimalMap`'s scalar bilinear interpolation (the same operations in the same
order, so the same numbers bit for bit) and, where that is infeasible, the nearest feasible mesh
node in axis-normalised coordinates, found exactly by a search over the torque rows outward from
the query (a row is skipped once its torque distance alone exceeds the best distance; within a row
a bisection over its feasible speeds gives the nearest). The k-d tree of `OptimalMap` gives the
same node (it may differ only between nodes at exactly the same distance).

The packed map (`PackedMap`): integers [n_torque, n_speed, row starts (n_torque + 1), feasible
speed columns of each row]; floats [torque, speed, normalised torque, normalised speed, the four
LOOKUP_FIELDS at every node (n_torque, n_speed, 4)]. numba compiles the kernel at the first call
(`PackedMap.__init__`, at the strategy's construction) and caches it beside this file.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


class PackedMap:
    """An `OptimalMap`'s lookup fields and feasible nodes packed for `lookup_kernel`."""

    def __init__(self, torque, speed, fields: np.ndarray, feasible: np.ndarray, scale):
        """`fields` (n_torque, n_speed, 4) in LOOKUP_FIELDS order; `scale` (T, V) normalises the
        nearest-feasible distance (the k-d tree's)."""
        torque, speed = np.asarray(torque, float), np.asarray(speed, float)
        n_torque, n_speed = len(torque), len(speed)
        rows = [np.flatnonzero(feasible[i]) for i in range(n_torque)]
        row_start = np.concatenate(([0], np.cumsum([len(r) for r in rows])))
        self.ints = np.concatenate(([n_torque, n_speed], row_start,
                                    np.concatenate(rows) if rows else [])).astype(np.int64)
        self.floats = np.concatenate((torque, speed, torque / scale[0], speed / scale[1],
                                      np.ascontiguousarray(fields, float).ravel()))
        self.any_feasible = bool(feasible.any())
        lookup_kernel(float(torque[0]), float(speed[0]), self.ints, self.floats)  # compile / load

    def lookup(self, tractive_torque: float, vehicle_speed: float, nearest: bool):
        """(emotor speed, Dm, Dp, total efficiency, feasible) at one query; with `nearest` the
        nearest feasible node's values where the interpolation is infeasible."""
        return lookup_kernel(tractive_torque, vehicle_speed, self.ints,
                             self.floats) if nearest else bilinear_kernel(
            tractive_torque, vehicle_speed, self.ints, self.floats)


@njit(cache=True)
def bilinear_kernel(t, v, I, F):
    """`OptimalMap._lookup_scalar`: bilinear interpolation, NaN and infeasible outside the grid."""
    n_t, n_v = I[0], I[1]
    ts, vs, table = 0, n_t, 2 * (n_t + n_v)
    nan = math.nan
    if not (F[ts] <= t <= F[ts + n_t - 1] and F[vs] <= v <= F[vs + n_v - 1]):   # False for NaN
        return nan, nan, nan, nan, False
    i = min(np.searchsorted(F[ts:ts + n_t], t, side="right") - 1, n_t - 2)    # bisect_right
    j = min(np.searchsorted(F[vs:vs + n_v], v, side="right") - 1, n_v - 2)
    ft = (t - F[ts + i]) / (F[ts + i + 1] - F[ts + i])
    fv = (v - F[vs + j]) / (F[vs + j + 1] - F[vs + j])
    a = table + (i * n_v + j) * 4
    b = a + 4
    c = a + n_v * 4
    d = c + 4
    w00, w01, w10, w11 = (1 - ft) * (1 - fv), (1 - ft) * fv, ft * (1 - fv), ft * fv
    e = w00 * F[a] + w01 * F[b] + w10 * F[c] + w11 * F[d]
    dm = w00 * F[a + 1] + w01 * F[b + 1] + w10 * F[c + 1] + w11 * F[d + 1]
    dp = w00 * F[a + 2] + w01 * F[b + 2] + w10 * F[c + 2] + w11 * F[d + 2]
    eta = w00 * F[a + 3] + w01 * F[b + 3] + w10 * F[c + 3] + w11 * F[d + 3]
    return e, dm, dp, eta, dm == dm


@njit(cache=True)
def lookup_kernel(t, v, I, F):
    """`OptimalMap.lookup_nearest_feasible` for one query: the interpolation where feasible, else
    the nearest feasible node (query clamped to the grid, NaN taken as 0, as the k-d tree path)."""
    e, dm, dp, eta, feasible = bilinear_kernel(t, v, I, F)
    n_t, n_v = I[0], I[1]
    if feasible or I[2 + n_t] == 0:            # feasible, or no feasible node at all
        return e, dm, dp, eta, feasible
    ts, vs, nts, nvs, table = 0, n_t, n_t + n_v, 2 * n_t + n_v, 2 * (n_t + n_v)
    t_lo, t_hi, v_lo, v_hi = F[ts], F[ts + n_t - 1], F[vs], F[vs + n_v - 1]
    qt = t_lo if t < t_lo else (t_hi if t > t_hi else t)     # np.clip, then np.nan_to_num
    qv = v_lo if v < v_lo else (v_hi if v > v_hi else v)
    qt = qt / F[ts + n_t - 1]
    qv = qv / F[vs + n_v - 1]
    if qt != qt:
        qt = 0.0
    if qv != qv:
        qv = 0.0
    row_start, columns = 2, 3 + n_t
    best, best_i, best_j = math.inf, -1, -1
    # rows outward from the query's torque: below (down) and above (up) it
    up = np.searchsorted(F[nts:nts + n_t], qt, side="right")
    down = up - 1
    while down >= 0 or up < n_t:
        d_down = qt - F[nts + down] if down >= 0 else math.inf
        d_up = F[nts + up] - qt if up < n_t else math.inf
        if d_down <= d_up:
            i, dt = down, d_down
            down -= 1
        else:
            i, dt = up, d_up
            up += 1
        dt2 = dt * dt
        if dt2 > best:
            break                                # every row left is farther in torque alone
        first, last = I[row_start + i], I[row_start + i + 1]
        if first == last:
            continue
        # the feasible speeds of row i: the nearest to qv is beside its insertion point
        lo, hi = first, last
        while lo < hi:
            mid = (lo + hi) // 2
            if qv < F[nvs + I[columns + mid]]:
                hi = mid
            else:
                lo = mid + 1
        for q in (lo - 1, lo):
            if first <= q < last:
                j = I[columns + q]
                dv = qv - F[nvs + j]
                dt_node = qt - F[nts + i]
                d2 = dt_node * dt_node + dv * dv
                if d2 < best:
                    best, best_i, best_j = d2, i, j
    a = table + (best_i * n_v + best_j) * 4
    return F[a], F[a + 1], F[a + 2], F[a + 3], False


def warm_up() -> None:
    """Compile the kernels into numba's on-disk cache (tools/setup.sh, once per change of this
    file): a 3 x 3 map with an infeasible corner."""
    feasible = np.ones((3, 3), bool)
    feasible[2, 2] = False
    fields = np.where(feasible[..., None], np.arange(36, dtype=float).reshape(3, 3, 4), np.nan)
    packed = PackedMap([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], fields, feasible, (3.0, 3.0))
    for t, v in ((1.5, 1.5), (2.9, 2.9), (0.0, 9.0)):
        packed.lookup(t, v, True)
        packed.lookup(t, v, False)


__all__ = ["PackedMap", "lookup_kernel", "bilinear_kernel", "warm_up"]
