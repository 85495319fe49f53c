# Hardware-in-loop configuration: mower-ctl against mower-sim (sim_hw.cli) on this machine.
#   mower-sim --can-channel vcan0 --device-file /tmp/mower-sim/devices.json --lidar-port 2368
#   mower-ctl --config config/hil.yaml
# mower-sim's robot is its rig (sim_hw/rig.py), by default the nominal robot with its drives
# wired as the drives section below: keep the two alike (tests/unit/test_rig.py checks them).
# Same as the vehicle (config/mower.yaml) but for the device endpoints: the drives on vcan0,
# the LiDAR on loopback, GNSS and IMU on the ptys that mower-sim publishes in its device file.
# Site and mission: the orchard lane of config/scenarios/paper_field_1.yaml.
# Time dilation: MOWER_TIME_SCALE=K in the environment of both processes.
drives:
  can: {interface: socketcan, channel: vcan0, bitrate: 500000}
  controller_heartbeat_ms: 100        # our heartbeat; the drives quick-stop when it is lost
  drive_heartbeat_timeout_ms: 500
  nodes:
    - node_id: 1
      profile: zlac8015d
      channels: {1: {wheel: front_left}, 2: {wheel: front_right, invert: true}}
    - node_id: 2
      profile: zlac8015d
      channels: {1: {wheel: rear_left}, 2: {wheel: rear_right, invert: true}}
  wheel: {radius_m: 0.15, gear_ratio: 1.0, counts_per_rev: 4096}
  track_width_m: 0.60
  accel_mps2: 0.5
  decel_mps2: 1.0
lidar:
  bind_address: 127.0.0.1
  bind_port: 2368
  source_address: 127.0.0.1
  source_port: null                   # mower-sim sends from an ephemeral port (the VLP-16: 2368)
gnss:
  port_file: /tmp/mower-sim/devices.json
  must_exist: true
imu:
  port_file: /tmp/mower-sim/devices.json
  must_exist: true
site:
  datum: {lat_deg: 36.2, lon_deg: 117.1, alt_m: 150.0}
  row_origin_enu_m: [0.0, 0.0]
  row_bearing_deg: 0.0
  tree_spacing_m: 2.0
  trunk_radius_m: 0.1
  row_length_m: 25.0
mission:
  passes:
    - {start: [0.0, 0.0], end: [20.0, 0.0]}
  row_width_m: 4.0
  blade: true
  # HIL has no operator: it starts by itself (never after an unclean end) and exits 0 once
  # the row is mowed; the harness points state_dir at each run's own directory
  autostart: true
  on_complete: end
control:
  planner_set: paper_field
