"""systemd readiness, status and watchdog (the sd_notify protocol), without a dependency.

The protocol (sd_notify(3)): newline-separated ``KEY=VALUE`` fields in one datagram to the
AF_UNIX socket named in ``$NOTIFY_SOCKET`` (a leading ``@`` names the abstract namespace).
``$WATCHDOG_USEC`` gives the watchdog timeout; ``$WATCHDOG_PID``, when set, names the one
process that is expected to feed it.

Three parts, the loop owns the calls:

- :class:`SdNotifier`: the I/O. A no-op when not started by systemd; a failed send is counted,
  never raised into the loop.
- :class:`WatchdogPolicy`: pure. ``tick(now, healthy)`` says when to send ``WATCHDOG=1``: only
  after a healthy tick, at least twice per watchdog timeout. A loop that stalls stops calling it,
  an unhealthy loop calls it with ``healthy=False``; either way systemd stops being fed and
  restarts the service (the drives stop by themselves on the lost CANopen heartbeat).
- :class:`ReadinessGate`: pure. ``READY=1`` once, when the drives are enabled and every sensor is
  fresh.

:class:`ServiceLink` composes them into the one call per tick that the loop makes.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger(__name__)

__all__ = ["ReadinessGate", "SdNotifier", "ServiceLink", "WatchdogPolicy"]


def _socket_address(name: str) -> str | bytes | None:
    """``$NOTIFY_SOCKET`` -> an AF_UNIX address (abstract names as bytes with a NUL first)."""
    if name.startswith("@") and len(name) > 1:
        return b"\0" + name[1:].encode()
    if name.startswith("/"):
        return name
    return None


class SdNotifier:
    """Sends sd_notify datagrams; every method is a cheap no-op when ``enabled`` is False."""

    def __init__(self, notify_socket: str | None, watchdog_usec: int | None = None) -> None:
        self.notify_socket = notify_socket or None
        self.address = _socket_address(notify_socket) if notify_socket else None
        if notify_socket and self.address is None:
            log.warning("NOTIFY_SOCKET=%r is neither a path nor an @abstract name", notify_socket)
        self.watchdog_usec = watchdog_usec if watchdog_usec and watchdog_usec > 0 else None
        self.sent = 0
        self.send_errors = 0
        self.last_error: str | None = None
        self._sock: socket.socket | None = None

    @classmethod
    def from_env(
        cls, environ: Mapping[str, str] = os.environ, pid: int | None = None
    ) -> SdNotifier:
        """Read ``$NOTIFY_SOCKET``, ``$WATCHDOG_USEC``, ``$WATCHDOG_PID`` (for process ``pid``)."""
        usec: int | None = None
        raw = environ.get("WATCHDOG_USEC", "")
        if raw:
            try:
                usec = int(raw)
            except ValueError:
                log.warning("WATCHDOG_USEC=%r is not an integer; watchdog not fed", raw)
        wd_pid = environ.get("WATCHDOG_PID", "")
        if usec and wd_pid:
            me = os.getpid() if pid is None else pid
            if not wd_pid.isdigit() or int(wd_pid) != me:
                usec = None  # the watchdog belongs to another process (e.g. our parent)
        return cls(environ.get("NOTIFY_SOCKET") or None, usec)

    @property
    def enabled(self) -> bool:
        return self.address is not None

    @property
    def watchdog_enabled(self) -> bool:
        return self.enabled and self.watchdog_usec is not None

    def watchdog_interval_s(self, fraction: float = 0.5) -> float | None:
        """Feeding period: ``fraction`` (<= 0.5) of the watchdog timeout, or None without one."""
        if not self.watchdog_enabled:
            return None
        assert self.watchdog_usec is not None
        return self.watchdog_usec * 1e-6 * min(fraction, 0.5)

    def notify(self, *fields: str) -> bool:
        """Send ``fields`` as one datagram; True if it was sent. Never raises on a send error."""
        if self.address is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)  # the loop must never wait on systemd
            self._sock.sendto("\n".join(fields).encode(), self.address)
        except OSError as exc:
            self.send_errors += 1
            if self.last_error is None:
                log.warning(
                    "sd_notify to %s failed: %s (counting further failures)",
                    self.notify_socket,
                    exc,
                )
            self.last_error = str(exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        return self.notify("READY=1", *(() if status is None else (_status_field(status),)))

    def status(self, text: str) -> bool:
        return self.notify(_status_field(text))

    def stopping(self, status: str | None = None) -> bool:
        return self.notify("STOPPING=1", *(() if status is None else (_status_field(status),)))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def health(self) -> dict[str, object]:
        return {
            "enabled": self.enabled,
            "sent": self.sent,
            "send_errors": self.send_errors,
            "last_error": self.last_error,
        }


def _status_field(text: str) -> str:
    # One datagram is newline-separated fields: a newline inside STATUS would start a new field.
    return "STATUS=" + " ".join(str(text).split())


class WatchdogPolicy:
    """When to send ``WATCHDOG=1``: after a healthy tick, once ``interval_s`` has passed."""

    def __init__(self, interval_s: float) -> None:
        if not interval_s > 0:
            raise ValueError(f"interval_s must be > 0 (got {interval_s})")
        self.interval_s = float(interval_s)
        self.last_feed_s: float | None = None
        self.feeds = 0
        self.unhealthy_ticks = 0

    def tick(self, now: float, healthy: bool) -> bool:
        """Called once per loop tick; True means: send ``WATCHDOG=1`` now."""
        if not healthy:
            self.unhealthy_ticks += 1
            return False
        if self.last_feed_s is not None and now - self.last_feed_s < self.interval_s:
            return False
        self.last_feed_s = now
        self.feeds += 1
        return True


class ReadinessGate:
    """``READY=1`` exactly once: the first time the drives are enabled and every sensor is fresh."""

    def __init__(self) -> None:
        self.ready = False

    def update(self, drives_enabled: bool, sensors_fresh: bool) -> bool:
        """True exactly once, at the moment to send ``READY=1``."""
        if self.ready or not (drives_enabled and sensors_fresh):
            return False
        self.ready = True
        return True


class ServiceLink:
    """The loop's one call per tick: READY once, STATUS on change, WATCHDOG from healthy ticks.

    ``STATUS=`` is sent when the text changes, at most once per ``status_min_interval_s``; a
    change inside that interval is sent (latest text) by the first tick after it.
    """

    def __init__(self, notifier: SdNotifier, status_min_interval_s: float = 0.5) -> None:
        self.notifier = notifier
        interval = notifier.watchdog_interval_s()
        self.watchdog = WatchdogPolicy(interval) if interval is not None else None
        self.readiness = ReadinessGate()
        self.status_min_interval_s = status_min_interval_s
        self._status_sent: str | None = None
        self._status_sent_at: float | None = None

    @classmethod
    def from_env(cls, environ: Mapping[str, str] = os.environ) -> ServiceLink:
        return cls(SdNotifier.from_env(environ))

    def tick(
        self,
        now: float,
        *,
        healthy: bool,
        drives_enabled: bool,
        sensors_fresh: bool,
        status: str | None = None,
    ) -> None:
        if self.readiness.update(drives_enabled, sensors_fresh):
            if self.notifier.ready(status) and status is not None:
                self._status_sent, self._status_sent_at = status, now
        elif (
            self.notifier.enabled
            and status is not None
            and status != self._status_sent
            and (
                self._status_sent_at is None
                or now - self._status_sent_at >= self.status_min_interval_s
            )
        ):
            self._status_sent_at = now  # a failed send is retried after the interval, not per tick
            if self.notifier.status(status):
                self._status_sent = status
        if self.watchdog is not None and self.watchdog.tick(now, healthy):
            self.notifier.watchdog()

    @property
    def ready(self) -> bool:
        """True once READY=1 was due (drives enabled, sensors fresh), with or without systemd."""
        return self.readiness.ready

    def stopping(self, status: str | None = "STOPPING") -> None:
        self.notifier.stopping(status)

    def close(self) -> None:
        self.notifier.close()
