"""The operator interface's data: its topics and what is published on them (pure).

Topics under ``mower/<robot_id>/`` (docs/operator.md has them with examples):

    state           retained JSON (:meth:`Reporter.state`), at most ``state_rate_hz`` and at
                    once on every change of the supervisor's state
    events          one JSON per event: state changes, faults, refused commands
    command         operators publish ``{"id": ..., "command": "pause"}`` (commands.py)
    command/result  ``{"id": ..., "accepted": false, "reason": "..."}``, one per command
    availability    ``online``; ``offline`` as the last will and on a clean exit (retained)
    map             retained JSON: the site the page draws (operator_view.py)
    coverage        retained JSON: the mowed track so far (operator_view.CoverageTrack)
    controls        retained JSON: the commands; only accounts that may command read it

:class:`Reporter` turns the tick's frame into those payloads in the loop's thread: small
dicts of numbers and words (no arrays), which the link encodes in its own thread.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mower_base.messages import FixQuality
from mower_ctl import __version__
from mower_ctl.commands import CommandResult
from mower_ctl.frame import Frame
from mower_ctl.geo import LocalFrame, RowFrame, yaw_rad_to_heading_deg
from mower_ctl.operator_view import to_enu_points
from mower_ctl.safety import State, Supervisor

STOPS_REPORTED = 10  # the newest stops in the state
PATH_POINTS = 24  # the planned path ahead in the state, at most
OBSTACLES_REPORTED = 20  # the nearest remembered obstacles in the state
CONFIRM = ("abort", "reset")  # the page asks before sending these
ONLINE, OFFLINE = "online", "offline"
# Home Assistant's lawn_mower activities (mowing, paused, docked, error) by our state
ACTIVITY = {
    State.INIT: "docked",
    State.IDLE: "docked",
    State.RUNNING: "mowing",
    State.PAUSED: "paused",
    State.STOPPING: "paused",
    State.STOPPED: "docked",
    State.FAULT: "error",
}
FIX_WORDS = {
    FixQuality.NONE: "none",
    FixQuality.SINGLE: "single",
    FixQuality.DGPS: "dgps",
    FixQuality.PPS: "pps",
    FixQuality.RTK_FIXED: "rtk_fixed",
    FixQuality.RTK_FLOAT: "rtk_float",
    FixQuality.DEAD_RECKONING: "dead_reckoning",
    FixQuality.MANUAL: "manual",
    FixQuality.SIMULATION: "simulation",
}


@dataclass(frozen=True, slots=True)
class Topics:
    """The topics of one robot (module docstring): ``topics(robot_id)``."""

    base: str
    state: str
    events: str
    command: str
    result: str
    availability: str
    map: str
    coverage: str
    controls: str


def topics(robot_id: str) -> Topics:
    b = f"mower/{robot_id}"
    return Topics(
        b,
        f"{b}/state",
        f"{b}/events",
        f"{b}/command",
        f"{b}/command/result",
        f"{b}/availability",
        f"{b}/map",
        f"{b}/coverage",
        f"{b}/controls",
    )


def controls_message(commands: tuple[str, ...]) -> dict:
    """The ``controls`` payload: what the robot takes, and which the page confirms first."""
    return {"commands": list(commands), "confirm": [c for c in CONFIRM if c in commands]}


def _num(x: float | None, digits: int) -> float | None:
    """JSON has no NaN or infinity: those are null."""
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), digits)


class Reporter:
    """The payloads of one robot from its frames. ``local``: the site's ENU frame (the pose
    in WGS84); ``supervisor``: its latched faults and stop history; ``started_s``: the loop
    clock at start (uptime); ``rows``: the row frame in force (the frame of the tick's path
    and obstacle memory; a block changes it with each pass), None: no path, no obstacles;
    ``cruise_mps``: the mowing speed (the time left)."""

    def __init__(
        self,
        robot_id: str,
        local: LocalFrame,
        supervisor: Supervisor,
        started_s: float,
        rows: Callable[[], RowFrame] | None = None,
        cruise_mps: float = 0.5,
    ):
        self.robot_id = robot_id
        self.local = local
        self.supervisor = supervisor
        self.started_s = started_s
        self.rows = rows
        self.cruise_mps = cruise_mps
        self._state: State | None = None
        self._faults_seen = 0
        self._stop_xy: list[tuple[float | None, float | None]] = []  # where each stop was

    def state(self, f: Frame, nearest_obstacle_m: float) -> dict:
        d = f.guarded.decision
        loc = f.localized
        pose = loc.pose
        fix = loc.last_fix
        lat, lon, _ = self.local.to_geodetic(pose.x_m, pose.y_m, 0.0)
        prog = f.tracking.progress
        sup = self.supervisor
        rows = None if self.rows is None else self.rows()
        ref = f.tracking.reference_sd
        held = f.guarded.inputs.lane_held
        self._note_stops(f)
        return {
            "robot_id": self.robot_id,
            "t_s": _num(f.t_s, 3),
            "state": d.state.value,
            "reason": d.text,
            "reasons": [r.value for r in d.reasons],
            "activity": ACTIVITY[d.state],
            "mission": None
            if prog is None
            else {
                "pass": prog.pass_index + 1,
                "passes": prog.passes,
                "done_m": _num(prog.done_m, 2),
                "left_m": _num(prog.left_m, 2),
                "percent": _num(100.0 * prog.done_m / max(prog.done_m + prog.left_m, 1e-9), 1),
                "complete": f.tracking.mission_done,
                "time_left_s": _num(prog.left_m / self.cruise_mps, 0),
            },
            "pose": {
                "lat_deg": _num(lat, 8),
                "lon_deg": _num(lon, 8),
                "heading_deg": _num(yaw_rad_to_heading_deg(pose.yaw_rad), 2),
                "sigma_m": _num(pose.sigma_xy_m, 3),
                # the lane's trunk rows hold the pose: across them it is known to this
                # (what the supervisor judges in a held lane under RTK float)
                "lane_held": held,
                "sigma_across_rows_m": _num(f.guarded.inputs.pose_sigma_across_m, 3)
                if held
                else None,
                "x_m": _num(pose.x_m, 3),
                "y_m": _num(pose.y_m, 3),
            },
            "gnss": {
                "fix": FIX_WORDS.get(FixQuality(fix.quality), "none") if fix else "none",
                "quality": fix.quality if fix else 0,
                "satellites": fix.num_sats if fix else 0,
                "correction_age_s": None
                if f.drained is None or f.drained.correction_age_s is None
                else _num(f.drained.correction_age_s, 1),
            },
            "blade_on": d.blade_on,
            "speed_mps": _num(pose.speed_mps, 3),
            "nearest_obstacle_m": _num(nearest_obstacle_m, 2),
            "faults": list(sup.fault_detail or [r.value for r in sup.fault_reasons]),
            "stops": [
                {"t_s": round(s.t_s, 3), "reason": s.reason, "x_m": x, "y_m": y}
                for s, (x, y) in zip(sup.stops, self._stop_xy, strict=False)
            ][-STOPS_REPORTED:],
            "path_enu_m": [] if rows is None else to_enu_points(rows, ref, PATH_POINTS),
            "obstacles": self._obstacles(f, rows),
            "uptime_s": _num(f.t_s - self.started_s, 1),
            "version": __version__,
        }

    def _note_stops(self, f: Frame) -> None:
        """Where each new stop of the supervisor happened: this tick's pose (called every
        tick, from events(); state() too, for a caller that asks for states only)."""
        new = len(self.supervisor.stops) - len(self._stop_xy)
        if new > 0:
            p = f.localized.pose if f.localized is not None else None
            xy = (None, None) if p is None else (_num(p.x_m, 2), _num(p.y_m, 2))
            self._stop_xy.extend([xy] * new)

    def _obstacles(self, f: Frame, rows: RowFrame | None) -> list[dict]:
        """The obstacle memory in ENU, the nearest first: x, y, radius, could be a person."""
        seen = f.seen
        if rows is None or seen is None or len(seen.obstacles_sd) == 0:
            return []
        xy = rows.to_enu_array(seen.obstacles_sd)
        pose = f.localized.pose
        d2 = (xy[:, 0] - pose.x_m) ** 2 + (xy[:, 1] - pose.y_m) ** 2
        keep = np.argsort(d2, kind="stable")[:OBSTACLES_REPORTED]
        keep = keep[np.isfinite(xy[keep]).all(axis=1)]
        cols = zip(
            np.round(xy[keep], 2).tolist(),
            np.round(seen.radii_m[keep], 2).tolist(),
            seen.persons[keep].tolist(),
            strict=True,
        )
        return [{"x_m": x, "y_m": y, "r_m": r, "person": p} for (x, y), r, p in cols]

    def changed(self, f: Frame) -> bool:
        """The supervisor's state differs from the last frame's."""
        return f.guarded is not None and f.guarded.decision.state is not self._state

    def events(self, f: Frame) -> list[dict]:
        """This tick's events: a change of state, a new latched fault, each refused command."""
        out: list[dict] = []
        d = f.guarded.decision
        if d.state is not self._state:
            out.append(
                {
                    "type": "state",
                    "t_s": _num(f.t_s, 3),
                    "from": None if self._state is None else self._state.value,
                    "to": d.state.value,
                    "reason": d.text,
                }
            )
            self._state = d.state
        self._note_stops(f)
        faults = self.supervisor.faults
        for s in faults[self._faults_seen :]:
            out.append({"type": "fault", "t_s": round(s.t_s, 3), "reason": s.reason})
        self._faults_seen = len(faults)
        out.extend(refusal_event(r) for r in f.results if not r.accepted)
        return out


def refusal_event(r: CommandResult) -> dict:
    return {"type": "refused", **r.as_dict()}
