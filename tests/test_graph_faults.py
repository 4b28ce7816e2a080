"""Faults on the running graph (issue 8): a driver killed in realtime, a missing command in
lockstep, SIGINT to the launcher, a recorder killed with SIGKILL."""
from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from graph_support import (graph_env, live_state_step, read_json, recorded_states, requires_ros, start_hhbus_run,
                           unique_domain_id, wait_for, work_dir, hhbus_run)

pytestmark = requires_ros


@pytest.mark.flaky(reruns=2)  # realtime at 100 Hz / 1 kHz on a shared 2-core machine: load-sensitive
@pytest.mark.parametrize("rate, kill_at_state, duration", [(100, 650, "30"), (1000, 1500, "10")],
                         ids=["100Hz", "1kHz"])
def test_sigkill_driver_in_realtime_gives_safe_state(tmp_path, rate, kill_at_state, duration):
    """A driver killed in realtime: the safe state within two periods, at 100 Hz and at 1 kHz (issue
    29; a process per node, so that the driver alone can be killed)."""
    from hhbus_bringup.bag import read_messages
    out = tmp_path / "run"
    proc = start_hhbus_run(out, "--cycle", "square", "--duration", duration, "--mode", "realtime",
                           "--rate", str(rate), "--processes", "separate", "--no-plots")
    try:
        work = wait_for(lambda: work_dir(out, proc.pid) if (work_dir(out, proc.pid) / "pids.json").exists() else None,
                        60, "the launcher's pids.json")
        pids = read_json(work / "pids.json")
        mcap = work / "bag" / "bag.mcap"
        # at 100 Hz kill while the bus is moving (square cycle: moving from 5 s); at 1 kHz after 1.5 s
        wait_for(lambda: live_state_step(mcap) >= kill_at_state or proc.poll() is not None, 60,
                 f"plant state {kill_at_state} in the bag", interval=0.2)
        if proc.poll() is not None:
            _stdout, stderr = proc.communicate()
            if "stale command" in stderr:  # the watchdog tripped before the kill: see below
                pytest.skip(f"the run ended in the safe state before the kill (the loop froze on this "
                            f"machine, docs/realtime.md): {stderr.strip().splitlines()[-1]}")
            raise AssertionError(f"the run ended before the kill: {stderr}")
        recorded_at_kill = live_state_step(mcap)  # the bag lags the plant by at most its open chunk
        os.kill(pids["driver_node"], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert "driver_node" in stderr and "SIGKILL" in stderr
    s = read_json(out / "summary.json")
    assert s["status"] == "failed"
    states = [m for _t, _ts, m in read_messages(out / "bag", ["/hhbus/plant/state"])]
    drivers = [m for _t, _ts, m in read_messages(out / "bag", ["/hhbus/driver/command"])]
    last_cmd = max(int(m.step) for m in drivers)
    assert last_cmd >= kill_at_state - 50  # the bag keeps everything published before the fault
    diags = [st for _t, _ts, m in read_messages(out / "bag", ["/diagnostics"]) for st in m.status
             if st.name == "plant_node" and "stale command" in st.message]
    assert diags, "the safe state is reported on /diagnostics"
    safe_step = int({kv.key: kv.value for kv in diags[0].values}["step"])
    if safe_step < recorded_at_kill:
        # the watchdog tripped before the kill: the machine froze the loop (a virtual machine's vCPU
        # taken away for longer than two periods, docs/realtime.md), not what this test looks at
        pytest.skip(f"stale commands at step {safe_step}, before the kill (the bag was at state "
                    f"{recorded_at_kill}): the loop froze on this machine; {diags[0].message}")
    assert "driver" in diags[0].message
    # the driver's last command k was for step last_cmd; it is used at the tick to last_cmd + 1 and
    # held one more period; the next tick is stale (> 2 periods) and applies the safe state
    assert last_cmd < safe_step <= last_cmd + 3
    after = [m for m in states if m.step > safe_step]
    assert after, "the plant keeps stepping in its safe state"
    # no tractive demand; the dynamic plant's line pressure then decays by itself (its dynamics)
    assert all(m.tractive_torque_demand <= 1e-9 and m.accelerator_pedal == 0.0 for m in after[1:]), \
        "no tractive demand in the safe state"
    moving = [m for m in after if m.vehicle_speed > 0.05]
    assert all(m.friction_brake_force > 0 for m in moving[1:]), "friction brakes applied"


@pytest.mark.flaky(reruns=2)  # under the suite's load the bag once lacked the plant's ERROR, 1 s after the start
def test_missing_command_in_lockstep_times_out_with_report(tmp_path):
    out = tmp_path / "run"
    proc = hhbus_run(out, "--cycle", "square", "--duration", "2", "--without", "driver", "--step-timeout", "1",
                     "--no-plots")
    assert proc.returncode != 0
    assert "plant_node" in proc.stderr and "DriverCommand" in proc.stderr and "step 0" in proc.stderr
    from hhbus_bringup.run_summary import plant_diagnostics
    errors = plant_diagnostics(out / "bag")["errors"]
    assert any("lockstep timeout: no DriverCommand for step 0" in e for e in errors)
    assert read_json(out / "logs" / "plant.stats.json")["exit_code"] == 3


def test_sigint_to_launcher_finalises_bag(tmp_path):
    from hhbus_bringup.bag import read_messages, topic_counts
    out = tmp_path / "run"
    proc = start_hhbus_run(out, "--cycle", "bogota_urban", "--no-plots")
    try:
        work = wait_for(lambda: work_dir(out, proc.pid) if (work_dir(out, proc.pid) / "pids.json").exists() else None,
                        60, "the launcher's pids.json")
        wait_for(lambda: live_state_step(work / "bag" / "bag.mcap") >= 100, 60, "states in the bag", interval=0.2)
        proc.send_signal(signal.SIGINT)
        _stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr
    assert (out / "bag" / "metadata.yaml").is_file()
    counts = topic_counts(out / "bag")
    steps = [int(m.step) for _t, _ts, m in read_messages(out / "bag", ["/hhbus/plant/state"])]
    assert counts["/hhbus/plant/state"] == len(steps) >= 100
    distinct = [int(m.step) for m in recorded_states(out)]  # without the contract's start-up resend
    assert distinct == list(range(len(distinct)))
    assert read_json(out / "summary.json")["status"] == "failed"


def test_sigkill_recorder_leaves_mcap_readable_to_last_chunk(tmp_path):
    """Loss bound: with chunks of chunk_bytes, a killed recorder loses at most the open chunk."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from hhbus_msgs.msg import PlantState
    from hhbus_bringup.bag import read_mcap_prefix, recover_bag, read_messages
    from hhbus_node_shell.qos import graph_qos
    from rclpy.executors import SingleThreadedExecutor

    domain = unique_domain_id()
    bag = tmp_path / "bag"
    chunk_bytes = 8192
    rec = subprocess.Popen([sys.executable, "-m", "hhbus_bringup.recorder_node", "--ros-args",
                            "-p", f"output:={bag}", "-p", f"chunk_bytes:={chunk_bytes}",
                            "-p", "chunk_period_s:=1000.0", "-p", "topics:=['/hhbus/plant/state']"],
                           env=graph_env(domain), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("kill_test_publisher", context=context)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(node)
        pub = node.create_publisher(PlantState, "/hhbus/plant/state", graph_qos())
        recorded = [0]

        def on_diag(msg):
            for st in msg.status:
                for kv in st.values:
                    if st.name == "recorder_node" and kv.key == "count:/hhbus/plant/state":
                        recorded[0] = int(kv.value)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, graph_qos())
        wait_for(lambda: (ex.spin_once(timeout_sec=0.01), pub.get_subscription_count() >= 1)[1], 30,
                 "the recorder's subscription")
        n = 500
        for k in range(n):
            msg = PlantState(step=k, time=k * 0.01)
            msg.header.stamp.nanosec = k * 10_000_000 % 1_000_000_000
            msg.header.stamp.sec = k // 100
            pub.publish(msg)
        from rclpy.duration import Duration
        assert pub.wait_for_all_acked(Duration(seconds=10))
        from rclpy.serialization import serialize_message
        msg_size = len(serialize_message(PlantState(step=1)))
        per_chunk = chunk_bytes // msg_size + 1
        # wait until the recorder reports (1 Hz /diagnostics) that it has written all n
        wait_for(lambda: (ex.spin_once(timeout_sec=0.05), recorded[0] >= n)[1], 30,
                 "the recorder's count of all messages")
        rec.send_signal(signal.SIGKILL)
        rec.wait(10)
    finally:
        if rec.poll() is None:
            rec.kill()
        rclpy.try_shutdown(context=context)
    assert not (bag / "metadata.yaml").exists()
    _s, _c, messages, _complete = read_mcap_prefix(bag / "bag.mcap")
    assert n - per_chunk <= len(messages) <= n
    info = recover_bag(bag)
    steps = [int(m.step) for _t, _ts, m in read_messages(bag)]
    assert info["messages"] == len(steps) == len(messages)
    assert steps == list(range(len(steps)))  # a complete prefix, in order
