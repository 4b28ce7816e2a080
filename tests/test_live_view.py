"""The live view (hhbus_bringup.live_view): Foxglove's WebSocket protocol served by foxglove-sdk,
read here by a plain WebSocket client (websockets) that subscribes and decodes the CDR messages;
the layout docs/foxglove/hhbus_layout.json names only topics and fields the graph has."""
from __future__ import annotations

import asyncio
import json
import re
import socket
import struct
from pathlib import Path

import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

from graph_support import hhbus_run, requires_ros  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "docs" / "foxglove" / "hhbus_layout.json"
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def subscribe_and_collect(port: int, topics: set[str], n: int, timeout: float) -> dict:
    """Connect, subscribe to ``topics`` as advertised, return {topic: [(log_time_ns, cdr bytes)]}
    once ``n`` messages of each arrived (or what came within ``timeout``)."""
    got: dict[str, list] = {t: [] for t in topics}
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:  # the server may not be up yet (a run starting)
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS)
            break
        except OSError:
            if loop.time() > deadline:
                return got
            await asyncio.sleep(0.05)
    async with ws:
        by_sub = {}
        while loop.time() < deadline and any(len(v) < n for v in got.values()):
            try:
                frame = await asyncio.wait_for(ws.recv(), max(0.01, deadline - loop.time()))
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        if ch["topic"] in topics:
                            sid = len(by_sub) + 1
                            by_sub[sid] = ch
                            subs.append({"id": sid, "channelId": ch["id"]})
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            if frame[0] == 0x01:  # messageData: opcode, subscription id u32, log time u64, payload
                sid, log_time = struct.unpack_from("<IQ", frame, 1)
                ch = by_sub[sid]
                got[ch["topic"]].append((log_time, bytes(frame[13:]), ch))
    return got


def test_live_view_serves_cdr_with_ros2msg_schemas_on_localhost():
    from hhbus_bringup.bag import TOPIC_TYPES, typestore
    from hhbus_bringup.live_view import LiveView

    store = typestore()
    PlantState = store.types["hhbus_msgs/msg/PlantState"]
    live = LiveView(TOPIC_TYPES, port=0)
    try:
        assert live.host == "127.0.0.1"

        async def run():
            collector = asyncio.create_task(subscribe_and_collect(live.port, {"/hhbus/plant/state"}, 3, 10.0))
            for _ in range(200):  # publish until the subscription is in place and 3 messages are out
                await asyncio.sleep(0.02)
                msg = store.types["hhbus_msgs/msg/PlantState"]
                sample = _plant_state(store, live.sent)
                live.log("/hhbus/plant/state", 10_000_000 * live.sent, store.serialize_cdr(sample, msg.__msgtype__))
                if collector.done():
                    break
            return await collector
        got = asyncio.run(run())["/hhbus/plant/state"]
    finally:
        live.close()
    assert len(got) >= 3
    log_time, data, channel = got[-1]
    assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg"
    assert channel["schemaName"] == "hhbus_msgs/msg/PlantState" and "float64 vehicle_speed" in channel["schema"]
    decoded = store.deserialize_cdr(data, "hhbus_msgs/msg/PlantState")
    assert isinstance(decoded, PlantState)
    assert decoded.step == log_time // 10_000_000 and decoded.vehicle_speed == pytest.approx(0.5 * decoded.step)


def _plant_state(store, k: int):
    """A PlantState message of the typestore with step k and vehicle_speed k/2 (other fields zero)."""
    cls = store.types["hhbus_msgs/msg/PlantState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    values = {}
    for name, (kind, spec) in _fields(store, "hhbus_msgs/msg/PlantState"):
        if name == "header":
            values[name] = Header(stamp=Time(sec=0, nanosec=10_000_000 * k), frame_id="")
        elif spec in ("float64", "float32"):
            values[name] = 0.5 * k if name == "vehicle_speed" else 0.0
        elif spec == "bool":
            values[name] = False
        else:
            values[name] = k if name == "step" else 0
    return cls(**values)


def _fields(store, msgtype: str):
    """(name, (kind, base type)) of each field of ``msgtype`` in the typestore."""
    _consts, fields = store.fielddefs[msgtype]
    out = []
    for name, desc in fields:
        kind, spec = desc[0], desc[1]
        base = spec[0] if isinstance(spec, tuple) else spec
        out.append((name, (kind, base)))
    return out


def test_layout_has_the_panels_of_figs_8_1_to_8_10_on_real_topics_and_fields():
    from hhbus_bringup.bag import TOPIC_TYPES, typestore

    store = typestore()
    layout = json.loads(LAYOUT.read_text())
    configs = layout["configById"]
    titles = " ".join(c.get("title", "") for c in configs.values())
    for fig in range(1, 11):
        assert re.search(rf"8\.{fig}\b", titles), f"no panel for fig 8.{fig}"
    panel_ids = set(re.findall(r'"([A-Za-z]+![A-Za-z0-9_]+)"', json.dumps(layout["layout"])))
    assert panel_ids == set(configs), "the mosaic and configById disagree"
    for panel, config in configs.items():
        for path in config.get("paths", []):
            topic, _, field = path["value"].rpartition(".")
            assert topic in TOPIC_TYPES, (panel, topic)
            names = [n for n, _ in _fields(store, TOPIC_TYPES[topic])]
            assert field in names, (panel, path["value"])
            assert path["timestampMethod"] == "headerStamp"  # the bag's log time: bag and live alike


@requires_ros
def test_a_lockstep_run_with_live_is_unchanged_and_streams(tmp_path):
    """``./hhbus run --live``: a client subscribed during the run decodes the states; the bag equals
    the in-process loop bit for bit (lockstep results do not change with --live)."""
    import threading

    from hhbus_bringup.bag import read_messages

    port = free_port()
    out = tmp_path / "run"
    result = {}

    def client():
        result["got"] = asyncio.run(subscribe_and_collect(port, {"/hhbus/plant/state"}, 25, 90.0))

    thread = threading.Thread(target=client, daemon=True)
    thread.start()
    r = hhbus_run(out, "--cycle", "sort1", "--duration", "2", "--live", "--live-port", str(port), timeout=200)
    assert r.returncode == 0, r.stderr[-2000:]
    thread.join(timeout=30)
    got = result.get("got", {}).get("/hhbus/plant/state", [])
    assert len(got) >= 20, f"the client decoded {len(got)} states"
    from hhbus_bringup.bag import typestore
    store = typestore()
    streamed = [store.deserialize_cdr(data, "hhbus_msgs/msg/PlantState") for _t, data, _c in got]
    # in step order; the contract's start-up resend may repeat state 0
    assert all(b.step >= a.step for a, b in zip(streamed, streamed[1:])) and len({m.step for m in streamed}) >= 20
    # the bag against the in-process loop (the lockstep contract), with --live on
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters
    cycle = truncate_cycle(load_cycle("sort1", dt=0.01), 2.0)
    ref = run_closed_loop(cycle, "fuzzy", load_parameters(), dt=0.01)
    states = {}
    for _topic, _ts, msg in read_messages(out / "bag", ["/hhbus/plant/state"]):
        states.setdefault(int(msg.step), msg)
    assert sorted(states) == list(range(len(ref.states)))
    for s in ref.states:
        m = states[s.step]
        assert (m.vehicle_speed, m.emotor_speed, m.pressure, m.energy_electric) == \
            (s.vehicle_speed, s.emotor_speed, s.pressure, s.energy_electric)
    by_step = {m.step: m for m in streamed}
    for k, m in by_step.items():
        assert m.vehicle_speed == states[k].vehicle_speed  # the stream carries the bag's bytes
