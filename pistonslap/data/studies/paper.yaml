# The seed's training design (seed section 5): 3 speeds x 3 loads, piston slap
# at 3x and 6x the normal clearance in each of the four cylinders (72 slap
# cases), and 28 cases with normal clearance. The seed gives only the totals
# (288 slap + 112 normal training cases = four varied copies each), not how
# its normal cases were chosen; our choice for the 28:
#   9  healthy, one at every operating point
#   12 single-cylinder misfire in each cylinder at 1500/2000/3000 rpm, 80 N m
#   6  cylinder-1 misfire at the other six operating points
#   1  cylinders 1+4 misfiring together at 2000 rpm, 80 N m
# The four varied copies are made at the feature level by
# pistonslap.signal.vary (n_variations below); they are not simulated.
name: paper
description: seed training design, 72 slap + 28 normal-clearance cases (x4 variations = 288 + 112)
engine: toyota_3sfe
block: 3sfe_sweep      # the bundled sweep block (pistonslap/data/blocks/3sfe_sweep.yaml: 119 coordinates,
                       # ~6 CPU s per engine cycle); 3sfe is the seed-like fine mesh (slow);
                       # `sweep --block NAME` replaces it, `sweep --rigid` = rigid bore (no accel)
operating_points:
  speeds_rpm: [1500, 2000, 3000]
  loads_Nm: [50, 80, 110]
simulation:
  cycles: 4
  warmup_cycles: 1
  fs: 25600.0
  outputs: standard
  channels: null
seeds: [0]
n_variations: 4
physics: {}
fault_states:
  - name: healthy
  - name: slap_c1_x3
    clearance_factors: [3, 1, 1, 1]
  - name: slap_c2_x3
    clearance_factors: [1, 3, 1, 1]
  - name: slap_c3_x3
    clearance_factors: [1, 1, 3, 1]
  - name: slap_c4_x3
    clearance_factors: [1, 1, 1, 3]
  - name: slap_c1_x6
    clearance_factors: [6, 1, 1, 1]
  - name: slap_c2_x6
    clearance_factors: [1, 6, 1, 1]
  - name: slap_c3_x6
    clearance_factors: [1, 1, 6, 1]
  - name: slap_c4_x6
    clearance_factors: [1, 1, 1, 6]
  - name: misfire_c1
    misfire: [1]
    operating_points: [[1500, 80], [2000, 80], [3000, 80]]
  - name: misfire_c2
    misfire: [2]
    operating_points: [[1500, 80], [2000, 80], [3000, 80]]
  - name: misfire_c3
    misfire: [3]
    operating_points: [[1500, 80], [2000, 80], [3000, 80]]
  - name: misfire_c4
    misfire: [4]
    operating_points: [[1500, 80], [2000, 80], [3000, 80]]
  - name: misfire_c1_other_loads
    misfire: [1]
    operating_points: [[1500, 50], [1500, 110], [2000, 50], [2000, 110], [3000, 50], [3000, 110]]
  - name: misfire_c1_c4
    misfire: [1, 4]
    operating_points: [[2000, 80]]
