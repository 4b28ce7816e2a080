"""Components of the dynamic HST plant (issue 13, DESIGN section 9; docs/dynamic_plant.md).

Each component owns its parameters, its states and its losses and says what it exchanges with
its neighbours, the way Modelica/Simscape/Hopsan libraries do:

| component | module | states | exchanges |
| --- | --- | --- | --- |
| pump, motor (Wilson losses) | units | - | torque and speed, pressure and flow |
| high-pressure line + relief + makeup check valves | line | pressure | pressure and flow |
| displacement servos | servo | position, velocity | displacement fraction |
| e-motor + inverter + gear + pump inertia | rotor | speed, torque | torque and speed, electric power |
| valve A + nitrogen accumulator | accumulator_branch | gas volume, gas temperature | pressure and flow |
| sensors | sensors | filter states | measured channels |

The vehicle (road load, brakes, differential, wheels) is `hhbus_plant.vehicle`; the composition
is `hhbus_plant.dynamic_plant.DynamicPlant`. Each component module holds its parameters as a
record (NamedTuple) and documents its equations; the equations themselves are written once, in
`step_kernel` (numba: the whole step, its substep loop) and `wilson` (the units' loss model, shared
with the quasi-static plant, the maps and the power split), which `DynamicPlant(..., compiled=False)`
runs as Python (issue 25).
"""
