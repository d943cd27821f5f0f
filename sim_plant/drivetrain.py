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

import hashlib
import importlib
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
from numpy.typing import NDArray

from sim_plant import kernel as python_kernel
from sim_plant.geometry import GeometryPath, TrackGeometry
from sim_plant.kernel import SERIES_BELOW, StepConstants
from sim_plant.params import RobotParams

DIFFERENTIALS: dict[str, tuple[float, float, float] | None] = {
    "three_output": (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0),
    "cascade": (0.5, 0.25, 0.25),
    "locked": None,
}

Array = NDArray[np.float64]

#: The compiled kernel's module (built from :mod:`sim_plant.kernel` by setup.py).
COMPILED_KERNEL = "sim_plant._kernel_c"
#: The files it is built from; it carries their SHA-256 (``SOURCE_SHA256``).
KERNEL_SOURCES = ("kernel.py", "kernel.pxd")
#: ``INPIPE_KERNEL``: ``auto`` (the compiled kernel if it is built from these sources),
#: ``python`` or ``compiled`` (an error if it is missing or stale).
KERNEL_CHOICES = ("auto", "python", "compiled")


def kernel_sources_sha256() -> str:
    """The SHA-256 of the kernel's source files, in order."""
    digest = hashlib.sha256()
    here = Path(__file__).parent
    for name in KERNEL_SOURCES:
        digest.update((here / name).read_bytes())
    return digest.hexdigest()


def load_kernel(choice: str | None = None) -> ModuleType:
    """The kernel module: ``choice`` (default: the ``INPIPE_KERNEL`` environment variable,
    else ``auto``) as in :data:`KERNEL_CHOICES`. A compiled module built from other
    sources than those beside it (the sources edited, not rebuilt) is not used: ``auto``
    says so once and takes the Python kernel."""
    from inpipe.errors import ConfigError

    choice = os.environ.get("INPIPE_KERNEL", "auto") if choice is None else choice
    if choice not in KERNEL_CHOICES:
        raise ConfigError(f"INPIPE_KERNEL={choice!r}: choose from {', '.join(KERNEL_CHOICES)}")
    if choice == "python":
        return python_kernel
    try:
        compiled = importlib.import_module(COMPILED_KERNEL)
    except ImportError:
        if choice == "compiled":
            raise ConfigError(f"INPIPE_KERNEL=compiled: {COMPILED_KERNEL} is not built "
                              "(pip install -e . with a C compiler)") from None
        logging.getLogger(__name__).warning(
            "%s is not built (installed without a C compiler or Cython): the plant runs "
            "the Python kernel (slower: docs/physics-speed.md)", COMPILED_KERNEL)
        return python_kernel
    if getattr(compiled, "SOURCE_SHA256", None) != kernel_sources_sha256():
        why = (f"{COMPILED_KERNEL} was built from other sources than sim_plant/kernel.py "
               "and kernel.pxd: rebuild it (make .venv/.installed)")
        if choice == "compiled":
            raise ConfigError(f"INPIPE_KERNEL=compiled: {why}")
        logging.getLogger(__name__).warning("%s; using the Python kernel", why)
        return python_kernel
    return compiled


#: The kernel :meth:`Drivetrain.integrate` runs: chosen by :func:`kernel` when the first
#: drivetrain is made (not at import, so that a bad ``INPIPE_KERNEL`` is the command's
#: one-line error, not an import's traceback).
KERNEL: ModuleType | None = None


def kernel() -> ModuleType:
    """The kernel the drivetrains run (:func:`load_kernel` once, then kept)."""
    global KERNEL
    if KERNEL is None:
        KERNEL = load_kernel()
    return KERNEL


def traction(slip: float, scale: float) -> tuple[float, float]:
    """Janosi-Hanamoto traction curve, normalised: ``(F / (mu N), dF/ds / (mu N))``.

    ``F / (mu N) = sign(s) [1 - (1 - exp(-x)) / x]`` with ``x = |s| / scale``.
    """
    value, slope = _curve(abs(slip) / scale)
    return (math.copysign(value, slip), slope / scale)


def _curve(x: float) -> tuple[float, float]:
    """The curve and its slope at ``x = |s| / scale >= 0`` (its series near 0)."""
    if x < SERIES_BELOW:
        return x / 2.0 - x * x / 6.0, 0.5 - x / 3.0
    e = math.exp(-x)
    return 1.0 - (1.0 - e) / x, (1.0 - e - x * e) / (x * x)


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
        kernel()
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
        """:meth:`integrate` through the kernel (:mod:`sim_plant.kernel`, compiled where
        it was built: :data:`KERNEL`)."""
        coarse = self._length_constants(h)
        fine = self._length_constants(h / refine) if refine > 1 else coarse
        q = state.q[0]
        q1, q2, q3 = (q, q, q) if self.locked else state.q
        ang1, ang2, ang3 = state.sprocket_angle_rad
        x = (state.current_a, q, q1, q2, q3, state.body_speed_m_s, state.position_mm,
             state.shaft_angle_rad, ang1, ang2, ang3)
        # the slip change's limit, times the track's |v_t|-scale
        lim = slip_change * self._consts[15]
        x, travel, mom1, mom2, refined = kernel().integrate(
            self._consts, coarse, fine, refine, lim, self.locked, self._a, x, voltage_v, n,
            path.cell)
        i, q, q1, q2, q3, v, s, shaft, ang1, ang2, ang3 = x
        self.refined_steps += refined
        state.current_a = i
        state.q = (q,) if self.locked else (q1, q2, q3)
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
