"""my_controller: a displacement controller outside the hhbus packages (docs/plugins.md).

It follows the optimisation map's motor displacement through a first-order lag of time constant
TAU, never faster than the actuators' rate limit, and takes the pump's from the map. The base class
(hhbus_hst_ctrl.strategies.Strategy) gives it the rest of docs/strategy_contract.md: the map's
optimum at the driver's torque demand and the measured speed, the coast policy, the output limits,
the valve modes with regeneration, reset().
"""
from hhbus_hst_ctrl.strategies import Strategy


class MyController(Strategy):
    """Lagged map follower: dDm = clip((Dm_opt - Dm) * dt / TAU, +-rate limit * dt)."""

    name = "my_controller"
    default_coast_policy = "destroke"  # Dm to its minimum while coasting (hold | destroke | freewheel)
    TAU = 0.5  # s, the lag's time constant

    def _displacements(self, state, optimum):
        """(Dm, Dp) for this step; `optimum` is (w_EM_opt, Dm_opt, Dp_opt), or None when not driving."""
        if optimum is None:  # coasting, braking, standing, or no map: hold
            return self.motor_fraction, self.pump_fraction
        _, motor_opt, pump_opt = optimum
        most = self.params.transmission.displacement_rate_limit * self.dt
        step = (motor_opt - self.motor_fraction) * min(1.0, self.dt / self.TAU)
        return self.motor_fraction + max(-most, min(most, step)), pump_opt
