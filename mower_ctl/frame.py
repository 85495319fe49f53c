"""The tick as data: one :class:`Frame` per tick carries what flows through the loop.

Data flows one way through a tick, each stage taking earlier products and adding its own:

    commands  what operators asked for since the last tick, taken at its start (commands.py)
    drained   what each driver gave (app.drain: scans, GNSS, IMU, wheel feedback, odometry)
    localized the fused pose and what the pose stage knows of its sources (localize.py)
    seen      the scan's proof that it sees, perception, the obstacle memory (sight.py)
    tracking  the reference path and the wanted wheel speeds (navigate.py)
    guarded   the supervisor's inputs, its decision with reasons, the gated command (guard.py)
    sent      what went to the drives (app.Actuator)
    results   one result per command decided this tick (accepted, or refused and why)

The stages keep their own memory from tick to tick (the filter, the obstacle memory, the
planner's field, the supervisor's state); the frame holds only this tick's products, so it is
exactly what a recorder stores and a replay or the operator interface reads. Products are
frozen and share arrays instead of copying them: a frame costs a few small objects a tick (a
scan's point cloud is referenced, never copied).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from mower_base.messages import (
    DrivesHealth,
    GnssFix,
    GnssHeading,
    GnssVelocity,
    ImuSample,
    Odometry,
    Pose2D,
    Scan,
    WheelState,
)
from mower_ctl.commands import CommandRequest, CommandResult
from mower_ctl.people import PeopleCheck
from mower_ctl.rowfit import RowMeasurement
from mower_ctl.safety import Decision, Gated, Inputs


@dataclass(frozen=True, slots=True)
class Drained:
    """Everything the drivers gave since the last tick, in arrival order; each message
    carries its receive time (``stamp_s``)."""

    scans: tuple[Scan, ...] = ()
    gnss: tuple[GnssFix | GnssHeading | GnssVelocity, ...] = ()
    imu: tuple[ImuSample, ...] = ()
    wheels: tuple[WheelState, ...] = ()
    odometry: Odometry | None = None  # the wheels' increment (drivers.odometry)
    lidar_flooded: bool = False  # the receiver's link state after this poll
    # seconds since the last good RTCM frame reached the receiver; None: no NTRIP client
    correction_age_s: float | None = None
    # a recorder's raw taps (app.attach_taps): (stream, ((stamp_s, payload...), ...)) as the
    # transports read and wrote them; empty while nothing is tapped
    raw: tuple[tuple[str, tuple], ...] = ()

    @property
    def scan(self) -> Scan | None:
        """The newest completed revolution (older ones of the same tick are superseded)."""
        return self.scans[-1] if self.scans else None


@dataclass(frozen=True, slots=True)
class Localized:
    """The pose stage's product: the fused pose and the freshness of what fed it."""

    pose: Pose2D
    last_fix: GnssFix | None  # the newest fix, used or not (the status line)
    last_used_fix: GnssFix | None  # the newest fix the filter accepted
    imu_last_s: float | None
    pose_update_s: float | None  # the newest measurement the filter took
    roll_pitch_rad: tuple[float, float]  # the IMU's, for perception's levelling
    reset_shift_row_m: tuple[float, float] | None = None  # the position's jumps this tick (s, d)
    rows_used_s: float | None = None  # the scan time of the newest row fit the filter took
    rows_lateral_sigma_m: float = float("inf")  # that fit's lateral sigma
    sigma_across_rows_m: float = float("inf")  # the fused position's sigma across those rows
    # the same in ENU: the sum of every reset's jump since the last tick (Pose2D's own
    # reset_shift_enu_m is the last reset's alone)
    reset_shift_enu_m: tuple[float, float] | None = None


class ScanOutcome(str, Enum):
    NONE = "none"  # no scan this tick
    FLOODED = "flooded"  # a scan from a flooded link: late data, not looked at
    BLIND = "blind"  # came, but could not prove it sees
    NO_POSE = "no_pose"  # sees, perception waits for a pose
    PERCEIVED = "perceived"


@dataclass(frozen=True, slots=True)
class Seen:
    """The sight stage's product: this tick's scan (if one came) and the obstacle memory."""

    scan_stamp_s: float | None  # the scan looked at this tick; None: none came
    outcome: ScanOutcome
    blind_reason: str  # why the newest blind scan could not see ("" once one sees)
    lidar_last_s: float | None  # the newest scan that proved it sees
    lidar_blind_last_s: float | None  # the newest scan that came but could not see
    zone_points: tuple[int, int] | None  # (stop, slow) non-ground points of this scan's zones
    obstacles_now: int  # obstacles perceived in this scan (0 without one)
    obstacles_sd: np.ndarray  # (N, 2) the memory, row frame
    radii_m: np.ndarray  # (N,)
    persons: np.ndarray  # (N,) bool: could be a person, seen within the memory time
    intrusion: bool
    row_fit: RowMeasurement | None = None  # the lane's trunk rows in this tick's scan
    # this scan's row members (trunks on the lane's rows), ENU: a block's row-end check
    row_members_enu_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True, slots=True)
class Progress:
    """How far the mission is: the pass (0-based) of how many, metres along the passes."""

    pass_index: int
    passes: int
    done_m: float
    left_m: float


@dataclass(frozen=True, slots=True)
class Tracking:
    """The navigation stage's product: where the robot should go and how fast."""

    wanted_mps: tuple[float, float]  # left, right wheel speeds before the safety gate
    reference_sd: np.ndarray | None  # the rollout the robot follows, row frame
    pass_index: int
    mission_done: bool
    mission_complete_now: bool = False  # the last pass ended this tick
    progress: Progress | None = None  # None until there is a pose
    blocked: bool = False  # the rollout runs into an obstacle: no way past it planned
    turning: bool = False  # on a headland turn or a touch-up (a block's), not on a pass


@dataclass(frozen=True, slots=True)
class Guarded:
    """The safety stage's product."""

    inputs: Inputs
    people: PeopleCheck
    decision: Decision
    gated: Gated
    reset_outcome: tuple[bool, str] | None = None  # an operator's reset decided this tick


class Action(str, Enum):
    COMMAND = "command"  # wheel speeds and blade sent
    QUICK_STOP = "quick_stop"  # the drives' quick stop on entering FAULT
    HOLD = "hold"  # nothing sent (FAULT latched, or the drives not enabled)


@dataclass(frozen=True, slots=True)
class Sent:
    """What went to the drives this tick."""

    action: Action
    left_mps: float = 0.0
    right_mps: float = 0.0
    blade_rpm: float = 0.0
    shutdown: bool = False  # the stop finished: drives disabled, bus quiet


@dataclass(slots=True)
class Frame:
    """One tick. Stages fill it in order; a field is None until its stage ran."""

    t_s: float
    started_perf_s: float  # the host's clock when the tick began (its own cost)
    drained: Drained = field(default_factory=Drained)
    drives_health: DrivesHealth | None = None
    localized: Localized | None = None
    seen: Seen | None = None
    tracking: Tracking | None = None
    replanned: bool = False  # the planner's field was rebuilt in this tick
    guarded: Guarded | None = None
    sent: Sent | None = None
    commands: tuple[CommandRequest, ...] = ()
    results: tuple[CommandResult, ...] = ()
