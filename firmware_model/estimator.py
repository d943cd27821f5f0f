"""Per-track slip, distance, speed and bend estimation: an extended Kalman filter.

Runs inside the firmware's control step on the frames the firmware received, and only on
them (encoder counts, gyro, odometer wheel); it never sees plant state.

State (SI-ish units that keep the numbers near 1)::

    x = [d, v, c1, c2, sA, sB, sC, by, bz]

``d`` distance along the pipe since start (mm), ``v`` body speed (mm/s; the mean over
the control period just ended, as every speed measurement below is a count difference
over that period), ``(c1, c2)`` the bend curvature vector seen from the body (1/mm; c1
towards track A, c2 towards the body's z axis, 90 degrees on from A towards B), ``s_i``
the slip of track i (fraction, as in the reference: ``s = (v_t - v_c) / v_t``), ``by,
bz`` the gyro's y and z biases (rad/s). All but ``d`` are random walks; ``d`` integrates
``v`` over the period: ``d_k = d_(k-1) + v_k dt`` with ``v_k = v_(k-1) + w_k``, so the
speed's walk ``w`` enters ``d`` over the whole period (``Q_dd = q dt^2``, ``Q_dv = q
dt``; why the period mean: docs/estimator-period-mean-speed.md).

Measurements (each used when its frame arrived this period)::

    sprocket i   v_t,i = k_i v / (1 - s_i),  k_i = 1 - r (c . u_i)     (bend kinematics)
    input shaft  r_s w_u / G = sum_j w_j v_t,j   (the differential's speed law, weights
                 w = 1/3 each for the three-output differential, 1/2, 1/4, 1/4 cascade)
    gyro         g_y = -v c2 + b_y,  g_z = v c1 + b_z       (|omega| = v |kappa|)
    odometer     v_o = k_o v,  k_o = 1 - r (c . u_o)         (unloaded wheel, no slip state)

Observability: the three sprocket encoders fix each ``k_i v / (1 - s_i)``; slip common to
all tracks trades against ``v``. The odometer wheel (or, in a bend, the gyro's
``v |kappa|``) pins ``v`` and so the common mode. Without those the common-mode part of
the slip covariance only grows, the per-track standard deviations stay above
``valid_std`` and the estimates are flagged not valid: the filter says "not observable"
instead of giving a confident number.

What limits the distance: the odometer wheel is the only common-mode speed reference,
so its own scale error and slip (about -0.15 % together in the simulated wheel) pass
into ``d`` in full; no state can learn them, as they trade exactly against the
common-mode slip (a scale state fitted against the slips' pull to zero drags ``d``
towards the slipping tracks). In a bend the wheel's wall speed ``k_o v`` also needs the
curvature, and a gyro-bias error ``b`` gives a curvature error ``b / v``: over the
bends ``d`` is then off by up to ``r |b| / (k_o v)`` (0.09 % for a 0.0003 rad/s bias
error in the paper's bends), with the sign of the bias error; the standstill
calibration hold bounds ``b`` (docs/calibration-hold.md).

What stays weakly observable: at constant speed a gyro bias ``b`` looks like a constant
curvature offset ``b / v``, and the sprocket encoders cannot tell a curvature offset from
a fixed pattern of differential slips. Two things resolve it: the robot is launched in
straight pipe (small initial curvature variance), so the first seconds of gyro readings
give the bias, and the slips' weak pull to zero. What is left is about ``r b / v`` of
slip pattern (0.3 points for a 0.001 rad/s bias at 50 mm/s).

The accelerometer frame is received but not fused: along the pipe its reading is
``dv/dt`` plus the gravity component along an unknown pipe pitch, across it the gravity
projection (9.8 m/s^2) swamps the centripetal ``v^2 kappa`` (0.006 m/s^2 here), so without
an attitude solution it adds no information on slip, and integrating it drifts.

Why an EKF, not a UKF: the measurement functions are smooth, only mildly nonlinear
(products ``v c`` and ``v / (1 - s)``) and their Jacobians are a few lines of closed form;
the process model is linear. An EKF linearised at the prior is accurate to well below the
encoder quantisation here, and costs one Jacobian per step, where filterpy's UKF with
2n + 1 = 19 sigma points evaluates the model 19 times and needs a Cholesky factor per
step: several times the cost on a motor-driver MCU for no accuracy the sensors can show.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dbc import Codec, Decoded
from dbc.codec import COUNTER_MODULO, Value
from firmware_model.calibration import DriveCalibration
from firmware_model.encoder import Encoder
from firmware_model.map_match import (
    DistanceFix,
    MapEventKind,
    MapMatchConfig,
    MapMatcher,
    PipeMap,
)

Array = NDArray[np.float64]
TRACK_NAMES = ("A", "B", "C")
DIM_X = 9
_D, _V, _C1, _C2, _S, _BY, _BZ = 0, 1, 2, 3, 4, 7, 8
#: Frames the estimator reads (the firmware forwards every accepted frame).
ESTIMATOR_INPUTS = ("PLANT_MotorEncoder", "PLANT_TrackEncoders", "PLANT_ImuGyro",
                    "PLANT_ImuAccel", "PLANT_Odometer")
#: Frames the estimator sends each control period, in this order (after MAP_FRAMES).
ESTIMATE_FRAMES = ("FW_SlipEstimate", "FW_SlipStd", "FW_OdometryEstimate",
                   "FW_BendEstimate")
#: Frames sent each control period before those when the firmware has the pipe map.
MAP_FRAMES = ("FW_MapEstimate", "FW_MapEvent")
#: Segment signal value for "unknown".
_NO_SEGMENT = 255
_MAX_SLIP = 0.9
#: Measurement groups that measure the speed (re-acquired together, see ``step``).
_SPEED_GROUPS = ("A", "B", "C", "shaft", "odometer")
#: Chi-square quantiles at 99.9 % for 1, 2 and 3 degrees of freedom (the gate).
_CHI2_GATE = {1: 10.828, 2: 13.816, 3: 16.266}
#: Most measurement rows of one step: the ZUPT or three tracks, the shaft, the gyro (2),
#: the map (2), the odometer wheel.
_MAX_ROWS = 10


@dataclass(frozen=True)
class EstimatorConfig:
    """The robot and pipe as the firmware knows them, and the filter's tuning."""

    pipe_inner_radius_mm: float
    #: Sprockets, encoders and differential law: the firmware's own (one declaration).
    drive: DriveCalibration
    odometer_wheel_diameter_mm: float
    odometer_encoder_cpr: int
    odometer_roll_deg: float
    #: White noise of one gyro sample, 1 sigma (the IMU's data sheet figure).
    gyro_noise_rad_s: float
    # -- tuning (per control period unless stated) ---------------------------------------
    speed_walk_mm_s: float = 2.0
    #: Curvature change per mm travelled, 1/mm^2: about the steepest bend entry, 1/R
    #: over a contact length (2.4e-3 / 122 mm = 2e-5 in the paper's bends).
    curvature_walk_per_mm2: float = 1.5e-5
    curvature_walk_floor_per_mm: float = 1.0e-7
    #: In a joint's ramp (the map matches and gives no curvature there) without a speed
    #: reference (no odometer wheel) the curvature walks this many times faster: the
    #: ramp's slope (K / L_c per mm) is 1.3 sigma of the walk per period, and a lagging
    #: curvature turns the gyro's ``v c`` into a speed error (docs/map-joint-ramps.md).
    ramp_curvature_walk_factor: float = 3.0
    slip_walk: float = 0.0035
    #: Without a speed reference (no odometer wheel) and with the robot's contact wholly
    #: in mapped straight pipe (or in a bend's exit ramp), the slips walk this fraction
    #: of ``slip_walk``: the common-mode slip cannot be observed there, and freely
    #: walking differential slips drag it (and the speed) off by 2-3 % within seconds
    #: (docs/map-straight-slip-walk.md, docs/map-joint-ramps.md).
    unreferenced_slip_walk_fraction: float = 0.3
    #: Slips are random walks with a weak pull to zero (first-order Gauss-Markov with
    #: this correlation time): it decides the direction the encoders cannot (a
    #: constant curvature offset looks like a fixed pattern of slips), see above.
    slip_correlation_s: float = 2.0
    #: Where the speed is referenced (the odometer wheel, or a bend's plateau where the
    #: map's curvature and the gyro pin it) a slip beyond this is pulled as one of this
    #: size: the measurements tell a large slip there. The full pull of the locked
    #: drive's 42 % slip (0.42 points per period, more than the slip's walk) biased the
    #: common mode and the speed (docs/slip-pull-limit.md).
    slip_pull_limit: float = 0.1
    gyro_bias_walk_rad_s: float = 2.0e-6
    #: Model error added to the quantisation noise of every speed measurement.
    speed_model_noise_mm_s: float = 0.07
    #: Variance of the quantisation of a count difference (counts^2) as the filter sees
    #: it: less than the 1/6 of two independent floors, as consecutive differences share
    #: a floor and their errors cancel over the filter's memory (docs/estimator-noise.md).
    count_quantisation_var: float = 1.0 / 12.0
    #: One-sigma of the zero-velocity update at standstill (mm/s): the braked robot is
    #: held by the self-locking worm; zero counts bound |v| to one count per period.
    zupt_speed_std_mm_s: float = 0.05
    initial_speed_std_mm_s: float = 1.0
    #: The robot is launched in straight pipe (R > 50 m): with the curvature known at
    #: the start, the first seconds of gyro readings give its bias (see above).
    initial_curvature_std_per_mm: float = 2.0e-5
    initial_slip_std: float = 0.01
    initial_gyro_bias_std_rad_s: float = 0.001
    #: A slip estimate is valid (observable) when its one-sigma is below this; the
    #: common-mode slip (mean of the three) when its one-sigma is below
    #: ``common_valid_std``. Both are well under the slips' stationary prior (0.035 per
    #: track, 0.020 common at the defaults): only measurements bring them there.
    valid_std: float = 0.01
    common_valid_std: float = 0.006
    #: Innovation gate: the chi-square test allows, on top of the prior, a slip step of
    #: this one-sigma (a track running onto an oil patch slips 0.2 within two periods),
    #: a speed jump and a curvature jump of these; a frozen encoder (0 against 50 mm/s)
    #: is far outside.
    gate_slip_std: float = 0.1
    gate_speed_std_mm_s: float = 5.0
    gate_curvature_std_per_mm: float = 2.0e-4
    #: Longest span between two samples a count speed is taken over (lost frames).
    max_span_periods: int = 5
    #: An input that gave no accepted measurement for this long makes the estimates
    #: that rest on it invalid (sensor silence, a frozen or implausible value).
    input_timeout_s: float = 0.1
    #: A track rejected by the gate this long while its encoder moves is re-acquired:
    #: its slip variance is widened to ``reacquire_slip_std^2`` (a real large slip).
    reacquire_s: float = 0.5
    reacquire_slip_std: float = 0.3
    #: When every speed measurement was rejected this many periods in a row, the speed
    #: variance is widened to ``reacquire_speed_std_mm_s^2`` and the gate retried.
    speed_reacquire_periods: int = 3
    reacquire_speed_std_mm_s: float = 100.0
    #: A slip estimate beyond this is at the model's limit (s = 1 is a track that
    #: does not move the body): not valid.
    plausible_slip: float = 0.8
    #: Relative calibration uncertainty of the distance's speed reference: the
    #: odometer wheel's scale and slip (with the wheel), the common-mode slip the tracks
    #: cannot see (without it). It is a systematic error, so it adds to the distance's
    #: one-sigma in proportion to the distance since the last map fix, and a map fix
    #: weighs against that (docs/estimator-noise.md).
    odometer_scale_std: float = 0.002
    track_scale_std: float = 0.05
    #: The pipe map (firmware_model/map_match.py), given at configuration time; None:
    #: no map matching (dead reckoning only, ``--no-map``).
    pipe_map: PipeMap | None = None
    #: Curvature is reported as a bend when it exceeds this many sigmas and 0.2 1/m.
    bend_sigmas: float = 3.0
    bend_min_per_mm: float = 0.0002

    @property
    def odometer_mm_per_count(self) -> float:
        return math.pi * self.odometer_wheel_diameter_mm / self.odometer_encoder_cpr


@dataclass(frozen=True)
class Measurements:
    """One control period's measurements; None where no fresh sample arrived.

    Count speeds are count differences over the span of the two samples they came from,
    ``*_periods`` control periods (more than one after lost frames; the alive counters
    give the span), ending this period. ``track_speed_mm_s`` entries are None for a
    track whose sample is missing."""

    track_speed_mm_s: tuple[float | None, float | None, float | None] | None = None
    track_periods: tuple[int, int, int] = (1, 1, 1)
    #: Input-shaft speed expressed as r_s w_u / G (mm/s).
    shaft_speed_mm_s: float | None = None
    shaft_periods: int = 1
    gyro_yz_rad_s: tuple[float, float] | None = None
    odometer_speed_mm_s: float | None = None
    odometer_periods: int = 1
    #: The map's curvature magnitude here and its one-sigma (1/mm), where the map
    #: matcher is sure of the segment (firmware_model/map_match.py); None elsewhere.
    map_curvature: tuple[float, float] | None = None
    #: The encoders show standstill (no count on any sprocket, the input shaft or the
    #: odometer wheel this period): a zero-velocity update (ZUPT) replaces the speed
    #: measurements, see :meth:`SlipEstimator.step`.
    standstill: bool = False
    #: No speed reference (no odometer wheel fitted) and the robot's contact wholly in
    #: straight pipe by the map, or on its way out of a bend (the exit ramp, where the
    #: map gives no curvature): the slips walk less
    #: (``EstimatorConfig.unreferenced_slip_walk_fraction``; docs/map-joint-ramps.md).
    straight_unreferenced: bool = False
    #: No speed reference (no odometer wheel), the map matches but gives no curvature
    #: here (a joint's ramp, or the distance too uncertain to say): the curvature walks
    #: faster (``EstimatorConfig.ramp_curvature_walk_factor``).
    joint_ramp: bool = False
    #: The speed is referenced: the odometer wheel is fitted and healthy, or the map's
    #: curvature pins the speed through the gyro (a bend's plateau); a large slip's
    #: pull to zero is bounded (``EstimatorConfig.slip_pull_limit``).
    speed_referenced: bool = False


@dataclass(frozen=True)
class Estimate:
    """The filter's output after one step."""

    time_s: float
    distance_mm: float
    distance_std_mm: float
    speed_mm_s: float
    curvature_per_mm: tuple[float, float]
    curvature_per_m: float
    bend_orientation_deg: float
    bend_valid: bool
    slip: tuple[float, float, float]
    slip_std: tuple[float, float, float]
    slip_valid: tuple[bool, bool, bool]
    common_mode_observable: bool
    #: The distance rests on inputs that are present and consistent.
    distance_valid: bool = True
    #: Map-matched position (None without the pipe map).
    map: MapPosition | None = None


@dataclass(frozen=True)
class MapPosition:
    """Where the map matcher puts the robot, and its latest event."""

    network_distance_mm: float
    network_distance_std_mm: float
    segment: int
    matched: bool
    mismatch: bool
    event: MapEventKind
    event_seq: int
    event_segment: int
    event_correction_mm: float
    event_fix_std_mm: float


def _units(roll_deg: float) -> tuple[float, float]:
    a = math.radians(roll_deg)
    return (math.cos(a), math.sin(a))


class SlipEstimator:
    """The EKF itself (filterpy's ExtendedKalmanFilter), on physical measurements.

    A step's measurement rows are written into preallocated buffers (``H`` at most
    ``_MAX_ROWS`` x 9, ``z``, ``h(x)``, ``R``'s diagonal) and gated and used as one batch;
    F and Q are cached per period length, Q's curvature walk set in place."""

    def __init__(self, config: EstimatorConfig) -> None:
        cfg = config
        self.config = cfg
        from filterpy.kalman import ExtendedKalmanFilter  # scipy: only where a filter runs
        from scipy.linalg import lapack  # type: ignore[import-untyped]  # (no stubs)

        #: LAPACK's general solver (what ``np.linalg.solve`` calls, without its checks
        #: and conversions: a third of the cost for these sizes).
        self._gesv = lapack.dgesv

        self.ekf = ExtendedKalmanFilter(dim_x=DIM_X, dim_z=7)
        x = np.zeros((DIM_X, 1))
        self.ekf.x = x
        p0 = np.array([1e-6, cfg.initial_speed_std_mm_s ** 2,
                       cfg.initial_curvature_std_per_mm ** 2,
                       cfg.initial_curvature_std_per_mm ** 2,
                       *([cfg.initial_slip_std ** 2] * 3),
                       cfg.initial_gyro_bias_std_rad_s ** 2,
                       cfg.initial_gyro_bias_std_rad_s ** 2])
        self.ekf.P = np.diag(p0)
        self._track_units = tuple(_units(120.0 * i) for i in range(3))
        self._odo_unit = _units(cfg.odometer_roll_deg)
        self._weights = np.asarray(cfg.drive.differential_weights, dtype=float)
        self._h: Array = np.zeros((0, DIM_X))
        self._hx: Array = np.zeros((0, 1))
        self._dt = 0.02
        q = np.zeros(DIM_X)
        q[_V] = cfg.gate_speed_std_mm_s ** 2
        q[_C1] = q[_C2] = cfg.gate_curvature_std_per_mm ** 2
        q[_S:_S + 3] = cfg.gate_slip_std ** 2
        self._gate_q_diag = q
        self._eye = np.eye(DIM_X)
        self._speed_lost = 0  # consecutive steps with every speed measurement rejected
        self._process_cache: dict[tuple[float, bool, bool], tuple[Array, Array]] = {}
        # -- constants of the measurement model, and its buffers (filled each step) --------
        self._sprocket_mm = cfg.drive.sprocket_mm_per_count
        self._odometer_mm = cfg.odometer_mm_per_count
        rs = cfg.drive.sprocket_diameter_mm / 2.0
        self._shaft_mm = cfg.drive.shaft_rad_per_count * rs / cfg.drive.differential_ratio
        self._zupt_var = cfg.zupt_speed_std_mm_s ** 2
        self._gyro_var = cfg.gyro_noise_rad_s ** 2
        self._curv_floor2 = cfg.curvature_walk_floor_per_mm ** 2
        self._noise_cache: dict[tuple[float, float, int], float] = {}
        self._third = np.full(3, 1.0 / 3.0)
        self._track_rows = np.zeros((3, DIM_X))
        self._track_pred = np.zeros(3)
        self._hbuf = np.zeros((_MAX_ROWS, DIM_X))
        self._zbuf = np.zeros(_MAX_ROWS)
        self._hxbuf = np.zeros(_MAX_ROWS)
        self._rbuf = np.zeros(_MAX_ROWS)
        #: The step's measurement groups: (name, first row, rows).
        self._groups: list[tuple[str, int, int]] = []
        self._hp: Array = np.zeros((0, DIM_X))
        self._hph: Array = np.zeros((0, 0))
        self._y: Array = np.zeros(0)

    # -- model -----------------------------------------------------------------------
    def _predict(self, dt: float, standstill: bool = False,
                 straight_unreferenced: bool = False, joint_ramp: bool = False,
                 speed_referenced: bool = False) -> None:
        ekf = self.ekf
        f, q = self._process(dt, standstill, straight_unreferenced and not standstill)
        x = np.dot(f, ekf.x)
        if speed_referenced and not standstill:
            f = self._bounded_pull(f, x)
        if not standstill:  # the curvature walks with the distance travelled
            cfg = self.config
            walk = cfg.curvature_walk_per_mm2 * abs(float(ekf.x[_V, 0])) * dt
            if joint_ramp:
                walk *= cfg.ramp_curvature_walk_factor
            q[_C1, _C1] = q[_C2, _C2] = walk * walk + self._curv_floor2
        # filterpy's ``predict`` (x = F x, P = F P F^T + Q) without the control input and
        # the copies of the prior it keeps (nothing here reads them)
        ekf.x = x
        ekf.P = np.dot(np.dot(f, ekf.P), f.T) + q

    def _bounded_pull(self, f: Array, x: Array) -> Array:
        """Bound the slips' pull to zero (``slip_pull_limit``) in the predicted ``x``
        (9 x 1, changed in place): a slip ``s`` beyond the limit ``a`` is predicted as
        ``s - (1 - decay) a sign(s)``, whose Jacobian is 1; returns F with those
        tracks' decay replaced by 1 (a copy; ``f`` itself when no slip is beyond)."""
        limit = self.config.slip_pull_limit
        xl = self.ekf.x[_S:_S + 3, 0].tolist()
        if max(xl) <= limit and min(xl) >= -limit:
            return f
        f = f.copy()
        for j, s in enumerate(xl):
            if abs(s) > limit:
                i = _S + j
                x[i, 0] = s - (1.0 - f[i, i]) * math.copysign(limit, s)
                f[i, i] = 1.0
        return f

    def _process(self, dt: float, standstill: bool,
                 straight_unreferenced: bool = False) -> tuple[Array, Array]:
        """F and Q for a period of ``dt``, cached (the moving Q's curvature walk is set in
        place by :meth:`_predict` each step); ``straight_unreferenced``: the slips' walk
        reduced (:attr:`Measurements.straight_unreferenced`)."""
        key = (dt, standstill, straight_unreferenced)
        cached = self._process_cache.get(key)
        if cached is not None:
            return cached
        cfg = self.config
        f = np.eye(DIM_X)
        f[_D, _V] = dt
        # at standstill the curvature seen from the body cannot change and a slip is not
        # defined: both are held (no walk, no pull to zero)
        decay = 1.0 if standstill else math.exp(-dt / cfg.slip_correlation_s)
        for j in range(3):
            f[_S + j, _S + j] = decay
        q = np.zeros((DIM_X, DIM_X))
        q_v = cfg.speed_walk_mm_s ** 2
        # v is the period-mean speed: d_k = d_(k-1) + (v_(k-1) + w) dt (docstring)
        q[_D, _D] = q_v * dt * dt
        q[_D, _V] = q[_V, _D] = q_v * dt
        q[_V, _V] = q_v
        walk = cfg.slip_walk * (cfg.unreferenced_slip_walk_fraction
                                if straight_unreferenced else 1.0)
        for j in range(3):
            q[_S + j, _S + j] = 0.0 if standstill else walk ** 2
        q[_BY, _BY] = q[_BZ, _BZ] = cfg.gyro_bias_walk_rad_s ** 2
        if len(self._process_cache) > 8:  # a real-time clock's periods all differ
            self._process_cache.clear()
        self._process_cache[key] = (f, q)
        return f, q

    def _span_noise(self, mm_per_count: float, periods: int) -> float:
        """Variance of a count speed over ``periods`` control periods taken as this
        period's mean speed: quantisation (``count_quantisation_var``) over the span,
        model error, and the speed's walk inside the span (the mean over n
        periods differs from the last one's by ``q (n - 1)(2n - 1) / 6n``). Cached."""
        key = (mm_per_count, self._dt, periods)
        cached = self._noise_cache.get(key)
        if cached is not None:
            return cached
        cfg = self.config
        n = max(periods, 1)
        quant = mm_per_count / (n * self._dt)
        walk = cfg.speed_walk_mm_s ** 2 * (n - 1) * (2 * n - 1) / (6.0 * n)
        value = quant * quant * cfg.count_quantisation_var + cfg.speed_model_noise_mm_s ** 2 \
            + walk
        if len(self._noise_cache) > 32:
            self._noise_cache.clear()
        self._noise_cache[key] = value
        return value

    def _model(self, m: Measurements) -> int:
        """Measurement groups (one per sensor, gated one by one) for what arrived, written
        into the row buffers; returns the number of rows."""
        xl = self.ekf.x[:, 0].tolist()
        v, c1, c2 = xl[_V], xl[_C1], xl[_C2]
        r = self.config.pipe_inner_radius_mm
        h, z, hx, var = self._hbuf, self._zbuf, self._hxbuf, self._rbuf
        h.fill(0.0)
        groups = self._groups
        groups.clear()
        moving = not m.standstill
        n = 0
        if not moving:  # ZUPT: v = 0 instead of the (all zero) encoder speeds
            h[n, _V] = 1.0
            z[n], hx[n], var[n] = 0.0, v, self._zupt_var
            groups.append(("zupt", n, 1))
            n += 1
        n = self._encoder_rows(n, m, xl)
        if m.gyro_yz_rad_s is not None:
            h[n, _V], h[n, _C2], h[n, _BY] = -c2, -v, 1.0
            h[n + 1, _V], h[n + 1, _C1], h[n + 1, _BZ] = c1, v, 1.0
            z[n], z[n + 1] = m.gyro_yz_rad_s
            hx[n], hx[n + 1] = -v * c2 + xl[_BY], v * c1 + xl[_BZ]
            var[n] = var[n + 1] = self._gyro_var
            groups.append(("gyro", n, 2))
            n += 2
        if m.map_curvature is not None:
            n = self._map_rows(n, m.map_curvature, c1, c2)
        if m.odometer_speed_mm_s is not None and moving:
            u1, u2 = self._odo_unit
            k = 1.0 - r * (c1 * u1 + c2 * u2)
            h[n, _V], h[n, _C1], h[n, _C2] = k, -r * u1 * v, -r * u2 * v
            z[n], hx[n] = m.odometer_speed_mm_s, k * v
            var[n] = self._span_noise(self._odometer_mm, m.odometer_periods)
            groups.append(("odometer", n, 1))
            n += 1
        return n

    def _encoder_rows(self, n: int, m: Measurements, xl: list[float]) -> int:
        """The sprocket encoders' rows and the input shaft's (their weighted sum) from row
        ``n`` on; the three track rows are written in place when all three were
        measured, else into a side buffer from which the measured ones are copied."""
        v, c1, c2 = xl[_V], xl[_C1], xl[_C2]
        r = self.config.pipe_inner_radius_mm
        h, z, hx, var, groups = self._hbuf, self._zbuf, self._hxbuf, self._rbuf, self._groups
        tracks = m.track_speed_mm_s
        moving = not m.standstill
        every = moving and tracks is not None and None not in tracks
        track_rows = h[n:n + 3] if every else self._track_rows
        pred = [0.0, 0.0, 0.0]
        for j, (u1, u2) in enumerate(self._track_units):
            s = min(xl[_S + j], _MAX_SLIP)
            k = 1.0 - r * (c1 * u1 + c2 * u2)
            g = 1.0 / (1.0 - s)
            row = track_rows[j]
            row[_V] = k * g
            row[_C1] = -r * u1 * v * g
            row[_C2] = -r * u2 * v * g
            row[_S + j] = k * v * g * g
            pred[j] = k * v * g
        track_pred = self._track_pred
        track_pred[:] = pred
        if every and tracks is not None:
            periods = m.track_periods
            z[n:n + 3] = tracks
            hx[n:n + 3] = pred
            if periods[0] == periods[1] == periods[2]:
                var[n:n + 3] = self._span_noise(self._sprocket_mm, periods[0])
            else:
                var[n:n + 3] = [self._span_noise(self._sprocket_mm, p) for p in periods]
            groups += (("A", n, 1), ("B", n + 1, 1), ("C", n + 2, 1))
            n += 3
        elif tracks is not None and moving:
            for j, speed in enumerate(tracks):
                if speed is not None:
                    h[n] = track_rows[j]
                    z[n], hx[n] = speed, pred[j]
                    var[n] = self._span_noise(self._sprocket_mm, m.track_periods[j])
                    groups.append((TRACK_NAMES[j], n, 1))
                    n += 1
        if m.shaft_speed_mm_s is not None and moving:
            np.matmul(self._weights, track_rows, out=h[n])
            z[n], hx[n] = m.shaft_speed_mm_s, float(self._weights @ track_pred)
            var[n] = self._span_noise(self._shaft_mm, m.shaft_periods)
            groups.append(("shaft", n, 1))
            n += 1
        return n

    def _map_rows(self, n: int, prior: tuple[float, float], c1: float, c2: float) -> int:
        """The map's curvature as a pseudo-measurement: ``c = 0`` in straight pipe,
        ``|c| = K`` in a bend's plateau (none while the estimate is still near 0)."""
        h, z, hx, var = self._hbuf, self._zbuf, self._hxbuf, self._rbuf
        value, std = prior
        if value == 0.0:
            h[n, _C1] = h[n + 1, _C2] = 1.0
            z[n] = z[n + 1] = 0.0
            hx[n], hx[n + 1] = c1, c2
            var[n] = var[n + 1] = std * std
            self._groups.append(("map", n, 2))
            return n + 2
        kappa = math.hypot(c1, c2)
        if kappa < 0.5 * value:
            return n
        h[n, _C1], h[n, _C2] = c1 / kappa, c2 / kappa
        z[n], hx[n], var[n] = value, kappa, std * std
        self._groups.append(("map", n, 1))
        return n + 1

    def update_distance(self, distance_mm: float, std_mm: float,
                        systematic_std_mm: float = 0.0) -> None:
        """A direct measurement of ``d`` (a map-matched position fix); the distance's
        systematic one-sigma (not in ``P``) is added to its variance first."""
        self.ekf.P[_D, _D] += systematic_std_mm ** 2
        h = np.zeros((1, DIM_X))
        h[0, _D] = 1.0
        self._h, self._hx = h, self.ekf.x[_D:_D + 1, :].copy()
        self.ekf.update(np.array([[distance_mm]]), self._jacobian, self._prediction,
                        R=np.array([[std_mm * std_mm]]))

    def _gate(self, n: int) -> list[str]:
        """Innovation gating of the step's ``n`` rows: a group whose squared Mahalanobis
        distance, against the prior's innovation covariance widened by the largest
        plausible change in one period (``gate_*``: a slip step, a speed jump), exceeds
        the chi-square quantile at 99.9 % for its size is rejected (not used). Keeps
        ``H P``, ``H P H^T`` and the innovations for the update; returns the names of
        the rejected groups."""
        h = self._hbuf[:n]
        hp = h @ self.ekf.P
        hph = hp @ h.T
        s = (hph + (h * self._gate_q_diag) @ h.T).tolist()
        y = self._zbuf[:n] - self._hxbuf[:n]
        self._hp, self._hph, self._y = hp, hph, y
        yl, rl = y.tolist(), self._rbuf[:n].tolist()
        rejected: list[str] = []
        for name, i, size in self._groups:
            if size == 1:
                d2 = yl[i] * yl[i] / (s[i][i] + rl[i])
            else:  # the two gyro axes, or the map's two curvature components
                a, b, c = s[i][i] + rl[i], s[i][i + 1], s[i + 1][i + 1] + rl[i + 1]
                y0, y1 = yl[i], yl[i + 1]
                d2 = (c * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / (a * c - b * b)
            if d2 > _CHI2_GATE[size]:
                rejected.append(name)
        return rejected

    def inflate_speed(self, std_mm_s: float) -> None:
        """Widen the speed's variance to ``std_mm_s^2`` (every speed measurement was
        rejected: the speed estimate, not the sensors, is what is off)."""
        self.ekf.P[_V, _V] = max(float(self.ekf.P[_V, _V]), std_mm_s * std_mm_s)

    def inflate_slip(self, track: int, std: float) -> None:
        """Widen one track's slip variance to ``std^2`` (re-acquiring a track whose
        measurements the gate rejected for long while its encoder kept moving)."""
        i = _S + track
        self.ekf.P[i, i] = max(float(self.ekf.P[i, i]), std * std)

    def step(self, dt: float, m: Measurements) -> list[str]:
        """Predict over ``dt`` seconds, then update with the measurements that pass the
        innovation gate; returns the names of the rejected groups (``A``, ``B``, ``C``,
        ``shaft``, ``gyro``, ``odometer``, ``zupt``, ``map``).

        At standstill (``m.standstill``) this is a zero-velocity update: curvature and
        slips are held in the prediction, and the measurement ``v = 0`` replaces the
        encoder speeds; the gyro then reads its bias alone (``g = -v c2 + b``), which
        makes the bias observable. The firmware's calibration hold after an ARM
        (``FirmwareConfig.calibration_hold_s``) gives every run such a standstill
        before it moves; any later standstill is used the same way."""
        self._dt = dt
        self._predict(dt, m.standstill, m.straight_unreferenced, m.joint_ramp,
                      m.speed_referenced)
        n = self._model(m)
        if n == 0:
            return []
        rejected = self._gate(n)
        groups = self._groups
        if rejected:
            speeds = [g[0] for g in groups if g[0] in _SPEED_GROUPS]
            lost = bool(speeds) and all(name in rejected for name in speeds)
            self._speed_lost = self._speed_lost + 1 if lost else 0
        else:
            self._speed_lost = 0
        if self._speed_lost >= self.config.speed_reacquire_periods:
            # every speed sensor disagrees with the speed estimate: it is the estimate
            # that is off (a start or a recovery after a long silence): widen and retry
            self.inflate_speed(self.config.reacquire_speed_std_mm_s)
            self._speed_lost = 0
            rejected = self._gate(n)
        h, r = self._hbuf[:n], self._rbuf[:n]
        if not rejected:
            self._update(h, self._y, r, self._hp, self._hph)
        else:
            keep = np.ones(n, dtype=bool)
            for name, i, size in groups:
                if name in rejected:
                    keep[i:i + size] = False
            if keep.any():
                self._update(h[keep], self._y[keep], r[keep], self._hp[keep],
                             self._hph[np.ix_(keep, keep)])
        x = self.ekf.x
        slips = x[_S:_S + 3, 0].tolist()
        if max(slips) > _MAX_SLIP or min(slips) < -_MAX_SLIP:
            for j in range(3):
                x[_S + j, 0] = min(max(slips[j], -_MAX_SLIP), _MAX_SLIP)
        return rejected

    def kinematics(self) -> tuple[float, float, float, float, float, float]:
        """Distance and its one-sigma, speed and its one-sigma, gyro biases y and z."""
        x, p = self.ekf.x[:, 0].tolist(), self.ekf.P
        return (x[_D], math.sqrt(max(float(p[_D, _D]), 0.0)), x[_V],
                math.sqrt(max(float(p[_V, _V]), 0.0)), x[_BY], x[_BZ])

    def _update(self, h: Array, y: Array, r: Array, hp: Array, hph: Array) -> None:
        """The EKF update (filterpy's equations, Joseph form) reusing the gate's
        ``H P`` and ``H P H^T``: ``K = P H^T S^-1``, ``x += K y``,
        ``P = (I - K H) P (I - K H)^T + K R K^T``; shapes (m, 9), (m,), (m,), (m, 9),
        (m, m)."""
        ekf = self.ekf
        m = r.size
        hph.flat[::m + 1] += r  # S = H P H^T + R (hph is this step's own, used once)
        _, _, sol, info = self._gesv(hph, hp)
        if info != 0:
            raise np.linalg.LinAlgError("singular innovation covariance")
        k = sol.T
        ekf.x = ekf.x + (k @ y).reshape(-1, 1)
        i_kh = self._eye - k @ h
        ekf.P = i_kh @ ekf.P @ i_kh.T + (k * r) @ k.T

    def _jacobian(self, _x: Array) -> Array:
        return self._h

    def _prediction(self, _x: Array) -> Array:
        return self._hx

    # -- output ----------------------------------------------------------------------
    def estimate(self, time_s: float) -> Estimate:
        cfg = self.config
        x = self.ekf.x[:, 0].tolist()
        p = self.ekf.P
        diag = p.diagonal().tolist()
        sa, sb, sc = (math.sqrt(max(diag[_S + j], 0.0)) for j in range(3))
        w = self._third
        common_std = math.sqrt(max(float(w @ p[_S:_S + 3, _S:_S + 3] @ w), 0.0))
        c1, c2 = x[_C1], x[_C2]
        kappa = math.hypot(c1, c2)
        kappa_std = math.sqrt(max(0.5 * (diag[_C1] + diag[_C2]), 0.0))
        bend = kappa > max(cfg.bend_sigmas * kappa_std, cfg.bend_min_per_mm)
        mu = (-math.degrees(math.atan2(c2, c1))) % 360.0 if bend else 0.0
        valid_std = cfg.valid_std
        return Estimate(
            time_s=time_s,
            distance_mm=x[_D],
            distance_std_mm=math.sqrt(max(diag[_D], 0.0)),
            speed_mm_s=x[_V],
            curvature_per_mm=(c1, c2),
            curvature_per_m=kappa * 1000.0,
            bend_orientation_deg=mu,
            bend_valid=bend,
            slip=(x[_S], x[_S + 1], x[_S + 2]),
            slip_std=(sa, sb, sc),
            slip_valid=(sa < valid_std, sb < valid_std, sc < valid_std),
            common_mode_observable=common_std < cfg.common_valid_std,
        )


#: Samples over which a message's in-time lag is the smallest (see :class:`_SampleClock`).
LAG_WINDOW = 8


@dataclass
class _Sample:
    """One accepted sample of a counting sensor: unwrapped totals and the control period
    it was taken in (from the alive counter)."""

    totals: tuple[int, ...]
    period: int


class _SampleClock:
    """The control period of each sample of one message, from its alive counter.

    A frame's counter steps by one per period it was sent in; the steps since the last
    accepted frame (mod 15) give how many periods lie between the two samples, the
    firmware's step count at arrival resolves whole wraps of the counter (15 periods
    or more of loss). A late frame (delayed into a later period) keeps the period it
    was sent in.

    A sample is this step's when its lag (the step it arrived in minus its period) is
    the smallest of the last :data:`LAG_WINDOW` samples': 0 in lockstep; on two
    free-running clocks the offset between the sender's periods and the firmware's
    steps, which moves when the firmware skips a deadline or the clocks drift apart."""

    def __init__(self) -> None:
        self.counter: int | None = None
        self.period = 0
        self.arrival = 0
        self._lags: deque[int] = deque(maxlen=LAG_WINDOW)

    def in_time(self, period: int, step: int) -> bool:
        """A sample of ``period`` taken at ``step`` is that step's, not a late one."""
        return bool(self._lags) and step - period == min(self._lags)

    def period_of(self, counter: int | None, step: int) -> int | None:
        """The sample's period; None for a repeat of the last counter."""
        if self.counter is None or counter is None:
            period = step
        else:
            delta = (counter - self.counter) % COUNTER_MODULO
            if delta == 0:
                return None
            wraps = max(0, round((step - self.arrival - delta) / COUNTER_MODULO))
            period = self.period + delta + COUNTER_MODULO * wraps
        self.counter, self.period, self.arrival = counter, period, step
        self._lags.append(step - period)
        return period


class _CountInput:
    """A counting sensor (input shaft, the three sprockets, the odometer wheel)."""

    def __init__(self, moduli: tuple[int, ...]) -> None:
        self.encoders = tuple(Encoder(m) for m in moduli)
        self.clock = _SampleClock()
        self.latest: _Sample | None = None  # newest sample since the last step
        self.used: _Sample | None = None  # the sample the last speed ended at
        #: Consecutive samples in which each channel's count did not change.
        self.still = [0] * len(moduli)
        self.seen = False

    def on_frame(self, raws: tuple[int, ...], counter: int | None, step: int) -> None:
        period = self.clock.period_of(counter, step)
        if period is None:
            return
        totals = tuple(e.update(r) for e, r in zip(self.encoders, raws, strict=True))
        self.latest = _Sample(totals, period)
        self.seen = True

    def take(self, step: int, max_periods: int) -> tuple[tuple[int, ...], int] | None:
        """Count differences since the last used sample and their span in periods, if a
        fresh sample (taken this period) arrived; a late or too distant one only becomes
        the new reference."""
        latest, self.latest = self.latest, None
        if latest is None:
            return None
        used, self.used = self.used, latest
        if used is None:
            return None
        n = latest.period - used.period
        if n <= 0 or n > max_periods or not self.clock.in_time(latest.period, step):
            return None
        moved = tuple(a - b for a, b in zip(latest.totals, used.totals, strict=True))
        for j, delta in enumerate(moved):
            self.still[j] = self.still[j] + n if delta == 0 else 0
        return moved, n


#: Inputs whose health the front end follows (measurement group names).
HEALTH_INPUTS = ("A", "B", "C", "shaft", "gyro", "odometer")


@dataclass
class InputHealth:
    """Per input: measurements rejected by the gate, in all and in a row, and control
    periods since the last accepted measurement."""

    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(HEALTH_INPUTS, 0))
    rejected_run: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(HEALTH_INPUTS, 0))
    since_accepted: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(HEALTH_INPUTS, 10 ** 6))
    since_rejected: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(HEALTH_INPUTS, 10 ** 6))

    def end_step(self, used: set[str], rejected: list[str]) -> None:
        for name in HEALTH_INPUTS:
            self.since_accepted[name] += 1
            self.since_rejected[name] += 1
            if name in rejected:
                self.rejected[name] += 1
                self.rejected_run[name] += 1
                self.since_rejected[name] = 0
            elif name in used:
                self.rejected_run[name] = 0
                self.since_accepted[name] = 0

    def healthy(self, name: str, periods: int) -> bool:
        """An accepted measurement and no rejection within the last ``periods``."""
        return self.since_accepted[name] <= periods and self.since_rejected[name] > periods


class EstimatorFrontEnd:
    """Frames in, estimates and estimate frames out: the firmware's estimation task.

    ``on_frame`` takes every accepted, decoded frame (others are ignored); ``step(now)``
    runs once per control period and returns the estimate; ``frame_signals()`` gives the
    DBC signals of the estimate frames to send.

    Count speeds span the periods between the samples they came from (alive counters,
    :class:`_SampleClock`), so a lost frame stretches the next span instead of doubling
    its speed, a duplicate is ignored and a late frame is not taken as this period's.
    Validity is dropped (whatever the covariance says) for a track whose encoder gave
    no accepted measurement for ``input_timeout_s`` or had one rejected by the gate
    within it (silence, a frozen or implausible value), whose count stood still for
    that long while the robot moved, or whose slip estimate sits at the model's limit;
    and for every track and the common mode when the odometer wheel, once seen, is
    quiet or rejected in that time (the tracks and the wheel disagree: the sliding
    robot, whose body moves against its tracks).
    """

    def __init__(self, config: EstimatorConfig, codec: Codec, period_s: float = 0.02) -> None:
        self.config = config
        self.filter = SlipEstimator(config)
        track = codec.wrap_modulus("PLANT_TrackEncoders", "CountA")
        self._shaft = _CountInput((codec.wrap_modulus("PLANT_MotorEncoder", "ShaftCount"),))
        self._tracks = _CountInput((track, track, track))
        self._odometer = _CountInput((codec.wrap_modulus("PLANT_Odometer", "OdometerCount"),))
        self._gyro_clock = _SampleClock()
        self._gyro: tuple[tuple[float, float], int] | None = None
        self._period_s = period_s
        self._sample_period_s = codec.info("PLANT_TrackEncoders").cycle_time_s or period_s
        self._timeout = max(1, round(config.input_timeout_s / period_s))
        self._last_time: float | None = None
        self.health = InputHealth()
        self.matcher = None if config.pipe_map is None else MapMatcher(
            config.pipe_map, MapMatchConfig(gyro_noise_rad_s=config.gyro_noise_rad_s))
        self.last: Estimate | None = None
        self.steps = 0
        #: Systematic part of the distance's one-sigma (mm), see ``odometer_scale_std``.
        self._scale_std_mm = 0.0
        self._last_distance = 0.0
        self._pinned = False
        #: The last step was in straight pipe without a speed reference (see
        #: ``Measurements.straight_unreferenced``): the slips are not observable there.
        self._unreferenced = False
        #: Stationary one-sigma of a slip under its full walk and pull to zero.
        self._slip_stationary_std = config.slip_walk / math.sqrt(
            1.0 - math.exp(-2.0 * period_s / config.slip_correlation_s))
        self._sprocket_mm = config.drive.sprocket_mm_per_count
        self._odometer_mm = config.odometer_mm_per_count
        drive = config.drive
        self._shaft_scale = (drive.shaft_rad_per_count, drive.sprocket_diameter_mm,
                             drive.differential_ratio)

    def on_frame(self, d: Decoded) -> None:
        s = d.signals
        if d.name == "PLANT_MotorEncoder":
            self._shaft.on_frame((int(s["ShaftCount"]),), d.counter, self.steps)
        elif d.name == "PLANT_TrackEncoders":
            self._tracks.on_frame((int(s["CountA"]), int(s["CountB"]), int(s["CountC"])),
                                  d.counter, self.steps)
        elif d.name == "PLANT_ImuGyro":
            period = self._gyro_clock.period_of(d.counter, self.steps)
            if period is not None:
                self._gyro = ((float(s["GyroY"]), float(s["GyroZ"])), period)
        elif d.name == "PLANT_Odometer":
            self._odometer.on_frame((int(s["OdometerCount"]),), d.counter, self.steps)

    def _measurements(self) -> Measurements:
        dt = self._sample_period_s  # a span of n samples is n sensor cycles long
        step, span = self.steps, self.config.max_span_periods
        tracks = shaft = odometer = None
        track_periods = 1
        got = self._tracks.take(step, span)
        if got is not None:
            moved, track_periods = got
            mm, t = self._sprocket_mm, track_periods * dt
            tracks = (moved[0] * mm / t, moved[1] * mm / t, moved[2] * mm / t)
        shaft_periods = odometer_periods = 1
        got = self._shaft.take(step, span)
        if got is not None:
            moved, shaft_periods = got
            rad, diameter, ratio = self._shaft_scale
            shaft = moved[0] * rad / (shaft_periods * dt) * diameter / 2.0 / ratio
        got = self._odometer.take(step, span)
        if got is not None:
            moved, odometer_periods = got
            odometer = moved[0] * self._odometer_mm / (odometer_periods * dt)
        gyro = None
        if self._gyro is not None and self._gyro_clock.in_time(self._gyro[1], step):
            gyro = self._gyro[0]
        self._gyro = None
        standstill = (tracks is not None and all(t == 0.0 for t in tracks)
                      and shaft in (None, 0.0) and odometer in (None, 0.0))
        prior = None
        unreferenced = ramp = False
        if self.matcher is not None and not standstill:
            d, d_std, *_ = self.filter.kinematics()
            prior = self.matcher.curvature_prior(d, math.hypot(d_std, self._scale_std_mm))
            ramp = prior is None and not self.matcher.mismatch and not self._odometer.seen
            # leaving a bend (its exit ramp: no curvature prior) counts as straight pipe
            unreferenced = not self._odometer.seen and not self.matcher.mismatch and (
                self.matcher.in_straight(d) or (ramp and self.matcher.leaving_bend(d)))
        referenced = (self._odometer.seen and self.health.healthy("odometer", self._timeout)
                      ) or (prior is not None and prior[0] > 0.0)
        return Measurements(
            speed_referenced=referenced,
            joint_ramp=ramp,
            straight_unreferenced=unreferenced,
            track_speed_mm_s=tracks,
            track_periods=(track_periods,) * 3,
            shaft_speed_mm_s=shaft,
            shaft_periods=shaft_periods,
            gyro_yz_rad_s=gyro,
            odometer_speed_mm_s=odometer,
            odometer_periods=odometer_periods,
            standstill=standstill,
            map_curvature=prior,
        )

    def step(self, now: float) -> Estimate:
        health = self.health
        if self._last_time is not None and now > self._last_time:
            dt = now - self._last_time
            self._period_s = dt
            reacquire = self._reacquire_periods()
            for j, name in enumerate(TRACK_NAMES):
                if health.rejected_run[name] >= reacquire and not self._frozen(j):
                    self.filter.inflate_slip(j, self.config.reacquire_slip_std)
            m = self._measurements()
            if self._unreferenced and not m.straight_unreferenced:
                # leaving straight pipe without a speed reference: the slips' variance
                # back to what the full walk would have left (the common mode was not
                # observed there; docs/map-straight-slip-walk.md)
                for j in range(3):
                    self.filter.inflate_slip(j, self._slip_stationary_std)
            self._unreferenced = m.straight_unreferenced
            rejected = self.filter.step(dt, m)
            health.end_step(_used(m), rejected)
            pinned = m.map_curvature is not None and m.map_curvature[0] > 0.0 \
                and "map" not in rejected
            kinematics = self.filter.kinematics()
            self._grow_scale_std(pinned, kinematics[0])
            self._match(now, m, kinematics)
        self._last_time = now
        self.last = self._validated(self.filter.estimate(now))
        self.steps += 1
        return self.last

    def _speed_scale_std(self, pinned: bool) -> float:
        """Relative one-sigma of the speed's scale: the odometer wheel's calibration, or
        without it the common-mode slip the tracks cannot see; 0 where the map's
        curvature pins the speed through the gyro (``v = |g| / K``; the filter's P
        holds that error)."""
        cfg = self.config
        if self._odometer.seen and self.health.healthy("odometer", self._timeout):
            return cfg.odometer_scale_std
        return 0.0 if pinned else cfg.track_scale_std

    def _grow_scale_std(self, pinned: bool, d: float) -> None:
        """The systematic part of the distance's one-sigma grows with the distance ``d``
        at the speed's scale uncertainty."""
        self._pinned = pinned
        scale = self._speed_scale_std(pinned)
        self._scale_std_mm += scale * abs(d - self._last_distance)
        self._last_distance = d

    def _match(self, now: float, m: Measurements,
               kinematics: tuple[float, float, float, float, float, float],
               ) -> DistanceFix | None:
        """Map matching on this period's gyro sample (``kinematics``: the filter's, see
        :meth:`SlipEstimator.kinematics`); a matched joint corrects ``d``."""
        if self.matcher is None:
            return None
        d, d_std, v, v_std, by, bz = kinematics
        rate = None
        if m.gyro_yz_rad_s is not None and not m.standstill:
            rate = math.hypot(m.gyro_yz_rad_s[0] - by, m.gyro_yz_rad_s[1] - bz)
        rel = max(self._speed_scale_std(self._pinned), v_std / max(abs(v), 1.0))
        fix = self.matcher.step(now, d, math.hypot(d_std, self._scale_std_mm), v, rel, rate)
        if fix is not None:
            self.filter.update_distance(fix.distance_mm, fix.std_mm, self._scale_std_mm)
            self._scale_std_mm = 0.0
            self._last_distance = self.filter.kinematics()[0]
        return fix

    def _map_position(self, distance_mm: float, std_mm: float) -> MapPosition | None:
        matcher = self.matcher
        if matcher is None:
            return None
        s, segment = matcher.position(distance_mm, std_mm)
        events = matcher.events
        last = events[-1] if events else None
        return MapPosition(
            network_distance_mm=s, network_distance_std_mm=std_mm,
            segment=segment, matched=matcher.matched, mismatch=matcher.mismatch,
            event=MapEventKind.NONE if last is None else last.kind,
            event_seq=len(events) % 256,
            event_segment=_NO_SEGMENT if last is None else last.segment,
            event_correction_mm=0.0 if last is None else last.correction_mm,
            event_fix_std_mm=0.0 if last is None else last.fix_std_mm)

    def _reacquire_periods(self) -> int:
        return max(1, round(self.config.reacquire_s / self._period_s))

    def _frozen(self, track: int) -> bool:
        """The track's count stood still for the input timeout while another sprocket
        or the input shaft moved."""
        return self._frozen_tracks()[track]

    def _frozen_tracks(self) -> tuple[bool, bool, bool]:
        still, limit = self._tracks.still, self._timeout
        moving = 0 in still or self._shaft.still[0] == 0
        return (moving and still[0] >= limit, moving and still[1] >= limit,
                moving and still[2] >= limit)

    def _validated(self, est: Estimate) -> Estimate:
        health, limit = self.health, self._timeout
        odometer_ok = not self._odometer.seen or health.healthy("odometer", limit)
        plausible = self.config.plausible_slip
        frozen = self._frozen_tracks()
        # in straight pipe without a speed reference the common-mode slip is not
        # observable, whatever P says (its walk is reduced there)
        observable = not self._unreferenced
        va, vb, vc = (
            ok and observable and odometer_ok and health.healthy(name, limit)
            and not frozen[j] and abs(est.slip[j]) < plausible
            for j, (name, ok) in enumerate(zip(TRACK_NAMES, est.slip_valid, strict=True)))
        distance_ok = odometer_ok if self._odometer.seen else any(
            health.healthy(name, limit) for name in TRACK_NAMES)
        std = math.hypot(est.distance_std_mm, self._scale_std_mm)
        return Estimate(
            time_s=est.time_s, distance_mm=est.distance_mm, distance_std_mm=std,
            speed_mm_s=est.speed_mm_s, curvature_per_mm=est.curvature_per_mm,
            curvature_per_m=est.curvature_per_m,
            bend_orientation_deg=est.bend_orientation_deg, bend_valid=est.bend_valid,
            slip=est.slip, slip_std=est.slip_std, slip_valid=(va, vb, vc),
            common_mode_observable=est.common_mode_observable and odometer_ok
            and observable,
            distance_valid=distance_ok, map=self._map_position(est.distance_mm, std))

    def frame_signals(self) -> list[tuple[str, dict[str, Value]]]:
        """The estimate frames' signals (physical values), in send order."""
        est = self.last
        if est is None:
            return []
        return estimate_signals(est)


def _used(m: Measurements) -> set[str]:
    """The inputs a step's measurements came from (a ZUPT stands for all count inputs)."""
    used: set[str] = set()
    if m.standstill:
        used |= {"A", "B", "C", "shaft", "odometer"}
    if m.track_speed_mm_s is not None:
        used |= {n for n, v in zip(TRACK_NAMES, m.track_speed_mm_s, strict=True)
                 if v is not None}
    if m.shaft_speed_mm_s is not None:
        used.add("shaft")
    if m.odometer_speed_mm_s is not None:
        used.add("odometer")
    if m.gyro_yz_rad_s is not None:
        used.add("gyro")
    return used


def _clamp(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def map_signals(pos: MapPosition, distance_valid: bool) -> list[tuple[str, dict[str, Value]]]:
    """FW_MapEstimate and FW_MapEvent (values clamped to their DBC ranges; the network
    distance wraps, the DBC's ``Wrapping``)."""
    return [
        ("FW_MapEstimate", {"MapMatched": int(pos.matched), "MapMismatch": int(pos.mismatch),
                            "DistanceValid": int(distance_valid),
                            "Segment": min(pos.segment, _NO_SEGMENT),
                            "NetworkDistance": max(pos.network_distance_mm, 0.0),  # wraps
                            "NetworkDistanceStd": _clamp(pos.network_distance_std_mm, 0.0,
                                                         655.35)}),
        ("FW_MapEvent", {"Event": pos.event.value, "EventSeq": pos.event_seq,
                         "Segment": min(pos.event_segment, _NO_SEGMENT),
                         "Correction": _clamp(pos.event_correction_mm, -327.68, 327.67),
                         "FixStd": _clamp(pos.event_fix_std_mm, 0.0, 655.35)}),
    ]


def estimate_signals(est: Estimate) -> list[tuple[str, dict[str, Value]]]:
    """The estimate frames' signals: MAP_FRAMES (with the map), then ESTIMATE_FRAMES."""
    va, vb, vc = est.slip_valid
    head = [] if est.map is None else map_signals(est.map, est.distance_valid)
    return [
        *head,
        ("FW_SlipEstimate", {"ValidA": int(va), "ValidB": int(vb), "ValidC": int(vc),
                             "CommonModeObservable": int(est.common_mode_observable),
                             "SlipA": est.slip[0], "SlipB": est.slip[1],
                             "SlipC": est.slip[2]}),
        ("FW_SlipStd", {"SlipStdA": est.slip_std[0], "SlipStdB": est.slip_std[1],
                        "SlipStdC": est.slip_std[2]}),
        ("FW_OdometryEstimate", {"Distance": est.distance_mm, "Speed": est.speed_mm_s}),
        ("FW_BendEstimate", {"BendValid": int(est.bend_valid),
                             "Curvature": est.curvature_per_m,
                             "BendOrientation": est.bend_orientation_deg,
                             "DistanceStd": est.distance_std_mm}),
    ]
