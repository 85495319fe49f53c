name: paper sim 2 (local minimum)
planner: paper_sim
row: {width_m: 4.0}
start: [0, 0.1]
goal: [20, 0.1]
obstacles:
  - {at: [3, 0.2]}
  - {at: [7, -0.4]}
  - {at: [13, -0.2]}
  - {at: [15, 0.5]}
  - {at: [17, -0.4]}
  - {at: [17, 0.5]}
paper:                  # the paper's reported numbers (Tables 1-6), shown beside ours
  improved: {success: true, s_total_m: 20.24, omega_max: 10.1, vf: 0.0543}
  traditional: {success: false, s_total_m: 16.92, omega_max: 68.4, vf: 0.0}
world:
  datum: {lat_deg: 36.2, lon_deg: 117.1, alt_m: 150.0}
  row_origin_enu_m: [0.0, 0.0]
  row_bearing_deg: 0.0
  tree_spacing_m: 2.0
  trunk_radius_m: 0.1
  row_length_m: 25.0
