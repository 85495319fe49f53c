"""What the operator page's set-up promises: the listeners docs/operator.md shows are the
shipped drop-in's (the one tests/mqtt_broker.py runs), and the browser tests skip without a
browser but fail under CI's MOWER_REQUIRE_BROWSER=1."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.system import browser

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs/operator.md"
DROPIN = ROOT / "systemd/mosquitto/mower-ctl.conf"


def doc_block(heading: str) -> list[str]:
    """The lines of the first fenced block under ``heading`` in docs/operator.md."""
    text = DOC.read_text()
    section = text[text.index(heading) :]
    return re.search(r"```\n(.*?)```", section, re.S).group(1).strip().splitlines()


def test_the_documented_websockets_listener_is_the_shipped_one():
    active = [ln for ln in DROPIN.read_text().splitlines() if ln and not ln.startswith("#")]
    shown = doc_block("### The broker's WebSockets listener")
    assert shown == ["listener 9001 127.0.0.1", "protocol websockets"]
    at = active.index(shown[0])
    assert active[at : at + len(shown)] == shown


def test_the_documented_wss_listener_is_the_shipped_commented_one():
    lines = DROPIN.read_text().splitlines()
    commented = [ln[1:] for ln in lines if ln.startswith("#") and not ln.startswith("# ")]
    shown = doc_block("### TLS (wss)")
    at = commented.index(shown[0])
    assert commented[at : at + len(shown)] == shown


def test_no_browser_skips_and_under_ci_fails(monkeypatch):
    monkeypatch.setattr(browser.shutil, "which", lambda _name: None)
    monkeypatch.delenv("MOWER_REQUIRE_BROWSER", raising=False)
    with pytest.raises(pytest.skip.Exception, match="chromium or chromedriver"):
        browser.chromium(390, 844)
    monkeypatch.setenv("MOWER_REQUIRE_BROWSER", "1")
    with pytest.raises(pytest.fail.Exception, match="MOWER_REQUIRE_BROWSER=1 but chromium"):
        browser.chromium(390, 844)
