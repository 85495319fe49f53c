"""What the operator interface publishes, from a real lockstep run's frames: the state's
fields, the events, and Home Assistant's discovery configs checked against the keys Home
Assistant documents for MQTT discovery (home-assistant.io/integrations/lawn_mower.mqtt,
sensor.mqtt, binary_sensor.mqtt, and the shared device / origin / availability keys)."""

from __future__ import annotations

import json
import math
import re

import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.commands import Command, CommandRequest, parse_command
from mower_ctl.config import load_config, load_scenario
from mower_ctl.geo import LocalFrame, RowFrame
from mower_ctl.ha_discovery import discovery_messages
from mower_ctl.operator_api import ACTIVITY, Reporter, topics
from mower_ctl.sim import DEFAULT_CONFIG, SimRun

# the tests share the module's run: one worker takes them all (--dist loadgroup)
pytestmark = [pytest.mark.timeout(120), pytest.mark.xdist_group(__name__)]

# the keys Home Assistant documents for MQTT discovery, by component (a subset of each list:
# every key we use must be one of these)
COMMON = {
    "availability", "availability_mode", "availability_template", "availability_topic",
    "device", "enabled_by_default", "encoding", "entity_category", "icon",
    "json_attributes_template", "json_attributes_topic", "name", "default_entity_id",
    "origin", "payload_available", "payload_not_available", "qos", "unique_id",
    "entity_picture",
}  # fmt: skip
DOCUMENTED = {
    "lawn_mower": COMMON | {
        "activity_state_topic", "activity_value_template", "dock_command_template",
        "dock_command_topic", "optimistic", "pause_command_template", "pause_command_topic",
        "retain", "start_mowing_command_template", "start_mowing_command_topic",
    },
    "sensor": COMMON | {
        "device_class", "expire_after", "force_update", "last_reset_value_template",
        "options", "suggested_display_precision", "state_class", "state_topic",
        "unit_of_measurement", "value_template",
    },
    "binary_sensor": COMMON | {
        "device_class", "expire_after", "force_update", "off_delay", "payload_off",
        "payload_on", "state_topic", "value_template",
    },
}  # fmt: skip
DEVICE_KEYS = {
    "configuration_url", "connections", "hw_version", "identifiers", "manufacturer", "model",
    "model_id", "name", "serial_number", "suggested_area", "sw_version", "via_device",
}  # fmt: skip
ORIGIN_KEYS = {"name", "sw_version", "support_url"}
ACTIVITIES = {"mowing", "paused", "docked", "error", "returning"}  # LawnMowerActivity


@pytest.fixture(scope="module")
def taped():
    """A short vehicle-like run (wait for a start, start at 2 s, pause at 6 s) with the
    reporter fed every frame, as the MQTT link's sink is."""
    cfg = load_config(DEFAULT_CONFIG)
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    r = SimRun(sc, cfg, wait_start=True, commands=((2.0, "start"), (6.0, "pause")), duration_s=9)
    rep = Reporter(
        "mower1", LocalFrame.from_world(sc.world), r.ctl.supervisor, 0.0, rows=lambda: r.ctl.rows
    )
    tape = {"states": [], "events": [], "true_xy": []}

    def sink(f) -> None:
        tape["events"].extend(rep.events(f))
        tape["states"].append(rep.state(f, r.ctl.telemetry.nearest_obstacle_m))
        v = r.orchard.vehicle
        tape["true_xy"].append((v.x_m, v.y_m))

    r.ctl.add_frame_sink("reporter", sink)
    r.run()
    return tape


def test_the_state_carries_what_an_operator_needs(taped):
    states = taped["states"]
    json.dumps(states, allow_nan=False)  # plain JSON: no NaN, no infinity, no arrays
    running = next(s for s in states if s["state"] == "RUNNING" and s["t_s"] > 4.0)
    assert running["activity"] == "mowing" and running["blade_on"] is True
    assert running["gnss"] == {
        "fix": "rtk_fixed",
        "quality": 4,
        "satellites": running["gnss"]["satellites"],
        "correction_age_s": running["gnss"]["correction_age_s"],
    }
    assert running["gnss"]["satellites"] > 4
    # the simulated caster sends an epoch each second: never older than that
    ages = [s["gnss"]["correction_age_s"] for s in states if s["t_s"] > 1.0]
    assert max(ages) <= 1.0 and min(ages) == 0.0
    assert abs(running["pose"]["lat_deg"] - 36.2) < 1e-3 and running["pose"]["sigma_m"] < 0.05
    # between the trunk rows of paper field 1 the lane is held, and under RTK fixed the pose
    # is known across the rows to centimetres; a state without a hold has none
    poses = [s["pose"] for s in states if s["state"] == "RUNNING"]
    held = [p for p in poses if p["lane_held"]]
    assert len(held) > 0.5 * len(poses)
    assert all(0.0 < p["sigma_across_rows_m"] < 0.05 for p in held)
    assert all(p["sigma_across_rows_m"] is None for p in poses if not p["lane_held"])
    m = running["mission"]
    assert (m["pass"], m["passes"], m["complete"]) == (1, 1, False)
    assert m["done_m"] + m["left_m"] == pytest.approx(20.0, abs=0.01) and 0 < m["percent"] < 100
    assert running["speed_mps"] == pytest.approx(0.5, abs=0.05)
    last = states[-1]
    assert last["state"] == "PAUSED" and last["reasons"] == ["operator_pause"]
    assert last["activity"] == "paused" and not last["blade_on"]
    (stop,) = last["stops"]
    assert stop["t_s"] == pytest.approx(6.0, abs=0.03) and stop["reason"] == "operator_pause"
    # where it stopped: the pose of that tick
    at_stop = next(s for s in states if s["t_s"] >= stop["t_s"])["pose"]
    assert math.dist((stop["x_m"], stop["y_m"]), (at_stop["x_m"], at_stop["y_m"])) < 0.05
    assert last["uptime_s"] == pytest.approx(last["t_s"], abs=0.5)


def test_the_state_carries_what_the_page_draws(taped):
    """The pose in the local frame (the true one within the filter's error), the planned path
    ahead of the robot, the obstacles perceived where the scenario put them, the time left."""
    states = taped["states"]
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    rows = RowFrame.from_world(sc.world)
    i, running = next((i, s) for i, s in enumerate(states) if s["state"] == "RUNNING"
                      and s["t_s"] > 4.0)  # fmt: skip
    p = running["pose"]
    assert math.dist((p["x_m"], p["y_m"]), taped["true_xy"][i]) < 0.1
    path = running["path_enu_m"]
    assert 2 <= len(path) <= 24
    s_path = [rows.to_row(x, y)[0] for x, y in path]
    s_robot = rows.to_row(p["x_m"], p["y_m"])[0]
    assert s_path == sorted(s_path) and s_path[-1] > s_robot + 1.0  # ahead, along the row
    m = running["mission"]
    assert m["time_left_s"] == pytest.approx(m["left_m"] / 0.5, abs=1.0)
    seen = [o for s in states for o in s["obstacles"]]
    assert seen, "no obstacle in any state"
    for o in seen:  # each one perceived near one of the scenario's obstacles
        sd = rows.to_row(o["x_m"], o["y_m"])
        assert min(math.dist(sd, ob.at) for ob in sc.obstacles) < 0.5, (o, sd)


def test_events_are_the_state_changes_in_order(taped):
    changes = [(e["from"], e["to"]) for e in taped["events"] if e["type"] == "state"]
    assert changes == [(None, "INIT"), ("INIT", "IDLE"), ("IDLE", "RUNNING"), ("RUNNING", "PAUSED")]


def test_discovery_configs_use_only_documented_keys(taped):
    msgs = discovery_messages("mower1")
    names = [t for t, _ in msgs]
    assert len(set(names)) == len(names)
    assert len({p["unique_id"] for _, p in msgs}) == len(msgs)
    state = taped["states"][-1]
    for topic, payload in msgs:
        m = re.fullmatch(r"homeassistant/(\w+)/mower1/(\w+)/config", topic)
        assert m, topic  # <prefix>/<component>/<node_id = robot id>/<object_id>/config
        component = m.group(1)
        assert set(payload) <= DOCUMENTED[component], set(payload) - DOCUMENTED[component]
        assert set(payload["device"]) <= DEVICE_KEYS and set(payload["origin"]) <= ORIGIN_KEYS
        assert payload["availability_topic"] == topics("mower1").availability
        assert (payload["payload_available"], payload["payload_not_available"]) == (
            "online",
            "offline",
        )
        json.dumps(payload, allow_nan=False)
        # every template reads fields the state really has
        for key in ("value_template", "activity_value_template", "json_attributes_template"):
            for path in re.findall(r"value_json\.([\w.]+)", payload.get(key, "")):
                node = state
                for part in path.split("."):
                    assert isinstance(node, dict) and part in node, (topic, path)
                    node = node[part]
        for key in ("state_topic", "activity_state_topic", "json_attributes_topic"):
            if key in payload:
                assert payload[key] == topics("mower1").state


def test_home_assistant_buttons_are_our_commands():
    (topic, mower), *_ = discovery_messages("mower1")
    assert topic == "homeassistant/lawn_mower/mower1/mower/config"
    for key, cmd in (("start_mowing", Command.START), ("pause", Command.PAUSE)):
        assert mower[f"{key}_command_topic"] == "mower/mower1/command"
        r = parse_command(mower[f"{key}_command_template"].encode())
        assert isinstance(r, CommandRequest) and r.command is cmd
    assert "dock_command_topic" not in mower  # no dock to return to
    assert set(ACTIVITY.values()) <= ACTIVITIES
