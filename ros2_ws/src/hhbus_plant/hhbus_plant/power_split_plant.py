"""The forward plant of the power-split bus (issue 17): the same bus, e-motor and units as the HST
plant, the transmission of `hhbus_plant.power_split`. A `Plant` with the same interface
(`initial_state`, `step`, `energy_balance`, `state`, `dt`), the way `ElectricDrivePlant` is, so the
same driver, loop and graph run it; only the powertrain of the step differs.

Commands (HstCommand): `motor_displacement_fraction` is unit B's, `pump_displacement_fraction` unit
A's, each through the actuators' rate limit (hydrostatic_transmission.yaml). Unit A below
`lockup_below_fraction` (a command of 0) locks the mechanical mode: sun brake on, unit A's clutch
open, the variator at zero flow. Above it the power splits at the commanded fractions; where that
point would need circulating power or overspeed a unit or the e-motor, the train locks up for the
step instead (speed limits flagged, as the HST plant's overspeed control). Pressure, unit B's rated
torque and the e-motor's envelope cap the torque (flagged), as in the HST plant.

Not driving (coasting, braking, standing) the train is locked up: the e-motor turns with the wheels,
energised (its no-load losses, `idle.emotor_spinning`, as the electric bus), the units stand still.
With `valve_mode` REGENERATION requested (the `power_split+regen` variant) the e-motor brakes the
bus through the locked train first, the friction brakes the rest (as the electric bus).
The e-motor's rotor inertia is carried with the vehicle's acceleration at the present ratio.
The step is compiled (`hhbus_plant.power_split_kernel`, issue 26).
"""
from __future__ import annotations

from hhbus_plant.params import BusParameters
from hhbus_plant.plant import Plant
from hhbus_plant.plant_kernels import PLANT_POWER_SPLIT, pack_constants
from hhbus_plant.power_split import PowerSplitParameters, evaluate_lockup_point, load_power_split, mechanical_ratio
from hhbus_plant.power_split_kernel import (CONSTANT_NAMES, SOURCE_KEY, constants as ps_constants,
                                            max_tractive_torque as ps_max_tractive_torque, ps_replay_kernel,
                                            ps_step_kernel, source_key)


class PowerSplitPlant(Plant):
    """Vehicle and the input-coupled power-split transmission; `step` advances one fixed step `dt` (s):
    the compiled `power_split_kernel.ps_step_kernel` (`compiled=False`: its Python source), through
    KernelPlant (`step`, `step_row`, `replay`; the state one float64 array)."""

    _step_kernel = staticmethod(ps_step_kernel)
    _replay_kernel = staticmethod(ps_replay_kernel)
    _source_key, SOURCE_KEY = staticmethod(source_key), SOURCE_KEY
    plant_code = PLANT_POWER_SPLIT

    def __init__(self, params: BusParameters, dt: float, split: PowerSplitParameters | None = None,
                 initial_speed: float = 0.0, compiled: bool = True):
        self.split = split or load_power_split(params.source_directory)
        self._mechanical_ratio = mechanical_ratio(self.split, params)
        super().__init__(params, dt, initial_speed, compiled)
        self._x_min_p = 0.0  # unit A's command reaches 0: the lock-up

    def _kernel_constants(self):
        return pack_constants(ps_constants(self), CONSTANT_NAMES)

    def reset(self, initial_speed: float = 0.0) -> None:
        super().reset(initial_speed)
        self._x_p = 0.0
        self._last_hst = (1.0, 0.0)
        self._ratio = self._mechanical_ratio  # e-motor speed / wheel speed of the last step
        self._state = self._make_state(evaluate_lockup_point(self.params, self.split, 0.0, self._speed), 0.0, 0.0, {},
                                       road_grade=0.0)

    def max_tractive_torque(self, speed: float) -> float:
        """Pedal scale: the e-motor's envelope through the locked-up train (N*m at the wheels)."""
        return float(ps_max_tractive_torque(self._constants, float(speed), False))


__all__ = ["PowerSplitPlant"]
