# Simulation configuration (mower-ctl --sim): the drives are sim_hw emulators on a virtual bus.
drives:
  can: {interface: virtual, channel: mower_sim, bitrate: 500000}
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
  blade: {node_id: 3, profile: cia402, rpm: 3000}   # the cutting motor, behind the interlock
