"""NTRIP client: RTK corrections from a caster, in a thread of its own, behind a bounded queue.

Our own small HTTP exchange over a TCP socket (no library): pygnssutils' GNSSNTRIPClient
would fit, but it writes into a queue or a serial stream of its choosing, with its own
logging and reconnect policy, and pulls in its GUI-oriented settings; the exchange is a
request, a status line, headers and (NTRIP 2) chunked transfer, about 150 lines here, and
it lets every failure be one clear log line of ours.

The loop never calls the network: ``take()`` returns the good RTCM 3 frames that arrived
since the last call (a lock and a deque; at most ``queue_frames`` are kept, the oldest
dropped and counted), ``offer_fix(fix)`` leaves the newest position for the next GGA sent to
the caster (VRS casters need the rover's position, every ``gga_period_s``).

The exchange (NTRIP 1 and 2, Basic authentication): ``GET /MOUNT HTTP/1.0`` (v1) or
``HTTP/1.1`` with ``Host`` and ``Ntrip-Version: Ntrip/2.0`` (v2). ``ICY 200 OK`` (v1) or
``HTTP/1.x 200`` (v2, de-chunked when ``Transfer-Encoding: chunked``) start the stream. Each
failure ends the session with one warning naming it and the wait before the next try
(``failures[word]`` counts them): ``unreachable`` (connect refused or timed out),
``no_answer``, ``unauthorized`` (401: user or password), ``unknown_mountpoint`` (404, or a
source table instead of data), ``http_<code>``, ``bad_answer`` (not NTRIP), ``closed`` (the
caster ended the stream), ``stream_stopped`` (nothing for ``read_timeout_s``), ``garbage``
(bytes, but no good RTCM 3 frame for ``read_timeout_s``), ``bad_chunk``. Waits double from
``backoff_min_s`` to ``backoff_max_s``, back to the minimum after a session that delivered
frames.
"""

from __future__ import annotations

import base64
import logging
import math
import socket
import threading
import time
from collections import Counter, deque
from collections.abc import Callable

from drivers.nmea import render_gga
from drivers.ntrip_config import NtripConfig
from drivers.rtcm3 import Rtcm3Stream
from mower_base.messages import GnssFix, Health

log = logging.getLogger(__name__)

AGENT = "NTRIP mower-ctl/0.1"
MAX_HEADER_BYTES = 8192
POLL_S = 0.1  # the thread's socket timeout: how soon it sees a stop and a GGA due


class NtripFailure(Exception):
    """One session's end: ``word`` counts it, the text is the log line's."""

    def __init__(self, word: str, text: str):
        super().__init__(text)
        self.word = word


class Dechunker:
    """HTTP/1.1 chunked transfer decoding, incremental (``feed(data) -> payload bytes``);
    NtripFailure ``bad_chunk`` on a malformed size line."""

    def __init__(self) -> None:
        self._buf = b""
        self._left = 0  # payload bytes of the current chunk still to come
        self._crlf = False  # the CRLF after a chunk's payload is due
        self.done = False

    def feed(self, data: bytes) -> bytes:
        buf, out = self._buf + data, bytearray()
        while buf and not self.done:
            if self._left:
                take = buf[: self._left]
                out += take
                self._left -= len(take)
                buf = buf[len(take) :]
                self._crlf = self._left == 0
                continue
            if self._crlf:
                if len(buf) < 2:
                    break
                if buf[:2] != b"\r\n":
                    raise NtripFailure("bad_chunk", "chunked stream: no CRLF after a chunk")
                buf, self._crlf = buf[2:], False
                continue
            end = buf.find(b"\r\n")
            if end < 0:
                if len(buf) > 64:
                    raise NtripFailure("bad_chunk", "chunked stream: a size line over 64 bytes")
                break
            line = buf[:end].split(b";")[0].strip()
            try:
                size = int(line, 16)
            except ValueError:
                raise NtripFailure(
                    "bad_chunk", f"chunked stream: bad chunk size {line[:20]!r}"
                ) from None
            buf = buf[end + 2 :]
            if size == 0:
                self.done = True
            self._left = size
        self._buf = buf
        return bytes(out)


class NtripClient:
    """The caster's corrections in a thread (module docstring)."""

    def __init__(
        self,
        cfg: NtripConfig,
        password: str,
        *,
        name: str = "ntrip",
        utc_s: Callable[[], float] = time.time,
    ):
        caster = cfg.caster
        if caster is None:
            raise ValueError("ntrip.url is empty: no caster to connect to")
        self.cfg = cfg
        self.caster = caster
        self.name = name
        self._password = password
        self._utc_s = utc_s
        self._lock = threading.Lock()
        self._frames: deque[bytes] = deque()
        self._fix: GnssFix | None = None
        self._stop = threading.Event()
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self.rtcm = Rtcm3Stream()  # this client's check of the stream (garbage detection)
        self.failures: Counter[str] = Counter()
        self.counters: dict[str, int] = {
            "connects": 0,
            "sessions_streaming": 0,
            "frames": 0,
            "dropped_frames": 0,
            "bytes": 0,
            "gga_sent": 0,
        }
        self.state = "idle"
        self.last_error = ""
        self.backoff_s = cfg.backoff_min_s
        self._delivered = 0  # frames of the current session
        self._last_frame_s = -math.inf

    # ------------------------------------------------------------ the loop's side

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()

    def close(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        sock = self._sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        if self._thread is not None:
            self._thread.join(timeout_s)

    def take(self) -> bytes:
        """The good frames since the last call, concatenated (never blocks on the network)."""
        with self._lock:
            if not self._frames:
                return b""
            out = b"".join(self._frames)
            self._frames.clear()
        return out

    def offer_fix(self, fix: GnssFix) -> None:
        """The receiver's newest position, for the next GGA to the caster."""
        self._fix = fix

    def health(self) -> Health:
        counters = dict(self.counters)
        counters.update({f"fail_{w}": n for w, n in self.failures.items()})
        ok = self.state == "streaming"
        detail = self.state + (f" ({self.last_error})" if self.last_error and not ok else "")
        return Health(name=self.name, ok=ok, counters=counters, detail=detail)

    # ------------------------------------------------------------ the thread

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._session()
            except NtripFailure as exc:
                if self._stop.is_set():
                    break
                self.failures[exc.word] += 1
                self.last_error = str(exc)
                if self._delivered:  # the session worked for a while: start again quickly
                    self.backoff_s = self.cfg.backoff_min_s
                self.state = "backoff"
                log.warning(
                    "%s %s: %s; reconnecting in %.1f s", self.name, self.caster, exc, self.backoff_s
                )
            finally:
                self._close_socket()
            if self._stop.wait(self.backoff_s):
                break
            self.backoff_s = min(self.cfg.backoff_max_s, self.backoff_s * 2.0)
        self.state = "closed"

    def _close_socket(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
            self._sock = None

    def _request(self) -> bytes:
        c, cfg = self.caster, self.cfg
        auth = base64.b64encode(f"{c.username}:{self._password}".encode()).decode("ascii")
        lines = [f"GET /{c.mountpoint} HTTP/{'1.1' if cfg.version == 2 else '1.0'}"]
        lines += [f"User-Agent: {AGENT}", f"Authorization: Basic {auth}"]
        if cfg.version == 2:
            lines += [f"Host: {c.host}:{c.port}", "Ntrip-Version: Ntrip/2.0", "Connection: close"]
        return ("\r\n".join(lines) + "\r\n\r\n").encode("ascii")

    def _session(self) -> None:
        """Connect, ask, stream until a failure (raised)."""
        c, cfg = self.caster, self.cfg
        self._delivered = 0
        self.state = "connecting"
        try:
            sock = socket.create_connection((c.host, c.port), timeout=cfg.connect_timeout_s)
        except OSError as exc:
            why = exc.strerror or type(exc).__name__
            raise NtripFailure("unreachable", f"caster unreachable: {why}") from None
        self._sock = sock
        self.counters["connects"] += 1
        try:
            sock.sendall(self._request())
            rest, chunked = self._answer(sock)
        except TimeoutError:
            raise NtripFailure(
                "no_answer", f"no answer within {cfg.connect_timeout_s:g} s"
            ) from None
        except OSError as exc:
            raise NtripFailure("closed", f"connection lost before the answer: {exc}") from None
        self.state = "streaming"
        self.counters["sessions_streaming"] += 1
        self.last_error = ""
        log.info(
            "%s: streaming %s from %s:%d (NTRIP %d%s)",
            self.name,
            c.mountpoint,
            c.host,
            c.port,
            cfg.version,
            ", chunked" if chunked else "",
        )
        self._stream(sock, rest, Dechunker() if chunked else None)

    def _answer(self, sock: socket.socket) -> tuple[bytes, bool]:
        """Read and judge the caster's answer: (the stream bytes after it, chunked)."""
        buf = b""
        while b"\r\n" not in buf:
            buf += self._recv_answer(sock, buf)
        first, _, rest = buf.partition(b"\r\n")
        line = first.decode("latin-1").strip()
        who = f"user {self.caster.username!r}" if self.caster.username else "no user"
        if line.startswith("ICY 200"):
            return rest[2:] if rest.startswith(b"\r\n") else rest, False
        if line.startswith("SOURCETABLE"):
            raise NtripFailure(
                "unknown_mountpoint",
                f"no mountpoint {self.caster.mountpoint!r}: the caster sent its source table",
            )
        parts = line.split()
        if len(parts) < 2 or not parts[0].startswith("HTTP/") or not parts[1].isdigit():
            raise NtripFailure("bad_answer", f"not an NTRIP answer: {first[:60]!r}")
        code = int(parts[1])
        while b"\r\n\r\n" not in b"\r\n" + rest:
            rest += self._recv_answer(sock, rest)
        head, _, body = (b"\r\n" + rest).partition(b"\r\n\r\n")
        headers = {}
        for h in head.decode("latin-1").split("\r\n")[1:]:
            k, _, v = h.partition(":")
            headers[k.strip().lower()] = v.strip().lower()
        if code == 401:
            raise NtripFailure(
                "unauthorized",
                f"401 Unauthorized for {who}: check the user and ntrip.password_file",
            )
        if code == 404 or "sourcetable" in headers.get("content-type", ""):
            raise NtripFailure(
                "unknown_mountpoint",
                f"no mountpoint {self.caster.mountpoint!r} ({line}"
                + (", the source table" if code != 404 else "")
                + ")",
            )
        if code != 200:
            raise NtripFailure(f"http_{code}", f"the caster answered {line!r}")
        return body, headers.get("transfer-encoding", "") == "chunked"

    def _recv_answer(self, sock: socket.socket, got: bytes) -> bytes:
        if len(got) > MAX_HEADER_BYTES:
            raise NtripFailure("bad_answer", f"no end of the answer in {MAX_HEADER_BYTES} bytes")
        data = sock.recv(4096)
        if not data:
            raise NtripFailure("closed", "the caster closed the connection before answering")
        return data

    def _stream(self, sock: socket.socket, first: bytes, chunks: Dechunker | None) -> None:
        cfg = self.cfg
        sock.settimeout(POLL_S)
        now = time.monotonic()
        last_byte = last_frame = now
        garbage_from = self.rtcm.stats.garbage_bytes + sum(self.rtcm.stats.rejects.values())
        next_gga = now
        data = first
        while not self._stop.is_set():
            if data:
                self.counters["bytes"] += len(data)
                last_byte = time.monotonic()
                payload = chunks.feed(data) if chunks is not None else data
                self._deliver(self.rtcm.feed(payload), last_byte)
                if self._delivered:
                    last_frame = max(last_frame, self._last_frame_s)
                if chunks is not None and chunks.done:
                    raise NtripFailure("closed", "the caster ended the stream (last chunk)")
            now = time.monotonic()
            if now - last_byte > cfg.read_timeout_s:
                raise NtripFailure(
                    "stream_stopped", f"stream stopped: no data for {now - last_byte:.1f} s"
                )
            if now - last_frame > cfg.read_timeout_s:
                st = self.rtcm.stats
                bad = st.garbage_bytes + sum(st.rejects.values()) - garbage_from
                raise NtripFailure(
                    "garbage",
                    f"garbage on the stream: no good RTCM3 frame for {now - last_frame:.1f} s "
                    f"({bad} bad bytes and frames)",
                )
            if cfg.gga_period_s and now >= next_gga and self._fix is not None:
                sock.sendall(self._gga(self._fix))
                self.counters["gga_sent"] += 1
                next_gga = now + cfg.gga_period_s
            try:
                data = sock.recv(4096)
            except TimeoutError:
                data = b""
                continue
            except OSError as exc:
                raise NtripFailure("closed", f"connection lost: {exc}") from None
            if not data:
                raise NtripFailure("closed", "the caster closed the stream")

    def _deliver(self, frames: list[bytes], now: float) -> None:
        if not frames:
            return
        self._last_frame_s = now
        self._delivered += len(frames)
        self.counters["frames"] += len(frames)
        with self._lock:
            for f in frames:
                if len(self._frames) >= self.cfg.queue_frames:
                    self._frames.popleft()
                    self.counters["dropped_frames"] += 1
                self._frames.append(f)

    def _gga(self, fix: GnssFix) -> bytes:
        alt = fix.alt_m if math.isfinite(fix.alt_m) else 0.0
        return render_gga(
            self._utc_s() % 86400.0,
            fix.lat_deg,
            fix.lon_deg,
            fix.quality,
            num_sats=fix.num_sats,
            hdop=fix.hdop if math.isfinite(fix.hdop) else 1.0,
            alt_msl_m=alt,
            talker=fix.talker or "GP",
        )
