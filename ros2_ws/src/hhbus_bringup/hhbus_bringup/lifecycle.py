"""The launcher drives its nodes' lifecycle (issue 28, docs/ros_conventions.md#lifecycle-managed-nodes):
*configure* every node, then *activate* them (the plant last), over each node's
``/<node>/change_state`` service (lifecycle_msgs/srv/ChangeState: what ``ros2 lifecycle set <node>
configure`` calls), from the launcher's own node (the probe).

A node started with ``lifecycle_managed`` waits for these calls: its gate stays shut until it is
active. A transition the node refuses (``success: false``: its ``configure_node`` raised, e.g. a
strategy plugin that fails to construct) is a ``LifecycleError`` naming the node and the reason it
logged; a node whose service does not answer within the timeout is one too. A node process that
ends meanwhile is left to the launcher's supervision, which names it and its exit as for any node.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState

from hhbus_common.errors import HhbusError

#: the transitions the launcher drives, in order: (id, verb, the state it leads to)
BRING_UP = ((Transition.TRANSITION_CONFIGURE, "configure", "inactive"),
            (Transition.TRANSITION_ACTIVATE, "activate", "active"))
LEAD = "plant_node"  # activated last, once every other node is active
#: s a node may take to answer a transition once asked: configure builds its core (maps, fuzzy systems,
#: the numba kernels, which compile when their cache is stale: a minute and more on a loaded 2-core machine)
ANSWER_TIMEOUT_S = 300.0


class LifecycleError(HhbusError):
    """A node refused a lifecycle transition the launcher asked for, or did not answer."""


def logged_reason(logs: Path, node: str, verb: str) -> str:
    """The reason ``node`` logged for a failed ``verb`` (GraphNode: ``configure failed: ...``), from the
    run's logs (a node's own log, or the composed graph's)."""
    marker = f"[{node}]: {verb} failed: "
    for log in sorted(Path(logs).glob("*.log")):
        try:
            lines = log.read_text(errors="replace").splitlines()
        except OSError:
            continue
        found = [line.split(marker, 1)[1] for line in lines if marker in line]
        if found:
            return found[-1]
    return "(no reason in its log)"


def bring_up(node, spin: Callable[[float], None], names: list[str], timeout_s: float, logs: Path,
             stop: Callable[[], bool]) -> dict[str, dict[str, float]] | None:
    """configure, then activate, every node of ``names`` (the lead last) over its change_state service;
    ``node`` is the launcher's rclpy node, ``spin`` spins its executor. Returns {node: {transition:
    seconds since the call began}}, or None when ``stop()`` said a node process ended or a signal came
    (the launcher's supervision reports that). Raises LifecycleError on a refusal or a timeout."""
    clients = {name: node.create_client(ChangeState, f"/{name}/change_state") for name in names}
    t0 = time.monotonic()
    timings: dict[str, dict[str, float]] = {name: {} for name in names}
    try:
        for transition, verb, _state in BRING_UP:
            waves = [[n for n in names if n != LEAD], [n for n in names if n == LEAD]] if verb == "activate" else [names]
            for wave in waves:
                if not _transition(clients, wave, transition, verb, spin, timeout_s, logs, stop, timings, t0):
                    return None
    finally:
        for client in clients.values():
            node.destroy_client(client)
    return timings


def _transition(clients, wave, transition, verb, spin, timeout_s, logs, stop, timings, t0) -> bool:
    """One transition of every node of ``wave``: asked as soon as its service is there (within
    ``timeout_s``), answered within ANSWER_TIMEOUT_S of the asking."""
    pending: dict = {}
    asked: dict[str, float] = {}
    started = time.monotonic()
    while any(verb not in timings[n] for n in wave):
        spin(0.02)
        if stop():
            return False
        now = time.monotonic()
        for name in wave:
            if name not in pending and clients[name].service_is_ready():
                request = ChangeState.Request()
                request.transition.id = transition
                pending[name], asked[name] = clients[name].call_async(request), now
        for name, future in pending.items():
            if verb in timings[name] or not future.done():
                continue
            if not future.result().success:
                raise LifecycleError(f"node {name} failed to {verb}: {logged_reason(logs, name, verb)} "
                                     "(nothing was recorded)")
            timings[name][verb] = time.monotonic() - t0
        absent = [n for n in wave if n not in pending]
        if absent and now - started > timeout_s:
            raise LifecycleError(f"node {', '.join(absent)}: no lifecycle service /{absent[0]}/change_state within "
                                 f"{timeout_s:g} s (not a managed node? `./hhbus run --lifecycle self` lets the "
                                 "nodes move themselves)")
        silent = [n for n in pending if verb not in timings[n] and now - asked[n] > ANSWER_TIMEOUT_S]
        if silent:
            raise LifecycleError(f"node {', '.join(silent)}: no answer to {verb} within {ANSWER_TIMEOUT_S:g} s "
                                 "of the request")
    return True
