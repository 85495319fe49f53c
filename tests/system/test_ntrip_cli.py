"""``mower-ctl --sim --ntrip URL``: corrections from an outside caster (here one of ours on
127.0.0.1, paced on the wall clock); a caster that refuses the run from the start (401, an
unknown mountpoint) degrades it from the first tick and the receiver floats; bad usage."""

from __future__ import annotations

import json

import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.cli import main
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, SimRun, public
from sim_hw.ntrip_caster import SimCaster
from sim_hw.rig import Rig

pytestmark = pytest.mark.timeout(300)


@pytest.fixture
def caster():
    c = SimCaster(users={"rover": "pw-1"}, seed=2)
    c.start(rate_hz=10.0)  # lockstep runs a few times faster than the wall clock
    yield c
    c.close()


def test_sim_with_an_outside_caster(caster, tmp_path, monkeypatch):
    pw = tmp_path / "pw"
    pw.write_text("pw-1\n")
    monkeypatch.setenv("MOWER_NTRIP_PASSWORD_FILE", str(pw))
    out = tmp_path / "s.json"
    argv = ["--sim", "--ntrip", caster.url("rover"), "--duration", "6", "--summary-json", str(out)]
    main(argv)
    s = json.loads(out.read_text())
    assert caster.answers == {"streaming_v2": 1}
    assert {k for k, n in s["rtcm_frames"].items() if n > 0} == {"1005", "1077", "1087"}
    assert s["fix_time_s"] == {"rtk_fixed": pytest.approx(6.0, abs=0.1)}
    assert s["correction_age_max_s"] < 2.0
    assert s["ntrip"]["gga_sent"] >= 1 and caster.gga_received >= 1


@pytest.mark.parametrize(
    ("mount", "user", "word"),
    [("SIM", "intruder", "fail_unauthorized"), ("NOPE", "rover", "fail_unknown_mountpoint")],
)
def test_a_caster_that_refuses_degrades_from_the_start(caster, mount, user, word, tmp_path):
    cfg = load_config(DEFAULT_CONFIG)
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    r = SimRun(sc, cfg, ntrip_url=caster.url(user, mountpoint=mount), duration_s=12.0)
    s = public(r.run())
    (spell,) = s["degraded"]
    # from the controller's first tick (after the drives came up) to the end
    assert spell["t_s"] <= next(iter(r.trace))[0] and spell["end_s"] is None
    assert not any(row[2] for row in r.trace)  # the blade never ran
    float_after = Rig().gnss.rtk_float_after_s
    modes = [(c["t_s"], c["mode"]) for c in s["fix_changes"]]
    assert [m for _, m in modes] == ["rtk_fixed", "rtk_float"]
    assert modes[1][0] == pytest.approx(float_after, abs=0.03)
    assert s["ntrip"][word] >= 1 and s["rtcm_frames"] == {}
    assert s["correction_age_max_s"] is None


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["--sim", "--ntrip", "http://h/M"], "--ntrip: the scheme must be ntrip://"),
        (["--sim", "--ntrip", "ntrip://u:pw@h/M"], "--ntrip: no password in the URL"),
        (["--ntrip", "ntrip://u@h/M"], "--ntrip: simulation only"),
    ],
)
def test_bad_ntrip_flags_exit_2(argv, said, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    assert said in capsys.readouterr().err


def test_an_unreadable_password_file_exits_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MOWER_NTRIP_PASSWORD_FILE", str(tmp_path / "missing"))
    assert main(["--sim", "--ntrip", "ntrip://u@127.0.0.1:1/M"]) == 2
    assert "--ntrip: ntrip.password_file" in capsys.readouterr().err
