# Vehicle parameters: the thesis' vehicle.m.
# Bus: Chevrolet NKR Reward Euro IV, SITP Bogota (thesis section 6, table 6.1).
# Every value not in the thesis carries its source; see ../shared/DESIGN.md section 3.
vehicle:
  mass: 5600.0                  # kg, gross weight (table 6.1)
  gravity: 9.81                 # m/s^2, standard gravity (Bogota 4.6 deg N, 2,600 m: 9.774; the thesis uses 9.81)
  air_density: 0.91             # kg/m^3, Bogota ~2,600 m, ~75 kPa, ~14 degC: rho = p/(R T) = 75000/(287*287) (not 1.2 at sea level)
  drag_coefficient: 0.70        # 1, small high-roof bus, typical 0.6-0.8 (DESIGN section 3)
  frontal_area: 5.0             # m^2, ~2.1 m wide x ~2.9 m high x 0.82 fill; typical 4.5-5.5 (DESIGN section 3)
  rolling_resistance_coefficient: 0.009   # 1, truck radial tyres on asphalt, typical 0.007-0.012 (DESIGN section 3)
  wheel_radius: 0.36            # m, loaded rolling radius of 205/75 R17.5 (unloaded 0.376 m: rim 0.4445 m + 2 x 0.15375 m)
  wheel_inertia: 20.0           # kg*m^2, all six wheels (4x2, dual rear): ~3.3 kg*m^2 each for a 17.5 in steel rim + tyre (~45 kg, radius of gyration ~0.27 m)
  differential_ratio: 5.571     # 1, table 6.1 (eq. 5.15-5.17)
  differential_efficiency: 0.97 # 1, single-reduction hypoid axle, typical 0.95-0.98 (not in the thesis, which takes 1)
  brake_friction_coefficient: 0.70  # 1, constant tyre-road friction coefficient for the maximum braking force mu*m*g (section 7.3, ref [24]); dry asphalt 0.7-0.8
