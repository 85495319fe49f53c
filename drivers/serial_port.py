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
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any, Protocol

import serial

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
        self.counters: dict[str, int] = {
            "opens": 0,
            "open_failures": 0,
            "disconnects": 0,
            "bytes": 0,
            "messages": 0,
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
            port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0)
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
            self.counters["bytes"] += len(data)
            msgs = self.codec.feed(data, now_s)
            if msgs:
                self._last_msg_s = now_s
                self.counters["messages"] += len(msgs)
                out += msgs
            if len(data) < self.read_size:
                break
        return out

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
