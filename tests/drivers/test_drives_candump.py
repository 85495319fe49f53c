"""A bus run logged in candump's log format by python-can, and read back."""

from __future__ import annotations

import re
import shutil
import subprocess

import can
import pytest

from tests.drivers.drive_rig import Rig, drain, sniffer, zlac_config

# candump -l: "(seconds.micro) iface ID#DATA"; python-can adds the direction flag R/T that
# newer can-utils write too (canplayer's sscanf reads the first three fields and ignores it).
CANDUMP_LINE = re.compile(r"^\((\d+\.\d{6})\) (\S+) ([0-9A-F]{3})#([0-9A-F]*)(?: [RT])?$")


def log_a_run(path, seconds: float) -> list[can.Message]:
    """Start the drives, drive a while, and log every frame the bus carried to ``path``."""
    rig = Rig(zlac_config())
    listen = sniffer(rig.cfg)
    logger = can.Logger(str(path))  # .log -> CanutilsLogWriter (candump -l format)
    try:
        assert isinstance(logger, can.CanutilsLogWriter)
        rig.ds.start(timeout_s=1.0)
        rig.run(seconds, 0.3, 0.3)
        seen = drain(listen)
        for msg in seen:
            logger.on_message_received(msg)
    finally:
        logger.stop()
        listen.shutdown()
        rig.close()
    return seen


def test_bus_run_logged_in_candump_format(tmp_path):
    path = tmp_path / "drives.log"
    seen = log_a_run(path, 0.5)
    lines = path.read_text().splitlines()
    assert len(lines) == len(seen) > 200
    frames = []
    for line in lines:
        m = CANDUMP_LINE.match(line)
        assert m, line
        frames.append(f"{m.group(3)}#{m.group(4)}")
    assert "000#0101" in frames  # NMT start node 1
    assert "701#00" in frames  # boot-up
    assert "601#2F60600003000000" in frames  # SDO 0x6060 := 3 (profile velocity)
    assert "77F#05" in frames  # our heartbeat (node 127, operational)
    # the RPDO2 of node 1: 19 rpm left, -19 rpm right (inverted), int32 LE
    assert "301#13000000EDFFFFFF" in frames
    back = list(can.LogReader(str(path)))
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [
        (m.arbitration_id, bytes(m.data)) for m in seen
    ]
    assert all(abs(a.timestamp - b.timestamp) < 1e-5 for a, b in zip(back, seen, strict=True))


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils (log2asc) not installed")
def test_can_utils_reads_the_log(tmp_path):
    """can-utils' own parser (log2asc) reads every frame of the python-can log."""
    path = tmp_path / "drives.log"
    seen = log_a_run(path, 0.3)
    iface = CANDUMP_LINE.match(path.read_text().splitlines()[0]).group(2)
    out = subprocess.run(
        ["log2asc", "-I", str(path), iface], capture_output=True, text=True, check=True
    ).stdout
    rows = [ln.split() for ln in out.splitlines() if re.match(r"^\s*\d+\.\d+ 1 ", ln)]
    assert len(rows) == len(seen) > 100
    assert [int(r[2], 16) for r in rows] == [m.arbitration_id for m in seen]
    assert [bytes.fromhex("".join(r[6:])) for r in rows] == [bytes(m.data) for m in seen]
