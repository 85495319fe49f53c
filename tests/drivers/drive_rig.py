"""A lockstep test rig: DriveSet on one bus object, SimDrives on others, a simulated clock.

Nothing is mocked: every frame crosses a python-can bus (``virtual``, or ``socketcan`` on the
vcan interface named by MOWER_VCAN). Time only moves when the rig advances it.
"""

from __future__ import annotations

import os
import time
import uuid
from dataclasses import replace
from typing import Any

import can

from drivers.canbus import open_bus
from drivers.drive_config import (
    CanBusConfig,
    ChannelConfig,
    DrivesConfig,
    NodeConfig,
    WheelConfig,
)
from drivers.motors import DriveSet
from mower_base.messages import WheelState
from sim_hw.drives import SimDrives
from sim_hw.vehicle import SkidSteerVehicle

VCAN = os.environ.get("MOWER_VCAN", "")

FAST = dict(
    controller_heartbeat_ms=20,
    drive_heartbeat_timeout_ms=100,
    drive_heartbeat_ms=20,
    consumer_heartbeat_ms=60,
    sdo_timeout_ms=50,
)


def bus_config(interface: str) -> CanBusConfig:
    if interface == "virtual":
        return CanBusConfig("virtual", f"t5-{uuid.uuid4().hex[:8]}", 500_000)
    return CanBusConfig("socketcan", VCAN, 500_000)


def zlac_config(interface: str = "virtual", **kw: Any) -> DrivesConfig:
    """The issue's example (two ZLAC8015D), with short timeouts."""
    return replace(DrivesConfig(), can=bus_config(interface), **{**FAST, **kw})


def cia402_config(interface: str = "virtual", **kw: Any) -> DrivesConfig:
    """Four geared single-motor CiA 402 drives, one per wheel."""
    wheels = ("front_left", "front_right", "rear_left", "rear_right")
    nodes = tuple(
        NodeConfig(10 + i, "cia402", {1: ChannelConfig(w, invert=w.endswith("_right"))})
        for i, w in enumerate(wheels)
    )
    return replace(
        DrivesConfig(),
        can=bus_config(interface),
        nodes=nodes,
        wheel=WheelConfig(radius_m=0.2, gear_ratio=30.0, counts_per_rev=2000),
        track_width_m=0.7,
        **{**FAST, **kw},
    )


class SimClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Rig:
    def __init__(self, cfg: DrivesConfig, *, dt_s: float = 0.002, **sim_kwargs: Any) -> None:
        self.cfg = cfg
        self.dt_s = dt_s
        self.clock = SimClock()
        self.sim = SimDrives(cfg, **sim_kwargs)
        self.bus = open_bus(cfg.can)
        self.socketcan = cfg.can.interface == "socketcan"
        self.ds = DriveSet.from_config(cfg, self.bus, clock=self.clock, sleep=self.advance)
        self.vehicle = SkidSteerVehicle(cfg.track_width_m)

    def advance(self, dt_s: float) -> None:
        if self.socketcan:
            time.sleep(0.0002)  # let the kernel deliver what was just sent
        self.sim.step(dt_s)
        self.vehicle.step_drives(dt_s, self.sim)
        self.clock.t += dt_s

    def run(
        self,
        seconds: float,
        left_mps: float | None = None,
        right_mps: float | None = None,
        *,
        tick_s: float = 0.01,
        controller: bool = True,
    ) -> list[WheelState]:
        """Run the controller loop (command + poll every tick) for ``seconds`` of sim time."""
        out: list[WheelState] = []
        end = self.clock.t + seconds - 1e-9
        next_tick = self.clock.t
        while self.clock.t < end:
            if controller and self.clock.t >= next_tick - 1e-9:
                if left_mps is not None and right_mps is not None:
                    self.ds.command(left_mps, right_mps)
                out.extend(self.ds.poll(self.clock.t))
                next_tick += tick_s
            self.advance(self.dt_s)
        return out

    def close(self) -> None:
        self.sim.shutdown()
        self.bus.shutdown()


def sniffer(cfg: DrivesConfig) -> can.BusABC:
    return open_bus(cfg.can)


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        out.append(msg)
    return out
