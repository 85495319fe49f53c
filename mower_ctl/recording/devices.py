"""Replay devices: the drivers the loop reads, on transports that give back what a recording
holds, at the loop times it was read.

Only the transports are replaced: the real ``LidarReceiver``, ``GnssDriver``, ``ImuDriver``
and ``DriveSet`` decode, check and assemble the recorded bytes as they did live (the same
codecs, the same scan cuts, the same CiA 402 state machines). A transport hands out a
recorded item once the replay clock has reached its time; what the controller writes goes
nowhere (the GNSS port takes as many bytes as the receiver's port took then, so the
correction age is the recorded one).
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable

import can

from drivers.gnss import GnssDriver
from drivers.imu import ImuDriver
from drivers.lidar import LidarReceiver
from drivers.lidar_config import LidarConfig
from drivers.motors import DriveSet
from drivers.odometry import SkidSteerOdometry
from mower_base.messages import GnssFix, Health
from mower_ctl.app import Devices
from mower_ctl.config import Config


class ReplayClock:
    """The loop's clock in a replay: set to each recorded tick; the drives' start-up waits
    advance it as they did live."""

    def __init__(self, start_s: float) -> None:
        self.t_s = start_s

    def now(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s


class Feed:
    """Recorded items ``(t_s, ...)`` in order, handed out once the clock reaches them."""

    def __init__(self, clock: ReplayClock) -> None:
        self.clock = clock
        self.items: deque[tuple] = deque()
        self.given = 0

    def due(self, slack_s: float = 0.0) -> tuple | None:
        if self.items and self.items[0][0] <= self.clock.t_s + slack_s:
            self.given += 1
            return self.items.popleft()
        return None


class ReplaySocket:
    """The LiDAR's UDP socket: the datagrams a poll read, with their sources."""

    def __init__(self, feed: Feed) -> None:
        self.feed = feed

    def recvmsg_into(self, buffers, _ancbufsize: int = 0, _flags: int = 0):
        item = self.feed.due()
        if item is None:
            raise BlockingIOError
        _t, data, host, port = item
        n = len(data)
        buffers[0][:n] = data
        return n, [], 0, (host, port)

    def recv_into(self, _buffer) -> int:  # the flush before the loop: nothing was read then
        raise BlockingIOError

    def recvfrom_into(self, _buffer):
        raise BlockingIOError

    def setsockopt(self, *_args) -> None:
        pass

    def getsockopt(self, *_args) -> int:
        return 1 << 18

    def connect(self, _addr) -> None:
        pass

    def getsockname(self):
        return ("127.0.0.1", 0)

    def fileno(self) -> int:
        return -1

    def close(self) -> None:
        pass


class ReplayLidar(LidarReceiver):
    def __init__(self, cfg: LidarConfig, feed: Feed) -> None:
        self._feed = feed
        super().__init__(cfg, clock=feed.clock.now, timer=feed.clock.now)

    def _open(self, _host: str, _port: int, _rcvbuf: int) -> ReplaySocket:  # type: ignore[override]
        return ReplaySocket(self._feed)


class ReplayPort:
    """A serial port: reads give the chunks read then; writes take what the port took."""

    def __init__(self, rx: Feed, tx: Feed | None) -> None:
        self.rx, self.tx = rx, tx
        self._allowance = 0  # bytes the recorded port took and this one has not yet

    def read(self, _size: int) -> bytes:
        item = self.rx.due()
        return b"" if item is None else item[1]

    def write(self, data: bytes) -> int:
        if self.tx is not None:
            while (item := self.tx.due()) is not None:
                self._allowance += len(item[1])
        n = min(len(data), self._allowance)
        self._allowance -= n
        return n

    def fileno(self) -> int:
        raise AttributeError("a replayed port has no descriptor")

    def close(self) -> None:
        pass


class ReplayBus(can.BusABC):
    """The drives' CAN bus: the frames received then; what is sent goes nowhere (counted).
    A blocking receive (the vehicle's start-up, no stepped waits) moves the clock to the next
    frame within its timeout, as the bus would have woken the wait."""

    def __init__(self, rx: Feed) -> None:
        self.rx = rx
        self.sent = 0
        super().__init__(channel="replay")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent += 1

    def recv(self, timeout: float | None = None) -> can.Message | None:
        item = self.rx.due(timeout or 0.0)
        if item is None:
            if timeout:
                self.rx.clock.advance(timeout)
            return None
        t, msg = item
        if t > self.rx.clock.t_s:
            self.rx.clock.t_s = t
        return msg

    def _recv_internal(self, timeout: float | None):
        return self.recv(timeout), True

    def shutdown(self) -> None:
        super().shutdown()


class ReplayNtrip:
    """The NTRIP client: the corrections it handed over, at the ticks it did."""

    def __init__(self, feed: Feed) -> None:
        self.feed = feed

    def start(self) -> None:
        pass

    def take(self) -> bytes:
        out = []
        while (item := self.feed.due()) is not None:
            out.append(item[1])
        return b"".join(out)

    def offer_fix(self, fix: GnssFix) -> None:
        pass

    def health(self) -> Health:
        return Health(name="ntrip", ok=True, counters={"replayed": self.feed.given}, detail="")

    def close(self) -> None:
        pass


@dataclasses.dataclass
class ReplayFeeds:
    clock: ReplayClock
    streams: dict[str, Feed]

    @classmethod
    def new(cls, clock: ReplayClock, names: tuple[str, ...]) -> ReplayFeeds:
        return cls(clock, {n: Feed(clock) for n in names})


def _replay_serial(driver, rx: Feed, tx: Feed | None):
    port = ReplayPort(rx, tx)
    driver.reader.open_port = lambda _url, **_kw: port
    return driver


def open_replay_devices(
    cfg: Config, lidar_cfg: LidarConfig, feeds: ReplayFeeds, stepped_waits: bool
) -> Devices:
    """The devices of ``cfg`` on replay transports (drain() and the controller read them
    as they read the real ones)."""
    s, clock = feeds.streams, feeds.clock
    r = dataclasses.replace
    lidar = ReplayLidar(lidar_cfg, s["lidar"])
    gnss = _replay_serial(
        GnssDriver(r(cfg.gnss, port="replay:gnss", port_file="", must_exist=False)),
        s["gnss_rx"],
        s["gnss_tx"],
    )
    imu = _replay_serial(
        ImuDriver(r(cfg.imu, port="replay:imu", port_file="", must_exist=False)), s["imu_rx"], None
    )
    bus = ReplayBus(s["can_rx"])
    sleep: Callable[[float], None] | None = clock.advance if stepped_waits else None
    drives = DriveSet.from_config(cfg.drives, bus, clock=clock.now, sleep=sleep)
    ntrip = ReplayNtrip(s["ntrip"]) if cfg.ntrip.url else None
    return Devices(lidar, gnss, imu, drives, SkidSteerOdometry.from_config(cfg.drives), ntrip)
