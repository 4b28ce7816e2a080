"""Write ros2_ws/src/hhbus_can_bench/hhbus_can_bench/dbc/hhbus_bench.dbc: the CAN protocol between the
hhbus gateway (the graph's plant) and a bench (docs/can_bench.md).

The DBC file is the protocol; this script is how it was written (run it after changing the table
and commit both). Every PlantStateSample field is one signal of a state frame (signal name = field
name), every command field one signal of the command frame.

Conventions (docs/can_bench.md):
- CAN FD, 500 kbit/s nominal, 2 Mbit/s data phase, 11-bit identifiers, little-endian signals.
- Every frame: byte 0 Checksum (CRC-8 SAE J1850 over bytes 1.. and the two identifier bytes),
  byte 1 bits 0-3 AliveCounter (+1 mod 16 per frame of that identifier), bytes 2-5 the step k.
- Raw values are unsigned; physical = offset + factor * raw. The raw value with every bit set is
  "not available" (J1939's convention): NaN for a float field. [min|max] is the plausible range: a
  decoded value outside it makes the frame bad.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "ros2_ws/src/hhbus_can_bench/hhbus_can_bench/dbc/hhbus_bench.dbc"

# name: (bits, factor, offset, minimum, maximum, unit) per signal kind
FRACTION32 = (32, 1e-9, -1.0, -0.5, 1.5, "1")      # displacement fractions and pedals
PEDAL_COMPRESSION = (32, 1e-9, -2.0, -1.5, 1.5, "1")
EFFICIENCY = (16, 2e-5, 0.0, 0.0, 1.2, "1")         # LSB 2e-5
RATIO32 = (32, 1e-6, -1000.0, -1000.0, 3000.0, "1")  # total efficiency (wheel/electric, unbounded in coast)
SPEED = (32, 1e-6, -2000.0, -1500.0, 2000.0, "rad/s")
TORQUE = (32, 1e-5, -20000.0, -15000.0, 20000.0, "N.m")
WHEEL_TORQUE = (32, 1e-4, -200000.0, -150000.0, 200000.0, "N.m")
FORCE = (32, 1e-3, -1e6, -5e5, 1e6, "N")
FLOW = (32, 1e-11, -0.02, -0.015, 0.02, "m^3/s")
PRESSURE = (32, 0.1, -1e7, -5e6, 1e8, "Pa")
POWER = (32, 1e-3, -2e6, -1e6, 2e6, "W")
ENERGY = (32, 0.1, -1e8, -1e8, 3e8, "J")
SOC = (16, 2e-5, 0.0, 0.0, 1.2, "1")
FLAG = (1, 1, 0, 0, 1, "")
COUNT = (32, 1, 0, 0, 4294967294, "")

STATE_SIGNALS = {
    "time": (32, 1e-5, 0.0, 0.0, 42949.0, "s"),
    "vehicle_speed": (32, 1e-7, -200.0, -50.0, 100.0, "m/s"),
    "vehicle_acceleration": (32, 1e-8, -20.0, -20.0, 20.0, "m/s^2"),
    "distance": (32, 1e-4, 0.0, 0.0, 429000.0, "m"),
    "road_grade": (32, 1e-9, -1.0, -0.7, 0.7, "rad"),
    "accelerator_pedal": FRACTION32, "brake_pedal": FRACTION32,
    "tractive_force": FORCE, "tractive_torque": WHEEL_TORQUE, "tractive_torque_demand": WHEEL_TORQUE,
    "friction_brake_force": FORCE, "road_load_force": FORCE,
    "motor_speed": SPEED, "motor_torque": TORQUE, "motor_displacement_fraction": FRACTION32,
    "motor_flow": FLOW, "motor_volumetric_efficiency": EFFICIENCY, "motor_mechanical_efficiency": EFFICIENCY,
    "pump_speed": SPEED, "pump_torque": TORQUE, "pump_displacement_fraction": FRACTION32,
    "pump_flow": FLOW, "pump_volumetric_efficiency": EFFICIENCY, "pump_mechanical_efficiency": EFFICIENCY,
    "pressure": PRESSURE,
    "emotor_speed": SPEED, "emotor_torque": TORQUE, "emotor_efficiency": EFFICIENCY,
    "emotor_electric_power": POWER, "emotor_mechanical_power": POWER,
    "hst_efficiency": EFFICIENCY, "total_efficiency": RATIO32,
    "valve_mode": (2, 1, 0, 0, 2, ""),
    "accumulator_pressure": PRESSURE, "accumulator_state_of_charge": SOC,
    "energy_electric": ENERGY, "energy_wheel_positive": ENERGY, "energy_friction_brake": ENERGY,
    "energy_accumulator": ENERGY,
    "limit_pressure_relief": FLAG, "limit_motor_speed": FLAG, "limit_pump_speed": FLAG,
    "limit_emotor_torque": FLAG, "limit_emotor_power": FLAG, "limit_emotor_speed": FLAG,
    "limit_violations": COUNT, "rejected_commands": COUNT,
    # losses and storage (issue 13)
    "limit_motor_torque": FLAG,
    "battery_state_of_charge": SOC,
    "battery_voltage": (32, 1e-5, 0.0, 0.0, 2000.0, "V"),
    "battery_current": (32, 1e-5, -20000.0, -5000.0, 5000.0, "A"),
    "accumulator_gas_temperature": (32, 1e-5, 0.0, 0.0, 1000.0, "K"),
    "energy_battery_internal": ENERGY, "energy_idle_coast_loss": ENERGY,
    # dynamic plant and sensors (issue 13)
    "plant_model": (2, 1, 0, 0, 1, ""),
    "pressure_reference": PRESSURE, "relief_flow": FLOW, "line_stored_energy": ENERGY,
    "energy_relief": ENERGY,
    "motor_displacement_rate": (32, 1e-7, -200.0, -100.0, 100.0, "1/s"),
    "pump_displacement_rate": (32, 1e-7, -200.0, -100.0, 100.0, "1/s"),
    "emotor_speed_reference": SPEED,
    "sensed_vehicle_speed": (32, 1e-7, -200.0, -50.0, 100.0, "m/s"),
    "sensed_motor_speed": SPEED, "sensed_emotor_speed": SPEED, "sensed_pressure": PRESSURE,
    "sensed_motor_displacement_fraction": FRACTION32, "sensed_pump_displacement_fraction": FRACTION32,
}

COMMAND_SIGNALS = {  # DriverCommand k + HstCommand k + CycleReference k's road grade
    "accelerator_pedal": FRACTION32, "brake_pedal": FRACTION32, "pedal_compression": PEDAL_COMPRESSION,
    "motor_displacement_fraction": FRACTION32, "pump_displacement_fraction": FRACTION32,
    "reference_emotor_speed": SPEED, "valve_mode": (8, 1, 0, 0, 2, ""),
    "road_grade": (32, 1e-9, -1.0, -0.7, 0.7, "rad"),
    "emotor_enabled": FLAG,  # HstCommand.emotor_enabled (1 = inverter on)
}

CONTROL_SIGNALS = {  # gateway -> bench: what to do with the step of this frame
    "request": (8, 1, 0, 0, 2, ""),  # 0 step (answer the command of the same step), 1 reset to state 0
    "rate_hz": (16, 0.1, 0.0, 10.0, 1000.0, "Hz"),
    "realtime": (1, 1, 0, 0, 1, ""),
}

STATUS_SIGNALS = {  # bench -> gateway, with every state (after the state frames of the same step)
    "rate_hz": (16, 0.1, 0.0, 10.0, 1000.0, "Hz"),
    "bench_safe_state": FLAG,
    "bad_frames": COUNT,       # received frames rejected (checksum, counter, range, length)
    "lost_frames": COUNT,      # alive-counter gaps seen on the command frames
    "command_timeouts": COUNT,  # periods without a command frame (realtime)
    "state_frames": (8, 1, 0, 0, 254, ""),  # state frames per step (the gateway checks the DBC it has agrees)
}

FRAME_ID_COMMAND = 0x100
FRAME_ID_CONTROL = 0x101
FRAME_ID_STATE = 0x200  # 0x200, 0x201, ... one per state frame
FRAME_ID_STATUS = 0x2F0
HEADER_BYTES = 6  # checksum, alive counter, step (u32)
FD_LENGTHS = (8, 12, 16, 20, 24, 32, 48, 64)


def fd_length(nbytes: int) -> int:
    return next(n for n in FD_LENGTHS if n >= nbytes)


def pack(signals: dict, max_bytes: int = 64) -> list[list[tuple[str, int, tuple]]]:
    """Lay signals into frames in table order: 32-bit ones byte-aligned, flags packed at the end."""
    frames: list[list[tuple[str, int, tuple]]] = []
    wide = [(n, s) for n, s in signals.items() if s[0] >= 8]
    narrow = [(n, s) for n, s in signals.items() if s[0] < 8]
    current, bit = [], HEADER_BYTES * 8
    for name, spec in wide + narrow:
        if bit + spec[0] > max_bytes * 8:
            frames.append(current)
            current, bit = [], HEADER_BYTES * 8
        current.append((name, bit, spec))
        bit += spec[0]
    frames.append(current)
    return frames


def is_float(factor) -> bool:
    """Float signals (a non-integer factor) carry NaN as the all-ones raw value."""
    return isinstance(factor, float)


def _number(x) -> str:
    return repr(x) if isinstance(x, float) else str(x)


def _signal_lines(layout) -> list[str]:
    lines = [' SG_ Checksum : 0|8@1+ (1,0) [0|255] "" Vector__XXX',
             ' SG_ AliveCounter : 8|4@1+ (1,0) [0|15] "" Vector__XXX',
             ' SG_ step : 16|32@1+ (1,0) [0|4294967294] "" Vector__XXX']
    for name, start, (bits, factor, offset, lo, hi, unit) in layout:
        # a float signal's range must be representable below the all-ones "not available" code;
        # integers and flags (factor 1) use every raw value
        top = offset + factor * (2 ** bits - (2 if is_float(factor) else 1))
        if hi > top + 1e-9 * abs(top) or lo < offset:
            raise SystemExit(f"{name}: range [{lo}, {hi}] not representable by {bits} bits x {factor} + {offset}")
        lines.append(f' SG_ {name} : {start}|{bits}@1+ ({_number(factor)},{_number(offset)}) '
                     f'[{_number(lo)}|{_number(hi)}] "{unit}" Vector__XXX')
    return lines


def dbc_text() -> str:
    messages = []  # (frame_id, name, length, sender, layout, comment)
    messages.append((FRAME_ID_COMMAND, "HHBUS_COMMAND", "GATEWAY", pack(COMMAND_SIGNALS)[0],
                     "DriverCommand k, HstCommand k and the road grade of CycleReference k; the bench "
                     "steps its state k to k+1 on it and answers with the state frames of k+1"))
    messages.append((FRAME_ID_CONTROL, "HHBUS_CONTROL", "GATEWAY", pack(CONTROL_SIGNALS)[0],
                     "request 1: reset the bench to state 0 and send it (step 0)"))
    for i, layout in enumerate(pack(STATE_SIGNALS)):
        messages.append((FRAME_ID_STATE + i, f"HHBUS_STATE_{i + 1}", "BENCH", layout,
                         f"PlantState k, part {i + 1}"))
    messages.append((FRAME_ID_STATUS, "HHBUS_BENCH_STATUS", "BENCH", pack(STATUS_SIGNALS)[0],
                     "sent after the state frames of step k: the bench's own health"))
    out = ['VERSION "hhbus_bench 1"', "", "", "NS_ :", "\tCM_", "\tBA_DEF_", "\tBA_", "\tBA_DEF_DEF_",
           "", "BS_:", "", "BU_: GATEWAY BENCH", "", ""]
    comments, attributes = [], []
    for frame_id, name, sender, layout, comment in messages:
        end_bit = max([HEADER_BYTES * 8] + [start + spec[0] for _n, start, spec in layout])
        length = fd_length(math.ceil(end_bit / 8))
        out.append(f"BO_ {frame_id} {name}: {length} {sender}")
        out.extend(_signal_lines(layout))
        out.append("")
        comments.append(f'CM_ BO_ {frame_id} "{comment}";')
        attributes.append(f'BA_ "VFrameFormat" BO_ {frame_id} 14;')
        attributes.append(f'BA_ "GenMsgCycleTime" BO_ {frame_id} 10;')
    out.append("")
    out.append('CM_ "hhbus bench protocol (docs/can_bench.md): CAN FD 500 kbit/s / 2 Mbit/s; written by '
               'tools/make_can_dbc.py; raw all-ones = not available (NaN)";')
    out.extend(comments)
    out.append('BA_DEF_  "BusType" STRING ;')
    out.append('BA_DEF_ BO_  "VFrameFormat" ENUM  "StandardCAN","ExtendedCAN","reserved","reserved",'
               '"reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved",'
               '"reserved","reserved","StandardCAN_FD","ExtendedCAN_FD";')
    out.append('BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;')
    out.append('BA_DEF_DEF_  "BusType" "CAN FD";')
    out.append('BA_DEF_DEF_  "VFrameFormat" "StandardCAN";')
    out.append('BA_DEF_DEF_  "GenMsgCycleTime" 0;')
    out.append('BA_ "BusType" "CAN FD";')
    out.extend(attributes)
    out.append("")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--check", action="store_true", help="exit 1 if the committed file differs")
    args = ap.parse_args(argv)
    text = dbc_text()
    if args.check:
        same = args.out.exists() and args.out.read_text() == text
        print("up to date" if same else f"{args.out} differs from the table: rerun tools/make_can_dbc.py")
        return 0 if same else 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
