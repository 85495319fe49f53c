"""PDO maps, their parameter objects and the CiA 301 procedure that installs a map (pure).

The maps the drive set writes in PRE-OPERATIONAL, one entry per channel of the profile
(``subindices``: 0 for a single-motor drive, 1 and 2 for a two-motor ZLAC8015D):

- RPDO1 controlword (0x6040), RPDO2 target velocity (0x60FF) per channel;
- TPDO1 statusword (0x6041), TPDO2 velocity actual (0x606C) per channel, TPDO3 position
  actual (0x6064) per channel; event-driven (transmission type 255) on the event timer.

PDO ``n`` (1..4) has its communication parameters at 0x1400 + n - 1 (receive) or
0x1800 + n - 1 (transmit) and its mapping at 0x1600 + n - 1 or 0x1A00 + n - 1; both ends
(the drive set and the emulated drives) find them with :func:`comm_index`, :func:`map_index`
and :func:`parameter_of`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from drivers import canopen_codec as co

PDO_NUMBERS = (1, 2, 3, 4)
RPDO_CONTROL, RPDO_TARGETS = 1, 2
TPDO_STATUS, TPDO_VELOCITY, TPDO_POSITION = 1, 2, 3
TRANSMISSION_EVENT = 255  # event-driven (manufacturer specific): the event timer sends it
FEEDBACK_OBJECTS = (co.OD_VELOCITY_ACTUAL, co.OD_POSITION_ACTUAL)


def rpdo_maps(subindices: Sequence[int]) -> dict[int, co.PdoMap]:
    """The receive maps by PDO number: the controlword, the target velocity of each channel."""
    return {
        RPDO_CONTROL: (co.PdoEntry(co.OD_CONTROLWORD, 0, 16),),
        RPDO_TARGETS: tuple(co.PdoEntry(co.OD_TARGET_VELOCITY, s, 32, True) for s in subindices),
    }


def tpdo_maps(subindices: Sequence[int]) -> dict[int, co.PdoMap]:
    """The transmit maps by PDO number: statusword, velocity and position of each channel."""
    return {
        TPDO_STATUS: (co.PdoEntry(co.OD_STATUSWORD, 0, 16),),
        TPDO_VELOCITY: tuple(co.PdoEntry(co.OD_VELOCITY_ACTUAL, s, 32, True) for s in subindices),
        TPDO_POSITION: tuple(co.PdoEntry(co.OD_POSITION_ACTUAL, s, 32, True) for s in subindices),
    }


def comm_index(rx: bool, number: int) -> int:
    """Object index of the communication parameters of RPDO/TPDO ``number`` (1..4)."""
    return (co.OD_RPDO_COMM if rx else co.OD_TPDO_COMM) + _offset(number)


def map_index(rx: bool, number: int) -> int:
    """Object index of the mapping parameters of RPDO/TPDO ``number`` (1..4)."""
    return (co.OD_RPDO_MAP if rx else co.OD_TPDO_MAP) + _offset(number)


def _offset(number: int) -> int:
    if number not in PDO_NUMBERS:
        raise ValueError(f"PDO number must be 1..4 (got {number})")
    return number - 1


def parameter_of(index: int) -> tuple[str, bool, int] | None:
    """``(kind, rx, number)`` of a PDO parameter object (kind ``comm`` or ``map``), or None."""
    for kind, rx, base in (
        ("comm", True, co.OD_RPDO_COMM),
        ("comm", False, co.OD_TPDO_COMM),
        ("map", True, co.OD_RPDO_MAP),
        ("map", False, co.OD_TPDO_MAP),
    ):
        if base <= index < base + len(PDO_NUMBERS):
            return kind, rx, index - base + 1
    return None


def valid_transmission_type(ttype: int) -> bool:
    """0..240 (synchronous) and 254/255 (event-driven); 241..253 are reserved."""
    return ttype <= 240 or ttype >= 254


@dataclass(frozen=True, slots=True)
class SdoWrite:
    """One expedited SDO download the client makes: ``size`` bytes into ``index:subindex``."""

    index: int
    subindex: int
    value: int
    size: int
    signed: bool = False


def mapping_writes(
    node_id: int,
    *,
    rx: bool,
    number: int,
    pdo_map: co.PdoMap | None,
    event_timer_ms: int,
) -> list[SdoWrite]:
    """The CiA 301 procedure that installs ``pdo_map`` (None or empty: leaves the PDO off).

    Disable the PDO (COB-ID bit 31), empty the map, write each entry, the entry count, the
    transmission type, the event timer (transmit PDOs), then enable it on its default COB-ID.
    """
    comm, mapping = comm_index(rx, number), map_index(rx, number)
    cob = co.rpdo_cob_id(number, node_id) if rx else co.tpdo_cob_id(number, node_id)
    out = [SdoWrite(comm, 1, cob | co.PDO_COB_INVALID, 4)]
    if not pdo_map:
        return out
    out.append(SdoWrite(mapping, 0, 0, 1))
    out += [SdoWrite(mapping, s, e.mapping_value, 4) for s, e in enumerate(pdo_map, start=1)]
    out.append(SdoWrite(mapping, 0, len(pdo_map), 1))
    out.append(SdoWrite(comm, 2, TRANSMISSION_EVENT, 1))
    if not rx:
        out.append(SdoWrite(comm, 5, event_timer_ms, 2))
    out.append(SdoWrite(comm, 1, cob, 4))
    return out
