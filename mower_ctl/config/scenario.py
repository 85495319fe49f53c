"""The controller's reading of a scenario file: its ``planner`` entry resolved.

The file format itself (lane, start, goal, obstacles, the world's placement) is
:mod:`mower_base.scenario`, shared with the simulator. Here the entry ``planner`` (a set
name of config/planner.yaml or inline parameters) becomes the planner's typed section, and
the rules that need it are checked: the offline plan's grid and rollout stay bounded.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mower_base import scenario as base
from mower_base.params import ConfigError, build, join_key, load_yaml, short
from mower_base.scenario import CONFIG_DIR, Scenario
from mower_ctl.config.checks import planner_problems, prefixed
from mower_ctl.config.planner import MAX_PLANNER_SETS, PAPER_SETS, ApfParams

_PLANNER_YAML = CONFIG_DIR / "planner.yaml"


def load_planner_sets(path: str | Path = _PLANNER_YAML) -> dict[str, ApfParams]:
    """Named parameter sets from config/planner.yaml (the paper's by default)."""
    p = Path(path)
    if not p.exists():
        return dict(PAPER_SETS)
    data = load_yaml(p)
    if not isinstance(data, Mapping):
        raise ConfigError([f"{p}: must be a mapping of parameter-set names (got {short(data)})"])
    if len(data) > MAX_PLANNER_SETS:
        raise ConfigError([f"{p}: at most {MAX_PLANNER_SETS} parameter sets (got {len(data)})"])
    out: dict[str, ApfParams] = {}
    problems: list[str] = []
    for name, body in data.items():
        try:
            out[str(name)] = build(ApfParams, body, str(p), join_key("", name))
        except ConfigError as exc:
            problems += exc.problems
    if problems:
        raise ConfigError(problems)
    return out


def planner_resolver(sets: Mapping[str, ApfParams]) -> base.PlannerResolver:
    """``planner: NAME`` picks a set, ``planner: {...}`` is a set of its own ("inline")."""

    def resolve(spec: Any, source: str) -> tuple[ApfParams, str]:
        if isinstance(spec, str):
            if spec not in sets:
                raise ConfigError(
                    [
                        f"{source}: planner: must be one of {', '.join(sorted(sets))} or a "
                        f"mapping (got {short(spec)})"
                    ]
                )
            return sets[spec], spec
        if isinstance(spec, Mapping):
            return build(ApfParams, spec, source, "planner"), "inline"
        raise ConfigError(
            [f"{source}: planner: must be a set name or a mapping (got {short(spec)})"]
        )

    return resolve


def scenario_from_mapping(
    data: Any, source: str = "<scenario>", planner_sets: Mapping[str, ApfParams] | None = None
) -> Scenario:
    sets = dict(planner_sets) if planner_sets is not None else load_planner_sets()
    sc = base.scenario_from_mapping(data, source, planner_resolver(sets))
    problems = planner_problems(sc)
    if problems:
        raise ConfigError(prefixed(source, problems))
    return sc


def load_scenario(
    path: str | Path, planner_sets: Mapping[str, ApfParams] | None = None
) -> Scenario:
    """Load and validate one scenario file; errors name the file, the key and the range."""
    return scenario_from_mapping(load_yaml(path), str(path), planner_sets)
