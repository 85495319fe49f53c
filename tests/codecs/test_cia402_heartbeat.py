"""Heartbeat producer schedule and consumer supervision, with the times they give."""

from __future__ import annotations

import math

import pytest

from drivers.cia402.heartbeat import (
    HeartbeatProducer,
    HeartbeatWatch,
    consumer_fields,
    consumer_value,
)


def test_producer_schedule_without_bursts():
    p = HeartbeatProducer(0.1)
    assert not p.due(0.0)  # off until started
    p.start(0.0)
    assert [t for t in (0.0, 0.05, 0.1, 0.15, 0.2) if p.due(t)] == [0.0, 0.1, 0.2]
    assert p.due(0.55) and p.next_s == 0.55  # late: 0.3, 0.4, 0.5 are not made up
    assert p.due(0.56) and p.next_s == pytest.approx(0.65)  # one more, then the period
    assert not p.due(0.64) and p.due(0.65) and not p.due(0.7)
    p.stop()
    assert not p.due(10.0)


def test_watch_reports_a_loss_once_and_its_end():
    w = HeartbeatWatch(0.5)
    assert not w.expired(10.0)  # nothing heard and no start: nothing watched
    assert not w.expired(0.5, since_s=0.0)  # exactly the timeout: not yet
    assert w.expired(0.51, since_s=0.0) and w.lost and w.lost_at_s == 0.51
    assert not w.expired(0.6, since_s=0.0)  # once
    assert w.age_s(0.6) == math.inf
    assert w.heard(0.7) is True and not w.lost  # the loss ends
    assert w.heard(0.8) is False
    assert w.age_s(1.0) == pytest.approx(0.2)
    assert not w.expired(1.3) and w.expired(1.31) and w.lost_at_s == 1.31


def test_consumer_entry_of_0x1016():
    assert consumer_value(127, 300) == 0x007F012C
    assert consumer_fields(0x007F012C) == (127, 300)
    assert consumer_fields(0) == (0, 0)
    with pytest.raises(ValueError, match="0..65535 ms"):
        consumer_value(127, 70_000)
