# Vehicle configuration (mower-ctl on the robot): a complete example, installed as
# /etc/mower-ctl/mower.yaml. docs/deploy.md, step 5, walks through it in commissioning order.
#
# Every value marked CHANGEME is this vehicle's or this site's own: `mower-ctl check-config
# --vehicle /etc/mower-ctl/mower.yaml` (and the service itself) refuses the file, naming each
# key, until all are set. Keys left out keep the embedded defaults, except the site and the
# mission, which a vehicle's file must give. Every key, its unit, range and default:
#   mower-ctl config --dump            (the defaults)
#   mower-ctl config --dump FILE       (this file's values and the defaults for the rest)

# ---- devices ------------------------------------------------------------------------------
drives:                               # CANopen CiA 402 drives on SocketCAN (mower-ctl-can0.service)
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
  # blade: {node_id: 3, profile: cia402, rpm: 3000}   # the cutting motor, if on the bus

lidar:                                # the VLP-16 over UDP
  bind_address: 192.168.1.100         # this computer on the LiDAR's network (never 0.0.0.0)
  bind_port: 2368                     # the VLP-16's data port
  source_address: 192.168.1.201       # the VLP-16 (its factory address)
  source_port: 2368                   # the VLP-16 sends its data from its data port
  mount:                              # the sensor's pose in the vehicle frame (x forward, y left,
    x_m: CHANGEME                     # z up) from the reference point (between the axles, on
    y_m: CHANGEME                     # the ground): measure it on this vehicle
    z_m: CHANGEME
    roll_deg: 0.0
    pitch_deg: 0.0                    # positive tilts the beams down
    yaw_deg: 0.0

perception:
  overhead_m: CHANGEME                # returns higher pass over the vehicle (m): its highest
                                      # part (LiDAR, mast, antenna) + 0.12 m at least

gnss:                                 # the RTK receiver: NMEA (GGA, GST, HDT/THS) over serial
  port: /dev/gnss                     # the udev name (systemd/99-mower-ctl.rules)
  baud: 115200
  lever_arm_x_m: CHANGEME             # the antenna, forward of the reference point (m)
  lever_arm_y_m: CHANGEME             # the antenna, left of the reference point (m)
  heading_offset_deg: 0.0             # dual antenna: reported heading minus vehicle heading
  use_heading: true

imu:                                  # the WitMotion IMU over serial
  port: /dev/imu                      # the udev name (systemd/99-mower-ctl.rules)
  baud: 115200
  yaw_offset_deg: 0.0                 # IMU yaw minus vehicle yaw (its mounting)
  use_yaw: false                      # a 6-axis IMU: its yaw is relative, do not fuse it

# RTK corrections from a caster (docs/deploy.md, "RTK corrections (NTRIP)"); without them the
# receiver never reaches RTK fixed and the blade never runs. Uncomment and set the caster, or
# feed the receiver from a base station radio of your own instead.
# ntrip:
#   url: ntrip://USER@caster.example.net:2101/MOUNTPOINT
#   password_file: /etc/mower-ctl/ntrip-password

# ---- the site -----------------------------------------------------------------------------
site:                                 # the orchard: a local frame at the datum, the row in it
  datum:                              # a surveyed point, or the receiver's averaged RTK fix
    lat_deg: CHANGEME                 # (mower-ctl site record-row-end prints one: step 5)
    lon_deg: CHANGEME
    alt_m: CHANGEME                   # ellipsoidal height (m)
  row_origin_enu_m: CHANGEME          # [east, north] of the row's start from the datum (m)
  row_bearing_deg: CHANGEME           # the row's direction, clockwise from north
  row_length_m: CHANGEME              # from the row's start to its end (m)
  tree_spacing_m: 2.0                 # trunks along the row
  trunk_radius_m: 0.1
  ground_slope_deg: 0.0               # along the row

# ---- the mission --------------------------------------------------------------------------
mission:
  row_width_m: CHANGEME               # between the two tree rows (m)
  passes:                             # driven in turn; row frame (s along, d left) in metres,
    - {start: CHANGEME, end: CHANGEME}  # or start_wgs84/end_wgs84: [lat_deg, lon_deg]
  blade: true                         # mow while driving (the blade interlock still applies)
  autostart: false                    # wait IDLE for an operator's start
  on_complete: idle                   # after the last pass: idle, or end (the service exits 0)
  state_dir: /var/lib/mower-ctl       # the unit's StateDirectory

# ---- the operator interface ---------------------------------------------------------------
operator:                             # MQTT (docs/operator.md); empty broker_url: no link
  broker_url: ""                      # e.g. mqtts://mower1@192.168.1.10:8883
  robot_id: mower1                    # topics mower/<robot_id>/...
  password_file: ""                   # else $MOWER_MQTT_PASSWORD_FILE (never the password here)
  ca_file: ""                         # mqtts: the CA that signed the broker
  link_policy: continue               # or pause: no broker for link_timeout_s -> pause
  discovery: true                     # Home Assistant MQTT discovery

# ---- the black box (docs/recording.md) ----------------------------------------------------
recording:
  enabled: true                       # raw inputs and decisions as MCAP, always on
  directory: /var/lib/mower-ctl/recordings
  segment_s: 60.0                     # a file a minute
  ring_s: 1200.0                      # the last 20 minutes (a fault's segments are kept)
  disk_budget_mb: 4096.0
