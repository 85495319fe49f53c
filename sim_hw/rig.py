"""The simulated robot's rig: what the simulated robot truly is, apart from what the
controller believes.

The controller reads its own configuration (mower_ctl.config); the simulator reads this, its
own rig file, and never the controller's. Both default to the robot's nominal description
(:data:`mower_base.robot.NOMINAL`), so with the default rig the two agree; a rig file (or a
test's :class:`Rig`) gives the simulated robot another truth: a wheel radius 3% larger, a
LiDAR yawed 1 degree, an antenna 5 cm off, and shows what the controller makes of it.

The sections mirror the controller's keys where they mean the same thing (``drives.wheel``,
``drives.track_width_m``, ``lidar.mount``); the sensor noise figures default to the
emitters' own (sim_hw.lidar_emitter, gnss_emitter, imu_emitter). ``drives`` also holds the
wiring mower-sim puts on its bus: the CAN interface and channel, which drive nodes answer
(their ids, profiles and the wheel of each channel) and whether a blade drive does.
``mower-ctl --sim`` puts both ends on a virtual bus of its own and ignores ``drives.can``.

Example (``mower-sim --rig FILE``, ``mower-ctl --sim --rig FILE``)::

    drives:
      wheel: {radius_m: 0.1545}    # worn tyres: 3% larger than the controller's 0.15
    lidar:
      mount: {yaw_deg: 1.0}        # the LiDAR turned 1 degree to the left
    gnss:
      antenna: {lever_arm_y_m: 0.05}
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import can

from drivers.drive_config import wiring_problems
from drivers.drive_profiles import PROFILES
from mower_base.params import build, load_yaml, param, param_like
from mower_base.robot import (
    NOMINAL,
    WHEEL_NAMES,
    Antenna,
    MountPose,
    NodeWiring,
    Outline,
    Robot,
    Wheel,
)
from sim_hw.gnss_emitter import SIGMA_BY_MODE, CorrectionsModel, GnssSimParams
from sim_hw.imu_emitter import ImuSimParams
from sim_hw.lidar_emitter import RANGE_NOISE_M

CAN_INTERFACES = tuple(sorted(can.interfaces.VALID_INTERFACES))
# a blade drive turns one motor: the profiles with one channel
BLADE_PROFILES = tuple(name for name, p in PROFILES.items() if len(p.channels) == 1)
_GNSS = GnssSimParams()
_CORR = CorrectionsModel()
_IMU = ImuSimParams()


def _nominal(name: str, doc: str) -> Any:
    """A field of :class:`mower_base.robot.Robot` as a rig parameter: the nominal value as the
    default, the same range, the rig's own doc."""
    return param_like(Robot, name, getattr(NOMINAL, name), doc)


@dataclass(frozen=True, slots=True)
class RigCan:
    interface: str = param("socketcan", choices=CAN_INTERFACES, doc="python-can interface")
    channel: str = param("vcan0", doc="python-can channel: vcan0, can0, a virtual bus name")
    bitrate: int = param(
        500_000, ge=10_000, le=1_000_000, doc="bit/s (set by ip link for socketcan)"
    )


@dataclass(frozen=True, slots=True)
class RigBlade:
    node_id: int = param(ge=1, le=127)
    profile: str = param(BLADE_PROFILES[0], choices=BLADE_PROFILES)


@dataclass(frozen=True, slots=True)
class RigDrives:
    """The drives on the bus and the wheels they turn: the object :class:`SimDrives` reads."""

    can: RigCan = param(default_factory=RigCan, doc="the bus the emulated drives are on")
    nodes: tuple[NodeWiring, ...] = param(
        default_factory=lambda: NOMINAL.drives,
        max_items=len(WHEEL_NAMES),
        doc="the wheel drives that answer on the bus",
    )
    blade: RigBlade | None = param(None, doc="a blade motor drive on the bus (None: none)")
    wheel: Wheel = param(default_factory=lambda: NOMINAL.wheel, doc="the true wheels")
    track_width_m: float = _nominal("track_width_m", "the true effective track width")

    def __post_init__(self) -> None:
        problems = wiring_problems(self.nodes, {"blade": self.blade.node_id} if self.blade else {})
        if problems:
            raise ValueError("\n".join(problems))


@dataclass(frozen=True, slots=True)
class RigLidar:
    mount: MountPose = param(
        default_factory=lambda: NOMINAL.lidar_mount, doc="the LiDAR's true pose on the vehicle"
    )
    range_noise_m: float = param(RANGE_NOISE_M, ge=0, le=1, doc="white noise of each range")


@dataclass(frozen=True, slots=True)
class RigGnss:
    antenna: Antenna = param(
        default_factory=lambda: NOMINAL.antenna, doc="the antenna's true place and baseline"
    )
    sigma_by_mode_m: Mapping[str, float] = param(
        default_factory=lambda: MappingProxyType(dict(_GNSS.sigma_by_mode_m)),
        ge=0,
        le=100,
        keys={"choices": tuple(SIGMA_BY_MODE)},
        doc="horizontal position noise (1 sigma) per fix mode; a mode not given: no noise",
    )
    heading_sigma_deg: float = param(
        _GNSS.heading_sigma_deg, ge=0, le=45, doc="dual-antenna heading noise (1 sigma)"
    )
    # with corrections (mower-ctl --sim's caster): the fix follows their age
    rtk_float_after_s: float = param(
        _CORR.rtk_float_after_s, gt=0, le=600, doc="corrections older: RTK float"
    )
    dgps_after_s: float = param(_CORR.dgps_after_s, gt=0, le=3600, doc="older still: DGPS")
    single_after_s: float = param(_CORR.single_after_s, gt=0, le=3600, doc="older: single")
    refix_s: float = param(
        _CORR.refix_s, ge=0, le=600, doc="fresh again after a loss: float this long, then fixed"
    )

    def __post_init__(self) -> None:
        if not self.rtk_float_after_s <= self.dgps_after_s <= self.single_after_s:
            raise ValueError("rtk_float_after_s <= dgps_after_s <= single_after_s")

    @property
    def corrections(self) -> CorrectionsModel:
        return CorrectionsModel(
            self.rtk_float_after_s, self.dgps_after_s, self.single_after_s, self.refix_s
        )


@dataclass(frozen=True, slots=True)
class RigImu:
    yaw_offset_deg: float = _nominal("imu_yaw_offset_deg", "reported yaw minus vehicle yaw")
    gyro_bias_radps: float = param(_IMU.gyro_bias_radps, ge=-1, le=1, doc="constant z bias")
    gyro_noise_radps: float = param(_IMU.gyro_noise_radps, ge=0, le=1, doc="white, per sample")
    accel_noise_mps2: float = param(_IMU.accel_noise_mps2, ge=0, le=10, doc="white, per sample")
    yaw_error_sigma_deg: float = param(
        _IMU.yaw_error_sigma_deg, ge=0, le=90, doc="slow (Gauss-Markov) error of the yaw"
    )
    yaw_noise_deg: float = param(_IMU.yaw_noise_deg, ge=0, le=90, doc="white noise of the yaw")


@dataclass(frozen=True, slots=True)
class Rig:
    """The simulated robot (``Rig()``: the nominal one)."""

    drives: RigDrives = param(default_factory=RigDrives, doc="wheels, track and the drives' bus")
    lidar: RigLidar = param(default_factory=RigLidar, doc="VLP-16")
    gnss: RigGnss = param(default_factory=RigGnss, doc="RTK GNSS receiver")
    imu: RigImu = param(default_factory=RigImu, doc="WitMotion IMU")
    outline: Outline = param(
        default_factory=lambda: NOMINAL.outline, doc="the body: collisions are of this outline"
    )


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig file (the strict loader of mower_base.params); ConfigError
    lists every problem, each with the file and the key."""
    return build(Rig, load_yaml(path), str(path))
