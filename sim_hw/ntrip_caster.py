"""A simulated NTRIP caster: a real TCP server on 127.0.0.1 speaking NTRIP 1 and 2.

It serves one mountpoint of a simulated base station: each second of the simulation
(``step(t_from, t_to)``, or ``start(paced=True)`` on the wall clock) one epoch of well-formed
RTCM 3 frames, 1005 (the station's position), 1077 (GPS MSM7) and 1087 (GLONASS MSM7), built
by drivers/rtcm3.py from a seeded constellation whose ranges change with time. NTRIP 1
(``GET /MOUNT HTTP/1.0``) gets ``ICY 200 OK`` and raw bytes; NTRIP 2 (``Ntrip-Version:
Ntrip/2.0``) gets ``HTTP/1.1 200 OK``, ``Content-Type: gnss/data`` and chunked transfer. An
unknown mountpoint gets the source table (NTRIP 1: ``SOURCETABLE 200 OK``; NTRIP 2: 404, or
the table with ``Content-Type: gnss/sourcetable`` when ``sourcetable_v2``); a wrong user or
password 401. GGA sentences a client sends back are counted (``gga_received``).

The tests' switches: ``refuse_all`` (401 for everyone), ``silent`` (connected clients get
nothing: the stream stops), ``garbage`` (random bytes instead of frames), ``stop()`` (the
listening socket and every client closed: unreachable) and ``restart()`` (listening again on
the same port).
"""

from __future__ import annotations

import base64
import logging
import math
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np
import pymap3d

from drivers.rtcm3 import MsmSatellite, frame, message_type, msg_1005, msg_msm7

log = logging.getLogger(__name__)

GPS_SIGNALS = (2, 16)  # 1C, 2L
GLONASS_SIGNALS = (2,)  # 1C
SOURCETABLE_LINE = "STR;{m};Simulated orchard;RTCM 3.2;1005(10),1077(1),1087(1);2;GPS+GLO;SIM;;0;0"


@dataclass
class _Client:
    sock: socket.socket
    chunked: bool
    lock: threading.Lock


class SimCaster:
    """See the module docstring. ``url(user)`` is what a client is configured with."""

    def __init__(
        self,
        mountpoint: str = "SIM",
        users: dict[str, str] | None = None,
        *,
        datum: tuple[float, float, float] = (36.2, 117.1, 150.0),
        station_id: int = 2003,
        seed: int = 0,
        port: int = 0,
    ):
        self.mountpoint = mountpoint
        self.users = dict(users if users is not None else {"mower": "secret"})
        self.station_id = station_id
        self.ecef_m = tuple(float(v) for v in pymap3d.geodetic2ecef(*datum))
        rng = np.random.default_rng(seed)
        self._rng = np.random.default_rng(seed + 1)
        self._gps = [
            (int(i), float(rng.uniform(20.2e6, 25.5e6)), float(rng.uniform(-800, 800)))
            for i in sorted(rng.choice(np.arange(1, 33), 9, replace=False))
        ]
        self._glo = [
            (int(i), float(rng.uniform(19.2e6, 24.5e6)), float(rng.uniform(-800, 800)))
            for i in sorted(rng.choice(np.arange(1, 25), 6, replace=False))
        ]
        self.refuse_all = False
        self.silent = False
        self.garbage = False
        self.sourcetable_v2 = False
        self._port = port
        self._server: socket.socket | None = None
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._listening = threading.Event()
        self._pacer: threading.Thread | None = None
        self.frames_sent: dict[int, int] = {}  # to streaming clients, by message number
        self.epochs = 0
        self.answers: dict[str, int] = {}
        self.gga_received = 0
        self.last_gga = b""
        self._listen()

    # ------------------------------------------------------------ where

    @property
    def port(self) -> int:
        return self._port

    def url(self, user: str = "mower", mountpoint: str | None = None) -> str:
        return f"ntrip://{user}@127.0.0.1:{self._port}/{mountpoint or self.mountpoint}"

    @property
    def streaming_clients(self) -> int:
        with self._lock:
            return len(self._clients)

    # ------------------------------------------------------------ server

    def _listen(self) -> None:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", self._port))
        srv.listen(8)
        srv.settimeout(0.05)
        self._port = srv.getsockname()[1]
        self._server = srv
        self._stop.clear()
        t = threading.Thread(target=self._accept, args=(srv,), name="sim-caster", daemon=True)
        t.start()
        self._threads.append(t)

    def _accept(self, srv: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            t = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            t.start()
        try:
            srv.close()
        except OSError:
            pass

    def _count(self, what: str) -> None:
        with self._lock:
            self.answers[what] = self.answers.get(what, 0) + 1

    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(2.0)
        try:
            req = b""
            while b"\r\n\r\n" not in req and len(req) < 8192:
                data = conn.recv(4096)
                if not data:
                    conn.close()
                    return
                req += data
            head, _, rest = req.partition(b"\r\n\r\n")
            lines = head.decode("latin-1").split("\r\n")
            parts = lines[0].split()
            headers = {}
            for h in lines[1:]:
                k, _, v = h.partition(":")
                headers[k.strip().lower()] = v.strip()
            v2 = headers.get("ntrip-version", "").lower() == "ntrip/2.0"
            if len(parts) != 3 or parts[0] != "GET":
                self._count("bad_request")
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")
                conn.close()
                return
            mount = parts[1].lstrip("/")
            if mount != self.mountpoint:
                self._count("unknown_mountpoint")
                conn.sendall(self._sourcetable(v2))
                conn.close()
                return
            if self.refuse_all or not self._authorized(headers.get("authorization", "")):
                self._count("unauthorized")
                proto = "HTTP/1.1" if v2 else "HTTP/1.0"
                conn.sendall(
                    f'{proto} 401 Unauthorized\r\nWWW-Authenticate: Basic realm="{mount}"\r\n'
                    "Content-Length: 0\r\n\r\n".encode("ascii")
                )
                conn.close()
                return
            if v2:
                conn.sendall(
                    b"HTTP/1.1 200 OK\r\nNtrip-Version: Ntrip/2.0\r\nContent-Type: gnss/data\r\n"
                    b"Cache-Control: no-store\r\nTransfer-Encoding: chunked\r\n\r\n"
                )
            else:
                conn.sendall(b"ICY 200 OK\r\n")
            self._count("streaming_v2" if v2 else "streaming_v1")
            client = _Client(conn, v2, threading.Lock())
            with self._lock:
                self._clients.append(client)
            self._read_gga(conn, rest)
        except OSError:
            pass
        self._drop_sock(conn)

    def _read_gga(self, conn: socket.socket, buf: bytes) -> None:
        """What a streaming client sends: GGA lines (VRS), until it goes."""
        conn.settimeout(0.2)
        while not self._stop.is_set():
            while b"\n" in buf:
                line, _, buf = buf.partition(b"\n")
                if b"GGA," in line:
                    self.gga_received += 1
                    self.last_gga = line.strip()
            try:
                data = conn.recv(4096)
            except TimeoutError:
                continue
            if not data:
                return
            buf = (buf + data)[-4096:]

    def _authorized(self, header: str) -> bool:
        kind, _, b64 = header.partition(" ")
        if kind.lower() != "basic":
            return False
        try:
            user, _, pw = base64.b64decode(b64, validate=True).decode("utf-8").partition(":")
        except (ValueError, UnicodeDecodeError):
            return False
        return self.users.get(user) == pw

    def _sourcetable(self, v2: bool) -> bytes:
        table = (SOURCETABLE_LINE.format(m=self.mountpoint) + "\r\nENDSOURCETABLE\r\n").encode()
        if not v2:
            return b"SOURCETABLE 200 OK\r\nContent-Type: text/plain\r\n\r\n" + table
        if self.sourcetable_v2:
            return (
                b"HTTP/1.1 200 OK\r\nNtrip-Version: Ntrip/2.0\r\n"
                b"Content-Type: gnss/sourcetable\r\n"
                + f"Content-Length: {len(table)}\r\n\r\n".encode()
                + table
            )
        return b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\n\r\n"

    def _drop_sock(self, sock: socket.socket) -> None:
        with self._lock:
            self._clients = [c for c in self._clients if c.sock is not sock]
        try:
            sock.close()
        except OSError:
            pass

    # ------------------------------------------------------------ the stream

    def epoch_frames(self, t_s: float) -> list[bytes]:
        """The frames of the epoch at ``t_s`` (whole seconds of simulated GPS time)."""
        ms = int(round(t_s * 1000)) + 345_600_000  # Friday 00:00 GPS time, plus the run
        gps = tuple(
            MsmSatellite(i, r + v * t_s, v, (44.0 + i % 7, 38.0 + i % 5)) for i, r, v in self._gps
        )
        glo = tuple(
            MsmSatellite(i, r + v * t_s, v, (41.0 + i % 6,), extended_info=i % 14)
            for i, r, v in self._glo
        )
        return [
            frame(msg_1005(self.station_id, self.ecef_m)),
            frame(msg_msm7(1077, self.station_id, ms, gps, GPS_SIGNALS)),
            frame(msg_msm7(1087, self.station_id, ms % 86_400_000, glo, GLONASS_SIGNALS)),
        ]

    def step(self, t_from_s: float, t_to_s: float) -> None:
        """Send the epochs of every whole second in (t_from, t_to] to the streaming clients."""
        k0 = math.floor(t_from_s + 1e-9) + 1
        k1 = math.floor(t_to_s + 1e-9)
        for k in range(k0, k1 + 1):
            self.send_epoch(float(k))

    def send_epoch(self, t_s: float) -> None:
        frames = self.epoch_frames(t_s)
        self.epochs += 1
        if self.silent:
            return
        data = b"".join(frames)
        with self._lock:
            clients = list(self._clients)
        if self.garbage:
            data = self._rng.integers(0, 256, len(data), dtype=np.uint8).tobytes()
        elif clients:  # counted when someone streams: what a client could receive
            for f in frames:
                t = message_type(f)
                self.frames_sent[t] = self.frames_sent.get(t, 0) + 1
        for c in clients:
            out = f"{len(data):X}\r\n".encode() + data + b"\r\n" if c.chunked else data
            try:
                with c.lock:
                    c.sock.settimeout(0.5)
                    c.sock.sendall(out)
            except OSError:
                self._drop_sock(c.sock)

    def start(self, rate_hz: float = 1.0) -> None:
        """Send epochs on the wall clock (a thread), ``rate_hz`` a second: tests of the
        client alone (a lockstep run calls ``step`` instead)."""
        if self._pacer is not None:
            return
        t0 = time.monotonic()

        def pace() -> None:
            k = 0
            while not self._closed:
                self.send_epoch(k / rate_hz)
                k += 1
                time.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))

        self._closed = False
        self._pacer = threading.Thread(target=pace, name="sim-caster-pace", daemon=True)
        self._pacer.start()

    _closed = False

    # ------------------------------------------------------------ switches

    def stop(self) -> None:
        """The caster goes down: no listener, every client closed."""
        self._stop.set()
        if self._server is not None:
            try:
                self._server.close()
            except OSError:
                pass
            self._server = None
        with self._lock:
            clients, self._clients = self._clients, []
        for c in clients:
            try:
                c.sock.shutdown(socket.SHUT_RDWR)
                c.sock.close()
            except OSError:
                pass
        for t in self._threads:
            t.join(1.0)
        self._threads = []

    def restart(self) -> None:
        """Back up, on the same port."""
        if self._server is None:
            self._listen()

    def close(self) -> None:
        self._closed = True
        self.stop()
        if self._pacer is not None:
            self._pacer.join(2.0)
