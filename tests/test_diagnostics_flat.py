"""/diagnostics values are flat key/value pairs (issue 28): one key per value, no JSON text."""
from __future__ import annotations

import pytest

from graph_support import requires_ros

pytestmark = requires_ros


def test_nested_values_become_keys_of_their_own():
    from hhbus_node_shell.diagnostics import diagnostic_array, flat_values
    from builtin_interfaces.msg import Time

    values = {"step": 12, "period_error_p99_ms": 0.25, "stale": ["driver", "hst"],
              "last_step": {"driver": 10, "hst": 9}, "strangers": {"/hhbus/driver/command": ["/late (gid 01)"]},
              "missing": []}
    assert flat_values(values) == {
        "step": 12, "period_error_p99_ms": 0.25, "stale.count": 2, "stale.0": "driver", "stale.1": "hst",
        "last_step.driver": 10, "last_step.hst": 9,
        "strangers./hhbus/driver/command.count": 1, "strangers./hhbus/driver/command.0": "/late (gid 01)",
        "missing.count": 0}
    arr = diagnostic_array(Time(), "plant_node", "error", "m", values)
    pairs = {kv.key: kv.value for kv in arr.status[0].values}
    assert pairs["period_error_p99_ms"] == "0.25" and pairs["last_step.hst"] == "9"
    assert not any(v.startswith(("{", "[")) for v in pairs.values())


def test_a_run_diagnostics_hold_no_json(tmp_path):
    """Every /diagnostics value of a short lockstep run is a scalar: no JSON text anywhere."""
    from graph_support import hhbus_run
    from hhbus_bringup.bag import read_messages
    r = hhbus_run(tmp_path / "run", "--cycle", "sort1", "--duration", "5", "--no-plots")
    assert r.returncode == 0, r.stderr
    seen = 0
    for _t, _ts, msg in read_messages(tmp_path / "run" / "bag", ["/diagnostics"]):
        for st in msg.status:
            for kv in st.values:
                seen += 1
                assert not kv.value.lstrip().startswith(("{", "[")), (st.name, kv.key, kv.value)
    # a 5 s lockstep run lasts about a second of wall time: the nodes' 1 Hz diagnostics give a few
    # statuses (9 values once under load), never none
    assert seen > 0
