"""The drives' health report from what the drive set knows of its nodes (pure).

A node is ok when the drive set has started, its heartbeat is not lost, its wheel feedback is
no older than the timeout, it shows no fault, has not rebooted, and is OPERATIONAL and
OPERATION ENABLED. A node that was enabled and told nothing since (``holding``) and no longer
runs has *dropped out*: :func:`dropout_reason` says why.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from drivers import canopen_codec as co
from drivers.cia402.node import DriveNode
from mower_base.messages import DriveNodeHealth, DrivesHealth


def dropout_reason(
    n: DriveNode, now: float, *, timeout_s: float, holding: bool, holding_since_s: float | None
) -> str:
    """Why a node that was enabled (and told nothing since) no longer runs, or ""."""
    if not holding:
        return ""
    if n.rebooted:
        return "rebooted"
    if n.nmt_state != co.NmtState.OPERATIONAL:
        return f"nmt {n.nmt_state.name.lower() if n.nmt_state is not None else 'unknown'}"
    if n.statusword is not None and n.state != co.Cia402State.OPERATION_ENABLED:
        return n.state.name.lower()
    fb_age_s = n.feedback_age_s(now)
    if n.last_feedback_s is not None and fb_age_s > timeout_s:
        return f"no feedback for {1e3 * fb_age_s:.0f} ms"
    since = holding_since_s
    if n.last_feedback_s is None and since is not None and now - since > timeout_s:
        return f"no feedback in the {1e3 * (now - since):.0f} ms since enabled"
    return ""


def node_health(
    n: DriveNode,
    now: float,
    *,
    started: bool,
    timeout_s: float,
    holding: bool,
    holding_since_s: float | None,
) -> DriveNodeHealth:
    fb_age = n.feedback_age_s(now)
    reason = dropout_reason(
        n, now, timeout_s=timeout_s, holding=holding, holding_since_s=holding_since_s
    )
    ok = (
        started
        and not n.heartbeat.lost
        and fb_age <= timeout_s
        and not n.fault
        and not n.rebooted
        and n.state == co.Cia402State.OPERATION_ENABLED
        and n.nmt_state == co.NmtState.OPERATIONAL
    )
    emcy = n.last_emcy
    return DriveNodeHealth(
        node_id=n.node_id,
        profile=n.profile.name,
        ok=ok,
        nmt_state=n.nmt_state.name if n.nmt_state is not None else "UNKNOWN",
        cia402_state=n.state.name,
        statusword=n.statusword if n.statusword is not None else -1,
        fault=n.fault,
        dropped_out=bool(reason),
        dropout_reason=reason,
        heartbeat_age_s=n.heartbeat.age_s(now),
        heartbeat_lost=n.heartbeat.lost,
        feedback_age_s=fb_age,
        last_emcy_code=emcy.error_code if emcy else None,
        last_emcy_register=emcy.error_register if emcy else None,
        last_emcy_name=co.emcy_name(emcy.error_code) if emcy else "",
        frames=dict(n.frames),
        errors=dict(n.errors),
    )


def drives_health(
    nodes: Iterable[DriveNodeHealth], now: float, *, timeout_s: float, counters: Mapping[str, int]
) -> DrivesHealth:
    """The whole report: ok when every node is; ``detail`` names each node that is not."""
    nodes = tuple(nodes)
    bad = [h for h in nodes if not h.ok]
    detail = "; ".join(
        f"node {h.node_id}: {h.cia402_state} nmt {h.nmt_state}"
        + (" heartbeat lost" if h.heartbeat_lost else "")
        + (" (left operation enabled by itself)" if h.dropped_out else "")
        + (" feedback stale" if h.feedback_age_s > timeout_s else "")
        + (f" EMCY 0x{h.last_emcy_code:04X}" if h.last_emcy_code else "")
        for h in bad
    )
    return DrivesHealth(
        stamp_s=now, ok=not bad, nodes=nodes, counters=dict(counters), detail=detail
    )
