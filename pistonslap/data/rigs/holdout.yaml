# A second virtual rig, for checking that a trained model generalises: other
# physics left out of the training than the default rig's, other walls, a
# noisier measuring chain, and its own seeds. No design option of pistonslap
# was chosen by results on it (it was added after they were fixed, session 18).
# Run the main job on it with `pistonslap run --rig holdout --work DIR` (its
# calibration recordings come from this rig too, as they would on a second
# engine). SYNTHETIC, like the default rig: see README.md in this folder.
name: rig_holdout
description: second virtual 3S-FE rig (other unmodelled physics, walls and chain than the default)
engine: toyota_3sfe
block: 3sfe_sweep
block_overrides:                         # the other side of the training walls than the default rig
  geometry.liner_thickness: 0.0077       # training 0.007 m
  geometry.side_wall_thickness: 0.0055   # training 0.006 m
  geometry.deck_thickness: 0.0112        # training 0.012 m
physics:
  piston.pin_offset: 0.0012              # m towards the major thrust side (training: 0; default rig 0.8 mm)
  combustion.cov_peak_pressure: 0.045    # cycle-to-cycle variation (training: 0)
  combustion.ignition_offset_deg: 1.5    # spark a little more advanced than the model's map
  film.stiffness: 3.0e+5                 # N/m, ring/oil film stiffer than the model's 2e5
  thermal.piston_temp_rise_K: 40.0       # running clearance: about 22 um less than cold
  thermal.liner_temp_rise_K: 30.0
thermal_spread_K: 10.0
simulation:
  cycles: 4
  warmup_cycles: 1
  fs: 25600.0
  outputs: standard
  channels: null
chain:
  accel_gain_error: 0.06
  accel_noise_rms: 0.5
  anti_alias_cutoff_hz: 10000.0
  anti_alias_order: 6
  adc_bits: 24
  accel_range: 50000.0
  tacho_jitter_s: 3.0e-5
  tacho_pulse_deg: 6.0
  tacho_amplitude_V: 5.0
  tacho_noise_V: 0.08
  tacho_threshold_V: 2.0
  tacho_hysteresis_V: 0.5
  tacho_high_V: 5.0
  pressure_noise_Pa: 3000.0
  pressure_gain_error: 0.015
base_seed: 7000
design_from: default                     # the same 61 tests as the default rig
