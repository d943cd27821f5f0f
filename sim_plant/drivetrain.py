"""Motor, worm gear, differential, tracks and body: the equations of motion.

Generalised speeds ``q`` depend on the differential:

- ``three_output`` (the paper's, eq. 3-4): q = (w_A, w_B, w_C), input w_u = G (w_A + w_B
  + w_C) / 3, each output gets G T / 3 of the differential's input torque T;
- ``cascade`` (MRINSPECT-VI style): w_u = G (w_A / 2 + w_B / 4 + w_C / 4), torques
  G T (1/2, 1/4, 1/4);
- ``locked`` (no differential): q = (w_u,), every output at w_u / G.

All three are ``w_full = B q`` with ``w_full = (w_u, w_A, w_B, w_C)``; the drivetrain's
mass matrix is ``B^T J B`` and its generalised forces ``B^T tau``. With the motor
current and the body speed the state is ``x = (i, q, v)``, integrated with a linearly
implicit (Rosenbrock-Euler) step ``(A - h J) dx = h g(x)``, because track traction is
very stiff (dt < 2 m v_eps / (mu N) explicitly; see robot-and-paper.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_plant.geometry import TrackGeometry
from sim_plant.params import RobotParams

DIFFERENTIALS: dict[str, tuple[float, float, float] | None] = {
    "three_output": (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0),
    "cascade": (0.5, 0.25, 0.25),
    "locked": None,
}

Array = NDArray[np.float64]


def traction(slip: float, scale: float) -> tuple[float, float]:
    """Janosi-Hanamoto traction curve, normalised: ``(F / (mu N), dF/ds / (mu N))``.

    ``F / (mu N) = sign(s) [1 - (1 - exp(-x)) / x]`` with ``x = |s| / scale``.
    """
    x = abs(slip) / scale
    if x < 1e-4:
        value, slope = x / 2.0 - x * x / 6.0, 0.5 - x / 3.0
    else:
        e = math.exp(-x)
        value = 1.0 - (1.0 - e) / x
        slope = (1.0 - e - x * e) / (x * x)
    return (math.copysign(value, slip), slope / scale)


@dataclass
class DriveState:
    """Mechanical and electrical state. SI units inside the integrator."""

    current_a: float
    q: Array  # generalised speeds, rad/s
    body_speed_m_s: float
    position_mm: float
    shaft_angle_rad: float
    sprocket_angle_rad: Array  # shape (3,)

    def copy(self) -> DriveState:
        return DriveState(self.current_a, self.q.copy(), self.body_speed_m_s,
                          self.position_mm, self.shaft_angle_rad,
                          self.sprocket_angle_rad.copy())


class Drivetrain:
    """The equations of motion for one differential choice."""

    def __init__(self, params: RobotParams, differential: str) -> None:
        if differential not in DIFFERENTIALS:
            raise ValueError(
                f"unknown differential {differential!r} (choose from "
                f"{', '.join(DIFFERENTIALS)})")
        p = params
        self.params = p
        self.differential = differential
        g_ratio = p.differential_ratio
        weights = DIFFERENTIALS[differential]
        if weights is None:
            self.B = np.array([[1.0], [1.0 / g_ratio], [1.0 / g_ratio], [1.0 / g_ratio]])
        else:
            self.B = np.vstack([g_ratio * np.array(weights), np.eye(3)])
        self.nq = self.B.shape[1]
        j_input = p.input_shaft_inertia_kg_m2 + p.worm_ratio**2 * p.motor_inertia_kg_m2
        inertia = np.diag([j_input, p.output_inertia_kg_m2, p.output_inertia_kg_m2,
                           p.output_inertia_kg_m2])
        n = self.nq + 2
        self._A = np.zeros((n, n))
        self._A[0, 0] = p.motor_inductance_h
        self._A[1:-1, 1:-1] = self.B.T @ inertia @ self.B
        self._A[-1, -1] = p.mass_kg
        self._rs = p.sprocket_radius_m

    def initial_state(self, position_mm: float) -> DriveState:
        return DriveState(0.0, np.zeros(self.nq), 0.0, position_mm, 0.0, np.zeros(3))

    def shaft_speeds(self, q: Array) -> Array:
        """(w_u, w_A, w_B, w_C) in rad/s."""
        return self.B @ q

    def step(self, state: DriveState, voltage_v: float, geo: TrackGeometry, h: float) -> None:
        """Advance ``state`` in place by ``h`` seconds at motor voltage ``voltage_v``."""
        p = self.params
        rs = self._rs
        nw = p.worm_ratio
        kt = p.motor_torque_constant_nm_per_a
        n = self.nq + 2
        w = self.B @ state.q
        v = state.body_speed_m_s
        i = state.current_a
        v_ref = p.slip_reference_speed_mm_s / 1000.0
        # tractive forces and their exact slopes: dF/dv_track and -dF/dv / k
        forces = np.empty(3)
        slopes = np.empty(3)  # grip * phi'(s) / D: dF/dv = -slopes * k
        track_slopes = np.empty(3)  # dF/dv_track = grip * phi'(s) * (D^2 - dv v_t) / D^3
        total_normal = 0.0
        for j in range(3):
            v_track = rs * w[j + 1]
            dv = v_track - geo.wall_speed_ratio[j] * v
            denom = math.sqrt(v_track * v_track + v_ref * v_ref)
            grip = geo.friction[j] * geo.normal_force_n[j]
            value, slope = traction(dv / denom, p.traction_slip_scale)
            forces[j] = grip * value
            slopes[j] = grip * slope / denom
            track_slopes[j] = slopes[j] * (1.0 - dv * v_track / (denom * denom))
            total_normal += geo.normal_force_n[j]
        ratio = np.asarray(geo.wall_speed_ratio)
        rolling = p.rolling_resistance * total_normal
        v_roll = p.rolling_reference_speed_mm_s / 1000.0
        th_v = math.tanh(v / v_roll)
        w_c = p.worm_friction_speed_rad_s
        th_w = math.tanh(w[0] / w_c)
        # torques on (input, A, B, C)
        tau = np.empty(4)
        tau[0] = nw * kt * i - nw * nw * p.motor_viscous_nm_s * w[0] - p.worm_friction_nm * th_w
        tau[1:] = -rs * forces - p.output_viscous_nm_s * w[1:]
        g = np.empty(n)
        g[0] = voltage_v - p.motor_resistance_ohm * i - kt * nw * w[0]
        g[1:-1] = self.B.T @ tau
        g[-1] = float(ratio @ forces) + p.mass_kg * geo.gravity_along_m_s2 - rolling * th_v
        # Jacobian of g
        jac = np.zeros((n, n))
        jac[0, 0] = -p.motor_resistance_ohm
        jac[0, 1:-1] = -kt * nw * self.B[0]
        d_tau_dw = np.empty(4)
        d_tau_dw[0] = (-nw * nw * p.motor_viscous_nm_s
                       - p.worm_friction_nm / w_c * (1.0 - th_w * th_w))
        d_tau_dw[1:] = -rs * rs * track_slopes - p.output_viscous_nm_s
        jac[1:-1, 0] = self.B[0] * nw * kt
        jac[1:-1, 1:-1] = self.B.T @ (d_tau_dw[:, None] * self.B)
        d_tau_dv = np.zeros(4)
        d_tau_dv[1:] = rs * slopes * ratio
        jac[1:-1, -1] = self.B.T @ d_tau_dv
        jac[-1, 1:-1] = (ratio * track_slopes * rs) @ self.B[1:]
        jac[-1, -1] = -float(ratio * ratio @ slopes) - rolling / v_roll * (1.0 - th_v * th_v)
        dx = np.linalg.solve(self._A - h * jac, h * g)
        state.current_a = i + float(dx[0])
        state.q = state.q + dx[1:-1]
        state.body_speed_m_s = v + float(dx[-1])
        w_new = self.B @ state.q
        state.position_mm += h * state.body_speed_m_s * 1000.0
        state.shaft_angle_rad += h * float(w_new[0])
        state.sprocket_angle_rad = state.sprocket_angle_rad + h * w_new[1:]
