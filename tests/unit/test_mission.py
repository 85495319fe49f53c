"""Mission row passes: row-frame ends or WGS84 ends on the vehicle."""

import pytest

from mower_base.scenario import Datum, World
from mower_ctl.config import ConfigError, load_config
from mower_ctl.config.control import RowPass
from mower_ctl.geo import LocalFrame, RowFrame
from mower_ctl.navigate import resolve_passes


def test_wgs84_ends_land_on_their_row_points():
    site = World(
        datum=Datum(48.137, 11.575, 520.0), row_origin_enu_m=(5.0, -3.0), row_bearing_deg=30.0
    )
    rows, local = RowFrame.from_world(site), LocalFrame.from_world(site)
    want = [((0.0, 0.2), (40.0, -0.3)), ((40.0, 4.0), (0.0, 4.0))]
    passes = []
    for start, end in want:
        geo = [local.to_geodetic(*rows.to_enu(*p), 0.0)[:2] for p in (start, end)]
        passes.append(RowPass(start_wgs84=geo[0], end_wgs84=geo[1]))
    got = resolve_passes(tuple(passes) + (RowPass(start=(1.0, 2.0), end=(3.0, 4.0)),), site, rows)
    for (start, end), p in zip(want, got, strict=False):
        assert p.start == pytest.approx(start, abs=1e-3) and p.end == pytest.approx(end, abs=1e-3)
    assert got[-1].start == (1.0, 2.0) and got[-1].end == (3.0, 4.0)


def test_a_pass_needs_exactly_one_form_of_each_end(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text(
        "mission:\n  passes:\n    - {start: [0, 0], start_wgs84: [48.1, 11.5], "
        "end: [20, 0]}\n    - {end_wgs84: [95, 11.5], start: [0, 0]}\n"
    )
    with pytest.raises(ConfigError) as e:
        load_config(p)
    text = str(e.value)
    assert "mission.passes[0].start: give exactly one of start and start_wgs84" in text
    assert "mission.passes[1].end_wgs84: must be [lat -90..90" in text
    assert str(p) in text


def test_a_pass_against_the_row_direction_is_a_config_error_not_a_crash(tmp_path):
    # the planner's window runs along +s: such a pass met it with a window of negative
    # length and the loop died of "negative dimensions are not allowed"
    import dataclasses

    from mower_base.scenario import World, paper_scenario_path
    from mower_ctl.cli import main
    from mower_ctl.config import ConfigError, load_scenario
    from mower_ctl.config.control import RowPass
    from mower_ctl.navigate import drivable_passes
    from mower_ctl.sim import DEFAULT_CONFIG, SimRun

    there, back = RowPass(start=(0.0, 0.0), end=(20.0, 0.0)), RowPass(start=(20, 0), end=(2, 0))
    with pytest.raises(ConfigError, match=r"mission.passes\[1\]: must end further along"):
        drivable_passes((there, back), World())
    with pytest.raises(ConfigError, match="at least one pass"):
        drivable_passes((), World())
    sc = dataclasses.replace(
        load_scenario(paper_scenario_path("paper_field_1")), start=(20.0, 0.0), goal=(2.0, 0.0)
    )
    from mower_ctl.config import load_config

    with pytest.raises(ConfigError, match="s = 20.00 m to s = 2.00 m"):
        SimRun(sc, load_config(DEFAULT_CONFIG))
    f = tmp_path / "reverse.yaml"
    f.write_text("name: reverse\nplanner: paper_field\nstart: [20, 0]\ngoal: [2, 0]\n")
    assert main(["--sim", "--scenario", str(f)]) == 2


def test_progress_along_the_passes_and_a_mission_begun_again():
    from mower_base.messages import Pose2D
    from mower_ctl.config import Config
    from mower_ctl.navigate import Navigator, Pass

    rows = RowFrame((0.0, 0.0), 90.0)  # s along +x east
    passes = (Pass((0.0, 0.0), (10.0, 0.0)), Pass((2.0, 0.0), (8.0, 0.0)))
    nav = Navigator(Config(), rows, 3.0, passes)

    def pose(s_m: float) -> Pose2D:
        x, y = rows.to_enu(s_m, 0.0)
        return Pose2D(1.0, float(x), float(y), 0.0)

    assert nav.progress(None) is None
    p = nav.progress(pose(4.0))
    assert (p.pass_index, p.passes) == (0, 2)
    assert (p.done_m, p.left_m) == (pytest.approx(4.0), pytest.approx(12.0))
    assert nav.progress(pose(-3.0)).done_m == 0.0  # before the start: nothing done
    nav.pass_index = 1  # the second pass counts from its own start
    p = nav.progress(pose(5.0))
    assert (p.pass_index, p.done_m, p.left_m) == (1, pytest.approx(13.0), pytest.approx(3.0))
    nav.mission_done = True
    assert nav.progress(pose(8.0)).left_m == 0.0
    nav.restart()
    assert (nav.pass_index, nav.mission_done, nav.planner.field) == (0, False, None)
    assert nav.progress(pose(4.0)).done_m == pytest.approx(4.0)
