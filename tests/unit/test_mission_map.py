"""The block's GeoJSON map: reading, projection, lanes; one refusal per malformed case."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mower_base.params import ConfigError
from mower_ctl.geo import LocalFrame
from mower_ctl.mission.blockgen import BlockSpec, block_geojson, row_lines_sd
from mower_ctl.mission.geomap import load_map, map_from_geojson
from mower_ctl.mission.lanes import derive_lanes
from tests.datafiles import data_file


def test_good_block_reads_rows_boundary_park_and_keeps_other_properties():
    m = load_map(data_file("maps", "good_block.geojson"))
    assert [r.id for r in m.rows] == ["R1", "R2", "R3", "R4"]
    assert m.datum == (36.2, 117.1, 150.0) and m.datum_from == "properties.datum"
    assert m.rows[0].feature.properties["variety"] == "example"
    assert m.boundary.polygon.is_valid and m.park_enu_m is not None
    assert m.headland_width_m == 4.0
    assert len(m.digest) == 64
    # R3 is 10 m long with trees every 2 m: 6 trees, tree 2 missing
    r3 = m.rows[2]
    assert r3.tree_count == 6 and r3.missing == (2,)
    assert len(r3.trees_enu_m) == 5


def test_projection_puts_rows_where_the_block_says_in_the_local_frame():
    spec = BlockSpec(bearing_deg=30.0, lane_width_m=3.0, row_length_m=12.0)
    m = map_from_geojson(block_geojson(spec))
    b = math.radians(30.0)
    for row, sd in zip(m.rows, row_lines_sd(spec), strict=True):
        us, ud = np.array([math.sin(b), math.cos(b)]), np.array([-math.cos(b), math.sin(b)])
        want = np.array([p[0] * us + p[1] * ud for p in sd])
        assert np.abs(row.line_enu_m - want).max() < 2e-3  # 1e-9 deg of rounding in the file


def test_datum_defaults_to_the_first_row_vertex():
    gj = block_geojson(BlockSpec(datum_property=False))
    m = map_from_geojson(gj)
    lon, lat = gj["features"][0]["geometry"]["coordinates"][0]
    assert m.datum == (lat, lon, 0.0) and m.datum_from == "first row vertex"
    assert np.abs(m.rows[0].line_enu_m[0]).max() < 1e-6
    assert LocalFrame(*m.datum).to_enu(lat, lon, 0.0)[0] == pytest.approx(0.0, abs=1e-9)


def test_lanes_follow_rows_off_parallel_and_of_unequal_length():
    m = load_map(data_file("maps", "good_block.geojson"))
    lanes = derive_lanes(m)
    assert [lane.id for lane in lanes] == ["R1-R2", "R2-R3", "R3-R4"]
    # R2 turns 1 deg: lane R1-R2's bearing is the bisector, 0.5 deg off the block's 30
    assert lanes[0].frame.bearing_deg == pytest.approx(29.5, abs=0.01)
    assert lanes[2].frame.bearing_deg == pytest.approx(30.25, abs=0.01)
    # lane widths 3.0, 3.2, 3.0 at mid-length; R2 off by 1 deg over 12 m narrows one end
    mid = [
        lane.d_at("left", lane.length_m / 2) - lane.d_at("right", lane.length_m / 2)
        for lane in lanes
    ]
    assert mid == pytest.approx([3.0, 3.2, 3.0], abs=0.02)
    spread = 12.0 * math.sin(math.radians(1.0))
    assert lanes[0].width_m == pytest.approx(3.0 - spread / 2, abs=0.02)
    # R3 (10 m) is shorter than its neighbours: both its lanes still span the longer row
    assert lanes[1].length_m == pytest.approx(12.0, abs=0.05)
    # the trunk lines sit at d = -+w/2 in each lane's own frame
    for lane in lanes:
        assert lane.d_at("right", lane.length_m / 2) == pytest.approx(
            -mid[lane.index] / 2, abs=0.02
        )


def test_a_row_drawn_backwards_keeps_its_trees_counted_from_its_first_vertex():
    spec = BlockSpec(missing={1: [0]}, reverse_rows=(1,), row_length_m=12.0)
    m = map_from_geojson(block_geojson(spec))
    first = m.rows[1].line_enu_m[0]  # the file's first vertex: the row's far end
    trees = m.rows[1].trees_enu_m
    assert np.hypot(*(trees - first).T).min() == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize(
    ("name", "words"),
    [
        ("bad_boundary_self_intersecting", ["feature 4 (boundary)", "self-intersecting"]),
        ("bad_row_outside", ["feature 1 (row 'R2')", "outside the boundary"]),
        ("bad_rows_cross", ["feature 1 (row 'R2')", "crosses feature 2 (row 'R3')"]),
        ("bad_one_row", ["at least two rows", "got 1"]),
        ("bad_lat_lon_swapped", ["feature 0 (row 'R1')", "lat and lon swapped"]),
        ("bad_one_row_swapped", ["feature 2 (row 'R3')", "km from the datum", "swapped"]),
        ("bad_unknown_kind", ["feature 0", "properties.kind", "'hedge'"]),
    ],
)
def test_malformed_maps_are_refused_naming_the_feature(name, words):
    path = data_file("maps", f"{name}.geojson")
    with pytest.raises(ConfigError) as err:
        load_map(path)
    text = str(err.value)
    assert text.startswith(str(path))
    for w in words:
        assert w in text


@pytest.mark.parametrize(
    ("mutate", "words"),
    [
        (lambda g: g.update(type="Feature"), ["FeatureCollection"]),
        (lambda g: g["features"][0]["properties"].pop("tree_spacing_m"), ["tree_spacing_m"]),
        (lambda g: g["features"][0]["properties"].update(missing=[99]), ["missing", "[99]"]),
        (lambda g: g["features"][0]["properties"].update(id=None), ["needs an id"]),
        (lambda g: g["features"][0]["geometry"].update(type="Point"), ["must be a LineString"]),
        (
            lambda g: g["features"][0]["geometry"].update(coordinates=[[1, "a"], [2, 3]]),
            ["a position must be"],
        ),
        (lambda g: g["features"].append(g["features"][0]), ["row id 'R1' is also"]),
        (lambda g: g["properties"].update(datum=[1]), ["properties.datum"]),
    ],
)
def test_other_bad_input_is_refused_with_what_is_wrong(mutate, words):
    gj = block_geojson(BlockSpec())
    mutate(gj)
    with pytest.raises(ConfigError) as err:
        map_from_geojson(gj, "m.geojson")
    for w in words:
        assert w in str(err.value)


def test_a_file_that_is_not_json_is_a_config_error(tmp_path):
    p = tmp_path / "m.geojson"
    p.write_bytes(b"\xff{not json")
    with pytest.raises(ConfigError, match="not GeoJSON"):
        load_map(p)
    p.write_text(json.dumps(block_geojson(BlockSpec())), encoding="utf-8")
    assert len(load_map(p).rows) == 4


def test_rows_too_close_make_no_lane():
    m = map_from_geojson(block_geojson(BlockSpec(lane_width_m=(3.0, 1.0, 3.0))), "m")
    with pytest.raises(ConfigError, match="1.00 m apart, a lane needs at least 1.5 m"):
        derive_lanes(m)
