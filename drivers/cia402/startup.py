"""Start-up of the drive nodes: from boot to OPERATION ENABLED in profile velocity mode.

Blocking, every step bounded by one deadline, on a :class:`drivers.cia402.link.BusLink` (a
transport: the simulator never imports it). In order: wait until every node is heard from
(boot-up, heartbeat or an answer to a probe of 0x1000, asked again every
:data:`PROBE_PERIOD_S`); per node NMT PRE-OPERATIONAL and the set-up writes
(:mod:`drivers.cia402.setup`); NMT START; per node a fault reset if it shows FAULT, then the
enable sequence by SDO, each controlword awaited in its state; per node the mode display
showing profile velocity.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping

from drivers import canopen_codec as co
from drivers.cia402.link import BusLink
from drivers.cia402.node import DriveNode
from drivers.cia402.setup import setup_writes
from drivers.cia402.state_machine import ENABLE_SEQUENCE, fault_reset_words
from drivers.drive_config import DrivesConfig

log = logging.getLogger(__name__)

PROBE_PERIOD_S = 0.1  # a node not heard from yet is asked again (SDO read of 0x1000)
STATE_POLL_S = 0.005  # read the statusword / mode display again after this


class DriveError(RuntimeError):
    """A drive that cannot be brought up or commanded; the message names the node."""


class DriveStartError(DriveError):
    """A node that never booted, or whose enable sequence / mode switch timed out."""


def start_nodes(
    link: BusLink,
    nodes: Mapping[int, DriveNode],
    cfg: DrivesConfig,
    deadline: float,
    timeout_s: float,
) -> None:
    """Bring ``nodes`` up by ``deadline``; DriveStartError or an SdoError when they do not."""
    discover(link, nodes, deadline, timeout_s)
    for node in nodes.values():
        link.send(co.encode_nmt(co.NmtCommand.PRE_OPERATIONAL, node.node_id))
        for w in setup_writes(cfg, node.node_id, node.profile, blade=node.blade):
            link.write(node.node_id, w.index, w.subindex, w.value, w.size, signed=w.signed)
    for node in nodes.values():
        link.send(co.encode_nmt(co.NmtCommand.START, node.node_id))
        node.nmt_state = co.NmtState.OPERATIONAL
    for node in nodes.values():
        enable(link, node, deadline)
    for node in nodes.values():
        wait_mode(link, node, deadline)


def discover(
    link: BusLink, nodes: Mapping[int, DriveNode], deadline: float, timeout_s: float
) -> None:
    """Wait until every node is heard from, probing the silent ones."""
    next_probe = dict.fromkeys(nodes, link.clock())

    def probe_and_check() -> bool:
        now = link.clock()
        missing = [n for n in nodes.values() if not n.alive]
        for n in missing:
            if now >= next_probe[n.node_id]:
                link.send(co.encode_sdo_upload_request(n.node_id, co.OD_DEVICE_TYPE, 0))
                next_probe[n.node_id] = now + PROBE_PERIOD_S
        return not missing

    for n in nodes.values():
        n.alive = False
    if not link.wait(deadline, probe_and_check):
        missing = sorted(n.node_id for n in nodes.values() if not n.alive)
        raise DriveStartError(
            f"drive node(s) {missing} did not boot within {timeout_s:.2f} s "
            "(no boot-up, heartbeat or SDO answer)"
        )


def read_status(link: BusLink, node: DriveNode) -> int:
    sw = link.read(node.node_id, co.OD_STATUSWORD, 0)
    node.status.statusword = sw
    return sw


def enable(link: BusLink, node: DriveNode, deadline: float) -> None:
    """Fault reset if needed, then the enable sequence by SDO, each step awaited."""
    n = node.node_id
    if co.statusword_has_fault(read_status(link, node)):
        log.warning("drive node %d in fault at start: resetting", n)
        for cw in fault_reset_words(None):
            link.write(n, co.OD_CONTROLWORD, 0, cw, 2)
        await_state(link, node, co.Cia402State.SWITCH_ON_DISABLED, deadline, "fault reset")
    for cw, want in ENABLE_SEQUENCE:
        link.write(n, co.OD_CONTROLWORD, 0, int(cw), 2)
        node.last_cw = int(cw)
        await_state(link, node, want, deadline, f"controlword 0x{int(cw):02X}")


def await_state(
    link: BusLink, node: DriveNode, want: co.Cia402State, deadline: float, step: str
) -> None:
    def failure(sw: int) -> str:
        return (
            f"drive node {node.node_id}: after {step} the statusword 0x6041 is 0x{sw:04X} "
            f"({co.cia402_state(sw).name}), wanted {want.name}"
        )

    poll_until(
        link,
        lambda: read_status(link, node),
        lambda sw: co.cia402_state(sw) == want,
        deadline,
        failure,
    )


def wait_mode(link: BusLink, node: DriveNode, deadline: float) -> None:
    def failure(mode: int) -> str:
        return (
            f"drive node {node.node_id}: 0x6061 modes of operation display is {mode}, "
            f"wanted {co.MODE_PROFILE_VELOCITY} (profile velocity)"
        )

    def read() -> int:
        return link.read(node.node_id, co.OD_MODES_DISPLAY, 0, signed=True)

    poll_until(link, read, lambda mode: mode == co.MODE_PROFILE_VELOCITY, deadline, failure)


def poll_until(
    link: BusLink,
    read: Callable[[], int],
    ok: Callable[[int], bool],
    deadline: float,
    failure: Callable[[int], str],
) -> None:
    """Read until ``ok(value)``, every :data:`STATE_POLL_S`; past the deadline DriveStartError
    with ``failure(value)``."""
    while True:
        value = read()
        if ok(value):
            return
        if link.clock() >= deadline:
            raise DriveStartError(failure(value))
        link.pause(STATE_POLL_S)
