# The sensitivity band of the headline figure (issue 26): the saving of `fuzzy` against `fixed` in the
# closed loop the results table runs (fuzzy driver, the strategy, the dynamic plant with the
# whole-cycle losses, 100 Hz, each run on the compiled loop where it compiles), over the values the
# thesis does not give, one at a time around the parameter set in force; the optimal map is built for
# each parameter point at the committed map's size (100 x 100 mesh, 101 x 101 grid), so the nominal
# run is the results table's own. bench/band.py runs this spec and band_ideal.yaml.
#   ./hhbus sweep maps/studies/band_fuzzy.yaml --out runs/band_fuzzy --workers 2
name: band_fuzzy
description: closed-loop saving of fuzzy vs fixed against gear, e-motor iron loss, oil viscosity, leakage and mass
kernel: closed_loop
design: one_at_a_time
settings:
  dt: 0.01                    # s, the results table's 100 Hz
  mesh: [100, 100]            # the committed map's mesh (maps/optimal_map.json)
  grid: [101, 101]            # and its (Dm x Dp) candidates
cycles: [bogota_urban, sort1, sort2, sort3, vecto_urban_9m]
base:
  strategy: fuzzy
parameters:
  gear_ratio: [3.0, 5.0]              # nominal 4.0 (not in the thesis; hydrostatic_transmission.yaml)
  emotor_iron_loss_scale: [0.5, 1.5]  # the loss model is calibrated to a peak only (emotor.yaml)
  oil_viscosity_scale: [0.6, 1.5]     # ISO VG 46 between ~65 and ~40 degC
  leakage_scale: [0.5, 2.0]           # slip coefficient C_s: new vs worn units
  vehicle_mass_kg: [4600.0, 6600.0]   # nominal 5,600 kg gross (table 6.1): lighter load, overloaded
