name: paper sim 3 (boundary)
planner: paper_sim
row: {width_m: 4.0}
start: [0, 0]
goal: [20, 0]
obstacles:
  - {at: [3, 0.2]}
  - {at: [5, -0.2]}
  - {at: [7, -0.6]}
  - {at: [9, -0.9]}
  - {at: [10.5, -1.2]}
  - {at: [12, -1.5]}
paper:                  # the paper's reported numbers (Tables 1-6), shown beside ours
  improved: {success: true, s_total_m: 20.17, omega_max: 6.97, vf: 0.0589}
  traditional: {success: false, s_total_m: 13.69, omega_max: 51.95, vf: 0.0}
world:
  datum: {lat_deg: 36.2, lon_deg: 117.1, alt_m: 150.0}
  row_origin_enu_m: [0.0, 0.0]
  row_bearing_deg: 0.0
  tree_spacing_m: 2.0
  trunk_radius_m: 0.1
  row_length_m: 25.0
