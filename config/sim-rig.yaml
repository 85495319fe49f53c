# The simulated robot of mower-ctl --sim (sim_hw/rig.py): what it truly is, while config/sim.yaml
# says what the controller believes. Unset keys are the nominal robot's (mower_base/robot.py),
# as the controller's defaults are; here only the blade drive config/sim.yaml wires is added.
# The drives' bus is the lockstep runner's own virtual channel (drives.can is not read).
drives:
  blade: {node_id: 3, profile: cia402}
