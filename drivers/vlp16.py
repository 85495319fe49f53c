"""Velodyne VLP-16 (and Puck Hi-Res) packet codec: pure, vectorized over a batch of packets.

Facts (Velodyne VLP-16 User Manual, "Data Packet Format"): a 1206-byte payload holds 12 blocks
of 100 bytes (flag ``FF EE``, azimuth uint16 LE in 0.01 deg, 32 returns of distance uint16 LE
in 2 mm units plus reflectivity uint8), then a uint32 LE timestamp (microseconds past the
hour), the return mode byte and the product byte. Slots 0..15 of a block are firing sequence 0,
slots 16..31 sequence 1. Point times: 55.296 us per sequence, 2.304 us per channel. Azimuth of
a slot is its block's azimuth advanced by the packet's mean rotation rate times the slot's
firing delay.

How the decoder stays fast (no Python loop over packets, blocks or points):

* the payloads are viewed in place through a numpy structured dtype that mirrors the packet
  layout (zero copy), so distances, reflectivities, azimuths and stamps are array views;
* everything that depends only on the slot (channel, elevation sin/cos, vertical offset,
  ring, firing time, interpolation fraction) is a precomputed table of 384 entries per packet;
* the no-return slots are removed first (``flatnonzero``), and only the surviving points go
  through the trigonometry (float32, numpy's SIMD sin/cos).

Nothing here opens a socket; errors are typed (:class:`FrameError`).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import MutableMapping
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

log = logging.getLogger(__name__)

PACKET_SIZE = 1206
POSITION_PACKET_SIZE = 512
BLOCKS_PER_PACKET = 12
SLOTS_PER_BLOCK = 32
CHANNELS = 16
SLOTS_PER_PACKET = BLOCKS_PER_PACKET * SLOTS_PER_BLOCK
BLOCK_FLAG = 0xEEFF  # bytes FF EE read as uint16 little endian
DISTANCE_UNIT_M = 0.002
MAX_ENCODED_DISTANCE_M = 65535 * DISTANCE_UNIT_M
HOUR_US = 3_600_000_000

CHANNEL_TIME_S = 2.304e-6
SEQUENCE_TIME_S = 55.296e-6
BLOCK_TIME_S = 2 * SEQUENCE_TIME_S  # two firing sequences per block (single return)
PACKET_TIME_SINGLE_S = BLOCKS_PER_PACKET * BLOCK_TIME_S  # 1.327104 ms
PACKET_TIME_DUAL_S = PACKET_TIME_SINGLE_S / 2.0
BEAM_ORIGIN_RADIUS_M = 0.04191  # vertical offset of beam origins = this * tan(-elevation)


class ReturnMode(IntEnum):
    """Byte 1204 of a data packet."""

    STRONGEST = 0x37
    LAST = 0x38
    DUAL = 0x39


# return_type field of decoded points (bit flags: a dual-return point may be both)
RETURN_STRONGEST = 1
RETURN_LAST = 2
RETURN_BOTH = RETURN_STRONGEST | RETURN_LAST

PRODUCT_IDS = {"VLP16": 0x22, "PuckHiRes": 0x24}
_ELEVATIONS_DEG = {
    "VLP16": (
        -15.0,
        1.0,
        -13.0,
        3.0,
        -11.0,
        5.0,
        -9.0,
        7.0,
        -7.0,
        9.0,
        -5.0,
        11.0,
        -3.0,
        13.0,
        -1.0,
        15.0,
    ),
    "PuckHiRes": (
        -10.0,
        0.67,
        -8.67,
        2.0,
        -7.33,
        3.33,
        -6.0,
        4.67,
        -4.67,
        6.0,
        -3.33,
        7.33,
        -2.0,
        8.67,
        -0.67,
        10.0,
    ),
}
MODELS = tuple(PRODUCT_IDS)


class FrameError(ValueError):
    """A payload that is not a well-formed packet (size, block flag, azimuth, mode)."""


POINT_DTYPE = np.dtype(
    [
        ("x", "<f4"),
        ("y", "<f4"),
        ("z", "<f4"),
        ("distance_m", "<f4"),
        ("azimuth_deg", "<f4"),
        ("intensity", "u1"),
        ("ring", "u1"),
        ("return_type", "u1"),
        ("channel", "u1"),
        ("time_s", "<f8"),
    ]
)
assert POINT_DTYPE.itemsize == 32 and POINT_DTYPE.fields["intensity"][1] == 20
_PACKED_SHIFT = {"ring": 8, "return_type": 16, "channel": 24}  # little-endian u4 at byte 20
_POINT_WORDS = POINT_DTYPE.itemsize // 8  # a point row as plain 64-bit words


def _as_words(points: np.ndarray) -> np.ndarray:
    if points.dtype != POINT_DTYPE:  # a word copy of any other layout would scramble it
        raise TypeError(f"expected decoded points ({POINT_DTYPE}), got {points.dtype}")
    return np.ascontiguousarray(points).view(np.uint64).reshape(-1, _POINT_WORDS)


def concat_points(parts: list[np.ndarray]) -> np.ndarray:
    """``np.concatenate`` of point arrays, copied as plain words (numpy copies a structured
    dtype field by field: about 25 times slower for a scan)."""
    if not parts:
        return np.empty(0, dtype=POINT_DTYPE)
    return np.concatenate([_as_words(p) for p in parts]).reshape(-1).view(POINT_DTYPE)


def select_points(points: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``points[mask]`` for a boolean mask, copied as plain words (as :func:`concat_points`)."""
    return _as_words(points)[mask].reshape(-1).view(POINT_DTYPE)


_RETURN_DTYPE = np.dtype([("distance", "<u2"), ("reflectivity", "u1")])
_BLOCK_DTYPE = np.dtype(
    [("flag", "<u2"), ("azimuth", "<u2"), ("returns", _RETURN_DTYPE, (SLOTS_PER_BLOCK,))]
)
PACKET_DTYPE = np.dtype(
    [
        ("blocks", _BLOCK_DTYPE, (BLOCKS_PER_PACKET,)),
        ("stamp_us", "<u4"),
        ("return_mode", "u1"),
        ("product_id", "u1"),
    ]
)
assert PACKET_DTYPE.itemsize == PACKET_SIZE


@dataclass(frozen=True, slots=True)
class BeamTable:
    """Per-channel geometry of one model (index = channel 0..15)."""

    model: str
    elevation_deg: np.ndarray
    vertical_offset_m: np.ndarray
    ring: np.ndarray  # elevation rank: 0 = lowest beam .. 15 = highest


def beam_table(model: str = "VLP16") -> BeamTable:
    """Elevations, beam-origin vertical offsets and rings of ``model``."""
    if model not in _ELEVATIONS_DEG:
        raise ValueError(f"unknown LiDAR model {model!r}; known: {', '.join(MODELS)}")
    elev = np.array(_ELEVATIONS_DEG[model], dtype=np.float64)
    offset = BEAM_ORIGIN_RADIUS_M * np.tan(np.radians(-elev))
    ring = np.argsort(np.argsort(elev)).astype(np.uint8)
    for a in (elev, offset, ring):
        a.setflags(write=False)
    return BeamTable(model, elev, offset, ring)


def slot_time_offsets_s(dual: bool) -> np.ndarray:
    """(12, 32) firing time of each slot after the packet's timestamp."""
    b = np.arange(BLOCKS_PER_PACKET)[:, None]
    k = np.arange(SLOTS_PER_BLOCK)[None, :]
    block_seq = 2 * (b // 2) if dual else 2 * b
    return (block_seq + k // CHANNELS) * SEQUENCE_TIME_S + (k % CHANNELS) * CHANNEL_TIME_S


# fraction of the block-to-block azimuth step reached by each slot's firing
_SLOT_FRACTION = (
    (np.arange(SLOTS_PER_BLOCK) // CHANNELS) * SEQUENCE_TIME_S
    + (np.arange(SLOTS_PER_BLOCK) % CHANNELS) * CHANNEL_TIME_S
) / BLOCK_TIME_S


def block_azimuth_steps(azimuth_centideg: np.ndarray, dual: bool) -> np.ndarray:
    """(n, 1) azimuth advance (0.01 deg, float) per firing column of each packet.

    The packet's mean rotation rate: (last column - first column) / columns, wrapped at 360
    deg. The mean over the packet smooths the encoder's 0.01-deg jitter between neighbouring
    blocks (velodyne_decoder and the ROS driver's later versions do the same).
    """
    a = np.asarray(azimuth_centideg, dtype=np.int32)
    last = BLOCKS_PER_PACKET - 2 if dual else BLOCKS_PER_PACKET - 1
    span = np.mod(a[:, last] - a[:, 0], 36000).astype(np.float64)
    return (span / (last // 2 if dual else last))[:, None]


def slot_azimuths_deg(azimuth_centideg: np.ndarray, dual: bool = False) -> np.ndarray:
    """(n, 12, 32) azimuth (deg, [0, 360)) of every slot, as the decoder computes it."""
    a = np.asarray(azimuth_centideg, dtype=np.float64)
    step = block_azimuth_steps(azimuth_centideg, dual)
    cd = a[:, :, None] + step[:, :, None] * _SLOT_FRACTION[None, None, :]
    return np.mod(cd, 36000.0) / 100.0


class _Tables:
    """Per-slot lookup tables of one model (flattened over a packet's 384 slots)."""

    def __init__(self, model: str):
        bt = beam_table(model)
        ch = np.tile(np.arange(CHANNELS), SLOTS_PER_PACKET // CHANNELS)
        w = np.radians(bt.elevation_deg)[ch]
        self.channel = ch.astype(np.uint8)
        self.cos_w = np.cos(w).astype(np.float32)
        self.sin_w = np.sin(w).astype(np.float32)
        self.offset = bt.vertical_offset_m[ch].astype(np.float32)
        self.ring = bt.ring[ch].astype(np.uint8)
        self.fraction_grid = _SLOT_FRACTION.astype(np.float32)[None, None, :]
        self.time = {d: slot_time_offsets_s(d).ravel() for d in (False, True)}
        block_of_slot = np.repeat(np.arange(BLOCKS_PER_PACKET), SLOTS_PER_BLOCK)
        base = (self.ring.astype(np.uint32) << 8) | (self.channel.astype(np.uint32) << 24)
        dual_rt = np.where(block_of_slot % 2 == 0, RETURN_LAST, RETURN_STRONGEST)
        self.packed = {
            int(ReturnMode.STRONGEST): base | np.uint32(RETURN_STRONGEST << 16),
            int(ReturnMode.LAST): base | np.uint32(RETURN_LAST << 16),
            int(ReturnMode.DUAL): base | (dual_rt.astype(np.uint32) << 16),
        }


_TABLES: dict[str, _Tables] = {}


def _tables(model: str) -> _Tables:
    t = _TABLES.get(model)
    if t is None:
        t = _TABLES[model] = _Tables(model)
    return t


def as_packet_array(payloads: bytes | bytearray | memoryview | np.ndarray) -> np.ndarray:
    """A (n, 1206) uint8 view of ``payloads``; FrameError if it is not whole packets."""
    if isinstance(payloads, bytes | bytearray | memoryview):
        raw = np.frombuffer(payloads, dtype=np.uint8)
    elif isinstance(payloads, np.ndarray):
        if payloads.dtype != np.uint8:
            raise FrameError(f"packet array must be uint8 (got {payloads.dtype})")
        raw = payloads
    else:
        raise FrameError(f"payloads must be bytes or a uint8 array (got {type(payloads).__name__})")
    if raw.ndim == 2 and raw.shape[1] == PACKET_SIZE:
        return np.ascontiguousarray(raw)
    if raw.ndim == 1 and raw.size % PACKET_SIZE == 0:
        return raw.reshape(-1, PACKET_SIZE)
    raise FrameError(f"payloads must be whole {PACKET_SIZE}-byte packets (got shape {raw.shape})")


def packet_view(packets: np.ndarray) -> np.ndarray:
    """Structured (n,) view of a (n, 1206) uint8 array (zero copy)."""
    return np.ascontiguousarray(packets).view(PACKET_DTYPE).reshape(-1)


# plain ints: numpy takes several microseconds longer to compare an array with an IntEnum
_MODE_CODES = (int(ReturnMode.STRONGEST), int(ReturnMode.DUAL))


def known_modes(modes: np.ndarray) -> np.ndarray:
    """(n,) bool: the return mode byte is one of :class:`ReturnMode`'s."""
    lo, hi = _MODE_CODES
    return (modes >= lo) & (modes <= hi)


def valid_packets(rec: np.ndarray) -> np.ndarray:
    """(n,) bool: every block flag is FF EE and every azimuth is below 360 deg."""
    blocks = rec["blocks"]
    flags_ok = (blocks["flag"] == BLOCK_FLAG).all(axis=1)  # methods: no numpy dispatch layer
    return flags_ok & (blocks["azimuth"] < 36000).all(axis=1)


def _mode_code(return_mode: ReturnMode | int | str | None) -> int | None:
    if return_mode is None:
        return None
    if isinstance(return_mode, str):
        try:
            return int(ReturnMode[return_mode.upper()])
        except KeyError:
            raise ValueError(f"unknown return mode {return_mode!r}") from None
    return int(ReturnMode(int(return_mode)))


def _bump(stats: MutableMapping[str, int] | None, key: str, n: int) -> None:
    if stats is not None and n:
        stats[key] = stats.get(key, 0) + int(n)


def decode_packets(
    payloads: bytes | bytearray | memoryview | np.ndarray,
    return_mode: ReturnMode | int | str | None = None,
    *,
    model: str = "VLP16",
    strict: bool = True,
    stats: MutableMapping[str, int] | None = None,
    reference_stamp_us: int | None = None,
) -> np.ndarray:
    """Decode a batch of data packets into points (:data:`POINT_DTYPE`), no-return slots removed.

    ``return_mode`` None trusts each packet's mode byte; a value (``ReturnMode``, its byte or
    its name) overrides it. The configured ``model`` fixes the beam geometry; packets whose
    product byte disagrees are still decoded and counted in ``stats['product_mismatch']``.
    Malformed packets (bad block flag or azimuth, unknown mode byte) raise :class:`FrameError`
    when ``strict``, else they are skipped and counted (``bad_flag``, ``bad_mode``).
    ``time_s`` is relative to ``reference_stamp_us`` (default: the first packet's timestamp),
    across a top-of-hour wrap.
    """
    packets = as_packet_array(payloads)
    tables = _tables(model)
    rec = packet_view(packets)
    if rec.size == 0:
        return np.empty(0, dtype=POINT_DTYPE)
    ok = valid_packets(rec)
    n_bad = int(rec.size - np.count_nonzero(ok))
    if n_bad:
        if strict:
            first = int(np.flatnonzero(~ok)[0])
            raise FrameError(f"packet {first}: bad block flag or azimuth ({n_bad} bad packets)")
        _bump(stats, "bad_flag", n_bad)
    forced = _mode_code(return_mode)
    modes = rec["return_mode"]
    if forced is None:
        known = known_modes(modes)
        n_unknown = int(np.count_nonzero(ok & ~known))
        if n_unknown:
            if strict:
                raise FrameError(f"{n_unknown} packets with an unknown return mode byte")
            _bump(stats, "bad_mode", n_unknown)
            ok &= known
    product = PRODUCT_IDS[model]
    _bump(stats, "product_mismatch", int(np.count_nonzero(ok & (rec["product_id"] != product))))
    if not ok.all():
        rec = rec[ok]
        if rec.size == 0:
            return np.empty(0, dtype=POINT_DTYPE)
    ref = int(rec["stamp_us"][0]) if reference_stamp_us is None else int(reference_stamp_us)
    if forced is not None:
        return _decode_uniform(rec, forced, tables, ref)
    rmodes = rec["return_mode"]
    first_mode = int(rmodes[0])
    if np.all(rmodes == first_mode):
        return _decode_uniform(rec, first_mode, tables, ref)
    # Mixed modes in one batch (a mode change on the device): decode each group.
    parts = [_decode_uniform(rec[rmodes == m], int(m), tables, ref) for m in np.unique(rmodes)]
    out = concat_points(parts)
    return out[np.argsort(out["time_s"], kind="stable")]


class _Workspace(threading.local):
    """Reusable scratch arrays (grown on demand, per thread).

    Fresh large temporaries cost a page fault per 4 KiB on every call; reusing them keeps the
    decoder memory-bound instead of fault-bound. Only the returned point array is new.
    """

    def __init__(self) -> None:
        self.bufs: dict[str, np.ndarray] = {}

    def get(self, name: str, size: int, dtype: type | np.dtype) -> np.ndarray:
        buf = self.bufs.get(name)
        if buf is None or buf.size < size or buf.dtype != np.dtype(dtype):
            buf = self.bufs[name] = np.empty(max(size, 1024), dtype=dtype)
        return buf[:size]


_WS = _Workspace()
_CHUNK = 16384  # points per inner pass: 512 KiB of output rows stay in cache


def _decode_uniform(rec: np.ndarray, mode: int, t: _Tables, ref_us: int) -> np.ndarray:
    n = rec.size
    grid = n * SLOTS_PER_PACKET
    ws = _WS
    dual = mode == ReturnMode.DUAL
    blocks = rec["blocks"]
    # contiguous copy of the distances (one pass over the payload bytes)
    dist = ws.get("dist", grid, np.uint16)
    dist.reshape(n, BLOCKS_PER_PACKET, SLOTS_PER_BLOCK)[...] = blocks["returns"]["distance"]
    keep = np.not_equal(dist, 0, out=ws.get("keep", grid, np.bool_))
    if dual:
        d3 = dist.reshape(n, 6, 2, SLOTS_PER_BLOCK)
        same = d3[:, :, 1, :] == d3[:, :, 0, :]  # strongest == last: one return, keep once
        keep.reshape(n, 6, 2, SLOTS_PER_BLOCK)[:, :, 1, :] &= ~same
    idx = np.flatnonzero(keep)
    m = idx.size
    out = np.empty(m, dtype=POINT_DTYPE)
    if m == 0:
        return out
    # full-grid quantities by broadcasting (contiguous, cheap), gathered per point below
    az_cd = blocks["azimuth"]
    step = block_azimuth_steps(az_cd, dual).astype(np.float32)
    az_grid = ws.get("azg", grid, np.float32).reshape(n, BLOCKS_PER_PACKET, SLOTS_PER_BLOCK)
    np.multiply(step[:, :, None], t.fraction_grid, out=az_grid)
    az_grid += az_cd[:, :, None]
    az_grid = az_grid.reshape(-1)
    stamps = rec["stamp_us"].astype(np.int64) - ref_us
    stamps = np.mod(stamps + HOUR_US // 2, HOUR_US) - HOUR_US // 2  # nearest across the hour
    t_grid = ws.get("tg", grid, np.float64).reshape(n, SLOTS_PER_PACKET)
    np.add((stamps.astype(np.float64) * 1e-6)[:, None], t.time[dual][None, :], out=t_grid)
    t_grid = t_grid.reshape(-1)
    refl = ws.get("refl", grid, np.uint8)
    refl.reshape(n, BLOCKS_PER_PACKET, SLOTS_PER_BLOCK)[...] = blocks["returns"]["reflectivity"]
    both_grid = None
    if dual:
        both_grid = same.reshape(n, 6, 1, SLOTS_PER_BLOCK).repeat(2, axis=2).reshape(-1)
    packed_table = t.packed[mode]
    # per point, in chunks that keep the output rows in cache while all fields are written
    for c0 in range(0, m, _CHUNK):
        c1 = min(c0 + _CHUNK, m)
        k = c1 - c0
        i = idx[c0:c1]
        o = out[c0:c1]
        slot = np.remainder(i, SLOTS_PER_PACKET, out=ws.get("slot", k, np.intp))
        f1 = ws.get("f1", k, np.float32)
        f2 = ws.get("f2", k, np.float32)
        f3 = ws.get("f3", k, np.float32)
        d_m = np.multiply(dist[i], np.float32(DISTANCE_UNIT_M), out=ws.get("d", k, np.float32))
        o["distance_m"] = d_m
        az = az_grid.take(i, out=ws.get("az", k, np.float32))
        az[az >= np.float32(36000.0)] -= np.float32(36000.0)
        az *= np.float32(0.01)
        o["azimuth_deg"] = az
        rad = np.multiply(az, np.float32(np.pi / 180.0), out=f1)
        xy = np.multiply(d_m, t.cos_w.take(slot, out=f2), out=f2)
        o["x"] = np.multiply(xy, np.cos(rad, out=f3), out=f3)
        np.sin(rad, out=f3)
        np.negative(f3, out=f3)
        o["y"] = np.multiply(xy, f3, out=f3)
        np.multiply(d_m, t.sin_w.take(slot, out=f1), out=f1)
        o["z"] = np.add(f1, t.offset.take(slot, out=f2), out=f1)
        o["time_s"] = t_grid.take(i, out=ws.get("t", k, np.float64))
        # intensity, ring, return_type, channel: one packed little-endian uint32 per point
        packed = packed_table.take(slot, out=ws.get("p", k, np.uint32))
        packed |= refl[i]
        if both_grid is not None:
            both = np.flatnonzero(both_grid[i])
            packed[both] = (packed[both] & ~np.uint32(0xFF << 16)) | np.uint32(RETURN_BOTH << 16)
        o.view(np.uint32).reshape(k, 8)[:, 5] = packed
    return out


def encode_packets(
    azimuth_deg: np.ndarray,
    distance_m: np.ndarray,
    intensity: np.ndarray,
    stamp_us: np.ndarray,
    return_mode: ReturnMode | int = ReturnMode.STRONGEST,
    *,
    model: str = "VLP16",
    product_id: int | None = None,
) -> bytes:
    """Build data packets (the decoder's inverse), concatenated.

    ``azimuth_deg``: (n, 12) block azimuths; ``distance_m``, ``intensity``: (n, 12, 32) per
    slot (distance 0, NaN, negative or beyond 131 m = no return); ``stamp_us``: (n,)
    microseconds past the hour (taken modulo one hour). In dual mode the caller puts the last
    return in even blocks and the strongest in odd blocks, with equal azimuths per pair.
    """
    az = np.asarray(azimuth_deg, dtype=np.float64)
    n = az.shape[0]
    d = np.asarray(distance_m, dtype=np.float64)
    if az.shape != (n, BLOCKS_PER_PACKET) or d.shape != (n, BLOCKS_PER_PACKET, SLOTS_PER_BLOCK):
        raise ValueError("azimuth_deg must be (n, 12) and distance_m (n, 12, 32)")
    out = np.zeros(n, dtype=PACKET_DTYPE)
    blocks = out["blocks"]
    blocks["flag"] = BLOCK_FLAG
    blocks["azimuth"] = np.mod(np.rint(az * 100.0), 36000).astype(np.uint16)
    units = np.rint(np.nan_to_num(d, nan=0.0) / DISTANCE_UNIT_M)
    units = np.where((units > 0) & (units <= 65535), units, 0)
    blocks["returns"]["distance"] = units.astype(np.uint16)
    blocks["returns"]["reflectivity"] = np.clip(np.asarray(intensity), 0, 255).astype(np.uint8)
    out["stamp_us"] = np.mod(np.asarray(stamp_us, dtype=np.int64), HOUR_US).astype(np.uint32)
    out["return_mode"] = int(ReturnMode(int(return_mode)))
    out["product_id"] = PRODUCT_IDS[model] if product_id is None else int(product_id)
    return out.tobytes()


# ---------------------------------------------------------------- position packet (port 8308)


class PpsState(IntEnum):
    ABSENT = 0
    SYNCHRONIZING = 1
    LOCKED = 2
    ERROR = 3


@dataclass(frozen=True, slots=True)
class PositionPacket:
    stamp_us: int  # microseconds past the top of the hour
    pps: PpsState | int
    nmea: str  # the $GPRMC sentence without padding and line end ('' when empty)


_POS_STAMP = 0xC6
_POS_PPS = 0xCA
_POS_NMEA = 0xCE
_NMEA_LEN = 128


def decode_position_packet(payload: bytes | bytearray | memoryview) -> PositionPacket:
    """Timestamp, PPS state and NMEA sentence of a 512-byte position packet."""
    b = bytes(payload)
    if len(b) != POSITION_PACKET_SIZE:
        raise FrameError(f"position packet must be {POSITION_PACKET_SIZE} bytes (got {len(b)})")
    stamp = int.from_bytes(b[_POS_STAMP : _POS_STAMP + 4], "little")
    pps_raw = b[_POS_PPS]
    pps: PpsState | int = PpsState(pps_raw) if pps_raw <= 3 else int(pps_raw)
    text = b[_POS_NMEA : _POS_NMEA + _NMEA_LEN].split(b"\x00", 1)[0]
    nmea = text.decode("ascii", errors="replace").strip()
    return PositionPacket(stamp, pps, nmea)


def encode_position_packet(stamp_us: int, pps: int, nmea: str) -> bytes:
    """A 512-byte position packet (for the simulator)."""
    b = bytearray(POSITION_PACKET_SIZE)
    b[_POS_STAMP : _POS_STAMP + 4] = (int(stamp_us) % HOUR_US).to_bytes(4, "little")
    b[_POS_PPS] = int(pps) & 0xFF
    text = nmea.encode("ascii")
    if not text.endswith(b"\r\n"):
        text += b"\r\n"
    if len(text) > _NMEA_LEN:
        raise ValueError("NMEA sentence longer than 128 bytes")
    b[_POS_NMEA : _POS_NMEA + len(text)] = text
    return bytes(b)
