"""fmu_plant_node: an FMI 2.0 co-simulation FMU as the graph's plant (`./hhbus run --plant fmu:FILE.fmu`,
docs/fmu.md, docs/plant_contract.md).

Toward the graph it is ``hhbus_plant.plant_node`` itself (same node name, topics, QoS, parameters,
lockstep handshake, realtime watchdog and safe state): the class derives from ``PlantNode`` and only
swaps the plant core for ``hhbus_plant.fmu.fmu_plant.FmuPlant``, which steps the FMU through fmpy
(one ``fmi2DoStep`` per plant step). Parameters of its own: ``fmu_path`` (the .fmu) and ``fmu_map``
(the YAML naming which FMU variables are the contract's; "" = our export's names). A bad FMU is
refused at construction, before any step (one line, exit 2).
"""
from __future__ import annotations

from hhbus_common.process_exit import exit_process
from hhbus_node_shell.graph_node import declare, run_node
from hhbus_plant.fmu.fmu_plant import FmuPlant
from hhbus_plant.plant_node import PlantNode


class FmuPlantNode(PlantNode):
    def __init__(self):
        super().__init__()  # node name plant_node: the contract's status name and parameter section
        path = str(declare(self, "fmu_path", ""))
        fmu_map = str(declare(self, "fmu_map", ""))
        if not path:
            raise ValueError("parameter 'fmu_path': empty (the .fmu to run as the plant)")
        self.plant = FmuPlant(path, self.dt, fmu_map or None)
        self.state = self.plant.initial_state()
        self.k = int(self.state.step)
        self.held_displacement = (float(self.state.motor_displacement_fraction),
                                  float(self.state.pump_displacement_fraction))
        self.get_logger().info(f"fmu plant: {path} ({self.plant.interface.description.modelName}), "
                               f"map {fmu_map or '(our export names)'}")

    def destroy_node(self):
        plant = getattr(self, "plant", None)
        if hasattr(plant, "close"):
            plant.close()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(FmuPlantNode, args)


if __name__ == "__main__":
    exit_process(main())
