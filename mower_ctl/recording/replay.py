"""``mower-ctl replay FILE``: a recording's raw inputs through the same loop again.

The controller is built as it was (the file's effective configuration, site, lane width and
how its mission starts and ends) on replay devices (devices.py): the real drivers decode the
recorded bytes, and the same fusion, perception, planner and supervisor run in lockstep on the
recorded clock: the drives' start-up on the clock the recording started from, then each
recorded tick at its time, with the operators' commands of that tick in the inbox and the
operator link's verdict as it was. Each tick's decision and wheel targets (``COMPARED``) are
compared with the recorded ones; a recording made by the same software and configuration
matches in every tick.

``--set KEY=VALUE`` replays open loop with changed parameters: the sensors as recorded (the
vehicle did not move differently), and the report says how the decisions change: the pauses
and stops and their reasons, the slowed ticks, the obstacles, the wheel targets.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import yaml

from drivers.lidar_config import LidarConfig
from mower_base.params import ConfigError, build
from mower_base.scenario import World
from mower_ctl.app import RAW_STREAMS, Controller
from mower_ctl.commands import Command, CommandRequest
from mower_ctl.config import Config, load_config
from mower_ctl.recording.devices import ReplayClock, ReplayFeeds, open_replay_devices
from mower_ctl.recording.reading import RecordingError, Recovered, run_metadata, scan_ahead
from mower_ctl.recording.recorder import tick_record
from mower_ctl.recording.schemas import (
    CAN_STREAMS,
    COMMANDS_TOPIC,
    RAW_TOPICS,
    TICK_TOPIC,
    CanFrame,
    RawBytes,
)
from mower_ctl.sdnotify import ServiceLink

COMPARED = (
    "state",
    "reasons",
    "degraded",
    "speed_scale",
    "blade_on",
    "wanted_mps",
    "gated_mps",
    "action",
    "sent_mps",
    "blade_rpm",
)
_STREAM_OF_TOPIC = {t: s for s, t in RAW_TOPICS.items()}
_REPLAYED_TOPICS = frozenset(_STREAM_OF_TOPIC) | {COMMANDS_TOPIC, TICK_TOPIC}
_HELD = ("PAUSED", "STOPPING", "STOPPED", "FAULT")


@dataclass
class Side:
    """What one run of the decisions did (the recorded one, or the replayed one)."""

    holds: list[dict] = field(default_factory=list)  # entering PAUSED/STOPPING/FAULT, why
    slowed_ticks: int = 0  # RUNNING below full speed
    held_ticks: int = 0
    blade_on_ticks: int = 0
    max_obstacles: int = 0
    _prev: str = ""

    def add(self, t_s: float, rec: dict) -> None:
        state = rec["state"]
        if state in _HELD and state != self._prev:
            self.holds.append({"t_s": round(t_s, 3), "state": state, "reasons": rec["reasons"]})
        self._prev = state
        self.held_ticks += state in _HELD
        self.slowed_ticks += state == "RUNNING" and rec["speed_scale"] < 1.0
        self.blade_on_ticks += bool(rec["blade_on"])
        self.max_obstacles = max(self.max_obstacles, rec.get("obstacles", 0))

    def as_dict(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if not k.startswith("_")}


@dataclass
class ReplayReport:
    ticks: int = 0
    ticks_matched: int = 0
    first_difference: dict | None = None
    recorded_ticks: int = 0
    from_s: float | None = None
    until_s: float | None = None
    changes: dict[str, Any] = field(default_factory=dict)  # --set: what was changed
    recorded: Side = field(default_factory=Side)
    replayed: Side = field(default_factory=Side)
    max_wheel_diff_mps: float = 0.0
    recovered: Recovered | None = None

    @property
    def matched(self) -> bool:
        return self.ticks > 0 and self.ticks == self.ticks_matched

    def as_dict(self) -> dict:
        out = {
            "ticks": self.ticks,
            "ticks_matched": self.ticks_matched,
            "first_difference": self.first_difference,
            "recorded_ticks": self.recorded_ticks,
            "from_s": self.from_s,
            "until_s": self.until_s,
            "finished_file": self.recovered.finished if self.recovered else None,
        }
        if self.changes:
            out["set"] = self.changes
            out["recorded"] = self.recorded.as_dict()
            out["replayed"] = self.replayed.as_dict()
            out["max_wheel_diff_mps"] = self.max_wheel_diff_mps
        return out


def parse_sets(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs (VALUE as YAML: 0.5, true, [1, 2]); ValueError names a bad one."""
    out: dict[str, Any] = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key or any(not part for part in key.split(".")):
            raise ValueError(f"--set {item!r}: KEY=VALUE with a dotted key (safety.x=1.0)")
        try:
            out[key] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ValueError(f"--set {item!r}: the value is not YAML ({exc})") from None
    return out


def _with_sets(data: dict, sets: dict[str, Any], prefix: str = "") -> dict:
    for key, value in sets.items():
        if prefix:
            if not key.startswith(prefix):
                continue
            key = key[len(prefix) :]
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            nxt = node.get(part) if isinstance(node, dict) else None
            if not isinstance(nxt, dict):
                raise ConfigError([f"--set {prefix}{key}: no section {part!r}"])
            node = nxt
        if not isinstance(node, dict) or parts[-1] not in node:
            raise ConfigError([f"--set {prefix}{key}: no such key in the recorded configuration"])
        node[parts[-1]] = value
    return data


def recorded_config(meta: dict[str, str], sets: dict[str, Any]):
    """The recorded run's configuration with ``sets``; ConfigError names a bad one."""
    data = _with_sets(yaml.safe_load(meta["config_yaml"]), sets)
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        yaml.safe_dump(data, f)
    try:
        cfg = load_config(f.name)
    except ConfigError as exc:  # name the command line, not the temporary file
        problems = exc.problems
        if "map_geojson" in meta:  # a block's: its plan drives, not mission.passes (a
            # placeholder at the first pass, overrun included: outside the single lane's row)
            problems = [p for p in problems if not p.startswith(f"{f.name}: mission.passes[")]
        if problems:
            raise ConfigError(
                [p.replace(f.name, "--set on the recorded configuration") for p in problems]
            ) from None
        cfg = build(Config, data, f.name)  # every other rule held
    finally:
        Path(f.name).unlink()
    lidar = build(LidarConfig, _with_sets(yaml.safe_load(meta["lidar_yaml"]), sets, "lidar."))
    lidar = dataclasses.replace(
        lidar,
        **{
            k: getattr(cfg.lidar, k)
            for k in (f.name for f in dataclasses.fields(LidarConfig))
            if f"lidar.{k}" in sets
        },
    )
    return cfg, lidar


def block_navigator(meta: dict[str, str], cfg, changed: bool = False):
    """A block's navigator planned again from the recorded map (session.block_metadata), as
    the recorded run resumed it; None for a single lane. RecordingError when the plan is not
    the recorded one (a changed mission parameter plans another block: no replay of it)."""
    if "map_geojson" not in meta:
        return None
    from mower_ctl.mission.drive import BlockNavigator
    from mower_ctl.mission.geomap import map_from_text
    from mower_ctl.mission.plan import plan_mission
    from mower_ctl.mission_progress import parse_progress

    try:
        m = map_from_text(meta["map_geojson"], "the recording's map_geojson")
    except ConfigError as exc:  # the file's: it cannot be replayed
        raise RecordingError("; ".join(exc.problems)) from None
    try:
        plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    except ConfigError as exc:  # with --set, the command line's (exit 2); else the file's
        if changed:
            raise ConfigError([f"--set: {p}" for p in exc.problems]) from None
        raise RecordingError("; ".join(exc.problems)) from None
    if plan.digest != meta.get("plan_digest"):
        raise RecordingError(
            f"the recorded block plans differently here (plan {plan.digest[:12]}, recorded "
            f"{meta.get('plan_digest', '?')[:12]}): a --set of mission or drives parameters?"
        )
    resume = None
    if meta.get("resume_json", "null") != "null":
        try:
            resume = parse_progress(
                meta["resume_json"],
                "the recording's resume_json",
                plan.digest,
                passes=len(plan.passes),
            )
        except ConfigError as exc:
            raise RecordingError("; ".join(exc.problems)) from None
    return BlockNavigator(cfg, plan, resume)


class Replay:
    def __init__(self, meta: dict[str, str], sets: dict[str, Any]) -> None:
        self.cfg, lidar = recorded_config(meta, sets)
        site = build(World, yaml.safe_load(meta["site_yaml"]))
        self.clock = ReplayClock(float(meta["start_clock_s"]))
        self.feeds = ReplayFeeds.new(self.clock, RAW_STREAMS)
        self.devices = open_replay_devices(
            self.cfg, lidar, self.feeds, stepped_waits=meta.get("drive_waits") == "stepped"
        )
        self.ctl = Controller(
            self.cfg,
            site,
            float(meta["row_width_m"]),
            self.devices,
            service=ServiceLink.from_env({}),
            autostart=meta["autostart"] == "True",
            end_on_complete=meta["end_on_complete"] == "True",
            navigator=block_navigator(
                meta, self.cfg, changed=any(k.startswith(("mission.", "drives.")) for k in sets)
            ),
        )
        self._link_lost = False
        self.ctl.link_lost = lambda _now: self._link_lost
        self.started = False

    def feed(self, stream: str, data: bytes) -> None:
        items = self.feeds.streams[stream].items
        if stream in CAN_STREAMS:
            if stream == "can_rx":
                m = CanFrame.FromString(data)
                items.append(
                    (
                        m.t_s,
                        can.Message(
                            arbitration_id=m.id,
                            data=m.data,
                            is_extended_id=m.extended,
                            is_remote_frame=m.remote,
                            is_error_frame=m.error,
                            dlc=len(m.data),
                        ),
                    )
                )
            return
        m = RawBytes.FromString(data)
        items.append((m.t_s, m.data, m.host, m.port) if stream == "lidar" else (m.t_s, m.data))

    def tick(self, rec: dict, commands: list[dict]) -> dict:
        if not self.started:
            self.ctl.start(self.clock.now())
            self.started = True
        t = rec["t_s"]
        self.clock.t_s = t
        for c in commands:
            if c["command"] == "supervisor.start":
                self.ctl.supervisor.start()
                continue
            if c["command"] == "supervisor.request_stop":
                self.ctl.request_stop(c.get("source", ""))
                continue
            self.ctl.inbox.offer(
                CommandRequest(
                    Command(c["command"]),
                    c["id"] or None,
                    c.get("source", ""),
                    c.get("received_s", math.nan),
                )
            )
        self._link_lost = bool(rec.get("link_lost", False))
        self.ctl.loop.tick(t)
        return json.loads(json.dumps(tick_record(self.ctl.frame)))

    def close(self) -> None:
        self.devices.close()


def _difference(t_s: float, index: int, rec: dict, got: dict) -> dict | None:
    keys = [k for k in COMPARED if rec.get(k) != got.get(k)]
    if not keys:
        return None
    return {
        "tick": index,
        "t_s": t_s,
        "keys": keys,
        "recorded": {k: rec.get(k) for k in keys},
        "replayed": {k: got.get(k) for k in keys},
    }


def replay(
    path: str | Path,
    *,
    from_s: float | None = None,
    until_s: float | None = None,
    sets: dict[str, Any] | None = None,
) -> ReplayReport:
    """Replay ``path`` (finished or not, up to its last complete chunk); the ticks in
    [from_s, until_s] are compared (the run before from_s is replayed too: the stages' memory
    starts where the recording started). RecordingError: not a recording we can replay;
    ConfigError: a bad ``sets``."""
    sets = sets or {}
    report = ReplayReport(from_s=from_s, until_s=until_s, changes=dict(sets))
    recovered = Recovered(str(path))
    report.recovered = recovered
    r: Replay | None = None
    commands: list[dict] = []
    index = 0
    try:
        for topic, data in scan_ahead(path, recovered, _REPLAYED_TOPICS):
            if r is None:
                meta = run_metadata(recovered)
                if "config_yaml" not in meta:
                    raise RecordingError(f"{path}: its metadata holds no configuration")
                r = Replay(meta, sets)
            stream = _STREAM_OF_TOPIC.get(topic)
            if stream is not None:
                r.feed(stream, data)
            elif topic == COMMANDS_TOPIC:
                commands.append(json.loads(data))
            elif topic == TICK_TOPIC:
                rec = json.loads(data)
                t = rec["t_s"]
                if until_s is not None and t > until_s:
                    break
                report.recorded_ticks += 1
                got = r.tick(rec, commands)
                commands = []
                index += 1
                if from_s is not None and t < from_s:
                    continue
                report.ticks += 1
                report.recorded.add(t, rec)
                report.replayed.add(t, got)
                diff = _difference(t, index, rec, got)
                if diff is None:
                    report.ticks_matched += 1
                elif report.first_difference is None:
                    report.first_difference = diff
                for a, b in zip(rec.get("gated_mps", []), got.get("gated_mps", []), strict=False):
                    report.max_wheel_diff_mps = max(report.max_wheel_diff_mps, abs(a - b))
    finally:
        if r is not None:
            r.close()
    if recovered.metadata and r is None:
        raise RecordingError(f"{path}: no messages to replay")
    return report


def format_report(rep: ReplayReport) -> str:
    lines = [
        f"replayed {rep.ticks} ticks: {rep.ticks_matched} matched"
        + ("" if rep.matched else f", {rep.ticks - rep.ticks_matched} differ")
    ]
    d = rep.first_difference
    if d is not None:
        lines.append(f"first difference at tick {d['tick']} (t = {d['t_s']:.3f} s):")
        for k in d["keys"]:
            lines.append(f"  {k}: recorded {d['recorded'][k]!r}, replayed {d['replayed'][k]!r}")
    if rep.changes:
        lines.append("with " + ", ".join(f"{k}={v!r}" for k, v in rep.changes.items()) + ":")
        for name, side in (("recorded", rep.recorded), ("replayed", rep.replayed)):
            lines.append(
                f"  {name}: {len(side.holds)} holds, {side.held_ticks} ticks held, "
                f"{side.slowed_ticks} slowed, blade on {side.blade_on_ticks} ticks, "
                f"up to {side.max_obstacles} obstacles"
            )
            for h in side.holds[:10]:
                lines.append(f"    t {h['t_s']:8.3f} {h['state']} ({', '.join(h['reasons'])})")
        lines.append(f"  largest wheel target change {rep.max_wheel_diff_mps:.3f} m/s")
    return "\n".join(lines)
