"""Pure CANopen codec (CiA 301 framing, CiA 402 words): bytes <-> values, no bus, no clock.

Covers what the drive set and the drive emulators exchange: NMT commands, SDO expedited
upload/download with abort codes, PDO packing by a mapping, heartbeat/boot-up, EMCY, SYNC,
COB-ID helpers and the CiA 402 controlword/statusword. Frames are :class:`CanFrame`
(``can_id``, ``data``); the transport (python-can) lives in :mod:`drivers.canbus`.

Typed errors: :class:`FrameError` for bytes that do not decode, :class:`SdoAbortError` for an
SDO transfer the server aborted (it names the node, the object and the abort code).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

# ---------------------------------------------------------------- COB-IDs

NMT_ID = 0x000
SYNC_ID = 0x080
EMCY_BASE = 0x080
TPDO_BASE = (0x180, 0x280, 0x380, 0x480)
RPDO_BASE = (0x200, 0x300, 0x400, 0x500)
SDO_TX_BASE = 0x580  # server -> client (response)
SDO_RX_BASE = 0x600  # client -> server (request)
HEARTBEAT_BASE = 0x700

_FUNCTION_KINDS: dict[int, str] = {
    0x080: "emcy",
    0x180: "tpdo1",
    0x200: "rpdo1",
    0x280: "tpdo2",
    0x300: "rpdo2",
    0x380: "tpdo3",
    0x400: "rpdo3",
    0x480: "tpdo4",
    0x500: "rpdo4",
    0x580: "sdo_tx",
    0x600: "sdo_rx",
    0x700: "heartbeat",
}


class FrameError(ValueError):
    """Bytes that are not a valid frame of the expected kind."""


@dataclass(frozen=True, slots=True)
class CanFrame:
    """One classic CAN frame (11-bit identifier, 0..8 data bytes)."""

    can_id: int
    data: bytes

    def __post_init__(self) -> None:
        if not 0 <= self.can_id <= 0x7FF:
            raise FrameError(f"11-bit CAN identifier out of range: 0x{self.can_id:X}")
        if len(self.data) > 8:
            raise FrameError(f"classic CAN carries at most 8 bytes (got {len(self.data)})")


def check_node_id(node_id: int) -> int:
    if not 1 <= node_id <= 127:
        raise FrameError(f"CANopen node id must be 1..127 (got {node_id})")
    return node_id


def cob_id(base: int, node_id: int) -> int:
    """COB-ID of a predefined-connection-set object: ``base + node_id``."""
    return base + check_node_id(node_id)


def tpdo_cob_id(pdo: int, node_id: int) -> int:
    """Default COB-ID of TPDO ``pdo`` (1..4) of a node."""
    return TPDO_BASE[pdo - 1] + check_node_id(node_id)


def rpdo_cob_id(pdo: int, node_id: int) -> int:
    """Default COB-ID of RPDO ``pdo`` (1..4) of a node."""
    return RPDO_BASE[pdo - 1] + check_node_id(node_id)


def classify(can_id: int) -> tuple[str, int]:
    """``(kind, node_id)`` of a frame under the predefined connection set.

    Kinds: ``nmt``, ``sync``, ``emcy``, ``tpdo1..4``, ``rpdo1..4``, ``sdo_tx``, ``sdo_rx``,
    ``heartbeat``, ``unknown`` (node 0 for broadcast objects and unknown identifiers).
    """
    if can_id == NMT_ID:
        return "nmt", 0
    if can_id == SYNC_ID:
        return "sync", 0
    base, node = can_id & 0x780, can_id & 0x7F
    kind = _FUNCTION_KINDS.get(base)
    if kind is None or node == 0:
        return "unknown", 0
    return kind, node


# ---------------------------------------------------------------- NMT and heartbeat


class NmtCommand(IntEnum):
    START = 0x01
    STOP = 0x02
    PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(IntEnum):
    """States as carried by the heartbeat (CiA 301 7.2.8.3.2.2)."""

    BOOTUP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


def encode_nmt(command: NmtCommand, node_id: int = 0) -> CanFrame:
    """NMT node control; ``node_id`` 0 addresses every node."""
    if node_id != 0:
        check_node_id(node_id)
    return CanFrame(NMT_ID, bytes((int(command), node_id)))


def decode_nmt(data: bytes) -> tuple[NmtCommand, int]:
    if len(data) != 2:
        raise FrameError(f"NMT frame must have 2 bytes (got {len(data)})")
    try:
        command = NmtCommand(data[0])
    except ValueError as exc:
        raise FrameError(f"unknown NMT command 0x{data[0]:02X}") from exc
    if data[1] > 127:
        raise FrameError(f"NMT node id out of range: {data[1]}")
    return command, data[1]


def encode_heartbeat(node_id: int, state: NmtState) -> CanFrame:
    """Heartbeat (or boot-up, state BOOTUP) of ``node_id``."""
    return CanFrame(cob_id(HEARTBEAT_BASE, node_id), bytes((int(state),)))


def decode_heartbeat(data: bytes) -> NmtState:
    if len(data) != 1:
        raise FrameError(f"heartbeat must have 1 byte (got {len(data)})")
    try:
        return NmtState(data[0] & 0x7F)
    except ValueError as exc:
        raise FrameError(f"unknown NMT state 0x{data[0]:02X} in heartbeat") from exc


# ---------------------------------------------------------------- SYNC and EMCY


def encode_sync(counter: int | None = None) -> CanFrame:
    if counter is None:
        return CanFrame(SYNC_ID, b"")
    if not 1 <= counter <= 240:
        raise FrameError(f"SYNC counter must be 1..240 (got {counter})")
    return CanFrame(SYNC_ID, bytes((counter,)))


def decode_sync(data: bytes) -> int | None:
    if len(data) == 0:
        return None
    if len(data) == 1:
        return data[0]
    raise FrameError(f"SYNC carries 0 or 1 byte (got {len(data)})")


@dataclass(frozen=True, slots=True)
class Emcy:
    """An emergency message: error code (0 = error reset), error register 0x1001, vendor bytes."""

    error_code: int
    error_register: int
    vendor: bytes = bytes(5)

    @property
    def is_reset(self) -> bool:
        return self.error_code == 0


EMCY_NAMES: dict[int, str] = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x2310: "continuous over-current",
    0x2320: "short circuit at outputs",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x4310: "excess temperature drive",
    0x5530: "EEPROM fault",
    0x7121: "motor blocked",
    0x7305: "incremental sensor 1 fault",
    0x8130: "life guard or heartbeat error",
    0x8611: "following error",
}


def emcy_name(error_code: int) -> str:
    name = EMCY_NAMES.get(error_code)
    if name is None:
        name = EMCY_NAMES.get(error_code & 0xFF00, "unknown error")
    return name


def encode_emcy(node_id: int, emcy: Emcy) -> CanFrame:
    if len(emcy.vendor) != 5:
        raise FrameError("EMCY vendor field has 5 bytes")
    data = struct.pack("<HB", emcy.error_code, emcy.error_register) + emcy.vendor
    return CanFrame(cob_id(EMCY_BASE, node_id), data)


def decode_emcy(data: bytes) -> Emcy:
    if len(data) != 8:
        raise FrameError(f"EMCY must have 8 bytes (got {len(data)})")
    code, register = struct.unpack_from("<HB", data)
    return Emcy(code, register, bytes(data[3:8]))


# ---------------------------------------------------------------- SDO (expedited)

SDO_ABORT_NAMES: dict[int, str] = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "client/server command specifier not valid or unknown",
    0x05040005: "out of memory",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write only object",
    0x06010002: "attempt to write a read only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "number and length of objects to be mapped would exceed PDO length",
    0x06040043: "general parameter incompatibility",
    0x06040047: "general internal incompatibility in the device",
    0x06060000: "access failed due to a hardware error",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06070012: "data type does not match, length of service parameter too high",
    0x06070013: "data type does not match, length of service parameter too low",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x060A0023: "resource not available: SDO connection",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred or stored because of local control",
    0x08000022: "data cannot be transferred or stored because of the present device state",
}

ABORT_TIMEOUT = 0x05040000
ABORT_BAD_COMMAND = 0x05040001
ABORT_WRITE_ONLY = 0x06010001
ABORT_READ_ONLY = 0x06010002
ABORT_NO_OBJECT = 0x06020000
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_LENGTH = 0x06070010
ABORT_NO_SUBINDEX = 0x06090011
ABORT_INVALID_VALUE = 0x06090030
ABORT_DEVICE_STATE = 0x08000022
ABORT_GENERAL = 0x08000000


def abort_name(code: int) -> str:
    return SDO_ABORT_NAMES.get(code, "unknown abort code")


class SdoError(RuntimeError):
    """An SDO transfer that failed: names the node and the object."""

    def __init__(self, node_id: int, index: int, subindex: int, text: str):
        self.node_id = node_id
        self.index = index
        self.subindex = subindex
        super().__init__(f"node {node_id} object 0x{index:04X}:{subindex:02X}: {text}")


class SdoAbortError(SdoError):
    """The server (or we) aborted the transfer with a CiA 301 abort code."""

    def __init__(self, node_id: int, index: int, subindex: int, code: int):
        self.code = code
        super().__init__(node_id, index, subindex, f"SDO abort 0x{code:08X} ({abort_name(code)})")


class SdoTimeoutError(SdoError):
    """No SDO response within the timeout."""


class SdoKind(IntEnum):
    UPLOAD = 1  # read
    DOWNLOAD = 2  # write
    ABORT = 3


@dataclass(frozen=True, slots=True)
class SdoMessage:
    """A decoded expedited SDO request or response."""

    kind: SdoKind
    index: int
    subindex: int
    data: bytes = b""  # download request / upload response payload (1..4 bytes)
    abort_code: int = 0


def _sdo(cmd: int, index: int, subindex: int, payload: bytes = b"") -> bytes:
    return struct.pack("<BHB", cmd, index, subindex) + payload.ljust(4, b"\x00")


def encode_sdo_upload_request(node_id: int, index: int, subindex: int) -> CanFrame:
    """Client: initiate upload (read) of ``index:subindex``."""
    return CanFrame(cob_id(SDO_RX_BASE, node_id), _sdo(0x40, index, subindex))


def encode_sdo_download_request(node_id: int, index: int, subindex: int, data: bytes) -> CanFrame:
    """Client: expedited download (write) of 1..4 bytes with the size indicated."""
    n = len(data)
    if not 1 <= n <= 4:
        raise FrameError(f"expedited SDO carries 1..4 bytes (got {n})")
    cmd = 0x20 | ((4 - n) << 2) | 0x02 | 0x01
    return CanFrame(cob_id(SDO_RX_BASE, node_id), _sdo(cmd, index, subindex, data))


def encode_sdo_upload_response(node_id: int, index: int, subindex: int, data: bytes) -> CanFrame:
    """Server: expedited upload response with the size indicated."""
    n = len(data)
    if not 1 <= n <= 4:
        raise FrameError(f"expedited SDO carries 1..4 bytes (got {n})")
    cmd = 0x40 | ((4 - n) << 2) | 0x02 | 0x01
    return CanFrame(cob_id(SDO_TX_BASE, node_id), _sdo(cmd, index, subindex, data))


def encode_sdo_download_response(node_id: int, index: int, subindex: int) -> CanFrame:
    return CanFrame(cob_id(SDO_TX_BASE, node_id), _sdo(0x60, index, subindex))


def encode_sdo_abort(
    node_id: int, index: int, subindex: int, code: int, *, from_server: bool = True
) -> CanFrame:
    base = SDO_TX_BASE if from_server else SDO_RX_BASE
    return CanFrame(cob_id(base, node_id), _sdo(0x80, index, subindex, struct.pack("<I", code)))


def _sdo_header(data: bytes) -> tuple[int, int, int]:
    if len(data) != 8:
        raise FrameError(f"SDO frame must have 8 bytes (got {len(data)})")
    cmd, index, subindex = struct.unpack_from("<BHB", data)
    return cmd, index, subindex


def _expedited_payload(cmd: int, data: bytes) -> bytes:
    if not cmd & 0x02:
        raise FrameError("segmented SDO transfer is not supported (expedited only)")
    n = 4 - ((cmd >> 2) & 0x03) if cmd & 0x01 else 4
    return bytes(data[4 : 4 + n])


def decode_sdo_request(data: bytes) -> SdoMessage:
    """Server side: decode a client request (upload, expedited download or abort)."""
    cmd, index, subindex = _sdo_header(data)
    ccs = cmd >> 5
    if ccs == 2:
        return SdoMessage(SdoKind.UPLOAD, index, subindex)
    if ccs == 1:
        return SdoMessage(SdoKind.DOWNLOAD, index, subindex, _expedited_payload(cmd, data))
    if ccs == 4:
        (code,) = struct.unpack_from("<I", data, 4)
        return SdoMessage(SdoKind.ABORT, index, subindex, abort_code=code)
    raise FrameError(f"SDO client command specifier {ccs} not supported")


def decode_sdo_response(data: bytes) -> SdoMessage:
    """Client side: decode a server response (upload data, download ack or abort)."""
    cmd, index, subindex = _sdo_header(data)
    scs = cmd >> 5
    if scs == 2:
        return SdoMessage(SdoKind.UPLOAD, index, subindex, _expedited_payload(cmd, data))
    if scs == 3:
        return SdoMessage(SdoKind.DOWNLOAD, index, subindex)
    if scs == 4:
        (code,) = struct.unpack_from("<I", data, 4)
        return SdoMessage(SdoKind.ABORT, index, subindex, abort_code=code)
    raise FrameError(f"SDO server command specifier {scs} not supported")


# ---------------------------------------------------------------- values and PDOs


def encode_value(value: int, size: int, signed: bool) -> bytes:
    """Little-endian integer of ``size`` bytes; out-of-range values raise FrameError."""
    try:
        return int(value).to_bytes(size, "little", signed=signed)
    except OverflowError as exc:
        raise FrameError(f"{value} does not fit {size} bytes (signed={signed})") from exc


def decode_value(data: bytes, signed: bool) -> int:
    return int.from_bytes(data, "little", signed=signed)


INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1


def wrap_int32(value: int) -> int:
    """``value`` as a 32-bit two's-complement counter shows it (wraps around)."""
    return ((value + (1 << 31)) % (1 << 32)) - (1 << 31)


def clamp_int32(value: int) -> int:
    """``value`` limited to the INTEGER32 range (a target never wraps to the other sign)."""
    return max(INT32_MIN, min(INT32_MAX, value))


@dataclass(frozen=True, slots=True)
class PdoEntry:
    """One mapped object: ``index:subindex``, ``bits`` wide (8/16/32), signed or not."""

    index: int
    subindex: int
    bits: int
    signed: bool = False

    @property
    def mapping_value(self) -> int:
        """The 32-bit value written to 0x1600+/0x1A00+ sub-index n."""
        return (self.index << 16) | (self.subindex << 8) | self.bits

    @classmethod
    def from_mapping_value(cls, value: int, signed: bool = False) -> PdoEntry:
        return cls((value >> 16) & 0xFFFF, (value >> 8) & 0xFF, value & 0xFF, signed)


PdoMap = tuple[PdoEntry, ...]


def pdo_length(pdo_map: Sequence[PdoEntry]) -> int:
    bits = sum(e.bits for e in pdo_map)
    if bits % 8 or any(e.bits not in (8, 16, 32) for e in pdo_map):
        raise FrameError("PDO entries must be 8, 16 or 32 bits")
    if bits > 64:
        raise FrameError(f"PDO map of {bits} bits exceeds 8 bytes")
    return bits // 8


def pack_pdo(pdo_map: Sequence[PdoEntry], values: Sequence[int]) -> bytes:
    if len(values) != len(pdo_map):
        raise FrameError(f"PDO map has {len(pdo_map)} entries, got {len(values)} values")
    pdo_length(pdo_map)
    return b"".join(
        encode_value(v, e.bits // 8, e.signed) for e, v in zip(pdo_map, values, strict=True)
    )


def unpack_pdo(pdo_map: Sequence[PdoEntry], data: bytes) -> tuple[int, ...]:
    n = pdo_length(pdo_map)
    if len(data) != n:
        raise FrameError(f"PDO of {n} bytes expected by its map (got {len(data)})")
    out = []
    pos = 0
    for e in pdo_map:
        size = e.bits // 8
        out.append(decode_value(data[pos : pos + size], e.signed))
        pos += size
    return tuple(out)


# ---------------------------------------------------------------- CiA 402

OD_ERROR_REGISTER = 0x1001
OD_DEVICE_TYPE = 0x1000
OD_CONSUMER_HEARTBEAT = 0x1016
OD_PRODUCER_HEARTBEAT = 0x1017
OD_RPDO_COMM = 0x1400
OD_RPDO_MAP = 0x1600
OD_TPDO_COMM = 0x1800
OD_TPDO_MAP = 0x1A00
OD_ABORT_CONNECTION = 0x6007
OD_CONTROLWORD = 0x6040
OD_STATUSWORD = 0x6041
OD_QUICK_STOP_OPTION = 0x605A
OD_MODES = 0x6060
OD_MODES_DISPLAY = 0x6061
OD_POSITION_ACTUAL = 0x6064
OD_VELOCITY_ACTUAL = 0x606C
OD_PROFILE_ACCEL = 0x6083
OD_PROFILE_DECEL = 0x6084
OD_QUICK_STOP_DECEL = 0x6085
OD_TARGET_VELOCITY = 0x60FF

MODE_PROFILE_VELOCITY = 3
ABORT_CONNECTION_QUICK_STOP = 3
PDO_COB_INVALID = 0x80000000


class Controlword(IntEnum):
    DISABLE_VOLTAGE = 0x00
    QUICK_STOP = 0x02
    SHUTDOWN = 0x06
    SWITCH_ON = 0x07
    ENABLE_OPERATION = 0x0F
    FAULT_RESET = 0x80


class Cia402State(IntEnum):
    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7
    UNKNOWN = 99


_STATUS_PATTERNS: tuple[tuple[int, int, Cia402State], ...] = (
    (0x4F, 0x00, Cia402State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, Cia402State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, Cia402State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, Cia402State.SWITCHED_ON),
    (0x6F, 0x27, Cia402State.OPERATION_ENABLED),
    (0x6F, 0x07, Cia402State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, Cia402State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, Cia402State.FAULT),
)

# Statusword bits of each state (bit 4 voltage enabled, bit 5 quick stop inactive).
STATUS_BITS: dict[Cia402State, int] = {
    Cia402State.NOT_READY_TO_SWITCH_ON: 0x0000,
    Cia402State.SWITCH_ON_DISABLED: 0x0040,
    Cia402State.READY_TO_SWITCH_ON: 0x0031,
    Cia402State.SWITCHED_ON: 0x0033,
    Cia402State.OPERATION_ENABLED: 0x0037,
    Cia402State.QUICK_STOP_ACTIVE: 0x0017,
    Cia402State.FAULT_REACTION_ACTIVE: 0x001F,
    Cia402State.FAULT: 0x0018,
}

STATUS_FAULT_BIT = 0x0008


def cia402_state(statusword: int) -> Cia402State:
    """The CiA 402 power state shown by a statusword."""
    for mask, value, state in _STATUS_PATTERNS:
        if statusword & mask == value:
            return state
    return Cia402State.UNKNOWN


def statusword_has_fault(statusword: int) -> bool:
    return bool(statusword & STATUS_FAULT_BIT)
