"""The pure CANopen codec: byte-exact frames (CiA 301 / 402) and typed errors."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers import canopen_codec as co


def hexf(frame: co.CanFrame) -> str:
    return f"{frame.can_id:03X}#{frame.data.hex().upper()}"


def test_cob_ids_and_classify():
    assert co.tpdo_cob_id(1, 1) == 0x181 and co.tpdo_cob_id(4, 127) == 0x4FF
    assert co.rpdo_cob_id(2, 3) == 0x303
    assert co.cob_id(co.HEARTBEAT_BASE, 5) == 0x705
    assert co.classify(0x000) == ("nmt", 0)
    assert co.classify(0x080) == ("sync", 0)
    assert co.classify(0x081) == ("emcy", 1)
    assert co.classify(0x28A) == ("tpdo2", 10)
    assert co.classify(0x50A) == ("rpdo4", 10)
    assert co.classify(0x5FF) == ("sdo_tx", 127)
    assert co.classify(0x601) == ("sdo_rx", 1)
    assert co.classify(0x77F) == ("heartbeat", 127)
    assert co.classify(0x7E5) == ("unknown", 0)  # LSS
    assert co.classify(0x100) == ("unknown", 0)  # TIME
    with pytest.raises(co.FrameError):
        co.cob_id(0x180, 0)
    with pytest.raises(co.FrameError):
        co.CanFrame(0x800, b"")
    with pytest.raises(co.FrameError):
        co.CanFrame(0x100, bytes(9))


def test_nmt_heartbeat_sync():
    assert hexf(co.encode_nmt(co.NmtCommand.START, 1)) == "000#0101"
    assert hexf(co.encode_nmt(co.NmtCommand.PRE_OPERATIONAL)) == "000#8000"
    assert hexf(co.encode_nmt(co.NmtCommand.RESET_COMMUNICATION, 0x7F)) == "000#827F"
    assert co.decode_nmt(bytes.fromhex("0205")) == (co.NmtCommand.STOP, 5)
    for bad in (b"\x01", bytes.fromhex("0301"), bytes.fromhex("0180")):
        with pytest.raises(co.FrameError):
            co.decode_nmt(bad)
    assert hexf(co.encode_heartbeat(2, co.NmtState.BOOTUP)) == "702#00"
    assert hexf(co.encode_heartbeat(2, co.NmtState.PRE_OPERATIONAL)) == "702#7F"
    assert co.decode_heartbeat(b"\x05") == co.NmtState.OPERATIONAL
    assert co.decode_heartbeat(b"\x84") == co.NmtState.STOPPED  # toggle bit ignored
    with pytest.raises(co.FrameError):
        co.decode_heartbeat(b"\x05\x00")
    with pytest.raises(co.FrameError):
        co.decode_heartbeat(b"\x42")
    assert hexf(co.encode_sync()) == "080#"
    assert hexf(co.encode_sync(7)) == "080#07"
    assert co.decode_sync(b"") is None and co.decode_sync(b"\x07") == 7
    with pytest.raises(co.FrameError):
        co.decode_sync(b"\x01\x02")


def test_emcy():
    f = co.encode_emcy(1, co.Emcy(0x2310, 0x03, b"\x02\x00\x00\x00\x00"))
    assert hexf(f) == "081#1023030200000000"
    e = co.decode_emcy(f.data)
    assert e == co.Emcy(0x2310, 0x03, b"\x02\x00\x00\x00\x00") and not e.is_reset
    assert co.decode_emcy(bytes(8)).is_reset
    assert co.emcy_name(0x2310) == "continuous over-current"
    assert co.emcy_name(0x1001) == "generic error"  # falls back to the class
    assert co.emcy_name(0x2399) == "unknown error"
    assert co.emcy_name(0x8130) == "life guard or heartbeat error"
    with pytest.raises(co.FrameError):
        co.decode_emcy(b"\x10\x23")


def test_sdo_client_frames_byte_exact():
    assert hexf(co.encode_sdo_upload_request(1, 0x6041, 0)) == "601#4041600000000000"
    assert hexf(co.encode_sdo_download_request(1, 0x6040, 0, b"\x0f\x00")) == "601#2B4060000F000000"
    assert hexf(co.encode_sdo_download_request(2, 0x6060, 0, b"\x03")) == "602#2F60600003000000"
    assert hexf(co.encode_sdo_download_request(1, 0x1017, 0, b"\x64\x00")) == "601#2B17100064000000"
    assert (
        hexf(co.encode_sdo_download_request(1, 0x1016, 1, (0x7F0012C).to_bytes(4, "little")))
        == "601#23161001" + "2C01F007"
    )
    with pytest.raises(co.FrameError):
        co.encode_sdo_download_request(1, 0x1000, 0, b"")
    with pytest.raises(co.FrameError):
        co.encode_sdo_download_request(1, 0x1000, 0, bytes(5))


def test_sdo_server_frames_byte_exact():
    assert hexf(co.encode_sdo_upload_response(1, 0x6041, 0, b"\x37\x02")) == "581#4B41600037020000"
    assert hexf(co.encode_sdo_upload_response(1, 0x1000, 0, bytes.fromhex("92010200"))) == (
        "581#4300100092010200"
    )
    assert hexf(co.encode_sdo_download_response(1, 0x6040, 0)) == "581#6040600000000000"
    assert hexf(co.encode_sdo_abort(1, 0x2FFF, 0, 0x06020000)) == "581#80FF2F0000000206"


def test_sdo_decode_both_directions():
    r = co.decode_sdo_request(
        co.encode_sdo_download_request(1, 0x60FF, 2, b"\xff\xff\xff\xff").data
    )
    assert r == co.SdoMessage(co.SdoKind.DOWNLOAD, 0x60FF, 2, b"\xff\xff\xff\xff")
    assert co.decode_sdo_request(bytes.fromhex("4041600000000000")).kind == co.SdoKind.UPLOAD
    resp = co.decode_sdo_response(bytes.fromhex("4B41600037020000"))
    assert resp == co.SdoMessage(co.SdoKind.UPLOAD, 0x6041, 0, b"\x37\x02")
    assert co.decode_sdo_response(bytes.fromhex("4200100092010200")).data == bytes.fromhex(
        "92010200"
    )  # expedited, size not indicated: 4 bytes
    a = co.decode_sdo_response(bytes.fromhex("80FF2F0000000206"))
    assert a.kind == co.SdoKind.ABORT and a.abort_code == 0x06020000
    assert co.decode_sdo_response(bytes.fromhex("6040600000000000")).kind == co.SdoKind.DOWNLOAD
    with pytest.raises(co.FrameError, match="segmented"):
        co.decode_sdo_response(bytes.fromhex("4108100004000000"))  # segmented upload init
    with pytest.raises(co.FrameError):
        co.decode_sdo_response(b"\x4b\x41")
    with pytest.raises(co.FrameError):
        co.decode_sdo_request(bytes.fromhex("E000000000000000"))


def test_sdo_errors_name_node_object_and_code():
    e = co.SdoAbortError(2, 0x6040, 0, 0x06010002)
    assert (
        str(e)
        == "node 2 object 0x6040:00: SDO abort 0x06010002 (attempt to write a read only object)"
    )
    assert (e.node_id, e.index, e.subindex, e.code) == (2, 0x6040, 0, 0x06010002)
    assert co.abort_name(0x12345678) == "unknown abort code"
    assert isinstance(co.SdoTimeoutError(1, 0x1000, 0, "x"), co.SdoError)


@given(
    index=st.integers(0, 0xFFFF),
    sub=st.integers(0, 0xFF),
    data=st.binary(min_size=1, max_size=4),
    node=st.integers(1, 127),
)
def test_sdo_expedited_roundtrip(index, sub, data, node):
    req = co.decode_sdo_request(co.encode_sdo_download_request(node, index, sub, data).data)
    assert (req.kind, req.index, req.subindex, req.data) == (co.SdoKind.DOWNLOAD, index, sub, data)
    resp = co.decode_sdo_response(co.encode_sdo_upload_response(node, index, sub, data).data)
    assert (resp.kind, resp.index, resp.subindex, resp.data) == (
        co.SdoKind.UPLOAD,
        index,
        sub,
        data,
    )


def test_pdo_pack_unpack():
    m = (
        co.PdoEntry(0x6041, 0, 16),
        co.PdoEntry(0x606C, 1, 32, signed=True),
        co.PdoEntry(0x6061, 0, 8, signed=True),
    )
    data = co.pack_pdo(m, (0x0237, -1234, 3))
    assert data.hex() == "37022efbffff03"
    assert co.unpack_pdo(m, data) == (0x0237, -1234, 3)
    assert co.PdoEntry(0x6041, 0, 16).mapping_value == 0x60410010
    assert co.PdoEntry.from_mapping_value(0x606C0220) == co.PdoEntry(0x606C, 2, 32)
    with pytest.raises(co.FrameError):
        co.unpack_pdo(m, data[:-1])
    with pytest.raises(co.FrameError):
        co.pack_pdo(m, (1, 2))
    with pytest.raises(co.FrameError):
        co.pack_pdo((co.PdoEntry(0x6041, 0, 16),), (70000,))
    with pytest.raises(co.FrameError):
        co.pdo_length([co.PdoEntry(0x6064, s, 32) for s in range(3)])  # 96 bits


@given(
    st.lists(st.tuples(st.sampled_from((8, 16, 32)), st.booleans()), min_size=1, max_size=4),
    st.data(),
)
def test_pdo_roundtrip(layout, data):
    m = tuple(co.PdoEntry(0x2000, i, bits, signed) for i, (bits, signed) in enumerate(layout))
    if sum(bits for bits, _ in layout) > 64:
        return
    values = []
    for bits, signed in layout:
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
        values.append(data.draw(st.integers(lo, hi)))
    assert co.unpack_pdo(m, co.pack_pdo(m, values)) == tuple(values)


@pytest.mark.parametrize(
    ("statusword", "state"),
    [
        (0x0000, co.Cia402State.NOT_READY_TO_SWITCH_ON),
        (0x0250, co.Cia402State.SWITCH_ON_DISABLED),
        (0x0231, co.Cia402State.READY_TO_SWITCH_ON),
        (0x0233, co.Cia402State.SWITCHED_ON),
        (0x0237, co.Cia402State.OPERATION_ENABLED),
        (0x1637, co.Cia402State.OPERATION_ENABLED),  # target reached etc. do not matter
        (0x0217, co.Cia402State.QUICK_STOP_ACTIVE),
        (0x021F, co.Cia402State.FAULT_REACTION_ACTIVE),
        (0x0218, co.Cia402State.FAULT),
        (0x0238, co.Cia402State.FAULT),
    ],
)
def test_cia402_statusword(statusword, state):
    assert co.cia402_state(statusword) == state
    assert co.statusword_has_fault(statusword) == (
        state in (co.Cia402State.FAULT, co.Cia402State.FAULT_REACTION_ACTIVE)
    )


def test_status_bits_of_each_state_decode_to_it():
    for state, bits in co.STATUS_BITS.items():
        assert co.cia402_state(bits) == state
