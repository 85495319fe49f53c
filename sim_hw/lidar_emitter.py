"""Simulated VLP-16: casts every beam of every firing into the world, sends real packets.

Packet ``i`` starts at sim time ``i * 1.327104 ms`` (single return; half that in dual mode);
its block ``b`` fires at ``+ b * 110.592 us`` (dual: column ``b // 2``), when the head points
at ``start_azimuth + 360 deg * rpm / 60 * t``. Block azimuths are quantized to 0.01 deg as
the packet carries them, and every slot's ray is cast along exactly the azimuth the decoder
reconstructs (:func:`drivers.vlp16.slot_azimuths_deg`), from the beam's own origin (the
sensor centre plus its vertical offset), so the only differences between the world and the
decoded points are the configured range noise and the 2 mm distance quantization.

``render(t_from, t_to, pose)`` is pure (returns the packet bytes); ``step`` also sends them
to the UDP target (127.0.0.1:2368 by default). ``run_realtime`` paces ``step`` by a clock.
One pose per call: the lockstep simulator calls ``step`` every tick with the current pose.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from drivers import vlp16
from sim_hw.world import KIND_NONE, OrchardWorld

log = logging.getLogger(__name__)

ArrayOrFloat = np.ndarray | float
RANGE_NOISE_M = 0.01  # white noise of each range (1 sigma); the rig's default (sim_hw/rig.py)


class _PacketPoses(NamedTuple):
    """Per packet: sensor position (3, n) and rotation sensor -> ENU (3, 3, n)."""

    pos_m: np.ndarray
    rot: np.ndarray


@dataclass(frozen=True, slots=True)
class SensorPose:
    """The LiDAR's true pose in ENU: position and ZYX Euler angles (yaw CCW from east)."""

    x_m: float
    y_m: float
    z_m: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0

    @classmethod
    def from_vehicle(
        cls,
        x_m: float,
        y_m: float,
        z_m: float,
        yaw_rad: float,
        mount: object,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
    ) -> SensorPose:
        """The sensor pose of a vehicle at ENU (x, y, z of its ground contact, roll, pitch, yaw)
        with the LiDAR mounted at ``mount`` (x_m, y_m, z_m, roll_deg, pitch_deg, yaw_deg)."""
        body = _rot(roll_rad, pitch_rad, yaw_rad)
        m = _rot(
            math.radians(mount.roll_deg),  # type: ignore[attr-defined]
            math.radians(mount.pitch_deg),  # type: ignore[attr-defined]
            math.radians(mount.yaw_deg),  # type: ignore[attr-defined]
        )
        t = np.array([mount.x_m, mount.y_m, mount.z_m])  # type: ignore[attr-defined]
        p = np.array([x_m, y_m, z_m]) + body @ t
        r = body @ m
        # back to ZYX angles (pitch within +-90 deg)
        pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
        return cls(float(p[0]), float(p[1]), float(p[2]), roll, pitch, yaw)

    def rotation(self) -> np.ndarray:
        """Sensor frame (x fwd, y left, z up) -> ENU: R = Rz(yaw) Ry(pitch) Rx(roll)."""
        return _rot(self.roll_rad, self.pitch_rad, self.yaw_rad)


def _rot(roll: ArrayOrFloat, pitch: ArrayOrFloat, yaw: ArrayOrFloat) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): (3, 3), or (3, 3, n) for (n,) angle arrays."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _intensity_by_kind(world: OrchardWorld) -> np.ndarray:
    """Lookup table: reflectivity of each kind of surface (0 = nothing hit)."""
    lut = np.zeros(256, dtype=np.uint8)
    for k, v in world.INTENSITY.items():
        lut[k] = v
    return lut


class LidarEmitter:
    """The simulated sensor; ``target`` must be a loopback address in tests and simulation."""

    def __init__(
        self,
        world: OrchardWorld,
        *,
        target: tuple[str, int] = ("127.0.0.1", 2368),
        source: tuple[str, int] = ("127.0.0.1", 0),
        rpm: float = 600.0,
        model: str = "VLP16",
        return_mode: vlp16.ReturnMode | int = vlp16.ReturnMode.STRONGEST,
        range_noise_m: float = RANGE_NOISE_M,
        max_range_m: float = 100.0,
        start_azimuth_deg: float = 0.0,
        device_clock_offset_s: float = 0.0,
        seed: int = 0,
        send: bool = True,
    ) -> None:
        if not 0 < max_range_m <= vlp16.MAX_ENCODED_DISTANCE_M:
            raise ValueError(f"max_range_m must be in (0, {vlp16.MAX_ENCODED_DISTANCE_M:.1f}]")
        self.world = world
        self.target = target
        self.rpm = float(rpm)
        self.model = model
        self.return_mode = vlp16.ReturnMode(int(return_mode))
        self.dual = self.return_mode == vlp16.ReturnMode.DUAL
        self.packet_time_s = vlp16.PACKET_TIME_DUAL_S if self.dual else vlp16.PACKET_TIME_SINGLE_S
        self.range_noise_m = float(range_noise_m)
        self.max_range_m = float(max_range_m)
        self.start_azimuth_deg = float(start_azimuth_deg)
        self.device_clock_offset_s = float(device_clock_offset_s)
        self._rng = np.random.default_rng(seed)
        bt = vlp16.beam_table(model)
        w = np.radians(bt.elevation_deg)
        self._cos_w = np.tile(np.cos(w), 2)  # per slot 0..31
        self._sin_w = np.tile(np.sin(w), 2)
        self._offset = np.tile(bt.vertical_offset_m, 2)
        # fraction of the block-to-block azimuth step reached by each slot (as the decoder has it)
        self._slot_fraction = vlp16.slot_time_offsets_s(False)[0] / vlp16.BLOCK_TIME_S
        cols = np.arange(vlp16.BLOCKS_PER_PACKET) // (2 if self.dual else 1)
        self._block_t = cols * vlp16.BLOCK_TIME_S
        self.next_packet = 0
        self.packets_sent = 0
        self.blind = False  # a covered or failed laser: packets go on, every return is zero
        self.copies = 1  # each packet sent this often (a flood from the sensor's address)
        self._sock: socket.socket | None = None
        if send:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.bind(source)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> LidarEmitter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ rendering

    def packet_times(self, t_from: float, t_to: float) -> np.ndarray:
        """Indices of the packets starting in [t_from, t_to) not yet rendered."""
        i0 = max(self.next_packet, math.ceil(t_from / self.packet_time_s - 1e-9))
        i1 = math.ceil(t_to / self.packet_time_s - 1e-9)
        return np.arange(i0, max(i0, i1), dtype=np.int64)

    def render(
        self, t_from: float, t_to: float, pose: SensorPose, pose_to: SensorPose | None = None
    ) -> bytes:
        """The packets starting in [t_from, t_to) seen from ``pose`` (advances the schedule).

        With ``pose_to`` the sensor moves: each packet is cast from the pose interpolated
        linearly between ``pose`` at ``t_from`` and ``pose_to`` at ``t_to``.
        """
        idx = self.packet_times(t_from, t_to)
        if idx.size == 0:
            return b""
        self.next_packet = int(idx[-1]) + 1
        t_pkt_s = idx * self.packet_time_s
        t_blk_s = t_pkt_s[:, None] + self._block_t[None, :]
        az_deg = np.mod(self.start_azimuth_deg + self.rpm * 6.0 * t_blk_s, 360.0)
        az_cd = np.mod(np.rint(az_deg * 100.0), 36000).astype(np.int64)
        poses = self._packet_poses(t_pkt_s, t_from, t_to, pose, pose_to)
        origins, dirs = self._rays(az_cd, poses)
        rng_m, kind = self.world.cast(
            origins.T, dirs.T, self.max_range_m, ray_group=vlp16.SLOTS_PER_BLOCK
        )
        if self.range_noise_m > 0:
            rng_m = rng_m + self._rng.normal(0.0, self.range_noise_m, size=rng_m.shape)
        rng_m = np.where((kind == KIND_NONE) | ~np.isfinite(rng_m) | (rng_m <= 0), 0.0, rng_m)
        if self.blind:
            rng_m[:] = 0.0
            kind[:] = KIND_NONE
        shape = (idx.size, vlp16.BLOCKS_PER_PACKET, vlp16.SLOTS_PER_BLOCK)
        stamp_us = np.rint((t_pkt_s + self.device_clock_offset_s) * 1e6).astype(np.int64)
        return vlp16.encode_packets(
            az_cd / 100.0,
            rng_m.reshape(shape),
            _intensity_by_kind(self.world)[kind].reshape(shape),
            stamp_us,
            self.return_mode,
            model=self.model,
        )

    def _packet_poses(
        self,
        t_pkt_s: np.ndarray,
        t_from: float,
        t_to: float,
        pose: SensorPose,
        pose_to: SensorPose | None,
    ) -> _PacketPoses:
        """Each packet's sensor position and rotation: ``pose``, or interpolated to ``pose_to``."""
        if pose_to is None or t_to <= t_from:
            f = np.zeros_like(t_pkt_s)
            pose_to = pose
        else:
            f = np.clip((t_pkt_s - t_from) / (t_to - t_from), 0.0, 1.0)
        a, b = pose, pose_to
        dyaw_rad = math.remainder(b.yaw_rad - a.yaw_rad, 2 * math.pi)
        rot = _rot(
            a.roll_rad + f * (b.roll_rad - a.roll_rad),
            a.pitch_rad + f * (b.pitch_rad - a.pitch_rad),
            a.yaw_rad + f * dyaw_rad,
        )  # (3, 3, n)
        pos_m = (
            np.array([a.x_m, a.y_m, a.z_m])[:, None]
            + np.array([b.x_m - a.x_m, b.y_m - a.y_m, b.z_m - a.z_m])[:, None] * f[None, :]
        )
        return _PacketPoses(pos_m, rot)

    def _rays(self, az_cd: np.ndarray, poses: _PacketPoses) -> tuple[np.ndarray, np.ndarray]:
        """(3, n * 384) ENU origins and unit directions of every slot's ray.

        A slot's azimuth is its block's ``A`` plus the packet's per-slot advance ``delta``
        (:func:`drivers.vlp16.slot_azimuths_deg`), so with ``cos(A + delta)`` expanded, the
        trigonometry runs per block and per (packet, slot) instead of per ray. The sensor-frame
        ray ``(cw cos az, -cw sin az, sw)`` rotated by R is ``cos A * P - sin A * Q + S`` with
        ``P = cw (cos delta R0 - sin delta R1)``, ``Q = cw (sin delta R0 + cos delta R1)``,
        ``S = sw R2`` (R0, R1, R2: R's columns), all per (packet, slot).
        """
        n = az_cd.shape[0]
        blk_rad = np.radians(az_cd / 100.0)[:, :, None]  # (n, 12, 1)
        cos_blk, sin_blk = np.cos(blk_rad), np.sin(blk_rad)
        step_cd = vlp16.block_azimuth_steps(az_cd, self.dual)  # (n, 1)
        delta_rad = np.radians(step_cd * self._slot_fraction / 100.0)[:, None, :]  # (n, 1, 32)
        cos_d, sin_d = np.cos(delta_rad), np.sin(delta_rad)
        r = poses.rot[:, :, :, None, None]  # (3, 3, n, 1, 1)
        shape = (3, n, vlp16.BLOCKS_PER_PACKET, vlp16.SLOTS_PER_BLOCK)
        dirs = np.empty(shape)
        origins = np.empty(shape)
        for i in range(3):
            p = self._cos_w * (cos_d * r[i, 0] - sin_d * r[i, 1])
            q = self._cos_w * (sin_d * r[i, 0] + cos_d * r[i, 1])
            np.multiply(cos_blk, p, out=dirs[i])
            dirs[i] -= sin_blk * q
            dirs[i] += self._sin_w * r[i, 2]
            origins[i] = poses.pos_m[i, :, None, None] + self._offset * r[i, 2]
        return origins.reshape(3, -1), dirs.reshape(3, -1)

    # ------------------------------------------------------------------ sending

    def step(
        self, t_from: float, t_to: float, pose: SensorPose, pose_to: SensorPose | None = None
    ) -> int:
        """Render and send the packets of [t_from, t_to); returns how many were sent."""
        data = self.render(t_from, t_to, pose, pose_to)
        if self._sock is None:
            raise RuntimeError("emitter was built with send=False")
        size = vlp16.PACKET_SIZE
        view = memoryview(data)
        for off in range(0, len(data), size):
            for _ in range(self.copies):
                self._sock.sendto(view[off : off + size], self.target)
        n = len(data) // size
        self.packets_sent += n
        return n

    def run_realtime(
        self,
        pose_at: Callable[[float], SensorPose],
        duration_s: float,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        tick_s: float = 0.005,
    ) -> int:
        """Send packets paced by ``clock`` for ``duration_s`` (sim time 0 = the call)."""
        t0 = clock()
        done = 0.0
        sent = 0
        while done < duration_s:
            now = min(clock() - t0, duration_s)
            if now > done:
                sent += self.step(done, now, pose_at(now))
                done = now
            sleep(tick_s)
        return sent
