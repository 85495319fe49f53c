"""The operator interface's data: its topics and what is published on them (pure).

Topics under ``mower/<robot_id>/`` (docs/operator.md has them with examples):

    state           retained JSON (:meth:`Reporter.state`), at most ``state_rate_hz`` and at
                    once on every change of the supervisor's state
    events          one JSON per event: state changes, faults, refused commands
    command         operators publish ``{"id": ..., "command": "pause"}`` (commands.py)
    command/result  ``{"id": ..., "accepted": false, "reason": "..."}``, one per command
    availability    ``online``; ``offline`` as the last will and on a clean exit (retained)

:class:`Reporter` turns the tick's frame into those payloads in the loop's thread: small
dicts of numbers and words (no arrays), which the link encodes in its own thread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mower_base.messages import FixQuality
from mower_ctl import __version__
from mower_ctl.commands import CommandResult
from mower_ctl.frame import Frame
from mower_ctl.geo import LocalFrame, yaw_rad_to_heading_deg
from mower_ctl.safety import State, Supervisor

STOPS_REPORTED = 10  # the newest stops in the state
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


def topics(robot_id: str) -> Topics:
    b = f"mower/{robot_id}"
    return Topics(
        b, f"{b}/state", f"{b}/events", f"{b}/command", f"{b}/command/result", f"{b}/availability"
    )


def _num(x: float | None, digits: int) -> float | None:
    """JSON has no NaN or infinity: those are null."""
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), digits)


class Reporter:
    """The payloads of one robot from its frames. ``local``: the site's ENU frame (the pose
    in WGS84); ``supervisor``: its latched faults and stop history; ``started_s``: the loop
    clock at start (uptime)."""

    def __init__(self, robot_id: str, local: LocalFrame, supervisor: Supervisor, started_s: float):
        self.robot_id = robot_id
        self.local = local
        self.supervisor = supervisor
        self.started_s = started_s
        self._state: State | None = None
        self._faults_seen = 0

    def state(self, f: Frame, nearest_obstacle_m: float) -> dict:
        d = f.guarded.decision
        loc = f.localized
        pose = loc.pose
        fix = loc.last_fix
        lat, lon, _ = self.local.to_geodetic(pose.x_m, pose.y_m, 0.0)
        prog = f.tracking.progress
        sup = self.supervisor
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
            },
            "pose": {
                "lat_deg": _num(lat, 8),
                "lon_deg": _num(lon, 8),
                "heading_deg": _num(yaw_rad_to_heading_deg(pose.yaw_rad), 2),
                "sigma_m": _num(pose.sigma_xy_m, 3),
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
            "stops": [{"t_s": round(s.t_s, 3), "reason": s.reason} for s in sup.stops][
                -STOPS_REPORTED:
            ],
            "uptime_s": _num(f.t_s - self.started_s, 1),
            "version": __version__,
        }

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
        faults = self.supervisor.faults
        for s in faults[self._faults_seen :]:
            out.append({"type": "fault", "t_s": round(s.t_s, 3), "reason": s.reason})
        self._faults_seen = len(faults)
        out.extend(refusal_event(r) for r in f.results if not r.accepted)
        return out


def refusal_event(r: CommandResult) -> dict:
    return {"type": "refused", **r.as_dict()}
