"""The drivetrain's integration kernel: ``n`` linearly implicit Euler steps in scalar
arithmetic, for every differential (the closed form of :mod:`sim_plant.drivetrain`).

Plain Python, and the one source of the kernel: where a C compiler was there at install,
the same file is also compiled by Cython (the types of its locals are in ``kernel.pxd``
beside it) and :mod:`sim_plant.drivetrain` uses the compiled module, which gives the same
bits (IEEE doubles, the same libm; tested). docs/physics-speed.md has the derivation and
the figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sim_plant.geometry import ZERO_ROW, Cell

#: Below this |s| / scale the traction curve is evaluated by its series.
SERIES_BELOW = 1e-4
# (tanh(y) is exactly +-1.0 in double precision for |y| > 19.1: the kernel skips the call
# beyond 20.)

#: A path row of zeros (the state before the first cell lookup).
ZEROS = tuple(ZERO_ROW)
#: A step length's constants (``Drivetrain._length_constants``).
StepConstants = tuple[float, float, float, float, float, float, float, float]
#: The state the kernel carries: current, q (the locked drive's w_u; for the
#: differentials unused), q1, q2, q3 (the outputs), body speed, position, shaft angle,
#: the three sprocket angles.
KernelState = tuple[float, float, float, float, float, float, float, float, float, float,
                    float]
#: What it returns: the state, the travel [mm] and its curvature moments, and how many
#: steps it refined.
KernelResult = tuple[KernelState, float, float, float, int]


def track(vt: float, kv: float, grip: float, v_ref2: float,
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
    if ax < SERIES_BELOW:  # the curve's series, as drivetrain._curve
        val, slope = ax / 2.0 - ax * ax / 6.0, 0.5 - ax / 3.0
    else:
        e = math.exp(-ax)
        val, slope = 1.0 - (1.0 - e) / ax, (1.0 - e - ax * e) / (ax * ax)
    sl = grip * slope * inv_scale / dn
    return (grip * val if x >= 0.0 else -grip * val), sl, sl * (1.0 - dv * vt / dd), dn


def solve_dense(d: tuple[float, float, float], c0: float, a: tuple[float, float, float],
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


def integrate(consts: tuple[float, ...], coarse: StepConstants, fine: StepConstants,
              refine: int, lim: float, locked: bool, a: tuple[float, float, float],
              x: KernelState, voltage_v: float, n: int,
              cell: Callable[[float], Cell]) -> KernelResult:
    """``n`` steps of the length of ``coarse`` from the state ``x`` at motor voltage
    ``voltage_v``, the geometry from ``cell`` (a path's cell lookup) at the start of
    each step. With ``refine > 1`` a step that would change a track's slip speed by more
    than ``lim`` times its ``sqrt(v_t^2 + v_ref^2)`` is redone as ``refine`` steps of
    ``fine``'s length. The locked drive takes its outputs' speeds as ``q / G`` and solves
    its 2 x 2 system where the differentials solve theirs."""
    (rs, _, inv_scale, v_ref2, kt_nw, r_m, visc_in, worm, inv_wc, visc_out, mass, crr,
     inv_vroll, inv_g, pivot, _) = consts
    check = refine > 1
    a1, a2, a3 = a
    i, q, q1, q2, q3, v, s, shaft, ang1, ang2, ang3 = x
    lo = hi = ref = 0.0
    b = m = ZEROS
    travel = mom1 = mom2 = 0.0
    refined = 0
    for _ in range(n):
        hs, hk, inv_m00, c_in, d_out, h_rs2, h_worm, mh_rs = coarse
        left = 1
        trial = check
        while left:
            if not lo <= s < hi:
                lo, hi, ref, b, m = cell(s)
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
            f1, sl1, ts1, dn1 = track(rs * q1, k1 * v, (b[3] + m[3] * d) * n1, v_ref2,
                                      inv_scale)
            f2, sl2, ts2, dn2 = track(rs * q2, k2 * v, (b[4] + m[4] * d) * n2, v_ref2,
                                      inv_scale)
            f3, sl3, ts3, dn3 = track(rs * q3, k3 * v, (b[5] + m[5] * d) * n3, v_ref2,
                                      inv_scale)
            y = v * inv_vroll
            th_v = 1.0 if y > 20.0 else -1.0 if y < -20.0 else math.tanh(y)
            y = w0 * inv_wc
            th_w = 1.0 if y > 20.0 else -1.0 if y < -20.0 else math.tanh(y)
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
                dq1 = dq2 = dq3 = 0.0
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
                    dq1, dq2, dq3, dv_ = solve_dense(
                        (d1, d2, d3), c0, a, (rq1, rq2, rq3), (cv1, cv2, cv3),
                        (vq1, vq2, vq3), mvv, bv)
                dq = 0.0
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
                    refined += 1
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
    return (i, q, q1, q2, q3, v, s, shaft, ang1, ang2, ang3), travel, mom1, mom2, refined
