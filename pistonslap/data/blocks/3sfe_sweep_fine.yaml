# Parametric cast-iron block for the Toyota 3S-FE layout (bore/spacing come from the engine).
# Thicknesses are estimates [E] for a thin-wall iron block; update them with
# `pistonslap update-block` against measured FRFs.
# 3sfe_sweep's geometry and reduction on a finer mesh. Measured (benchmarks/bench_fe_block.py
# --full-convergence; clamped, no patches, k-th mode vs maxh 0.018): in-band (400-4000 Hz) modes
# 4.3 % mean / 9.0 % max high, against 17.2 / 32.4 % for 3sfe_sweep's maxh 0.05. Reduced: 48 patch
# + 103 modes to 8 kHz (151 coordinates, 71 modes for 3sfe_sweep); builds once in ~4 min; two-way
# cost per engine cycle about the same as 3sfe_sweep (fewer Jacobian updates: 161 vs 204).
name: 3sfe_sweep_fine
description: "3sfe_sweep on a finer mesh (maxh 0.025, bores/sensor 0.01): in-band clamped modes within ~4 % mean of the finest mesh tried against ~17 % for 3sfe_sweep; same reduction rules"
geometry:
  liner_thickness: 0.007
  jacket_width: 0.008
  side_wall_thickness: 0.006
  deck_thickness: 0.012
  floor_thickness: 0.010
  bulkhead_thickness: 0.018
  end_wall: 0.004
  deck_height: 0.218
  jacket_bottom: 0.120
  skirt_bottom: -0.035
  liner_extension: 0.025
  bearing_radius: 0.032
  foot_size: 0.04
  foot_height: 0.015
mesh:
  maxh: 0.025
  maxh_bore: 0.01
  maxh_sensor: 0.01
  order: 2
  grading: 0.4
material:
  youngs_modulus: 1.15e+11
  poissons_ratio: 0.26
  density: 7200.0
reduction:
  cutoff_hz: 8000.0     # the issue asks >= 8 kHz; the diagnostic band ends at 3.2 kHz
  patch_ties: x         # stiffens the thin bore walls less than xyz ties
  correction_vectors: false  # constraint modes already give the exact static patch compliance
  patch_radius: 0.008
  max_modes: 400
damping:
  model: modal
  zeta: 0.015
  band_hz: [400.0, 6400.0]
accelerometers:
  - name: accel        # seed Fig. 2: cylinder 1, major thrust side, outer wall
    position: [0.064, 0.17, 0.0]
    axis: [1.0, 0.0, 0.0]
