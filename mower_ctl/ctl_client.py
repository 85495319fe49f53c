"""``mower-ctl ctl``: a terminal's client of the operator interface (the robot's MQTT topics).

    mower-ctl ctl --broker mqtt://operator@127.0.0.1:1883 --robot mower1 pause
    mower-ctl ctl ... status      # the retained state, once
    mower-ctl ctl ... watch       # events as they happen and the state line, until Ctrl-C

A command is published with a fresh id and answered by the robot's result with that id:
``accepted: ...`` (exit 0) or ``refused: ...`` (exit 1); no answer within ``--timeout``
is exit 1 as well, and so is a broker that refuses or cannot be reached. The password comes
from ``--password-file`` or ``$MOWER_MQTT_PASSWORD_FILE``, never from the command line.
"""

from __future__ import annotations

import json
import queue
import signal
import ssl
import sys
import threading
import time
import uuid

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion

from mower_base import cmdline
from mower_ctl.config.operator import BrokerUrl, read_password
from mower_ctl.operator_api import topics

CONNECT_TIMEOUT_S = 5.0
WATCH_PERIOD_S = 2.0


def state_line(s: dict) -> str:
    """One line of a state payload, as the controller's status line reads."""
    m, g, p = s.get("mission") or {}, s.get("gnss") or {}, s.get("pose") or {}
    why = f" ({s['reason']})" if s.get("reason") else ""
    mission = f" pass {m['pass']}/{m['passes']} {m.get('percent')}%" if m else ""
    near = s.get("nearest_obstacle_m")
    across = p.get("sigma_across_rows_m")
    held = "" if across is None else f" (across the rows {across} m)"
    return (
        f"{s.get('robot_id')}: {s.get('state')}{why}{mission} gnss {g.get('fix')}"
        f" ({g.get('satellites')} sats) sigma {p.get('sigma_m')} m{held} speed {s.get('speed_mps')}"
        f" m/s blade {'on' if s.get('blade_on') else 'off'}"
        f" nearest {'-' if near is None else near} m"
    )


class Client:
    def __init__(self, broker: BrokerUrl, robot_id: str, password: str, ca_file: str = ""):
        self.topics = topics(robot_id)
        self.messages: queue.Queue[tuple[str, bytes]] = queue.Queue()
        self._connected = threading.Event()
        self._subscribed = threading.Event()
        self.refused: str | None = None
        c = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            client_id=f"mower-ctl-ctl-{uuid.uuid4().hex[:8]}",
            protocol=mqtt.MQTTv311,
        )
        if broker.username:
            c.username_pw_set(broker.username, password or None)
        if broker.tls:
            c.tls_set(ca_certs=ca_file or None, cert_reqs=ssl.CERT_REQUIRED)
        c.on_connect = self._on_connect
        c.on_subscribe = lambda *_: self._subscribed.set()
        c.on_message = lambda _c, _u, msg: self.messages.put((msg.topic, msg.payload))
        self.client, self.broker = c, broker

    def _on_connect(self, _client, _userdata, _flags, reason_code, _properties) -> None:
        if reason_code.is_failure:
            self.refused = str(reason_code)
        self._connected.set()

    def connect(self, topics: list[str]) -> str | None:
        """Connected and subscribed; else why not."""
        try:
            self.client.connect(self.broker.host, self.broker.port, keepalive=30)
        except (OSError, ssl.SSLError) as exc:
            return f"cannot reach {self.broker}: {exc}"
        self.client.loop_start()
        if not self._connected.wait(CONNECT_TIMEOUT_S):
            return f"no answer from {self.broker} within {CONNECT_TIMEOUT_S:g} s"
        if self.refused is not None:
            return f"{self.broker} refused the connection: {self.refused}"
        self.client.subscribe([(t, 1) for t in topics])
        if not self._subscribed.wait(CONNECT_TIMEOUT_S):
            return f"{self.broker} did not confirm the subscription"
        return None

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()

    def next_message(self, deadline: float) -> tuple[str, bytes] | None:
        try:
            return self.messages.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            return None


def run_ctl(args) -> int:
    """The ``ctl`` subcommand; exit 0 accepted/shown, 1 refused/unanswered/unreachable."""
    try:
        password = read_password(args.password_file or "")
    except OSError as exc:
        print(f"mower-ctl ctl: password file: {exc}", file=sys.stderr)
        return cmdline.EXIT_BAD_USAGE
    cl = Client(args.broker, args.robot, password, args.ca_file or "")
    t = cl.topics
    topics = {"status": [t.state, t.availability], "watch": [t.events, t.state, t.availability]}
    problem = cl.connect(topics.get(args.action, [t.result]))
    if problem is not None:
        print(f"mower-ctl ctl: {problem}", file=sys.stderr)
        cl.close()
        return cmdline.EXIT_RUN_FAILED
    try:
        if args.action == "status":
            return _status(cl, args.timeout)
        if args.action == "watch":
            return _watch(cl)
        return _command(cl, args.action, args.timeout)
    finally:
        cl.close()


def _command(cl: Client, word: str, timeout_s: float) -> int:
    cid = uuid.uuid4().hex[:12]
    cl.client.publish(cl.topics.command, json.dumps({"id": cid, "command": word}), qos=1)
    deadline = time.monotonic() + timeout_s
    while (m := cl.next_message(deadline)) is not None:
        try:
            r = json.loads(m[1])
        except ValueError:
            continue
        if isinstance(r, dict) and r.get("id") == cid:
            print(f"{'accepted' if r.get('accepted') else 'refused'}: {r.get('reason')}")
            return cmdline.EXIT_OK if r.get("accepted") else cmdline.EXIT_RUN_FAILED
    print(
        f"mower-ctl ctl: no answer from {cl.topics.base} within {timeout_s:g} s "
        "(is the robot online, and may this account command it?)",
        file=sys.stderr,
    )
    return cmdline.EXIT_RUN_FAILED


def _status(cl: Client, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    availability = "unknown"
    while (m := cl.next_message(deadline)) is not None:
        topic, payload = m
        if topic == cl.topics.availability:
            availability = payload.decode("utf-8", "replace")
        elif topic == cl.topics.state:
            try:
                line = state_line(json.loads(payload))
            except (ValueError, TypeError, KeyError, AttributeError):
                continue
            if availability == "unknown":  # retained as well: it may come just after
                m = cl.next_message(time.monotonic() + 0.5)
                if m is not None and m[0] == cl.topics.availability:
                    availability = m[1].decode("utf-8", "replace")
            print(f"{line} [{availability}]")
            return cmdline.EXIT_OK
    print(f"mower-ctl ctl: no state of {cl.topics.base} within {timeout_s:g} s", file=sys.stderr)
    return cmdline.EXIT_RUN_FAILED


def _watch(cl: Client) -> int:
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    shown: tuple | None = None
    shown_at = -1e9
    while not stop.is_set():
        m = cl.next_message(time.monotonic() + 0.2)
        if m is None:
            continue
        topic, payload = m
        text = payload.decode("utf-8", "replace")
        if topic == cl.topics.state:
            try:
                state = json.loads(text)
                line = state_line(state)
            except (ValueError, TypeError, KeyError, AttributeError):
                continue
            # the line when the state or its reason change, else every WATCH_PERIOD_S
            key = (state.get("state"), state.get("reason"))
            if key != shown or time.monotonic() - shown_at >= WATCH_PERIOD_S:
                print(line, flush=True)
                shown, shown_at = key, time.monotonic()
        elif topic == cl.topics.events:
            print(f"event: {text}", flush=True)
        else:
            print(f"availability: {text}", flush=True)
    return cmdline.EXIT_OK
