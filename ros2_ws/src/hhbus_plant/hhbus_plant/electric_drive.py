"""The fully electric comparison bus (thesis future work 5): HVH 250 -> single reduction ->
differential -> wheels, regenerating directly. A `Plant` with the same interface, so the same
driver, loop and graph run it; only the powertrain of the step differs. The step is compiled
(`hhbus_plant.electric_kernel`, through `kernel_plant.KernelPlant`: `step`, `step_row`, `replay`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import yaml

from hhbus_common.errors import ParameterError
from hhbus_common.data_directory import DataDirectory
from hhbus_plant.electric_kernel import (CONSTANT_NAMES, SOURCE_KEY, constants as electric_constants,
                                         electric_replay_kernel, electric_step_kernel, max_tractive_torque,
                                         source_key)
from hhbus_plant.params import BusParameters
from hhbus_plant.plant import Plant
from hhbus_plant.plant_kernels import PLANT_ELECTRIC, pack_constants


@dataclass(frozen=True)
class ElectricDriveParameters:
    reduction_ratio: float
    reduction_efficiency: float
    min_regeneration_speed: float  # m/s


def load_electric_drive(directory=None) -> ElectricDriveParameters:
    """maps/electric_drive.yaml of `directory` (a DataDirectory or a path; default maps/)."""
    path = DataDirectory.resolve(directory, check=False).electric_drive
    if not path.is_file():
        raise ParameterError(f"{path}: parameter file not found")
    data = yaml.safe_load(path.read_text()) or {}
    section = data.get("electric_drive")
    if not isinstance(section, dict):
        raise ParameterError(f"{path}: missing section 'electric_drive'")
    bounds = {"reduction_ratio": (0.5, 20.0), "reduction_efficiency": (0.5, 1.0), "min_regeneration_speed": (0.0, 10.0)}
    values = {}
    for key, (low, high) in bounds.items():
        value = section.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterError(f"{path}: key 'electric_drive.{key}' must be a number, got {value!r}")
        if not low <= value <= high:
            raise ParameterError(f"{path}: key 'electric_drive.{key}' = {value:g} is outside [{low:g}, {high:g}]")
        values[key] = float(value)
    return ElectricDriveParameters(**values)


class ElectricDrivePlant(Plant):
    """Same vehicle, e-motor on the axle through a fixed reduction; regenerative braking first,
    friction brakes for the rest; the valve/displacement commands are ignored (no HST). Its step is
    `electric_kernel.electric_step_kernel` (`compiled=False`: that kernel's Python source)."""

    _step_kernel = staticmethod(electric_step_kernel)
    _replay_kernel = staticmethod(electric_replay_kernel)
    _source_key, SOURCE_KEY = staticmethod(source_key), SOURCE_KEY
    plant_code = PLANT_ELECTRIC

    def __init__(self, params: BusParameters, dt: float, drive: ElectricDriveParameters | None = None,
                 initial_speed: float = 0.0, compiled: bool = True):
        self.drive = drive or load_electric_drive(params.source_directory)
        super().__init__(params, dt, initial_speed, compiled)

    def _kernel_constants(self):
        return pack_constants(electric_constants(self.params, self.dt, self.drive), CONSTANT_NAMES)

    @property
    def overall_ratio(self) -> float:
        return self.drive.reduction_ratio * self.params.vehicle.differential_ratio

    @property
    def overall_efficiency(self) -> float:
        return self.drive.reduction_efficiency * self.params.vehicle.differential_efficiency

    def max_tractive_torque(self, speed: float) -> float:
        """The e-motor's envelope through the reduction (N*m at the wheels)."""
        return float(max_tractive_torque(self._constants, float(speed)))
