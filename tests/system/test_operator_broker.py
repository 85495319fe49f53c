"""The operator interface against a real Mosquitto (tests/mqtt_broker.py, the shipped ACL):
``mower-ctl --sim --realtime --wait-start --broker ...`` as its own process, commanded with
``mower-ctl ctl`` and watched by a viewer account, as an operator would.

Real time throughout (the loop on the wall clock, the broker killed and restarted under it):
the assertions are on states, events, orders and counts, never on wall-clock durations but
the controlled-stop bound, read from the robot's own clock in its payloads."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from mower_ctl.app import LOOP_PERIOD_S
from mower_ctl.config import CONFIG_DIR, load_config
from mower_ctl.loop import OVERRUN_LOG
from tests.mqtt_broker import Broker, Peer

pytestmark = pytest.mark.timeout(240)
REPO = Path(__file__).resolve().parents[2]
CFG = load_config(CONFIG_DIR / "sim.yaml")
STOP_BOUND_S = CFG.control.cruise_mps / CFG.drives.decel_mps2 + 0.5
UP_S = 60.0  # a robot process up and connected (imports and the drives, under load)


def scenario(tmp: Path, length_m: float) -> Path:
    """A lane of ``length_m`` with one obstacle, in paper field 1's orchard."""
    raw = yaml.safe_load((CONFIG_DIR / "scenarios" / "paper_field_1.yaml").read_text())
    raw.update(name=f"lane {length_m:g} m", goal=[length_m, 0], obstacles=[{"at": [4, 0.6]}])
    raw.pop("paper", None)
    raw["world"]["row_length_m"] = length_m + 5
    path = tmp / f"lane-{length_m:g}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def config(tmp: Path, name: str, **operator) -> Path:
    raw = yaml.safe_load((CONFIG_DIR / "sim.yaml").read_text())
    raw["operator"] = {**raw.get("operator", {}), **operator}
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


class Robot:
    """One simulated robot process on the broker."""

    def __init__(self, broker: Broker | None, robot_id: str, tmp: Path, lane: Path, *,
                 duration_s: float, cfg: Path | None = None, url: str | None = None,
                 wait_start: bool = True, block_map: Path | None = None) -> None:  # fmt: skip
        """``block_map``: a whole block from that map (``--map``), ``lane`` its obstacles."""
        self.summary_file = tmp / f"{robot_id}-summary.json"
        self.log_file = tmp / f"{robot_id}.log"
        argv = [sys.executable, "-m", "mower_ctl.cli", "--sim", "--realtime",
                "--scenario", str(lane), "--duration", f"{duration_s:g}",
                "--summary-json", str(self.summary_file)]  # fmt: skip
        if block_map is not None:
            argv += ["--map", str(block_map)]
        env = dict(os.environ)
        if wait_start:
            argv.append("--wait-start")
        if cfg is not None:
            argv += ["--config", str(cfg)]
        if broker is not None:
            argv += ["--broker", url or broker.url(robot_id), "--robot-id", robot_id]
            env["MOWER_MQTT_PASSWORD_FILE"] = str(broker.password_file(robot_id))
        self.log = open(self.log_file, "w")  # noqa: SIM115 (closed in finish)
        self.proc = subprocess.Popen(
            argv, cwd=REPO, env=env, stdout=self.log, stderr=subprocess.STDOUT
        )

    def finish(self, timeout_s: float = 60.0) -> dict:
        """SIGTERM if still running; the summary."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout_s)
        self.log.close()
        assert self.summary_file.exists(), self.log_file.read_text()[-3000:]
        return json.loads(self.summary_file.read_text())

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self.log.close()


def ctl(broker: Broker, user: str, robot_id: str, word: str, timeout_s: float = 5.0):
    env = {**os.environ, "MOWER_MQTT_PASSWORD_FILE": str(broker.password_file(user))}
    p = subprocess.run(
        [sys.executable, "-m", "mower_ctl.cli", "ctl", "--broker", broker.url(user),
         "--robot", robot_id, "--timeout", f"{timeout_s:g}", word],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    return p.returncode, p.stdout.strip(), p.stderr.strip()


def watch(broker: Broker, robot_id: str) -> Peer:
    """A viewer on the robot's topics (it reconnects when the broker comes back)."""
    v = Peer(broker, "viewer", reconnect=True)
    assert v.connect().value == 0
    for t in ("events", "state", "availability", "command/result"):
        v.subscribe(f"mower/{robot_id}/{t}")
    return v


def payloads(v: Peer, robot_id: str, kind: str) -> list[dict]:
    return [
        json.loads(m.payload) for m in list(v.messages) if m.topic == f"mower/{robot_id}/{kind}"
    ]


def states_seen(v: Peer, robot_id: str) -> list[str]:
    return [e["to"] for e in payloads(v, robot_id, "events") if e["type"] == "state"]


def wait_state(v: Peer, robot_id: str, state: str, timeout_s: float, after: int = 0) -> dict:
    """The first state event into ``state`` after the ``after``-th state event."""

    def found():
        evs = [e for e in payloads(v, robot_id, "events") if e["type"] == "state"]
        return next((e for e in evs[after:] if e["to"] == state), None)

    return v._wait(found, timeout_s, f"{robot_id} {state}")


def test_start_pause_resume_over_the_broker(tmp_path):
    with Broker(tmp_path) as broker:
        robot = Robot(broker, "mower1", tmp_path, scenario(tmp_path, 8.0), duration_s=60)
        v = watch(broker, "mower1")
        try:
            wait_state(v, "mower1", "IDLE", UP_S)
            v.expect("mower/mower1/availability", "online")
            time.sleep(1.0)
            assert states_seen(v, "mower1") == ["INIT", "IDLE"]  # waits: nothing moves
            assert ctl(broker, "operator", "mower1", "start")[:2] == (
                0,
                "accepted: starting the mission",
            )
            wait_state(v, "mower1", "RUNNING", 5)
            time.sleep(3.0)
            rc, out, _ = ctl(broker, "operator", "mower1", "pause")
            assert rc == 0 and out.startswith("accepted: pausing"), out
            paused = wait_state(v, "mower1", "PAUSED", 5)
            assert paused["reason"] == "operator_pause"
            # a viewer's command is dropped by the broker's ACL: no answer, nothing changes
            rc, _, err = ctl(broker, "viewer", "mower1", "resume", timeout_s=1.5)
            assert rc == 1 and "no answer" in err
            time.sleep(1.5)
            held = [s for s in payloads(v, "mower1", "state") if s["t_s"] >= paused["t_s"]]
            assert {s["state"] for s in held} == {"PAUSED"} and not any(s["blade_on"] for s in held)
            still = [s for s in held if s["t_s"] >= paused["t_s"] + STOP_BOUND_S]
            assert still and max(abs(s["speed_mps"]) for s in still) < 0.02
            assert ctl(broker, "operator", "mower1", "resume")[0] == 0
            wait_state(v, "mower1", "RUNNING", 5, after=3)
            wait_state(v, "mower1", "IDLE", 60, after=4)  # the row completed: IDLE again
            assert ctl(broker, "operator", "mower1", "resume")[:2] == (
                1,
                "refused: not paused by an operator (IDLE)",
            )
        finally:
            summary = robot.finish()
            v.close()
    # at the row's end a controlled stop to IDLE (no STOPPING when it already stands: it
    # slows into the goal); SIGTERM then ends the run from IDLE
    seen = [x for x in states_seen(v, "mower1") if x != "STOPPING"]
    assert seen == ["INIT", "IDLE", "RUNNING", "PAUSED", "RUNNING", "IDLE", "STOPPED"], seen
    results = payloads(v, "mower1", "command/result")
    assert [(r["command"], r["accepted"]) for r in results] == [
        ("start", True), ("pause", True), ("resume", True), ("resume", False)
    ]  # fmt: skip
    for r in results:  # decided in the tick after it arrived
        assert 0 <= r["t_s"] - r["received_s"] <= 0.021
    assert summary["success"], summary
    assert [s["reason"] for s in summary["stops"]] == ["operator_pause", "mission_complete"]


def test_a_fleet_on_one_broker_each_obeys_its_own_commands(tmp_path):
    with Broker(tmp_path, robot_ids=("mower1", "mower2"), tls=True) as broker:
        lane = scenario(tmp_path, 20.0)
        tls = config(tmp_path, "tls", ca_file=str(broker.ca_file))  # mower1 over mqtts
        r1 = Robot(broker, "mower1", tmp_path, lane, duration_s=40, cfg=tls,
                   url=broker.tls_url("mower1"))  # fmt: skip
        r2 = Robot(broker, "mower2", tmp_path, lane, duration_s=40)
        v1, v2 = watch(broker, "mower1"), watch(broker, "mower2")
        try:
            for v, rid in ((v1, "mower1"), (v2, "mower2")):
                wait_state(v, rid, "IDLE", UP_S)
            assert ctl(broker, "operator", "mower1", "start")[0] == 0
            wait_state(v1, "mower1", "RUNNING", 5)
            time.sleep(1.0)
            assert states_seen(v2, "mower2") == ["INIT", "IDLE"]  # mower1's start: not mower2's
            assert ctl(broker, "operator", "mower2", "start")[0] == 0
            wait_state(v2, "mower2", "RUNNING", 5)
            time.sleep(2.0)
            rc, out, _ = ctl(broker, "operator", "mower1", "abort")
            assert rc == 0 and "the mission ended" in out
            wait_state(v1, "mower1", "IDLE", 5, after=2)
            time.sleep(1.5)
            assert states_seen(v2, "mower2") == ["INIT", "IDLE", "RUNNING"]  # mowing on
            last2 = payloads(v2, "mower2", "state")[-1]
            assert last2["state"] == "RUNNING" and last2["speed_mps"] > 0.3
        finally:
            s1, s2 = r1.finish(), r2.finish()
            v1.close()
            v2.close()
    assert [s["reason"] for s in s1["stops"]] == ["operator_abort"]
    assert [r["command"] for r in payloads(v2, "mower2", "command/result")] == ["start"]
    assert s2["stop_signal"] == "sigterm" and s2["final_state"] == "STOPPED"


def _outage(tmp_path, policy: str, outage_s: float):
    """A robot on the broker, started; the broker killed 1 s later and started again on the
    same port ``outage_s`` later. Returns (summary, the robot's time at the kill, the metres
    it mowed from the kill to its first state after the broker's return)."""
    broker = Broker(tmp_path).start()
    cfg = config(tmp_path, policy, link_policy=policy, link_timeout_s=2.0)
    robot = Robot(broker, "mower1", tmp_path, scenario(tmp_path, 20.0), duration_s=40, cfg=cfg)
    v = watch(broker, "mower1")
    try:
        wait_state(v, "mower1", "IDLE", UP_S)
        assert ctl(broker, "operator", "mower1", "start")[0] == 0
        wait_state(v, "mower1", "RUNNING", 5)
        time.sleep(1.0)
        before = payloads(v, "mower1", "state")[-1]
        t_kill = before["t_s"]
        broker.kill()
        time.sleep(outage_s)
        n = len(v.connacks)
        broker.restart()
        v.wait_connected(n + 1, 5)
        v.messages.clear()
        for t in ("events", "state", "availability"):  # the broker kept no subscription
            v.subscribe(f"mower/mower1/{t}")
        # the robot is back within 5 s of the broker's return, with a fresh retained state
        v.expect("mower/mower1/availability", "online", timeout_s=5.5)
        fresh = json.loads(v.expect("mower/mower1/state", timeout_s=1).payload)
        assert fresh["t_s"] > t_kill + outage_s - 1.0
        mowed_m = fresh["mission"]["done_m"] - before["mission"]["done_m"]
        # and running (link_policy pause: again, once resume_delay_s has passed)
        v._wait(
            lambda: any(x["state"] == "RUNNING" for x in payloads(v, "mower1", "state")),
            CFG.safety.resume_delay_s + 3.0,
            "a RUNNING state after the outage",
        )
        time.sleep(2.0)
    finally:
        summary = robot.finish()
        v.close()
        broker.stop()
    return summary, t_kill, mowed_m


def test_the_broker_killed_mid_run_costs_the_loop_nothing_and_the_link_comes_back(tmp_path):
    # the same lane without a broker, at the same time: the loop's overruns to compare
    baseline = Robot(None, "alone", tmp_path, scenario(tmp_path, 20.0), duration_s=24,
                     wait_start=False)  # fmt: skip
    try:
        s, t_kill, mowed_m = _outage(tmp_path, "continue", outage_s=8.0)
    finally:
        b = baseline.finish()
    # unattended (link_policy continue): it mowed on through the outage
    assert [x["reason"] for x in s["stops"]] == ["sigterm"]
    assert mowed_m >= 0.7 * CFG.control.cruise_mps * 8.0 and not s["collisions"]
    # the loop never waited on the broker from the kill to the end. A publish waited for, or
    # a read of a link that is down, lasts until the broker is back or paho gives up:
    # seconds, tens of periods (a connect to the killed broker on this host is refused at
    # once: milliseconds, a tick's overrun at most, which the count below bounds). What this
    # 2-core machine's other processes (the baseline robot, the broker, this test) cost a step
    # is a few periods at worst, so: no step from the kill on took 0.25 s, and the overruns
    # are few. They are compared with the robot without a broker in its own last stretch of
    # the same length, run at the same time on the same cores, for the record only: CI saw 9
    # against 1 once, from the scheduler, not the link (counts, not wall-clock times, are
    # what a test can hold to).
    window_s = s["sim_time_s"] - t_kill
    t_from = b["sim_time_s"] - window_s
    assert t_from > 0 and all(len(t["overrun_at_s"]) < OVERRUN_LOG for t in s["loop"].values())

    def after(loop, t0):
        return {
            k: [d for x, d in zip(t["overrun_at_s"], t["overrun_ms"], strict=True) if x >= t0]
            for k, t in loop.items()
        }

    over, base = after(s["loop"], t_kill), after(b["loop"], t_from)
    longest_ms = max((d for v in over.values() for d in v), default=0.0)
    ticks_in_window = window_s / LOOP_PERIOD_S
    n_over = sum(len(v) for v in over.values())
    assert longest_ms < 250.0, (over, base)
    assert n_over <= 0.03 * ticks_in_window, (over, base)
    ticks = s["loop"]["sense"]["runs"] / s["sim_time_s"]
    assert ticks == pytest.approx(50.0, rel=0.02)  # the loop kept its period throughout


def test_link_policy_pause_pauses_without_the_broker_and_resumes_with_it(tmp_path):
    s, t_kill, mowed_m = _outage(tmp_path, "pause", outage_s=6.0)
    # supervised: it stopped link_timeout_s after the kill, and stood until the broker's return
    assert mowed_m <= CFG.control.cruise_mps * (2.0 + 0.5 + STOP_BOUND_S)
    reasons = [x["reason"] for x in s["stops"]]
    assert reasons[0] == "operator_link_lost", reasons
    t_pause = s["stops"][0]["t_s"]
    assert t_kill + 2.0 <= t_pause <= t_kill + 2.0 + 1.5  # link_timeout_s after the kill
    assert reasons[1:] == ["sigterm"]  # it resumed by itself once the broker was back
