# The comparison vehicle of the thesis' future work 5: the same bus and the same REMY HVH 250
# e-motor driving the axle through a single-speed reduction, regenerating directly into the
# battery (no HST, no accumulator). Not part of the HST's optimisation-map provenance.
electric_drive:
  reduction_ratio: 3.3          # 1, e-motor : differential input; x 5.571 = 18.4 overall, so 10,500 rpm is reached at ~77 km/h (above the HST bus's ~75 km/h top speed)
  reduction_efficiency: 0.975   # 1, single-stage helical reduction, typical 0.97-0.98
  min_regeneration_speed: 1.0   # m/s, below this the friction brakes stop the bus (as the hybrid)
