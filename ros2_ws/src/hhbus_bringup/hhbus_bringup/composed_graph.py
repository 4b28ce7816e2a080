"""The graph's nodes composed in one process on one executor (as a ROS 2 component container).

    python -m hhbus_bringup.composed_graph plant,cycle,driver,hst_ctrl,recorder \\
        --ros-args --params-file plant.yaml --params-file cycle.yaml ...

The nodes stay separate nodes that talk over topics through DDS exactly as in separate
processes (the same classes, parameters and messages: the run is the same bit for bit); only
the per-process cost is gone. The first node named is the lead (the plant: the run ends when it
is done); every node writes its own stats file. The launcher uses it for lockstep runs
(``--processes composed``, the default); realtime, ``--without`` and the fault tests keep one
process per node.
"""
from __future__ import annotations

import importlib
import sys

from hhbus_common.process_exit import exit_process
from hhbus_node_shell.graph_node import run_nodes

#: node key -> (module, class) of every node that may be composed
NODE_CLASSES = {
    "plant": ("hhbus_plant.plant_node", "PlantNode"),
    "can_gateway": ("hhbus_can_bench.gateway_node", "CanGatewayNode"),  # the plant over CAN (--plant can)
    "fmu_plant": ("hhbus_plant.fmu_node", "FmuPlantNode"),  # an FMU as the plant (--plant fmu:FILE.fmu)
    "cycle": ("hhbus_driver.cycle_node", "CycleNode"),
    "driver": ("hhbus_driver.driver_node", "DriverNode"),
    "hst_ctrl": ("hhbus_hst_ctrl.hst_ctrl_node", "HstCtrlNode"),
    "recorder": ("hhbus_bringup.recorder_node", "RecorderNode"),
}


def node_factories(names: list[str]):
    unknown = [n for n in names if n not in NODE_CLASSES]
    if unknown or not names:
        raise ValueError(f"composed_graph: unknown node(s) {', '.join(unknown) or '(none given)'} "
                         f"(known: {', '.join(NODE_CLASSES)})")
    factories = []
    for name in names:
        module, cls = NODE_CLASSES[name]
        factories.append(getattr(importlib.import_module(module), cls))
    return factories


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    if len(argv) < 2 or argv[1].startswith("-"):
        print("usage: python -m hhbus_bringup.composed_graph NODE[,NODE...] --ros-args --params-file F ...",
              file=sys.stderr)
        return 2
    try:
        factories = node_factories([n for n in argv[1].split(",") if n])
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return run_nodes(factories, [argv[0], *argv[2:]])


if __name__ == "__main__":
    exit_process(main())
