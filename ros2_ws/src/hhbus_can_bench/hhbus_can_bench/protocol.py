"""The bench protocol: hhbus samples <-> CAN FD frames, by the DBC (dbc/hhbus_bench.dbc).

ROS-free. cantools reads the DBC and packs the bits; the scaling is done here so that the
quantisation is exact and stated: raw = floor((value - offset) / factor + 1/2), value = offset +
factor * raw, so a value survives a round trip within factor / 2. The raw value with every bit
set is "not available" (J1939's convention) and carries NaN for float signals.

End-to-end protection of every frame (as production benches do, cf. AUTOSAR E2E profile 1):
byte 0 is a CRC-8 SAE J1850 over the frame's identifier (2 bytes, little-endian) and
bytes 1.., byte 1 bits 0-3 an alive counter (+1 mod 16 per frame of the same identifier). A receiver
rejects a frame whose length, checksum or range is wrong or whose counter repeats (a bad frame),
and counts counter gaps as lost frames.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import can
import cantools

from hhbus_common.errors import HhbusError
from hhbus_common.signals import DriverCommandSample, HstCommandSample, PlantStateSample

DEFAULT_DBC = Path(__file__).resolve().parent / "dbc" / "hhbus_bench.dbc"
COMMAND = "HHBUS_COMMAND"
CONTROL = "HHBUS_CONTROL"
STATUS = "HHBUS_BENCH_STATUS"
STATE_PREFIX = "HHBUS_STATE_"
REQUEST_STEP = 0
REQUEST_RESET = 1
_E2E = ("Checksum", "AliveCounter")

#: the bit rates docs/can_bench.md assumes: CAN FD, 500 kbit/s arbitration, 2 Mbit/s data
NOMINAL_BITRATE = 500_000
DATA_BITRATE = 2_000_000


class CanProtocolError(HhbusError):
    """The DBC does not fit the samples, or a bus/frame setting is wrong."""


class BadFrame(Exception):
    """A received frame failed a check (length, checksum, alive counter, range); not a user error."""


def frame_bits(length: int, fd: bool = True) -> tuple[int, int]:
    """(nominal-rate bits, data-rate bits) of one data frame with an 11-bit identifier, worst-case
    bit stuffing (ISO 11898-1:2015). CAN FD: SOF..BRS (17 bits) and CRC delimiter..IFS (13 bits) at
    the nominal rate; ESI, DLC, data, stuff count, CRC (17 bits up to 16 bytes, else 21) with its
    fixed stuff bits at the data rate. Classic CAN: 47 + 8 n bits + stuffing, all nominal."""
    if not fd:
        stuffable = 34 + 8 * length
        return 47 + 8 * length + (stuffable - 1) // 4, 0
    crc = 17 if length <= 16 else 21
    nominal = 17 + (17 - 1) // 4 + 13
    dynamic = 1 + 4 + 8 * length
    data = dynamic + dynamic // 4 + 4 + crc + math.ceil(crc / 4)
    return nominal, data


def frame_time_s(length: int, fd: bool = True, nominal_bitrate: float = NOMINAL_BITRATE,
                 data_bitrate: float = DATA_BITRATE) -> float:
    """Time one frame occupies the bus (worst-case stuffing)."""
    nominal, data = frame_bits(length, fd)
    return nominal / nominal_bitrate + (data / data_bitrate if fd else 0.0)


def _crc8_table(poly: int = 0x1D) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, final xor 0xFF), table-driven: crccheck's
    Crc8SaeJ1850 computes the same bit by bit, 10x slower (tests compare the two)."""
    crc = 0xFF
    table = _CRC8_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ 0xFF


def _crc(frame_id: int, payload: bytes) -> int:
    return crc8_sae_j1850(bytes((frame_id & 0xFF, (frame_id >> 8) & 0xFF)) + payload[1:])


@dataclass
class _Signal:
    name: str
    bits: int
    factor: float
    offset: float
    minimum: float
    maximum: float
    is_float: bool

    @property
    def not_available(self) -> int:
        return (1 << self.bits) - 1

    def to_raw(self, value) -> int:
        """Physical -> raw; NaN -> not available. A value outside [minimum, maximum] raises."""
        if self.is_float:
            v = float(value)
            if math.isnan(v):
                return self.not_available
            if not (self.minimum <= v <= self.maximum):
                raise ValueError(f"signal {self.name}: {v!r} outside [{self.minimum:g}, {self.maximum:g}]")
            return int(math.floor((v - self.offset) / self.factor + 0.5))
        v = int(value)
        if not (self.minimum <= v <= self.maximum):
            raise ValueError(f"signal {self.name}: {v} outside [{self.minimum:g}, {self.maximum:g}]")
        return int(round((v - self.offset) / self.factor))

    def to_physical(self, raw: int):
        if self.is_float:
            if raw == self.not_available:
                return math.nan
            v = self.offset + self.factor * raw
            if not (self.minimum - self.factor <= v <= self.maximum + self.factor):
                raise BadFrame(f"{self.name} = {v:g} outside [{self.minimum:g}, {self.maximum:g}]")
            return v
        v = int(self.offset + self.factor * raw)
        if not (self.minimum <= v <= self.maximum):
            raise BadFrame(f"{self.name} = {v} outside [{self.minimum:g}, {self.maximum:g}]")
        return v


@dataclass
class _Frame:
    message: cantools.database.Message
    signals: list[_Signal]

    @property
    def frame_id(self) -> int:
        return self.message.frame_id

    @property
    def length(self) -> int:
        return self.message.length


def _signals_of(message) -> list[_Signal]:
    out = []
    for s in message.signals:
        if s.name in _E2E:
            continue
        out.append(_Signal(s.name, s.length, s.scale, s.offset, s.minimum, s.maximum,
                           is_float=isinstance(s.scale, float) and s.name != "step"))
    return out


@dataclass
class LinkCounters:
    """What one end of the link saw and sent (the gateway's figures on /diagnostics)."""
    frames_sent: int = 0
    frames_received: int = 0
    bad_frames: int = 0
    lost_frames: int = 0
    ignored_frames: int = 0  # valid frames of an identifier this end does not consume
    bus_time_s: float = 0.0  # bus occupancy of every frame sent and received (worst-case stuffing)
    last_bad: str = ""

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("frames_sent", "frames_received", "bad_frames",
                                               "lost_frames", "ignored_frames", "bus_time_s", "last_bad")}


@dataclass
class Endpoint:
    """E2E state of one end: alive counters sent per identifier, last counter received per identifier."""
    protocol: "BenchProtocol"
    tx_counter: dict = field(default_factory=dict)
    rx_counter: dict = field(default_factory=dict)
    counters: LinkCounters = field(default_factory=LinkCounters)

    def pack(self, name: str, values: dict) -> can.Message:
        frame = self.protocol.frames[name]
        counter = self.tx_counter.get(frame.frame_id, 15)
        counter = (counter + 1) % 16
        self.tx_counter[frame.frame_id] = counter
        raw = {"Checksum": 0, "AliveCounter": counter}
        for sig in frame.signals:
            raw[sig.name] = sig.to_raw(values[sig.name])
        data = bytearray(frame.message.encode(raw, scaling=False, strict=False, padding=False))
        data[0] = _crc(frame.frame_id, bytes(data))
        self.counters.frames_sent += 1
        self.counters.bus_time_s += frame_time_s(frame.length)
        return can.Message(arbitration_id=frame.frame_id, data=bytes(data), is_extended_id=False,
                           is_fd=True, bitrate_switch=True)

    def unpack(self, msg: can.Message) -> tuple[str, dict] | None:
        """(frame name, physical values) of a valid frame; None for a frame of another identifier;
        raises BadFrame (counted) for a frame that fails a check."""
        frame = self.protocol.by_id.get(msg.arbitration_id)
        if frame is None or msg.is_error_frame or msg.is_remote_frame:
            self.counters.ignored_frames += 1
            return None
        self.counters.frames_received += 1
        self.counters.bus_time_s += frame_time_s(len(msg.data), bool(msg.is_fd))
        try:
            data = bytes(msg.data)
            if len(data) != frame.length:
                raise BadFrame(f"{frame.message.name}: {len(data)} bytes, the DBC says {frame.length}")
            if data[0] != _crc(frame.frame_id, data):
                raise BadFrame(f"{frame.message.name}: checksum 0x{data[0]:02x} wrong")
            raw = frame.message.decode(data, scaling=False, decode_choices=False)
            counter = int(raw["AliveCounter"])
            last = self.rx_counter.get(frame.frame_id)
            if last is not None and counter == last:
                raise BadFrame(f"{frame.message.name}: alive counter {counter} repeated")
            values = {sig.name: sig.to_physical(int(raw[sig.name])) for sig in frame.signals}
        except BadFrame as exc:
            self.counters.bad_frames += 1
            self.counters.last_bad = str(exc)
            raise
        if last is not None:
            self.counters.lost_frames += (counter - last - 1) % 16
        self.rx_counter[frame.frame_id] = counter
        return frame.message.name, values


    def accept(self, msg: can.Message) -> tuple[str, dict] | None:
        """``unpack`` for a receive loop: a bad frame (counted) or another identifier's is None."""
        try:
            return self.unpack(msg)
        except BadFrame:
            return None


def _kind(sample_type) -> dict[str, str]:
    return {f.name: str(f.type) for f in fields(sample_type)}


class BenchProtocol:
    """The frames of the DBC and the sample <-> signal mapping (signal name = sample field name)."""

    def __init__(self, dbc_path: str | Path = DEFAULT_DBC):
        path = Path(dbc_path)
        try:
            self.database = cantools.database.load_file(str(path), database_format="dbc")
        except (OSError, cantools.database.UnsupportedDatabaseFormatError, ValueError) as exc:
            raise CanProtocolError(f"{path}: not a readable DBC file: {exc}") from exc
        self.path = path
        self.frames: dict[str, _Frame] = {m.name: _Frame(m, _signals_of(m)) for m in self.database.messages}
        self.by_id = {f.frame_id: f for f in self.frames.values()}
        for name in (COMMAND, CONTROL, STATUS):
            if name not in self.frames:
                raise CanProtocolError(f"{path}: no message {name}")
        self.state_frames = [self.frames[n] for n in sorted(self.frames) if n.startswith(STATE_PREFIX)]
        carried = [s.name for f in self.state_frames for s in f.signals if s.name != "step"]
        kinds = _kind(PlantStateSample)
        missing = [n for n in kinds if n not in carried and n != "step"]
        unknown = [n for n in carried if n not in kinds]
        if missing or unknown:
            raise CanProtocolError(
                f"{path}: the state frames do not match PlantState: missing {missing}, unknown {unknown} "
                "(edit the table in tools/make_can_dbc.py and rerun it)")
        self.state_kinds = kinds
        command = {s.name for s in self.frames[COMMAND].signals}
        needed = ({f.name for f in fields(DriverCommandSample)} | {f.name for f in fields(HstCommandSample)}
                  | {"road_grade"})
        if needed - command:
            raise CanProtocolError(f"{path}: {COMMAND} lacks {sorted(needed - command)}")
        for f in self.frames.values():
            if not f.message.is_fd:
                raise CanProtocolError(f"{path}: {f.message.name} is not a CAN FD frame")
        self.state_signals = {s.name: s for f in self.state_frames for s in f.signals}
        self.command_signals = {s.name: s for s in self.frames[COMMAND].signals}

    # ---- what one step costs on the bus
    def frames_per_step(self) -> list[str]:
        return [COMMAND] + [f.message.name for f in self.state_frames] + [STATUS]

    def bus_time_per_step_s(self) -> float:
        return sum(frame_time_s(self.frames[n].length) for n in self.frames_per_step())

    def bus_load(self, rate_hz: float) -> float:
        """Fraction of the bus one step per period occupies at ``rate_hz`` (worst-case stuffing)."""
        return self.bus_time_per_step_s() * rate_hz

    def check_rate(self, rate_hz: float) -> None:
        """A step rate whose frames would need more than the whole bus is refused (the link's limit)."""
        if self.bus_load(rate_hz) > 1.0:
            raise CanProtocolError(
                f"rate {rate_hz:g} Hz: one step's {len(self.frames_per_step())} frames take "
                f"{self.bus_time_per_step_s() * 1e3:.3f} ms, {100 * self.bus_load(rate_hz):.0f} % of CAN FD "
                f"500 kbit/s / 2 Mbit/s; the bench link carries at most {1.0 / self.bus_time_per_step_s():.0f} Hz")

    # ---- quantisation (what the DBC does to a value, without a bus)
    def quantise_state(self, state: PlantStateSample) -> PlantStateSample:
        return self.state_from_values(
            {n: s.to_physical(s.to_raw(getattr(state, n))) for n, s in self.state_signals.items()})

    def quantise_command(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade: float):
        values = self.command_values(driver, hst, road_grade)
        return self.command_from_values(
            {n: s.to_physical(s.to_raw(values[n])) for n, s in self.command_signals.items()})

    # ---- sample <-> values
    def command_values(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade: float,
                       on_unencodable=None) -> dict:
        """The command frame's values; a value the DBC cannot carry (inf, out of range) becomes
        NaN (not available): the bench's plant rejects it and counts it, as it does NaN."""
        values = {"step": int(driver.step), "road_grade": float(road_grade),
                  "accelerator_pedal": driver.accelerator_pedal, "brake_pedal": driver.brake_pedal,
                  "pedal_compression": driver.pedal_compression,
                  "motor_displacement_fraction": hst.motor_displacement_fraction,
                  "pump_displacement_fraction": hst.pump_displacement_fraction,
                  "reference_emotor_speed": hst.reference_emotor_speed, "valve_mode": int(hst.valve_mode),
                  "emotor_enabled": int(bool(hst.emotor_enabled))}
        for name, sig in self.command_signals.items():
            try:
                sig.to_raw(values[name])
            except (ValueError, OverflowError):
                if on_unencodable is not None:
                    on_unencodable(name, values[name])
                values[name] = math.nan if sig.is_float else 0
        return values

    @staticmethod
    def command_from_values(values: dict):
        step = int(values["step"])
        driver = DriverCommandSample(step=step, accelerator_pedal=values["accelerator_pedal"],
                                     brake_pedal=values["brake_pedal"],
                                     pedal_compression=values["pedal_compression"])
        hst = HstCommandSample(step=step, motor_displacement_fraction=values["motor_displacement_fraction"],
                               pump_displacement_fraction=values["pump_displacement_fraction"],
                               reference_emotor_speed=values["reference_emotor_speed"],
                               valve_mode=int(values["valve_mode"]),
                               emotor_enabled=bool(values["emotor_enabled"]))
        return driver, hst, float(values["road_grade"])

    def state_from_values(self, values: dict) -> PlantStateSample:
        out = {}
        for name, kind in self.state_kinds.items():
            v = values[name]
            out[name] = bool(v) if kind == "bool" else int(v) if kind == "int" else float(v)
        return PlantStateSample(**out)

    def state_frame_values(self, state: PlantStateSample, on_unencodable=None) -> list[tuple[str, dict]]:
        """(frame name, values) of every state frame of ``state`` (each carries the step). A value the
        DBC cannot carry (outside its plausible range: a transient hst_efficiency above 1.2 while the
        line's stored energy drives the motor) becomes not available (NaN; 0 for an integer) and is
        reported to ``on_unencodable(name, value)``, as ``command_values`` does for commands: the
        frame still goes out."""
        step = int(state.step)
        out = []
        for f in self.state_frames:
            values = {"step": step}
            for sig in f.signals:
                if sig.name == "step":
                    continue
                value = getattr(state, sig.name)
                try:
                    sig.to_raw(value)
                except (ValueError, OverflowError):
                    if on_unencodable is not None:
                        on_unencodable(sig.name, value)
                    value = math.nan if sig.is_float else 0
                values[sig.name] = value
            out.append((f.message.name, values))
        return out


class StateAssembler:
    """Collects the state frames of one step; a state is complete when every frame of that step
    has arrived (frames of an older step still being assembled are dropped)."""

    def __init__(self, protocol: BenchProtocol):
        self.protocol = protocol
        self.expected = {f.message.name for f in protocol.state_frames}
        self.step: int | None = None
        self.parts: dict[str, dict] = {}

    def add(self, name: str, values: dict) -> PlantStateSample | None:
        step = int(values["step"])
        if self.step is None or step != self.step:
            self.step, self.parts = step, {}
        self.parts[name] = values
        if set(self.parts) != self.expected:
            return None
        merged = {}
        for part in self.parts.values():
            merged.update(part)
        self.step, self.parts = None, {}
        return self.protocol.state_from_values(merged)
