"""``mower-ctl record export``: a recording's raw streams in the formats other tools read.

- ``pcap``: the LiDAR's UDP datagrams as libpcap (Ethernet, IPv4, UDP; microseconds), from
  the recorded source to the receiver's bound address: Wireshark, VeloView, tcpreplay.
- ``candump``: every CAN frame both ways as a can-utils ``candump -l`` log
  (``(seconds.micros) can0 1A3#0102``): canplayer plays it, log2asc converts it.
- ``nmea``: the GNSS receiver's sentences as read, one a line, each time the loop read a new
  batch preceded by a ``# t_s ...`` comment line (gpsfake skips comments).

Times are the recording's log times (Unix time: the loop clock plus the file's base).
"""

from __future__ import annotations

import struct
from pathlib import Path

import yaml

from mower_ctl.recording.reading import Recovered, run_metadata, scan
from mower_ctl.recording.schemas import RAW_TOPICS, TICK_TOPIC, CanFrame, RawBytes

_PCAP_HEADER = struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1)
_ETH = b"\x00" * 6 + b"\x60\x76\x88\x00\x00\x00" + b"\x08\x00"  # Velodyne's OUI as source


def _ipv4(host: str) -> bytes:
    return bytes(int(x) for x in host.split("."))


def _ip_checksum(header: bytes) -> int:
    s = sum(struct.unpack(f"!{len(header) // 2}H", header))
    while s >> 16:
        s = (s & 0xFFFF) + (s >> 16)
    return ~s & 0xFFFF


def udp_frame(src: str, sport: int, dst: str, dport: int, payload: bytes, ident: int) -> bytes:
    udp = struct.pack("!HHHH", sport, dport, 8 + len(payload), 0) + payload
    ip = struct.pack(
        "!BBHHHBBH4s4s",
        0x45,
        0,
        20 + len(udp),
        ident & 0xFFFF,
        0x4000,
        64,
        17,
        0,
        _ipv4(src),
        _ipv4(dst),
    )
    ip = ip[:10] + struct.pack("!H", _ip_checksum(ip)) + ip[12:]
    return _ETH + ip + udp


def candump_line(t_ns: int, channel: str, m) -> str:
    if m.error:
        can_id = f"{m.id | 0x20000000:08X}"
    else:
        can_id = f"{m.id:08X}" if m.extended else f"{m.id:03X}"
    body = "R" if m.remote else m.data.hex().upper()
    return f"({t_ns // 1_000_000_000}.{(t_ns // 1000) % 1_000_000:06d}) {channel} {can_id}#{body}\n"


def _write_sorted(out, lines: list[tuple[int, str]]) -> None:
    lines.sort(key=lambda x: x[0])  # stable: the same time keeps the file's order
    out.writelines(line for _t, line in lines)
    lines.clear()


def export(path: str | Path, outs: dict[str, str], *, can_channel: str = "can0") -> dict[str, int]:
    """Write each of ``outs`` (kind -> file: pcap, candump, nmea); returns records written."""
    rec = Recovered(str(path))
    files = {
        k: open(v, "wb" if k == "pcap" else "w", encoding=None if k == "pcap" else "ascii")
        for k, v in outs.items()
    }  # noqa: SIM115
    counts = dict.fromkeys(outs, 0)
    dst: tuple[str, int] | None = None
    nmea_rest = b""
    can_lines: list[tuple[int, str]] = []  # a tick's frames, received and sent, in time order
    try:
        if "pcap" in files:
            files["pcap"].write(_PCAP_HEADER)
        for item in scan(path, rec):
            if item.topic == RAW_TOPICS["lidar"] and "pcap" in files:
                if dst is None:
                    lidar = yaml.safe_load(run_metadata(rec)["lidar_yaml"])
                    dst = (lidar["bind_address"], lidar["bind_port"] or 2368)
                m = RawBytes.FromString(item.data)
                frame = udp_frame(m.host, m.port, dst[0], dst[1], m.data, counts["pcap"])
                t = item.log_time_ns
                files["pcap"].write(
                    struct.pack(
                        "<IIII", t // 1_000_000_000, (t // 1000) % 1_000_000, len(frame), len(frame)
                    )
                    + frame
                )
                counts["pcap"] += 1
            elif item.topic in (RAW_TOPICS["can_rx"], RAW_TOPICS["can_tx"]) and "candump" in files:
                m = CanFrame.FromString(item.data)
                can_lines.append((item.log_time_ns, candump_line(item.log_time_ns, can_channel, m)))
                counts["candump"] += 1
            elif item.topic == TICK_TOPIC and can_lines:
                _write_sorted(files["candump"], can_lines)
            elif item.topic == RAW_TOPICS["gnss_rx"] and "nmea" in files:
                m = RawBytes.FromString(item.data)
                *lines, nmea_rest = (nmea_rest + m.data).split(b"\n")
                sentences = [ln.strip() for ln in lines if ln.strip().startswith(b"$")]
                if sentences:
                    out = files["nmea"]
                    out.write(f"# t_s {item.log_time_ns / 1e9:.6f}\n")
                    for s in sentences:
                        out.write(s.decode("ascii", "replace") + "\n")
                    counts["nmea"] += len(sentences)
        if can_lines:
            _write_sorted(files["candump"], can_lines)
    finally:
        for f in files.values():
            f.close()
    return counts
