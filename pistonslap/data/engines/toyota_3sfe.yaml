# Toyota 3S-FE, the engine of the seed study (UNSW test bed).
# [C] = found in a source, [E] = estimate, with its basis. SI units.
name: toyota_3sfe
description: Toyota 3S-FE 2.0 L inline-4, the seed study's engine
n_cylinders: 4
firing_order: [1, 3, 4, 2]      # [C] seed section 3.1
bore: 0.086                     # [C] 86 mm
stroke: 0.086                   # [C] 86 mm
cylinder_spacing: 0.096         # [E] bore pitch of Toyota S-series blocks (~96 mm): bore + 10 mm web
compression_ratio: 9.8          # [E] ~9.8:1 for the 3S-FE
piston:
  mass: 0.36                    # [E] 0.33-0.38 kg for an 86 mm cast Al-Si piston
  pin_mass: 0.10                # [E] 0.09-0.11 kg, 21 mm pin
  inertia: 3.5e-4               # [E] piston+pin about the pin axis: m k^2 with k ~ 28 mm
  skirt_length: 0.040           # [E] 35-45 mm
  skirt_top_above_pin: 0.012    # [E] skirt contact zone starts just below the oil ring, ~12 mm above the pin
  cg_above_pin: 0.003           # [E] crown mass puts the CG a few mm above the pin
  compression_height: 0.031     # [E] 30-32 mm
  pin_offset: 0.0               # physics switch; seed neglects it (section 2)
conrod:
  length: 0.143                 # [E] ~143 mm centre to centre (lambda ~ 0.30)
  mass: 0.60                    # [E] 0.55-0.65 kg
  inertia: 1.1e-3               # [E] m k^2 with k ~ 0.3 l about the centre of gravity
  cg_from_big_end: 0.048        # [E] about l/3 from the big end
crank:
  inertia: 0.15                 # [E] crankshaft ~0.02 + flywheel ~0.10 + dyno coupling; kg m^2
  speed_mode: prescribed        # the seed ran at dynamometer-held constant speeds
  governor_gain: 50.0
clearance:
  normal: 5.0e-5                # [C] seed: normal radial clearance 0.05 mm
  factors: [1.0, 1.0, 1.0, 1.0]
thermal:                        # physics switch; zero rise reproduces the seed's model
  piston_temp_rise_K: 0.0
  liner_temp_rise_K: 0.0
  alpha_piston: 2.1e-5          # [C] Al-Si alloys ~21e-6 1/K
  alpha_liner: 1.1e-5           # [C] grey cast iron ~11e-6 1/K
film:                           # seed Eq. 3 with the cubic step of Fig. 16
  stiffness: 2.0e5              # [E] ring/oil-film lateral stiffness, adjusted to envelope (seed ref [21])
  damping: 1.0e3                # [E] Tan & Ripin (JSV 2013) lumped slap model: 1000 N s/m
  engage_gap: 2.0e-5            # [E] film acts within 20 um of the wall
  full_gap: 0.0
contact:                        # seed Eq. 4-5
  stiffness: 1.0e11             # [E] (4/3) E* sqrt(R) ~ 1.3e10 for a sphere; conformal skirt stiffer; fitted value
  restitution: 0.5              # [E] 0.3-0.7 for a lubricated Al/iron impact
  v_eps: 0.01                   # [E] minimum penetration velocity, m/s
pin:
  friction_coefficient: 0.0     # physics switch; seed section 2 neglects pin friction
  pin_radius: 0.0105            # [E] 21 mm pin
combustion:                     # model: pistonslap/engine_model/pressure.py
  polytropic_compression: 1.32  # [E] 1.30-1.35
  polytropic_expansion: 1.28    # [E] 1.25-1.30
  wiebe_a: 5.0                  # [C] usual value
  wiebe_m: 2.0                  # [C] 2-3 usual (exponent m+1 convention)
  burn_duration_deg: 55.0       # [E] 40-70 deg, at 2000 rpm / 80 N m
  burn_per_krpm: 3.0            # [E] burn angle grows slowly with speed (turbulence scales with speed)
  burn_per_100Nm: -10.0         # [E] light load burns slower (more residual gas)
  ignition_deg_btdc: 28.0       # [E] part-load spark 20-35 deg BTDC; puts peak pressure 11-14 deg ATDC
  ignition_per_krpm: 3.0        # [E] more advance at speed
  ignition_per_100Nm: -8.0      # [E] less advance at load
  ignition_offset_deg: 0.0      # physics switch "ignition_timing"
  ignition_delay_deg: 4.0       # [E] flame development before the Wiebe burn
  heat_release_fraction: 0.80   # [E] apparent heat release / fuel energy (wall heat loss ~20%)
  charge_temperature_K: 330.0   # [E] trapped charge with residual gas at intake BDC
  max_intake_pressure_Pa: 1.0e5 # naturally aspirated: wide-open-throttle manifold pressure
  fmep_Pa: 0.9e5                # [E] mechanical friction MEP of a 2 L SI engine at 2000 rpm (pumping comes from the trace)
  fmep_per_krpm: 0.15e5         # [E] friction grows with speed
  cov_peak_pressure: 0.0        # physics switch; the seed's model is cycle-to-cycle deterministic
  exhaust_pressure_Pa: 1.05e5   # [E] exhaust back pressure
  evo_deg_atdc: 130.0           # [E] exhaust valve opens ~50 deg before BDC
  blowdown_deg: 80.0            # [E] blowdown to exhaust pressure
  valve_overlap_deg: 40.0       # [E] intake/exhaust overlap around gas-exchange TDC
