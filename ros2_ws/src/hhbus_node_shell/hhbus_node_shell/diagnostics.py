"""/diagnostics messages (diagnostic_msgs/DiagnosticArray) of the hhbus nodes.

Values are flat key/value pairs (issue 28, the ROS convention rqt_runtime_monitor and Foxglove
show as a table): one key per value, the unit in the key (``period_error_p99_ms``), never JSON
text. A nested value given to ``diagnostic_array`` is flattened by ``flat_values``: a mapping
``{"last_step": {"driver": 254}}`` becomes ``last_step.driver = 254``, a list
``{"missing": [a, b]}`` becomes ``missing.0 = a``, ``missing.1 = b`` (and ``missing.count = 2``).
"""
from __future__ import annotations

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR, "stale": DiagnosticStatus.STALE}


def diagnostic_array(stamp: Time, name: str, level: str, message: str, values: dict,
                     hardware_id: str = "hhbus") -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    st = DiagnosticStatus()
    st.level = LEVELS[level]
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=k, value=_kv(v)) for k, v in flat_values(values).items()]
    arr.status = [st]
    return arr


def flat_values(values: dict, prefix: str = "") -> dict[str, object]:
    """``values`` with every mapping and list (tuple, set) spread into keys of their own (see the
    module docstring); scalars stay as they are."""
    out: dict[str, object] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flat_values(value, f"{name}."))
        elif isinstance(value, (list, tuple, set, frozenset)):
            items = sorted(value) if isinstance(value, (set, frozenset)) else list(value)
            out[f"{name}.count"] = len(items)
            out.update(flat_values({str(i): v for i, v in enumerate(items)}, f"{name}."))
        else:
            out[name] = value
    return out


def _kv(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)
