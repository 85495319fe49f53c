"""config/mower.yaml filled in as a site would: each ``CHANGEME`` replaced by this test site's
value (the orchard lane of paper_field_1, the nominal robot's mount and antenna). A new
placeholder in the shipped file without a value here fails every test that uses it, naming
the key."""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from mower_base.params import join_key
from mower_ctl.config import CONFIG_DIR
from mower_ctl.config.vehicle import PLACEHOLDER

SHIPPED_VEHICLE = CONFIG_DIR / "mower.yaml"
TEST_SITE = {
    "lidar.mount.x_m": 0.4,
    "lidar.mount.y_m": 0.0,
    "lidar.mount.z_m": 0.9,
    "perception.overhead_m": 1.1,
    "gnss.lever_arm_x_m": 0.0,
    "gnss.lever_arm_y_m": 0.0,
    "site.datum.lat_deg": 36.2,
    "site.datum.lon_deg": 117.1,
    "site.datum.alt_m": 150.0,
    "site.row_origin_enu_m": [0.0, 0.0],
    "site.row_bearing_deg": 0.0,
    "site.row_length_m": 25.0,
    "mission.row_width_m": 4.0,
    "mission.passes[0].start": [0.0, 0.0],
    "mission.passes[0].end": [20.0, 0.0],
}


def filled_in(data: Any, path: str = "") -> Any:
    """``data`` with every placeholder replaced by ``TEST_SITE``'s value of its key."""
    if isinstance(data, Mapping):
        return {k: filled_in(v, join_key(path, k)) for k, v in data.items()}
    if isinstance(data, list):
        return [filled_in(v, f"{path}[{i}]") for i, v in enumerate(data)]
    if data == PLACEHOLDER:
        if path not in TEST_SITE:
            raise KeyError(f"tests/vehicle_file.py: no test value for the placeholder {path}")
        return TEST_SITE[path]
    return data


def filled_vehicle_file(directory: Path | None = None, source: Path = SHIPPED_VEHICLE) -> Path:
    """A filled-in copy of ``source`` (default the shipped vehicle file) in ``directory``
    (default a new temporary one)."""
    where = Path(directory) if directory is not None else Path(tempfile.mkdtemp())
    path = where / "mower-filled.yaml"
    raw = yaml.safe_load(Path(source).read_text(encoding="utf-8"))
    path.write_text(yaml.safe_dump(filled_in(raw), sort_keys=False), encoding="utf-8")
    return path
