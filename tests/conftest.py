"""Which tests run on the wall clock (``realtime``): they start processes that run in real
time (a broker, a realtime robot, systemd in a container), or time sockets, threads and
sleeps. `make test` runs everything else on both cores (pytest-xdist) and then these alone,
one at a time, so that no lockstep run competes with a wall-clock deadline (tried two at a
time: test_vehicle_entry's vehicle runs lost their drives' heartbeats).

The first run distributes with ``--dist loadgroup``: the tests of a module that share one
module-scoped simulation carry ``pytest.mark.xdist_group(__name__)``, so one worker runs
them all and simulates it once (with ``--dist load`` each worker that got one of them ran
the fixture again; test_campaign's cluster test then ran its own campaign too). xdist hands
out the groups before the single tests (the groups of most tests first), which also starts
the long shared runs early."""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REALTIME = {
    "drivers/test_canbus.py",
    "drivers/test_lidar_flood.py",
    "drivers/test_lidar_udp.py",
    "drivers/test_ntrip_client.py",
    "drivers/test_serial_readers.py",
    "system/test_broker_access.py",
    "system/test_deploy_install.py",
    "system/test_deploy_units.py",
    "system/test_journal_priorities.py",
    "system/test_operator_broker.py",
    "system/test_recorder_crash.py",
    "system/test_sdnotify_run.py",
    "system/test_site_survey.py",
    "system/test_vehicle_entry.py",
    "system/test_vehicle_recording.py",
    "system/test_web_page.py",
    "unit/test_sdnotify.py",
    "unit/test_time_scale.py",
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        try:
            rel = Path(item.fspath).resolve().relative_to(HERE).as_posix()
        except ValueError:
            continue
        if rel in REALTIME:
            item.add_marker(pytest.mark.realtime)
