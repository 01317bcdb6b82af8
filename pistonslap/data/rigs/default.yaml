# The virtual test rig: a SYNTHETIC STAND-IN for the seed's 49 measured test
# cases (seed section 5), made with the same engine model plus physics the
# training study (studies/paper.yaml) leaves out, seen through a measurement
# chain. Files are written as source="measurement"; what each contains is only
# in its /truth group. To test on real recordings instead, import them with
# `pistonslap import` and diagnose that folder.
name: rig_default
description: virtual 3S-FE test rig (synthetic stand-in for the seed's measured engine)
engine: toyota_3sfe
# The rig's block is the training block (bundled 3sfe_sweep) with other wall
# thicknesses (block_overrides). `pistonslap rig --block NAME` replaces the
# base block; `--rigid` (or block: null) = rigid bore, no accelerometer.
block: 3sfe_sweep      # the training block; 3sfe is the seed-like fine mesh
block_overrides:
  geometry.liner_thickness: 0.0062       # training 0.007 m
  geometry.side_wall_thickness: 0.0068   # training 0.006 m
  geometry.deck_thickness: 0.0135        # training 0.012 m
physics:
  piston.pin_offset: 0.0008              # m towards the major thrust side (training: 0)
  combustion.cov_peak_pressure: 0.03     # cycle-to-cycle variation (training: 0)
  thermal.piston_temp_rise_K: 30.0       # running clearance: piston grows more than the liner
  thermal.liner_temp_rise_K: 25.0        #   -> about 15 um less than the cold clearance
thermal_spread_K: 8.0                    # day/night spread of the seed's 2-month tests
simulation:
  cycles: 4
  warmup_cycles: 1
  fs: 25600.0
  outputs: standard
  channels: null
chain:
  accel_gain_error: 0.04
  accel_noise_rms: 0.3
  anti_alias_cutoff_hz: 10000.0
  anti_alias_order: 6
  adc_bits: 24
  accel_range: 50000.0   # m/s^2 full scale (~5000 g, a high-range IEPE shock sensor): the simulated block peaks reach ~1.7e4 m/s^2 and must not clip
  tacho_jitter_s: 2.0e-5
  tacho_pulse_deg: 6.0
  tacho_amplitude_V: 5.0
  tacho_noise_V: 0.05
  tacho_threshold_V: 2.0
  tacho_hysteresis_V: 0.5
  tacho_high_V: 5.0
  pressure_noise_Pa: 2000.0
  pressure_gain_error: 0.01
base_seed: 1000
operating_points:
  speeds_rpm: [1500, 2000, 3000]
  loads_Nm: [50, 80, 110]
# The seed's test design: 28 slap cases in cylinder 1 (14 at 3x, 14 at 6x;
# 9/9/10 at 1500/2000/3000 rpm as in the seed's MLP2 test split), i.e. the 18
# (operating point, severity) pairs plus 10 repeats with other seeds, and 21
# normal-clearance cases (9 healthy, 6 healthy repeats, 6 with a misfire).
# `seeds` here are repeat numbers; each test draws its own seed from them.
design:
  - name: slap_c1_x3
    clearance_factors: [3, 1, 1, 1]
    operating_points: [[1500, 50], [1500, 80], [1500, 110], [2000, 50], [2000, 80], [2000, 110],
                       [3000, 50], [3000, 80], [3000, 110]]
  - name: slap_c1_x3_repeat
    clearance_factors: [3, 1, 1, 1]
    operating_points: [[1500, 50], [1500, 110], [2000, 80], [3000, 50], [3000, 110]]
    seeds: [1]
  - name: slap_c1_x6
    clearance_factors: [6, 1, 1, 1]
    operating_points: [[1500, 50], [1500, 80], [1500, 110], [2000, 50], [2000, 80], [2000, 110],
                       [3000, 50], [3000, 80], [3000, 110]]
  - name: slap_c1_x6_repeat
    clearance_factors: [6, 1, 1, 1]
    operating_points: [[1500, 80], [2000, 50], [2000, 110], [3000, 50], [3000, 110]]
    seeds: [1]
  - name: healthy
  - name: healthy_repeat
    operating_points: [[1500, 50], [1500, 110], [2000, 80], [2000, 110], [3000, 50], [3000, 80]]
    seeds: [1]
  - name: misfire_c1
    misfire: [1]
    operating_points: [[1500, 80], [3000, 110]]
  - name: misfire_c2
    misfire: [2]
    operating_points: [[2000, 80]]
  - name: misfire_c3
    misfire: [3]
    operating_points: [[3000, 80], [1500, 110]]
  - name: misfire_c4
    misfire: [4]
    operating_points: [[2000, 50]]
  # beyond the seed's tests: slap in the other cylinders, and clearances
  # between (4.5x) and beyond (8x) the trained ones
  - name: slap_c2_x3
    clearance_factors: [1, 3, 1, 1]
    operating_points: [[2000, 80]]
  - name: slap_c2_x6
    clearance_factors: [1, 6, 1, 1]
    operating_points: [[2000, 80]]
  - name: slap_c3_x3
    clearance_factors: [1, 1, 3, 1]
    operating_points: [[2000, 80]]
  - name: slap_c3_x6
    clearance_factors: [1, 1, 6, 1]
    operating_points: [[2000, 80]]
  - name: slap_c4_x3
    clearance_factors: [1, 1, 1, 3]
    operating_points: [[2000, 80]]
  - name: slap_c4_x6
    clearance_factors: [1, 1, 1, 6]
    operating_points: [[2000, 80]]
  - name: slap_c1_x4_5
    clearance_factors: [4.5, 1, 1, 1]
    operating_points: [[1500, 80], [2000, 80], [3000, 80]]
  - name: slap_c1_x8
    clearance_factors: [8, 1, 1, 1]
    operating_points: [[1500, 80], [2000, 80], [3000, 80]]
