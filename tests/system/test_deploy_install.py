"""make install / make uninstall into a temporary DESTDIR (issue 7): the documented layout, the
installed controller runs, an edited configuration survives a second install and the uninstall.

One real install (a fresh venv; pip reads the configured package index and reuses the local
wheel cache): about half a minute; the second install and the container run: about 25 s more.
MOWER_CTL_SKIP_INSTALL_TESTS=1 skips this module for a quick run.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.system.container import nspawn
from tests.vehicle_file import TEST_SITE, filled_vehicle_file

ROOT = Path(__file__).resolve().parents[2]
PREFIX = "/opt/mower-ctl"

pytestmark = [
    pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed"),
    pytest.mark.skipif(
        os.environ.get("MOWER_CTL_SKIP_INSTALL_TESTS") == "1",
        reason="MOWER_CTL_SKIP_INSTALL_TESTS=1 (a quick run)",
    ),
]


def install_python() -> str:
    """The Makefile's default (/usr/bin/python3) when it can make a venv, else this Python."""
    sys_py = "/usr/bin/python3"
    ok = (
        Path(sys_py).exists()
        and subprocess.run([sys_py, "-c", "import ensurepip, venv"], capture_output=True).returncode
        == 0
    )
    return sys_py if ok else getattr(sys, "_base_executable", sys.executable)


def make(target: str, destdir: Path, **extra: str) -> subprocess.CompletedProcess[str]:
    args = [
        "make",
        "--no-print-directory",
        target,
        f"DESTDIR={destdir}",
        f"INSTALL_PYTHON={install_python()}",
        *(f"{k}={v}" for k, v in extra.items()),
    ]
    # the test run's bytecode cache (make test: PYTHONPYCACHEPREFIX) is not the install's: its
    # venv keeps its own bytecode, compiled for its final place, as on the vehicle
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPYCACHEPREFIX"}
    r = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


def manifest(dest: Path) -> list[tuple[str, str, str]]:
    text = (dest / PREFIX.lstrip("/") / "share/mower-ctl/manifest").read_text()
    return [tuple(ln.split(" ", 2)) for ln in text.splitlines()]  # type: ignore[misc]


def shipped_configs() -> dict[str, Path]:
    out = {f"etc/mower-ctl/{p.name}": p for p in sorted((ROOT / "config").glob("*.yaml"))}
    out |= {
        f"etc/mower-ctl/scenarios/{p.name}": p
        for p in sorted((ROOT / "config/scenarios").glob("*.yaml"))
    }
    out["etc/mower-ctl/can0.env"] = ROOT / "systemd/can0.env"
    out["etc/udev/rules.d/99-mower-ctl.rules"] = ROOT / "systemd/99-mower-ctl.rules"
    return out


@pytest.fixture(scope="module")
def dest(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("destdir")
    make("install", d)
    return d


def test_layout(dest: Path):
    venv = dest / PREFIX.lstrip("/") / "venv"
    for rel in (
        "etc/systemd/system/mower-ctl.service",
        "etc/systemd/system/mower-ctl-can0.service",
        "etc/systemd/system/mower-ctl-web.service",
        "usr/lib/sysusers.d/mower-ctl.conf",
        "opt/mower-ctl/share/doc/mower-ctl/deploy.md",
        "opt/mower-ctl/share/doc/mower-ctl/operator.md",
        "opt/mower-ctl/share/mower-ctl/manifest",
        *shipped_configs(),
    ):
        assert (dest / rel).is_file(), rel
    for rel, src in shipped_configs().items():
        assert (dest / rel).read_bytes() == src.read_bytes(), rel
    for name in ("mower-ctl.conf", "mower-ctl.acl"):  # the broker's examples (docs/operator.md)
        installed = dest / "opt/mower-ctl/share/mower-ctl/mosquitto" / name
        assert installed.read_bytes() == (ROOT / "systemd/mosquitto" / name).read_bytes(), name
    assert (venv / "pyvenv.cfg").is_file() and (venv / "bin/mower-ctl").is_file()
    # the project is installed, not linked to the source tree
    site = list(venv.glob("lib/python3*/site-packages"))
    assert site and (site[0] / "mower_ctl/sdnotify.py").is_file()
    # with the operator's page (mower-ctl web): its files and the vendored MQTT client
    for rel in ("index.html", "app.js", "style.css", "vendor/mqtt/mqtt.min.js",
                "vendor/mqtt/LICENSE.md", "vendor/mqtt/SOURCE"):  # fmt: skip
        web = site[0] / "mower_ctl/web" / rel
        assert web.read_bytes() == (ROOT / "mower_ctl/web" / rel).read_bytes(), rel
    assert not list(site[0].glob("__editable__*")) and not list(site[0].glob("*.egg-link"))
    unit = (dest / "etc/systemd/system/mower-ctl.service").read_text()
    assert f"ExecStart={PREFIX}/venv/bin/mower-ctl --config /etc/mower-ctl/mower.yaml" in unit
    rows = manifest(dest)
    listed = {p for _, _, p in rows}
    assert f"{PREFIX}/venv" in listed and "/etc/systemd/system/mower-ctl.service" in listed
    assert all(("/" + rel) in listed for rel in shipped_configs())
    for kind, digest, path in rows:
        if kind == "config":
            assert hashlib.sha256((dest / path.lstrip("/")).read_bytes()).hexdigest() == digest


def test_venv_points_at_its_final_prefix(dest: Path):
    venv = dest / PREFIX.lstrip("/") / "venv"
    shebang = (venv / "bin/mower-ctl").read_text().splitlines()[0]
    assert shebang == f"#!{PREFIX}/venv/bin/python"
    r = subprocess.run(["grep", "-rl", "--", str(dest), str(dest)], capture_output=True, text=True)
    assert r.stdout == "", f"files still naming DESTDIR: {r.stdout[:1000]}"


def _a_config(dest: Path, tmp_path: Path) -> Path:
    """The installed vehicle file filled in as a site would (as installed it still holds
    its CHANGEME placeholders: test_installed_vehicle_file_waits_for_its_site)."""
    vehicle = dest / "etc/mower-ctl/mower.yaml"
    if vehicle.exists():
        return filled_vehicle_file(tmp_path, source=vehicle)
    cfg = tmp_path / "mower.yaml"
    cfg.write_text("planner: {}\n")
    return cfg


def test_installed_vehicle_file_waits_for_its_site(dest: Path, tmp_path: Path):
    venv = dest / PREFIX.lstrip("/") / "venv"
    vehicle = dest / "etc/mower-ctl/mower.yaml"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run(
        [str(venv / "bin/python"), str(venv / "bin/mower-ctl"), "check-config", str(vehicle)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    named = [line.split(": ")[1] for line in r.stdout.splitlines()]
    assert r.returncode == 2 and named == list(TEST_SITE), r.stdout + r.stderr


def test_installed_version_names_the_commit_recorded_at_install(dest: Path, tmp_path: Path):
    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(ROOT), *args], capture_output=True, text=True
        ).stdout.strip()

    head = git("rev-parse", "HEAD")
    if git("status", "--porcelain", "--untracked-files=no"):
        head += "+changes"
    venv = dest / PREFIX.lstrip("/") / "venv"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run(
        [str(venv / "bin/python"), str(venv / "bin/mower-ctl"), "--version"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith(f"commit {head} (recorded at make install)"), r.stdout


def test_installed_controller_runs_from_destdir(dest: Path, tmp_path: Path):
    venv = dest / PREFIX.lstrip("/") / "venv"
    py, exe = str(venv / "bin/python"), str(venv / "bin/mower-ctl")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run(
        [py, exe, "check-config", str(_a_config(dest, tmp_path))],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert r.returncode == 0 and r.stdout.strip() == "OK", r.stdout + r.stderr
    where = subprocess.run(
        [py, "-c", "import mower_ctl; print(mower_ctl.__file__)"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
    )
    assert where.stdout.startswith(str(venv)), where.stdout + where.stderr
    scenario = dest / "etc/mower-ctl/scenarios/paper_sim_1.yaml"
    r = subprocess.run(
        [py, exe, "plan", "--scenario", str(scenario), "--method", "improved", "--json"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert r.returncode == 0 and '"success": true' in r.stdout, r.stderr


def test_installed_script_runs_at_prefix(dest: Path, tmp_path: Path):
    """The tree as it will be on the vehicle: DESTDIR's PREFIX mounted at PREFIX (private mount
    namespace), the #! line taken as written."""
    cfg = _a_config(dest, tmp_path)
    script = (
        f"mount -t tmpfs tmpfs {Path(PREFIX).parent} && mkdir {PREFIX} && "
        f"mount --bind {dest}{PREFIX} {PREFIX} && "
        f"exec {PREFIX}/venv/bin/mower-ctl check-config {cfg}"
    )
    if shutil.which("unshare") is None:
        pytest.skip("no unshare")
    r = subprocess.run(
        ["unshare", "-m", "sh", "-c", script],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    if r.returncode != 0 and ("mount" in r.stderr or "unshare" in r.stderr):
        pytest.skip(f"no private mount namespace here: {r.stderr.strip()[:200]}")
    assert r.returncode == 0 and r.stdout.strip() == "OK", r.stdout + r.stderr


FAKE_LOOP = r"""
# Stands in for `mower-ctl --config ...` (the vehicle loop is wired by app.py): the same sd_notify
# calls through the installed mower_ctl.sdnotify, plus probes of what the sandbox allows.
import errno, faulthandler, grp, json, mmap, os, pwd, signal, socket, threading, time
faulthandler.enable()  # on the watchdog's SIGABRT: every thread's traceback into the journal
import numpy, scipy.linalg
from mower_ctl.sdnotify import ServiceLink

STATE, LOGS = "/var/lib/mower-ctl", "/var/log/mower-ctl"
runs = os.path.join(STATE, "runs")
run = int(open(runs).read()) + 1 if os.path.exists(runs) else 1
with open(runs, "w") as f:
    f.write(str(run))

def attempt(fn):
    try:
        fn()
        return "ok"
    except OSError as e:
        return errno.errorcode.get(e.errno, str(e.errno))

def write(path):
    return attempt(lambda: open(path, "w").close())

status = dict(ln.split(":\t", 1) for ln in open("/proc/self/status").read().splitlines()
              if ":\t" in ln)
thread_policy = []
t = threading.Thread(target=lambda: thread_policy.append(os.sched_getscheduler(0)))
t.start(); t.join()
probe = os.path.join(STATE, "umask-probe")
open(probe, "w").close()
a = numpy.random.default_rng(1).random((50, 50))
facts = {
    "user": pwd.getpwuid(os.getuid()).pw_name,
    "groups": sorted(grp.getgrgid(g).gr_name for g in os.getgroups()),
    "cap_eff": status["CapEff"].strip(), "cap_bnd": status["CapBnd"].strip(),
    "no_new_privs": status["NoNewPrivs"].strip(), "seccomp": status["Seccomp"].strip(),
    "policy": os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK,
    "priority": os.sched_getparam(0).sched_priority, "thread_policy": thread_policy[0],
    "raise_priority": attempt(lambda: os.sched_setscheduler(0, os.SCHED_FIFO,
                                                            os.sched_param(90))),
    "write_etc": write("/etc/mower-ctl/x"), "write_opt": write("/opt/mower-ctl/x"),
    "write_usr": write("/usr/x"),
    "write_state": write(os.path.join(STATE, "x")), "write_logs": write(os.path.join(LOGS, "x")),
    "state_mode": oct(os.stat(STATE).st_mode & 0o777),
    "file_mode": oct(os.stat(probe).st_mode & 0o777),
    "wx_mmap": attempt(lambda: mmap.mmap(-1, 4096, prot=7)),
    "af_packet": attempt(lambda: socket.socket(socket.AF_PACKET, socket.SOCK_RAW)),
    "af_inet6": attempt(lambda: socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)),
    "af_netlink": attempt(lambda: socket.socket(socket.AF_NETLINK, socket.SOCK_RAW)),
    "pid1_visible": os.path.exists("/proc/1/status"),
    "numpy": float(numpy.linalg.det(scipy.linalg.expm(a * 0.01))) > 0,
    "watchdog_usec": os.environ.get("WATCHDOG_USEC"),
}
u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
u.bind(("127.0.0.1", 0))
u.settimeout(2)
u.sendto(b"lidar", u.getsockname())
facts["udp_loopback"] = u.recv(16).decode()
with open(os.path.join(STATE, f"facts-{run}.json"), "w") as f:
    json.dump(facts, f)

stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
link = ServiceLink.from_env()
t0 = time.monotonic()
while not stop:
    now = time.monotonic()
    el = now - t0
    if run == 1 and el > 2.5:
        time.sleep(60)  # the loop hangs: no tick, no WATCHDOG=1; systemd must abort and restart
    up = el > 0.5
    link.tick(now, healthy=True, drives_enabled=up, sensors_fresh=up,
              status=f"RUNNING run {run}" if up else "INIT waiting for sensors")
    time.sleep(0.02)
link.stopping("STOPPING: drives disabled")
"""

CHECKER = """#!/bin/sh
show() { systemctl show mower-ctl.service -p NRestarts -p Result -p StatusText -p ActiveState \
    -p SubState -p ExecMainStatus -p WatchdogUSec -p Type; }
i=0
while [ $i -lt 120 ]; do
    [ "$(systemctl show -p StatusText --value mower-ctl.service)" = "RUNNING run 2" ] && break
    sleep 0.25; i=$((i+1))
done
show > /results/running.txt
systemctl stop mower-ctl.service
show > /results/stopped.txt
journalctl -u mower-ctl.service --no-pager -o cat > /results/journal.txt 2>&1
cp /var/lib/mower-ctl/facts-*.json /results/ 2>/dev/null
id mower > /results/id.txt 2>&1
systemctl poweroff --no-block
"""


def test_service_under_systemd_in_a_container(dest: Path, tmp_path: Path):
    """Boots this machine's systemd in a container (systemd-nspawn --volatile=yes) with the
    installed unit, sysusers file and venv; a stand-in loop (the real sd_notify calls) probes the
    sandbox. Checks: READY, STATUS in systemctl show, a stalled loop aborted by the watchdog and
    restarted, SIGTERM -> STOPPING -> clean stop, the user, RT policy, file system, sockets."""
    if os.geteuid() != 0 or shutil.which("systemd-nspawn") is None:
        pytest.skip("needs root and systemd-nspawn (apt-get install systemd-container)")
    stage = tmp_path / "stage"
    res = tmp_path / "results"
    for d in (stage, res, stage / "dropin"):
        d.mkdir(parents=True)
        d.chmod(0o755)
    (stage / "fake_loop.py").write_text(FAKE_LOOP)
    (stage / "checker.sh").write_text(CHECKER)
    (stage / "checker.sh").chmod(0o755)
    (stage / "can0.service").write_text(
        "[Unit]\nDescription=stand-in for can0 (no CAN in the container)\n"
        "[Service]\nType=oneshot\nRemainAfterExit=yes\nExecStart=/bin/true\n"
    )
    (stage / "dropin/test.conf").write_text(
        "[Service]\nExecStart=\n"
        "ExecStart=/opt/mower-ctl/venv/bin/python /opt/mower-ctl-test/fake_loop.py\n"
        "LimitCORE=0\n"
    )
    (stage / "checker.service").write_text(
        "[Unit]\nDescription=test checker\nWants=mower-ctl.service\n"
        "[Service]\nType=oneshot\nExecStart=/opt/mower-ctl-test/checker.sh\n"
    )
    unitdir = dest / "etc/systemd/system"
    binds = {
        f"{dest}{PREFIX}": PREFIX,
        str(stage): "/opt/mower-ctl-test",
        str(dest / "etc/mower-ctl"): "/etc/mower-ctl",
        str(unitdir / "mower-ctl.service"): "/etc/systemd/system/mower-ctl.service",
        str(stage / "can0.service"): "/etc/systemd/system/mower-ctl-can0.service",
        str(stage / "dropin"): "/etc/systemd/system/mower-ctl.service.d",
        str(stage / "checker.service"): "/etc/systemd/system/checker.service",
        str(dest / "usr/lib/sysusers.d/mower-ctl.conf"): "/etc/sysusers.d/mower-ctl.conf",
    }
    r = nspawn(
        binds,
        [f"--bind={res}:/results", "-b", "systemd.unit=checker.service", "systemd.firstboot=off"],
        timeout_s=180,
    )
    if not (res / "stopped.txt").exists():
        pytest.skip(f"the container did not boot here (rc {r.returncode}): {r.stderr[-500:]}")

    def show(name: str) -> dict[str, str]:
        return dict(ln.split("=", 1) for ln in (res / name).read_text().splitlines())

    journal = (res / "journal.txt").read_text()
    running, stopped = show("running.txt"), show("stopped.txt")
    diag = f"{running}\n{stopped}\n{journal[-3000:]}"
    assert running["StatusText"] == "RUNNING run 2", diag
    assert running["ActiveState"] == "active" and running["Type"] == "notify", diag
    assert running["WatchdogUSec"] in ("2s", "2000000"), diag
    assert running["NRestarts"] == "1", diag  # the stalled first run was restarted
    assert "Watchdog timeout" in journal and "SIGABRT" in journal, diag
    assert "Fatal Python error: Aborted" in journal and "fake_loop.py" in journal, diag
    assert stopped["ActiveState"] == "inactive" and stopped["Result"] == "success", diag
    assert stopped["StatusText"] == "STOPPING: drives disabled", diag

    facts = json.loads((res / "facts-2.json").read_text())
    assert facts["user"] == "mower" and "dialout" in facts["groups"], facts
    assert facts["cap_eff"] == facts["cap_bnd"] == "0000000000000000", facts
    assert facts["no_new_privs"] == "1" and facts["seccomp"] == "2", facts
    assert facts["policy"] == os.SCHED_FIFO and facts["priority"] == 40, facts
    assert facts["thread_policy"] == os.SCHED_OTHER, facts
    assert facts["raise_priority"] == "EPERM", facts
    assert facts["write_etc"] == facts["write_opt"] == facts["write_usr"] == "EROFS", facts
    assert facts["write_state"] == facts["write_logs"] == "ok", facts
    assert facts["state_mode"] == "0o700" and facts["file_mode"] == "0o600", facts
    assert facts["wx_mmap"] in ("EPERM", "EACCES"), facts
    assert facts["af_packet"] == facts["af_inet6"] == "EAFNOSUPPORT", facts
    assert facts["af_netlink"] == "ok" and facts["udp_loopback"] == "lidar", facts
    assert facts["pid1_visible"] is False and facts["numpy"] is True, facts
    assert facts["watchdog_usec"] == "2000000", facts


def test_reinstall_keeps_edited_config_and_uninstall_removes_the_rest(dest: Path):
    etc = dest / "etc/mower-ctl"
    edited = {
        etc / "can0.env": "CAN_BITRATE=250000\n",
        etc / "scenarios/paper_sim_2.yaml": "# my lane\n",
        dest / "etc/udev/rules.d/99-mower-ctl.rules": "# my adapters\n",
    }
    for path, extra in edited.items():
        path.write_text(path.read_text() + extra)
    mine = etc / "site.yaml"
    mine.write_text("operator: file\n")
    untouched = etc / "scenarios/paper_sim_1.yaml"
    # A file as an older release shipped it, never edited since: the manifest holds its hash.
    older = etc / "scenarios/paper_field_1.yaml"
    older.write_text("# as the previous release shipped it\n")
    mpath = dest / PREFIX.lstrip("/") / "share/mower-ctl/manifest"
    old_digest = hashlib.sha256(older.read_bytes()).hexdigest()
    older_path = "/" + str(older.relative_to(dest))
    mpath.write_text(
        "".join(
            f"config {old_digest} {p}\n" if p == older_path else f"{k} {h} {p}\n"
            for k, h, p in manifest(dest)
        )
    )

    r = make("install", dest)
    assert older.read_bytes() == (ROOT / "config/scenarios/paper_field_1.yaml").read_bytes()
    assert not older.with_name(older.name + ".dist").exists()
    for path, extra in edited.items():
        assert path.read_text().endswith(extra), path
        dist = path.with_name(path.name + ".dist")
        src = shipped_configs()[str(path.relative_to(dest))]
        assert dist.read_bytes() == src.read_bytes()
        assert f"kept edited {path}" in r.stdout
    assert not untouched.with_name(untouched.name + ".dist").exists()
    assert mine.read_text() == "operator: file\n"
    assert (dest / PREFIX.lstrip("/") / "venv/bin/mower-ctl").exists()

    rows = manifest(dest)
    # A failed install (here: no usable Python) leaves the previous manifest as it was.
    failed = subprocess.run(
        ["make", "--no-print-directory", "install", f"DESTDIR={dest}", "INSTALL_PYTHON=/bin/false"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert failed.returncode != 0 and manifest(dest) == rows

    make("uninstall", dest)
    left = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert left == sorted(str(p.relative_to(dest)) for p in (*edited, mine))
    for kind, _, path in rows:
        if kind in ("file", "tree") or (
            kind == "config" and Path(dest, path.lstrip("/")) not in edited
        ):
            assert not (dest / path.lstrip("/")).exists(), path
    assert not (dest / "opt").exists() and not (dest / "usr").exists()
    assert not (dest / "etc/systemd").exists()
