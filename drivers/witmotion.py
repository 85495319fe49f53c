"""WitMotion IMU serial codec (JY61/JY901/WT901/HWT905 standard protocol). Pure.

Frames are 11 bytes: ``0x55, TYPE, four int16 little-endian words, SUM`` with SUM the low
byte of the sum of the first ten. On a bad sum the decoder slides forward one byte.

* 0x51 acceleration: word / 32768 * 16 g (word 4: temperature / 100 degC)
* 0x52 angular rate: word / 32768 * 2000 deg/s
* 0x53 angle: roll, pitch, yaw = word / 32768 * 180 deg
* 0x59 quaternion w, x, y, z: word / 32768

The device sends one frame per quantity per output period (0x51, 0x52, 0x53 [, 0x59]). The
decoder emits one :class:`ImuSample` per **0x53 angle frame** (the end of a group), carrying
the latest acceleration, rate and quaternion received since the previous sample; with
``emit_on="gyro"`` it emits on each 0x52 frame instead. All values are SI: m/s^2, rad/s, rad.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass, field

from mower_base.messages import ImuSample

G_MPS2 = 9.80665
HEADER = 0x55
ACCEL, GYRO, ANGLE, QUAT = 0x51, 0x52, 0x53, 0x59
KNOWN = frozenset((0x50, ACCEL, GYRO, ANGLE, 0x54, 0x55, 0x56, 0x57, 0x58, QUAT, 0x5A))
FRAME_LEN = 11
_WORDS = struct.Struct("<hhhh")

ACCEL_SCALE = 16.0 * G_MPS2 / 32768.0
GYRO_SCALE = math.radians(2000.0) / 32768.0
ANGLE_SCALE = math.pi / 32768.0
QUAT_SCALE = 1.0 / 32768.0


class FrameError(ValueError):
    """A frame that cannot be encoded (value out of the protocol's range)."""


@dataclass
class WitStats:
    frames: Counter[int] = field(default_factory=Counter)  # good frames by type
    bad_sum: int = 0
    skipped_bytes: int = 0  # bytes slid over while resynchronizing
    unknown_type: int = 0
    samples: int = 0

    def as_counters(self) -> dict[str, int]:
        out = {
            "frames": sum(self.frames.values()),
            "bad_sum": self.bad_sum,
            "skipped_bytes": self.skipped_bytes,
            "unknown_type": self.unknown_type,
            "samples": self.samples,
        }
        return out


def _sum(b: bytes) -> int:
    return sum(b) & 0xFF


class WitMotionStream:
    """Incremental decoder: ``feed(data, stamp_s) -> list[ImuSample]``; never raises on input."""

    def __init__(self, emit_on: str = "angle") -> None:
        if emit_on not in ("angle", "gyro"):
            raise ValueError("emit_on must be 'angle' or 'gyro'")
        self._emit_type = ANGLE if emit_on == "angle" else GYRO
        self.stats = WitStats()
        self._buf = b""
        self._accel = (math.nan,) * 3
        self._gyro = (math.nan,) * 3
        self._rpy = (math.nan,) * 3
        self._quat: tuple[float, float, float, float] | None = None
        self._temp = math.nan

    def feed(self, data: bytes, stamp_s: float = 0.0) -> list[ImuSample]:
        buf = self._buf + bytes(data)
        out: list[ImuSample] = []
        i = 0
        n = len(buf)
        st = self.stats
        while True:
            j = buf.find(b"\x55", i)
            if j < 0:
                st.skipped_bytes += n - i
                i = n
                break
            st.skipped_bytes += j - i
            i = j
            if n - i < FRAME_LEN:
                break
            fr = buf[i : i + FRAME_LEN]
            if _sum(fr[:10]) != fr[10]:
                st.bad_sum += 1
                st.skipped_bytes += 1
                i += 1
                continue
            kind = fr[1]
            if kind not in KNOWN:
                # A good sum over a non-frame is possible by chance: slide, do not trust it.
                st.unknown_type += 1
                st.skipped_bytes += 1
                i += 1
                continue
            i += FRAME_LEN
            st.frames[kind] += 1
            w = _WORDS.unpack_from(fr, 2)
            if kind == ACCEL:
                self._accel = (w[0] * ACCEL_SCALE, w[1] * ACCEL_SCALE, w[2] * ACCEL_SCALE)
                self._temp = w[3] / 100.0
            elif kind == GYRO:
                self._gyro = (w[0] * GYRO_SCALE, w[1] * GYRO_SCALE, w[2] * GYRO_SCALE)
            elif kind == ANGLE:
                self._rpy = (w[0] * ANGLE_SCALE, w[1] * ANGLE_SCALE, w[2] * ANGLE_SCALE)
            elif kind == QUAT:
                self._quat = (
                    w[0] * QUAT_SCALE,
                    w[1] * QUAT_SCALE,
                    w[2] * QUAT_SCALE,
                    w[3] * QUAT_SCALE,
                )
            if kind == self._emit_type:
                st.samples += 1
                out.append(
                    ImuSample(
                        stamp_s=stamp_s,
                        accel_mps2=self._accel,
                        gyro_radps=self._gyro,
                        rpy_rad=self._rpy,
                        quat_wxyz=self._quat,
                        temperature_c=self._temp,
                    )
                )
        self._buf = buf[i:]
        return out


# ---------------------------------------------------------------- encoder (simulator side)


def _word(v: float) -> int:
    r = int(round(v))
    if r == 32768:  # +full scale rounds just past int16
        r = 32767
    if not -32768 <= r <= 32767:
        raise FrameError(f"value {v} outside int16 after scaling")
    return r


def encode_frame(kind: int, words: tuple[int, int, int, int]) -> bytes:
    body = bytes((HEADER, kind)) + _WORDS.pack(*words)
    return body + bytes((_sum(body),))


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def encode_accel(accel_mps2: tuple[float, float, float], temperature_c: float = 25.0) -> bytes:
    a = tuple(_word(v / ACCEL_SCALE) for v in accel_mps2)
    return encode_frame(ACCEL, (a[0], a[1], a[2], _word(temperature_c * 100.0)))


def encode_gyro(gyro_radps: tuple[float, float, float]) -> bytes:
    g = tuple(_word(v / GYRO_SCALE) for v in gyro_radps)
    return encode_frame(GYRO, (g[0], g[1], g[2], 0))


def encode_angle(rpy_rad: tuple[float, float, float]) -> bytes:
    r = tuple(_word(_wrap_pi(v) / ANGLE_SCALE) for v in rpy_rad)
    return encode_frame(ANGLE, (r[0], r[1], r[2], 0))


def encode_quat(quat_wxyz: tuple[float, float, float, float]) -> bytes:
    q = tuple(_word(v / QUAT_SCALE) for v in quat_wxyz)
    return encode_frame(QUAT, (q[0], q[1], q[2], q[3]))


def encode_sample(s: ImuSample, with_quat: bool = False) -> bytes:
    """One output group: accel, gyro[, quaternion], angle (the angle frame closes it)."""
    out = encode_accel(s.accel_mps2, 25.0 if math.isnan(s.temperature_c) else s.temperature_c)
    out += encode_gyro(s.gyro_radps)
    if with_quat and s.quat_wxyz is not None:
        out += encode_quat(s.quat_wxyz)
    return out + encode_angle(s.rpy_rad)
