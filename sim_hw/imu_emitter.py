"""Simulated WitMotion IMU at 100 Hz from the true state, written to a pty.

Each sample is one group: 0x51 acceleration, 0x52 angular rate, [0x59 quaternion,] 0x53 angle.
Gyro: true yaw rate + constant bias + slow bias random walk + white noise. Accelerometer:
along-track acceleration, centripetal v*omega, gravity on z, plus noise. Angle: true yaw plus
the mounting offset plus a slowly wandering error (a magnetometer-aided yaw); small roll noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.witmotion import ACCEL_SCALE, GYRO_SCALE, encode_sample
from mower_base.messages import ImuSample
from sim_hw.pty_device import PtyDevice
from sim_hw.state import TrueState, emit_due

G_MPS2 = 9.80665


@dataclass(frozen=True, slots=True)
class ImuSimParams:
    rate_hz: float = 100.0
    gyro_bias_radps: float = 0.004  # constant z bias (about 0.23 deg/s)
    gyro_bias_walk_radps_per_sqrt_s: float = 2e-5
    gyro_noise_radps: float = 0.003  # white, per sample
    accel_noise_mps2: float = 0.05
    yaw_offset_deg: float = 0.0  # mounting: reported yaw = vehicle yaw + offset
    yaw_error_sigma_deg: float = 1.0  # slow yaw error (Gauss-Markov)
    yaw_error_tau_s: float = 30.0
    yaw_noise_deg: float = 0.2
    with_quat: bool = False
    silent: tuple[tuple[float, float], ...] = ()  # intervals with no output
    seed: int = 2


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class ImuEmitter:
    def __init__(self, params: ImuSimParams | None = None, device: PtyDevice | None = None):
        self.p = params or ImuSimParams()
        self.device = device
        self.rng = np.random.default_rng(self.p.seed)
        self._bias_walk = 0.0
        self._yaw_err = 0.0
        self._t = 0.0
        self.samples = 0

    @property
    def device_path(self) -> str:
        return self.device.device_path if self.device is not None else ""

    def step(self, t_from_s: float, t_to_s: float, state: TrueState) -> bytes:
        """All samples due in the interval (also written to the device when there is one)."""
        return emit_due(t_from_s, t_to_s, self.p.rate_hz, state, self.sample, self.device)

    def sample(self, t_s: float, st: TrueState) -> bytes:
        p = self.p
        dt = max(0.0, t_s - self._t)
        self._t = t_s
        self._bias_walk += (
            p.gyro_bias_walk_radps_per_sqrt_s * math.sqrt(dt) * float(self.rng.standard_normal())
        )
        a = math.exp(-dt / p.yaw_error_tau_s)
        self._yaw_err = a * self._yaw_err + math.sqrt(1 - a * a) * math.radians(
            p.yaw_error_sigma_deg
        ) * float(self.rng.standard_normal())
        if any(t0 <= t_s < t1 for t0, t1 in p.silent):
            return b""
        self.samples += 1
        n = self.rng.standard_normal(8)
        gz = st.yaw_rate_radps + p.gyro_bias_radps + self._bias_walk + p.gyro_noise_radps * n[0]
        gyro = (p.gyro_noise_radps * n[1], p.gyro_noise_radps * n[2], gz)
        accel = (
            st.accel_mps2 + p.accel_noise_mps2 * n[3],
            st.speed_mps * st.yaw_rate_radps + p.accel_noise_mps2 * n[4],
            G_MPS2 + p.accel_noise_mps2 * n[5],
        )
        yaw = _wrap(
            st.yaw_rad
            + math.radians(p.yaw_offset_deg)
            + self._yaw_err
            + math.radians(p.yaw_noise_deg) * n[6]
        )
        # a real WT901 saturates at its full scale (16 g, 2000 deg/s); so does this one
        accel = _saturate(accel, ACCEL_SCALE)
        gyro = _saturate(gyro, GYRO_SCALE)
        rpy = (0.002 * n[7], 0.0, yaw)
        quat = None
        if p.with_quat:
            quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        return encode_sample(
            ImuSample(t_s, accel, gyro, rpy, quat, temperature_c=30.0), with_quat=p.with_quat
        )


def _saturate(v: tuple[float, float, float], scale: float) -> tuple[float, float, float]:
    """Each axis clipped to the range the sensor's int16 words hold at ``scale``."""
    hi, lo = 32767 * scale, -32768 * scale
    return tuple(min(hi, max(lo, x)) for x in v)  # type: ignore[return-value]
