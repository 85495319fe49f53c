"""One non-blocking serial reader shared by the GNSS and IMU drivers.

``SerialReader(name, url, codec)`` opens ``url`` with pyserial's ``serial_for_url`` (a device
path, a pty slave, a udev symlink, ``socket://127.0.0.1:port``...), and ``poll(now)`` drains
what is available without blocking and feeds it to the codec (anything with
``feed(data, stamp_s) -> list`` and ``stats.as_counters()``).

It never dies: a read or open error (USB unplug: EIO, "device reports readiness to read but
returned no data", the path vanishing) closes the port, reports it in ``health()`` and retries
with exponential backoff, re-opening the same path (udev recreates the symlink on replug).
Only ``start()`` may raise, and only :class:`DeviceNotFoundError` when ``must_exist`` is set
and a plain device path does not exist: a configuration naming the wrong device fails at once.

Writes share the one open port with the reads and never block: ``send(data)`` queues whole
chunks in a bounded buffer (``tx_max_bytes``; a chunk that does not fit is dropped whole and
counted in ``tx_dropped_bytes``), and each ``poll`` writes what the port takes now
(``os.write`` on the port's non-blocking descriptor; EAGAIN leaves the rest for the next poll).
A lost port drops what was queued (it was for the device before it went away).
"""

from __future__ import annotations

import errno
import json
import logging
import os
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import serial

from drivers.tap import Tap
from mower_base.messages import Health

log = logging.getLogger(__name__)


class DeviceNotFoundError(FileNotFoundError):
    """The configured device does not exist at start."""


class Codec(Protocol):
    stats: Any

    def feed(self, data: bytes, stamp_s: float = 0.0) -> list[Any]: ...


def is_url(port: str) -> bool:
    return "://" in port


def port_from_file(path: str | Path, key: str) -> str:
    """The device path the simulator published under ``key`` in a JSON file (sim_hw)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DeviceNotFoundError(f"{key}: cannot read device file {p}: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise DeviceNotFoundError(f"{key}: device file {p} is not JSON: {exc.msg}") from exc
    if not isinstance(data, dict) or not isinstance(data.get(key), str):
        raise DeviceNotFoundError(f"{key}: device file {p} has no string entry {key!r}")
    return data[key]


class SerialReader:
    """Non-blocking reader with reconnect; see the module docstring."""

    def __init__(
        self,
        name: str,
        url: str,
        codec: Codec,
        baud: int = 115200,
        *,
        must_exist: bool = True,
        stale_after_s: float = 0.5,
        backoff_min_s: float = 0.05,
        backoff_max_s: float = 2.0,
        read_size: int = 4096,
        max_reads_per_poll: int = 16,
        tx_max_bytes: int = 16384,
    ) -> None:
        self.name = name
        self.url = url
        self.codec = codec
        self.baud = baud
        self.must_exist = must_exist
        self.stale_after_s = stale_after_s
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self.read_size = read_size
        self.max_reads_per_poll = max_reads_per_poll
        self._port: serial.SerialBase | None = None
        self._next_try_s = float("-inf")
        self._backoff_s = backoff_min_s
        self._last_error = ""
        self._last_data_s = float("-inf")
        self._last_msg_s = float("-inf")
        self._now_s = float("-inf")
        self.tx_max_bytes = tx_max_bytes
        self._tx = bytearray()
        # the ends (in bytes sent since the start) of the chunks queued, and their marks
        self._tx_ends: deque[tuple[int, object]] = deque()
        self._tx_total = 0  # bytes queued since the start
        self._tx_done = 0  # of those, written (or dropped with a lost port)
        # called with a chunk's mark and the time once its last byte is written
        self.on_sent: Callable[[object, float], None] | None = None
        self.counters: dict[str, int] = {
            "opens": 0,
            "open_failures": 0,
            "disconnects": 0,
            "bytes": 0,
            "messages": 0,
        }
        # a recorder's raw taps (drivers/tap.py): the bytes as read, as written, with times
        self.tap: Tap | None = None
        self.tx_tap: Tap | None = None
        # how a port opens (a replay gives its own): pyserial's URL opener
        self.open_port: Callable[..., serial.SerialBase] = serial.serial_for_url
        self.tx_counters: dict[str, int] = {
            "tx_bytes": 0,
            "tx_chunks": 0,
            "tx_dropped_bytes": 0,
            "tx_dropped_chunks": 0,
        }

    # ------------------------------------------------------------ lifecycle

    def start(self, now_s: float) -> None:
        """Check the configuration (may raise DeviceNotFoundError) and try a first open."""
        if self.must_exist and not is_url(self.url) and not os.path.exists(self.url):
            raise DeviceNotFoundError(
                f"{self.name}: device {self.url!r} does not exist (check the {self.name} port "
                "in the configuration, the cable and the udev rule)"
            )
        self._now_s = now_s
        self._try_open(now_s)

    def close(self) -> None:
        if self._port is not None:
            try:
                self._port.close()
            except (serial.SerialException, OSError) as exc:
                log.debug("%s: close: %s", self.name, exc)
            self._port = None

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def _try_open(self, now_s: float) -> None:
        try:
            port = self.open_port(self.url, baudrate=self.baud, timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            self.counters["open_failures"] += 1
            self._schedule_retry(now_s, f"open failed: {exc}")
            return
        self._port = port
        self.counters["opens"] += 1
        self._backoff_s = self.backoff_min_s
        self._last_error = ""
        log.info("%s: opened %s", self.name, self.url)

    def _schedule_retry(self, now_s: float, why: str) -> None:
        self._last_error = why
        self._next_try_s = now_s + self._backoff_s
        log.warning("%s: %s; retry in %.2f s", self.name, why, self._backoff_s)
        self._backoff_s = min(self.backoff_max_s, self._backoff_s * 2.0)

    def _lost(self, now_s: float, why: str) -> None:
        self.counters["disconnects"] += 1
        self.close()
        if self._tx:
            self.tx_counters["tx_dropped_bytes"] += len(self._tx)
            self.tx_counters["tx_dropped_chunks"] += len(self._tx_ends)
            self._tx_done = self._tx_total
            self._tx.clear()
            self._tx_ends.clear()
        self._backoff_s = self.backoff_min_s
        self._schedule_retry(now_s, why)

    # ------------------------------------------------------------ the loop's call

    def poll(self, now_s: float) -> list[Any]:
        """Drain available bytes without blocking; reconnect when due. Never raises."""
        self._now_s = now_s
        if self._port is None:
            if now_s < self._next_try_s:
                return []
            self._try_open(now_s)
            if self._port is None:
                return []
        out: list[Any] = []
        for _ in range(self.max_reads_per_poll):
            try:
                data = self._port.read(self.read_size)
            except (serial.SerialException, OSError) as exc:
                self._lost(now_s, f"read failed: {exc}")
                break
            if not data:
                break
            self._last_data_s = now_s
            if self.tap is not None:
                self.tap.append((now_s, data))
            self.counters["bytes"] += len(data)
            msgs = self.codec.feed(data, now_s)
            if msgs:
                self._last_msg_s = now_s
                self.counters["messages"] += len(msgs)
                out += msgs
            if len(data) < self.read_size:
                break
        if self._tx and self._port is not None:
            self._flush_tx(now_s)
        return out

    # ------------------------------------------------------------ writes

    def send(self, data: bytes, mark: object = None) -> bool:
        """Queue ``data`` whole for the device (written by the next polls); False, and
        counted as dropped, when it does not fit the buffer or the port is closed. ``mark``
        goes to ``on_sent`` once the last byte of ``data`` is written."""
        if not data:
            return True
        if self._port is None or len(self._tx) + len(data) > self.tx_max_bytes:
            self.tx_counters["tx_dropped_bytes"] += len(data)
            self.tx_counters["tx_dropped_chunks"] += 1
            return False
        self._tx += data
        self._tx_total += len(data)
        self._tx_ends.append((self._tx_total, mark))
        return True

    @property
    def tx_pending_bytes(self) -> int:
        return len(self._tx)

    def _flush_tx(self, now_s: float) -> None:
        """Write what the port takes now, without blocking."""
        port = self._port
        try:
            fd = port.fileno()
        except (AttributeError, NotImplementedError, serial.SerialException, OSError):
            fd = None
        try:
            if fd is not None:
                try:
                    n = os.write(fd, self._tx)
                except (BlockingIOError, InterruptedError):
                    n = 0
            else:  # a URL without a descriptor (socket://, loop://): pyserial's write
                n = port.write(bytes(self._tx)) or 0
        except (serial.SerialException, OSError) as exc:
            if isinstance(exc, OSError) and exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                return
            self._lost(now_s, f"write failed: {exc}")
            return
        if n <= 0:
            return
        if self.tx_tap is not None:
            self.tx_tap.append((now_s, bytes(self._tx[:n])))
        del self._tx[:n]
        self._tx_done += n
        self.tx_counters["tx_bytes"] += n
        while self._tx_ends and self._tx_ends[0][0] <= self._tx_done:
            _, mark = self._tx_ends.popleft()
            self.tx_counters["tx_chunks"] += 1
            if self.on_sent is not None:
                self.on_sent(mark, now_s)

    def write(self, data: bytes) -> bool:
        """Send configuration bytes to the device (False when not connected)."""
        if self._port is None:
            return False
        try:
            self._port.write(data)
        except (serial.SerialException, OSError) as exc:
            self._lost(self._now_s, f"write failed: {exc}")
            return False
        return True

    # ------------------------------------------------------------ health

    def health(self, now_s: float | None = None) -> Health:
        now = self._now_s if now_s is None else now_s
        age = now - self._last_msg_s
        counters = dict(self.counters)
        if self.tx_counters["tx_chunks"] or self.tx_counters["tx_dropped_chunks"]:
            counters.update(self.tx_counters)
        stats = getattr(self.codec, "stats", None)
        if stats is not None and hasattr(stats, "as_counters"):
            counters.update(stats.as_counters())
        if self._port is None:
            detail = f"disconnected ({self._last_error}); retry at {self._next_try_s:.2f}"
            ok = False
        elif age > self.stale_after_s:
            detail = f"stale: no message for {age:.2f} s" if age != float("inf") else "no data yet"
            if now - self._last_data_s <= self.stale_after_s:
                detail += " (bytes arrive but decode to nothing: no fix or wrong protocol)"
            ok = False
        else:
            detail = "ok"
            ok = True
        return Health(name=self.name, ok=ok, counters=counters, detail=detail)


class SerialDevice:
    """A codec behind a :class:`SerialReader`: the shape of every serial device driver.

    ``start(now)`` (may raise DeviceNotFoundError), ``poll(now)``, ``health(now)``,
    ``close()``. ``port_file``: a JSON file of device paths (written by the simulator); when
    given, the port is read from it under the device's name at start.
    """

    def __init__(
        self,
        name: str,
        port: str,
        codec: Codec,
        baud: int,
        *,
        must_exist: bool,
        stale_after_s: float,
        port_file: str = "",
    ) -> None:
        self.codec = codec
        self._port_file = port_file
        self.reader = SerialReader(
            name, port, codec, baud, must_exist=must_exist, stale_after_s=stale_after_s
        )

    def start(self, now_s: float) -> None:
        if self._port_file:
            self.reader.url = port_from_file(self._port_file, self.reader.name)
        self.reader.start(now_s)

    def poll(self, now_s: float) -> list[Any]:
        return self.reader.poll(now_s)

    def health(self, now_s: float | None = None) -> Health:
        return self.reader.health(now_s)

    def close(self) -> None:
        self.reader.close()
