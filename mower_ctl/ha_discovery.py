"""Home Assistant MQTT discovery for one robot (pure: topics and JSON-able payloads).

Each entity is a retained config on ``<prefix>/<component>/<robot_id>/<object_id>/config``
(the node id is the robot's: its account may write exactly that subtree, systemd/mosquitto/
mower-ctl.acl). All read the robot's retained state (operator_api.Reporter.state) and share
its availability topic and one device, so Home Assistant shows one mower with its sensors:

- ``lawn_mower`` (activity mowing / paused / docked / error from the state's ``activity``;
  Home Assistant's start_mowing and pause publish our ``start`` and ``pause`` commands);
- sensors: the supervisor's state, its reason, the GNSS fix, satellites, mission progress
  (percent), speed;
- a binary sensor for the blade.

The robot has no dock to return to, so the lawn mower offers no dock command.
"""

from __future__ import annotations

import json

from mower_ctl import __version__
from mower_ctl.operator_api import OFFLINE, ONLINE, topics


def _value(path: str) -> str:
    return "{{ value_json." + path + " }}"


def discovery_messages(robot_id: str, prefix: str = "homeassistant") -> list[tuple[str, dict]]:
    """(topic, payload) of every entity of the robot, to be published retained."""
    t = topics(robot_id)
    device = {
        "identifiers": [f"mower-ctl-{robot_id}"],
        "name": f"Orchard mower {robot_id}",
        "manufacturer": "mower-ctl",
        "model": "orchard mowing robot",
        "sw_version": __version__,
    }
    common = {
        "availability_topic": t.availability,
        "payload_available": ONLINE,
        "payload_not_available": OFFLINE,
        "device": device,
        "origin": {"name": "mower-ctl", "sw_version": __version__},
    }

    def command(word: str) -> str:
        return json.dumps({"id": f"ha-{word}", "command": word})

    out = [
        (
            f"{prefix}/lawn_mower/{robot_id}/mower/config",
            {
                **common,
                "name": None,  # the device's name: the mower itself
                "unique_id": f"mower-ctl-{robot_id}-mower",
                "activity_state_topic": t.state,
                "activity_value_template": _value("activity"),
                "start_mowing_command_topic": t.command,
                "start_mowing_command_template": command("start"),
                "pause_command_topic": t.command,
                "pause_command_template": command("pause"),
                "json_attributes_topic": t.state,
                "json_attributes_template": "{{ {'reason': value_json.reason,"
                " 'faults': value_json.faults} | tojson }}",
            },
        )
    ]
    sensors = [
        ("state", "State", _value("state"), {"icon": "mdi:state-machine"}),
        ("reason", "Reason", _value("reason"), {"icon": "mdi:information-outline"}),
        ("gnss_fix", "GNSS fix", _value("gnss.fix"), {"icon": "mdi:crosshairs-gps"}),
        (
            "satellites",
            "Satellites",
            _value("gnss.satellites"),
            {"state_class": "measurement", "icon": "mdi:satellite-variant"},
        ),
        (
            "progress",
            "Mission progress",
            "{{ value_json.mission.percent if value_json.mission else none }}",
            {
                "unit_of_measurement": "%",
                "state_class": "measurement",
                "icon": "mdi:progress-check",
            },
        ),
        (
            "speed",
            "Speed",
            _value("speed_mps"),
            {"unit_of_measurement": "m/s", "device_class": "speed", "state_class": "measurement"},
        ),
    ]
    for object_id, name, template, extra in sensors:
        out.append(
            (
                f"{prefix}/sensor/{robot_id}/{object_id}/config",
                {
                    **common,
                    "name": name,
                    "unique_id": f"mower-ctl-{robot_id}-{object_id}",
                    "state_topic": t.state,
                    "value_template": template,
                    **extra,
                },
            )
        )
    out.append(
        (
            f"{prefix}/binary_sensor/{robot_id}/blade/config",
            {
                **common,
                "name": "Blade",
                "unique_id": f"mower-ctl-{robot_id}-blade",
                "state_topic": t.state,
                "value_template": "{{ 'ON' if value_json.blade_on else 'OFF' }}",
                "payload_on": "ON",
                "payload_off": "OFF",
                "device_class": "running",
            },
        )
    )
    return out
