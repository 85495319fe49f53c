"""make install / make uninstall into a temporary DESTDIR (issue 7): the documented layout, the
installed controller runs, an edited configuration survives a second install and the uninstall.

One real install (a fresh venv, pip from the local wheel cache): about half a minute; a second
install: about as long.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PREFIX = "/opt/mower-ctl"

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")


def install_python() -> str:
    """The Makefile's default (/usr/bin/python3) when it can make a venv, else this Python."""
    sys_py = "/usr/bin/python3"
    ok = Path(sys_py).exists() and subprocess.run(
        [sys_py, "-c", "import ensurepip, venv"], capture_output=True
    ).returncode == 0
    return sys_py if ok else getattr(sys, "_base_executable", sys.executable)


def make(target: str, destdir: Path, **extra: str) -> subprocess.CompletedProcess[str]:
    args = ["make", "--no-print-directory", target, f"DESTDIR={destdir}",
            f"INSTALL_PYTHON={install_python()}", *(f"{k}={v}" for k, v in extra.items())]
    r = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


def manifest(dest: Path) -> list[tuple[str, str, str]]:
    text = (dest / PREFIX.lstrip("/") / "share/mower-ctl/manifest").read_text()
    return [tuple(ln.split(" ", 2)) for ln in text.splitlines()]  # type: ignore[misc]


def shipped_configs() -> dict[str, Path]:
    out = {f"etc/mower-ctl/{p.name}": p for p in sorted((ROOT / "config").glob("*.yaml"))}
    out |= {f"etc/mower-ctl/scenarios/{p.name}": p
            for p in sorted((ROOT / "config/scenarios").glob("*.yaml"))}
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
    for rel in ("etc/systemd/system/mower-ctl.service",
                "etc/systemd/system/mower-ctl-can0.service",
                "usr/lib/sysusers.d/mower-ctl.conf",
                "opt/mower-ctl/share/doc/mower-ctl/deploy.md",
                "opt/mower-ctl/share/mower-ctl/manifest",
                *shipped_configs()):
        assert (dest / rel).is_file(), rel
    for rel, src in shipped_configs().items():
        assert (dest / rel).read_bytes() == src.read_bytes(), rel
    assert (venv / "pyvenv.cfg").is_file() and (venv / "bin/mower-ctl").is_file()
    # the project is installed, not linked to the source tree
    site = list(venv.glob("lib/python3*/site-packages"))
    assert site and (site[0] / "mower_ctl/sdnotify.py").is_file()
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
    r = subprocess.run(["grep", "-rl", "--", str(dest), str(dest)], capture_output=True,
                       text=True)
    assert r.stdout == "", f"files still naming DESTDIR: {r.stdout[:1000]}"


def _a_config(dest: Path, tmp_path: Path) -> Path:
    vehicle = dest / "etc/mower-ctl/mower.yaml"
    if vehicle.exists():
        return vehicle
    cfg = tmp_path / "mower.yaml"
    cfg.write_text("planner: {}\n")
    return cfg


def test_installed_controller_runs_from_destdir(dest: Path, tmp_path: Path):
    venv = dest / PREFIX.lstrip("/") / "venv"
    py, exe = str(venv / "bin/python"), str(venv / "bin/mower-ctl")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run([py, exe, "check-config", str(_a_config(dest, tmp_path))],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "OK", r.stdout + r.stderr
    where = subprocess.run([py, "-c", "import mower_ctl; print(mower_ctl.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path, env=env)
    assert where.stdout.startswith(str(venv)), where.stdout + where.stderr
    scenario = dest / "etc/mower-ctl/scenarios/paper_sim_1.yaml"
    r = subprocess.run([py, exe, "plan", "--scenario", str(scenario), "--method", "improved",
                        "--json"], capture_output=True, text=True, cwd=tmp_path, env=env,
                       timeout=120)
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
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True,
                       cwd=tmp_path, timeout=120)
    if r.returncode != 0 and ("mount" in r.stderr or "unshare" in r.stderr):
        pytest.skip(f"no private mount namespace here: {r.stderr.strip()[:200]}")
    assert r.returncode == 0 and r.stdout.strip() == "OK", r.stdout + r.stderr


def test_reinstall_keeps_edited_config_and_uninstall_removes_the_rest(dest: Path):
    etc = dest / "etc/mower-ctl"
    edited = {etc / "can0.env": "CAN_BITRATE=250000\n",
              etc / "scenarios/paper_sim_2.yaml": "# my lane\n",
              dest / "etc/udev/rules.d/99-mower-ctl.rules": "# my adapters\n"}
    for path, extra in edited.items():
        path.write_text(path.read_text() + extra)
    mine = etc / "site.yaml"
    mine.write_text("operator: file\n")
    untouched = etc / "scenarios/paper_sim_1.yaml"

    r = make("install", dest)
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
    make("uninstall", dest)
    left = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert left == sorted(str(p.relative_to(dest)) for p in (*edited, mine))
    for kind, _, path in rows:
        if kind in ("file", "tree") or (kind == "config" and Path(dest, path.lstrip("/"))
                                        not in edited):
            assert not (dest / path.lstrip("/")).exists(), path
    assert not (dest / "opt").exists() and not (dest / "usr").exists()
    assert not (dest / "etc/systemd").exists()
