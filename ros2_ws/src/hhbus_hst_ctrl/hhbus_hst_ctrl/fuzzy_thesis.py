"""`fuzzy_thesis`: the HST controller of thesis section 7.4 as published (issue 14).

Beside our `fuzzy` (incremental, integrating, with a crawl rule, a torque floor and Dp from the
map), this is what the thesis describes, and only that (figs 7.15-7.21):
- inputs: the tractive torque "calculated again with equations 5.9 and 5.11" (here from the
  measured speed and its derivative, `estimator.AccelerationTorqueEstimator`: the thesis' way, on
  sensors), the vehicle velocity (the wheel-speed sensor, km/h) and the error between the actual
  e-motor velocity (the resolver) and the ideal one, which the 2-D lookup of the optimisation's
  e-motor speed map gives at that torque and velocity: e = (w_EM - w_EM_opt) / w_EM_opt;
- output: the ABSOLUTE motor displacement fraction (fig 7.19), sent as it is (the plant's servo
  and rate limit act on it); no integration, so an error stays where the rules leave it;
- the pump displacement fixed at Dp = 1;
- the membership functions and the 75 rules: maps/hst_controller_thesis.fis, made by
  tools/make_thesis_controller_fis.py, which documents each choice the thesis leaves open.
While the driver does not press the accelerator (`tractive_torque_demand` <= 0, the pedal's
command) the displacement is held (coast policy `hold`: the thesis has no other).
"""
from __future__ import annotations

import numpy as np

from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import ArgumentError
from hhbus_common.signals import PlantStateSample, measured
from hhbus_hst_ctrl.estimator import AccelerationTorqueEstimator
from hhbus_hst_ctrl.registry import register_strategy
from hhbus_hst_ctrl.constants import THESIS_CONTROLLER_FIS as CONTROLLER_FIS  # beside hst_controller.fis
from hhbus_hst_ctrl.kernels import thesis_inputs
from hhbus_hst_ctrl.strategies import Strategy


@register_strategy("fuzzy_thesis")
class FuzzyThesisStrategy(Strategy):
    """Section 7.4 as published: fuzzy (torque, velocity, e-motor speed error) -> absolute Dm; Dp = 1."""

    name = "fuzzy_thesis"
    default_coast_policy = "hold"

    def __init__(self, params, dt, optimal_map=None, fis_path=None, regeneration=False, coast_policy=None):
        # deferred: the fuzzy engine (hhbus_fuzzy, 15-20 ms) loads when this strategy is built, not when
        # the registry's look-up imports every strategy module (./hhbus run --help lists the strategies)
        from hhbus_fuzzy.fis import read_fis_cached

        if fis_path is None:
            fis_path = DataDirectory.resolve(params.source_directory, check=False).root / CONTROLLER_FIS
        self.system = read_fis_cached(fis_path)   # read once per process while unchanged
        if len(self.system.input_names) != 3 or len(self.system.output_names) != 1:
            raise ArgumentError(f"{self.system.source}: the thesis controller needs 3 inputs (tractive torque, "
                                f"velocity, e-motor speed error) and 1 output, got {self.system.input_names}")
        self.estimator = AccelerationTorqueEstimator(params, dt)
        super().__init__(params, dt, optimal_map, regeneration=regeneration, coast_policy=coast_policy)

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "estimator"):
            self.estimator.reset()
        self.error = 0.0

    def _displacements(self, state: PlantStateSample, optimum):
        torque = self.estimator.update(state)  # every step, so that the derivative is one step's
        if optimum is None:
            return self.motor_fraction, 1.0
        packed = self.reference.map.packed()
        inputs = np.array(thesis_inputs(self._command_constants, torque, measured(state, "vehicle_speed"),
                                        measured(state, "emotor_speed"), packed.ints, packed.floats))
        self.error = float(inputs[2])
        return float(self.system.evaluate(inputs)[0]), 1.0


__all__ = ["FuzzyThesisStrategy", "CONTROLLER_FIS"]
