"""Measurements that choose the HIL time dilation factor (``hil/run_suite.sh``).

``python -m tests.hil.calibrate cpu [N [P]]``   seconds for a fixed Python + numpy workload
                                                (best of N runs, P seconds apart)
``python -m tests.hil.calibrate rtt vcan0``     median request/response round trip on a
                                                SocketCAN channel (responder in a 2nd process)
The guest's slowdown is its cpu seconds over the host's; K is that ratio, rounded up.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

import numpy as np

REQ_ID, RESP_ID = 0x601, 0x581  # SDO request to node 1 and its response
UPLOAD_1000 = bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0])  # SDO upload 0x1000:00


def cpu_seconds(repeat: int = 5, pause_s: float = 0.0) -> float:
    """Best of ``repeat`` runs of a workload shaped like the loop: Python and small arrays,
    ``pause_s`` apart (so that a few seconds of a noisy host cannot spoil every run)."""
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(20000, 3))
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        acc = 0.0
        for i in range(1_200_000):
            acc += (i % 7) * 0.5
        for _ in range(160):
            d = np.hypot(pts[:, 0], pts[:, 1])
            acc += float(np.sort(d)[100]) + float(pts[d < 1.0].mean())
        best = min(best, time.perf_counter() - t0)
        time.sleep(pause_s)
    return best


def echo(channel: str) -> None:
    import can

    with can.Bus(interface="socketcan", channel=channel) as bus:
        print("ready", flush=True)
        while True:
            msg = bus.recv(5.0)
            if msg is None:
                return
            if msg.arbitration_id == REQ_ID:
                data = bytes([0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00])
                bus.send(can.Message(arbitration_id=RESP_ID, data=data, is_extended_id=False))


def rtt_seconds(channel: str, n: int = 50) -> float:
    import can

    child = subprocess.Popen(
        [sys.executable, "-m", "tests.hil.calibrate", "echo", channel],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        out = []
        with can.Bus(interface="socketcan", channel=channel) as bus:
            req = can.Message(arbitration_id=REQ_ID, data=UPLOAD_1000, is_extended_id=False)
            for _ in range(n):
                t0 = time.perf_counter()
                bus.send(req)
                while True:
                    msg = bus.recv(2.0)
                    if msg is None:
                        raise RuntimeError("no SDO response")
                    if msg.arbitration_id == RESP_ID:
                        break
                out.append(time.perf_counter() - t0)
        return statistics.median(out)
    finally:
        child.kill()
        child.wait()


def main(argv: list[str]) -> int:
    if argv[:1] == ["cpu"] and len(argv) <= 3:
        repeat = int(argv[1]) if len(argv) > 1 else 5
        pause_s = float(argv[2]) if len(argv) > 2 else 0.0
        print(f"{cpu_seconds(repeat, pause_s):.4f}")
    elif argv[:1] == ["rtt"] and len(argv) == 2:
        print(f"{rtt_seconds(argv[1]):.6f}")
    elif argv[:1] == ["echo"] and len(argv) == 2:
        echo(argv[1])
    else:
        print(__doc__, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
