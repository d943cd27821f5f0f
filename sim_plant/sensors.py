"""Sensor models: quantised encoders, IMU with noise and bias, spring compressions.

All randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_plant.network import FrameTuple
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
        gb, ab = self.gyro_bias.tolist(), self.accel_bias.tolist()
        self._gyro_bias = (gb[0], gb[1], gb[2])
        self._accel_bias = (ab[0], ab[1], ab[2])
        self._roll_deg = math.nan
        self._roll = (1.0, 0.0)

    def read(
        self,
        shaft_angle_rad: float,
        sprocket_angle_rad: tuple[float, float, float],
        current_a: float,
        frame: FrameTuple,
        track_a_roll_deg: float,
        curvature_per_mm: tuple[float, float],
        speed_mm_s: float,
        accel_along_m_s2: float,
        compression_mm: tuple[float, float, float],
    ) -> SensorReadings:
        """One reading; ``frame`` is the transported frame ``(t, n1, n2)`` in world
        coordinates (:meth:`~sim_plant.network.Network.frame_tuple`)."""
        p = self.params
        turn = 2.0 * math.pi
        shaft = math.floor(shaft_angle_rad / turn * p.shaft_encoder_cpr)
        cpr = p.sprocket_encoder_cpr
        counts = (math.floor(sprocket_angle_rad[0] / turn * cpr),
                  math.floor(sprocket_angle_rad[1] / turn * cpr),
                  math.floor(sprocket_angle_rad[2] / turn * cpr))
        if track_a_roll_deg != self._roll_deg:
            alpha = math.radians(track_a_roll_deg)
            self._roll_deg, self._roll = track_a_roll_deg, (math.cos(alpha), math.sin(alpha))
        ca, sa = self._roll
        (x1, x2, x3), (n11, n12, n13), (n21, n22, n23) = frame
        # body axes: x forward (t), y towards track A, z = x cross y
        y1, y2, y3 = ca * n11 + sa * n21, ca * n12 + sa * n22, ca * n13 + sa * n23
        z1, z2, z3 = x2 * y3 - x3 * y2, x3 * y1 - x1 * y3, x1 * y2 - x2 * y1
        k1, k2 = curvature_per_mm
        c1, c2, c3 = k1 * n11 + k2 * n21, k1 * n12 + k2 * n22, k1 * n13 + k2 * n23  # 1/mm
        # turn rate: (x cross kappa) v, rad/s, world frame
        o1 = (x2 * c3 - x3 * c2) * speed_mm_s
        o2 = (x3 * c1 - x1 * c3) * speed_mm_s
        o3 = (x1 * c2 - x2 * c1) * speed_mm_s
        # specific force: acceleration (along and centripetal) minus gravity (0, 0, -g)
        v_m_s = speed_mm_s / 1000.0
        centripetal = v_m_s * v_m_s * 1000.0
        a_t = accel_along_m_s2
        f1 = a_t * x1 + centripetal * c1
        f2 = a_t * x2 + centripetal * c2
        f3 = a_t * x3 + centripetal * c3 + GRAVITY_M_S2
        # one draw for the cycle's ten noise values, in the order gyro, accel, springs,
        # current: the same numbers as one draw per sensor
        e = self.rng.standard_normal(10).tolist()
        gn, an, sn = p.gyro_noise_rad_s, p.accel_noise_m_s2, p.spring_sensor_noise_mm
        gb1, gb2, gb3 = self._gyro_bias
        ab1, ab2, ab3 = self._accel_bias
        return SensorReadings(
            shaft_count=shaft,
            motor_current_a=current_a + p.current_sensor_noise_a * e[9],
            supply_voltage_v=p.supply_voltage_v,
            sprocket_counts=counts,
            gyro_rad_s=(x1 * o1 + x2 * o2 + x3 * o3 + (gb1 + gn * e[0]),
                        y1 * o1 + y2 * o2 + y3 * o3 + (gb2 + gn * e[1]),
                        z1 * o1 + z2 * o2 + z3 * o3 + (gb3 + gn * e[2])),
            accel_m_s2=(x1 * f1 + x2 * f2 + x3 * f3 + (ab1 + an * e[3]),
                        y1 * f1 + y2 * f2 + y3 * f3 + (ab2 + an * e[4]),
                        z1 * f1 + z2 * f2 + z3 * f3 + (ab3 + an * e[5])),
            compression_mm=(compression_mm[0] + sn * e[6], compression_mm[1] + sn * e[7],
                            compression_mm[2] + sn * e[8]),
        )
