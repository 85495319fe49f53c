"""The robot's MQTT client (paho-mqtt): commands in, state, events and results out.

The loop never waits on the network. paho's network thread receives: a command is parsed and
checked there (commands.parse_command; a malformed one gets its refusal at once, from that
thread) and offered to the controller's bounded inbox, which the loop takes at the start of
its next tick. Going out, the loop's frame sink (:meth:`MqttLink.sink`, at the end of each
tick) builds small dicts (operator_api.Reporter) and appends them to a bounded outbox, the
newest state in one slot; this link's own publisher thread encodes and hands them to paho.
Nothing in the loop's thread takes a lock another thread may hold.

The broker: ``operator.broker_url`` (``mqtt[s]://USER@HOST:PORT``), the account's password
from a file, TLS with ``ca_file`` (and a client certificate); the last will marks the robot
``offline`` (retained) when its connection drops, and a clean exit publishes the same.
Reconnects back off from 1 s to 4 s, so the link is back within 5 s of the broker's return;
on every connect it subscribes its command topic and Home Assistant's birth topic and
publishes ``online``, the discovery configs, the operator page's ``controls`` and ``map``, the
mowed ``coverage`` and the newest state (retained: fresh for every late subscriber). The
coverage track grows in the sink (a point per 0.25 m mowed) and goes out at most every
``COVERAGE_PERIOD_S``, encoded by the publisher. The link policy ``pause`` tells the
supervisor to pause after ``link_timeout_s`` without a broker (:meth:`lost`); ``continue``
never does.
"""

from __future__ import annotations

import json
import logging
import ssl
import threading
import time
from collections import deque
from collections.abc import Callable

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion

from mower_ctl.commands import COMMAND_WORDS, CommandInbox, CommandResult, parse_command
from mower_ctl.config.operator import OperatorConfig, read_password
from mower_ctl.frame import Frame
from mower_ctl.ha_discovery import discovery_messages
from mower_ctl.operator_api import (
    OFFLINE,
    ONLINE,
    Reporter,
    controls_message,
    refusal_event,
    topics,
)
from mower_ctl.operator_view import CoverageTrack

log = logging.getLogger(__name__)

OUTBOX = 512  # events and results waiting for the publisher at most (then counted, dropped)
PAHO_QUEUE = 1000  # messages paho keeps while the broker is away
PUBLISH_PERIOD_S = 0.01  # the publisher looks at the outbox this often
RECONNECT_MIN_S, RECONNECT_MAX_S = 1, 4
HA_STATUS = "status"  # Home Assistant's birth and will: <prefix>/status
COVERAGE_PERIOD_S = 2.0  # the mowed track goes out at most this often


class MqttLink:
    def __init__(
        self,
        cfg: OperatorConfig,
        inbox: CommandInbox,
        reporter: Reporter,
        clock: Callable[[], float],
        nearest_obstacle_m: Callable[[], float] = lambda: float("inf"),
        site_map: dict | None = None,
        cut_width_m: float = 0.6,
    ):
        """``site_map``: the ``map`` payload (operator_view.py), None: none published."""
        broker = cfg.broker
        if broker is None:
            raise ValueError("operator.broker_url: no broker configured")
        self.cfg, self.broker = cfg, broker
        self.topics = topics(cfg.robot_id)
        self.inbox, self.reporter, self.clock = inbox, reporter, clock
        self.nearest_obstacle_m = nearest_obstacle_m
        self.site_map = site_map
        self.coverage = CoverageTrack(cut_width_m)
        try:
            password = read_password(cfg.password_file)
        except OSError as exc:
            raise ValueError(f"operator.password_file: cannot read it: {exc.strerror}") from None
        self.ha_status = f"{cfg.discovery_prefix}/{HA_STATUS}"
        c = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            client_id=f"mower-ctl-{cfg.robot_id}",
            protocol=mqtt.MQTTv311,
            clean_session=True,
        )
        c.username_pw_set(broker.username or cfg.robot_id, password or None)
        if broker.tls:
            c.tls_set(
                ca_certs=cfg.ca_file or None,
                certfile=cfg.cert_file or None,
                keyfile=cfg.key_file or None,
                cert_reqs=ssl.CERT_REQUIRED,
            )
        c.will_set(self.topics.availability, OFFLINE, qos=1, retain=True)
        c.reconnect_delay_set(RECONNECT_MIN_S, RECONNECT_MAX_S)
        c.max_queued_messages_set(PAHO_QUEUE)
        c.on_connect = self._on_connect
        c.on_disconnect = self._on_disconnect
        c.on_message = self._on_message
        self.client = c
        self.connected = False
        self.connects = 0
        self.down_since_s = clock()
        self.counters = {
            "commands": 0,
            "refused_malformed": 0,
            "refused_full": 0,
            "outbox_dropped": 0,
            "published": 0,
            "publish_failed": 0,
            "connect_refused": 0,
        }
        self._outbox: deque[tuple[str, dict, int]] = deque()
        self._state: dict | None = None  # the newest state, for the publisher
        self._state_sent: dict | None = None
        self._next_state_s = -float("inf")
        self._coverage: tuple[int, float] | None = None  # (points, t_s) due for the publisher
        self._coverage_sent: tuple[int, float] | None = None
        self._next_coverage_s = -float("inf")
        self._stop = threading.Event()
        self._closing = False
        self._publisher = threading.Thread(target=self._publish_loop, name="mqtt-out", daemon=True)

    # ------------------------------------------------------------ life

    def start(self) -> None:
        """Connect in the background (never blocks on the broker) and start publishing."""
        log.info("operator link: %s as %s", self.broker, self.topics.base)
        self.client.connect_async(self.broker.host, self.broker.port, self.cfg.keepalive_s)
        self.client.loop_start()
        self._publisher.start()

    def close(self, timeout_s: float = 1.0) -> None:
        """``offline`` (retained), what waits in the outbox, then disconnect; bounded."""
        self._stop.set()
        self._closing = True
        if self._publisher.is_alive():
            self._publisher.join(timeout_s)
        self._drain()
        if self.connected:
            info = self.client.publish(self.topics.availability, OFFLINE, qos=1, retain=True)
            try:
                info.wait_for_publish(timeout_s)
            except (RuntimeError, ValueError):
                pass
        self.client.disconnect()
        self.client.loop_stop()

    def lost(self, now_s: float) -> bool:
        """The link policy asks for a pause: ``pause`` and no broker for link_timeout_s."""
        return (
            self.cfg.link_policy == "pause"
            and not self.connected
            and now_s - self.down_since_s >= self.cfg.link_timeout_s
        )

    # ------------------------------------------------------------ the loop's side

    def sink(self, f: Frame) -> None:
        """The end of a tick (loop thread): results, events and, when due, the state."""
        if f.guarded is None:
            return
        for r in f.results:
            self._queue(self.topics.result, r.as_dict(), 1)
        events = self.reporter.events(f)
        for e in events:
            self._queue(self.topics.events, e, 1)
        changed = any(e["type"] == "state" for e in events)
        if changed or f.t_s >= self._next_state_s:
            self._state = self.reporter.state(f, self.nearest_obstacle_m())
            self._next_state_s = f.t_s + 1.0 / self.cfg.state_rate_hz
        self._track(f)

    def _track(self, f: Frame) -> None:
        """The mowed track: a new one on an accepted abort; out when due and grown."""
        track = self.coverage
        cleared = any(r.accepted and r.command == "abort" for r in f.results)
        if cleared:
            track.clear()
        if f.localized is not None:
            p = f.localized.pose
            track.add(p.x_m, p.y_m, f.guarded.decision.blade_on)
        due = self._coverage
        if cleared or (f.t_s >= self._next_coverage_s and (due is None or due[0] != track.count)):
            self._coverage = (track.count, f.t_s)
            self._next_coverage_s = f.t_s + COVERAGE_PERIOD_S

    def _queue(self, topic: str, payload: dict, qos: int) -> None:
        if len(self._outbox) >= OUTBOX:
            self.counters["outbox_dropped"] += 1
            return
        self._outbox.append((topic, payload, qos))

    # ------------------------------------------------------------ the publisher thread

    def _publish_loop(self) -> None:
        while not self._stop.is_set():
            self._drain()
            time.sleep(PUBLISH_PERIOD_S)

    def _drain(self) -> None:
        while True:
            try:
                topic, payload, qos = self._outbox.popleft()
            except IndexError:
                break
            self._publish(topic, json.dumps(payload), qos, False)
        state = self._state
        if state is not None and state is not self._state_sent and self.connected:
            self._state_sent = state
            self._publish(self.topics.state, json.dumps(state), 0, True)
        cov = self._coverage
        if cov is not None and cov is not self._coverage_sent and self.connected:
            self._coverage_sent = cov
            self._publish(self.topics.coverage, self.coverage.payload_json(*cov), 0, True)

    def _publish(self, topic: str, payload: str, qos: int, retain: bool) -> None:
        info = self.client.publish(topic, payload, qos=qos, retain=retain)
        if info.rc == mqtt.MQTT_ERR_SUCCESS:
            self.counters["published"] += 1
        else:
            self.counters["publish_failed"] += 1

    # ------------------------------------------------------------ paho's thread

    def _on_connect(self, client, _userdata, _flags, reason_code, _properties) -> None:
        if reason_code.is_failure:
            self.counters["connect_refused"] += 1
            log.error("operator link: the broker refused the connection: %s", reason_code)
            return
        self.connected = True
        self.connects += 1
        log.info("operator link: connected to %s (connection %d)", self.broker, self.connects)
        client.subscribe([(self.topics.command, 1), (self.ha_status, 1)])
        client.publish(self.topics.availability, ONLINE, qos=1, retain=True)
        self._announce()
        controls = controls_message(COMMAND_WORDS)
        client.publish(self.topics.controls, json.dumps(controls), qos=1, retain=True)
        if self.site_map is not None:
            client.publish(self.topics.map, json.dumps(self.site_map), qos=1, retain=True)
        self._state_sent = None  # the newest state again, retained for late subscribers
        self._coverage_sent = None  # and the track

    def _announce(self) -> None:
        if not self.cfg.discovery:
            return
        for topic, payload in discovery_messages(self.cfg.robot_id, self.cfg.discovery_prefix):
            self.client.publish(topic, json.dumps(payload), qos=1, retain=True)

    def _on_disconnect(self, _client, _userdata, _flags, reason_code, _properties) -> None:
        if self.connected and not self._closing:
            self.down_since_s = self.clock()
            log.warning("operator link: disconnected (%s); reconnecting", reason_code)
        self.connected = False

    def _on_message(self, _client, _userdata, msg: mqtt.MQTTMessage) -> None:
        if msg.topic == self.ha_status:
            if msg.payload == b"online":  # Home Assistant restarted: announce again
                self._announce()
            return
        if msg.topic != self.topics.command:
            return
        now = self.clock()
        request = parse_command(msg.payload, source="mqtt", now_s=now)
        if isinstance(request, CommandResult):
            self.counters["refused_malformed"] += 1
            log.warning("operator link: command refused: %s", request.reason)
            self._answer(request)
            return
        self.counters["commands"] += 1
        if not self.inbox.offer(request):
            self.counters["refused_full"] += 1
            full = CommandResult(
                request.id,
                request.command.value,
                False,
                f"{self.inbox.capacity} commands already wait for the loop",
                now,
                received_s=now,
            )
            self._answer(full)

    def _answer(self, r: CommandResult) -> None:
        """A refusal decided here, not by the loop: straight out on both topics."""
        self._publish(self.topics.result, json.dumps(r.as_dict()), 1, False)
        self._publish(self.topics.events, json.dumps(refusal_event(r)), 1, False)
