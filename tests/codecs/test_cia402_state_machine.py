"""The CiA 402 state machine: the drive's transitions and the controller's walk, as words."""

from __future__ import annotations

import pytest

from drivers import canopen_codec as co
from drivers.cia402.state_machine import (
    ENABLE_SEQUENCE,
    RESEND_S,
    EnableWalk,
    StatusTracker,
    device_transition,
    enable_step,
    fault_reset_edge,
    fault_reset_words,
)

S = co.Cia402State
CW = co.Controlword


@pytest.mark.parametrize(
    ("state", "cw", "want"),
    [
        (S.SWITCH_ON_DISABLED, 0x06, S.READY_TO_SWITCH_ON),  # 2
        (S.READY_TO_SWITCH_ON, 0x07, S.SWITCHED_ON),  # 3
        (S.SWITCHED_ON, 0x0F, S.OPERATION_ENABLED),  # 4
        (S.OPERATION_ENABLED, 0x07, S.SWITCHED_ON),  # 5
        (S.SWITCHED_ON, 0x06, S.READY_TO_SWITCH_ON),  # 6
        (S.READY_TO_SWITCH_ON, 0x00, S.SWITCH_ON_DISABLED),  # 7
        (S.OPERATION_ENABLED, 0x06, S.READY_TO_SWITCH_ON),  # 8
        (S.OPERATION_ENABLED, 0x00, S.SWITCH_ON_DISABLED),  # 9
        (S.SWITCHED_ON, 0x00, S.SWITCH_ON_DISABLED),  # 10
        (S.OPERATION_ENABLED, 0x02, S.QUICK_STOP_ACTIVE),  # 11
        (S.QUICK_STOP_ACTIVE, 0x0F, S.OPERATION_ENABLED),  # 16
        (S.QUICK_STOP_ACTIVE, 0x00, S.SWITCH_ON_DISABLED),  # 12
        (S.READY_TO_SWITCH_ON, 0x02, S.SWITCH_ON_DISABLED),  # quick stop while not enabled
        (S.READY_TO_SWITCH_ON, 0x0F, S.OPERATION_ENABLED),  # 3 + 4 in one word
        (S.SWITCH_ON_DISABLED, 0x00, S.SWITCH_ON_DISABLED),  # asked again (no change)
        (S.SWITCH_ON_DISABLED, 0x07, None),
        (S.SWITCH_ON_DISABLED, 0x0F, None),
        (S.SWITCH_ON_DISABLED, 0x02, None),
        (S.QUICK_STOP_ACTIVE, 0x06, None),
        (S.FAULT, 0x06, None),  # FAULT ignores every command: only a fault reset leaves it
        (S.FAULT, 0x00, None),
        (S.FAULT, 0x80, None),
    ],
)
def test_device_transitions(state, cw, want):
    assert device_transition(state, cw) == want


def test_the_enable_sequence_walks_the_drive_side_to_enabled():
    """Both ends agree: each start-up controlword leads the drive to the state awaited."""
    state = S.SWITCH_ON_DISABLED
    for cw, want in ENABLE_SEQUENCE:
        assert enable_step(state) == cw
        state = device_transition(state, int(cw))
        assert state == want
    assert state == S.OPERATION_ENABLED and enable_step(state) is None
    assert [int(cw) for cw, _ in ENABLE_SEQUENCE] == [0x06, 0x07, 0x0F]
    assert enable_step(S.QUICK_STOP_ACTIVE) == CW.ENABLE_OPERATION
    assert enable_step(S.FAULT) is None and enable_step(S.UNKNOWN) is None


def test_fault_reset_is_a_rising_edge_of_bit_7():
    assert fault_reset_edge(0x80, 0x00) and fault_reset_edge(0x8F, 0x0F)
    assert not fault_reset_edge(0x80, 0x80) and not fault_reset_edge(0x0F, 0x00)
    assert fault_reset_words(0x0F) == (0x80,)
    assert fault_reset_words(0x80) == (0x00, 0x80)  # bit 7 still set: clear it first
    assert fault_reset_words(None) == (0x00, 0x80)
    last = 0x80
    for cw in fault_reset_words(last):
        edge = fault_reset_edge(cw, last)
        last = cw
    assert edge


def test_enable_walk_one_word_per_statusword_and_a_resend():
    walk = EnableWalk()
    sw_disabled, sw_ready, sw_enabled = 0x0240, 0x0231, 0x0237
    assert walk.step(None, 0.0) is None  # nothing heard yet
    assert walk.step(sw_disabled, 0.0) == CW.SHUTDOWN
    assert walk.step(sw_disabled, 0.05) is None  # the drive has not answered yet
    assert walk.step(sw_disabled, RESEND_S - 1e-9) is None
    assert walk.step(sw_disabled, RESEND_S) == CW.SHUTDOWN  # again, 100 ms later
    assert walk.step(sw_ready, RESEND_S + 0.01) == CW.SWITCH_ON  # a new statusword: at once
    assert walk.step(sw_enabled, RESEND_S + 0.02) is None
    walk.restart()
    assert walk.step(sw_ready, RESEND_S + 0.03) == CW.SWITCH_ON


def test_status_tracker_counts_the_rising_fault_bit():
    st = StatusTracker()
    assert st.state == S.UNKNOWN and not st.fault
    assert st.update(0x0237) is False and st.state == S.OPERATION_ENABLED
    assert st.update(0x0218) is True and st.state == S.FAULT and st.fault
    assert st.update(0x0218) is False  # still in fault: not a new one
    assert st.update(0x0240) is False and st.state == S.SWITCH_ON_DISABLED
