name: paper field 3
planner: paper_field
row: {width_m: 4.0}
start: [0, 0]
goal: [20, 0]
obstacles:
  - {at: [4, -0.2]}
  - {at: [6.5, 0.5]}
  - {at: [9, 1.0]}
  - {at: [11.5, -0.6]}
paper:                  # the paper's reported numbers (Tables 1-6), shown beside ours
  improved: {success: true, s_total_m: 20.17, omega_max: 9.23}
world:
  datum: {lat_deg: 36.2, lon_deg: 117.1, alt_m: 150.0}
  row_origin_enu_m: [0.0, 0.0]
  row_bearing_deg: 0.0
  tree_spacing_m: 2.0
  trunk_radius_m: 0.1
  row_length_m: 25.0
