"""One expedited SDO transfer of the client: request bytes, the answer that ends it, errors."""

from __future__ import annotations

import pytest

from drivers import canopen_codec as co
from drivers.cia402.sdo import SdoTransfer


def test_upload_request_and_answer():
    t = SdoTransfer.upload(2, co.OD_STATUSWORD)
    assert t.request == co.CanFrame(0x602, bytes([0x40, 0x41, 0x60, 0x00, 0, 0, 0, 0]))
    assert t.response_id == 0x582
    answer = co.encode_sdo_upload_response(2, 0x6041, 0, (0x0237).to_bytes(2, "little"))
    resp = t.answer(answer.data)
    assert resp is not None and t.value(resp) == 0x0237


def test_a_stale_answer_does_not_end_the_transfer():
    t = SdoTransfer.upload(2, co.OD_STATUSWORD)
    stale = co.encode_sdo_upload_response(2, co.OD_DEVICE_TYPE, 0, bytes(4))
    assert t.answer(stale.data) is None


def test_download_of_a_signed_value():
    t = SdoTransfer.download(1, co.OD_TARGET_VELOCITY, 2, -1234, 4, signed=True)
    assert t.request.can_id == 0x601
    assert t.request.data == bytes([0x23, 0xFF, 0x60, 0x02]) + (-1234).to_bytes(
        4, "little", signed=True
    )
    ack = co.encode_sdo_download_response(1, co.OD_TARGET_VELOCITY, 2)
    assert t.result(t.answer(ack.data)).kind == co.SdoKind.DOWNLOAD
    with pytest.raises(co.FrameError, match="does not fit 1 bytes"):
        SdoTransfer.download(1, co.OD_MODES, 0, 300, 1, signed=True)


def test_errors_name_the_node_and_the_object():
    t = SdoTransfer.upload(2, co.OD_STATUSWORD)
    abort = co.encode_sdo_abort(2, 0x6041, 0, co.ABORT_NO_OBJECT)
    with pytest.raises(co.SdoAbortError) as exc:
        t.result(t.answer(abort.data))
    assert exc.value.code == 0x06020000 and exc.value.node_id == 2
    assert str(exc.value) == (
        "node 2 object 0x6041:00: SDO abort 0x06020000 "
        "(object does not exist in the object dictionary)"
    )
    wrong = co.encode_sdo_download_response(2, 0x6041, 0)
    with pytest.raises(co.SdoError, match="0x6041:00: unexpected DOWNLOAD response"):
        t.value(t.answer(wrong.data))
    with pytest.raises(co.SdoError, match="0x6041:00: bad SDO response: SDO frame must have 8"):
        t.answer(bytes(7))
    assert str(t.timeout(0.05)) == "node 2 object 0x6041:00: no SDO response within 50 ms"
    assert isinstance(t.timeout(0.05), co.SdoTimeoutError)
