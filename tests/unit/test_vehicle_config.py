"""A vehicle's configuration has no silent defaults and no placeholder left
(mower_ctl/config/vehicle.py): the vehicle entry and ``check-config --vehicle`` refuse a file
without its site and mission, any ``check-config`` refuses a ``CHANGEME``, each key named."""

from __future__ import annotations

import yaml

from mower_ctl.cli import main
from mower_ctl.config import CONFIG_DIR, Config, load_config
from mower_ctl.config.vehicle import VEHICLE_REQUIRED, placeholder_keys
from tests.vehicle_file import SHIPPED_VEHICLE, TEST_SITE, filled_vehicle_file

DRIVES_ONLY = "drives:\n  can: {interface: virtual, channel: vehicle-config-test}\n"


def test_a_vehicle_file_with_only_drives_is_refused_naming_each_missing_key(tmp_path, capfd):
    p = tmp_path / "drives.yaml"
    p.write_text(DRIVES_ONLY)
    assert main(["--config", str(p)]) == 2  # the vehicle entry, before any device opens
    out, err = capfd.readouterr()
    for key in VEHICLE_REQUIRED:
        assert f"{p}: {key}: is required in a vehicle's configuration" in err, key
    assert "Traceback" not in out + err
    assert main(["check-config", "--vehicle", str(p)]) == 2
    out, _ = capfd.readouterr()
    assert sum(line.startswith(f"{p}: ") for line in out.splitlines()) == len(VEHICLE_REQUIRED)
    # the simulation's defaults stay: a plain check (and --sim) takes the same file
    assert main(["check-config", str(p)]) == 0
    assert capfd.readouterr().out.strip() == "OK"
    assert load_config(p).site == Config().site


def test_a_missing_key_is_named_beside_the_other_problems(tmp_path, capfd):
    raw = yaml.safe_load((CONFIG_DIR / "hil.yaml").read_text())
    del raw["site"]["row_bearing_deg"]
    raw["safety"] = {"lidar_timeout_s": -1}
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump(raw))
    assert main(["check-config", "--vehicle", str(p)]) == 2
    lines = capfd.readouterr().out.splitlines()
    assert lines == [
        f"{p}: site.row_bearing_deg: is required in a vehicle's configuration (no default "
        "site or mission; docs/deploy.md, step 5)",
        f"{p}: safety.lidar_timeout_s: must be > 0 and <= 10 (got -1)",
    ]


def test_the_shipped_vehicle_file_fails_until_every_placeholder_is_set(tmp_path, capfd):
    assert main(["check-config", str(SHIPPED_VEHICLE)]) == 2
    out = capfd.readouterr().out
    named = [line.split(": ")[1] for line in out.splitlines()]
    assert named == list(TEST_SITE)  # each placeholder once, in file order, nothing else
    assert all("still the placeholder CHANGEME" in line for line in out.splitlines())
    filled = filled_vehicle_file(tmp_path)
    assert main(["check-config", "--vehicle", str(filled)]) == 0
    assert capfd.readouterr().out.strip() == "OK"
    cfg = load_config(filled, vehicle=True)
    assert cfg.site.datum.lat_deg == 36.2 and cfg.mission.passes[0].end == (20.0, 0.0)
    assert cfg.lidar.mount.z_m == 0.9 and cfg.operator.broker_url == ""
    # one placeholder left is named alone
    raw = yaml.safe_load(filled.read_text())
    raw["site"]["datum"]["alt_m"] = "CHANGEME"
    raw["gnss"]["port"] = "/dev/CHANGEME"  # a string field: valid text, still a placeholder
    filled.write_text(yaml.safe_dump(raw))
    assert main(["--config", str(filled)]) == 2
    err = capfd.readouterr().err.splitlines()
    assert [line.split(": ")[1] for line in err] == ["gnss.port", "site.datum.alt_m"]


def test_placeholder_keys_walk_mappings_and_lists():
    data = {"a": {"b": "CHANGEME", "c": 1}, "l": [{"x": "CHANGEME"}, "ok", "my-CHANGEME"]}
    assert placeholder_keys(data) == ["a.b", "l[0].x", "l[2]"]
    assert placeholder_keys(None) == [] and placeholder_keys("CHANGEME") == [""]


def test_the_shipped_hil_and_sim_files_need_no_filling():
    load_config(CONFIG_DIR / "hil.yaml", vehicle=True)  # gives its site and mission
    assert placeholder_keys(yaml.safe_load((CONFIG_DIR / "sim.yaml").read_text())) == []
