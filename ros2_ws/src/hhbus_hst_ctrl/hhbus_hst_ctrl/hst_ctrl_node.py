"""hst_ctrl_node: the displacement controller (any strategy of hhbus_hst_ctrl.registry) on the graph.

Thin shell over ``hhbus_hst_ctrl.strategies.make_strategy``: on PlantState k it publishes
``HstCommand k = strategy.command(state_k)``, stamped with the state's stamp. Messages go in and
out as CDR bytes through ``hhbus_node_shell.cdr.SampleCodec`` (a raw subscription).

Parameter ``strategy``: a built-in, an ``hhbus.strategies`` plugin or ``/abs/path/file.py:Class``. A
plugin that breaks docs/strategy_contract.md (raises, NaN, out of range, too slow) ends the node
with exit status 2 and an error naming it, after publishing the safe command of that step
(`GuardedStrategy.safe_command`: displacements held, valves in DRIVE, inverter off); the launcher then
stops the run and closes the bag.
"""
from __future__ import annotations

from hhbus_msgs.msg import HstCommand, PlantState

from hhbus_node_shell.cdr import SampleCodec, cdr_stamp_ns, cdr_step
from hhbus_common.process_exit import exit_process
from hhbus_node_shell.graph_node import GraphNode, declare, expected_counts, run_node
from hhbus_node_shell.topics import TOPIC_HST, TOPIC_STATE
from hhbus_common.data_directory import DataDirectory
from hhbus_common.plugins import PluginError
from hhbus_common.signals import HstCommandSample, PlantStateSample
from hhbus_hst_ctrl.contract import StrategyContractError
from hhbus_hst_ctrl.registry import find_strategy
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.params import load_parameters


class HstCtrlNode(GraphNode):
    def __init__(self):
        super().__init__("hst_ctrl_node")
        self.rate_hz = self.declare_rate()
        self.strategy_name = str(declare(self, "strategy", "fuzzy"))
        try:
            find_strategy(self.strategy_name)
        except PluginError as exc:
            raise ValueError(f"parameter 'strategy': {exc}") from None
        self.regeneration = bool(declare(self, "regeneration", False))
        self.coast_policy = str(declare(self, "coast_policy", ""))  # "" = the strategy's own (hhbus_hst_ctrl.strategies)
        self.maps_dir = str(declare(self, "maps_dir", ""))  # "" = the repository's maps/
        self.subs = expected_counts(self, "expected_subscribers", {"hst": 0})
        self.strategy = None  # built at configure
        self._state = SampleCodec(PlantState, PlantStateSample)
        self._command = SampleCodec(HstCommand, HstCommandSample)
        self.last_answered = -1

    def configure_node(self) -> None:
        """configure: the strategy (its map and fuzzy system; a plugin that fails to construct fails the
        transition, naming it) and the node's endpoints."""
        data = DataDirectory.resolve(self.maps_dir)
        self.strategy = make_strategy(self.strategy_name, load_parameters(data), 1.0 / self.rate_hz, data=data,
                                      regeneration=self.regeneration, coast_policy=self.coast_policy or None)
        self.warm_up_core(self.strategy)  # its kernels now, not in the first answer
        self.pub = self.gate.add_publisher(self.graph_publisher(HstCommand, TOPIC_HST), self.subs["hst"])
        self.graph_subscription(PlantState, TOPIC_STATE, self._on_state)

    def _on_state(self, data: bytes):
        k = cdr_step(data)
        if k <= self.last_answered or self.done.done():
            return  # a duplicate (e.g. a replayed bag looping): answer each step once; or the node has ended
        stamp_ns = cdr_stamp_ns(data)
        state = self._state.decode(data)
        try:
            cmd = self.strategy.command(state)
        except StrategyContractError as exc:  # a plugin broke its contract: the safe state, then the end
            self.gate.publish(self.pub, self._command.encode(self.strategy.safe_command(state), stamp_ns))
            self.publish_diagnostic("error", str(exc), {"step": k})
            self.finish(2, str(exc))
            return
        self.gate.publish(self.pub, self._command.encode(cmd, stamp_ns))
        self.last_answered = k
        self.last_input_stamp_ns = stamp_ns


def main(args=None) -> int:
    return run_node(HstCtrlNode, args)


if __name__ == "__main__":
    exit_process(main())
