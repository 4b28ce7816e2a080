"""driver_node: the (fuzzy) driver on the graph.

Thin shell over ``hhbus_driver.driver.make_driver``: when CycleReference k and PlantState k have
both arrived (matched by ``step``, in either order) it publishes
``DriverCommand k = driver.command(reference_k, state_k)``, stamped with the state's stamp. Messages
go in and out as CDR bytes through ``hhbus_node_shell.cdr.SampleCodec`` (raw subscriptions).
Parameter ``driver_variant`` (``ours`` | ``thesis``, default ``ours``, or a driver plugin:
hhbus_driver.registry) is make_driver's ``variant``: ``thesis`` is the thesis' driver (fig 7.11
rules alone, the error of eq. 7.1, no look-ahead); an unknown one stops the node at start with exit
status 2.
"""
from __future__ import annotations

from hhbus_msgs.msg import CycleReference, DriverCommand, PlantState

from hhbus_node_shell.cdr import SampleCodec, cdr_stamp_ns, cdr_step
from hhbus_common.process_exit import exit_process
from hhbus_node_shell.graph_node import GraphNode, declare, expected_counts, run_node
from hhbus_node_shell.topics import TOPIC_DRIVER, TOPIC_REFERENCE, TOPIC_STATE
from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import ParameterError
from hhbus_common.plugins import PluginError
from hhbus_common.signals import CycleReferenceSample, DriverCommandSample, PlantStateSample
from hhbus_driver.registry import make_named_driver
from hhbus_plant.params import load_parameters


class DriverNode(GraphNode):
    def __init__(self):
        super().__init__("driver_node")
        self.rate_hz = self.declare_rate()
        self.maps_dir = str(declare(self, "maps_dir", ""))  # "" = the repository's maps/
        self.variant = str(declare(self, "driver_variant", "ours"))
        self.subs = expected_counts(self, "expected_subscribers", {"driver": 0})
        self.driver = None  # built at configure
        self._reference = SampleCodec(CycleReference, CycleReferenceSample)
        self._state = SampleCodec(PlantState, PlantStateSample)
        self._command = SampleCodec(DriverCommand, DriverCommandSample)
        self.refs: dict[int, CycleReferenceSample] = {}
        self.states: dict[int, bytes] = {}  # PlantState k as received (decoded when answered)
        self.last_answered = -1

    def configure_node(self) -> None:
        """configure: the driver (a built-in: make_driver's variant, an hhbus.drivers entry point or
        path/to/file.py:Name) and the node's endpoints."""
        data = DataDirectory.resolve(self.maps_dir)
        try:
            self.driver = make_named_driver(self.variant, load_parameters(data), 1.0 / self.rate_hz, data=data)
        except PluginError as exc:
            raise ParameterError(f"parameter 'driver_variant': {exc}") from None
        self.warm_up_core(self.driver)  # its kernels now, not in the first answer
        self.pub = self.gate.add_publisher(self.graph_publisher(DriverCommand, TOPIC_DRIVER), self.subs["driver"])
        self.graph_subscription(CycleReference, TOPIC_REFERENCE, self._on_reference)
        self.graph_subscription(PlantState, TOPIC_STATE, self._on_state)

    def _on_reference(self, data: bytes):
        ref = self._reference.decode(data)
        if ref.step > self.last_answered:
            self.refs[ref.step] = ref
            self._answer(ref.step)

    def _on_state(self, data: bytes):
        k = cdr_step(data)
        if k > self.last_answered:
            self.states[k] = data
            self._answer(k)

    def _answer(self, k: int):
        if k not in self.refs or k not in self.states:
            return
        ref = self.refs.pop(k)
        state = self.states.pop(k)
        stamp_ns = cdr_stamp_ns(state)
        cmd = self.driver.command(ref, self._state.decode(state))
        self.gate.publish(self.pub, self._command.encode(cmd, stamp_ns))
        self.last_answered = k
        self.last_input_stamp_ns = stamp_ns
        for buf in (self.refs, self.states):
            for old in [s for s in buf if s <= k]:
                del buf[old]


def main(args=None) -> int:
    return run_node(DriverNode, args)


if __name__ == "__main__":
    exit_process(main())
