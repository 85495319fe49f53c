name: paper sim 1
planner: paper_sim
row: {width_m: 4.0}
start: [0, 0.1]
goal: [20, 0.1]
obstacles:
  - {at: [3, 0.2]}
  - {at: [7, -0.4]}
  - {at: [10, 0.3]}
  - {at: [13, -0.2]}
  - {at: [15, 0.5]}
  - {at: [17, -0.4]}
paper:                  # the paper's reported numbers (Tables 1-6), shown beside ours
  improved: {success: true, s_total_m: 20.34, omega_max: 15.9, vf: 0.0505}
  traditional: {success: true, s_total_m: 21.72, omega_max: 72.8, vf: 0.0428}
world:
  datum: {lat_deg: 36.2, lon_deg: 117.1, alt_m: 150.0}
  row_origin_enu_m: [0.0, 0.0]
  row_bearing_deg: 0.0
  tree_spacing_m: 2.0
  trunk_radius_m: 0.1
  row_length_m: 25.0
