"""Under systemd every line the service writes carries its journald priority (``<N>``,
mower_base/journal.py), so ``journalctl -p warning`` shows its warnings and errors only.

The service entry (``mower-ctl --config FILE``) runs as a subprocess whose stderr is a pipe
that ``JOURNAL_STREAM`` names (device:inode, as systemd sets it); without the variable, or
with one that names another stream, the lines are as in a terminal."""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys

import pytest

from mower_base.journal import JournalFormatter, prefixed, stderr_is_journal, syslog_priority
from tests.system.test_vehicle_entry import SITE_AND_MISSION

PREFIX = re.compile(r"<([0-7])>(.*)")


def vehicle_file(tmp_path, gnss: str, imu: str) -> str:
    p = tmp_path / "vehicle.yaml"
    p.write_text(
        f"gnss: {{port: {gnss}}}\nimu: {{port: {imu}}}\n"
        "lidar: {bind_address: 127.0.0.1, bind_port: 0, source_address: 127.0.0.1}\n"
        f"drives:\n  can: {{interface: virtual, channel: journal-{tmp_path.name}}}\n"
        + SITE_AND_MISSION
    )
    return str(p)


def service(config: str, journal: str | None = "match") -> tuple[int, str]:
    """``mower-ctl --config`` with stderr on a pipe; ``journal``: "match" names the pipe in
    JOURNAL_STREAM, "other" names another stream, None leaves it out."""
    r, w = os.pipe()
    env = {k: v for k, v in os.environ.items() if k != "JOURNAL_STREAM"}
    if journal is not None:
        st = os.fstat(w if journal == "match" else 0)
        env["JOURNAL_STREAM"] = f"{st.st_dev}:{st.st_ino}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "mower_ctl.cli", "--config", config],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=w,
        env=env,
    )
    os.close(w)
    with os.fdopen(r, encoding="utf-8") as f:
        text = f.read()
    return proc.wait(timeout=60), text


def priorities(text: str) -> list[tuple[int, str]]:
    lines = text.splitlines()
    assert lines, "no output"
    out = []
    for line in lines:
        m = PREFIX.fullmatch(line)
        assert m, f"a line without its priority: {line!r}"
        out.append((int(m[1]), m[2]))
    return out


def test_a_service_that_fails_fast_gives_its_error_at_priority_err(tmp_path):
    rc, text = service(vehicle_file(tmp_path, "/dev/does-not-exist-gnss", "/dev/null"))
    assert rc == 1
    lines = priorities(text)
    assert (6, "INFO drivers.canbus: opening CAN bus") in [(p, x[:36]) for p, x in lines]
    errors = [x for p, x in lines if p <= 3]
    assert len(errors) == 1 and "does not exist" in errors[0]
    # a refused configuration: every one of its lines at err
    bad = tmp_path / "bad.yaml"
    bad.write_text("safety: {lidar_timeout_s: -1}\n")
    rc, text = service(str(bad))
    assert rc == 2
    lines = priorities(text)
    assert {p for p, _ in lines} == {3} and len(lines) == 9  # 8 keys missing, 1 out of range


def test_warnings_and_errors_are_what_priority_warning_shows(tmp_path):
    # /dev/null is no serial port: each open fails (a warning), then the drives never boot
    rc, text = service(vehicle_file(tmp_path, "/dev/null", "/dev/null"))
    assert rc == 1
    lines = priorities(text)
    shown = [x for p, x in lines if p <= 4]  # journalctl -p warning
    assert [x.split(":")[0] for x in shown] == [
        "WARNING drivers.serial_port",
        "WARNING drivers.serial_port",
        "mower-ctl",
    ], shown
    assert "open failed" in shown[0] and "did not boot" in shown[2]
    assert all(x.startswith("INFO ") for p, x in lines if p == 6)
    assert all(p == 4 for p, x in lines if x.startswith("WARNING "))


@pytest.mark.parametrize("journal", [None, "other"])
def test_without_the_journal_the_lines_are_unchanged(tmp_path, journal):
    rc, text = service(vehicle_file(tmp_path, "/dev/does-not-exist-gnss", "/dev/null"), journal)
    assert rc == 1
    assert "<" not in text
    assert text.startswith("INFO drivers.canbus: opening CAN bus")
    assert "\nmower-ctl: start failed" in text


def test_levels_and_multi_line_records():
    assert [syslog_priority(lv) for lv in (50, 40, 30, 20, 10, 25, 5)] == [2, 3, 4, 6, 7, 6, 7]
    rec = logging.LogRecord("x", logging.ERROR, __file__, 1, "two\nlines", None, None)
    assert JournalFormatter("%(levelname)s %(name)s: %(message)s").format(rec) == (
        "<3>ERROR x: two\n<3>lines"
    )
    assert prefixed("a", 6) == "<6>a"
    assert not stderr_is_journal({"JOURNAL_STREAM": "not:numbers"})
    assert not stderr_is_journal({})
