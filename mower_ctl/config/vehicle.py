"""What a configuration file must say before it drives a vehicle.

Two rules on the file's own text (before the embedded defaults fill what it leaves out):

- No placeholder left, in any file: a value a site must set is shipped as ``CHANGEME``
  (OpenMower's convention, config/mower.yaml); every key still holding it is named, and the
  file is refused until each is filled in.
- A vehicle's file gives its site and its mission explicitly (``VEHICLE_REQUIRED``): the
  embedded defaults are the simulation's orchard, a datum and a 20 m pass nobody chose for
  this vehicle. The vehicle entry (``mower-ctl --config FILE``) always applies this rule,
  ``mower-ctl check-config --vehicle FILE`` does too; the simulation keeps its defaults.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from mower_base.params import join_key

PLACEHOLDER = "CHANGEME"
# key paths a vehicle's file must give itself (the site: datum and rows; the mission)
VEHICLE_REQUIRED = (
    "site.datum.lat_deg",
    "site.datum.lon_deg",
    "site.datum.alt_m",
    "site.row_origin_enu_m",
    "site.row_bearing_deg",
    "site.row_length_m",
    "mission.passes",
    "mission.row_width_m",
)
SET_IT = "docs/deploy.md, step 5"


def placeholder_keys(data: Any, path: str = "") -> list[str]:
    """The key paths whose value still is (or contains) the placeholder, in file order."""
    if isinstance(data, Mapping):
        return [k for key, v in data.items() for k in placeholder_keys(v, join_key(path, key))]
    if isinstance(data, list | tuple):
        return [k for i, v in enumerate(data) for k in placeholder_keys(v, f"{path}[{i}]")]
    return [path] if isinstance(data, str) and PLACEHOLDER in data else []


def missing_vehicle_keys(data: Any) -> list[str]:
    """The keys of ``VEHICLE_REQUIRED`` that the file does not give."""
    missing = []
    for key in VEHICLE_REQUIRED:
        node = data
        for part in key.split("."):
            node = node.get(part) if isinstance(node, Mapping) else None
        if node is None:
            missing.append(key)
    return missing


def vehicle_problems(data: Any, vehicle: bool) -> list[str]:
    """The placeholders left (always) and, for a vehicle, the required keys not given."""
    problems = [
        f"{k}: still the placeholder {PLACEHOLDER}: set this vehicle's value ({SET_IT})"
        for k in placeholder_keys(data)
    ]
    if vehicle:
        problems += [
            f"{k}: is required in a vehicle's configuration (no default site or mission; {SET_IT})"
            for k in missing_vehicle_keys(data)
        ]
    return problems
