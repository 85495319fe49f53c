"""The robot's nominal description: its geometry, its sensors' mounting, its drives' wiring.

One statement of what the robot is by design, on the ground floor, so that the controller's
configuration (what the controller believes) and the simulator's rig (what the simulated
robot truly is, ``sim_hw/rig.py``) both take their defaults from here and no number is
written twice. A calibrated vehicle overrides the controller's values in its configuration
file; a test overrides the rig's to give the simulated robot a different truth.

Vehicle frame: x forward, y left, z up from the ground contact; origin at the reference point
(the middle of the axle line, the point the pose filter reports). Angles in degrees.

``NOMINAL`` is the robot as designed: six wheel positions, two ZLAC8015D dual-channel drives
(node 1 the front wheels, node 2 the rear; the right motors mounted mirrored), a VLP-16
0.4 m ahead of the reference point at 0.9 m, the GNSS antenna over the reference point.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from mower_base.params import param

# Where a wheel can be and its side; the sides' wheels share that side's command (skid steer).
# The rules that follow from the side are drivers/wheels.py's.
LEFT, RIGHT = "left", "right"
WHEEL_SIDES: Mapping[str, str] = MappingProxyType(
    {
        "front_left": LEFT,
        "middle_left": LEFT,
        "rear_left": LEFT,
        "front_right": RIGHT,
        "middle_right": RIGHT,
        "rear_right": RIGHT,
    }
)
WHEEL_NAMES = tuple(WHEEL_SIDES)


@dataclass(frozen=True, slots=True)
class Wheel:
    radius_m: float = param(0.15, ge=0.02, le=1.0, doc="rolling radius")
    gear_ratio: float = param(1.0, ge=0.01, le=1000, doc="motor revolutions per wheel revolution")
    counts_per_rev: int = param(4096, ge=1, le=1 << 24, doc="encoder counts per motor rev")


@dataclass(frozen=True, slots=True)
class MountPose:
    """The LiDAR's pose in the vehicle frame (x forward, y left, z up from the ground contact)."""

    x_m: float = param(0.4, ge=-5, le=5)
    y_m: float = param(0.0, ge=-5, le=5)
    z_m: float = param(0.9, ge=0, le=5)
    roll_deg: float = param(0.0, ge=-30, le=30)
    pitch_deg: float = param(0.0, ge=-30, le=30)
    yaw_deg: float = param(0.0, ge=-180, le=180)


@dataclass(frozen=True, slots=True)
class Antenna:
    """The GNSS antenna (dual-antenna receiver: its primary antenna and baseline)."""

    lever_arm_x_m: float = param(0.0, ge=-5, le=5, doc="antenna position, forward of reference")
    lever_arm_y_m: float = param(0.0, ge=-5, le=5, doc="antenna position, left of reference")
    heading_offset_deg: float = param(
        0.0, ge=-180, le=180, doc="reported dual-antenna heading minus vehicle heading (cw)"
    )


@dataclass(frozen=True, slots=True)
class Outline:
    """The body's outline: a rectangle around the reference point."""

    front_m: float = param(0.5, gt=0, le=5, doc="reference point to the front bumper")
    rear_m: float = param(0.35, ge=0, le=5, doc="reference point to the rear bumper")
    half_width_m: float = param(0.33, gt=0, le=2.5, doc="centre line to the widest side")


@dataclass(frozen=True, slots=True)
class ChannelWiring:
    """One drive channel: the wheel it turns and which way."""

    wheel: str = param(choices=WHEEL_NAMES, doc="the wheel this channel turns")
    invert: bool = param(False, doc="motor positive turns this wheel backwards")


@dataclass(frozen=True, slots=True)
class NodeWiring:
    """One CANopen motor drive: its node id, its profile (``drivers.drive_profiles``; the
    rules of a wiring are ``drivers.drive_config.wiring_problems``) and which wheel each of
    its channels turns."""

    node_id: int = param(ge=1, le=127, doc="CANopen node id of the drive")
    profile: str = param(doc="the drive's profile: zlac8015d (two channels), cia402 (one)")
    channels: Mapping[int, ChannelWiring] = param(
        keys={"ge": 1, "le": 2}, max_items=2, doc="drive channel -> wheel"
    )


def _nominal_drives() -> tuple[NodeWiring, ...]:
    def node(node_id: int, left: str, right: str) -> NodeWiring:
        chans = {1: ChannelWiring(left), 2: ChannelWiring(right, invert=True)}
        return NodeWiring(node_id, "zlac8015d", MappingProxyType(chans))

    return (node(1, "front_left", "front_right"), node(2, "rear_left", "rear_right"))


@dataclass(frozen=True, slots=True)
class Robot:
    wheel: Wheel = param(default_factory=Wheel)
    track_width_m: float = param(0.60, ge=0.1, le=5.0, doc="effective, for skid steer")
    lidar_mount: MountPose = param(default_factory=MountPose)
    antenna: Antenna = param(default_factory=Antenna)
    imu_yaw_offset_deg: float = param(
        0.0, ge=-180, le=180, doc="IMU yaw minus vehicle yaw (ccw): its mounting"
    )
    outline: Outline = param(default_factory=Outline)
    drives: tuple[NodeWiring, ...] = param(
        default_factory=_nominal_drives, max_items=len(WHEEL_NAMES), doc="the wheel drives"
    )


NOMINAL = Robot()
