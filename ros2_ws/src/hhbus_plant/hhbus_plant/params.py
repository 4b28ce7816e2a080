"""Bus parameters from YAML (maps/vehicle.yaml, hydrostatic_transmission.yaml, emotor.yaml).

Loaded into frozen dataclasses in SI units and validated: every key present, numeric, in a
physical range, and consistent (e.g. the e-motor/pump gear against both speed limits).
Errors name the file and the key.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

from hhbus_common.data_directory import DataDirectory, default_root
from hhbus_common.errors import ParameterError
from hhbus_common.files import read_yaml_mapping

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm
CC_PER_REV = 1e-6 / (2.0 * math.pi)  # m^3/rad per cm^3/rev
BAR = 1e5  # Pa per bar


def default_parameter_directory() -> Path:
    """The default data directory (hhbus_common.data_directory.default_root)."""
    return default_root()


@dataclass(frozen=True)
class VehicleParameters:
    mass: float  # kg
    gravity: float  # m/s^2
    air_density: float  # kg/m^3
    drag_coefficient: float
    frontal_area: float  # m^2
    rolling_resistance_coefficient: float
    wheel_radius: float  # m
    wheel_inertia: float  # kg*m^2, all wheels
    differential_ratio: float
    differential_efficiency: float
    brake_friction_coefficient: float

    @property
    def equivalent_mass(self) -> float:
        """Mass plus the wheels' rotational inertia referred to the road (eq. 5.9 with 5.11, 5.14)."""
        return self.mass + self.wheel_inertia / self.wheel_radius**2

    @property
    def max_braking_force(self) -> float:
        """Friction-limited braking force mu*m*g (section 7.3)."""
        return self.brake_friction_coefficient * self.mass * self.gravity


@dataclass(frozen=True)
class HydraulicUnitParameters:
    name: str
    displacement: float  # m^3/rad, maximum
    max_speed: float  # rad/s
    nominal_pressure: float  # Pa
    rated_torque: float  # N*m
    rated_power: float  # W
    inertia: float  # kg*m^2
    mass: float  # kg
    min_displacement_fraction: float
    slip_coefficient: float
    viscous_coefficient: float
    friction_coefficient: float
    constant_torque_loss: float  # N*m
    oil_viscosity: float  # Pa*s


@dataclass(frozen=True)
class EMotorParameters:
    max_torque: float  # N*m
    max_power: float  # W
    max_speed: float  # rad/s
    inertia: float  # kg*m^2
    mass: float  # kg
    copper_loss_coefficient: float
    iron_loss_coefficient: float
    windage_loss_coefficient: float
    constant_loss: float  # W

    @property
    def base_speed(self) -> float:
        """Corner of the envelope, max power / max torque (rad/s)."""
        return self.max_power / self.max_torque


@dataclass(frozen=True)
class TransmissionParameters:
    relief_pressure: float  # Pa
    gear_ratio: float  # omega_EM / omega_pump (eq. 5.19)
    gear_efficiency: float
    displacement_rate_limit: float  # 1/s


@dataclass(frozen=True)
class AccumulatorParameters:
    gas_volume: float  # m^3 at precharge
    precharge_pressure: float  # Pa
    max_pressure: float  # Pa
    polytropic_exponent: float
    min_regeneration_speed: float  # m/s
    # heat exchange of the gas with the shell (Pourmovahed & Otis 1990): inf = adiabatic (eq. 5.8)
    thermal_time_constant: float = math.inf  # s
    ambient_temperature: float = 287.0  # K, wall and precharge temperature
    # pressure drop of valve A and its lines, dp = k Q |Q| (orifice law); 0 = none
    valve_loss_coefficient: float = 0.0  # Pa/(m^3/s)^2


@dataclass(frozen=True)
class ChargeParameters:
    """The charge circuit of the closed-circuit HST: the low side is held at `pressure` by a
    charge pump on the main pump's shaft, whose whole flow is lost at that pressure (it makes
    up leakage; the rest crosses the charge relief valve). Issue 13."""
    pressure: float  # Pa, low-side (charge) pressure
    pump_displacement: float  # m^3/rad, charge pump
    pump_efficiency: float  # 1, overall efficiency of the charge pump

    @property
    def pump_torque(self) -> float:
        """Torque the charge pump takes from the main pump shaft, D_c p_c / eta_c (N*m)."""
        return self.pump_displacement * self.pressure / self.pump_efficiency


@dataclass(frozen=True)
class BatteryParameters:
    """The traction battery: open-circuit voltage and internal resistance against state of charge
    (tables, linear interpolation), capacity (Rint equivalent circuit; docs/physics.md)."""
    state_of_charge_points: tuple[float, ...]  # 1, increasing 0..1
    open_circuit_voltage: tuple[float, ...]  # V, pack
    internal_resistance: tuple[float, ...]  # ohm, pack
    capacity: float  # C (A*s)
    initial_state_of_charge: float  # 1


@dataclass(frozen=True)
class LossParameters:
    """Switches of the issue-13 effects that no parameter value turns off exactly."""
    whole_cycle: bool = False  # charge idle/coast losses of every spinning component
    motor_rated_torque_limit: bool = False  # the plant holds the motor shaft torque at its rating


PLANT_MODELS = ("dynamic", "quasi_static")


@dataclass(frozen=True)
class PlantModelParameters:
    model: str  # one of PLANT_MODELS


@dataclass(frozen=True)
class LineParameters:
    """High-pressure line (docs/dynamic_plant.md): volume from hose length x bore + dead volumes."""
    hose_length: float  # m
    hose_bore: float  # m
    unit_dead_volume: float  # m^3
    oil_bulk_modulus: float  # Pa
    hose_bulk_modulus: float  # Pa
    entrained_air_fraction: float  # 1, at atmospheric pressure
    air_polytropic_exponent: float
    reference_pressure: float  # Pa, where the air term of beta_eff is evaluated
    relief_override: float  # Pa, cracking to rated flow
    relief_rated_flow: float  # m^3/s

    @property
    def hose_volume(self) -> float:
        return self.hose_length * math.pi * 0.25 * self.hose_bore**2

    @property
    def volume(self) -> float:
        """High-side oil volume V (m^3)."""
        return self.hose_volume + self.unit_dead_volume

    @property
    def effective_bulk_modulus(self) -> float:
        """beta_eff (Pa), Merritt eq. 2-23: 1/beta_e = 1/beta_oil + (V_hose/V)/beta_hose + air term,
        the air (volume fraction a0 at 1 atm, polytropic n) taken at the reference pressure."""
        p_atm = 101325.0
        p_abs = self.reference_pressure + p_atm
        air = self.entrained_air_fraction * (p_atm / p_abs) ** (1.0 / self.air_polytropic_exponent)
        compliance = (1.0 / self.oil_bulk_modulus + (self.hose_volume / self.volume) / self.hose_bulk_modulus
                      + air / (self.air_polytropic_exponent * p_abs))
        return 1.0 / compliance


@dataclass(frozen=True)
class ServoParameters:
    natural_frequency: float  # rad/s
    damping_ratio: float


@dataclass(frozen=True)
class DynamicsParameters:
    line: LineParameters
    pump_servo: ServoParameters
    motor_servo: ServoParameters
    speed_loop_bandwidth: float  # rad/s
    torque_time_constant: float  # s, inverter torque response (first order)
    substep: float  # s


@dataclass(frozen=True)
class SensorParameters:
    ideal: bool
    seed: int
    wheel_encoder_pulses_per_rev: float
    motor_encoder_pulses_per_rev: float
    encoder_timer_frequency: float  # Hz
    encoder_timeout: float  # s
    emotor_resolver_bits: float
    speed_lag: float  # s
    pressure_full_scale: float  # Pa
    pressure_bits: float
    pressure_noise_fraction: float  # 1 of full scale, 1 sigma
    pressure_lag: float  # s
    displacement_bits: float
    displacement_noise_fraction: float  # 1, 1 sigma
    displacement_lag: float  # s


@dataclass(frozen=True)
class BusParameters:
    vehicle: VehicleParameters
    pump: HydraulicUnitParameters
    motor: HydraulicUnitParameters
    emotor: EMotorParameters
    transmission: TransmissionParameters
    accumulator: AccumulatorParameters
    source_directory: str
    source_hash: str  # sha256 over the parameter files' bytes (map provenance)
    charge: ChargeParameters = ChargeParameters(0.0, 0.0, 1.0)
    battery: BatteryParameters = BatteryParameters((0.0, 1.0), (600.0, 600.0), (0.0, 0.0), 3.6e5, 0.8)
    losses: LossParameters = LossParameters()
    differential_spin_torque: float = 0.0  # N*m at the wheels while they turn (axle spin loss)
    # the dynamic plant (issue 13, maps/dynamics.yaml; not hashed: the maps use the quasi-static model)
    plant: PlantModelParameters = PlantModelParameters("quasi_static")
    dynamics: "DynamicsParameters | None" = None
    sensors: "SensorParameters | None" = None

    @property
    def motor_torque_limit(self) -> float:
        """The hydraulic motor's shaft torque limit the plant enforces (N*m): its rating when
        `losses.motor_rated_torque_limit`, else none (inf)."""
        return self.motor.rated_torque if self.losses.motor_rated_torque_limit else math.inf

    @property
    def max_pressure(self) -> float:
        """The HST pressure limit: the lower of the unit ratings and the relief setting (Pa)."""
        return min(self.transmission.relief_pressure, self.pump.nominal_pressure,
                   self.motor.nominal_pressure)

    @property
    def top_speed(self) -> float:
        """Vehicle speed at the hydraulic motor's speed limit (m/s, eq. 5.13, 5.15)."""
        v = self.vehicle
        return self.motor.max_speed / v.differential_ratio * v.wheel_radius

    def without_issue13_effects(self) -> "BusParameters":
        """These parameters with every issue-13 effect switched off exactly: no charge pressure or
        charge pump, no idle/coast losses, no axle spin loss, an adiabatic accumulator without
        valve losses, a lossless battery, no motor-torque rating in the plant. The plant then
        reproduces the model before issue 13 (tests/test_plant_oracle.py). The same in YAML:
        charge.pressure_bar 0, charge.pump_displacement_cc_per_rev 0, losses.whole_cycle false,
        losses.motor_rated_torque_limit false, axle.spin_torque_nm 0 (vehicle.yaml),
        accumulator.thermal_time_constant_s .inf, accumulator.valve_pressure_drop_bar 0,
        battery.internal_resistance_mohm all 0."""
        from dataclasses import replace

        battery = replace(self.battery, internal_resistance=tuple(0.0 for _ in self.battery.internal_resistance))
        return replace(self, charge=replace(self.charge, pressure=0.0, pump_displacement=0.0),
                       battery=battery, losses=LossParameters(), differential_spin_torque=0.0,
                       accumulator=replace(self.accumulator, thermal_time_constant=math.inf,
                                           valve_loss_coefficient=0.0))

    def with_vehicle(self, **changes) -> "BusParameters":
        """A copy with vehicle fields replaced (e.g. air_density for sea-level comparisons)."""
        from dataclasses import replace

        return replace(self, vehicle=replace(self.vehicle, **changes))

    def with_plant(self, model: str) -> "BusParameters":
        """A copy whose plant.model is `model` (dynamic | quasi_static; what make_plant builds)."""
        from dataclasses import replace

        if model not in PLANT_MODELS:
            raise ParameterError(f"plant model {model!r} is not one of {', '.join(PLANT_MODELS)}")
        return replace(self, plant=PlantModelParameters(model))


# key: (unit conversion factor to SI, lower bound, upper bound) -- bounds in file units, inclusive
_VEHICLE_KEYS = {
    "mass": (1.0, 500.0, 40000.0),
    "gravity": (1.0, 9.7, 9.9),
    "air_density": (1.0, 0.5, 1.4),
    "drag_coefficient": (1.0, 0.2, 1.5),
    "frontal_area": (1.0, 1.0, 12.0),
    "rolling_resistance_coefficient": (1.0, 0.002, 0.05),
    "wheel_radius": (1.0, 0.2, 0.8),
    "wheel_inertia": (1.0, 0.0, 200.0),
    "differential_ratio": (1.0, 1.0, 15.0),
    "differential_efficiency": (1.0, 0.5, 1.0),
    "brake_friction_coefficient": (1.0, 0.1, 1.2),
}
_AXLE_KEYS = {"spin_torque_nm": (1.0, 0.0, 500.0)}
_LOSS_SWITCHES = ("whole_cycle", "motor_rated_torque_limit")
_UNIT_KEYS = {
    "displacement_cc_per_rev": (CC_PER_REV, 1.0, 2000.0),
    "max_speed_rpm": (RPM, 100.0, 20000.0),
    "nominal_pressure_bar": (BAR, 10.0, 700.0),
    "rated_torque": (1.0, 1.0, 20000.0),
    "rated_power_kw": (1e3, 1.0, 2000.0),
    "inertia": (1.0, 0.0, 10.0),
    "mass": (1.0, 0.0, 2000.0),
    "min_displacement_fraction": (1.0, 0.01, 0.9),
    "slip_coefficient": (1.0, 0.0, 1e-6),
    "viscous_coefficient": (1.0, 0.0, 1e7),
    "friction_coefficient": (1.0, 0.0, 0.2),
    "constant_torque_loss": (1.0, 0.0, 200.0),
}
_OIL_KEYS = {"dynamic_viscosity": (1.0, 1e-3, 1.0)}
_TRANSMISSION_KEYS = {
    "relief_pressure_bar": (BAR, 10.0, 700.0),
    "gear_ratio": (1.0, 0.2, 20.0),
    "gear_efficiency": (1.0, 0.5, 1.0),
    "displacement_rate_limit": (1.0, 0.05, 100.0),
}
_ACCUMULATOR_KEYS = {
    "gas_volume_l": (1e-3, 1.0, 1000.0),
    "precharge_pressure_bar": (BAR, 5.0, 400.0),
    "max_pressure_bar": (BAR, 10.0, 700.0),
    "polytropic_exponent": (1.0, 1.0, 1.67),
    "min_regeneration_speed": (1.0, 0.0, 10.0),
    "thermal_time_constant_s": (1.0, 1.0, math.inf),  # .inf: adiabatic
    "ambient_temperature_c": (1.0, -40.0, 60.0),
    "valve_pressure_drop_bar": (BAR, 0.0, 50.0),
    "valve_reference_flow_l_per_min": (1e-3 / 60.0, 1.0, 5000.0),
}
_CHARGE_KEYS = {
    "pressure_bar": (BAR, 0.0, 60.0),
    "pump_displacement_cc_per_rev": (CC_PER_REV, 0.0, 500.0),
    "pump_efficiency": (1.0, 0.3, 1.0),
}
_BATTERY_SCALAR_KEYS = {
    "cells_in_series": (1.0, 1.0, 1000.0),
    "cells_in_parallel": (1.0, 1.0, 100.0),
    "cell_capacity_ah": (3600.0, 0.1, 1000.0),
    "initial_state_of_charge": (1.0, 0.0, 1.0),
}
_BATTERY_TABLE_KEYS = {  # per cell: (factor, low, high)
    "state_of_charge": (1.0, 0.0, 1.0),
    "open_circuit_voltage_v": (1.0, 1.0, 5.0),
    "internal_resistance_mohm": (1e-3, 0.0, 100.0),
}
_EMOTOR_KEYS = {
    "max_torque": (1.0, 1.0, 5000.0),
    "max_power_kw": (1e3, 1.0, 2000.0),
    "max_speed_rpm": (RPM, 100.0, 40000.0),
    "inertia": (1.0, 0.0, 10.0),
    "mass": (1.0, 0.0, 2000.0),
    "copper_loss_coefficient": (1.0, 0.0, 10.0),
    "iron_loss_coefficient": (1.0, 0.0, 100.0),
    "windage_loss_coefficient": (1.0, 0.0, 1e-5),
    "constant_loss": (1.0, 0.0, 1e5),
}


def _read_yaml(path: Path) -> dict:
    return read_yaml_mapping(path, ParameterError, "parameter file", "a mapping of sections")


def _section(data: dict, path: Path, name: str) -> dict:
    if name not in data:
        raise ParameterError(f"{path}: missing section '{name}'")
    section = data[name]
    if not isinstance(section, dict):
        raise ParameterError(f"{path}: section '{name}' must be a mapping of keys to values")
    return section


def _values(section: dict, path: Path, prefix: str, schema: dict) -> dict:
    unknown = sorted(set(section) - set(schema))
    if unknown:
        raise ParameterError(
            f"{path}: unknown key '{prefix}.{unknown[0]}' (allowed: {', '.join(schema)})")
    out = {}
    for key, (factor, low, high) in schema.items():
        where = f"{path}: key '{prefix}.{key}'"
        if key not in section:
            raise ParameterError(f"{where} is missing")
        value = section[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{where} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value) and not (math.isinf(high) and value == math.inf):
            raise ParameterError(f"{where} must be finite, got {value}")
        if not low <= value <= high:
            raise ParameterError(f"{where} = {value:g} is outside the physical range [{low:g}, {high:g}]")
        out[key] = value * factor
    return out


def _switches(section: dict, path: Path, prefix: str, names) -> dict:
    unknown = sorted(set(section) - set(names))
    if unknown:
        raise ParameterError(f"{path}: unknown key '{prefix}.{unknown[0]}' (allowed: {', '.join(names)})")
    out = {}
    for key in names:
        if key not in section:
            raise ParameterError(f"{path}: key '{prefix}.{key}' is missing")
        if not isinstance(section[key], bool):
            raise ParameterError(f"{path}: key '{prefix}.{key}' must be true or false, got {section[key]!r}")
        out[key] = section[key]
    return out


def _battery(section: dict, path: Path) -> BatteryParameters:
    """The pack from per-cell tables x cells in series / parallel (see vehicle.yaml)."""
    tables = {key: section.get(key) for key in _BATTERY_TABLE_KEYS}
    scalars = _values({k: v for k, v in section.items() if k not in _BATTERY_TABLE_KEYS}, path, "battery",
                      _BATTERY_SCALAR_KEYS)
    columns = {}
    for key, (factor, low, high) in _BATTERY_TABLE_KEYS.items():
        values = tables[key]
        where = f"{path}: key 'battery.{key}'"
        if not isinstance(values, list) or len(values) < 2:
            raise ParameterError(f"{where} must be a list of at least 2 numbers, got {values!r}")
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not low <= v <= high:
                raise ParameterError(f"{where}: {v!r} is not a number in [{low:g}, {high:g}]")
        columns[key] = [float(v) * factor for v in values]
    soc = columns["state_of_charge"]
    if any(len(c) != len(soc) for c in columns.values()):
        raise ParameterError(f"{path}: keys 'battery.{', battery.'.join(_BATTERY_TABLE_KEYS)}' must have the same length")
    if any(b <= a for a, b in zip(soc, soc[1:])) or soc[0] != 0.0 or soc[-1] != 1.0:
        raise ParameterError(f"{path}: key 'battery.state_of_charge' must increase from 0 to 1")
    series, parallel = scalars["cells_in_series"], scalars["cells_in_parallel"]
    return BatteryParameters(
        state_of_charge_points=tuple(soc),
        open_circuit_voltage=tuple(v * series for v in columns["open_circuit_voltage_v"]),
        internal_resistance=tuple(r * series / parallel for r in columns["internal_resistance_mohm"]),
        capacity=scalars["cell_capacity_ah"] * parallel, initial_state_of_charge=scalars["initial_state_of_charge"])


def _unit(name: str, values: dict, viscosity: float) -> HydraulicUnitParameters:
    return HydraulicUnitParameters(
        name=name,
        displacement=values["displacement_cc_per_rev"],
        max_speed=values["max_speed_rpm"],
        nominal_pressure=values["nominal_pressure_bar"],
        rated_torque=values["rated_torque"],
        rated_power=values["rated_power_kw"],
        inertia=values["inertia"],
        mass=values["mass"],
        min_displacement_fraction=values["min_displacement_fraction"],
        slip_coefficient=values["slip_coefficient"],
        viscous_coefficient=values["viscous_coefficient"],
        friction_coefficient=values["friction_coefficient"],
        constant_torque_loss=values["constant_torque_loss"],
        oil_viscosity=viscosity,
    )


def load_parameters(directory: str | Path | DataDirectory | None = None) -> BusParameters:
    """Read and validate the three parameter files of `directory` (a DataDirectory or a path;
    default: the repo's maps/)."""
    data_dir = DataDirectory.resolve(directory, check=False)
    directory = data_dir.root
    paths = list(data_dir.parameter_files)
    digest = hashlib.sha256()
    raw = []
    for path in paths:
        data = _read_yaml(path)
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
        raw.append(data)
    vehicle_path, hst_path, em_path = paths
    vehicle_data, hst_data, em_data = raw

    vehicle = VehicleParameters(**_values(_section(vehicle_data, vehicle_path, "vehicle"),
                                          vehicle_path, "vehicle", _VEHICLE_KEYS))
    viscosity = _values(_section(hst_data, hst_path, "oil"), hst_path, "oil", _OIL_KEYS)["dynamic_viscosity"]
    pump = _unit("pump", _values(_section(hst_data, hst_path, "pump"), hst_path, "pump", _UNIT_KEYS), viscosity)
    motor = _unit("motor", _values(_section(hst_data, hst_path, "motor"), hst_path, "motor", _UNIT_KEYS), viscosity)
    tvals = _values(_section(hst_data, hst_path, "transmission"), hst_path, "transmission", _TRANSMISSION_KEYS)
    transmission = TransmissionParameters(
        relief_pressure=tvals["relief_pressure_bar"], gear_ratio=tvals["gear_ratio"],
        gear_efficiency=tvals["gear_efficiency"], displacement_rate_limit=tvals["displacement_rate_limit"])
    avals = _values(_section(hst_data, hst_path, "accumulator"), hst_path, "accumulator", _ACCUMULATOR_KEYS)
    accumulator = AccumulatorParameters(
        gas_volume=avals["gas_volume_l"], precharge_pressure=avals["precharge_pressure_bar"],
        max_pressure=avals["max_pressure_bar"], polytropic_exponent=avals["polytropic_exponent"],
        min_regeneration_speed=avals["min_regeneration_speed"],
        thermal_time_constant=avals["thermal_time_constant_s"],
        ambient_temperature=avals["ambient_temperature_c"] + 273.15,
        # dp = k Q^2 through the valve: k from the stated drop at the reference flow
        valve_loss_coefficient=avals["valve_pressure_drop_bar"] / avals["valve_reference_flow_l_per_min"] ** 2)
    cvals = _values(_section(hst_data, hst_path, "charge"), hst_path, "charge", _CHARGE_KEYS)
    charge = ChargeParameters(pressure=cvals["pressure_bar"], pump_displacement=cvals["pump_displacement_cc_per_rev"],
                              pump_efficiency=cvals["pump_efficiency"])
    losses = LossParameters(**_switches(_section(hst_data, hst_path, "losses"), hst_path, "losses", _LOSS_SWITCHES))
    spin = _values(_section(vehicle_data, vehicle_path, "axle"), vehicle_path, "axle", _AXLE_KEYS)["spin_torque_nm"]
    battery = _battery(_section(vehicle_data, vehicle_path, "battery"), vehicle_path)
    if accumulator.precharge_pressure >= accumulator.max_pressure:
        raise ParameterError(
            f"{hst_path}: key 'accumulator.precharge_pressure_bar' must be below 'accumulator.max_pressure_bar'")
    if accumulator.max_pressure > transmission.relief_pressure:
        raise ParameterError(
            f"{hst_path}: key 'accumulator.max_pressure_bar' = {accumulator.max_pressure / BAR:g} is above the "
            f"relief setting 'transmission.relief_pressure_bar' = {transmission.relief_pressure / BAR:g}")
    evals = _values(_section(em_data, em_path, "emotor"), em_path, "emotor", _EMOTOR_KEYS)
    emotor = EMotorParameters(
        max_torque=evals["max_torque"], max_power=evals["max_power_kw"], max_speed=evals["max_speed_rpm"],
        inertia=evals["inertia"], mass=evals["mass"],
        copper_loss_coefficient=evals["copper_loss_coefficient"],
        iron_loss_coefficient=evals["iron_loss_coefficient"],
        windage_loss_coefficient=evals["windage_loss_coefficient"],
        constant_loss=evals["constant_loss"])

    # consistency: the gear must let the pump reach its speed limit without the e-motor exceeding its own
    max_gear = emotor.max_speed / pump.max_speed
    if transmission.gear_ratio > max_gear:
        raise ParameterError(
            f"{hst_path}: key 'transmission.gear_ratio' = {transmission.gear_ratio:g} violates the e-motor "
            f"speed limit: pump at {pump.max_speed / RPM:.0f} rpm would drive the e-motor above "
            f"{emotor.max_speed / RPM:.0f} rpm; the ratio must be below {max_gear:.3f}")
    for unit in (pump, motor):
        if unit.friction_coefficient >= unit.min_displacement_fraction:
            raise ParameterError(
                f"{hst_path}: key '{unit.name}.friction_coefficient' = {unit.friction_coefficient:g} must be "
                f"below '{unit.name}.min_displacement_fraction' = {unit.min_displacement_fraction:g}, "
                "or the unit cannot transmit torque at its lowest displacement")
    return BusParameters(vehicle=vehicle, pump=pump, motor=motor, emotor=emotor,
                         transmission=transmission, accumulator=accumulator, source_directory=str(directory),
                         source_hash=digest.hexdigest(), charge=charge, battery=battery, losses=losses,
                         differential_spin_torque=spin, **load_dynamics(data_dir.dynamics))


_LINE_KEYS = {
    "hose_length_m": (1.0, 0.1, 50.0),
    "hose_bore_mm": (1e-3, 3.0, 80.0),
    "unit_dead_volume_l": (1e-3, 0.0, 20.0),
    "oil_bulk_modulus_gpa": (1e9, 0.5, 1e3),  # up to 1e3 GPa: the stiff-oil limit studies use it
    "hose_bulk_modulus_gpa": (1e9, 0.05, 1e3),
    "entrained_air_fraction": (1.0, 0.0, 0.2),
    "air_polytropic_exponent": (1.0, 1.0, 1.67),
    "reference_pressure_bar": (BAR, 1.0, 700.0),
}
_RELIEF_KEYS = {"override_bar": (BAR, 0.5, 100.0), "rated_flow_l_min": (1e-3 / 60.0, 1.0, 5000.0)}
_SERVO_KEYS = {
    "pump_natural_frequency_hz": (2.0 * math.pi, 0.1, 1000.0),
    "pump_damping_ratio": (1.0, 0.1, 5.0),
    "motor_natural_frequency_hz": (2.0 * math.pi, 0.1, 1000.0),
    "motor_damping_ratio": (1.0, 0.1, 5.0),
}
_INVERTER_KEYS = {"speed_loop_bandwidth_hz": (2.0 * math.pi, 0.1, 200.0),
                  "torque_rise_time_ms": (1e-3, 0.0, 100.0)}
_INTEGRATION_KEYS = {"substep_ms": (1e-3, 0.01, 5.0)}
_SENSOR_KEYS = {
    "seed": (1, 0, 2**63 - 1),
    "wheel_encoder_pulses_per_rev": (1.0, 0.0, 1e5),
    "motor_encoder_pulses_per_rev": (1.0, 0.0, 1e5),
    "encoder_timer_mhz": (1e6, 0.0, 1000.0),
    "encoder_timeout_ms": (1e-3, 1.0, 10000.0),
    "emotor_resolver_bits": (1.0, 0.0, 24.0),
    "speed_lag_ms": (1e-3, 0.0, 1000.0),
    "pressure_full_scale_bar": (BAR, 10.0, 2000.0),
    "pressure_bits": (1.0, 0.0, 24.0),
    "pressure_noise_fraction": (1.0, 0.0, 0.1),
    "pressure_lag_ms": (1e-3, 0.0, 1000.0),
    "displacement_bits": (1.0, 0.0, 24.0),
    "displacement_noise_fraction": (1.0, 0.0, 0.1),
    "displacement_lag_ms": (1e-3, 0.0, 1000.0),
}


def load_dynamics(path: Path) -> dict:
    """The `plant`, `line`, `relief`, `servo`, `inverter`, `integration` and `sensors` sections of
    maps/dynamics.yaml as the BusParameters fields plant, dynamics, sensors (SI units)."""
    data = _read_yaml(path)
    plant = _section(data, path, "plant")
    if set(plant) != {"model"}:
        raise ParameterError(f"{path}: section 'plant' must hold exactly the key 'model'")
    if plant["model"] not in PLANT_MODELS:
        raise ParameterError(f"{path}: key 'plant.model' = {plant['model']!r} is not one of {', '.join(PLANT_MODELS)}")
    line = _values(_section(data, path, "line"), path, "line", _LINE_KEYS)
    relief = _values(_section(data, path, "relief"), path, "relief", _RELIEF_KEYS)
    servo = _values(_section(data, path, "servo"), path, "servo", _SERVO_KEYS)
    inverter = _values(_section(data, path, "inverter"), path, "inverter", _INVERTER_KEYS)
    substep = _values(_section(data, path, "integration"), path, "integration", _INTEGRATION_KEYS)["substep_ms"]
    sensor_section = dict(_section(data, path, "sensors"))
    ideal = sensor_section.pop("ideal", None)
    if not isinstance(ideal, bool):
        raise ParameterError(f"{path}: key 'sensors.ideal' must be true or false, got {ideal!r}")
    seed = sensor_section.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ParameterError(f"{path}: key 'sensors.seed' must be an integer, got {seed!r}")
    s = _values(sensor_section, path, "sensors", _SENSOR_KEYS)
    dynamics = DynamicsParameters(
        line=LineParameters(
            hose_length=line["hose_length_m"], hose_bore=line["hose_bore_mm"],
            unit_dead_volume=line["unit_dead_volume_l"], oil_bulk_modulus=line["oil_bulk_modulus_gpa"],
            hose_bulk_modulus=line["hose_bulk_modulus_gpa"], entrained_air_fraction=line["entrained_air_fraction"],
            air_polytropic_exponent=line["air_polytropic_exponent"], reference_pressure=line["reference_pressure_bar"],
            relief_override=relief["override_bar"], relief_rated_flow=relief["rated_flow_l_min"]),
        pump_servo=ServoParameters(servo["pump_natural_frequency_hz"], servo["pump_damping_ratio"]),
        motor_servo=ServoParameters(servo["motor_natural_frequency_hz"], servo["motor_damping_ratio"]),
        speed_loop_bandwidth=inverter["speed_loop_bandwidth_hz"],
        torque_time_constant=inverter["torque_rise_time_ms"], substep=substep)
    sensors = SensorParameters(
        ideal=ideal, seed=seed,
        wheel_encoder_pulses_per_rev=s["wheel_encoder_pulses_per_rev"],
        motor_encoder_pulses_per_rev=s["motor_encoder_pulses_per_rev"],
        encoder_timer_frequency=s["encoder_timer_mhz"], encoder_timeout=s["encoder_timeout_ms"],
        emotor_resolver_bits=s["emotor_resolver_bits"], speed_lag=s["speed_lag_ms"],
        pressure_full_scale=s["pressure_full_scale_bar"], pressure_bits=s["pressure_bits"],
        pressure_noise_fraction=s["pressure_noise_fraction"], pressure_lag=s["pressure_lag_ms"],
        displacement_bits=s["displacement_bits"], displacement_noise_fraction=s["displacement_noise_fraction"],
        displacement_lag=s["displacement_lag_ms"])
    return {"plant": PlantModelParameters(model=plant["model"]), "dynamics": dynamics, "sensors": sensors}

