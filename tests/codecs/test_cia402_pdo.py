"""PDO maps, parameter objects and the CiA 301 mapping procedure, as numbers."""

from __future__ import annotations

import pytest

from drivers import canopen_codec as co
from drivers.cia402 import pdo
from drivers.cia402.pdo import SdoWrite
from drivers.drive_profiles import CIA402, ZLAC8015D


def test_the_maps_of_a_two_motor_drive():
    rx, tx = ZLAC8015D.rpdo_maps(), ZLAC8015D.tpdo_maps()
    values = {n: [e.mapping_value for e in m] for n, m in rx.items()}
    assert values == {1: [0x60400010], 2: [0x60FF0120, 0x60FF0220]}
    values = {n: [e.mapping_value for e in m] for n, m in tx.items()}
    assert values == {1: [0x60410010], 2: [0x606C0120, 0x606C0220], 3: [0x60640120, 0x60640220]}
    assert all(e.signed for n in (2, 3) for e in tx[n]) and not tx[1][0].signed
    assert [co.pdo_length(m) for m in tx.values()] == [2, 8, 8]


def test_the_maps_of_a_single_motor_drive():
    tx = CIA402.tpdo_maps()
    assert [e.mapping_value for e in tx[pdo.TPDO_VELOCITY]] == [0x606C0020]
    assert [e.mapping_value for e in CIA402.rpdo_maps()[pdo.RPDO_TARGETS]] == [0x60FF0020]


def test_parameter_objects():
    assert pdo.comm_index(True, 1) == 0x1400 and pdo.comm_index(False, 4) == 0x1803
    assert pdo.map_index(True, 2) == 0x1601 and pdo.map_index(False, 3) == 0x1A02
    assert pdo.parameter_of(0x1A02) == ("map", False, 3)
    assert pdo.parameter_of(0x1401) == ("comm", True, 2)
    assert pdo.parameter_of(0x1603) == ("map", True, 4)
    assert pdo.parameter_of(0x1804) is None and pdo.parameter_of(0x6040) is None
    with pytest.raises(ValueError, match="PDO number must be 1..4"):
        pdo.comm_index(True, 5)
    assert [t for t in (0, 1, 240, 241, 253, 254, 255) if pdo.valid_transmission_type(t)] == [
        0,
        1,
        240,
        254,
        255,
    ]


def test_mapping_procedure_of_a_transmit_pdo():
    writes = pdo.mapping_writes(
        1, rx=False, number=2, pdo_map=ZLAC8015D.tpdo_maps()[2], event_timer_ms=20
    )
    assert writes == [
        SdoWrite(0x1801, 1, 0x80000281, 4),  # disabled while it changes
        SdoWrite(0x1A01, 0, 0, 1),
        SdoWrite(0x1A01, 1, 0x606C0120, 4),
        SdoWrite(0x1A01, 2, 0x606C0220, 4),
        SdoWrite(0x1A01, 0, 2, 1),
        SdoWrite(0x1801, 2, 255, 1),  # event-driven
        SdoWrite(0x1801, 5, 20, 2),  # on the event timer
        SdoWrite(0x1801, 1, 0x281, 4),
    ]


def test_mapping_procedure_of_a_receive_pdo_and_of_one_left_off():
    writes = pdo.mapping_writes(
        12, rx=True, number=1, pdo_map=CIA402.rpdo_maps()[1], event_timer_ms=20
    )
    assert writes == [
        SdoWrite(0x1400, 1, 0x8000020C, 4),
        SdoWrite(0x1600, 0, 0, 1),
        SdoWrite(0x1600, 1, 0x60400010, 4),
        SdoWrite(0x1600, 0, 1, 1),
        SdoWrite(0x1400, 2, 255, 1),  # no event timer on a receive PDO
        SdoWrite(0x1400, 1, 0x20C, 4),
    ]
    assert pdo.mapping_writes(12, rx=False, number=4, pdo_map=None, event_timer_ms=20) == [
        SdoWrite(0x1803, 1, 0x8000048C, 4)
    ]
