"""RTCM 3 framing: the corrections an NTRIP caster sends and an RTK receiver takes. Pure.

A frame (RTCM 10403.x, section 4): preamble ``0xD3``, 6 reserved bits (zero), a 10-bit payload
length (0..1023 bytes), the payload, and a CRC-24Q (polynomial 0x1864CFB, initial value 0)
over the preamble, the length and the payload. The first 12 bits of the payload are the
message number (1005 station position, 1077 GPS MSM7, 1087 GLONASS MSM7, 1230 biases, ...).

:class:`Rtcm3Stream` takes arbitrary chunks (``feed(data) -> list[bytes]``, each a whole
frame that passed its CRC) and never raises on input. It resynchronises after anything that
is not a frame: bytes before a preamble are ``garbage_bytes``; a candidate whose reserved
bits are set (the 16-bit length would exceed 1023) or whose payload exceeds ``max_payload``
is ``oversize``, an empty payload (no message number) ``empty``, a CRC mismatch ``bad_crc``;
a rejected candidate gives up its preamble byte only, so a real frame inside it is still
found. Frames are counted by message number, rejects by reason (``stats``).

The builders (:func:`frame`, :func:`msg_1005`, :func:`msg_msm7`) make well-formed messages for
the tests and the simulated caster; tests/codecs/test_rtcm3.py checks them against pyrtcm,
an independent decoder.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

PREAMBLE = 0xD3
HEADER_LEN = 3
CRC_LEN = 3
MAX_PAYLOAD = 1023
MAX_FRAME = HEADER_LEN + MAX_PAYLOAD + CRC_LEN
CRC24Q_POLY = 0x1864CFB


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        c = i << 16
        for _ in range(8):
            c <<= 1
            if c & 0x1000000:
                c ^= CRC24Q_POLY
        table.append(c & 0xFFFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc24q(data: bytes | bytearray | memoryview) -> int:
    """CRC-24Q of ``data`` (initial value 0, no final XOR), as RTCM 3 and SBAS use it."""
    crc = 0
    table = _CRC_TABLE
    for b in bytes(data):
        crc = ((crc << 8) & 0xFFFFFF) ^ table[(crc >> 16) ^ b]
    return crc


def frame(payload: bytes) -> bytes:
    """The frame of ``payload``: preamble, length, payload, CRC-24Q. ValueError when the
    payload does not fit the 10-bit length."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"RTCM3 payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    head = bytes((PREAMBLE, len(payload) >> 8, len(payload) & 0xFF)) + bytes(payload)
    return head + crc24q(head).to_bytes(3, "big")


def message_type(frame_or_payload: bytes, *, framed: bool = True) -> int:
    """The message number: the first 12 bits of the payload."""
    p = frame_or_payload[HEADER_LEN:] if framed else frame_or_payload
    return (p[0] << 4) | (p[1] >> 4)


@dataclass
class Rtcm3Stats:
    """Counters of one stream (mutable; read them, do not write)."""

    frames: Counter[int] = field(default_factory=Counter)  # passed the CRC, by message number
    rejects: Counter[str] = field(default_factory=Counter)  # by reason
    garbage_bytes: int = 0
    bytes_in_frames: int = 0

    def as_counters(self) -> dict[str, int]:
        out = {
            "rtcm_frames": sum(self.frames.values()),
            "rtcm_rejects": sum(self.rejects.values()),
            "rtcm_garbage_bytes": self.garbage_bytes,
        }
        for t, n in self.frames.items():
            out[f"rtcm_{t}"] = n
        for reason, n in self.rejects.items():
            out[f"rtcm_reject_{reason}"] = n
        return out


class Rtcm3Stream:
    """Incremental RTCM 3 deframer (module docstring). ``feed`` returns the good frames."""

    def __init__(self, max_payload: int = MAX_PAYLOAD) -> None:
        if not 1 <= max_payload <= MAX_PAYLOAD:
            raise ValueError(f"max_payload must be within 1..{MAX_PAYLOAD}")
        self.max_payload = max_payload
        self.stats = Rtcm3Stats()
        self._buf = b""

    @property
    def pending_bytes(self) -> int:
        """Bytes kept for the next chunk (a frame begun, never more than one frame)."""
        return len(self._buf)

    def feed(self, data: bytes, stamp_s: float = 0.0) -> list[bytes]:
        buf = self._buf + bytes(data)
        st = self.stats
        out: list[bytes] = []
        pos, n = 0, len(buf)
        while pos < n:
            start = buf.find(PREAMBLE, pos)
            if start < 0:
                st.garbage_bytes += n - pos
                pos = n
                break
            st.garbage_bytes += start - pos
            pos = start
            if n - start < HEADER_LEN:
                break  # the header is not complete yet
            if buf[start + 1] & 0xFC:
                st.rejects["oversize"] += 1  # reserved bits set: no RTCM 3 frame
                st.garbage_bytes += 1
                pos = start + 1
                continue
            length = ((buf[start + 1] & 0x03) << 8) | buf[start + 2]
            if length > self.max_payload:
                st.rejects["oversize"] += 1
                st.garbage_bytes += 1
                pos = start + 1
                continue
            end = start + HEADER_LEN + length + CRC_LEN
            if end > n:
                break  # incomplete: keep for the next chunk
            body = buf[start : end - CRC_LEN]
            if crc24q(body) != int.from_bytes(buf[end - CRC_LEN : end], "big"):
                st.rejects["bad_crc"] += 1
                st.garbage_bytes += 1
                pos = start + 1
                continue
            if length < 2:
                st.rejects["empty"] += 1  # no message number to count it by
                pos = end
                continue
            f = buf[start:end]
            st.frames[message_type(f)] += 1
            st.bytes_in_frames += len(f)
            out.append(f)
            pos = end
        self._buf = buf[pos:]
        return out


# ---------------------------------------------------------------- builders (tests, simulator)


class BitWriter:
    """Big-endian bit fields, as RTCM 3 packs them; ``payload()`` pads to whole bytes."""

    def __init__(self) -> None:
        self._value = 0
        self._bits = 0

    def u(self, width: int, value: int) -> BitWriter:
        if not 0 <= value < (1 << width):
            raise ValueError(f"{value} does not fit {width} unsigned bits")
        self._value = (self._value << width) | value
        self._bits += width
        return self

    def s(self, width: int, value: int) -> BitWriter:
        """Two's complement signed field."""
        lim = 1 << (width - 1)
        if not -lim <= value < lim:
            raise ValueError(f"{value} does not fit {width} signed bits")
        return self.u(width, value & ((1 << width) - 1))

    @property
    def bits(self) -> int:
        return self._bits

    def payload(self) -> bytes:
        pad = -self._bits % 8
        return (self._value << pad).to_bytes((self._bits + pad) // 8, "big")


def msg_1005(station_id: int, ecef_m: tuple[float, float, float]) -> bytes:
    """Payload of message 1005 (stationary RTK reference station ARP, ECEF in metres)."""
    x, y, z = (round(v / 0.0001) for v in ecef_m)
    w = BitWriter().u(12, 1005).u(12, station_id).u(6, 0)  # DF021 ITRF realization year
    w.u(1, 1).u(1, 1).u(1, 0).u(1, 0)  # GPS, GLONASS, no Galileo; a real station
    w.s(38, x).u(1, 0).u(1, 0).s(38, y).u(2, 0).s(38, z)
    return w.payload()


SPEED_OF_LIGHT_MPS = 299_792_458.0
_MS_M = SPEED_OF_LIGHT_MPS / 1000.0  # light travel in one millisecond


@dataclass(frozen=True, slots=True)
class MsmSatellite:
    """One satellite of an MSM7 message: its number (1..64), range and range rate, and one
    signal per entry of ``cnr_dbhz`` (the signal ids of :func:`msg_msm7`)."""

    sat_id: int
    range_m: float
    range_rate_mps: float
    cnr_dbhz: tuple[float, ...]
    extended_info: int = 0  # GLONASS: frequency channel + 7


def msg_msm7(
    message: int,
    station_id: int,
    epoch_ms: int,
    sats: tuple[MsmSatellite, ...],
    signal_ids: tuple[int, ...],
    lock_ms: int = 60_000,
) -> bytes:
    """Payload of an MSM7 message (1077 GPS, 1087 GLONASS, 1097 Galileo, 1127 BeiDou): every
    satellite with every signal of ``signal_ids`` (1..32), full-resolution ranges."""
    if message % 10 != 7 or not 1071 <= message <= 1137:
        raise ValueError(f"{message} is not an MSM7 message number")
    sats = tuple(sorted(sats, key=lambda s: s.sat_id))
    sig = tuple(sorted(signal_ids))
    w = BitWriter().u(12, message).u(12, station_id)
    if message == 1087:  # GLONASS epoch: day of week (3 bits), time of day in ms (27 bits)
        w.u(3, 0).u(27, epoch_ms % 86_400_000)
    else:
        w.u(30, epoch_ms % 604_800_000)
    w.u(1, 0).u(3, 0).u(7, 0).u(2, 0).u(2, 0).u(1, 0).u(3, 0)
    w.u(64, sum(1 << (64 - s.sat_id) for s in sats))
    w.u(32, sum(1 << (32 - i) for i in sig))
    for _ in sats:
        for _ in sig:
            w.u(1, 1)  # every satellite has every signal
    rough = []
    for s in sats:
        ms = s.range_m / _MS_M
        whole, frac = int(ms), round((ms - int(ms)) * 1024) / 1024
        rough.append((whole, frac))
    for (whole, _), _s in zip(rough, sats, strict=True):
        w.u(8, whole)
    for s in sats:
        w.u(4, s.extended_info)
    for _whole, frac in rough:
        w.u(10, min(1023, round(frac * 1024)))
    for s in sats:
        w.s(14, round(s.range_rate_mps))
    cells = [(s, r, k) for s, r in zip(sats, rough, strict=True) for k in range(len(sig))]
    for s, (whole, frac), _k in cells:  # fine pseudorange: the rest below 2^-10 ms
        w.s(20, round((s.range_m / _MS_M - whole - frac) * 2**29))
    for s, (whole, frac), _k in cells:  # fine phase range
        w.s(24, round((s.range_m / _MS_M - whole - frac) * 2**31))
    for _c in cells:
        w.u(10, _lock_indicator(lock_ms))
    for _c in cells:
        w.u(1, 0)
    for s, _r, k in cells:
        w.u(10, max(0, min(1023, round(s.cnr_dbhz[k] * 16))))
    for s, _r, _k in cells:
        w.s(15, round((s.range_rate_mps - round(s.range_rate_mps)) * 10_000))
    return w.payload()


def lock_time_ms(indicator: int) -> int:
    """DF407: the minimum lock time (ms) an extended lock-time indicator stands for."""
    if indicator < 64:
        return indicator
    k = (indicator - 64) // 32 + 1
    return (1 << k) * (indicator - 32 * k)


_LOCK_MAX_INDICATOR = 704  # 705..1023 are reserved


def _lock_indicator(lock_ms: int) -> int:
    """The largest DF407 indicator whose lock time is at most ``lock_ms``."""
    lo, hi = 0, _LOCK_MAX_INDICATOR
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if lock_time_ms(mid) <= lock_ms:
            lo = mid
        else:
            hi = mid - 1
    return lo
