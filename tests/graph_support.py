"""Helpers of the ROS graph tests (tests/test_graph_*.py): domain ids, running ./hhbus run, bags."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def ros_available() -> bool:
    try:
        import rclpy  # noqa: F401
        import hhbus_msgs.msg  # noqa: F401
    except Exception:  # noqa: BLE001
        return False
    return True


requires_ros = pytest.mark.skipif(not ros_available(), reason="needs the ROS environment (tools/env.sh)")


_leases: list = []  # held for the test process's life: the kernel frees them when it ends


def unique_domain_id() -> int:
    """A ROS domain of this test's own, leased like a run's (hhbus_bringup.domains), so tests started
    by hand or in parallel with runs never cross-talk. Freed when the test process ends."""
    from hhbus_bringup.domains import lease_domain
    lease = lease_domain()
    _leases.append(lease)
    return lease.domain_id


def shared_domain_id() -> int:
    """A leased domain turned shared, for a test that plants its own nodes (a bench plant, a stray
    node) there and then joins it with ``./hhbus run --domain N`` (isolated runs never pick it)."""
    from hhbus_bringup.domains import lease_domain
    lease = lease_domain().share()
    _leases.append(lease)
    return lease.domain_id


def graph_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def hhbus_run(out: Path, *args: str, domain_id: int | None = None, timeout: float = 240.0):
    """./hhbus run ... --out OUT as a subprocess; returns the CompletedProcess."""
    domain_id = domain_id or unique_domain_id()
    argv = [sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), "--quiet", *args]
    return subprocess.run(argv, env=graph_env(domain_id), capture_output=True, text=True, timeout=timeout)


def start_hhbus_run(out: Path, *args: str, domain_id: int | None = None) -> subprocess.Popen:
    domain_id = domain_id or unique_domain_id()
    argv = [sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), "--quiet", *args]
    return subprocess.Popen(argv, env=graph_env(domain_id), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def launch_run_config(config: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    """`hhbus_bringup.launcher.launch(RunConfig(<config>))` in a fresh Python on a domain of its own
    (what the CLI cannot reach, e.g. node_params); stdout: the run's code, then its message."""
    script = ("from hhbus_bringup.launcher import RunConfig, launch\n"
              f"r = launch(RunConfig({config}))\n"
              "print(r.code)\nprint(r.message)\n")
    return subprocess.run([sys.executable, "-c", script], env=graph_env(unique_domain_id()), capture_output=True,
                          text=True, timeout=timeout)


def work_dir(out: Path, launcher_pid: int) -> Path:
    return out.with_name(f".{out.name}.tmp-{launcher_pid}")


def wait_for(predicate, timeout: float, what: str, interval: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def read_json(path: Path):
    return json.loads(Path(path).read_text())


def live_state_step(mcap: Path) -> int:
    """Highest plant step in the complete chunks of a bag being written (-1 if none)."""
    from hhbus_bringup.bag import read_mcap_prefix, typestore
    if not mcap.exists():
        return -1
    schemas, channels, messages, _ = read_mcap_prefix(mcap)
    state_ids = {cid for cid, ch in channels.items() if ch.topic == "/hhbus/plant/state"}
    store = typestore()
    best = -1
    for m in messages:
        if m.channel_id in state_ids:
            best = max(best, int(store.deserialize_cdr(m.data, "hhbus_msgs/msg/PlantState").step))
    return best


def sent_counts(run_dir: Path) -> dict[str, int]:
    """Messages every node counted as sent, summed per topic (from logs/*.stats.json)."""
    total: dict[str, int] = {}
    for f in sorted((Path(run_dir) / "logs").glob("*.stats.json")):
        for topic, n in read_json(f)["sent"].items():
            total[topic] = total.get(topic, 0) + n
    return total


def recorded_states(run_dir: Path) -> list:
    """The plant states a run's bag recorded, one per step (a state republished while the plant
    waited for its commands, docs/plant_contract.md, is the same message again and is dropped)."""
    from hhbus_bringup.bag import read_messages
    states = []
    for _t, _ts, m in read_messages(run_dir / "bag", ["/hhbus/plant/state"]):
        if not states or m.step != states[-1].step:
            states.append(m)
    return states


def assert_states_equal(recorded, samples) -> None:
    """Every field of every recorded PlantState equals the in-process sample's (NaN equals NaN)."""
    from dataclasses import fields

    import numpy as np

    from hhbus_common.signals import PlantStateSample
    assert len(recorded) == len(samples)
    names = [f.name for f in fields(PlantStateSample)]
    for msg, sample in zip(recorded, samples):
        a = np.array([float(getattr(msg, n)) for n in names])
        b = np.array([float(getattr(sample, n)) for n in names])
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        assert same.all(), (sample.step, [n for n, ok in zip(names, same) if not ok])
