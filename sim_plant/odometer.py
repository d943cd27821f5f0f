"""The odometer (idler) wheel: an unloaded measuring wheel on the body.

It is spring-held against the wall at roll angle ``odometer_roll_deg`` from track A, so in
a bend the wall under it moves ``k = 1 - r (K . u)`` times as fast as the body's centre
(the same bend kinematics as a track, geometry.py). It carries no load, so its slip is
small: a mean ``odometer_slip`` plus a slow first-order random variation; its true
diameter differs from the nominal one by ``odometer_scale_error``. Randomness comes from
the generator passed in.
"""

from __future__ import annotations

import math

import numpy as np

from sim_plant.params import RobotParams

#: Correlation time of the wheel's slip variation.
SLIP_CORRELATION_S = 2.0


class OdometerWheel:
    """Integrates the wheel's angle from the body speed and the local curvature."""

    def __init__(self, params: RobotParams, track_a_roll_deg: float,
                 rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng
        roll = math.radians(track_a_roll_deg + params.odometer_roll_deg)
        self.unit = (math.cos(roll), math.sin(roll))
        self.slip = params.odometer_slip
        self.angle_rad = 0.0
        self._dt = math.nan
        self._decay = self._spread = 0.0

    def wall_speed_ratio(self, curvature_per_mm: tuple[float, float],
                         pipe_radius_mm: float) -> float:
        towards = curvature_per_mm[0] * self.unit[0] + curvature_per_mm[1] * self.unit[1]
        return 1.0 - pipe_radius_mm * towards

    def roll(self, travel_mm: float, curvature_moments: tuple[float, float],
             pipe_radius_mm: float) -> None:
        """Turn the wheel for a stretch of ``travel_mm`` of the body's centre, whose
        curvature moments (``sum ds k1``, ``sum ds k2`` over its substeps) give the wall's
        travel under the wheel: ``sum ds (1 - r K . u)``."""
        p = self.params
        m1, m2 = curvature_moments
        wall = travel_mm - pipe_radius_mm * (m1 * self.unit[0] + m2 * self.unit[1])
        radius = p.odometer_wheel_diameter_mm * (1.0 + p.odometer_scale_error) / 2.0
        self.angle_rad += wall * (1.0 - self.slip) / radius

    def end_period(self, dt: float) -> None:
        """Update the slow slip variation once per control period."""
        p = self.params
        if dt != self._dt:
            a = math.exp(-dt / SLIP_CORRELATION_S)
            self._dt, self._decay, self._spread = dt, a, p.odometer_slip_noise * math.sqrt(
                1.0 - a * a)
        self.slip = (p.odometer_slip + self._decay * (self.slip - p.odometer_slip)
                     + self._spread * float(self.rng.standard_normal()))

    def count(self) -> int:
        """Unwrapped encoder count (nominal counts per revolution)."""
        return math.floor(self.angle_rad / (2.0 * math.pi) * self.params.odometer_encoder_cpr)
