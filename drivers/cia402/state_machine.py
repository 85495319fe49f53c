"""The CiA 402 power state machine, both ends of it (pure: words and states, no bus, no clock).

The words themselves (controlword commands, statusword patterns) are
:mod:`drivers.canopen_codec`; this module holds what the words do:

- the drive's side: :func:`device_transition`, the state a drive goes to on a controlword
  (CiA 402 transitions 2 to 12, the quick stop and disable voltage), and
  :func:`fault_reset_edge`, the rising edge of bit 7 that alone leaves FAULT (transition 15);
- the controller's side: :data:`ENABLE_SEQUENCE`, the blocking walk of start-up (0x06, 0x07,
  0x0F, each awaited in its state), :class:`EnableWalk`, the same walk without blocking (one
  controlword per new statusword, repeated after :data:`RESEND_S`), and
  :func:`fault_reset_words`, the controlwords that make a rising edge of bit 7;
- :class:`StatusTracker`: the last statusword a node reported, its state and fault bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.canopen_codec import (
    Cia402State,
    Controlword,
    cia402_state,
    statusword_has_fault,
)

S = Cia402State
CW_ENABLE_VOLTAGE = 0x02
CW_QUICK_STOP = 0x04  # bit 2 clear: quick stop
CW_FAULT_RESET = 0x80
CW_COMMAND_MASK = 0x8F  # the bits that select shutdown / switch on / enable operation

# The drive's reaction to a command of the controlword: from which states it leads where.
_COMMANDS: dict[int, tuple[tuple[Cia402State, ...], Cia402State]] = {
    int(Controlword.SHUTDOWN): (
        (S.SWITCH_ON_DISABLED, S.SWITCHED_ON, S.OPERATION_ENABLED),
        S.READY_TO_SWITCH_ON,
    ),
    int(Controlword.SWITCH_ON): ((S.READY_TO_SWITCH_ON, S.OPERATION_ENABLED), S.SWITCHED_ON),
    int(Controlword.ENABLE_OPERATION): (
        (S.SWITCHED_ON, S.QUICK_STOP_ACTIVE, S.READY_TO_SWITCH_ON),
        S.OPERATION_ENABLED,
    ),
}


def device_transition(state: Cia402State, controlword: int) -> Cia402State | None:
    """The state a drive in ``state`` is asked to enter by ``controlword``, or None.

    A FAULT drive ignores every command but the fault reset (:func:`fault_reset_edge`).
    Disable voltage (bit 1 clear) is asked from any other state, even SWITCH ON DISABLED
    itself; quick stop (bit 2 clear) stops an enabled drive and disables one that is ready
    or switched on.
    """
    if state == S.FAULT:
        return None
    if not controlword & CW_ENABLE_VOLTAGE:
        return S.SWITCH_ON_DISABLED
    if not controlword & CW_QUICK_STOP:
        if state == S.OPERATION_ENABLED:
            return S.QUICK_STOP_ACTIVE
        if state in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON):
            return S.SWITCH_ON_DISABLED
        return None
    command = _COMMANDS.get(controlword & CW_COMMAND_MASK)
    if command is not None and state in command[0]:
        return command[1]
    return None


def fault_reset_edge(controlword: int, last_controlword: int) -> bool:
    """Bit 7 rises: the fault reset of a drive in FAULT."""
    return bool(controlword & CW_FAULT_RESET) and not last_controlword & CW_FAULT_RESET


def fault_reset_words(last_controlword: int | None) -> tuple[int, ...]:
    """Controlwords that give a rising edge of bit 7 after ``last_controlword`` (None: not
    known, so clear the bit first)."""
    if last_controlword is None or last_controlword & CW_FAULT_RESET:
        return (0, int(Controlword.FAULT_RESET))
    return (int(Controlword.FAULT_RESET),)


# Start-up: each controlword and the state the drive must show before the next one.
ENABLE_SEQUENCE: tuple[tuple[Controlword, Cia402State], ...] = (
    (Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (Controlword.SWITCH_ON, S.SWITCHED_ON),
    (Controlword.ENABLE_OPERATION, S.OPERATION_ENABLED),
)

_ENABLE_STEP: dict[Cia402State, Controlword] = {
    S.SWITCH_ON_DISABLED: Controlword.SHUTDOWN,
    S.READY_TO_SWITCH_ON: Controlword.SWITCH_ON,
    S.SWITCHED_ON: Controlword.ENABLE_OPERATION,
    S.QUICK_STOP_ACTIVE: Controlword.ENABLE_OPERATION,
}
RESEND_S = 0.1  # a controlword not answered by a new statusword goes again after this


def enable_step(state: Cia402State) -> Controlword | None:
    """The controlword that moves a drive in ``state`` one step toward OPERATION ENABLED
    (None: enabled already, or a state a controlword cannot leave, such as FAULT)."""
    return _ENABLE_STEP.get(state)


@dataclass
class EnableWalk:
    """The non-blocking walk to OPERATION ENABLED of one node: :meth:`step` gives the
    controlword to send for the statusword seen, once per statusword, again after
    :data:`RESEND_S` when the drive has not moved."""

    sent_for: int | None = None  # the statusword the last controlword answered
    sent_s: float = -math.inf

    def restart(self) -> None:
        self.sent_for = None

    def step(self, statusword: int | None, now: float) -> Controlword | None:
        state = cia402_state(statusword) if statusword is not None else S.UNKNOWN
        cw = enable_step(state)
        if cw is None:
            return None
        if self.sent_for == statusword and now - self.sent_s < RESEND_S:
            return None
        self.sent_for, self.sent_s = statusword, now
        return cw


@dataclass
class StatusTracker:
    """The last statusword (0x6041) of a node: its state and fault bit."""

    statusword: int | None = None

    @property
    def state(self) -> Cia402State:
        return cia402_state(self.statusword) if self.statusword is not None else S.UNKNOWN

    @property
    def fault(self) -> bool:
        return self.statusword is not None and statusword_has_fault(self.statusword)

    def update(self, statusword: int) -> bool:
        """Take a new statusword; True when its fault bit just rose."""
        was = self.fault
        self.statusword = statusword
        return self.fault and not was
