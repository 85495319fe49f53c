"""A campaign's report from its runs' results (run.py): the aggregate, the worst cases, the
text a person reads.

:func:`aggregate` is a pure function of the results sorted by index (and the campaign's own
description): the same results give the same report, whatever ran them. Wall times and the
engine are not in it; the command line adds them under ``timing``.

Worst cases: the failed runs first, ranked by what went wrong (an error of the run, then
collisions, fence violations, row crossings, any other failure), then the successful runs
by their coverage; ties by index. Each carries the command that reproduces it.
"""

from __future__ import annotations

import statistics
from collections import Counter
from collections.abc import Mapping, Sequence

WORST_CASES = 5


def _severity(r: Mapping) -> tuple:
    """Sort key: the worst first."""
    error = r.get("error") is not None
    return (
        not error,
        -r.get("collisions", 0),
        -r.get("fence_violations", 0),
        -r.get("row_crossings", 0),
        bool(r.get("success")),
        r.get("coverage_fraction", 0.0),
        r["index"],
    )


def _sum_counts(dicts) -> dict[str, int]:
    total: Counter = Counter()
    for d in dicts:
        total.update(d)
    return dict(sorted(total.items()))


def _stats(xs: Sequence[float]) -> dict | None:
    if not xs:
        return None
    return {
        "mean": round(statistics.fmean(xs), 5),
        "median": round(statistics.median(xs), 5),
        "min": round(min(xs), 5),
    }


def worst_cases(results: Sequence[Mapping], n: int = WORST_CASES) -> list[dict]:
    """The ``n`` worst runs (see the module's doc), each with its reproducing command."""
    keys = (
        "index",
        "reason",
        "error",
        "collisions",
        "fence_violations",
        "row_crossings",
        "coverage_fraction",
        "stops_by_reason",
        "command",
    )
    return [{k: r.get(k) for k in keys} for r in sorted(results, key=_severity)[:n]]


def aggregate(campaign: Mapping, results: Sequence[Mapping]) -> dict:
    """The report of ``results`` (each run's, sorted by index) of ``campaign`` (its seed,
    orchards, fault mix, configuration)."""
    results = sorted(results, key=lambda r: r["index"])
    ran = [r for r in results if r.get("error") is None]
    n = len(results)
    ok = sum(1 for r in results if r.get("success"))
    faults = Counter()
    faults_ok = Counter()
    for r in ran:
        f = (r.get("orchard") or {}).get("fault")
        kind = f["kind"] if f else "none"
        faults[kind] += 1
        faults_ok[kind] += bool(r["success"])
    return {
        "campaign": dict(campaign),
        "orchards": n,
        "succeeded": ok,
        "failed": n - ok,
        "errors": n - len(ran),
        "success_rate": round(ok / n, 5) if n else None,
        "collisions": sum(r["collisions"] for r in ran),
        "runs_with_collisions": sum(1 for r in ran if r["collisions"]),
        "collisions_by_kind": _sum_counts(r["collisions_by_kind"] for r in ran),
        "row_crossings": sum(r["row_crossings"] for r in ran),
        "runs_with_row_crossings": sum(1 for r in ran if r["row_crossings"]),
        "fence_violations": sum(r["fence_violations"] for r in ran),
        "cleared_at_start": sum(r.get("cleared_at_start", 0) for r in ran),
        "runs_with_fence_violations": sum(1 for r in ran if r["fence_violations"]),
        "coverage_fraction": _stats([r["coverage_fraction"] for r in ran]),
        "end_reasons": dict(sorted(Counter(r["reason"] for r in results).items())),
        "stops_by_reason": _sum_counts(r["stops_by_reason"] for r in ran),
        "by_fault": {k: {"runs": faults[k], "succeeded": faults_ok[k]} for k in sorted(faults)},
        "sim_time_s": round(sum(r["sim_time_s"] for r in ran), 2),
        "worst": worst_cases(results),
        "results": list(results),
    }


def _kv(d: Mapping) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.items()) or "none"


def format_text(rep: Mapping) -> str:
    """The report for a person: the totals, then the worst cases with their commands."""
    c = rep["campaign"]
    cov = rep["coverage_fraction"]
    lines = [
        f"campaign: seed {c['seed']}, {rep['orchards']} orchards, fault mix {c['fault_mix']}, "
        f"configuration {c['config']}",
        f"success: {rep['succeeded']}/{rep['orchards']} "
        f"({100 * (rep['success_rate'] or 0):.1f} %); errors {rep['errors']}",
        f"collisions: {rep['collisions']} in {rep['runs_with_collisions']} runs "
        f"({_kv(rep['collisions_by_kind'])}); row crossings {rep['row_crossings']} in "
        f"{rep['runs_with_row_crossings']} runs; fence violations {rep['fence_violations']} "
        f"in {rep['runs_with_fence_violations']} runs; objects cleared by the start check "
        f"{rep.get('cleared_at_start', 0)}",
        "coverage: "
        + (
            "-"
            if cov is None
            else f"mean {100 * cov['mean']:.1f} %, median {100 * cov['median']:.1f} %, "
            f"min {100 * cov['min']:.1f} %"
        ),
        f"ends: {_kv(rep['end_reasons'])}",
        f"stops by reason: {_kv(rep['stops_by_reason'])}",
        "by fault: "
        + (
            ", ".join(f"{k} {v['succeeded']}/{v['runs']}" for k, v in rep["by_fault"].items())
            or "none"
        ),  # fmt: skip
        f"simulated: {rep['sim_time_s']:.0f} s",
        "worst cases:",
    ]
    for w in rep["worst"]:
        what = w["error"] or (
            f"{w['reason']}; collisions {w['collisions']}, fence violations "
            f"{w['fence_violations']}, row crossings {w['row_crossings']}, coverage "
            f"{100 * w['coverage_fraction']:.1f} %"
        )
        lines += [f"  orchard {w['index']}: {what}", f"    {w['command']}"]
    t = rep.get("timing")
    if t:
        lines.append(
            f"wall: {t['wall_s']:.1f} s on {t['engine']} "
            f"({t['sim_per_wall']:.2f} s simulated per wall second)"
        )
    return "\n".join(lines)
