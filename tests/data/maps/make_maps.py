"""Writes the test maps of this folder and config/maps/example_block.geojson (run it after a
change to mower_ctl/mission/blockgen.py; the files are committed).

    .venv/bin/python tests/data/maps/make_maps.py
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

from mower_ctl.mission.blockgen import BlockSpec, block_geojson

HERE = Path(__file__).resolve().parent
EXAMPLE = HERE.parents[2] / "config" / "maps" / "example_block.geojson"

# 3 lanes at bearing 30 deg, rows 1 deg off parallel, unequal, one missing tree, one row
# drawn backwards
GOOD = BlockSpec(
    lanes=3,
    lane_width_m=(3.0, 3.2, 3.0),
    row_length_m=(12.0, 12.0, 10.0, 12.0),
    row_angle_deg=(0.0, 1.0, 0.0, -0.5),
    missing={2: [2]},
    reverse_rows=(3,),
)
# the lockstep test block (tests/system/test_block_lockstep.py): small enough to drive in
# make test; its obstacle is test_block_obstacle.yaml
LOCKSTEP = BlockSpec(
    lanes=3,
    lane_width_m=2.8,
    row_length_m=6.0,
    bearing_deg=30.0,
    missing={1: [1]},
)
# the resume test's block (tests/system/test_block_resume.py): 2 lanes
RESUME = BlockSpec(lanes=2, lane_width_m=2.8, row_length_m=6.0, bearing_deg=120.0)
EXAMPLE_SPEC = BlockSpec(
    lanes=3,
    lane_width_m=4.0,
    row_length_m=(30.0, 30.0, 26.0, 30.0),
    row_angle_deg=(0.0, 0.0, 1.0, 0.0),
    bearing_deg=62.0,
    tree_spacing_m=2.5,
    missing={1: [4]},
    headland_m=5.0,
)


def _rows(gj: dict) -> list[dict]:
    return [f for f in gj["features"] if f["properties"]["kind"] == "row"]


def _boundary(gj: dict) -> dict:
    return next(f for f in gj["features"] if f["properties"]["kind"] == "boundary")


def bad_maps() -> dict[str, dict]:
    good = block_geojson(GOOD)
    out = {}

    g = copy.deepcopy(good)  # a bow tie: two corners exchanged
    ring = _boundary(g)["geometry"]["coordinates"][0]
    ring[1], ring[2] = ring[2], ring[1]
    out["bad_boundary_self_intersecting"] = g

    g = copy.deepcopy(good)  # row R2 runs 30 m beyond the boundary
    line = _rows(g)[1]["geometry"]["coordinates"]
    a, b = line
    line[1] = [b[0] + 3 * (b[0] - a[0]), b[1] + 3 * (b[1] - a[1])]
    out["bad_row_outside"] = g

    g = copy.deepcopy(good)  # R2's end swapped with R3's: the two rows cross
    r2, r3 = _rows(g)[1]["geometry"]["coordinates"], _rows(g)[2]["geometry"]["coordinates"]
    r2[1], r3[1] = r3[1], r2[1]
    out["bad_rows_cross"] = g

    g = copy.deepcopy(good)  # one row only
    g["features"] = [f for f in g["features"] if f["properties"]["kind"] != "row"] + _rows(g)[:1]
    out["bad_one_row"] = g

    g = copy.deepcopy(good)  # every position written [lat, lon]

    def swap(c):
        return [c[1], c[0], *c[2:]] if isinstance(c[0], (int, float)) else [swap(x) for x in c]

    for f in g["features"]:
        f["geometry"]["coordinates"] = swap(f["geometry"]["coordinates"])
    g["properties"]["datum"] = swap(g["properties"]["datum"])
    out["bad_lat_lon_swapped"] = g

    # one row written [lat, lon] in an otherwise good file, at a site where both orders are
    # in range (lat 45, lon 10)
    g = block_geojson(dataclasses.replace(GOOD, datum=(45.0, 10.0, 100.0)))
    r = _rows(g)[2]
    r["geometry"]["coordinates"] = [[c[1], c[0]] for c in r["geometry"]["coordinates"]]
    out["bad_one_row_swapped"] = g

    g = copy.deepcopy(good)
    g["features"][0]["properties"]["kind"] = "hedge"
    out["bad_unknown_kind"] = g
    return out


def main() -> None:
    def write(path: Path, gj: dict) -> None:
        path.write_text(json.dumps(gj, indent=1) + "\n", encoding="utf-8")

    write(HERE / "good_block.geojson", block_geojson(GOOD))
    write(HERE / "test_block.geojson", block_geojson(LOCKSTEP))
    write(HERE / "resume_block.geojson", block_geojson(RESUME))
    for name, gj in bad_maps().items():
        write(HERE / f"{name}.geojson", gj)
    write(EXAMPLE, block_geojson(EXAMPLE_SPEC))


if __name__ == "__main__":
    main()
