name: paper field 1
planner: paper_field
row: {width_m: 4.0}
start: [0, 0]
goal: [20, 0]
obstacles:
  - {at: [4, 0.6]}
  - {at: [8, -0.8]}
  - {at: [12, 0.5]}
  - {at: [16, -1.0]}
paper:                  # the paper's reported numbers (Tables 1-6), shown beside ours
  improved: {success: true, s_total_m: 20.2, omega_max: 5.705}
world:
  datum: {lat_deg: 36.2, lon_deg: 117.1, alt_m: 150.0}
  row_origin_enu_m: [0.0, 0.0]
  row_bearing_deg: 0.0
  tree_spacing_m: 2.0
  trunk_radius_m: 0.1
  row_length_m: 25.0
