"""The drive set's side of the python-can bus: send, drain, wait, and the SDO client (one
expedited transfer at a time, :meth:`BusLink.read` / :meth:`BusLink.write`).

The only module of :mod:`drivers.cia402` that touches a bus (a transport: the simulator never
imports it). Every frame that is not the answer an SDO transfer waits for goes to
``dispatch(msg, now)``; ``idle(now)`` runs while a blocking call waits, so the controller's
heartbeat goes on. Bus errors are counted in ``counters`` (``tx_errors``, ``rx_errors``),
never raised.

Waiting is injectable: ``sleep(dt)`` is called while blocking calls wait, so lockstep tests
pass a function that advances the simulated drives and the simulated clock (nothing mocked:
the frames still cross a python-can bus). Without it, waits block in ``bus.recv(timeout)``.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable

import can

from drivers import canopen_codec as co
from drivers.canbus import to_message
from drivers.cia402.sdo import SdoTransfer
from drivers.tap import Tap

log = logging.getLogger(__name__)

WAIT_STEP_S = 0.001  # one sleep() while a blocking call waits
RECV_SLICE_S = 0.005  # the longest bus.recv() of a wait without sleep()


class BusLink:
    def __init__(
        self,
        bus: can.BusABC,
        *,
        counters: Counter[str],
        clock: Callable[[], float],
        sleep: Callable[[float], None] | None,
        dispatch: Callable[[can.Message, float], None],
        idle: Callable[[float], None],
        answered: Callable[[int], None],
        sdo_timeout_s: float,
    ) -> None:
        """``answered(node_id)``: a frame came from that node's SDO server for a transfer;
        ``sdo_timeout_s``: how long a transfer waits for its answer unless told otherwise."""
        self.bus = bus
        self.sdo_timeout_s = sdo_timeout_s
        self.counters = counters
        self.clock = clock
        self._sleep = sleep
        self._dispatch = dispatch
        self._idle = idle
        self._answered = answered
        # a recorder's raw taps (drivers/tap.py): (time, python-can message) as received
        # (the time the drive set handles it with) and as sent (the link's clock)
        self.rx_tap: Tap | None = None
        self.tx_tap: Tap | None = None

    def _recv(self, timeout: float, now: float) -> can.Message | None:
        msg = self.bus.recv(timeout=timeout)
        if msg is not None and self.rx_tap is not None:
            self.rx_tap.append((now, msg))
        return msg

    def send(self, frame: co.CanFrame) -> bool:
        msg = to_message(frame)
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            self.counters["tx_errors"] += 1
            log.warning("CAN send of 0x%03X failed: %s", frame.can_id, exc)
            return False
        self.counters["tx_frames"] += 1
        if self.tx_tap is not None:
            self.tx_tap.append((self.clock(), msg))
        return True

    def drain(self, now: float) -> None:
        """Dispatch every frame waiting on the bus (never blocks)."""
        while True:
            try:
                msg = self._recv(0.0, now)
            except can.CanError as exc:  # e.g. the interface went down: counted, not raised
                self.counters["rx_errors"] += 1
                log.warning("CAN receive failed: %s", exc)
                return
            if msg is None:
                return
            self._dispatch(msg, now)

    def wait(self, deadline: float, done: Callable[[], bool]) -> bool:
        """Process frames until ``done()`` or the deadline; ``idle`` runs every round."""
        while True:
            now = self.clock()
            self.drain(now)
            self._idle(now)
            if done():
                return True
            if now >= deadline:
                return False
            if self._sleep is not None:
                self._sleep(WAIT_STEP_S)
            else:
                t = min(RECV_SLICE_S, max(0.0, deadline - now))
                msg = self.bus.recv(timeout=t)
                if msg is not None:
                    now = self.clock()
                    if self.rx_tap is not None:
                        self.rx_tap.append((now, msg))
                    self._dispatch(msg, now)

    def pause(self, dt_s: float) -> None:
        """Wait ``dt_s`` processing frames."""
        self.wait(self.clock() + dt_s, lambda: False)

    def read(
        self,
        node_id: int,
        index: int,
        subindex: int = 0,
        *,
        signed: bool = False,
        timeout_s: float | None = None,
    ) -> int:
        """Expedited upload; SdoAbortError / SdoTimeoutError name the node and the object."""
        t = SdoTransfer.upload(node_id, index, subindex)
        return t.value(self.transfer(t, timeout_s), signed)

    def write(
        self,
        node_id: int,
        index: int,
        subindex: int,
        value: int,
        size: int,
        *,
        signed: bool = False,
        timeout_s: float | None = None,
    ) -> None:
        """Expedited download of ``size`` bytes."""
        self.transfer(
            SdoTransfer.download(node_id, index, subindex, value, size, signed), timeout_s
        )

    def transfer(self, t: SdoTransfer, timeout_s: float | None = None) -> co.SdoMessage:
        """Send the request, wait for its answer (SdoTimeoutError after ``timeout_s``, by
        default :attr:`sdo_timeout_s`); SdoAbortError / SdoError as
        :meth:`SdoTransfer.result` says."""
        timeout_s = self.sdo_timeout_s if timeout_s is None else timeout_s
        deadline = self.clock() + timeout_s
        resp: co.SdoMessage | None = None
        self.send(t.request)
        while resp is None:
            now = self.clock()
            msg = self._recv(0.0, now)
            if msg is None:
                self._idle(now)
                if now >= deadline:
                    break
                if self._sleep is not None:
                    self._sleep(WAIT_STEP_S)
                    continue
                msg = self._recv(min(RECV_SLICE_S, max(0.0, deadline - now)), now)
                if msg is None:
                    continue
            if msg.arbitration_id != t.response_id or msg.is_extended_id or msg.is_remote_frame:
                self._dispatch(msg, now)
                continue
            self.counters["frames_rx"] += 1
            self._answered(t.node_id)
            resp = t.answer(bytes(msg.data))
            if resp is None:
                self.counters["sdo_unexpected"] += 1  # a stale answer (e.g. to a boot probe)
        if resp is None:
            self.counters["sdo_timeouts"] += 1
            raise t.timeout(timeout_s)
        try:
            return t.result(resp)
        except co.SdoAbortError:
            self.counters["sdo_aborts"] += 1
            raise
