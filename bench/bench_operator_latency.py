"""From an operator's publish to the gate: how long a command takes (printed, never asserted).

    .venv/bin/python bench/bench_operator_latency.py [--commands 200]

A real Mosquitto on 127.0.0.1 (tests/mqtt_broker.py, the shipped ACL), ``mower-ctl --sim
--realtime --wait-start --broker ...`` as its own process, and an operator client in this
one. The operator starts the robot, then sends pause and resume alternately (``--commands``
in all, one every 0.15 s) and times each from its publish to the robot's result:

- in the loop: the result's ``t_s - received_s``, the time the command waited in the inbox
  for the next tick to begin and be decided there (the tick that gates the drives): one
  tick (20 ms) at most, by design;
- end to end: publish -> result received, on this process's monotonic clock: broker
  delivery both ways, paho's threads, the wait for the tick, the link's publisher;
- the anchor, in the same run: the same publish delivered back to this client (it
  subscribes the command topic too), the broker's own loopback delivery. The end-to-end
  figure is also printed as a ratio to it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import paho.mqtt.client as mqtt  # noqa: E402
from paho.mqtt.enums import CallbackAPIVersion  # noqa: E402

from tests.mqtt_broker import Broker  # noqa: E402

TICK_S = 0.02


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, math.ceil(q * len(xs)) - 1))]


def line(name: str, xs: list[float]) -> str:
    return (
        f"{name:34s} n {len(xs):4d}  p50 {1e3 * pct(xs, 0.5):6.2f}  p99 {1e3 * pct(xs, 0.99):6.2f}"
        f"  max {1e3 * max(xs):6.2f} ms"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--commands", type=int, default=200, help="pause/resume commands to time")
    args = ap.parse_args()
    if not 10 <= args.commands <= 5000:
        print("--commands: 10 to 5000", file=sys.stderr)
        return 2
    tmp = Path(tempfile.mkdtemp(prefix="bench-operator-"))
    with Broker(tmp) as broker:
        env = {**os.environ, "MOWER_MQTT_PASSWORD_FILE": str(broker.password_file("mower1"))}
        duration = 8.0 + 0.15 * args.commands + 5.0
        robot = subprocess.Popen(
            [sys.executable, "-m", "mower_ctl.cli", "--sim", "--realtime", "--wait-start",
             "--broker", broker.url("mower1"), "--robot-id", "mower1",
             "--duration", f"{duration:g}"],
            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        got: list[tuple[float, str, bytes]] = []  # (arrival, topic, payload)
        cond = threading.Condition()

        def on_message(_c, _u, m) -> None:
            with cond:
                got.append((time.monotonic(), m.topic, m.payload))
                cond.notify_all()

        op = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="bench-operator")
        op.username_pw_set("operator", broker.password("operator"))
        op.on_message = on_message
        op.connect("127.0.0.1", broker.port)
        op.loop_start()
        t = "mower/mower1"
        for topic in (f"{t}/command/result", f"{t}/availability", f"{t}/command"):
            op.subscribe(topic, qos=0)

        def wait_for(pred, timeout_s: float, what: str):
            with cond:
                if not cond.wait_for(lambda: next(filter(pred, got), None), timeout_s):
                    raise SystemExit(f"no {what} within {timeout_s} s: {robot.stderr.read()}")
                return next(filter(pred, got))

        wait_for(lambda m: m[1].endswith("/availability") and m[2] == b"online", 30, "robot")
        in_loop, end_to_end, anchor = [], [], []

        def send(word: str) -> dict:
            cid = uuid.uuid4().hex[:10].encode()
            t0 = time.monotonic()
            op.publish(
                f"{t}/command", b'{"id": "' + cid + b'", "command": "' + word.encode() + b'"}'
            )
            res = wait_for(
                lambda m: m[1].endswith("/result") and cid in m[2], 5, f"result of {word}"
            )
            echo = wait_for(lambda m: m[1] == f"{t}/command" and cid in m[2], 5, "echo")
            end_to_end.append(res[0] - t0)
            anchor.append(echo[0] - t0)  # the broker's delivery of the same publish to us
            with cond:
                got.clear()
            return json.loads(res[2])

        time.sleep(3.0)  # up to IDLE
        r = send("start")
        assert r["accepted"], r
        end_to_end.clear()
        anchor.clear()
        for k in range(args.commands):
            time.sleep(0.15)
            r = send("pause" if k % 2 == 0 else "resume")
            if r["accepted"] and r["t_s"] is not None and r["received_s"] is not None:
                in_loop.append(r["t_s"] - r["received_s"])
        op.disconnect()
        op.loop_stop()
        robot.terminate()
        robot.wait(30)
    print(f"{args.commands} commands, one every 0.15 s, against mower-ctl --sim --realtime")
    print(line("anchor: broker echo (loopback)", anchor))
    print(line("in the loop: arrival -> decided", in_loop))
    print(line("end to end: publish -> result", end_to_end))
    print(
        f"end to end / anchor: p50 x {pct(end_to_end, 0.5) / pct(anchor, 0.5):.1f}, "
        f"p99 x {pct(end_to_end, 0.99) / pct(anchor, 0.99):.1f}"
    )
    late = sum(x > TICK_S + 0.005 for x in in_loop)
    print(f"in the loop over one tick (+5 ms): {late} of {len(in_loop)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
