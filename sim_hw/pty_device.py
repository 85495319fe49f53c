"""A virtual serial device: a raw pty pair whose slave path the controller's driver opens.

The simulator writes to the master (and reads there what the driver writes: corrections);
``device_path`` is what the driver opens: the slave path,
or a stable symlink to it (``link_path``), re-pointed on every ``replug()`` as udev would. A
new pty gets a new slave path, so tests of unplug/replug open the symlink.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import tty
from pathlib import Path

log = logging.getLogger(__name__)


class PtyDevice:
    def __init__(self, link_path: str | Path | None = None) -> None:
        self.link_path = Path(link_path) if link_path is not None else None
        self._master: int | None = None
        self._slave: int | None = None
        self.slave_path = ""
        self.dropped_bytes = 0
        self.written_bytes = 0
        self.open()

    @property
    def device_path(self) -> str:
        return str(self.link_path) if self.link_path is not None else self.slave_path

    @property
    def is_plugged(self) -> bool:
        return self._master is not None

    def open(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line discipline: bytes pass untouched
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.slave_path = os.ttyname(slave)
        if self.link_path is not None:
            tmp = self.link_path.with_name(self.link_path.name + ".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.slave_path)
            os.replace(tmp, self.link_path)  # atomic re-point

    def write(self, data: bytes) -> int:
        """Write without blocking; bytes the pty cannot take are dropped (counted)."""
        if self._master is None or not data:
            if data:
                self.dropped_bytes += len(data)
            return 0
        view = memoryview(data)
        sent = 0
        while sent < len(view):
            try:
                n = os.write(self._master, view[sent:])
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EIO):
                    break
                raise
            sent += n
        self.written_bytes += sent
        self.dropped_bytes += len(data) - sent
        return sent

    def read(self, max_bytes: int = 65536) -> bytes:
        """What the driver wrote to its end (RTCM corrections), without blocking."""
        if self._master is None:
            return b""
        try:
            return os.read(self._master, max_bytes)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # the driver's end is closed
                return b""
            raise

    def unplug(self) -> None:
        """Close both ends (the reader sees EIO) and remove the symlink."""
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None
        if self.link_path is not None:
            self.link_path.unlink(missing_ok=True)

    def replug(self) -> None:
        if self._master is None:
            self.open()

    def close(self) -> None:
        self.unplug()


def write_device_paths(path: str | Path, devices: dict[str, str]) -> Path:
    """Publish ``{"gnss": "/dev/pts/5", ...}`` where the controller's sim config reads it
    (``gnss.port_file`` / ``imu.port_file``; drivers.serial_port.port_from_file)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(devices, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, p)
    return p
