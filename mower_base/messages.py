"""The shared vocabulary: frozen messages exchanged between drivers, the core and the loop.

Standard library and numpy only (an import-linter contract holds this). Units are in the
names; angles are radians; ``stamp_s`` is ``time.monotonic()`` seconds at reception (or the
simulator's clock in lockstep), device clocks only as extra fields.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

# ---------------------------------------------------------------- positions and plans


@dataclass(frozen=True, slots=True)
class RowPoint:
    """A point in the row frame: s along the row, d lateral (positive to the left)."""

    s_m: float
    d_m: float


@dataclass(frozen=True, slots=True)
class Pose2D:
    """Fused planar pose in the local ENU frame, with its honesty."""

    stamp_s: float
    x_m: float
    y_m: float
    yaw_rad: float  # counter-clockwise from east
    speed_mps: float = 0.0
    yaw_rate_radps: float = 0.0
    sigma_xy_m: float = float("inf")  # 1-sigma horizontal position uncertainty
    sigma_yaw_rad: float = float("inf")
    gnss_age_s: float = float("inf")  # since the last accepted GNSS position update
    # the filter's position jumps (PX4's reset counters): a consumer that keeps things in
    # this frame compares reset_count with the one it saw and moves them by the shift
    reset_count: int = 0  # position re-initializations so far
    reset_stamp_s: float | None = None  # the last one's time
    reset_shift_enu_m: tuple[float, float] = (0.0, 0.0)  # the last one's jump (east, north)


@dataclass(frozen=True, slots=True)
class Obstacle:
    """An obstacle disc: centre in the frame named by ``frame`` ("enu" or "row")."""

    x_m: float
    y_m: float
    radius_m: float = 0.1
    height_m: float = 1.0
    points: int = 0
    frame: str = "enu"
    could_be_person: bool = False  # perception's size bounds of a person, not on a row


@dataclass(frozen=True, slots=True)
class PlanResult:
    """A planned path in the row frame and the paper's evaluation of it (eq. 9-13)."""

    method: str
    path: np.ndarray  # (N, 2) row frame [s, d], metres; path[0] is the start
    success: bool
    reason: str  # success | collision | boundary_collision | local_minimum | max_steps
    s_total_m: float
    omega_max_deg_per_step: float
    vf: float
    min_clearance_m: float  # to obstacle centres
    steps: int


# ---------------------------------------------------------------- sensors


class Scan:
    """One LiDAR revolution. ``points`` is the decoder's structured array (x, y, z, ...).

    A receiver may give ``decode`` instead of ``points`` and ``ring_returns``: a function of
    no arguments that returns both, called once, when either is first read. Its poll then does
    the I/O only (read, check, cut the revolution) and the CPU work of decoding lands where
    the points are used (perception), or nowhere for a scan nobody looks at (a flooded link's).
    Treat a scan as immutable."""

    __slots__ = (
        "stamp_s",
        "packets",
        "device_time_s",
        "firings_per_ring",
        "ring_elevation_deg",
        "_points",
        "_ring_returns",
        "_decode",
    )

    def __init__(
        self,
        stamp_s: float,
        points: np.ndarray | None = None,
        packets: int = 0,
        device_time_s: float = float("nan"),
        # what the scan could have seen, for the proof that it sees (mower_ctl/visibility)
        firings_per_ring: int = 0,  # how often each laser fired during the scan; 0 = unknown
        ring_returns: np.ndarray | None = None,  # (rings,) firings with a kept return, by ring
        ring_elevation_deg: tuple[float, ...] = (),  # the rings' elevations, ring 0 = lowest
        *,
        decode: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> None:
        if (points is None) == (decode is None):
            raise ValueError("a Scan takes its points or a decode function, one of the two")
        self.stamp_s = stamp_s
        self.packets = packets
        self.device_time_s = device_time_s
        self.firings_per_ring = firings_per_ring
        self.ring_elevation_deg = ring_elevation_deg
        self._points = points
        self._ring_returns = ring_returns
        self._decode = decode

    def _decoded(self) -> None:
        if self._decode is not None:
            self._points, self._ring_returns = self._decode()
            self._decode = None

    @property
    def points(self) -> np.ndarray:
        self._decoded()
        return self._points  # type: ignore[return-value]

    @property
    def ring_returns(self) -> np.ndarray | None:
        self._decoded()
        return self._ring_returns

    @property
    def decoded(self) -> bool:
        """Whether the points exist yet (a decode function not called is work not done)."""
        return self._decode is None

    def __repr__(self) -> str:
        n = len(self._points) if self._points is not None else "not decoded"
        return f"Scan(stamp_s={self.stamp_s!r}, packets={self.packets}, points={n})"


class FixQuality(IntEnum):
    """GGA fix quality codes."""

    NONE = 0
    SINGLE = 1
    DGPS = 2
    PPS = 3
    RTK_FIXED = 4
    RTK_FLOAT = 5
    DEAD_RECKONING = 6
    MANUAL = 7
    SIMULATION = 8


@dataclass(frozen=True, slots=True)
class GnssFix:
    stamp_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    quality: int
    num_sats: int = 0
    hdop: float = float("nan")
    age_s: float = float("nan")  # age of differential corrections
    sigma_lat_m: float = float("nan")  # from GST when present
    sigma_lon_m: float = float("nan")
    sigma_alt_m: float = float("nan")
    talker: str = "GP"


@dataclass(frozen=True, slots=True)
class GnssHeading:
    """Dual-antenna heading: degrees clockwise from true north (converted to yaw by fusion)."""

    stamp_s: float
    heading_deg: float
    source: str = "HDT"  # HDT | THS | KSXT
    pitch_deg: float = float("nan")
    valid: bool = True


@dataclass(frozen=True, slots=True)
class GnssVelocity:
    stamp_s: float
    speed_mps: float
    course_deg: float = float("nan")
    source: str = "RMC"


@dataclass(frozen=True, slots=True)
class ImuSample:
    stamp_s: float
    accel_mps2: tuple[float, float, float] = (float("nan"),) * 3
    gyro_radps: tuple[float, float, float] = (float("nan"),) * 3
    rpy_rad: tuple[float, float, float] = (float("nan"),) * 3
    quat_wxyz: tuple[float, float, float, float] | None = None
    temperature_c: float = float("nan")


# ---------------------------------------------------------------- wheels


@dataclass(frozen=True, slots=True)
class WheelState:
    """Feedback of one wheel's drive channel (from TPDOs)."""

    stamp_s: float
    wheel: str  # front_left, rear_left, front_right, rear_right, ...
    velocity_mps: float
    position_counts: int
    node_id: int = 0
    channel: int = 1


@dataclass(frozen=True, slots=True)
class Odometry:
    """Skid-steer odometry increment between two encoder readings."""

    stamp_s: float
    dt_s: float
    distance_m: float
    dyaw_rad: float
    speed_mps: float
    yaw_rate_radps: float


@dataclass(frozen=True, slots=True)
class WheelCommand:
    stamp_s: float
    left_mps: float
    right_mps: float
    blade_on: bool = False


@dataclass(frozen=True, slots=True)
class Health:
    """A driver's self-report: counters by name, and whether its data is fresh."""

    name: str
    ok: bool
    counters: dict[str, int] = field(default_factory=dict)
    detail: str = ""


# ---------------------------------------------------------------- drives (issue 5)


@dataclass(frozen=True, slots=True)
class DriveNodeHealth:
    """One CANopen drive node as the drive set sees it."""

    node_id: int
    profile: str
    ok: bool
    nmt_state: str  # OPERATIONAL, PRE_OPERATIONAL, STOPPED, UNKNOWN
    cia402_state: str  # OPERATION_ENABLED, FAULT, QUICK_STOP_ACTIVE, ..., UNKNOWN
    statusword: int  # -1 before the first one
    fault: bool
    heartbeat_age_s: float
    heartbeat_lost: bool
    # enabled, then stopped running without being told: left OPERATION_ENABLED (a quick stop
    # or fault of its own, e.g. on a consumer heartbeat timeout), left NMT OPERATIONAL (a
    # reboot), or its feedback stopped or never came; the drive set never re-enables by itself
    dropped_out: bool = False
    dropout_reason: str = ""  # e.g. "switch_on_disabled", "rebooted", "no feedback for 620 ms"
    feedback_age_s: float = float("inf")  # since the last wheel feedback (velocity/position TPDO)
    last_emcy_code: int | None = None  # 0 = error reset
    last_emcy_register: int | None = None
    last_emcy_name: str = ""
    frames: dict[str, int] = field(default_factory=dict)  # received, by kind
    errors: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class DrivesHealth:
    """The drive set's self-report (Health's fields, plus one entry per node)."""

    stamp_s: float
    ok: bool
    nodes: tuple[DriveNodeHealth, ...] = ()
    counters: dict[str, int] = field(default_factory=dict)
    detail: str = ""
    name: str = "drives"
