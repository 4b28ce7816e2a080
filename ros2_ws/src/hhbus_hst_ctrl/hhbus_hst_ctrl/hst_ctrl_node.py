"""hst_ctrl_node: the displacement controller (strategy fixed | ideal | fuzzy | pi) on the graph.

Thin shell over ``hhbus_hst_ctrl.strategies.make_strategy``: on PlantState k it publishes
``HstCommand k = strategy.command(state_k)``, stamped with the state's stamp. Messages go in and
out as CDR bytes through ``hhbus_node_shell.cdr.SampleCodec`` (a raw subscription).
"""
from __future__ import annotations

from hhbus_msgs.msg import HstCommand, PlantState

from hhbus_node_shell.cdr import SampleCodec, cdr_stamp_ns, cdr_step
from hhbus_node_shell.graph_node import GraphNode, declare, expected_counts, run_node
from hhbus_node_shell.qos import graph_qos
from hhbus_node_shell.topics import TOPIC_HST, TOPIC_STATE
from hhbus_common.signals import HstCommandSample, PlantStateSample


class HstCtrlNode(GraphNode):
    def __init__(self):
        super().__init__("hst_ctrl_node")
        from hhbus_common.data_directory import DataDirectory
        from hhbus_hst_ctrl.strategies import STRATEGIES, make_strategy
        from hhbus_plant.params import load_parameters

        self.rate_hz = self.declare_rate()
        self.strategy_name = str(declare(self, "strategy", "fuzzy"))
        if self.strategy_name not in STRATEGIES:
            raise ValueError(f"parameter 'strategy': {self.strategy_name!r} is not one of {', '.join(STRATEGIES)}")
        regeneration = bool(declare(self, "regeneration", False))
        coast_policy = str(declare(self, "coast_policy", ""))  # "" = the strategy's own (hhbus_hst_ctrl.strategies)
        data = DataDirectory.resolve(str(declare(self, "maps_dir", "")))  # "" = the repository's maps/
        subs = expected_counts(self, "expected_subscribers", {"hst": 0})
        self.strategy = make_strategy(self.strategy_name, load_parameters(data), 1.0 / self.rate_hz,
                                      data=data, regeneration=regeneration, coast_policy=coast_policy or None)
        qos = graph_qos()
        self.pub = self.gate.add_publisher(self.create_publisher(HstCommand, TOPIC_HST, qos), subs["hst"])
        self.create_subscription(PlantState, TOPIC_STATE, self._on_state, qos, raw=True)
        self._state = SampleCodec(PlantState, PlantStateSample)
        self._command = SampleCodec(HstCommand, HstCommandSample)
        self.last_answered = -1

    def _on_state(self, data: bytes):
        k = cdr_step(data)
        if k <= self.last_answered:
            return  # a duplicate (e.g. a replayed bag looping): answer each step once
        stamp_ns = cdr_stamp_ns(data)
        cmd = self.strategy.command(self._state.decode(data))
        self.gate.publish(self.pub, self._command.encode(cmd, stamp_ns))
        self.last_answered = k
        self.last_input_stamp_ns = stamp_ns


def main(args=None) -> int:
    return run_node(HstCtrlNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
