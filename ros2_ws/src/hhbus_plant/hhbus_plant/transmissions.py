"""The plant of each transmission, by name (issue 17: `--transmission hst|power_split|electric`).

- `hst`: the thesis' series hydrostatic transmission (`dynamic_plant.make_plant`: the quasi-static
  `Plant` or the dynamic plant, by `plant_model`);
- `power_split`: the input-coupled power split (`power_split_plant.PowerSplitPlant`, quasi-static);
- `electric`: the e-motor on a fixed reduction (`electric_drive.ElectricDrivePlant`, future work 5).
Every one has Plant's interface, so the loop, the nodes and the graph run any of them.
"""
from __future__ import annotations

from hhbus_common.errors import ArgumentError
from hhbus_plant.params import load_parameters

TRANSMISSIONS = ("hst", "power_split", "electric")


def make_transmission_plant(params, dt: float, transmission: str = "hst", plant_model: str | None = None):
    """The plant of `transmission` (one of TRANSMISSIONS); `plant_model` applies to the HST only."""
    if transmission == "hst":
        # deferred: only the chosen plant's modules and numba kernels load (plant_node imports this
        # module at its start, before its parameters name the transmission)
        from hhbus_plant.dynamic_plant import make_plant
        return make_plant(params, dt, plant_model or None)
    if transmission == "power_split":
        from hhbus_plant.power_split_plant import PowerSplitPlant  # deferred: as above
        return PowerSplitPlant(params, dt)
    if transmission == "electric":
        from hhbus_plant.electric_drive import ElectricDrivePlant  # deferred: as above
        return ElectricDrivePlant(params, dt)
    raise ArgumentError(f"transmission {transmission!r} is not one of {', '.join(TRANSMISSIONS)}")


def warm_up() -> None:
    """Compile (or load) the quasi-static plants' step kernels into numba's cache (tools/setup.sh):
    one quasi-static HST plant, one electric bus and one power split of the repository's parameters
    (each construction loads, checks and, when stale, recompiles its kernels: KernelPlant._fresh)."""
    params = load_parameters()
    for transmission in TRANSMISSIONS:
        make_transmission_plant(params, 0.01, transmission, "quasi_static").step_row(0.5, 0.0, 1.0, 1.0, 0, True, 0.0)


__all__ = ["TRANSMISSIONS", "make_transmission_plant", "warm_up"]
