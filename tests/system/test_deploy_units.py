"""The vehicle deployment files: systemd units, hardening, udev rules, sysusers (issue 7)."""

from __future__ import annotations

import ipaddress
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SYSTEMD = ROOT / "systemd"
UNIT = SYSTEMD / "mower-ctl.service"
CAN_UNIT = SYSTEMD / "mower-ctl-can0.service"
MAX_EXPOSURE = 2.0

needs_analyze = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed"
)


def unit_settings(path: Path) -> dict[str, list[str]]:
    """``Section.Key`` -> every value (systemd allows repeated keys)."""
    out: dict[str, list[str]] = {}
    section = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        out.setdefault(f"{section}.{key.strip()}", []).append(value.strip())
    return out


def one(settings: dict[str, list[str]], key: str) -> str:
    (value,) = settings[key]
    return value


@needs_analyze
def test_systemd_analyze_verify_accepts_the_units(tmp_path: Path):
    # verify insists that ExecStart= exists: point it at an executable that does.
    for u in (UNIT, CAN_UNIT):
        text = u.read_text().replace("/opt/mower-ctl/venv/bin/mower-ctl", sys.executable)
        (tmp_path / u.name).write_text(text)
    r = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", "mower-ctl.service", "mower-ctl-can0.service"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    ours = [ln for ln in (r.stdout + r.stderr).splitlines() if "mower-ctl" in ln]
    assert r.returncode == 0 and not ours, r.stdout + r.stderr


@needs_analyze
def test_verify_rejects_a_broken_unit(tmp_path: Path):
    """The verify test can fail: a misspelt setting is reported."""
    text = UNIT.read_text().replace("/opt/mower-ctl/venv/bin/mower-ctl", sys.executable)
    (tmp_path / "mower-ctl.service").write_text(text.replace("WatchdogSec=", "WatchdogSecs="))
    shutil.copy(CAN_UNIT, tmp_path)
    r = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", "mower-ctl.service"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "WatchdogSecs" in r.stdout + r.stderr


def exposure(unit: Path) -> float:
    r = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", unit.name],
        cwd=unit.parent,
        capture_output=True,
        text=True,
        timeout=60,
    )
    m = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", r.stdout)
    assert m, r.stdout + r.stderr
    return float(m.group(1))


@needs_analyze
def test_security_exposure_at_most_2():
    assert exposure(UNIT) <= MAX_EXPOSURE


@needs_analyze
def test_exposure_measure_is_real(tmp_path: Path):
    """Without its hardening the same service scores far worse (the parse is not vacuous)."""
    keep = ("Type=", "ExecStart=", "User=", "[Unit]", "[Service]", "[Install]", "WantedBy=")
    lines = [ln for ln in UNIT.read_text().splitlines() if ln.startswith(keep)]
    bare = tmp_path / "mower-ctl.service"
    bare.write_text("\n".join(lines) + "\n")
    assert exposure(bare) > 5.0


def test_service_settings():
    s = unit_settings(UNIT)
    assert one(s, "Service.Type") == "notify"
    assert one(s, "Service.NotifyAccess") == "main"
    assert one(s, "Service.Restart") == "on-failure"
    wd = one(s, "Service.WatchdogSec")
    assert wd.endswith("s") and 0.5 <= float(wd[:-1]) <= 5
    assert float(one(s, "Service.RestartSec").rstrip("s")) >= 1
    assert one(s, "Service.ExecStart") == (
        "/opt/mower-ctl/venv/bin/mower-ctl --config /etc/mower-ctl/mower.yaml"
    )
    assert one(s, "Service.User") == "mower" and "DynamicUser" not in str(s)
    assert one(s, "Service.SupplementaryGroups") == "dialout"
    assert one(s, "Service.CPUSchedulingPolicy") == "fifo"
    assert 1 <= int(one(s, "Service.CPUSchedulingPriority")) <= 89
    assert one(s, "Service.RestrictRealtime") == "no"
    assert one(s, "Service.CapabilityBoundingSet") == ""
    assert one(s, "Service.ProtectSystem") == "strict"
    assert one(s, "Service.NoNewPrivileges") == "yes"
    assert one(s, "Service.MemoryDenyWriteExecute") == "yes"
    assert one(s, "Service.DevicePolicy") == "closed"
    assert {"/dev/gnss rw", "/dev/imu rw"} <= set(s["Service.DeviceAllow"])
    assert set(one(s, "Service.RestrictAddressFamilies").split()) == {
        "AF_UNIX",
        "AF_INET",
        "AF_CAN",
        "AF_NETLINK",
    }
    assert one(s, "Service.IPAddressDeny") == "any"
    allow = set(one(s, "Service.IPAddressAllow").split())
    assert "localhost" in allow and len(allow) == 2
    (lidar_net,) = allow - {"localhost"}  # the LiDAR's network of the vehicle config
    net = ipaddress.ip_network(lidar_net)
    assert net.is_private and net.prefixlen == 24
    assert set(one(s, "Service.ReadWritePaths").split()) == {
        "/var/lib/mower-ctl",
        "/var/log/mower-ctl",
    }
    assert s["Service.SystemCallFilter"][0] == "@system-service"
    # the CAN link is up before the controller starts
    assert "mower-ctl-can0.service" in one(s, "Unit.Requires").split()
    assert "mower-ctl-can0.service" in one(s, "Unit.After").split()


def test_can_link_unit_and_its_defaults():
    s = unit_settings(CAN_UNIT)
    assert one(s, "Service.Type") == "oneshot" and one(s, "Service.RemainAfterExit") == "yes"
    starts = " ".join(s["Service.ExecStart"])
    assert "bitrate ${CAN_BITRATE}" in starts and "restart-ms ${CAN_RESTART_MS}" in starts
    assert starts.rstrip().endswith("up")
    assert "BindsTo" in str(s) and "mower-ctl.service" in one(s, "Unit.Before")
    env = dict(
        ln.split("=", 1)
        for ln in (SYSTEMD / "can0.env").read_text().splitlines()
        if ln and not ln.startswith("#")
    )
    assert env == {"CAN_BITRATE": "500000", "CAN_RESTART_MS": "100"}
    assert "CAN_BITRATE=500000" in one(s, "Service.Environment")


RULE_TOKEN = re.compile(r'\s*([A-Z_]+(?:\{[A-Za-z_]+\})?)\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*')


def udev_rules() -> list[dict[str, tuple[str, str]]]:
    rules = []
    for line in (SYSTEMD / "99-mower-ctl.rules").read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        rule: dict[str, tuple[str, str]] = {}
        for tok in line.split(","):
            m = RULE_TOKEN.fullmatch(tok)
            assert m, f"not a udev key/op/value: {tok!r}"
            rule[m.group(1)] = (m.group(2), m.group(3))
        rules.append(rule)
    return rules


def test_udev_rules_give_stable_names():
    by_name = {r["SYMLINK"][1]: r for r in udev_rules()}
    assert set(by_name) == {"gnss", "imu"}
    want = {"gnss": ("1546", "01a9"), "imu": ("1a86", "7523")}
    for name, (vid, pid) in want.items():
        r = by_name[name]
        assert r["SUBSYSTEM"] == ("==", "tty")
        assert r["ATTRS{idVendor}"] == ("==", vid) and r["ATTRS{idProduct}"] == ("==", pid)
        assert r["ATTRS{serial}"][0] == "=="
        assert r["SYMLINK"][0] == "+="
        assert r["GROUP"] == ("=", "dialout") and r["MODE"] == ("=", "0660")
    assert "udevadm info -a -n" in (SYSTEMD / "99-mower-ctl.rules").read_text()


@pytest.mark.skipif(shutil.which("systemd-sysusers") is None, reason="no systemd-sysusers")
def test_sysusers_creates_the_service_user(tmp_path: Path):
    etc = tmp_path / "etc"
    etc.mkdir()
    (etc / "passwd").write_text("root:x:0:0:root:/root:/bin/sh\n")
    (etc / "group").write_text("root:x:0:\ndialout:x:20:\n")
    for f in ("shadow", "gshadow"):
        (etc / f).write_text("")
    conf = tmp_path / "usr/lib/sysusers.d/mower-ctl.conf"
    conf.parent.mkdir(parents=True)
    shutil.copy(SYSTEMD / "mower-ctl.sysusers", conf)
    r = subprocess.run(
        ["systemd-sysusers", f"--root={tmp_path}"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    user = [
        ln.split(":") for ln in (etc / "passwd").read_text().splitlines() if ln.startswith("mower:")
    ]
    assert user and int(user[0][2]) < 1000 and user[0][6] == "/usr/sbin/nologin"
    dialout = [ln for ln in (etc / "group").read_text().splitlines() if ln.startswith("dialout:")]
    assert dialout[0].split(":")[3].split(",") == ["mower"]


MDWE_CHILD = """
import ctypes, mmap, sys
libc = ctypes.CDLL(None, use_errno=True)
if libc.prctl(65, 1, 0, 0, 0) != 0:  # PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN
    sys.exit(77)
try:
    mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
    sys.exit(3)  # the restriction is not in force
except OSError:
    pass
import can, filterpy.kalman, numpy, pymap3d, pynmea2, scipy.linalg, scipy.spatial, serial, yaml
from mower_ctl.cli import main
sys.exit(main(["plan", "--paper", "--method", "improved", "--json"]))
"""


def test_stack_runs_with_memory_deny_write_execute():
    """MemoryDenyWriteExecute=yes: the kernel's equivalent (prctl PR_SET_MDWE, Linux 6.3)."""
    r = subprocess.run(
        [sys.executable, "-c", MDWE_CHILD], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    if r.returncode == 77:
        pytest.skip("kernel without PR_SET_MDWE")
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.count('"success": true') == 6


RT_CHILD = """
import os, threading
status = open('/proc/self/status').read()
assert os.getuid() == 65534, os.getuid()
assert status.split('CapBnd:')[1].split()[0] == '0000000000000000'
policy = os.sched_getscheduler(0)
assert policy & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO, policy
assert os.sched_getparam(0).sched_priority == 40
seen = []
t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
t.start(); t.join()
assert seen == [os.SCHED_OTHER], seen
print('ok')
"""


def _can_set_fifo() -> bool:
    return os.geteuid() == 0 and all(shutil.which(t) for t in ("chrt", "setpriv"))


@pytest.mark.skipif(
    not _can_set_fifo() or not Path("/usr/bin/python3").exists(),
    reason="needs root, setpriv and /usr/bin/python3",
)
def test_realtime_policy_survives_dropping_every_capability():
    """What systemd does for CPUSchedulingPolicy=fifo + CPUSchedulingResetOnFork=yes with
    CapabilityBoundingSet= empty: set SCHED_FIFO as root, then drop the user and every
    capability, then exec. The loop keeps FIFO 40; threads it starts run SCHED_OTHER."""
    cmd = [
        "chrt",
        "--reset-on-fork",
        "--fifo",
        "40",
        "setpriv",
        "--reuid=65534",
        "--regid=65534",
        "--clear-groups",
        "--inh-caps=-all",
        "--bounding-set=-all",
        "--no-new-privs",
        "/usr/bin/python3",
        "-c",
        RT_CHILD,
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd="/")
    if r.returncode != 0 and "chrt" in r.stderr and "failed" in r.stderr:
        pytest.skip(f"this machine refuses SCHED_FIFO: {r.stderr.strip()}")
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


@pytest.mark.skipif(shutil.which("shellcheck") is None, reason="shellcheck is not installed")
def test_install_script_passes_shellcheck():
    r = subprocess.run(
        ["shellcheck", "-s", "sh", "-S", "warning", str(SYSTEMD / "install.sh")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stdout


@pytest.mark.skipif(shutil.which("shellcheck") is None, reason="shellcheck is not installed")
@pytest.mark.parametrize("script", ["hil/run_suite.sh", "hil/run_in_vm.sh", ".ci/run"])
def test_hil_and_ci_scripts_pass_shellcheck(script):
    path = SYSTEMD.parent / script
    r = subprocess.run(
        ["shellcheck", "-S", "warning", str(path)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stdout
