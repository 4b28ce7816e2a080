"""Plain-Python samples of the graph's messages (field names equal the hhbus_msgs fields).

The core (plant, driver, strategies, in-process loop) speaks only these; node modules copy
them field by field to and from the ROS messages (`dataclasses.fields`), so the in-process
loop and the graph exchange exactly the same numbers. Units as in the .msg files (SI).

The samples are frozen dataclasses (equality, hashing, `replace`, `fields`, pickling, no
assignment after construction) whose `__init__` is `fast_init`'s: the same signature and
defaults as the dataclass's own, storing the fields straight into the instance (issue 15: the
dataclass's frozen `__init__` makes one `object.__setattr__` call per field, 15 us for the 69
fields of PlantStateSample, built once per step by the plant and once per message by the nodes);
`from_fields(cls, values)` builds one from a dict without matching keyword arguments (the plants'
state of every step).
"""
from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields, replace

VALVE_MODE_DRIVE = 0
VALVE_MODE_REGENERATION = 1
VALVE_MODE_DISCHARGE = 2
VALVE_MODES = (VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, VALVE_MODE_DISCHARGE)
PLANT_MODEL_QUASI_STATIC = 0  # PlantStateSample.plant_model
PLANT_MODEL_DYNAMIC = 1


def fast_init(cls):
    """Give the frozen dataclass `cls` an `__init__` with the signature and defaults of the one
    `dataclass` generated (fields in order, keyword or positional) that puts each argument into
    the instance's `__dict__` directly instead of through `object.__setattr__` (what the frozen
    dataclass's does), about 3x faster; everything else stays the dataclass's. For plain fields
    only: no `default_factory`, no `InitVar`, no `__post_init__`, no `__slots__`."""
    if getattr(cls, "__post_init__", None) is not None or "__slots__" in cls.__dict__:
        raise TypeError(f"fast_init: {cls.__name__} has __post_init__ or __slots__")
    params, body, defaults = [], [], {}
    for f in fields(cls):
        if f.default_factory is not MISSING or not f.init:
            raise TypeError(f"fast_init: field {cls.__name__}.{f.name} has a factory or is not an init field")
        if f.default is MISSING:
            params.append(f.name)
        else:
            defaults[f"_default_{f.name}"] = f.default
            params.append(f"{f.name}=_default_{f.name}")
        body.append(f"    _d[{f.name!r}] = {f.name}")
    source = f"def __init__(self, {', '.join(params)}):\n    _d = self.__dict__\n" + "\n".join(body) + "\n"
    namespace: dict = {}
    exec(source, defaults, namespace)  # noqa: S102 (generated from the field names, as dataclasses does)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__annotations__ = dict(cls.__init__.__annotations__)
    cls.__init__ = init
    _DEFAULTS[cls] = {f.name: f.default for f in fields(cls) if f.default is not MISSING}
    _FIELD_NAMES[cls] = frozenset(f.name for f in fields(cls))
    return cls


_DEFAULTS: dict = {}  # fast_init class -> {field: default} of its fields that have one
_FIELD_NAMES: dict = {}  # fast_init class -> its field names
_new, _setattr = object.__new__, object.__setattr__


def from_fields(cls, values: dict):
    """The sample of the `fast_init` class `cls` that `cls(**values)` builds, without matching the
    keyword arguments one by one (CPython compares each keyword with the parameter names, quadratic
    in their number: ~7 us for PlantStateSample's 69 fields, this ~2 us): the defaults updated by
    `values` become the instance's `__dict__`. Per call only the number of fields is checked (a
    TypeError when it is wrong); a caller that builds the same keys at every call checks them once
    with `check_fields` (the plants: at reset). For the plants' state of every step."""
    state = _DEFAULTS[cls].copy()
    state.update(values)
    if len(state) != len(_FIELD_NAMES[cls]):
        check_fields(cls, state)
    sample = _new(cls)
    _setattr(sample, "__dict__", state)  # the frozen class's own __setattr__ refuses every name
    return sample


def check_fields(cls, values) -> None:
    """TypeError unless `values` (a mapping or a sample) has exactly the fields of `cls`, naming the
    unknown and the missing ones."""
    names = set(vars(values) if hasattr(values, "__dataclass_fields__") else values)
    if names != _FIELD_NAMES[cls]:
        raise TypeError(f"{cls.__name__}: unknown fields {sorted(names - _FIELD_NAMES[cls])}, "
                        f"missing fields {sorted(_FIELD_NAMES[cls] - names)}")


@fast_init
@dataclass(frozen=True)
class CycleReferenceSample:
    step: int
    reference_speed: float  # m/s
    reference_acceleration: float  # m/s^2
    road_grade: float  # rad
    finished: bool = False


@fast_init
@dataclass(frozen=True)
class DriverCommandSample:
    step: int
    accelerator_pedal: float  # 0..1
    brake_pedal: float  # 0..1
    pedal_compression: float  # -1 (full brake) .. +1 (full accelerator)


@fast_init
@dataclass(frozen=True)
class HstCommandSample:
    step: int
    motor_displacement_fraction: float  # 0..1
    pump_displacement_fraction: float  # 0..1
    reference_emotor_speed: float  # rad/s, NaN when the map has no optimum
    valve_mode: int = VALVE_MODE_DRIVE
    emotor_enabled: bool = True  # False: inverter de-energised (coast policy freewheel)


@fast_init
@dataclass(frozen=True)
class PlantStateSample:
    step: int
    time: float
    vehicle_speed: float
    vehicle_acceleration: float
    distance: float
    road_grade: float
    accelerator_pedal: float
    brake_pedal: float
    tractive_force: float
    tractive_torque: float
    tractive_torque_demand: float
    friction_brake_force: float
    road_load_force: float
    motor_speed: float
    motor_torque: float
    motor_displacement_fraction: float
    motor_flow: float
    motor_volumetric_efficiency: float
    motor_mechanical_efficiency: float
    pump_speed: float
    pump_torque: float
    pump_displacement_fraction: float
    pump_flow: float
    pump_volumetric_efficiency: float
    pump_mechanical_efficiency: float
    pressure: float
    emotor_speed: float
    emotor_torque: float
    emotor_efficiency: float
    emotor_electric_power: float
    emotor_mechanical_power: float
    hst_efficiency: float
    total_efficiency: float
    valve_mode: int
    accumulator_pressure: float
    accumulator_state_of_charge: float
    energy_electric: float
    energy_wheel_positive: float
    energy_friction_brake: float
    energy_accumulator: float
    limit_pressure_relief: bool
    limit_motor_speed: bool
    limit_pump_speed: bool
    limit_emotor_torque: bool
    limit_emotor_power: bool
    limit_emotor_speed: bool
    limit_violations: int
    rejected_commands: int
    # losses and storage (issue 13)
    limit_motor_torque: bool = False  # motor shaft torque held at its rating
    battery_state_of_charge: float = 0.0  # 1
    battery_voltage: float = 0.0  # V, at the terminals
    battery_current: float = 0.0  # A, positive discharging
    accumulator_gas_temperature: float = 0.0  # K
    energy_battery_internal: float = 0.0  # J, drawn from the cells (terminal energy + internal loss)
    energy_idle_coast_loss: float = 0.0  # J, losses of the spinning units while the HST carries no drive torque
    # dynamic plant and sensors (issue 13): NaN where the plant model has no such state
    plant_model: int = 0  # PLANT_MODEL_QUASI_STATIC | PLANT_MODEL_DYNAMIC
    pressure_reference: float = math.nan  # Pa, line pressure the inverter's torque command aims at
    relief_flow: float = 0.0  # m^3/s, through the relief valve (mean over the step)
    line_stored_energy: float = 0.0  # J, C p^2 / 2 in the compressed oil and hoses
    energy_relief: float = 0.0  # J, dissipated in the relief valve since the start
    motor_displacement_rate: float = 0.0  # 1/s, motor servo velocity
    pump_displacement_rate: float = 0.0  # 1/s, pump servo velocity
    emotor_speed_reference: float = math.nan  # rad/s, the inverter's speed-loop reference (flow-matched)
    sensed_vehicle_speed: float = math.nan  # m/s, wheel encoder
    sensed_motor_speed: float = math.nan  # rad/s, motor speed pickup
    sensed_emotor_speed: float = math.nan  # rad/s, resolver
    sensed_pressure: float = math.nan  # Pa, pressure transducer
    sensed_motor_displacement_fraction: float = math.nan  # 1, swash-plate angle sensor
    sensed_pump_displacement_fraction: float = math.nan  # 1, swash-plate angle sensor


SENSED = {"vehicle_speed": "sensed_vehicle_speed", "motor_speed": "sensed_motor_speed",
          "emotor_speed": "sensed_emotor_speed", "pressure": "sensed_pressure",
          "motor_displacement_fraction": "sensed_motor_displacement_fraction",
          "pump_displacement_fraction": "sensed_pump_displacement_fraction"}


def measured(state: PlantStateSample, name: str) -> float:
    """What a controller sees of `name` (a key of SENSED): the sensor channel where the plant has one
    (the dynamic plant: quantised, noisy, lagged), else the state's value itself (the quasi-static
    plant has no sensor models: its sensors are ideal). Controllers read the plant only through this
    (issue 14: sensors only)."""
    value = getattr(state, SENSED[name])
    return value if math.isfinite(value) else getattr(state, name)


def field_names(sample_type) -> tuple[str, ...]:
    """The message field names a sample type carries (header excluded)."""
    return tuple(f.name for f in fields(sample_type))


__all__ = [
    "CycleReferenceSample", "DriverCommandSample", "HstCommandSample", "PlantStateSample",
    "VALVE_MODE_DRIVE", "VALVE_MODE_REGENERATION", "VALVE_MODE_DISCHARGE", "VALVE_MODES",
    "PLANT_MODEL_QUASI_STATIC", "PLANT_MODEL_DYNAMIC",
    "field_names", "replace", "SENSED", "measured", "fast_init", "from_fields", "check_fields",
]
