# One obstacle for the lockstep block (test_block.geojson), in the frame of its first lane
# (R1-R2): s along it from its start, d to the left. d = 2.8 m is the middle of the next lane
# (R2-R3), on its middle pass. The row width only bounds d here.
name: test block obstacle
row: {width_m: 8.0}
obstacles:
  - {at: [3.0, 2.8], radius_m: 0.1, height_m: 0.6}
