# The paper's obstacle list is garbled here ("4.0 0.2 8.0 -0.8; 16.0 0.7; 16 -0.6");
# this is the most plausible reading (docs/planner.md).
name: paper field 2
planner: paper_field
row: {width_m: 4.0}
start: [0, 0]
goal: [20, 0]
obstacles:
  - {at: [4, 0.2]}
  - {at: [8, -0.8]}
  - {at: [16, 0.7]}
  - {at: [16, -0.6]}
paper:                  # the paper's reported numbers (Tables 1-6), shown beside ours
  improved: {success: true, s_total_m: 20.12, omega_max: 5.63}
world:
  datum: {lat_deg: 36.2, lon_deg: 117.1, alt_m: 150.0}
  row_origin_enu_m: [0.0, 0.0]
  row_bearing_deg: 0.0
  tree_spacing_m: 2.0
  trunk_radius_m: 0.1
  row_length_m: 25.0
