"""The simulated orchard with all its devices: the other end of every controller driver.

``SimOrchard.step(t_from, t_to)`` advances the drive emulators, moves the vehicle with their
wheel speeds, and writes what the devices would send in that interval: VLP-16 packets to
the LiDAR address (loopback), NMEA and WitMotion bytes to ptys, TPDOs and heartbeats on the
CAN bus. It also keeps the truth (path, collisions of the real footprint, row crossings)
for the run's summary, and plays the injected faults. It never uses the controller's core,
nor its configuration: the robot in the orchard is the rig's (sim_hw/rig.py), what the
simulated robot truly is, which a test may make differ from what the controller believes.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mower_base.robot import Outline
from sim_hw.canopy import Crowns, canopy_of
from sim_hw.columns import Columns
from sim_hw.drives import SimDrives
from sim_hw.gnss_emitter import Degradation, GnssEmitter, GnssSimParams
from sim_hw.imu_emitter import ImuEmitter, ImuSimParams
from sim_hw.lidar_emitter import LidarEmitter, SensorPose
from sim_hw.pty_device import PtyDevice, write_device_paths
from sim_hw.rig import Rig
from sim_hw.state import TrueState
from sim_hw.vehicle import SkidSteerVehicle
from sim_hw.world import KIND_CROWN, KIND_OBSTACLE, KIND_PERSON, OrchardWorld, Solid

FAULT_KINDS = (
    "lidar-silence",
    "lidar-blind",
    "lidar-flood",
    "gnss-loss",
    "rtk-float",
    "gnss-jump",
    "gnss-implausible",
    "imu-silence",
    "drive-heartbeat",
    "drive-fault",
    "person",
)
PERSON_RADIUS_M = 0.25
PERSON_HEIGHT_M = 1.7
PERSON_AHEAD_M = 2.0
PERSON_STAY_S = 10.0
# a person fault ends with the person stepping out of the robot's way, square to its heading
# (to their own side of it, else its left), then gone: a person does not vanish from where
# they stood (the obstacle memory holds what drops out of the scans near the robot,
# docs/architecture.md)
PERSON_WALK_MPS = 1.2
PERSON_LEAVE_S = 4.0
LIDAR_FLOOD_COPIES = 10  # lidar-flood: every packet 10 times, from the sensor's address
GNSS_JUMP_M = 0.5  # gnss-jump: fixes that agree with one another, this far ahead along the row
_FOREVER = 1e9
_KIND_NAMES = {KIND_OBSTACLE: "obstacle", KIND_PERSON: "person"}
_SECONDS = r"(\d+(?:\.\d*)?|\.\d+)"  # a plain decimal number: no sign, exponent, nan or inf
# How long a fault lasts without +D: a person walks away, an over-current trips the drive once
# (the drive stays in FAULT until a reset); every other fault lasts to the end of the run.
DEFAULT_DURATION_S = {"person": PERSON_STAY_S, "drive-fault": 0.0}


@dataclass(frozen=True, slots=True)
class Fault:
    kind: str
    t_s: float
    duration_s: float = _FOREVER

    @staticmethod
    def parse(text: str) -> Fault:
        """``KIND@T`` or ``KIND@T+D``: at T seconds of simulation time, for D seconds.

        ``drive-heartbeat``: the drive neither sends nor answers for D s, then is back;
        ``drive-fault``: its over-current cause lasts D s (a reset before then is refused);
        either way the controller stays in FAULT until the operator's reset."""
        m = re.fullmatch(rf"([a-z-]+)@{_SECONDS}(?:\+{_SECONDS})?", text.strip())
        kinds = ", ".join(FAULT_KINDS)
        if not m:
            raise ValueError(
                f"--fault {text!r}: expected KIND@T or KIND@T+D (T >= 0 and D > 0, seconds "
                f"of simulation time, plain decimals) with KIND one of {kinds}"
            )
        kind, t_s = m.group(1), float(m.group(2))
        if kind not in FAULT_KINDS:
            raise ValueError(f"--fault {text!r}: unknown kind {kind!r}; one of {kinds}")
        given = float(m.group(3)) if m.group(3) else None
        if not math.isfinite(t_s) or (given is not None and not 0 < given < math.inf):
            raise ValueError(f"--fault {text!r}: T must be finite and >= 0, D finite and > 0")
        return Fault(kind, t_s, DEFAULT_DURATION_S.get(kind, _FOREVER) if given is None else given)

    @property
    def t_end_s(self) -> float:
        return self.t_s + self.duration_s


@dataclass(frozen=True, slots=True)
class Footprint:
    """The vehicle's real outline (the rig's ``outline``): a rectangle around the reference
    point (axle centre)."""

    front_m: float
    rear_m: float
    half_width_m: float

    @classmethod
    def of(cls, outline: Outline) -> Footprint:
        return cls(outline.front_m, outline.rear_m, outline.half_width_m)

    def distances_to(
        self, px: np.ndarray, py: np.ndarray, x: float, y: float, yaw: float
    ) -> np.ndarray:
        """Distance from each point (px[i], py[i]) to the rectangle of a vehicle at (x, y,
        yaw); 0 inside."""
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = px - x, py - y
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        ex = np.maximum(np.maximum(lx - self.front_m, -self.rear_m - lx), 0.0)
        ey = np.maximum(np.abs(ly) - self.half_width_m, 0.0)
        return np.hypot(ex, ey)


TRUTH_FIELDS = [("t_s", "f8"), ("s_m", "f8"), ("d_m", "f8"), ("yaw_rad", "f8")]


@dataclass
class Truth:
    """The true path, one row per step (32 bytes: 1.6 kB per simulated second at 50 Hz),
    and what happened along it."""

    track: Columns = field(default_factory=lambda: Columns(TRUTH_FIELDS))
    collisions: list[dict] = field(default_factory=list)
    row_crossings: int = 0
    min_clearance_m: float = math.inf  # to objects and people
    min_person_clearance_m: float = math.inf  # footprint to a person's surface
    max_yaw_rate_radps: float = 0.0
    path_length_m: float = 0.0
    _in_collision: set = field(default_factory=set)
    _outside_row: bool = False
    _last_xy: tuple[float, float] | None = None

    @property
    def t_s(self) -> np.ndarray:
        return self.track.column("t_s")

    @property
    def sd(self) -> np.ndarray:
        """(N, 2) row-frame positions of the vehicle reference point."""
        return np.column_stack([self.track.column("s_m"), self.track.column("d_m")])

    @property
    def yaw_rad(self) -> np.ndarray:
        return self.track.column("yaw_rad")


class SimOrchard:
    """A scenario's world with its virtual devices, stepped by the simulation clock."""

    def __init__(
        self,
        scenario: Any,
        rig: Rig,
        *,
        lidar_target: tuple[str, int],
        device_file: str | Path,
        start_sd: tuple[float, float] | None = None,
        faults: tuple[Fault, ...] = (),
        seed: int = 0,
        drive_boot_delay_s: dict[int, float] | None = None,
        corrections: bool = False,
        world: OrchardWorld | None = None,
    ):
        """The world of ``scenario`` with the robot of ``rig`` in it (sim_hw/rig.py: its true
        wheels, track, LiDAR mount, antenna, noise, outline, and the drives on its bus).
        ``corrections``: the receiver's fix follows the RTCM corrections it is sent (the rig's
        ages, sim_hw/gnss_emitter.py); otherwise it is RTK fixed without any. ``world``: the
        orchard itself (a whole block's trunks and obstacles) instead of the scenario's lane;
        its frame places the scenario's start."""
        self.scenario = scenario
        self.rig = rig
        self.faults = tuple(faults)
        self.footprint = Footprint.of(rig.outline)
        base = world if world is not None else OrchardWorld.from_scenario(scenario)
        w = scenario.world
        base = base.scattered(w.trunk_scatter_m, w.trunk_scatter_seed)
        canopy = canopy_of(scenario)  # the crowns over the trunks, or open sky
        # people walking along the row (ObstacleSpec.walk_mps): their index in the base world,
        # the scenario's obstacles last before the crowns
        n0 = len(base.solids) - len(scenario.obstacles)
        self._walkers = [
            (n0 + i, ob.walk_mps)
            for i, ob in enumerate(scenario.obstacles)
            if ob.walk_mps and world is None
        ]
        if canopy is not None and canopy.lidar_sees_crowns:
            base = OrchardWorld(base.frame, [*base.solids, *crown_solids(base, canopy)],
                                base.ground_slope_deg)  # fmt: skip
        self.base_world = base
        self.world = self.base_world
        self.frame = self.base_world.frame
        datum = (w.datum.lat_deg, w.datum.lon_deg, w.datum.alt_m)
        s0, d0 = start_sd if start_sd is not None else scenario.start
        x0, y0 = self.frame.to_enu(s0, d0)
        self.vehicle = SkidSteerVehicle(
            track_width_m=rig.drives.track_width_m,
            x_m=float(x0),
            y_m=float(y0),
            yaw_rad=self.frame.yaw_rad,
        )
        self.mount = rig.lidar.mount
        self.lidar = LidarEmitter(
            self.world, target=lidar_target, seed=seed, range_noise_m=rig.lidar.range_noise_m
        )
        mode = {
            "gnss-loss": "silent",
            "rtk-float": "rtk_float",
            "gnss-jump": None,
            "gnss-implausible": "implausible",
        }
        jump = (
            GNSS_JUMP_M * math.cos(self.frame.yaw_rad),
            GNSS_JUMP_M * math.sin(self.frame.yaw_rad),
        )
        gnss_schedule = tuple(
            Degradation(
                f.t_s,
                f.t_end_s,
                mode[f.kind],
                offset_enu_m=jump if f.kind == "gnss-jump" else (0.0, 0.0),
            )
            for f in self.faults
            if f.kind in mode
        )
        self.gnss_dev = PtyDevice(Path(device_file).parent / "gnss")
        self.imu_dev = PtyDevice(Path(device_file).parent / "imu")
        g, a = rig.gnss, rig.gnss.antenna
        self.gnss = GnssEmitter(
            GnssSimParams(
                datum=datum,
                schedule=gnss_schedule,
                lever_arm_m=(a.lever_arm_x_m, a.lever_arm_y_m),
                heading_offset_deg=a.heading_offset_deg,
                sigma_by_mode_m=dict(g.sigma_by_mode_m),
                heading_sigma_deg=g.heading_sigma_deg,
                seed=seed + 1,
                corrections=g.corrections if corrections else None,
                canopy=canopy,
                crowns=None if canopy is None else Crowns.over(self._trunks_xy_m(), canopy),
            ),
            self.gnss_dev,
        )
        imu_silent = tuple((f.t_s, f.t_end_s) for f in self.faults if f.kind == "imu-silence")
        i = rig.imu
        self.imu = ImuEmitter(
            ImuSimParams(
                yaw_offset_deg=i.yaw_offset_deg,
                gyro_bias_radps=i.gyro_bias_radps,
                gyro_noise_radps=i.gyro_noise_radps,
                accel_noise_mps2=i.accel_noise_mps2,
                yaw_error_sigma_deg=i.yaw_error_sigma_deg,
                yaw_noise_deg=i.yaw_noise_deg,
                silent=imu_silent,
                seed=seed + 2,
            ),
            self.imu_dev,
        )
        self.drives = SimDrives(rig.drives, seed=seed + 3, boot_delay_s=drive_boot_delay_s)
        self.device_file = write_device_paths(
            device_file, {"gnss": self.gnss_dev.device_path, "imu": self.imu_dev.device_path}
        )
        self.truth = Truth()
        self.t_s = 0.0
        self._person: Solid | None = None
        self._leaving: tuple[float, float, float] | None = None  # since, heading's cos, sin
        # the person faults' truth: [appeared at, left at (inf while there), x, y] (ENU)
        self.person_history: list[list[float]] = []
        self._done_faults: set[int] = set()
        self._ended_faults: set[int] = set()
        self._record(0.0)

    # ------------------------------------------------------------------ state

    def true_state(self) -> TrueState:
        v = self.vehicle
        return TrueState(v.x_m, v.y_m, v.yaw_rad, v.speed_mps, v.yaw_rate_radps)

    def true_row_pose(self) -> tuple[float, float, float]:
        s, d = self.frame.from_enu(self.vehicle.x_m, self.vehicle.y_m)
        return float(s), float(d), self.vehicle.yaw_rad - self.frame.yaw_rad

    def _sensor_pose(self) -> SensorPose:
        v = self.vehicle
        z = float(self.world.ground_height(v.x_m, v.y_m))
        slope = math.radians(self.scenario.world.ground_slope_deg)
        # pitch of the vehicle on the slope along its heading (nose up going up the slope)
        pitch = -math.atan(math.tan(slope) * math.cos(v.yaw_rad - self.frame.yaw_rad))
        return SensorPose.from_vehicle(v.x_m, v.y_m, z, v.yaw_rad, self.mount, pitch_rad=pitch)

    # ------------------------------------------------------------------ faults

    def _apply_faults(self, t: float) -> None:
        for k, f in enumerate(self.faults):
            if f.kind == "person":
                if f.t_s <= t < f.t_end_s and self._person is None and k not in self._done_faults:
                    self._done_faults.add(k)
                    v = self.vehicle
                    px = v.x_m + PERSON_AHEAD_M * math.cos(v.yaw_rad)
                    py = v.y_m + PERSON_AHEAD_M * math.sin(v.yaw_rad)
                    self._person = self._standing(
                        px, py, PERSON_RADIUS_M, PERSON_HEIGHT_M, KIND_PERSON, False
                    )
                    self._set_world([*self.base_world.solids, self._person])
                    self.person_history.append([t, math.inf, px, py])
                elif t >= f.t_end_s and self._person is not None:
                    self._leave(t)
                continue
            if t < f.t_s or f.kind not in ("drive-heartbeat", "drive-fault"):
                continue
            node = next(iter(self.drives.nodes()))
            if k not in self._done_faults:
                self._done_faults.add(k)
                if f.kind == "drive-fault":
                    node.inject_overcurrent(lasts_s=f.duration_s)
                else:
                    node.disconnect()
            elif f.kind == "drive-heartbeat" and t >= f.t_end_s and k not in self._ended_faults:
                self._ended_faults.add(k)
                node.reconnect()

    def _leave(self, t: float) -> None:
        """The person fault's person steps out of the way (PERSON_WALK_MPS for PERSON_LEAVE_S),
        then is gone; ``person_history`` has them leave when they start to walk."""
        p = self._person
        if self._leaving is None:
            self.person_history[-1][1] = t
            v = self.vehicle
            lx, ly = -math.sin(v.yaw_rad), math.cos(v.yaw_rad)  # the robot's left
            side = -1.0 if (p.x_m - v.x_m) * lx + (p.y_m - v.y_m) * ly < 0 else 1.0
            self._leaving = (t, side * lx, side * ly)
        since, ux, uy = self._leaving
        if t - since >= PERSON_LEAVE_S:
            self._person, self._leaving = None, None
            self._set_world(list(self.base_world.solids))
            return
        x0, y0 = self.person_history[-1][2], self.person_history[-1][3]
        walked = PERSON_WALK_MPS * (t - since)
        self._person = self._standing(
            x0 + walked * ux, y0 + walked * uy, p.radius_m, PERSON_HEIGHT_M, KIND_PERSON, False
        )
        self._set_world([*self.base_world.solids, self._person])

    def _standing(
        self, x: float, y: float, radius_m: float, height_m: float, kind: str, box: bool
    ) -> Solid:
        """A solid standing on the ground at ENU (x, y), its row-frame place with it."""
        s, d = self.frame.from_enu(x, y)
        z0 = float(self.base_world.ground_height(x, y))
        return Solid(float(x), float(y), radius_m, z0, z0 + height_m, kind, box, float(s), float(d))

    def _trunks_xy_m(self) -> np.ndarray:
        """(N, 2) ENU centres of the trees (the canopy's crowns stand over them)."""
        return np.array([(t.x_m, t.y_m) for t in self.base_world.trunks]).reshape(-1, 2)

    def _walk(self, t: float) -> None:
        """The walking people where they are at ``t``: along the row at their speed."""
        solids = list(self.base_world.solids)
        for k, v_mps in self._walkers:
            o = solids[k]
            x, y = self.frame.to_enu(o.s_m + v_mps * t, o.d_m)
            solids[k] = self._standing(x, y, o.radius_m, o.z1_m - o.z0_m, o.kind, o.box)
        self._set_world(solids if self._person is None else [*solids, self._person])

    def _set_world(self, solids: list[Solid]) -> None:
        self.world = OrchardWorld(self.frame, solids, self.base_world.ground_slope_deg)
        self.lidar.world = self.world

    def _active(self, kind: str, t: float) -> bool:
        return any(f.kind == kind and f.t_s <= t < f.t_end_s for f in self.faults)

    def lidar_silent(self, t: float) -> bool:
        return self._active("lidar-silence", t)

    # ------------------------------------------------------------------ stepping

    def step(self, t_from: float, t_to: float) -> None:
        dt = t_to - t_from
        if dt <= 0:
            return
        self._apply_faults(t_from)
        if self._walkers:
            self._walk(t_from)
        pose_from = self._sensor_pose()
        self.drives.step(dt)
        self.vehicle.step_drives(dt, self.drives)
        pose_to = self._sensor_pose()
        st = self.true_state()
        self.gnss.step(t_from, t_to, st)
        self.imu.step(t_from, t_to, st)
        if self.lidar_silent(t_from):
            self.lidar.next_packet = math.ceil(t_to / self.lidar.packet_time_s - 1e-9)
        else:
            self.lidar.blind = self._active("lidar-blind", t_from)
            self.lidar.copies = LIDAR_FLOOD_COPIES if self._active("lidar-flood", t_from) else 1
            self.lidar.step(t_from, t_to, pose_from, pose_to)
        self.t_s = t_to
        self._record(t_to)

    def _record(self, t: float) -> None:
        tr, v, fp = self.truth, self.vehicle, self.footprint
        s, d = self.frame.from_enu(v.x_m, v.y_m)
        if tr._last_xy is not None:
            tr.path_length_m += math.hypot(v.x_m - tr._last_xy[0], v.y_m - tr._last_xy[1])
        tr._last_xy = (v.x_m, v.y_m)
        tr.track.append(t, float(s), float(d), v.yaw_rad)
        tr.max_yaw_rate_radps = max(tr.max_yaw_rate_radps, abs(v.yaw_rate_radps))
        half = self.frame.width_m / 2.0
        outside = abs(float(d)) >= half
        if outside and not tr._outside_row:
            tr.row_crossings += 1
        tr._outside_row = outside
        cols = self.world.solid_columns  # x, y, radius, z0, z1, kind, box
        if not cols.shape[1]:
            return
        gaps = fp.distances_to(cols[0], cols[1], v.x_m, v.y_m, v.yaw_rad) - cols[2]
        person = cols[5] == KIND_PERSON
        obstacle = person | (cols[5] == KIND_OBSTACLE)
        if obstacle.any():
            tr.min_clearance_m = min(tr.min_clearance_m, float(gaps[obstacle].min()))
        if person.any():
            tr.min_person_clearance_m = min(tr.min_person_clearance_m, float(gaps[person].min()))
        touching = set(np.flatnonzero((gaps <= 0.0) & self.world.solid_mask).tolist())
        if not touching and not tr._in_collision:
            return
        for i, o in enumerate(self.world.solids):
            key = (o.x_m, o.y_m)
            if i in touching:
                if key not in tr._in_collision:
                    tr._in_collision.add(key)
                    tr.collisions.append(
                        {
                            "t_s": round(t, 3),
                            "s_m": o.s_m,
                            "d_m": o.d_m,
                            "kind": _KIND_NAMES.get(o.kind, "trunk"),
                        }
                    )
            else:
                tr._in_collision.discard(key)

    def close(self) -> None:
        self.lidar.close()
        self.drives.shutdown()
        self.gnss_dev.close()
        self.imu_dev.close()

    def path_sd(self) -> np.ndarray:
        return self.truth.sd


def crown_solids(world: OrchardWorld, canopy) -> list[Solid]:
    """A spheroid crown over each trunk of ``world`` (sim_hw/canopy.py's shape), on the ground
    where the trunk stands."""
    out = []
    for t in world.trunks:
        out.append(Solid(t.x_m, t.y_m, canopy.crown_radius_m, t.z0_m + canopy.crown_base_m,
                         t.z0_m + canopy.crown_top_m, KIND_CROWN, False, t.s_m, t.d_m,
                         spheroid=True))  # fmt: skip
    return out
