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

:func:`linear_system` builds ``A - h J`` and ``h g`` as matrices (the model written out);
:meth:`Drivetrain.integrate` solves the same system in closed form with scalar
arithmetic, many substeps per call (numpy's call overhead dominates at this size): the
current's row is eliminated first; what is left for the differentials is a diagonal
plus rank-one block for ``q`` (the input shaft couples the outputs through ``a = B[0]``),
solved by Sherman-Morrison, bordered by the body speed (a Schur complement); for the
locked drive a 2 x 2 system. docs/physics-speed.md has the derivation and the figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_plant.geometry import ZERO_ROW, GeometryPath, TrackGeometry
from sim_plant.params import RobotParams

DIFFERENTIALS: dict[str, tuple[float, float, float] | None] = {
    "three_output": (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0),
    "cascade": (0.5, 0.25, 0.25),
    "locked": None,
}

Array = NDArray[np.float64]
#: A step length's constants (:meth:`Drivetrain._length_constants`).
StepConstants = tuple[float, float, float, float, float, float, float, float]

#: Below this |s| / scale the traction curve is evaluated by its series.
_SERIES_BELOW = 1e-4
# (tanh(y) is exactly +-1.0 in double precision for |y| > 19.1: the kernels skip the call
# beyond 20.)


def traction(slip: float, scale: float) -> tuple[float, float]:
    """Janosi-Hanamoto traction curve, normalised: ``(F / (mu N), dF/ds / (mu N))``.

    ``F / (mu N) = sign(s) [1 - (1 - exp(-x)) / x]`` with ``x = |s| / scale``.
    """
    value, slope = _curve(abs(slip) / scale)
    return (math.copysign(value, slip), slope / scale)


def _curve(x: float) -> tuple[float, float]:
    """The curve and its slope at ``x = |s| / scale >= 0`` (its series near 0)."""
    if x < _SERIES_BELOW:
        return x / 2.0 - x * x / 6.0, 0.5 - x / 3.0
    e = math.exp(-x)
    return 1.0 - (1.0 - e) / x, (1.0 - e - x * e) / (x * x)


def _track(vt: float, kv: float, grip: float, v_ref2: float,
           inv_scale: float) -> tuple[float, float, float, float]:
    """One track's tractive force in the integrator: ``(F, sl, ts, D)`` for the track
    speed ``vt`` [m/s] against the wall's ``kv`` (the body speed times the wall speed
    ratio), grip ``mu N`` [N], ``v_ref2 = v_ref^2`` and ``1 / traction_slip_scale``:
    ``dF/dv = -sl k``, ``dF/dv_track = ts``, ``D = sqrt(vt^2 + v_ref^2)``."""
    dv = vt - kv
    dd = vt * vt + v_ref2
    dn = math.sqrt(dd)
    x = dv / dn * inv_scale
    ax = x if x >= 0.0 else -x
    if ax < _SERIES_BELOW:  # _curve(ax), written out
        val, slope = ax / 2.0 - ax * ax / 6.0, 0.5 - ax / 3.0
    else:
        e = math.exp(-ax)
        val, slope = 1.0 - (1.0 - e) / ax, (1.0 - e - ax * e) / (ax * ax)
    sl = grip * slope * inv_scale / dn
    return (grip * val if x >= 0.0 else -grip * val), sl, sl * (1.0 - dv * vt / dd), dn


@dataclass
class DriveState:
    """Mechanical and electrical state. SI units inside the integrator."""

    current_a: float
    q: tuple[float, ...]  # generalised speeds, rad/s
    body_speed_m_s: float
    position_mm: float
    shaft_angle_rad: float
    sprocket_angle_rad: tuple[float, float, float]

    def copy(self) -> DriveState:
        return DriveState(self.current_a, self.q, self.body_speed_m_s, self.position_mm,
                          self.shaft_angle_rad, self.sprocket_angle_rad)


#: Sherman-Morrison needs the outputs' pivots well away from zero; below this fraction of
#: an output's inertia the step is solved densely instead (a track dragged backwards hard
#: enough to make dF/dv_track very negative).
_PIVOT_FRACTION = 0.1


def _solve_dense(d: tuple[float, float, float], c0: float, a: tuple[float, float, float],
                 rq: tuple[float, float, float], cv: tuple[float, float, float],
                 vq: tuple[float, float, float], mvv: float,
                 bv: float) -> tuple[float, float, float, float]:
    """The differentials' reduced system ``[diag(d) + c0 a a^T, cv; vq^T, mvv]`` solved by
    LU with partial pivoting (the rare fallback of the closed form)."""
    av = np.array(a)
    matrix = np.zeros((4, 4))
    matrix[:3, :3] = np.diag(d) + c0 * np.outer(av, av)
    matrix[:3, 3] = cv
    matrix[3, :3] = vq
    matrix[3, 3] = mvv
    x = np.linalg.solve(matrix, np.array((*rq, bv)))
    return (float(x[0]), float(x[1]), float(x[2]), float(x[3]))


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
        self.locked = weights is None
        if weights is None:
            self.B = np.array([[1.0], [1.0 / g_ratio], [1.0 / g_ratio], [1.0 / g_ratio]])
            self._a = (1.0, 0.0, 0.0)  # unused: w_u = q
        else:
            self.B = np.vstack([g_ratio * np.array(weights), np.eye(3)])
            self._a = (g_ratio * weights[0], g_ratio * weights[1], g_ratio * weights[2])
        self.nq = self.B.shape[1]
        self._j_input = p.input_shaft_inertia_kg_m2 + p.worm_ratio**2 * p.motor_inertia_kg_m2
        inertia = np.diag([self._j_input, p.output_inertia_kg_m2, p.output_inertia_kg_m2,
                           p.output_inertia_kg_m2])
        n = self.nq + 2
        self._A = np.zeros((n, n))
        self._A[0, 0] = p.motor_inductance_h
        self._A[1:-1, 1:-1] = self.B.T @ inertia @ self.B
        self._A[-1, -1] = p.mass_kg
        self._rs = p.sprocket_radius_m
        self._consts = self._constants()
        self._by_length: dict[float, StepConstants] = {}
        #: Steps redone as finer steps (see :meth:`integrate`).
        self.refined_steps = 0

    def initial_state(self, position_mm: float) -> DriveState:
        return DriveState(0.0, (0.0,) * self.nq, 0.0, position_mm, 0.0, (0.0, 0.0, 0.0))

    def shaft_speeds(self, q: Array) -> Array:
        """(w_u, w_A, w_B, w_C) in rad/s."""
        return self.B @ q

    def shaft_speeds_tuple(self, q: tuple[float, ...]) -> tuple[float, float, float, float]:
        """:meth:`shaft_speeds` in scalar arithmetic."""
        if self.locked:
            w = q[0] / self.params.differential_ratio
            return (q[0], w, w, w)
        a = self._a
        return (a[0] * q[0] + a[1] * q[1] + a[2] * q[2], q[0], q[1], q[2])

    def linear_system(self, state: DriveState, voltage_v: float, geo: TrackGeometry,
                      h: float) -> tuple[Array, Array]:
        """The Rosenbrock-Euler step's system ``(A - h J, h g)`` at ``state``: the step
        is ``dx = solve(A - h J, h g)`` with ``x = (i, q, v)``."""
        p = self.params
        rs = self._rs
        nw = p.worm_ratio
        kt = p.motor_torque_constant_nm_per_a
        n = self.nq + 2
        w = self.B @ np.array(state.q)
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
        return self._A - h * jac, h * g

    def step(self, state: DriveState, voltage_v: float, geo: TrackGeometry, h: float) -> None:
        """Advance ``state`` in place by ``h`` seconds at motor voltage ``voltage_v``
        with the geometry ``geo`` held."""
        self.integrate(state, voltage_v, h, 1, GeometryPath.constant(geo))

    def integrate(self, state: DriveState, voltage_v: float, h: float, n: int,
                  path: GeometryPath, refine: int = 1,
                  slip_change: float = math.inf) -> tuple[float, float, float]:
        """Advance ``state`` in place by ``n`` steps of ``h`` seconds at motor voltage
        ``voltage_v``, the geometry taken from ``path`` at the start of each step.

        A step that would change a track's slip argument ``|s| / scale`` by more than
        ``slip_change`` (a hard transient: the traction curve is far from linear over the
        step) is redone as ``refine`` equal steps; :attr:`refined_steps` counts them.

        Returns the distance travelled [mm] and its curvature moments ``sum ds k1``,
        ``sum ds k2`` (each step's distance times the curvature where it started), which
        give the travel of the wall under any body-fixed wheel (the odometer).
        """
        if refine < 1:
            raise ValueError("refine must be at least 1")
        return self._integrate(state, voltage_v, h, n, path, refine, slip_change)

    def _integrate(self, state: DriveState, voltage_v: float, h: float, n: int,
                   path: GeometryPath, refine: int,
                   slip_change: float) -> tuple[float, float, float]:
        """:meth:`integrate`'s kernel, one for every differential: the locked drive takes
        its outputs' speeds as ``q / G`` and solves its 2 x 2 system where the
        differentials solve theirs (docs/physics-speed.md)."""
        (rs, _, inv_scale, v_ref2, kt_nw, r_m, visc_in, worm, inv_wc, visc_out, mass, crr,
         inv_vroll, inv_g, pivot, scale) = self._consts
        coarse = self._length_constants(h)
        fine = self._length_constants(h / refine) if refine > 1 else coarse
        check = refine > 1
        lim = slip_change * scale  # the slip change's limit, times the track's |v_t|-scale
        tanh = math.tanh
        locked = self.locked
        a1, a2, a3 = self._a
        i = state.current_a
        # the locked drive's q is w_u; its outputs' q1 = q2 = q3 = q / G are set at each step
        q = state.q[0]
        q1, q2, q3 = (q, q, q) if locked else state.q
        v = state.body_speed_m_s
        s = state.position_mm
        shaft = state.shaft_angle_rad
        ang1, ang2, ang3 = state.sprocket_angle_rad
        lo = hi = ref = 0.0
        b = m = ZERO_ROW
        travel = mom1 = mom2 = 0.0
        for _ in range(n):
            hs, hk, inv_m00, c_in, d_out, h_rs2, h_worm, mh_rs = coarse
            left = 1
            trial = check
            while left:
                if not lo <= s < hi:
                    lo, hi, ref, b, m = path.cell(s)
                d = s - ref
                k1 = b[0] + m[0] * d
                k2 = b[1] + m[1] * d
                k3 = b[2] + m[2] * d
                n1 = b[6] + m[6] * d  # normal forces
                n2 = b[7] + m[7] * d
                n3 = b[8] + m[8] * d
                if locked:
                    # one track speed for all three: every output at w_u / G
                    w0 = q
                    q1 = q2 = q3 = q * inv_g
                else:
                    w0 = a1 * q1 + a2 * q2 + a3 * q3
                # each track's tractive force f, with dF/dv = -sl k and dF/dv_track = ts
                f1, sl1, ts1, dn1 = _track(rs * q1, k1 * v, (b[3] + m[3] * d) * n1, v_ref2,
                                           inv_scale)
                f2, sl2, ts2, dn2 = _track(rs * q2, k2 * v, (b[4] + m[4] * d) * n2, v_ref2,
                                           inv_scale)
                f3, sl3, ts3, dn3 = _track(rs * q3, k3 * v, (b[5] + m[5] * d) * n3, v_ref2,
                                           inv_scale)
                y = v * inv_vroll
                th_v = 1.0 if y > 20.0 else -1.0 if y < -20.0 else tanh(y)
                y = w0 * inv_wc
                th_w = 1.0 if y > 20.0 else -1.0 if y < -20.0 else tanh(y)
                rolling = crr * (n1 + n2 + n3)
                # the step's system, h g on the right, (A - h J) on the left, with the
                # current's row eliminated: the input's entries c0 and tau0, the body's
                # row bv, mvv
                b0 = hs * (voltage_v - r_m * i) - hk * w0
                tau0 = hs * (kt_nw * i - visc_in * w0 - worm * th_w) + hk * b0 * inv_m00
                c0 = c_in + h_worm * (1.0 - th_w * th_w)
                bv = hs * (k1 * f1 + k2 * f2 + k3 * f3 + mass * (b[9] + m[9] * d)
                           - rolling * th_v)
                mvv = mass + hs * (k1 * k1 * sl1 + k2 * k2 * sl2 + k3 * k3 * sl3
                                   + rolling * inv_vroll * (1.0 - th_v * th_v))
                if locked:
                    # the 2 x 2 system in (dq, dv)
                    qq = c0 + (3.0 * d_out + h_rs2 * (ts1 + ts2 + ts3)) * inv_g * inv_g
                    rq = tau0 - hs * (rs * (f1 + f2 + f3) + 3.0 * visc_out * q1) * inv_g
                    qv = mh_rs * (sl1 * k1 + sl2 * k2 + sl3 * k3) * inv_g
                    vq = mh_rs * (k1 * ts1 + k2 * ts2 + k3 * ts3) * inv_g
                    det = qq * mvv - qv * vq
                    dq = (rq * mvv - qv * bv) / det
                    dv_ = (qq * bv - vq * rq) / det
                else:
                    # (diag(d) + c0 a a^T) dq + cv dv = rq;  vq . dq + mvv dv = bv
                    d1 = d_out + h_rs2 * ts1
                    d2 = d_out + h_rs2 * ts2
                    d3 = d_out + h_rs2 * ts3
                    rq1 = a1 * tau0 - hs * (rs * f1 + visc_out * q1)
                    rq2 = a2 * tau0 - hs * (rs * f2 + visc_out * q2)
                    rq3 = a3 * tau0 - hs * (rs * f3 + visc_out * q3)
                    cv1, cv2, cv3 = mh_rs * sl1 * k1, mh_rs * sl2 * k2, mh_rs * sl3 * k3
                    vq1, vq2, vq3 = mh_rs * k1 * ts1, mh_rs * k2 * ts2, mh_rs * k3 * ts3
                    if d1 > pivot and d2 > pivot and d3 > pivot:
                        # Sherman-Morrison for the q block, then the Schur complement in v
                        u1, u2, u3 = a1 / d1, a2 / d2, a3 / d3
                        sm = c0 / (1.0 + c0 * (a1 * u1 + a2 * u2 + a3 * u3))
                        y = sm * (u1 * rq1 + u2 * rq2 + u3 * rq3)
                        p1, p2, p3 = rq1 / d1 - u1 * y, rq2 / d2 - u2 * y, rq3 / d3 - u3 * y
                        y = sm * (u1 * cv1 + u2 * cv2 + u3 * cv3)
                        t1, t2, t3 = cv1 / d1 - u1 * y, cv2 / d2 - u2 * y, cv3 / d3 - u3 * y
                        dv_ = (bv - (vq1 * p1 + vq2 * p2 + vq3 * p3)) \
                            / (mvv - (vq1 * t1 + vq2 * t2 + vq3 * t3))
                        dq1, dq2, dq3 = p1 - t1 * dv_, p2 - t2 * dv_, p3 - t3 * dv_
                    else:
                        dq1, dq2, dq3, dv_ = _solve_dense(
                            (d1, d2, d3), c0, self._a, (rq1, rq2, rq3), (cv1, cv2, cv3),
                            (vq1, vq2, vq3), mvv, bv)
                if trial:
                    trial = False
                    # the change of each track's slip speed v_t - k v over the step (the
                    # wall speed ratio k moving on with the body) against its limit
                    e1, e2, e3 = ((rs * dq * inv_g,) * 3 if locked
                                  else (rs * dq1, rs * dq2, rs * dq3))
                    ds = hs * (v + dv_) * 1000.0
                    if (abs(e1 - k1 * dv_ - m[0] * ds * v) > lim * dn1
                            or abs(e2 - k2 * dv_ - m[1] * ds * v) > lim * dn2
                            or abs(e3 - k3 * dv_ - m[2] * ds * v) > lim * dn3):
                        # too far for the linearisation: the same span in finer steps
                        self.refined_steps += 1
                        hs, hk, inv_m00, c_in, d_out, h_rs2, h_worm, mh_rs = fine
                        left = refine
                        continue
                if locked:
                    i += (b0 - hk * dq) * inv_m00
                    q += dq
                    shaft += hs * q
                    turn = hs * q * inv_g
                    ang1 += turn
                    ang2 += turn
                    ang3 += turn
                else:
                    i += (b0 - hk * (a1 * dq1 + a2 * dq2 + a3 * dq3)) * inv_m00
                    q1 += dq1
                    q2 += dq2
                    q3 += dq3
                    shaft += hs * (a1 * q1 + a2 * q2 + a3 * q3)
                    ang1 += hs * q1
                    ang2 += hs * q2
                    ang3 += hs * q3
                v += dv_
                ds = hs * v * 1000.0
                travel += ds
                mom1 += ds * (b[10] + m[10] * d)
                mom2 += ds * (b[11] + m[11] * d)
                s += ds
                left -= 1
        state.current_a = i
        state.q = (q,) if locked else (q1, q2, q3)
        state.body_speed_m_s = v
        state.position_mm = s
        state.shaft_angle_rad = shaft
        state.sprocket_angle_rad = (ang1, ang2, ang3)
        return travel, mom1, mom2

    def _constants(self) -> tuple[float, ...]:
        """The step's constants that do not depend on its length."""
        p = self.params
        rs = self._rs
        return (
            rs,
            rs * rs,
            1.0 / p.traction_slip_scale,
            (p.slip_reference_speed_mm_s / 1000.0) ** 2,
            p.motor_torque_constant_nm_per_a * p.worm_ratio,  # k_t N_w
            p.motor_resistance_ohm,
            p.worm_ratio**2 * p.motor_viscous_nm_s,
            p.worm_friction_nm,
            1.0 / p.worm_friction_speed_rad_s,
            p.output_viscous_nm_s,
            p.mass_kg,
            p.rolling_resistance,
            1000.0 / p.rolling_reference_speed_mm_s,  # 1 / v_roll [s/m]
            1.0 / p.differential_ratio,
            _PIVOT_FRACTION * p.output_inertia_kg_m2,
            p.traction_slip_scale,
        )

    def _length_constants(self, h: float) -> StepConstants:
        """``(h, h k_t N_w, 1 / (L + h R), c_in, d_out, h rs^2, h c_w / w_c, -(h rs))`` of a
        step of ``h`` seconds: c_in is the input's ``(A - h J)`` entry without the worm
        friction's slope, the current's elimination included; d_out an output's without
        its traction slope; the last three are products the kernel would otherwise form at
        every step, in the same order (``h rs^2 = h * (rs * rs)``, ``h c_w / w_c = h * c_w *
        (1 / w_c)``; ``-(h rs)`` is ``(-h) rs`` exactly)."""
        cached = self._by_length.get(h)
        if cached is None:
            p = self.params
            ktnw = p.motor_torque_constant_nm_per_a * p.worm_ratio
            m00 = p.motor_inductance_h + h * p.motor_resistance_ohm
            c = self._consts
            cached = (h, h * ktnw, 1.0 / m00,
                      self._j_input + h * p.worm_ratio**2 * p.motor_viscous_nm_s
                      + h * h * ktnw * ktnw / m00,
                      p.output_inertia_kg_m2 + h * p.output_viscous_nm_s,
                      h * c[1], h * c[7] * c[8], -(h * c[0]))
            if len(self._by_length) > 16:
                self._by_length.clear()
            self._by_length[h] = cached
        return cached
