"""Run something in this machine's OS in a throwaway systemd-nspawn container (test helper)."""

from __future__ import annotations

import os
import shutil
import subprocess
import uuid
from pathlib import Path

import pytest


def nspawn(
    binds: dict[Path | str, str], args: list[str], timeout_s: float = 120.0
) -> subprocess.CompletedProcess[str]:
    """``systemd-nspawn -D / --volatile=yes`` (its own /etc, /run and /dev: nothing on this
    machine changes) running ``args``; ``binds``: file or directory -> path inside, read-only.
    Skips the calling test without root or systemd-nspawn."""
    if os.geteuid() != 0 or shutil.which("systemd-nspawn") is None:
        pytest.skip("needs root and systemd-nspawn (apt-get install systemd-container)")
    machine = f"mower-test-{uuid.uuid4().hex[:12]}"  # concurrent runs must not collide
    cmd = [
        "systemd-nspawn",
        "-q",
        "-D",
        "/",
        "--volatile=yes",
        "--register=no",
        "--keep-unit",
        f"--machine={machine}",
        "--console=pipe",
        *(f"--bind-ro={src}:{dst}" for src, dst in binds.items()),
        *args,
    ]
    env = {**os.environ, "SYSTEMD_COLORS": "0"}
    try:
        return subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout_s, env=env, cwd="/"
        )
    finally:  # nspawn leaves its (empty) propagation directory behind
        shutil.rmtree(f"/run/systemd/nspawn/propagate/{machine}", ignore_errors=True)
