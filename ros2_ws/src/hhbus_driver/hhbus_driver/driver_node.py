"""driver_node: the (fuzzy) driver on the graph.

Thin shell over ``hhbus_driver.driver.make_driver``: when CycleReference k and PlantState k have
both arrived (matched by ``step``, in either order) it publishes
``DriverCommand k = driver.command(reference_k, state_k)``, stamped with the state's stamp.
Parameter ``driver_variant`` (``ours`` | ``thesis``, default ``ours``) is make_driver's ``variant``:
``thesis`` is the thesis' driver (fig 7.11 rules alone, the error of eq. 7.1, no look-ahead); any
other value stops the node at start with exit status 2.
"""
from __future__ import annotations

from hhbus_msgs.msg import CycleReference, DriverCommand, PlantState

from hhbus_node_shell.conversions import msg_to_sample, sample_to_msg
from hhbus_node_shell.graph_node import GraphNode, declare, expected_counts, run_node
from hhbus_node_shell.qos import graph_qos
from hhbus_node_shell.topics import TOPIC_DRIVER, TOPIC_REFERENCE, TOPIC_STATE
from hhbus_common.signals import CycleReferenceSample, PlantStateSample


class DriverNode(GraphNode):
    def __init__(self):
        super().__init__("driver_node")
        from hhbus_common.data_directory import DataDirectory
        from hhbus_common.errors import ParameterError
        from hhbus_driver.driver import DRIVER_VARIANTS, make_driver
        from hhbus_plant.params import load_parameters

        self.rate_hz = self.declare_rate()
        data = DataDirectory.resolve(str(declare(self, "maps_dir", "")))  # "" = the repository's maps/
        variant = str(declare(self, "driver_variant", "ours"))
        if variant not in DRIVER_VARIANTS:
            raise ParameterError(f"parameter 'driver_variant': {variant!r} is not one of {', '.join(DRIVER_VARIANTS)}")
        subs = expected_counts(self, "expected_subscribers", {"driver": 0})
        self.driver = make_driver(load_parameters(data), 1.0 / self.rate_hz, data=data, variant=variant)
        qos = graph_qos()
        self.pub = self.gate.add_publisher(self.create_publisher(DriverCommand, TOPIC_DRIVER, qos),
                                           subs["driver"])
        self.create_subscription(CycleReference, TOPIC_REFERENCE, self._on_reference, qos)
        self.create_subscription(PlantState, TOPIC_STATE, self._on_state, qos)
        self.refs: dict[int, CycleReference] = {}
        self.states: dict[int, PlantState] = {}
        self.last_answered = -1
        self._msg = DriverCommand()

    def _on_reference(self, msg: CycleReference):
        if msg.step > self.last_answered:
            self.refs[msg.step] = msg
            self._answer(msg.step)

    def _on_state(self, msg: PlantState):
        if msg.step > self.last_answered:
            self.states[msg.step] = msg
            self._answer(msg.step)

    def _answer(self, k: int):
        if k not in self.refs or k not in self.states:
            return
        ref = self.refs.pop(k)
        state = self.states.pop(k)
        cmd = self.driver.command(msg_to_sample(ref, CycleReferenceSample),
                                  msg_to_sample(state, PlantStateSample))
        self.gate.publish(self.pub, sample_to_msg(cmd, self._msg, state.header.stamp))
        self.last_answered = k
        self.last_input_stamp = state.header.stamp
        for buf in (self.refs, self.states):
            for old in [s for s in buf if s <= k]:
                del buf[old]


def main(args=None) -> int:
    return run_node(DriverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
