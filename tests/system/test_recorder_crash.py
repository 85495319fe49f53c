"""Power cut: ``mower-ctl --sim --record`` SIGKILLed mid-run; the unfinished file reads back
up to its last complete chunk, at least 97 % of what the run had produced, and ``record
info`` says how much it recovered. And a recorder whose disk stalls drops, never blocks."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from mower_ctl.frame import Frame
from mower_ctl.recording import reading
from mower_ctl.recording.recorder import RecorderOptions
from mower_ctl.recording.schemas import RECORDER_TOPIC, TICK_TOPIC
from tests.bare_recorder import bare_recorder

pytestmark = pytest.mark.timeout(300)
CLI = [sys.executable, "-m", "mower_ctl.cli"]
KILL_AT_S = 30.0
# the kill is sent as soon as the status line is read (a pipe's delay is milliseconds; the
# send itself is checked): paced at 1x, the simulation cannot run ahead of the wall clock,
# so at the kill it was at most this far past the line's time
READ_AND_KILL_S = 0.2


def produced_until(path, t_s: float) -> int:
    """Messages of a whole recording up to its last tick at or before ``t_s``."""
    n = last = 0
    for item in reading.scan(path):
        n += 1
        if item.topic == TICK_TOPIC:
            if json.loads(item.data)["t_s"] > t_s:
                break
            last = n
    return last


def test_sigkill_mid_run_loses_at_most_the_last_chunk(tmp_path):
    killed = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.Popen(
        [*CLI, "--sim", "--speedup", "1", "--record", str(killed)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    t_last = None
    try:
        for line in p.stdout:
            if line.startswith("t "):
                t_last = float(line.split()[1])
                if t_last >= KILL_AT_S:
                    read_s = time.monotonic()
                    p.send_signal(signal.SIGKILL)
                    assert time.monotonic() - read_s < READ_AND_KILL_S
                    break
    finally:
        p.kill()
        p.wait(timeout=30)
    assert p.returncode == -signal.SIGKILL and t_last is not None and t_last >= KILL_AT_S
    rec = reading.info(killed)
    assert not rec.finished and rec.chunks > 10 and rec.read_bytes <= rec.size_bytes
    # what the same run produced until the kill (at most READ_AND_KILL_S after the line)
    whole = tmp_path / "whole.mcap"
    subprocess.run(
        [*CLI, "--sim", "--duration", str(KILL_AT_S + 3), "--record", str(whole)],
        check=False,
        capture_output=True,
        timeout=200,
    )
    produced = produced_until(whole, t_last + READ_AND_KILL_S)
    assert rec.messages >= 0.97 * produced, (rec.messages, produced, rec.messages / produced)
    assert rec.last_s >= t_last - 1.0
    out = subprocess.run(
        [*CLI, "record", "info", str(killed), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["finished"] is False and got["messages"] == rec.messages
    assert 0.9 < got["recovered_fraction"] <= 1.0
    text = subprocess.run(
        [*CLI, "record", "info", str(killed)], capture_output=True, text=True, timeout=60
    ).stdout
    assert "UNFINISHED" in text and "recovered" in text


class StallingFile:
    """A disk that stops taking writes until released."""

    def __init__(self, path):
        self.f = open(path, "wb")  # noqa: SIM115
        self.stall = threading.Event()
        self.go = threading.Event()

    def write(self, data):
        if self.stall.is_set():
            self.go.wait(30)
        return self.f.write(data)

    def tell(self):
        return self.f.tell()

    def flush(self):
        self.f.flush()

    def close(self):
        self.f.close()


def test_a_stalled_disk_drops_frames_and_marks_the_file(tmp_path):
    path = tmp_path / "stall.mcap"
    disk = StallingFile(path)
    rec = bare_recorder(
        path, lambda: 0.0, RecorderOptions(queue_frames=8, flush_period_s=0.0), stream=disk
    )
    disk.stall.set()
    rec.sink(Frame(t_s=0.0, started_perf_s=0.0))  # the writer takes it, then stalls on it
    deadline = time.monotonic() + 10
    while not rec._queue.empty() and time.monotonic() < deadline:
        time.sleep(0.001)
    t0 = time.perf_counter()
    for i in range(1, 40):
        rec.sink(Frame(t_s=0.02 * i, started_perf_s=0.0))
    assert time.perf_counter() - t0 < 5.0  # never waited for the disk (generous: no timing)
    assert rec.stats.frames_dropped == 39 - 8
    assert rec.stats.replayable_until_s == pytest.approx(0.02 * 9)
    disk.stall.clear()
    disk.go.set()
    stats = rec.close()
    assert stats.frames == 9 and stats.derived_dropped >= 4  # the queue was past half
    info = reading.info(path)
    assert info.finished and not info.replayable
    assert info.replayable_until_s == pytest.approx(0.18)
    states = [json.loads(i.data) for i in reading.scan(path) if i.topic == RECORDER_TOPIC]
    assert states[0]["replayable"] is False and states[-1]["frames_dropped"] == 31


def test_record_info_refuses_what_is_not_a_recording(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    out = subprocess.run(
        [*CLI, "record", "info", str(junk)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 1 and "junk.mcap" in out.stderr and "MCAP" in out.stderr
    missing = subprocess.run(
        [*CLI, "record", "info", str(tmp_path / "none.mcap")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert missing.returncode == 1 and "none.mcap" in missing.stderr
