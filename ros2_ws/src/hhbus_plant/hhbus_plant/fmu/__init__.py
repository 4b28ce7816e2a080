"""The plant as an FMI 2.0 co-simulation FMU, and any such FMU as the plant (issue 28, docs/fmu.md):
`hhbus_plant.fmu.contract` (the contract's variables), `hhbus_plant.fmu.slave` (the FMU's slave),
`hhbus_plant.fmu.export` (pythonfmu builds the FMU), `hhbus_plant.fmu.fmu_plant` (fmpy steps an FMU
with the plant's interface)."""
