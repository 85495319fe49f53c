"""The SDO client's transfers: one expedited upload or download, request to answer (pure).

A :class:`SdoTransfer` knows the request frame to send, the COB-ID its answer comes on and
which answer ends it; waiting for that answer on a bus is :mod:`drivers.cia402.link`'s job.
An answer about another object (a stale answer to an earlier request, e.g. a boot probe) does
not end it; an abort, an answer of the wrong kind or bytes that do not decode are errors that
name the node and the object (:class:`drivers.canopen_codec.SdoError` and its subclasses).
"""

from __future__ import annotations

from drivers import canopen_codec as co


class SdoTransfer:
    """One expedited transfer of ``index:subindex`` with node ``node_id``'s SDO server."""

    __slots__ = ("node_id", "index", "subindex", "kind", "request", "response_id")

    def __init__(
        self, node_id: int, index: int, subindex: int, kind: co.SdoKind, request: co.CanFrame
    ) -> None:
        self.node_id = node_id
        self.index = index
        self.subindex = subindex
        self.kind = kind
        self.request = request
        self.response_id = co.cob_id(co.SDO_TX_BASE, node_id)

    @classmethod
    def upload(cls, node_id: int, index: int, subindex: int = 0) -> SdoTransfer:
        """Read ``index:subindex``."""
        request = co.encode_sdo_upload_request(node_id, index, subindex)
        return cls(node_id, index, subindex, co.SdoKind.UPLOAD, request)

    @classmethod
    def download(
        cls, node_id: int, index: int, subindex: int, value: int, size: int, signed: bool = False
    ) -> SdoTransfer:
        """Write ``value`` as ``size`` bytes into ``index:subindex``."""
        data = co.encode_value(value, size, signed)
        request = co.encode_sdo_download_request(node_id, index, subindex, data)
        return cls(node_id, index, subindex, co.SdoKind.DOWNLOAD, request)

    def answer(self, data: bytes) -> co.SdoMessage | None:
        """Decode a frame of the server (on :attr:`response_id`): the answer to this transfer,
        or None for an answer about another object. SdoError for bytes that do not decode."""
        try:
            resp = co.decode_sdo_response(data)
        except co.FrameError as exc:
            raise self.error(f"bad SDO response: {exc}") from exc
        if (resp.index, resp.subindex) != (self.index, self.subindex):
            return None
        return resp

    def result(self, resp: co.SdoMessage) -> co.SdoMessage:
        """The answer if it completes the transfer; SdoAbortError for an abort, SdoError for
        an answer of the other kind."""
        if resp.kind == co.SdoKind.ABORT:
            raise co.SdoAbortError(self.node_id, self.index, self.subindex, resp.abort_code)
        if resp.kind != self.kind:
            raise self.error(f"unexpected {resp.kind.name} response")
        return resp

    def value(self, resp: co.SdoMessage, signed: bool = False) -> int:
        """The value an upload answer carries."""
        return co.decode_value(self.result(resp).data, signed)

    def timeout(self, timeout_s: float) -> co.SdoTimeoutError:
        return co.SdoTimeoutError(
            self.node_id,
            self.index,
            self.subindex,
            f"no SDO response within {timeout_s * 1000:.0f} ms",
        )

    def error(self, text: str) -> co.SdoError:
        return co.SdoError(self.node_id, self.index, self.subindex, text)
