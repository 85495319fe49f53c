"""The parts of a CANopen CiA 402 drive set, one job each (:class:`drivers.motors.DriveSet`
composes them; the emulated drives of ``sim_hw.drives`` use the pure ones for their end).

Pure (words, frames, state and time given by the caller; no bus):

- ``sdo``: one expedited SDO transfer of the client, request to answer;
- ``pdo``: the PDO maps, their parameter objects, the CiA 301 mapping procedure as SDO writes;
- ``state_machine``: the CiA 402 power states, the drive's transitions and the controller's
  enable walk and fault reset;
- ``heartbeat``: the producer's schedule and the consumer's supervision;
- ``setup``: what the drive set writes to a drive in PRE-OPERATIONAL;
- ``node``: what the drive set knows of one node, fed frame by frame;
- ``health``: the health report from those nodes.

Transports (they touch the bus; the simulator never imports them): ``link``, send, drain,
wait and the SDO client, one transfer at a time; ``startup``, the blocking bring-up of the
nodes, from boot to OPERATION ENABLED.

The frame codec is :mod:`drivers.canopen_codec`, the motor units of each drive
:mod:`drivers.drive_profiles`, the wheels (sides, signs, ground units) :mod:`drivers.wheels`,
the configuration section :mod:`drivers.drive_config`.
"""
