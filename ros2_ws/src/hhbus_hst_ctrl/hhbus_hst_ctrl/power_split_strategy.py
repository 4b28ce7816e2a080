"""The power split's strategy (issue 17): the optimum of its map, with the mode switch held.

Why not the fuzzy controller's structure: that controller integrates the motor displacement
against the e-motor speed error because in the series HST the e-motor speed rises monotonically
with Dm (eq. 5.12, 5.19) and one variable sets it. In the power split two things decide the
operating point: the MODE (the lock-up, a discrete clutch/brake state) and, in the splitting mode,
the variator ratio set by unit A and unit B together; the map (hhbus_plant.maps.power_split) gives
both at every torque x speed point, and on this bus it picks the lock-up almost everywhere
(docs/power_split.md). So the strategy is the map's optimum (the `ideal` strategy's structure) plus
what a discrete mode needs: a split/lock-up change is held `MODE_DWELL` s (no clutch chatter), and
above the map's torque range (the power split carries more torque than the HST's mesh) it locks up,
the mechanical mode being the one with the e-motor's full envelope.

Commands: `motor_displacement_fraction` = unit B, `pump_displacement_fraction` = unit A, 0 for the
lock-up. With `regeneration` it asks the plant (valve_mode REGENERATION) to brake through the
locked-up train while the brake pedal is pressed.
"""
from __future__ import annotations

import math

from hhbus_common.errors import ArgumentError
from hhbus_common.signals import HstCommandSample, PlantStateSample
from hhbus_hst_ctrl import kernels as _kernels
from hhbus_hst_ctrl.registry import register_strategy
from hhbus_hst_ctrl.strategies import Strategy


@register_strategy("power_split")
class PowerSplitStrategy(Strategy):
    name = "power_split"
    default_coast_policy = "hold"  # not driving, the plant locks the train up itself

    def __init__(self, params, dt, optimal_map=None, regeneration: bool = False, coast_policy=None, split=None):
        """`optimal_map`: the power split's map (one whose metadata says another transmission, the
        HST's, is replaced by the power split's of the parameters' data directory)."""
        # deferred: the power split's model and map modules (10-20 ms) load only when this strategy is
        # built; the registry's first look-up (every node's start) and the launcher import this module
        from hhbus_plant.maps.power_split import load_power_split_map
        from hhbus_plant.power_split import load_power_split

        self.check_coast_policy(coast_policy)
        self.split = split or load_power_split(params.source_directory)
        if optimal_map is None or optimal_map.metadata.get("transmission") != "power_split":
            optimal_map = load_power_split_map(params, self.split)
        super().__init__(params, dt, optimal_map, regeneration=False, coast_policy=coast_policy)
        self.regenerate = bool(regeneration)
        self._constants = _kernels.strategy_constants(self)   # with the map's torque range and `regenerate`

    @classmethod
    def check_coast_policy(cls, coast_policy) -> None:
        """The power split has one coast behaviour, its own lock-up (`hold`): another policy is refused,
        not ignored (the coast policies act on the HST's displacements and inverter)."""
        if coast_policy not in (None, "", cls.default_coast_policy):
            raise ArgumentError(f"coast policy {coast_policy!r}: the power split locks its train up while "
                                f"coasting (its own policy, {cls.default_coast_policy}); the other policies are the HST's")

    def reset(self) -> None:
        self.motor_fraction, self.pump_fraction = 1.0, 0.0
        self.locked = True
        self.since_change = math.inf

    def _displacements(self, state, optimum):
        """hhbus_hst_ctrl.kernels.power_split_displacements (the compiled loop's too)."""
        driving = optimum is not None
        x_b, x_a, self.locked, self.since_change = _kernels.power_split_displacements(
            self._constants, driving, optimum[1] if driving else math.nan, optimum[2] if driving else math.nan,
            state.tractive_torque_demand, self.motor_fraction, self.pump_fraction, self.locked, self.since_change)
        return x_b, x_a

    def command(self, state: PlantStateSample) -> HstCommandSample:
        optimum = self.reference.at(state)
        x_b, x_a = self._displacements(state, optimum)
        self.motor_fraction, self.pump_fraction = x_b, x_a
        return HstCommandSample(step=state.step, motor_displacement_fraction=float(x_b),
                                pump_displacement_fraction=float(x_a),
                                reference_emotor_speed=optimum[0] if optimum else math.nan,
                                valve_mode=int(_kernels.power_split_valve_mode(self._constants, state.brake_pedal)))


__all__ = ["PowerSplitStrategy"]
