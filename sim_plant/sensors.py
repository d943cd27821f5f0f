"""Sensor models: quantised encoders, IMU with noise and bias, spring compressions.

All randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_plant.network import Frame, cross3
from sim_plant.params import GRAVITY_M_S2, RobotParams


@dataclass(frozen=True)
class SensorReadings:
    """One cycle of sensor values as the robot's electronics would report them."""

    shaft_count: int  # input-shaft encoder, unwrapped counts
    motor_current_a: float
    supply_voltage_v: float
    sprocket_counts: tuple[int, int, int]  # unwrapped counts, A, B, C
    gyro_rad_s: tuple[float, float, float]  # body frame x (forward), y (to track A), z
    accel_m_s2: tuple[float, float, float]  # specific force, body frame
    compression_mm: tuple[float, float, float]


class SensorModel:
    """Turns true plant quantities into readings."""

    def __init__(self, params: RobotParams, rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng
        self.gyro_bias = rng.normal(0.0, params.gyro_bias_rad_s, 3)
        self.accel_bias = rng.normal(0.0, params.accel_bias_m_s2, 3)

    def read(
        self,
        shaft_angle_rad: float,
        sprocket_angle_rad: tuple[float, float, float],
        current_a: float,
        frame: Frame,
        track_a_roll_deg: float,
        curvature_per_mm: tuple[float, float],
        speed_mm_s: float,
        accel_along_m_s2: float,
        compression_mm: tuple[float, ...],
    ) -> SensorReadings:
        p = self.params
        rng = self.rng
        turn = 2.0 * math.pi
        shaft = math.floor(shaft_angle_rad / turn * p.shaft_encoder_cpr)
        counts = tuple(math.floor(a / turn * p.sprocket_encoder_cpr) for a in sprocket_angle_rad)
        alpha = math.radians(track_a_roll_deg)
        x = frame.t
        y = math.cos(alpha) * frame.n1 + math.sin(alpha) * frame.n2
        z = cross3(x, y)
        kappa = curvature_per_mm[0] * frame.n1 + curvature_per_mm[1] * frame.n2  # 1/mm
        omega = cross3(x, kappa) * speed_mm_s  # rad/s, world frame
        v_m_s = speed_mm_s / 1000.0
        force = (accel_along_m_s2 * x + v_m_s * v_m_s * kappa * 1000.0
                 - np.array([0.0, 0.0, -GRAVITY_M_S2]))
        axes = (x, y, z)
        gyro = np.array([float(np.dot(a, omega)) for a in axes])
        accel = np.array([float(np.dot(a, force)) for a in axes])
        gyro += self.gyro_bias + rng.normal(0.0, p.gyro_noise_rad_s, 3)
        accel += self.accel_bias + rng.normal(0.0, p.accel_noise_m_s2, 3)
        springs = np.asarray(compression_mm) + rng.normal(0.0, p.spring_sensor_noise_mm, 3)
        current = current_a + float(rng.normal(0.0, p.current_sensor_noise_a))
        return SensorReadings(
            shaft_count=shaft,
            motor_current_a=current,
            supply_voltage_v=p.supply_voltage_v,
            sprocket_counts=(counts[0], counts[1], counts[2]),
            gyro_rad_s=(float(gyro[0]), float(gyro[1]), float(gyro[2])),
            accel_m_s2=(float(accel[0]), float(accel[1]), float(accel[2])),
            compression_mm=(float(springs[0]), float(springs[1]), float(springs[2])),
        )
