"""The vehicle deployment files: systemd units, hardening, udev rules, sysusers (issues 7, 14)."""

from __future__ import annotations

import ipaddress
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mower_ctl.config import load_config
from tests.system.container import nspawn
from tests.vehicle_file import filled_vehicle_file

ROOT = Path(__file__).resolve().parents[2]
SYSTEMD = ROOT / "systemd"
UNIT = SYSTEMD / "mower-ctl.service"
CAN_UNIT = SYSTEMD / "mower-ctl-can0.service"
WEB_UNIT = SYSTEMD / "mower-ctl-web.service"
RULES = SYSTEMD / "99-mower-ctl.rules"
DEPLOY_MD = ROOT / "docs" / "deploy.md"
VEHICLE = load_config(filled_vehicle_file(), vehicle=True)  # config/mower.yaml, filled in
MAX_EXPOSURE = 1.7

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
    for u in (UNIT, CAN_UNIT, WEB_UNIT):
        text = u.read_text().replace("/opt/mower-ctl/venv/bin/mower-ctl", sys.executable)
        (tmp_path / u.name).write_text(text)
    r = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", UNIT.name, CAN_UNIT.name, WEB_UNIT.name],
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


def security(unit: Path, root: Path | None = None) -> str:
    """``systemd-analyze security --offline=yes`` of a unit file, or of the unit installed
    below ``root`` (etc/systemd/system, with its drop-ins)."""
    cmd = ["systemd-analyze", "security", "--offline=yes"]
    if root is not None:
        cmd.append(f"--root={root}")
    r = subprocess.run(
        [*cmd, unit.name], cwd=unit.parent, capture_output=True, text=True, timeout=60
    )
    return r.stdout + r.stderr


def exposure(unit: Path, root: Path | None = None) -> float:
    out = security(unit, root)
    m = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", out)
    assert m, out
    return float(m.group(1))


def assessed(out: str, setting: str) -> str:
    """The description systemd-analyze security gives one setting (``DeviceAllow=``)."""
    (line,) = [ln for ln in out.splitlines() if ln[2:].startswith(setting + " ")]
    return line[2:].removeprefix(setting).strip()


@needs_analyze
def test_security_exposure_at_most_1_7():
    assert exposure(UNIT) <= MAX_EXPOSURE


@needs_analyze
def test_the_page_server_is_confined_to_its_port_and_the_private_ranges():
    """mower-ctl-web.service: no device, no write, one TCP port, the LAN's private ranges."""
    assert exposure(WEB_UNIT) <= MAX_EXPOSURE
    settings = unit_settings(WEB_UNIT)
    assert one(settings, "Service.SocketBindAllow") == "tcp:8080"
    assert one(settings, "Service.IPAddressDeny") == "any"
    allowed = one(settings, "Service.IPAddressAllow").split()
    assert "localhost" in allowed and not any(a in ("any", "0.0.0.0/0") for a in allowed)
    assert one(settings, "Service.User") == "mower"
    assert one(settings, "Service.PrivateDevices") == "yes"


@needs_analyze
def test_security_sees_only_the_two_serial_ports_and_the_lidar():
    """What systemd itself makes of the device and IP lists: the two udev names (and the RTC,
    read-only, that ProtectClock= adds), no char-ttyACM/char-ttyUSB class; an IP allow list
    with an address beside localhost."""
    out = security(UNIT)
    devices = assessed(out, "DeviceAllow=")
    assert devices.startswith("Service has a device ACL with some special devices:"), devices
    acl = set(devices.split(":", 1)[1].split()[:-1])  # the last word is the exposure
    assert acl == {"char-rtc:r", "/dev/gnss:rw", "/dev/imu:rw"}, devices
    assert "non-localhost entries" in assessed(out, "IPAddressDeny=")


def documented_lidar_dropin() -> str:
    """The drop-in that docs/deploy.md gives for a LiDAR at another address (section 5)."""
    after = DEPLOY_MD.read_text().split("<!-- lidar-dropin -->", 1)[1]
    m = re.match(r"\s*```ini\n(.*?)```", after, re.S)
    assert m, "docs/deploy.md: no ```ini block after <!-- lidar-dropin -->"
    return m.group(1)


def install_below(root: Path, dropin: str | None = None) -> Path:
    unitdir = root / "etc/systemd/system"
    unitdir.mkdir(parents=True)
    shutil.copy(UNIT, unitdir)
    if dropin is not None:
        (unitdir / "mower-ctl.service.d").mkdir()
        (unitdir / "mower-ctl.service.d/lidar.conf").write_text(dropin)
    return unitdir / UNIT.name


@needs_analyze
def test_documented_lidar_dropin_keeps_the_exposure(tmp_path: Path):
    shipped = install_below(tmp_path / "shipped")
    assert exposure(shipped, tmp_path / "shipped") <= MAX_EXPOSURE
    unit = install_below(tmp_path / "site", documented_lidar_dropin())
    out = security(unit, tmp_path / "site")
    assert "non-localhost entries" in assessed(out, "IPAddressDeny=")
    assert exposure(unit, tmp_path / "site") <= MAX_EXPOSURE
    # The reset in the drop-in works: an allow list of localhost alone is seen as one.
    unit = install_below(
        tmp_path / "local", "[Service]\nIPAddressAllow=\nIPAddressAllow=localhost\n"
    )
    assert "only localhost entries" in assessed(
        security(unit, tmp_path / "local"), "IPAddressDeny="
    )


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
    # a run that ended in FAULT (exit 1) or a bad configuration (2) is not restarted: the
    # operator must look (mower_base.cmdline's exit codes)
    from mower_base import cmdline

    assert one(s, "Service.RestartPreventExitStatus").split() == [
        str(cmdline.EXIT_RUN_FAILED),
        str(cmdline.EXIT_BAD_USAGE),
    ]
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
    # Only the two serial ports the vehicle configuration opens, by their udev names.
    assert sorted(s["Service.DeviceAllow"]) == ["/dev/gnss rw", "/dev/imu rw"]
    assert (VEHICLE.gnss.port, VEHICLE.imu.port) == ("/dev/gnss", "/dev/imu")
    assert set(one(s, "Service.RestrictAddressFamilies").split()) == {
        "AF_UNIX",
        "AF_INET",
        "AF_CAN",
        "AF_NETLINK",
    }
    # IP only with localhost and the one LiDAR the vehicle configuration accepts packets from.
    assert one(s, "Service.IPAddressDeny") == "any"
    allow = one(s, "Service.IPAddressAllow").split()
    assert allow == ["localhost", VEHICLE.lidar.source_address]
    assert ipaddress.ip_address(allow[1]).is_private
    # The only socket bound: the LiDAR's data port (no position port in the vehicle config).
    assert one(s, "Service.SocketBindDeny") == "any"
    assert s["Service.SocketBindAllow"] == [f"udp:{VEHICLE.lidar.bind_port}"] == ["udp:2368"]
    assert VEHICLE.lidar.position_port is None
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
    by_name = {r["SYMLINK"][1]: r for r in udev_rules() if "SYMLINK" in r}
    assert set(by_name) == {"gnss", "imu"}
    want = {"gnss": ("1546", "01a9"), "imu": ("1a86", "7523")}
    for name, (vid, pid) in want.items():
        r = by_name[name]
        assert r["SUBSYSTEM"] == ("==", "tty")
        assert r["ATTRS{idVendor}"] == ("==", vid) and r["ATTRS{idProduct}"] == ("==", pid)
        assert r["ATTRS{serial}"][0] == "=="
        assert r["SYMLINK"][0] == "+="
        assert r["GROUP"] == ("=", "dialout") and r["MODE"] == ("=", "0660")
        assert r["ENV{MOWER_CTL_DEVICE}"] == ("=", name)
    assert "udevadm info -a -n" in RULES.read_text()
    # The restart on (re)plugging, for those two devices only, on "add" only.
    (restart,) = [r for r in udev_rules() if "RUN" in r]
    assert restart == {
        "ACTION": ("==", "add"),
        "SUBSYSTEM": ("==", "tty"),
        "ENV{MOWER_CTL_DEVICE}": ("==", "?*"),
        "RUN": ("+=", "/usr/bin/systemctl --no-block try-restart mower-ctl.service"),
    }


# ---------------------------------------------------------------- as systemd and udev read them


SHOW = """#!/bin/sh
p="-p DevicePolicy -p DeviceAllow -p IPAddressAllow -p IPAddressDeny"
p="$p -p SocketBindAllow -p SocketBindDeny"
systemctl show mower-ctl.service $p > /results/shipped.txt 2>&1
mkdir -p /etc/systemd/system/mower-ctl.service.d
cp /opt/mower-units-test/lidar.conf /etc/systemd/system/mower-ctl.service.d/
systemctl daemon-reload
systemctl show mower-ctl.service $p > /results/site.txt 2>&1
systemctl poweroff --no-block
"""


def test_unit_and_documented_dropin_as_systemd_loads_them(tmp_path: Path):
    """Boots systemd in a container with the shipped unit, then adds the drop-in of
    docs/deploy.md: ``systemctl show`` gives the lists in force (systemd's parser, its
    resolution of localhost, the drop-in's resets). Enforcement needs the vehicle's kernel and
    cgroups (docs/deploy.md, section 10)."""
    stage, res = tmp_path / "stage", tmp_path / "results"
    for d in (stage, res):
        d.mkdir()
        d.chmod(0o777)
    (stage / "show.sh").write_text(SHOW)
    (stage / "show.sh").chmod(0o755)
    (stage / "lidar.conf").write_text(documented_lidar_dropin())
    (stage / "show.service").write_text(
        "[Service]\nType=oneshot\nExecStart=/opt/mower-units-test/show.sh\n"
    )
    r = nspawn(
        {
            stage: "/opt/mower-units-test",
            UNIT: "/etc/systemd/system/mower-ctl.service",
            stage / "show.service": "/etc/systemd/system/show.service",
        },
        [f"--bind={res}:/results", "-b", "systemd.unit=show.service", "systemd.firstboot=off"],
    )
    if not (res / "site.txt").exists():
        pytest.skip(f"the container did not boot here (rc {r.returncode}): {r.stderr[-500:]}")

    def show(name: str) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {}
        for ln in (res / name).read_text().splitlines():
            key, _, value = ln.partition("=")
            out.setdefault(key, []).append(value)
        return out

    shipped, site = show("shipped.txt"), show("site.txt")
    for s in (shipped, site):
        assert s["DevicePolicy"] == ["closed"], s
        assert sorted(s["DeviceAllow"]) == ["/dev/gnss rw", "/dev/imu rw", "char-rtc r"], s
        assert set(s["IPAddressDeny"][0].split()) == {"0.0.0.0/0", "::/0"}, s
        assert s["SocketBindDeny"] == ["any"], s
    lo = {"127.0.0.0/8", "::1/128"}
    assert set(shipped["IPAddressAllow"][0].split()) == lo | {
        f"{VEHICLE.lidar.source_address}/32"
    }, shipped
    # the drop-in's own LiDAR address, as docs/deploy.md gives it
    documented = [
        ln.split("=", 1)[1].split()
        for ln in documented_lidar_dropin().splitlines()
        if ln.startswith("IPAddressAllow=")
    ][-1]  # after the empty assignment that resets the list
    assert documented[0] == "localhost" and len(documented) == 2
    assert set(site["IPAddressAllow"][0].split()) == lo | {f"{documented[1]}/32"}, site
    # systemd 252 prints a rule as "udp2368"; newer ones as "udp:2368"
    ports = {v.replace(":", "") for v in shipped["SocketBindAllow"]}
    assert ports == {"udp2368"}, shipped
    assert {v.replace(":", "") for v in site["SocketBindAllow"]} == {"udp2368", "udp8308"}, site


def _a_tty() -> str:
    for name in ("tty5", "tty1", "tty0", "console", "ptmx"):
        if (Path("/sys/class/tty") / name).exists():
            return name
    pytest.skip("no tty device in /sys/class/tty")


@pytest.mark.skipif(shutil.which("udevadm") is None, reason="udevadm is not installed (udev)")
@pytest.mark.parametrize("name", ["gnss", "imu"])
def test_udev_names_the_device_and_restarts_the_service_on_add_only(tmp_path: Path, name: str):
    """udev's own rule engine (``udevadm test``, in a container so that nothing here changes)
    on the shipped rules, with one rule's USB match replaced by a tty this machine has: the
    symlink, the marker, and the restart command for an "add" event and for no other."""
    tty = _a_tty()
    usb = {"gnss": "ttyACM", "imu": "ttyUSB"}[name]
    text, n = re.subn(
        rf'KERNEL=="{usb}\[0-9\]\*", ATTRS\{{idVendor\}}=="\w+", ATTRS\{{idProduct\}}=="\w+", '
        r'ATTRS\{serial\}=="[^"]*"',
        f'KERNEL=="{tty}"',
        RULES.read_text(),
    )
    assert n == 1
    rules = tmp_path / "99-mower-ctl.rules"
    rules.write_text(text)
    out = {}
    for action in ("add", "change"):
        r = nspawn(
            {rules: "/etc/udev/rules.d/99-mower-ctl.rules"},
            ["udevadm", "test", f"--action={action}", f"/sys/class/tty/{tty}"],
        )
        out[action] = r.stdout + r.stderr
        if "DEVPATH=" not in out[action]:
            pytest.skip(f"udevadm test did not run in the container: {out[action][-500:]}")
    restart = "run: '/usr/bin/systemctl --no-block try-restart mower-ctl.service'"
    for action in ("add", "change"):
        assert f"DEVLINKS=/dev/{name}" in out[action] and f"MOWER_CTL_DEVICE={name}" in out[action]
    assert restart in out["add"], out["add"]
    assert "run: " not in out["change"], out["change"]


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
