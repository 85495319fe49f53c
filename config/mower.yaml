# Vehicle configuration (mower-ctl on the robot).
drives:
  can: {interface: socketcan, channel: can0, bitrate: 500000}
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
  track_width_m: 0.60                 # effective, for skid steer
  accel_mps2: 0.5
  decel_mps2: 1.0
lidar:                                # docs/deploy.md, section 5
  bind_address: 192.168.1.100         # this computer on the LiDAR's network (never 0.0.0.0)
  source_address: 192.168.1.201       # the VLP-16 (its factory address)
  source_port: 2368                   # the VLP-16 sends its data from its data port
