"""What the drive set writes to a drive in PRE-OPERATIONAL, as a list of SDO writes (pure).

In this order: the drive's producer heartbeat (0x1017), its consumer heartbeat on the
controller (0x1016:1), quick stop when that heartbeat is lost (0x6007 = 3), profile velocity
mode (0x6060 = 3); per channel the ramps (0x6083/0x6084, from the wheel accelerations, or
:data:`BLADE_RAMP_RPM_PER_S` for the blade's motor) and a zero target (0x60FF); then every
PDO, receive and transmit, by :func:`drivers.cia402.pdo.mapping_writes`.
"""

from __future__ import annotations

from drivers import canopen_codec as co
from drivers.cia402 import pdo
from drivers.cia402.heartbeat import consumer_value
from drivers.cia402.pdo import SdoWrite
from drivers.drive_config import DrivesConfig
from drivers.drive_profiles import DriveProfile

BLADE_RAMP_RPM_PER_S = 3000.0  # spin-up and braking of the blade motor


def setup_writes(
    cfg: DrivesConfig, node_id: int, profile: DriveProfile, *, blade: bool = False
) -> list[SdoWrite]:
    """The SDO writes that configure drive ``node_id`` for the ``drives`` section ``cfg``."""
    units = cfg.units
    cpr = units.counts_per_rev
    out = [
        SdoWrite(co.OD_PRODUCER_HEARTBEAT, 0, cfg.drive_heartbeat_period_ms, 2),
        SdoWrite(
            co.OD_CONSUMER_HEARTBEAT,
            1,
            consumer_value(cfg.controller_node_id, cfg.consumer_timeout_ms),
            4,
        ),
        SdoWrite(co.OD_ABORT_CONNECTION, 0, co.ABORT_CONNECTION_QUICK_STOP, 2, signed=True),
        SdoWrite(co.OD_MODES, 0, co.MODE_PROFILE_VELOCITY, 1, signed=True),
    ]
    if blade:  # the blade ramps in rpm/s
        accel_rpm_s = decel_rpm_s = BLADE_RAMP_RPM_PER_S
    else:
        accel_rpm_s = units.mps_to_rpm(cfg.accel_mps2)
        decel_rpm_s = units.mps_to_rpm(cfg.decel_mps2)
    accel = profile.accel_value(accel_rpm_s, cpr)
    decel = profile.accel_value(decel_rpm_s, cpr)
    for sub in profile.subindices:
        out.append(SdoWrite(co.OD_PROFILE_ACCEL, sub, accel, 4))
        out.append(SdoWrite(co.OD_PROFILE_DECEL, sub, decel, 4))
        out.append(SdoWrite(co.OD_TARGET_VELOCITY, sub, 0, 4, signed=True))
    rpdo, tpdo = profile.rpdo_maps(), profile.tpdo_maps()
    for number in pdo.PDO_NUMBERS:
        for rx, maps in ((True, rpdo), (False, tpdo)):
            out += pdo.mapping_writes(
                node_id,
                rx=rx,
                number=number,
                pdo_map=maps.get(number),
                event_timer_ms=cfg.feedback_period_ms,
            )
    return out
