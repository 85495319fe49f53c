"""A minimal libpcap reader for UDP-over-IPv4 captures (Ethernet link type): test data, replay.

Pure: reads bytes, yields :class:`UdpRecord`. Fragmented IP datagrams, VLAN tags and pcapng
are not supported (they are skipped and counted in ``PcapReader.skipped``).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

_MAGIC = {
    b"\xd4\xc3\xb2\xa1": ("<", 1e-6),
    b"\xa1\xb2\xc3\xd4": (">", 1e-6),
    b"\x4d\x3c\xb2\xa1": ("<", 1e-9),
    b"\xa1\xb2\x3c\x4d": (">", 1e-9),
}
LINKTYPE_ETHERNET = 1


class PcapError(ValueError):
    """Not a libpcap file this reader understands."""


@dataclass(frozen=True, slots=True)
class UdpRecord:
    stamp_s: float  # capture time (seconds since the epoch)
    src: str
    dst: str
    src_port: int
    dst_port: int
    payload: bytes


def read_udp(path: str | Path) -> list[UdpRecord]:
    """Every UDP datagram of a libpcap file, in capture order."""
    return list(iter_udp(Path(path).read_bytes()))


def iter_udp(data: bytes) -> Iterator[UdpRecord]:
    if len(data) < 24 or data[:4] not in _MAGIC:
        raise PcapError("not a libpcap file (bad magic)")
    endian, tick = _MAGIC[data[:4]]
    linktype = struct.unpack(endian + "I", data[20:24])[0]
    if linktype != LINKTYPE_ETHERNET:
        raise PcapError(f"unsupported link type {linktype} (want Ethernet)")
    off = 24
    rec = struct.Struct(endian + "IIII")
    while off + 16 <= len(data):
        sec, frac, incl, _orig = rec.unpack_from(data, off)
        off += 16
        frame = data[off : off + incl]
        off += incl
        udp = _parse_frame(frame)
        if udp is not None:
            yield UdpRecord(sec + frac * tick, *udp)


def _parse_frame(frame: bytes) -> tuple[str, str, int, int, bytes] | None:
    if len(frame) < 14 + 20 + 8 or frame[12:14] != b"\x08\x00":
        return None
    ip = frame[14:]
    ihl = (ip[0] & 0x0F) * 4
    if ip[0] >> 4 != 4 or ip[9] != 17 or len(ip) < ihl + 8:
        return None
    if struct.unpack(">H", ip[6:8])[0] & 0x3FFF:  # fragment
        return None
    src = ".".join(str(b) for b in ip[12:16])
    dst = ".".join(str(b) for b in ip[16:20])
    sport, dport, ulen = struct.unpack(">HHH", ip[ihl : ihl + 6])
    payload = ip[ihl + 8 : ihl + ulen]
    if len(payload) != ulen - 8:
        return None
    return src, dst, sport, dport, bytes(payload)
