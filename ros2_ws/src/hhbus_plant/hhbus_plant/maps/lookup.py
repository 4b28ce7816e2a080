"""The optimal map in memory (`OptimalMap`) and its lookup: bilinear interpolation of the optimum
(thesis section 7.1) and the nearest-feasible fallback the controllers use (section 7.4). Reads the
map's numbers, computes none of them: not in `provenance.CODE_MODULES`.

A scalar query (the controllers' 100 Hz call) runs the compiled kernel of `hhbus_plant.maps.kernels`
(issue 15); `compiled=False` runs today's Python bilinear path and the scipy k-d tree, the kernel's
oracle (tests/test_kernels.py). Array queries use scipy's RegularGridInterpolator."""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from hhbus_common.errors import MapError

#: the map files' format and its version (written by `build`, checked by `store`)
FORMAT = "hhbus-optimal-map"
FORMAT_VERSION = 1

LOOKUP_FIELDS = ("emotor_speed", "motor_displacement_fraction", "pump_displacement_fraction",
                 "total_efficiency")


@dataclass(frozen=True)
class MapLookup:
    """Lookup answer (arrays, or floats for a scalar query). `feasible` is False outside the
    grid or where any of the interpolation cell's corners is infeasible; the values are then NaN
    (`lookup`) or those of the nearest feasible mesh node (`lookup_nearest_feasible`)."""
    emotor_speed: np.ndarray | float
    motor_displacement_fraction: np.ndarray | float
    pump_displacement_fraction: np.ndarray | float
    total_efficiency: np.ndarray | float
    feasible: np.ndarray | bool


@dataclass
class OptimalMap:
    """The optimum at every mesh point. `fields[name]` has shape (len(torque), len(speed))."""
    torque: np.ndarray               # N*m at the wheels, axis 0
    speed: np.ndarray                # m/s, axis 1
    motor_fractions: np.ndarray      # the Dm grid searched
    pump_fractions: np.ndarray       # the Dp grid searched
    fields: dict[str, np.ndarray]
    feasible: np.ndarray             # bool (nT, nv)
    tables: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self._interp = None
        self._scalar = None
        self._tree = None
        self._packed = None
        self.use_kernels = True    # False: scalar queries take the Python / k-d tree oracle path

    # -- interpolation ------------------------------------------------------------------------
    def _interpolators(self):
        if self._interp is None:
            from scipy.interpolate import RegularGridInterpolator   # deferred: scipy.interpolate (seconds to import on this machine)

            self._interp = {name: RegularGridInterpolator((self.torque, self.speed), self.fields[name],
                                                          method="linear", bounds_error=False,
                                                          fill_value=np.nan)
                            for name in LOOKUP_FIELDS}
        return self._interp

    def packed(self):
        """The map packed for the compiled scalar lookup (built and compiled at the first call)."""
        if self._packed is None:
            from hhbus_plant.maps.kernels import PackedMap   # deferred: numba and the lookup kernels' machine code

            stack = np.stack([self.fields[n] for n in LOOKUP_FIELDS], axis=-1)
            self._packed = PackedMap(self.torque, self.speed, stack, self.feasible,
                                     (float(self.torque[-1]), float(self.speed[-1])))
        return self._packed

    def lookup_values(self, tractive_torque: float, vehicle_speed: float, nearest: bool = True) -> tuple:
        """The compiled scalar lookup as a tuple (emotor speed, Dm, Dp, total efficiency, feasible):
        `lookup_nearest_feasible` (`nearest`) or `lookup` for one query, without building a
        `MapLookup` (the strategies' per-step call)."""
        if not self.use_kernels:
            res = (self.lookup_nearest_feasible if nearest else self.lookup)(
                float(tractive_torque), float(vehicle_speed), compiled=False)
            return (res.emotor_speed, res.motor_displacement_fraction, res.pump_displacement_fraction,
                    res.total_efficiency, res.feasible)
        packed = self._packed or self.packed()
        if nearest and not packed.any_feasible:
            self._nearest_tree()                      # raises the MapError
        return packed.lookup(float(tractive_torque), float(vehicle_speed), nearest)

    def lookup(self, tractive_torque, vehicle_speed, compiled: bool | None = None) -> MapLookup:
        """Bilinear interpolation (scipy RegularGridInterpolator) of the optimal e-motor speed,
        Dm, Dp and total efficiency. Scalars take the compiled bilinear kernel (`compiled=False`:
        the hand-written Python bilinear path it reproduces; same numbers, for the 100 Hz
        controller; `compiled` None: `use_kernels`). NaN + feasible False outside."""
        if np.ndim(tractive_torque) == 0 and np.ndim(vehicle_speed) == 0:
            if compiled or (compiled is None and self.use_kernels):
                return MapLookup(*self.lookup_values(tractive_torque, vehicle_speed, nearest=False))
            return self._lookup_scalar(float(tractive_torque), float(vehicle_speed))
        t, v = np.broadcast_arrays(np.asarray(tractive_torque, dtype=float), np.asarray(vehicle_speed, dtype=float))
        pts = np.stack([t.ravel(), v.ravel()], axis=-1)
        out = {name: f(pts).reshape(t.shape) for name, f in self._interpolators().items()}
        feasible = np.isfinite(out["motor_displacement_fraction"])
        return MapLookup(feasible=feasible, **out)

    def _lookup_scalar(self, t: float, v: float) -> MapLookup:
        if self._scalar is None:
            stack = np.stack([self.fields[n] for n in LOOKUP_FIELDS], axis=-1)
            self._scalar = (self.torque.tolist(), self.speed.tolist(), stack.tolist())
        ts, vs, rows = self._scalar
        nan = math.nan
        if not (ts[0] <= t <= ts[-1] and vs[0] <= v <= vs[-1]):  # also False for NaN
            return MapLookup(nan, nan, nan, nan, False)
        i = min(bisect.bisect_right(ts, t) - 1, len(ts) - 2)
        j = min(bisect.bisect_right(vs, v) - 1, len(vs) - 2)
        ft = (t - ts[i]) / (ts[i + 1] - ts[i])
        fv = (v - vs[j]) / (vs[j + 1] - vs[j])
        a, b, c, d = rows[i][j], rows[i][j + 1], rows[i + 1][j], rows[i + 1][j + 1]
        w00, w01, w10, w11 = (1 - ft) * (1 - fv), (1 - ft) * fv, ft * (1 - fv), ft * fv
        vals = [w00 * a[k] + w01 * b[k] + w10 * c[k] + w11 * d[k] for k in range(4)]
        ok = vals[1] == vals[1]
        return MapLookup(vals[0], vals[1], vals[2], vals[3], ok)

    def lookup_nearest_feasible(self, tractive_torque, vehicle_speed, compiled: bool | None = None) -> MapLookup:
        """`lookup`, and where that is infeasible the values of the nearest feasible mesh node
        (distance in axis-normalised coordinates T / T_max, V / V_max; queries outside the grid
        clamp to it). `feasible` still tells whether the query itself was inside the envelope.
        For controllers, which need a displacement command everywhere. A scalar query runs the
        compiled kernel; `compiled=False` the Python bilinear path and the scipy k-d tree (None:
        `use_kernels`)."""
        if (compiled or (compiled is None and self.use_kernels)) and np.ndim(tractive_torque) == 0 and np.ndim(vehicle_speed) == 0:
            return MapLookup(*self.lookup_values(tractive_torque, vehicle_speed, nearest=True))
        res = self.lookup(tractive_torque, vehicle_speed, compiled=False)
        scalar = np.ndim(res.feasible) == 0
        if scalar and res.feasible:
            return res
        tree, nodes, scale = self._nearest_tree()
        t, v = np.broadcast_arrays(np.asarray(tractive_torque, dtype=float), np.asarray(vehicle_speed, dtype=float))
        bad = ~np.asarray(res.feasible)
        q = np.stack([np.clip(t[bad], self.torque[0], self.torque[-1]) / scale[0],
                      np.clip(v[bad], self.speed[0], self.speed[-1]) / scale[1]], axis=-1)
        q = np.nan_to_num(q)
        _, idx = tree.query(q)
        vals = nodes[idx]
        if scalar:
            return MapLookup(*(float(x) for x in vals[0]), False)
        out = {}
        for k, name in enumerate(LOOKUP_FIELDS):
            arr = np.array(getattr(res, name), dtype=float, copy=True)
            arr[bad] = vals[:, k]
            out[name] = arr
        return MapLookup(feasible=np.asarray(res.feasible), **out)

    def _nearest_tree(self):
        if self._tree is None:
            from scipy.spatial import cKDTree   # deferred: scipy.spatial, only for the nearest-feasible lookup

            if not self.feasible.any():
                raise MapError("the optimal map has no feasible point: no nearest-feasible fallback exists")
            scale = (float(self.torque[-1]), float(self.speed[-1]))
            it, iv = np.nonzero(self.feasible)
            coords = np.stack([self.torque[it] / scale[0], self.speed[iv] / scale[1]], axis=-1)
            nodes = np.stack([self.fields[n][it, iv] for n in LOOKUP_FIELDS], axis=-1)
            self._tree = (cKDTree(coords), nodes, scale)
        return self._tree

    # -- summaries ------------------------------------------------------------------------------
    def summary(self) -> dict:
        """Feasible fraction, efficiency ranges at low and high torque (thesis section 7.1)."""
        eta, hst_eta = self.fields["total_efficiency"], self.fields["hst_efficiency"]
        nT = len(self.torque)
        low = slice(0, max(1, nT // 5))
        high = slice(nT - max(1, nT // 5), nT)

        def rng(a):
            a = a[np.isfinite(a)]
            return [float(a.min()), float(a.max())] if a.size else [math.nan, math.nan]

        dp = self.fields["pump_displacement_fraction"][self.feasible]
        return {
            "mesh": [len(self.torque), len(self.speed)],
            "grid": [len(self.motor_fractions), len(self.pump_fractions)],
            "feasible_fraction": float(self.feasible.mean()),
            "low_torque_band_Nm": [float(self.torque[low][0]), float(self.torque[low][-1])],
            "high_torque_band_Nm": [float(self.torque[high][0]), float(self.torque[high][-1])],
            "total_efficiency_low_torque": rng(eta[low]),
            "total_efficiency_high_torque": rng(eta[high]),
            "hst_efficiency_low_torque": rng(hst_eta[low]),
            "hst_efficiency_high_torque": rng(hst_eta[high]),
            "total_efficiency_max": rng(eta)[1],
            "hst_efficiency_max": rng(hst_eta)[1],
            "optimal_pump_fraction_quartiles": (np.percentile(dp, [5, 25, 50, 75, 95]).tolist()
                                                if dp.size else []),
        }

