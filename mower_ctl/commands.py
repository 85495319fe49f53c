"""Operator commands: the words, their parsing from the network, the inbox the loop drains.

A command arrives on a network thread (the MQTT client's), is parsed and checked here
(:func:`parse_command`: a malformed one never reaches the loop, it gets a refusal at once), and
waits in a bounded :class:`CommandInbox` until the next tick begins: the loop takes everything
waiting in one step at the tick boundary, so no command reaches the planner or the drives in the
middle of a tick. What a command does is the operator stage's (mower_ctl/operate.py); each gets
one :class:`CommandResult`, accepted or refused with a reason in words.

Payload (JSON object, UTF-8, at most :data:`MAX_PAYLOAD_BYTES`)::

    {"id": "a1", "command": "pause"}

``command`` is one of :class:`Command`; ``id`` (optional: a string or an integer, at most 64
characters) comes back in the result. Any other key is refused: a typo ("comand") must not
look like an empty command.
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass
from enum import Enum

MAX_PAYLOAD_BYTES = 1024
MAX_ID_CHARS = 64


class Command(str, Enum):
    START = "start"  # begin or continue the configured mission
    PAUSE = "pause"  # controlled stop, blade off, hold; the mission's progress kept
    RESUME = "resume"  # leave an operator's pause
    ABORT = "abort"  # end the mission: controlled stop, blade off, then IDLE
    RESET = "reset"  # clear a latched fault once its cause has cleared
    STOP = "stop"  # controlled stop now, then IDLE; the mission's progress kept
    MARK = "mark"  # note this moment: the black box keeps its segments (docs/recording.md)

    def __str__(self) -> str:
        return self.value


COMMAND_WORDS = tuple(c.value for c in Command)


@dataclass(frozen=True, slots=True)
class CommandRequest:
    command: Command
    id: str | None = None
    source: str = ""  # who sent it (the broker account, "signal", "test")
    received_s: float = float("nan")  # the loop clock when it arrived


@dataclass(frozen=True, slots=True)
class CommandResult:
    id: str | None
    command: str  # the word asked for (as sent, when it was not a command)
    accepted: bool
    reason: str  # why refused, or what accepting it does
    t_s: float  # the loop clock of the tick that decided (or of the arrival, when malformed)
    state: str = ""  # the supervisor's state after it
    received_s: float = float("nan")  # the loop clock when the command arrived

    def as_dict(self) -> dict:
        """JSON-able (a time that is not a number is null)."""

        def t(x: float) -> float | None:
            return round(x, 4) if math.isfinite(x) else None

        return {
            "id": self.id,
            "command": self.command,
            "accepted": self.accepted,
            "reason": self.reason,
            "t_s": t(self.t_s),
            "received_s": t(self.received_s),
            "state": self.state,
        }


def parse_command(
    payload: bytes, *, source: str = "", now_s: float = float("nan")
) -> CommandRequest | CommandResult:
    """The request in ``payload``, or the refusal that names what is wrong with it."""

    def refuse(reason: str, word: str = "", id_: str | None = None) -> CommandResult:
        return CommandResult(id_, word, False, reason, now_s, received_s=now_s)

    if len(payload) > MAX_PAYLOAD_BYTES:
        return refuse(f"payload of {len(payload)} bytes (at most {MAX_PAYLOAD_BYTES})")
    try:
        data = json.loads(payload.decode("utf-8"))
    except UnicodeDecodeError as exc:
        return refuse(f"not UTF-8: {exc.reason} at byte {exc.start}")
    except json.JSONDecodeError as exc:
        return refuse(f"not JSON: {exc.msg} at character {exc.pos}")
    except RecursionError:
        return refuse("not JSON: nested too deeply")
    if not isinstance(data, dict):
        return refuse(f"a JSON object is expected (got {type(data).__name__})")
    id_ = data.get("id")
    if isinstance(id_, bool) or not (id_ is None or isinstance(id_, str | int)):
        return refuse(f"id: a string or an integer (got {type(id_).__name__})")
    id_ = None if id_ is None else str(id_)
    if id_ is not None and len(id_) > MAX_ID_CHARS:
        return refuse(f"id: at most {MAX_ID_CHARS} characters (got {len(id_)})")
    unknown = sorted(str(k) for k in data if k not in ("id", "command"))
    word = data.get("command")
    if not isinstance(word, str):
        got = "nothing" if word is None else type(word).__name__
        return refuse(f"command: one of {', '.join(COMMAND_WORDS)} (got {got})", "", id_)
    if unknown:
        return refuse(f"unknown key {unknown[0]!r} (keys: id, command)", word[:32], id_)
    try:
        cmd = Command(word)
    except ValueError:
        return refuse(
            f"command: one of {', '.join(COMMAND_WORDS)} (got {word[:32]!r})", word[:32], id_
        )
    return CommandRequest(cmd, id_, source, now_s)


class CommandInbox:
    """Bounded, and the loop never waits on it: network threads :meth:`offer`, the loop
    :meth:`take` s all that waits at the start of a tick. No lock: ``deque.append`` and
    ``popleft`` are atomic, so a sender preempted mid-offer cannot hold the loop up. A full
    inbox refuses (``offer`` returns False and the sender is told); nothing in it is ever
    dropped silently. (With several senders the bound may be passed by one per sender.)"""

    def __init__(self, capacity: int = 16):
        if capacity < 1:
            raise ValueError("the inbox holds at least one command")
        self.capacity = capacity
        self._items: deque[CommandRequest] = deque()
        self.offered = 0
        self.refused_full = 0

    def offer(self, request: CommandRequest) -> bool:
        self.offered += 1
        if len(self._items) >= self.capacity:
            self.refused_full += 1
            return False
        self._items.append(request)
        return True

    def take(self) -> tuple[CommandRequest, ...]:
        out = []
        while True:
            try:
                out.append(self._items.popleft())
            except IndexError:
                return tuple(out)
