"""``mower-ctl campaign`` end to end: 3 orchards through the full lockstep simulation, the
same report with 1 and 2 local workers and on a Dask cluster of a scheduler and two worker
processes started here, bound to 127.0.0.1 only, without a dashboard.

Every run is capped at a few seconds of simulated time (``--sim-cap-s``) so the test stays
short: the orchards are drawn in full, the robot starts and drives into its first pass, and
what it measured by then must be the same wherever it ran.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mower_ctl.cli import main
from mower_ctl.mission.geomap import load_map

# the tests share the module's run: one worker takes them all (--dist loadgroup)
pytestmark = [pytest.mark.timeout(300), pytest.mark.xdist_group(__name__)]
ARGS = ["campaign", "--orchards", "3", "--seed", "11", "--sim-cap-s", "10", "--json"]
DASK = Path(sys.executable).with_name("dask")


def campaign(capsys, *extra: str) -> dict:
    assert main([*ARGS, *extra]) == 0
    rep = json.loads(capsys.readouterr().out)
    rep.pop("timing")  # wall time and engine: not a result
    return rep


@pytest.fixture(scope="module")
def local_report():
    return {}


def test_one_and_two_workers_give_the_same_report(capsys, local_report):
    one = campaign(capsys, "--workers", "1")
    two = campaign(capsys, "--workers", "2")
    assert one == two
    local_report["report"] = two
    assert [r["index"] for r in two["results"]] == [0, 1, 2]
    assert two["errors"] == 0, [r["error"] for r in two["results"]]
    for r in two["results"]:
        assert r["sim_time_s"] == pytest.approx(10.0, abs=0.05)  # ran to the cap
        assert r["reason"] == "block_not_done" and not r["success"]
        assert r["command"].startswith(f"mower-ctl campaign --seed 11 --index {r['index']} ")
        assert "--sim-cap-s 10" in r["command"]
        assert r["final_state"] in ("RUNNING", "PAUSED") and r["passes_planned"] >= 2
        assert 0 <= r["coverage_fraction"] < 0.5  # a long way to go (under crowns: float, no blade)
    assert two["success_rate"] == 0.0 and len(two["worst"]) == 3


def test_a_worst_cases_command_runs_that_orchard_again(capsys, local_report, tmp_path):
    if "report" not in local_report:
        local_report["report"] = campaign(capsys, "--workers", "2")
    worst = local_report["report"]["worst"][0]
    argv = shlex.split(worst["command"])
    assert argv[:2] == ["mower-ctl", "campaign"]
    assert main([*argv[1:], "--json", "--out", str(tmp_path)]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["campaign"]["indices"] == [worst["index"]]
    (one,) = again["results"]
    assert one == local_report["report"]["results"][worst["index"]]
    # --out: the report, and the orchard's map (a map the reader takes) and run summary
    assert json.loads((tmp_path / "report.json").read_text()) == again
    stem = tmp_path / "orchards" / f"{worst['index']:05d}"
    m = load_map(stem.with_suffix(".geojson"))
    assert len(m.rows) == one["orchard"]["lanes"] + 1
    summary = json.loads(stem.with_suffix(".json").read_text())
    assert summary["row_crossings"] == one["row_crossings"]
    assert summary["coverage_fraction"] == one["coverage_fraction"]


def _listening(pid: int) -> list[tuple[str, int]]:
    import psutil

    return [
        (c.laddr.ip, c.laddr.port)
        for c in psutil.Process(pid).net_connections(kind="inet")
        if c.status == psutil.CONN_LISTEN
    ]


@pytest.fixture
def cluster(tmp_path):
    pytest.importorskip("distributed")
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ)
    # --no-dashboard leaves the scheduler's HTTP routes (health, metrics) on 0.0.0.0:8787:
    # --dashboard-address puts them on loopback too (this test found it)
    common = ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
    procs = [
        subprocess.Popen(
            [
                str(DASK),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--scheduler-file",
                str(sched_file),
                *common,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )  # fmt: skip
    ]
    try:
        end = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < end:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for k in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        str(DASK),
                        "worker",
                        "--scheduler-file",
                        str(sched_file),
                        "--host",
                        "127.0.0.1",
                        "--no-nanny",
                        "--nthreads",
                        "1",
                        "--name",
                        f"w{k}",
                        *common,
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    env=env,
                )  # fmt: skip
            )
        from distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=60)
        yield address, procs
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_two_worker_cluster_gives_the_local_report(capsys, cluster, local_report):
    address, procs = cluster
    assert address.startswith("tcp://127.0.0.1:")
    for p in procs:  # scheduler and workers listen on loopback only, nothing else
        ports = _listening(p.pid)
        assert ports and all(ip == "127.0.0.1" for ip, _ in ports), ports
    remote = campaign(capsys, "--scheduler", address)
    if "report" not in local_report:
        local_report["report"] = campaign(capsys, "--workers", "2")
    assert remote == local_report["report"]


def test_bad_usage_is_exit_2(capsys, monkeypatch):
    from mower_ctl.campaign import engine

    # a refused connection is retried until the timeout (10 s): 1 s tells the same here
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(SystemExit) as e:
        main(["campaign", "--orchards", "0", "--seed", "1"])
    assert e.value.code == 2
    assert main(["campaign", "--orchards", "2", "--seed", "1", "--fault-mix", "fire=1"]) == 2
    assert "KIND one of" in capsys.readouterr().err
    assert main(["campaign", "--orchards", "2", "--seed", "1", "--config", "/nonexistent"]) == 2
    assert "/nonexistent" in capsys.readouterr().err
    nobody = ["--scheduler", "tcp://127.0.0.1:1"]  # nothing listens there
    assert main(["campaign", "--orchards", "2", "--seed", "1", *nobody, "--workers", "2"]) == 2
    assert main(["campaign", "--orchards", "2", "--seed", "1", *nobody]) == 2
    assert "--scheduler tcp://127.0.0.1:1" in capsys.readouterr().err
