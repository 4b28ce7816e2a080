"""The node graph in lockstep: bag topics and counts, decodable messages, summary vs bag, and the
recorded plant states equal to the in-process loop's exactly (issue 6)."""
from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest

from graph_support import assert_states_equal, hhbus_run, read_json, recorded_states, requires_ros, sent_counts

pytestmark = requires_ros

CYCLE, DURATION, RATE = "square", 8.0, 100.0
TOPICS = {"/hhbus/cycle/reference", "/hhbus/plant/state", "/hhbus/driver/command",
          "/hhbus/hst/command", "/clock", "/diagnostics"}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("lockstep") / "run"
    proc = hhbus_run(out, "--cycle", CYCLE, "--duration", str(DURATION), "--strategy", "fuzzy",
                     "--rate", str(RATE))
    assert proc.returncode == 0, proc.stderr + proc.stdout
    return out


def test_outputs_and_topics(run_dir):
    from hhbus_bringup.bag import topic_counts
    for name in ("summary.json", "bag/metadata.yaml", "report_speed.png", "report_emotor_speed.png",
                 "report_displacement.png", "report_power.png", "report_pressure_efficiency.png",
                 "logs/graph.log", "params/plant.yaml"):  # lockstep default: the nodes composed in one process
        assert (run_dir / name).is_file(), name
    assert read_json(run_dir / "summary.json")["processes"] == "composed"
    assert set(topic_counts(run_dir / "bag")) == TOPICS
    assert not list(run_dir.parent.glob(".run.tmp-*")), "temporary directory left behind"


def test_counts_per_topic_match_duration_and_publishers(run_dir):
    from hhbus_bringup.bag import topic_counts
    counts = topic_counts(run_dir / "bag")
    n = int(math.floor(DURATION * RATE + 1e-9)) + 1  # references 0..N-1
    # a start slower than 1 s may add a republished state 0 (+ /clock) and references
    # (docs/plant_contract.md); commands are answered once per step
    assert n <= counts["/hhbus/cycle/reference"] <= n + 2
    assert counts["/hhbus/driver/command"] == n
    assert n + 1 <= counts["/hhbus/plant/state"] <= n + 3  # states 0..N
    assert counts["/clock"] == counts["/hhbus/plant/state"]
    assert len(recorded_states(run_dir)) == n + 1
    assert counts["/hhbus/hst/command"] == n + 1  # the controller answers the final state too
    # every message any node published is in the bag (publishers count what they sent)
    assert counts == sent_counts(run_dir)


def test_messages_decode_in_order(run_dir):
    from hhbus_bringup.bag import read_messages
    steps = {t: [] for t in TOPICS}
    for topic, ts, msg in read_messages(run_dir / "bag"):
        if topic != "/diagnostics" and topic != "/clock":
            steps[topic].append(int(msg.step))
            assert ts == int(msg.step) * 10_000_000  # log time = header stamp = k * dt
    for topic in ("/hhbus/plant/state", "/hhbus/cycle/reference", "/hhbus/driver/command"):
        # a start-up resend (the contract's, under load) repeats a step; nothing is skipped or reordered
        distinct = [k for i, k in enumerate(steps[topic]) if i == 0 or k != steps[topic][i - 1]]
        assert distinct == list(range(len(distinct)))


def test_summary_matches_bag(run_dir):
    from hhbus_bringup.bag import topic_counts
    s = read_json(run_dir / "summary.json")
    for key in ("cycle", "strategy", "mode", "rate_hz", "duration_s", "distance_km", "energy_electric_kwh",
                "energy_wheel_kwh", "kwh_per_km", "speed_error_pct", "em_speed_error_pct",
                "max_pressure_bar", "limit_violations", "messages_recorded", "real_time_factor"):
        assert key in s, key
    assert (s["cycle"], s["strategy"], s["mode"], s["rate_hz"]) == (CYCLE, "fuzzy", "lockstep", RATE)
    states = recorded_states(run_dir)
    last = states[-1]
    assert s["messages_recorded"] == sum(topic_counts(run_dir / "bag").values())
    assert s["distance_km"] == pytest.approx(last.distance / 1e3, rel=1e-12)
    assert s["energy_electric_kwh"] == pytest.approx(last.energy_electric / 3.6e6, rel=1e-12)
    assert s["max_pressure_bar"] == pytest.approx(max(m.pressure for m in states) / 1e5, rel=1e-12)
    assert s["duration_s"] == pytest.approx(DURATION, abs=0.02)
    assert s["distance_km"] > 0 and s["real_time_factor"] > 0
    assert s["speed_error_pct"] is not None and s["speed_error_pct"] >= 0


def test_recorded_states_equal_inprocess_loop(run_dir):
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    cycle = truncate_cycle(load_cycle(CYCLE, dt=1.0 / RATE), DURATION)
    result = run_closed_loop(cycle, "fuzzy", load_parameters(), dt=1.0 / RATE)
    assert_states_equal(recorded_states(run_dir), result.states)


def test_mcap_library_reads_bag_with_embedded_definitions(run_dir):
    """The bag is plain MCAP (ros2 profile): the mcap library reads its summary, schemas and
    messages without rosbags; the schemas carry the full .msg definitions (Foxglove decodes with them)."""
    from mcap.reader import make_reader

    from hhbus_bringup.bag import topic_counts, typestore
    mcap_file = next((run_dir / "bag").glob("*.mcap"))
    with open(mcap_file, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2"
        schemas = {s.name: s for s in summary.schemas.values()}
        assert schemas["hhbus_msgs/msg/PlantState"].encoding == "ros2msg"
        assert b"float64 vehicle_speed" in schemas["hhbus_msgs/msg/PlantState"].data
        assert b"MSG: std_msgs/Header" in schemas["hhbus_msgs/msg/PlantState"].data
        per_topic = {}
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            per_topic[ch.topic] = summary.statistics.channel_message_counts[ch.id]
        assert per_topic == topic_counts(run_dir / "bag")
        store = typestore()
        n = resent = 0
        previous = None
        for schema, channel, message in reader.iter_messages(topics=["/hhbus/plant/state"]):
            msg = store.deserialize_cdr(message.data, schema.name)
            if previous is not None and message.data == previous:  # a start-up resend: the same bytes
                resent += 1
                continue
            previous = message.data
            assert msg.step == n
            n += 1
        assert n + resent == per_topic["/hhbus/plant/state"]


def test_without_plant_drives_the_plant_found_on_the_graph(tmp_path):
    """--without plant --domain N: the controllers run against a plant started elsewhere on domain N."""
    import subprocess
    import sys

    from graph_support import graph_env, shared_domain_id
    from hhbus_bringup.bag import topic_counts
    domain = shared_domain_id()
    params = tmp_path / "bench_plant.yaml"
    params.write_text("plant_node:\n  ros__parameters:\n    mode: lockstep\n    rate_hz: 100.0\n"
                      "    expected_subscribers:\n      state: 5\n      clock: 1\n")
    plant = subprocess.Popen([sys.executable, "-m", "hhbus_plant.plant_node", "--ros-args", "--params-file",
                              str(params)], env=graph_env(domain), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    try:
        proc = hhbus_run(tmp_path / "run", "--cycle", "square", "--duration", "3", "--without", "plant",
                         "--domain", str(domain), "--no-plots", domain_id=domain)
        assert proc.returncode == 0, proc.stderr
        assert plant.wait(30) == 0
    finally:
        if plant.poll() is None:
            plant.kill()
    counts = topic_counts(tmp_path / "run" / "bag")
    # 302 states, and perhaps state 0 again if the start took over a second (the contract's resend)
    assert 302 <= counts["/hhbus/plant/state"] <= 305 and counts["/hhbus/driver/command"] == 301
    assert not (tmp_path / "run" / "logs" / "plant.log").exists()


def test_separate_processes_equal_composed(run_dir, tmp_path):
    """The same graph with a process per node (--processes separate) records the same states, bit for
    bit, as the composed default (and so as the in-process loop)."""
    out = tmp_path / "separate"
    proc = hhbus_run(out, "--cycle", CYCLE, "--duration", "3", "--strategy", "fuzzy", "--rate", str(RATE),
                     "--processes", "separate", "--no-plots")
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert read_json(out / "summary.json")["processes"] == "separate"
    assert (out / "logs" / "plant.log").is_file()
    separate = recorded_states(out)
    composed = recorded_states(run_dir)[:len(separate)]
    assert len(separate) == int(3 * RATE) + 2
    names = [f.name for f in fields(type(separate[0]))]
    for a, b in zip(separate, composed):
        va = np.array([float(getattr(a, n)) for n in names if isinstance(getattr(a, n), (int, float))])
        vb = np.array([float(getattr(b, n)) for n in names if isinstance(getattr(b, n), (int, float))])
        assert ((va == vb) | (np.isnan(va) & np.isnan(vb))).all(), a.step


def test_quasi_static_plant_graph_equals_inprocess_loop(tmp_path):
    """The thesis' algebraic plant (--plant-model quasi_static) with regeneration: the lockstep graph
    records the in-process loop's states bit for bit, as on the dynamic plant."""
    from hhbus_analysis.compare import with_plant_model
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_common.signals import VALVE_MODE_REGENERATION
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    out, duration = tmp_path / "qs", 24.0  # sort1: launch, cruise, brake to rest
    proc = hhbus_run(out, "--cycle", "sort1", "--duration", str(duration), "--strategy", "fuzzy", "--regeneration",
                     "--plant-model", "quasi_static", "--rate", str(RATE), "--no-plots")
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert read_json(out / "summary.json")["plant_model"] == "quasi_static"
    params = with_plant_model(load_parameters(), "quasi_static")
    dt = 1.0 / RATE
    cycle = truncate_cycle(load_cycle("sort1", dt=dt), duration)
    result = run_closed_loop(cycle, "fuzzy", params, dt=dt,
                             strategy=make_strategy("fuzzy", params, dt, regeneration=True))
    assert_states_equal(recorded_states(out), result.states)
    assert any(s.valve_mode == VALVE_MODE_REGENERATION for s in result.states)  # the braking regenerated
