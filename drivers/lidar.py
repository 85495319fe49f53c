"""VLP-16 UDP receiver: a bounded poll, source filter, per-revolution scans, health.

One non-blocking UDP socket (SO_RCVBUF of about 0.3 s of the sensor's packets: older data
would be stale, and a backlog drains fast) bound to one local unicast address, never the
wildcard 0.0.0.0 (a socket on it takes datagrams from every interface of the computer).
``poll(now)`` reads datagrams in chunks of 32 with ``recvmsg_into`` a preallocated staging
buffer, keeps only 1206-byte payloads from the sensor's address and UDP source port
(``source_port``; None accepts any port; with a port and ``connect_to_source`` the socket is
connected to the sensor, so the kernel delivers nothing else and a flood from another sender
cannot fill the socket buffer: it is then not counted), copies them into a preallocated
packet array,
validates each chunk in one vectorized pass (block flags, azimuths, mode byte), estimates
packet loss from timestamp gaps, and cuts a scan when the azimuth passes ``cut_azimuth_deg``.
A poll decodes nothing: the scan it returns decodes its points (:func:`drivers.vlp16.
decode_packets`, vectorized per batch) when they are first read, in perception, and
:meth:`decode_ahead` (the loop calls it once its command is sent) decodes the scan in the
making as its packets arrive, so that little is left for then. A flooded link's scans, which
nobody looks at, are never decoded. The packet that straddles the cut contributes its points
before the cut to the old scan and the rest to the new one. The partial revolution before the
first cut is discarded (counted).

A poll is bounded, so that no sender can stall the loop. It reads at most
``max_datagrams_per_poll`` datagrams, and it starts no chunk after the first once
``poll_budget_s`` of wall time (``timer``) is spent or could be by that chunk (twice its size
times the dearest recent cost per datagram, decaying). What it leaves in the socket waits for
the next poll (not lost); what overflows the socket buffer the kernel drops, counted from
SO_RXQ_OVFL as ``dropped_socket_full``. A poll returns at most one scan, the newest it
completed: perception takes only the newest, so older completed scans of the same poll are
dropped and counted (``scans_superseded``; within one chunk they are not even assembled). While
the link is flooded no scan is assembled at all (``scans_flooded``): the loop does not look at
a flooded link's scans, so a flood costs only the reading and the checks. The packet buffer
holds at most one scan in the making (``max_packets_per_scan``): memory does not grow with the
traffic. The first chunk always runs, so a lockstep tick (15 or 16 packets) never depends on
the wall clock; while the link is flooded chunks are of 16, so that this first one costs half.

The sensor is *flooded* once three polls in a row stopped at the cap, or once datagrams arrive
(read or dropped by the kernel, over 0.5 s windows of ``now``) faster than
``flood_rate_factor`` times the sensor's packet rate (754/s single return, 1508/s dual); it is
clear after three polls in a row that emptied the socket and a window at a normal rate. A poll
stopped by the budget alone says only that this computer was slow for a moment (another process
had the core): its datagrams wait for the next poll, and at the sensor's own rate that is not a
flood.
:attr:`flooded` says so, and :meth:`health` (``ok`` is false while flooded: the scans of a
flooded link are late or incomplete, and its word ``flooded`` leads ``detail``). Nothing on the
network can make the receiver raise: bad input is dropped and counted by reason in
:meth:`health`.

The receiver takes its section (:class:`drivers.lidar_config.LidarConfig`), with keyword
overrides of its fields (tests bind to 127.0.0.1 and port 0).
"""

from __future__ import annotations

import collections
import dataclasses
import errno
import logging
import math
import socket
import struct
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from drivers import vlp16
from drivers.lidar_config import LidarConfig
from drivers.tap import Tap
from mower_base.messages import Health, Scan

log = logging.getLogger(__name__)

_STAGE_BYTES = 2048  # > any valid payload: a longer datagram shows up as a wrong size
_HALF_TURN_CD = 18000
# firings of each laser per data packet: 12 blocks of two firing sequences (single return);
# in dual return mode a pair of blocks carries the two returns of the same two sequences
_FIRINGS_SINGLE = vlp16.BLOCKS_PER_PACKET * 2
_FIRINGS_DUAL = vlp16.BLOCKS_PER_PACKET
_CHUNK = 32  # datagrams read between two looks at the clock (a tick of dual-return packets)
_FLOOD_CHUNK = 16  # while flooded: the first chunk, which always runs, costs half
_POSITION_PER_POLL = 16  # position packets read a poll (the sensor sends about 3 a tick)
_FLOOD_POLLS = 3  # polls in a row at the cap before the link counts as flooded
_NEWS_KEPT = 16  # flood onsets and ends waiting to be logged
_RATE_WINDOW_S = 0.5
_COST_DECAY = 0.9  # per chunk, of the per-datagram cost estimate
_COST_MARGIN = 2.0  # a chunk starts only if twice its estimate is left: chunks vary (a
# batch with a cut keeps the scan's undecoded packets)
_ACCEPT_BATCH = 128  # packets read before they are checked and cut, at most (the buffer's slack)
DECODE_AHEAD_PACKETS = 32  # decoded ahead a call at most (the sensor sends 15 a tick, 30 dual)
_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux; the socket module lacks the name
COUNTERS = (
    "datagrams",
    "packets",
    "scans",
    "scans_superseded",
    "scans_flooded",
    "dropped_foreign_source",
    "dropped_foreign_port",
    "dropped_bad_size",
    "dropped_bad_flag",
    "dropped_bad_mode",
    "dropped_socket_full",
    "product_mismatch",
    "lost_estimate",
    "out_of_order",
    "partial_scans",
    "scan_overflow",
    "polls_at_cap",
    "polls_at_budget",
    "flood_onsets",
    "flushed",
    "os_errors",
    "position_packets",
    "position_dropped",
)


class LidarReceiver:
    """The VLP-16 data (and optional position) socket and the scan assembler."""

    def __init__(
        self,
        config: LidarConfig | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        timer: Callable[[], float] = time.perf_counter,
        **overrides: Any,
    ) -> None:
        """``overrides`` replace fields of ``config`` (the section's defaults without one);
        an unknown name is a TypeError, a value the section refuses a ValueError."""
        cfg = dataclasses.replace(config if config is not None else LidarConfig(), **overrides)
        self.config = cfg
        p = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
        self.model: str = str(p["model"])
        vlp16.beam_table(self.model)  # unknown model -> ValueError now, not on the first packet
        bind_address = cfg.bind_address
        self.source_address: str = cfg.source_address
        self.source_port: int | None = None if p["source_port"] is None else int(p["source_port"])
        if self.source_port is not None and not 0 < self.source_port < 65536:
            raise ValueError(f"LiDAR source_port: 1..65535 or None (got {self.source_port})")
        self.cut_azimuth_deg: float = float(p["cut_azimuth_deg"]) % 360.0
        self._cut_cd = int(round(self.cut_azimuth_deg * 100.0)) % 36000
        mode = str(p["return_mode"]).lower()
        self._forced_mode = None if mode == "auto" else vlp16.ReturnMode[mode.upper()]
        self.max_packets_per_scan = int(p["max_packets_per_scan"])
        self.poll_budget_s = float(p["poll_budget_s"])
        self.max_datagrams_per_poll = int(p["max_datagrams_per_poll"])
        self.flood_rate_factor = float(p["flood_rate_factor"])
        if not (self.poll_budget_s > 0 and self.max_datagrams_per_poll > 0):
            raise ValueError("LiDAR poll_budget_s and max_datagrams_per_poll must be > 0")
        self.stale_after_s = float(p["stale_after_s"])
        self.min_range_m = float(p["min_range_m"])
        self.max_range_m = float(p["max_range_m"])
        self._clock = clock
        self._timer = timer
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        elevations = vlp16.beam_table(self.model).elevation_deg
        self._ring_elevation_deg = tuple(sorted(float(e) for e in elevations))

        self._sock = self._open(bind_address, int(p["bind_port"]), int(p["rcvbuf_bytes"]))
        # connected to the sensor, the socket takes no other sender's datagrams: a flood from
        # elsewhere on the LiDAR's network cannot crowd the sensor out of the socket buffer
        # (the kernel discards it unseen, so it is not counted here)
        self.connected = bool(p["connect_to_source"]) and self.source_port is not None
        if self.connected:
            try:
                self._sock.connect((self.source_address, self.source_port))
            except OSError:
                self._sock.close()
                raise
        self.rcvbuf_bytes = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self._anc_bytes = 0  # no kernel drop counts where SO_RXQ_OVFL is missing
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
            self._anc_bytes = socket.CMSG_SPACE(4)
        except OSError:
            log.debug("SO_RXQ_OVFL unavailable: kernel drops are not counted")
        self._kernel_drops = 0  # the socket's drop counter as last seen
        self._pos_sock: socket.socket | None = None
        if p["position_port"] is not None:
            self._pos_sock = self._open(bind_address, int(p["position_port"]), 1 << 16)
        self.last_position: vlp16.PositionPacket | None = None

        self._stage = bytearray(_STAGE_BYTES)
        self._stage_view = memoryview(self._stage)
        self._stage_np = np.frombuffer(self._stage, dtype=np.uint8)
        slack = _ACCEPT_BATCH + _CHUNK  # read while the batch waits for its checks
        self._pkts = np.zeros((self.max_packets_per_scan + slack, vlp16.PACKET_SIZE), np.uint8)
        self._n = 0  # packets in the buffer
        # points of buffer packets decoded ahead of the cut: the lead packet alone (its points
        # before the cut are dropped at assembly), then whole batches; the newest packet of
        # the buffer is never decoded ahead (it may become the trail packet of a scan)
        self._lead_pts: np.ndarray | None = None
        self._body_pts: list[np.ndarray] = []
        self._decoded = 0  # buffer packets [0, _decoded) are in _lead_pts and _body_pts
        self._started = False  # a cut has been seen: the buffer holds the current scan
        self._prev_last_phase: int | None = None
        self._last_stamp_us: int | None = None
        self._last_scan_s: float | None = None
        self._latest_stamp_us = 0
        self._dual = self._forced_mode == vlp16.ReturnMode.DUAL
        # flood state: polls in a row at a limit / emptied, arrivals over a window of `now`
        self._flooded = False
        self._limited_run = 0
        self._calm_run = 0
        self._window_start_s: float | None = None
        self._window_count = 0
        self._rate_high = False
        self.arrival_rate_hz: float | None = None  # datagrams/s over the last whole window
        self._datagram_cost_s = 0.0  # per datagram read: the dearest of late, decaying
        # what the polls noticed, logged after the command (decode_ahead, close); bounded for
        # a caller that never calls them: the oldest go first
        self._news: collections.deque[str] = collections.deque(maxlen=_NEWS_KEPT)
        # of a batch's checks and cuts: the dearest of late, decaying; dear until measured (the
        # first batches of a receiver's life run cold)
        self._accept_cost_s = self.poll_budget_s / 4
        # a recorder's raw tap (drivers/tap.py): every datagram a poll read, with its time
        self.tap: Tap | None = None

    # ------------------------------------------------------------------ sockets

    @staticmethod
    def _open(host: str, port: int, rcvbuf: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            s.bind((host, port))
            s.setblocking(False)
        except OSError as exc:
            s.close()
            hint = ""
            if exc.errno == errno.EADDRNOTAVAIL:
                hint = " (bind_address must be this computer's address on the LiDAR's network)"
            raise OSError(exc.errno, f"LiDAR socket {host}:{port}: {exc.strerror}{hint}") from exc
        return s

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port) of the data socket."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def position_address(self) -> tuple[str, int] | None:
        if self._pos_sock is None:
            return None
        host, port = self._pos_sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def flooded(self) -> bool:
        """The link is flooded (see the module docstring): for the supervisor and health."""
        return self._flooded

    @property
    def buffered_packets(self) -> int:
        """Packets of the scan in the making (fewer than ``max_packets_per_scan``)."""
        return self._n

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        self._tell()
        self._sock.close()
        if self._pos_sock is not None:
            self._pos_sock.close()

    def __enter__(self) -> LidarReceiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ draining

    def flush(self) -> int:
        """Discard what waits in the socket, undecoded, and start assembling afresh: what
        queued before the loop began to poll (while the drives came up) is stale, and
        decoding it through bounded polls would take the first second of the run. Returns
        how many datagrams were discarded (counted as ``flushed``); at most the socket
        buffer's worth, so it cannot be held up by a sender either."""
        limit = max(self.max_datagrams_per_poll, self.rcvbuf_bytes // 1024)
        n = 0
        while n < limit:
            try:
                self._sock.recv_into(self._stage)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.counters["os_errors"] += 1
                break
            n += 1
        self.counters["flushed"] += n
        self._n = 0
        self._started = False
        self._forget_decoded()
        self._prev_last_phase = None
        self._last_stamp_us = None
        return n

    def poll(self, now: float | None = None) -> list[Scan]:
        """Read what the cap and the budget allow, without blocking; return the newest scan
        completed (a list of at most one).

        The datagrams are read in chunks, with a look at the clock between two, and checked
        and cut into scans in one batch at the end (or every ``_ACCEPT_BATCH``): the checks
        are a few dozen array operations whose cost hardly depends on how many packets they
        see, so one batch a poll costs what one chunk's did. A chunk starts only if the
        estimates of its reads and of the batch's checks fit twice in what is left."""
        now = self._clock() if now is None else float(now)
        deadline = self._timer() + self.poll_budget_s
        out: list[Scan] = []
        if self._pos_sock is not None:
            self._drain_position()
        kernel_before = self.counters["dropped_socket_full"]
        read = 0
        stop = "empty"
        pending = self._n  # packets read but not yet checked start here
        while True:
            chunk = _FLOOD_CHUNK if self._flooded else _CHUNK
            limit = min(chunk, self.max_datagrams_per_poll - read)
            if limit <= 0:
                stop = "cap"
                break
            t = self._timer()
            reserve = limit * self._datagram_cost_s + self._accept_cost_s
            if read and t + _COST_MARGIN * reserve > deadline:
                stop = "budget"
                break
            got, empty = self._receive(limit, now)
            read += got
            # the estimate per datagram, so that a full chunk after a short one (a flood's
            # onset) is not taken for as cheap: the dearest of late, decaying
            if got:
                spent = self._timer() - t
                self._datagram_cost_s = max(spent / got, _COST_DECAY * self._datagram_cost_s)
            if self._n - pending >= _ACCEPT_BATCH:
                pending = self._accept_timed(pending, now, out)
            if empty:
                break
        if self._n > pending:
            self._accept_timed(pending, now, out)
        arrived = read + self.counters["dropped_socket_full"] - kernel_before
        self._end_poll(now, arrived, stop, out)
        return out

    def _accept_timed(self, start: int, now: float, out: list[Scan]) -> int:
        """:meth:`_accept` of packets [start, n), its cost kept as the dearest of late; returns
        where the next unchecked packet will be."""
        t = self._timer()
        self._accept(start, now, out)
        self._accept_cost_s = max(self._timer() - t, _COST_DECAY * self._accept_cost_s)
        return self._n

    def _receive(self, limit: int, now: float) -> tuple[int, bool]:
        """Read up to ``limit`` datagrams; keep the sensor's packets. Returns (read, empty)."""
        c, tap = self.counters, self.tap
        sock, bufs, anc_bytes = self._sock, [self._stage], self._anc_bytes
        src, port = self.source_address, self.source_port
        pkts, stage = self._pkts, self._stage_np
        size = vlp16.PACKET_SIZE
        got = foreign_source = foreign_port = bad_size = 0
        last_anc: list | None = None
        empty = False
        while got < limit:
            try:
                nbytes, anc, _flags, addr = sock.recvmsg_into(bufs, anc_bytes)
            except (BlockingIOError, InterruptedError):
                empty = True
                break
            except OSError as exc:  # e.g. ICMP errors surfaced on the socket
                c["os_errors"] += 1
                log.debug("lidar socket error: %s", exc)
                empty = True
                break
            got += 1
            if tap is not None:
                tap.append((now, bytes(self._stage_view[:nbytes]), addr[0], addr[1]))
            if anc:
                last_anc = anc
            if addr[0] != src:
                foreign_source += 1
            elif port is not None and addr[1] != port:
                foreign_port += 1
            elif nbytes != size:
                bad_size += 1
            else:
                pkts[self._n] = stage[:size]
                self._n += 1
        c["datagrams"] += got
        c["dropped_foreign_source"] += foreign_source
        c["dropped_foreign_port"] += foreign_port
        c["dropped_bad_size"] += bad_size
        if last_anc:
            self._count_kernel_drops(last_anc)
        return got, empty

    def _count_kernel_drops(self, anc: list) -> None:
        """The socket's drop counter (SO_RXQ_OVFL) rides on each datagram after a drop."""
        for level, kind, data in anc:
            if level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL and len(data) >= 4:
                total = struct.unpack_from("=I", data)[0]
                self.counters["dropped_socket_full"] += (total - self._kernel_drops) % (1 << 32)
                self._kernel_drops = total

    def _drain_position(self) -> None:
        assert self._pos_sock is not None
        c = self.counters
        for _ in range(_POSITION_PER_POLL):
            try:
                nbytes, addr = self._pos_sock.recvfrom_into(self._stage)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                c["os_errors"] += 1
                return
            if addr[0] != self.source_address or nbytes != vlp16.POSITION_PACKET_SIZE:
                c["position_dropped"] += 1
                continue
            self.last_position = vlp16.decode_position_packet(self._stage_view[:nbytes])
            c["position_packets"] += 1

    # ------------------------------------------------------------------ flood

    def _end_poll(self, now: float, arrived: int, stop: str, out: list[Scan]) -> None:
        """Count the delivered scan and the limits; update the arrival rate and the flood."""
        c = self.counters
        if out:
            c["scans"] += 1
            self._last_scan_s = now
        if stop == "empty":
            self._calm_run += 1
            self._limited_run = 0
        elif stop == "cap":
            c["polls_at_cap"] += 1
            self._limited_run += 1
            self._calm_run = 0
        else:  # the budget: a slow moment of this computer, or a flood the rate will show
            c["polls_at_budget"] += 1
            self._calm_run = 0
        if self._window_start_s is None or now < self._window_start_s:
            self._window_start_s, self._window_count = now, 0
        self._window_count += arrived
        span_s = now - self._window_start_s
        if span_s >= _RATE_WINDOW_S:
            self.arrival_rate_hz = self._window_count / span_s
            self._rate_high = self.arrival_rate_hz > self.flood_rate_factor * self.sensor_rate_hz
            self._window_start_s, self._window_count = now, 0
        was = self._flooded
        if was:
            self._flooded = self._calm_run < _FLOOD_POLLS or self._rate_high
        else:
            self._flooded = self._limited_run >= _FLOOD_POLLS or self._rate_high
        if self._flooded and not was:
            c["flood_onsets"] += 1
            self._news.append(f"LiDAR flooded: {self._flood_text()}")
        elif was and not self._flooded:
            self._news.append("LiDAR no longer flooded")

    def _rate_text(self) -> str:
        r = self.arrival_rate_hz
        return "arrival rate not yet measured" if r is None else f"{r:.0f} datagrams/s"

    @property
    def sensor_rate_hz(self) -> float:
        """The sensor's data packet rate in the return mode last seen (754/s, dual 1508/s)."""
        return 1.0 / (vlp16.PACKET_TIME_DUAL_S if self._dual else vlp16.PACKET_TIME_SINGLE_S)

    def _flood_text(self) -> str:
        c = self.counters
        return (
            f"{self._rate_text()} (the sensor sends {self.sensor_rate_hz:.0f}/s),"
            f" {self._limited_run} polls in a row at the cap ({c['polls_at_cap']} at the cap of"
            f" {self.max_datagrams_per_poll}, {c['polls_at_budget']} at the budget of"
            f" {1e3 * self.poll_budget_s:.1f} ms so far)"
        )

    # ------------------------------------------------------------------ assembly

    def _accept(self, start: int, now: float, out: list[Scan]) -> bool:
        """Validate packets [start, n), update loss statistics, cut scans into ``out`` (the
        newest only); True when a scan was completed."""
        c = self.counters
        new = self._pkts[start : self._n]
        rec = vlp16.packet_view(new)
        ok = vlp16.valid_packets(rec)
        c["dropped_bad_flag"] += int(ok.size - np.count_nonzero(ok))
        if self._forced_mode is None:
            mode_ok = vlp16.known_modes(rec["return_mode"])
            c["dropped_bad_mode"] += int(np.count_nonzero(ok & ~mode_ok))
            ok &= mode_ok
        if not ok.all():
            keep = new[ok].copy()
            self._n = start + len(keep)
            self._pkts[start : self._n] = keep
            new = self._pkts[start : self._n]
            rec = vlp16.packet_view(new)
        k = rec.size
        if k == 0:
            return False
        c["packets"] += k
        self._dual = self._forced_mode == vlp16.ReturnMode.DUAL or (
            self._forced_mode is None and int(rec["return_mode"][-1]) == vlp16.ReturnMode.DUAL
        )
        c["product_mismatch"] += int(
            np.count_nonzero(rec["product_id"] != vlp16.PRODUCT_IDS[self.model])
        )
        stamps = rec["stamp_us"].astype(np.int64)
        self._count_loss(stamps, rec["return_mode"])
        self._latest_stamp_us = int(stamps[-1])

        az = rec["blocks"]["azimuth"].astype(np.int64)
        first = np.mod(az[:, 0] - self._cut_cd, 36000)
        last = np.mod(az[:, -1] - self._cut_cd, 36000)
        prev_last = np.empty(k, dtype=np.int64)
        prev_last[1:] = last[:-1]
        prev_last[0] = first[0] if self._prev_last_phase is None else self._prev_last_phase
        self._prev_last_phase = int(last[-1])
        # a packet starts a scan when the cut lies inside it (its last phase wrapped below its
        # first) or between it and the packet before (its first phase wrapped below that one's
        # last); a backward jump of more than half a turn is a wrap, smaller ones are jitter
        inside = (first - last) > _HALF_TURN_CD
        between = (prev_last - first) > _HALF_TURN_CD
        shift = 0  # each cut moves the remaining packets to the front of the buffer
        cuts = np.flatnonzero(inside | between)
        completed = False
        for i, j in enumerate(cuts):
            row = start + int(j) - shift
            # only the last cut of the chunk can complete the newest scan: no earlier one is
            # assembled
            completed |= self._cut_at(row, bool(inside[j]), now, out, i == len(cuts) - 1)
            shift += row
        if self._n >= self.max_packets_per_scan:
            c["scan_overflow"] += 1
            self._n = 0
            self._started = False
            self._forget_decoded()
        return completed

    def _cut_at(self, row: int, inside: bool, now: float, out: list[Scan], emit: bool) -> bool:
        """Packet ``row`` starts a new scan; the scan before it (if complete) becomes the
        newest in ``out`` with ``emit``, else it is superseded. True when one was complete."""
        # the straddling packet belongs to both scans; a clean start belongs to the new one
        end = row + 1 if inside else row
        completed = self._started and end > 0
        if completed and self._flooded:
            self.counters["scans_flooded"] += 1  # nobody looks at them: not even assembled
        elif completed:
            if out or not emit:
                self.counters["scans_superseded"] += 1
            if emit:
                out[:] = [self._assemble(self._pkts[:end], now)]
        elif not self._started:
            self.counters["partial_scans"] += int(end > 0)
        rest = self._pkts[row : self._n].copy()
        self._n = len(rest)
        self._pkts[: self._n] = rest
        self._started = True
        self._forget_decoded()
        return completed

    # ------------------------------------------------------------------ decoding

    def _decode(self, packets: np.ndarray, ref_us: int) -> np.ndarray:
        """Points of packets within the range limits, ``time_s`` from ``ref_us`` (the scan's
        first packet)."""
        pts = vlp16.decode_packets(
            packets, self._forced_mode, model=self.model, strict=False, reference_stamp_us=ref_us
        )
        d = pts["distance_m"]
        keep = (d >= self.min_range_m) & (d <= self.max_range_m)
        return pts if keep.all() else vlp16.select_points(pts, keep)

    def _ref_us(self) -> int:
        return int(vlp16.packet_view(self._pkts[:1])["stamp_us"][0])

    def decode_ahead(self, max_packets: int = DECODE_AHEAD_PACKETS) -> int:
        """Decode packets of the scan in the making, all but the newest (it may straddle the
        cut), at most ``max_packets``: for the loop once its command is sent, so that the
        scan a later poll completes has little left to decode. Nothing while the link is
        flooded (its scans are not looked at). Returns how many packets it decoded.

        It also logs what the polls noticed (a flood's onset and end): a log call costs more
        than a poll may (a first record can take a millisecond), so a poll only notes it."""
        self._tell()
        if not self._started or self._flooded:
            return 0  # before the first cut nothing becomes a scan
        before = self._decoded
        upto = self._n - 1
        if self._decoded == 0 and upto >= 1:
            self._lead_pts = self._decode(self._pkts[:1], self._ref_us())
            self._decoded = 1
        upto = min(upto, self._decoded + max_packets)
        if upto > self._decoded:
            self._body_pts.append(self._decode(self._pkts[self._decoded : upto], self._ref_us()))
            self._decoded = upto
        return self._decoded - before

    def _tell(self) -> None:
        for text in self._news:
            log.warning("%s", text)
        self._news.clear()

    def _forget_decoded(self) -> None:
        self._lead_pts, self._body_pts, self._decoded = None, [], 0

    def _phase_deg(self, pts: np.ndarray) -> np.ndarray:
        return np.mod(pts["azimuth_deg"] - np.float32(self.cut_azimuth_deg), np.float32(360.0))

    def _assemble(self, packets: np.ndarray, now: float) -> Scan:
        """The scan of buffer packets [0, len(packets)), its points decoded when first read:
        what was decoded ahead is kept, the rest of its packets copied (the buffer moves on)."""
        end = len(packets)
        rec = vlp16.packet_view(packets)
        first_us = int(rec["stamp_us"][0])
        dual = int(rec["return_mode"][-1]) == vlp16.ReturnMode.DUAL
        ptime = vlp16.PACKET_TIME_DUAL_S if dual else vlp16.PACKET_TIME_SINGLE_S
        elapsed_us = (self._latest_stamp_us - first_us) % vlp16.HOUR_US
        if elapsed_us > vlp16.HOUR_US // 2:
            elapsed_us = 0
        return Scan(
            stamp_s=now - elapsed_us * 1e-6 - ptime,
            packets=end,
            device_time_s=first_us * 1e-6,
            firings_per_ring=(end - 1) * (_FIRINGS_DUAL if dual else _FIRINGS_SINGLE),
            ring_elevation_deg=self._ring_elevation_deg,
            decode=self._scan_decoder(end, dual),
        )

    def _scan_decoder(self, end: int, dual: bool):
        """The points of buffer packets [0, end) as a function: the lead packet only after
        the cut, the trail packet (``end - 1``, never decoded ahead) only before it; and per
        ring the firings that returned (in dual mode every firing's last return stands for
        it; the lead and trail packets together make about one)."""
        rings = len(self._ring_elevation_deg)
        empty = np.empty(0, dtype=vlp16.POINT_DTYPE)
        if end < 2:  # one packet is both lead and trail: nothing lies inside the scan
            return lambda: (empty, np.zeros(rings, dtype=np.int64))
        if self._decoded >= end:  # never (the trail is not decoded ahead); a driver must not raise
            self._forget_decoded()
        ref_us = self._ref_us()
        lead = self._lead_pts
        lead_raw = self._pkts[:1].copy() if lead is None else None
        body = list(self._body_pts)
        first = max(self._decoded, 1)
        rest_raw = self._pkts[first : end - 1].copy() if end - 1 > first else None
        trail_raw = self._pkts[end - 1 : end].copy()

        def decode() -> tuple[np.ndarray, np.ndarray]:
            head = lead if lead is not None else self._decode(lead_raw, ref_us)
            parts = body + ([self._decode(rest_raw, ref_us)] if rest_raw is not None else [])
            trail = self._decode(trail_raw, ref_us)
            head = vlp16.select_points(head, self._phase_deg(head) < 180.0)
            trail = vlp16.select_points(trail, self._phase_deg(trail) >= 180.0)
            pts = vlp16.concat_points([head, *parts, trail])
            ring = pts["ring"]
            if dual:
                ring = ring[(pts["return_type"] & vlp16.RETURN_LAST) != 0]
            return pts, np.bincount(ring, minlength=rings)[:rings]

        return decode

    def _count_loss(self, stamps: np.ndarray, modes: np.ndarray) -> None:
        c = self.counters
        prev = np.empty_like(stamps)
        prev[1:] = stamps[:-1]
        prev[0] = stamps[0] if self._last_stamp_us is None else self._last_stamp_us
        self._last_stamp_us = int(stamps[-1])
        gap = np.mod(stamps - prev, vlp16.HOUR_US)
        backwards = gap > vlp16.HOUR_US // 2
        c["out_of_order"] += int(np.count_nonzero(backwards))
        interval_us = np.where(
            modes == int(vlp16.ReturnMode.DUAL),
            vlp16.PACKET_TIME_DUAL_S * 1e6,
            vlp16.PACKET_TIME_SINGLE_S * 1e6,
        )
        missing = np.rint(gap / interval_us) - 1.0
        missing = missing[~backwards & (missing > 0) & (missing < 100_000)]
        c["lost_estimate"] += int(missing.sum())

    # ------------------------------------------------------------------ health

    def health(self, now: float | None = None) -> Health:
        """ok: a fresh scan and not flooded; counters by name; detail led by ``flooded``."""
        now = self._clock() if now is None else float(now)
        c = dict(self.counters)
        fresh = self._last_scan_s is not None and now - self._last_scan_s <= self.stale_after_s
        expected = c["packets"] + c["lost_estimate"]
        loss = c["lost_estimate"] / expected if expected else 0.0
        age = math.inf if self._last_scan_s is None else now - self._last_scan_s
        port = "any port" if self.source_port is None else f"port {self.source_port}"
        detail = (
            f"scan age {age:.3f} s, loss {100.0 * loss:.2f} %, "
            f"{self._rate_text()}, rcvbuf {self.rcvbuf_bytes} B, "
            f"source {self.source_address} {port}"
        )
        if self._flooded:
            detail = f"flooded: {self._flood_text()}; {detail}"
        return Health(name="lidar", ok=bool(fresh and not self._flooded), counters=c, detail=detail)
