"""The realtime watchdog on DDS QoS events (issue 28): in realtime the topics between the nodes carry a
deadline and AUTOMATIC liveliness of `qos_deadline_periods` periods; a command topic that misses its
deadline (or loses its publisher's liveliness) puts the plant in its safe state, reported on
/diagnostics with the topic and the count. Lockstep keeps its QoS."""
from __future__ import annotations

import os
import signal
import time

import pytest

from graph_support import (live_state_step, read_json, requires_ros, start_hhbus_run, unique_domain_id, wait_for,
                           work_dir)

pytestmark = requires_ros


def test_watchdog_qos_offers_deadline_and_liveliness_and_lockstep_keeps_its_qos():
    from rclpy.duration import Duration
    from rclpy.qos import LivelinessPolicy

    from hhbus_node_shell.qos import LIVELINESS_MIN_LEASE_S, graph_qos, watchdog_qos
    assert watchdog_qos(0.01, 0.0) == graph_qos()  # lockstep, and a node started by hand: no deadline
    q = watchdog_qos(0.01, 3.0)
    assert q.deadline == Duration(nanoseconds=30_000_000)
    assert q.liveliness == LivelinessPolicy.AUTOMATIC
    assert q.liveliness_lease_duration == Duration(nanoseconds=30_000_000)
    # 1 kHz: the deadline stays 3 periods, the lease is floored (WLP traffic, hhbus_node_shell.qos)
    fast = watchdog_qos(0.001, 3.0)
    assert fast.deadline == Duration(nanoseconds=3_000_000)
    assert fast.liveliness_lease_duration == Duration(nanoseconds=int(LIVELINESS_MIN_LEASE_S * 1e9))


def test_the_launcher_sets_the_watchdog_in_realtime_only():
    from pathlib import Path

    from hhbus_bringup.graph_parameters import NODES, node_parameters
    from hhbus_bringup.launcher import RunConfig

    def params(**kw):
        cfg = RunConfig(**kw)
        return {n: next(iter(node_parameters(cfg, n, Path("/tmp/x"), set(NODES).difference(cfg.without)).values()))
                ["ros__parameters"] for n in NODES if n not in cfg.without}

    lockstep = params()
    assert all("qos_deadline_periods" not in p for p in lockstep.values())
    realtime = params(mode="realtime", qos_deadline_periods=4.0)
    assert {n: p.get("qos_deadline_periods") for n, p in realtime.items()} == {
        "recorder": None, "cycle": 4.0, "driver": 4.0, "hst_ctrl": 4.0, "plant": 4.0}
    # --without: the other side's nodes offer no deadline, so none is requested here either
    assert all("qos_deadline_periods" not in p for p in params(mode="realtime", without=("plant",)).values())


def test_a_stray_with_the_strays_qos_matches_a_realtime_reader():
    """The stray node (tests of the stranger gate) offers what any run requests: a realtime plant's
    command subscription matches it (a deadline requested and none offered would not match)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from hhbus_msgs.msg import DriverCommand
    from hhbus_node_shell.parameters import MAX_RATE_HZ
    from hhbus_node_shell.qos import graph_qos, watchdog_qos
    from hhbus_node_shell.qos_watch import QosWatch

    os.environ["ROS_DOMAIN_ID"] = str(unique_domain_id())
    rclpy.init()
    try:
        node = rclpy.create_node("qos_match_check")
        watch = QosWatch()
        sub = node.create_subscription(DriverCommand, "/hhbus/driver/command", lambda m: None,
                                       watchdog_qos(0.01, 3.0), event_callbacks=watch.subscription("/hhbus/driver/command"))
        stray = node.create_publisher(DriverCommand, "/hhbus/driver/command", watchdog_qos(1.0 / MAX_RATE_HZ, 1.0))
        plain = node.create_publisher(DriverCommand, "/hhbus/driver/command", graph_qos())
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not (sub.get_publisher_count() >= 1 and watch.incompatible):
            executor.spin_once(timeout_sec=0.05)
        assert sub.get_publisher_count() == 1  # the stray's; the plain one offers no deadline
        assert stray.get_subscription_count() == 1 and plain.get_subscription_count() == 0
        assert watch.incompatible.get("/hhbus/driver/command", 0) >= 1
        assert watch.values()["qos.incompatible_qos:/hhbus/driver/command"] >= 1
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


@pytest.mark.flaky(reruns=2)  # realtime on a loaded 2-core machine: a frozen loop may trip a watchdog first
def test_a_stopped_controller_misses_its_deadline_and_the_plant_holds_the_safe_state(tmp_path):
    """The controller's process is stopped (SIGSTOP: its publisher pauses, its participant stops
    asserting liveliness) while the bus drives. The step-count watchdog is set out of the way (50
    periods), the DDS one to 3 periods: the plant reports the missed deadline or the lost liveliness of
    /hhbus/hst/command on /diagnostics (ERROR, topic and count) within 3 periods + 3 (the event, the
    next tick, scheduling), and steps on in its safe state until it exits with status 4."""
    import psutil

    from hhbus_bringup.bag import read_messages
    out = tmp_path / "run"
    stop_at = 400  # square cycle: moving from 5 s ... the bag's first closed chunks hold state 400 at ~4.5 s
    proc = start_hhbus_run(out, "--cycle", "square", "--duration", "30", "--mode", "realtime", "--rate", "100",
                           "--processes", "separate", "--stale-periods", "50", "--qos-deadline-periods", "3",
                           "--no-plots")
    hst_pid = None
    try:
        work = wait_for(lambda: work_dir(out, proc.pid) if (work_dir(out, proc.pid) / "pids.json").exists() else None,
                        60, "the launcher's pids.json")
        pids = read_json(work / "pids.json")
        hst_pid = pids["hst_ctrl_node"]
        wait_for(lambda: live_state_step(work / "bag" / "bag.mcap") >= stop_at or proc.poll() is not None, 90,
                 f"plant state {stop_at} in the bag", interval=0.2)
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before the controller was stopped: {proc.communicate()[1]}")
        os.kill(hst_pid, signal.SIGSTOP)
        plant = psutil.Process(pids["plant_node"])
        wait_for(lambda: not plant.is_running() or plant.status() == psutil.STATUS_ZOMBIE, 60, "the plant's exit")
        os.kill(hst_pid, signal.SIGCONT)  # let it stop as the launcher asks
        _stdout, stderr = proc.communicate(timeout=120)
    finally:
        if hst_pid is not None:
            try:
                os.kill(hst_pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert "plant_node (exit status 4)" in stderr, stderr[-2000:]
    plant_errors = [st for _t, _ts, m in read_messages(out / "bag", ["/diagnostics"]) for st in m.status
                    if st.name == "plant_node" and st.level == 2]
    assert plant_errors, "the safe state is reported on /diagnostics"
    first = plant_errors[0]
    assert first.message.startswith(("deadline missed on /hhbus/hst/command", "liveliness lost on /hhbus/hst/command")), \
        first.message
    values = {kv.key: kv.value for kv in first.values}
    assert values["qos.topic"] == "/hhbus/hst/command" and values["safe_state"] == "True"
    assert int(values["qos.deadline_missed"]) + int(values["qos.liveliness_lost"]) >= 1
    assert float(values["qos.deadline_ms"]) == pytest.approx(30.0)
    safe_step, last_hst = int(values["step"]), int(values["last_step"])
    hst = [int(m.step) for _t, _ts, m in read_messages(out / "bag", ["/hhbus/hst/command"])]
    assert max(hst) == last_hst  # the last command the controller sent before it was stopped
    assert last_hst >= stop_at - 50
    # within the deadline (3 periods) + the event's delivery and the next tick; far before the 50-period one
    assert last_hst < safe_step <= last_hst + 6, (last_hst, safe_step)
    states = [m for _t, _ts, m in read_messages(out / "bag", ["/hhbus/plant/state"])]
    after = [m for m in states if m.step > safe_step + 1]
    assert len(after) >= 50, "the plant steps on in its safe state (fault_exit_after_s: 1 s)"
    assert all(m.accelerator_pedal == 0.0 and m.tractive_torque_demand <= 1e-9 for m in after)
    moving = [m for m in after if m.vehicle_speed > 0.05]
    assert all(m.friction_brake_force > 0 for m in moving), "friction brakes applied"
    # the periodic report says it too, with the counts
    latest = [st for _t, _ts, m in read_messages(out / "bag", ["/diagnostics"]) for st in m.status
              if st.name == "plant_node" and st.message.startswith("safe state: ")]
    assert latest and any("qos.deadline_missed:/hhbus/hst/command" in {kv.key for kv in st.values} for st in latest)
    s = read_json(out / "summary.json")
    assert s["status"] == "failed"
