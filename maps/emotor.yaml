# E-motor parameters: REMY HVH 250 (thesis table 6.4; the thesis' EM_eff.m / efficiency_EM.m).
# Envelope: 422 N*m up to base speed 151 kW / 422 N*m = 358 rad/s (~3,420 rpm), constant
# power above it, 10,500 rpm maximum (DESIGN section 3). Same envelope generating.
# Efficiency: loss model of a PM machine with its inverter (battery-side power):
#   P_loss = k_copper*T^2 + k_iron*w^1.5 + k_windage*w^3 + P_0
# (copper ~ T^2, iron ~ w^1.5 (hysteresis + eddy), windage/friction ~ w^3, constant inverter/
#  control losses), calibrated to a peak of ~95.5 % (docs/physics.md), the published HVH 250 peak being ~95-96 %.
emotor:
  max_torque: 422.0             # N*m
  max_power_kw: 151.0           # kW
  max_speed_rpm: 10500.0
  inertia: 0.086                # kg*m^2
  mass: 57.2                    # kg
  copper_loss_coefficient: 0.040     # W/(N*m)^2
  iron_loss_coefficient: 0.26        # W/(rad/s)^1.5
  windage_loss_coefficient: 3.0e-9   # W/(rad/s)^3
  constant_loss: 600.0               # W
