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
dt``). (Taking ``v`` as the speed at the period's end, ``Q_dd = q dt^2 / 4``, ``Q_dv = q
dt / 2``, put only half of each speed change into ``d``: the distance lagged by
``v dt / 2``, 0.5 mm after the start ramp.)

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
error, what a 1 s standstill calibration leaves, in the paper's bends; about half that
with the default 3 s hold), with the sign of the bias error.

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
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray

from dbc import Codec, Decoded
from dbc.codec import COUNTER_MODULO, Value
from firmware_model.encoder import Encoder

Array = NDArray[np.float64]
TRACK_NAMES = ("A", "B", "C")
DIM_X = 9
_D, _V, _C1, _C2, _S, _BY, _BZ = 0, 1, 2, 3, 4, 7, 8
#: Frames the estimator reads (the firmware forwards every accepted frame).
ESTIMATOR_INPUTS = ("PLANT_MotorEncoder", "PLANT_TrackEncoders", "PLANT_ImuGyro",
                    "PLANT_ImuAccel", "PLANT_Odometer")
#: Frames the estimator sends each control period, in this order.
ESTIMATE_FRAMES = ("FW_SlipEstimate", "FW_SlipStd", "FW_OdometryEstimate",
                   "FW_BendEstimate")
_MAX_SLIP = 0.9


@dataclass(frozen=True)
class EstimatorConfig:
    """The robot and pipe as the firmware knows them, and the filter's tuning."""

    pipe_inner_radius_mm: float
    sprocket_diameter_mm: float
    sprocket_encoder_cpr: int
    shaft_encoder_cpr: int
    differential_ratio: float
    odometer_wheel_diameter_mm: float
    odometer_encoder_cpr: int
    odometer_roll_deg: float
    #: White noise of one gyro sample, 1 sigma (the IMU's data sheet figure).
    gyro_noise_rad_s: float
    #: Speed-law weights of the outputs (input / G = sum w_i * output_i).
    differential_weights: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3)
    # -- tuning (per control period unless stated) ---------------------------------------
    speed_walk_mm_s: float = 2.0
    #: Curvature change per mm travelled, 1/mm^2: about the steepest bend entry, 1/R
    #: over a contact length (2.4e-3 / 122 mm = 2e-5 in the paper's bends).
    curvature_walk_per_mm2: float = 1.5e-5
    curvature_walk_floor_per_mm: float = 1.0e-7
    slip_walk: float = 0.0035
    #: Slips are random walks with a weak pull to zero (first-order Gauss-Markov with
    #: this correlation time): it decides the direction the encoders cannot (a
    #: constant curvature offset looks like a fixed pattern of slips), see above.
    slip_correlation_s: float = 2.0
    gyro_bias_walk_rad_s: float = 2.0e-6
    #: Model error added to the quantisation noise of every speed measurement.
    speed_model_noise_mm_s: float = 0.1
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
    #: Curvature is reported as a bend when it exceeds this many sigmas and 0.2 1/m.
    bend_sigmas: float = 3.0
    bend_min_per_mm: float = 0.0002

    @property
    def sprocket_mm_per_count(self) -> float:
        return math.pi * self.sprocket_diameter_mm / self.sprocket_encoder_cpr

    @property
    def odometer_mm_per_count(self) -> float:
        return math.pi * self.odometer_wheel_diameter_mm / self.odometer_encoder_cpr

    @property
    def shaft_rad_per_count(self) -> float:
        return 2.0 * math.pi / self.shaft_encoder_cpr


@dataclass(frozen=True)
class Measurements:
    """One control period's measurements; None where the frame did not arrive."""

    track_speed_mm_s: tuple[float, float, float] | None = None
    #: Input-shaft speed expressed as r_s w_u / G (mm/s).
    shaft_speed_mm_s: float | None = None
    gyro_yz_rad_s: tuple[float, float] | None = None
    odometer_speed_mm_s: float | None = None
    #: The encoders show standstill (no count on any sprocket, the input shaft or the
    #: odometer wheel this period): a zero-velocity update (ZUPT) replaces the speed
    #: measurements, see :meth:`SlipEstimator.step`.
    standstill: bool = False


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


def _units(roll_deg: float) -> tuple[float, float]:
    a = math.radians(roll_deg)
    return (math.cos(a), math.sin(a))


class SlipEstimator:
    """The EKF itself (filterpy's ExtendedKalmanFilter), on physical measurements."""

    def __init__(self, config: EstimatorConfig) -> None:
        cfg = config
        self.config = cfg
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
        self._weights = np.asarray(cfg.differential_weights, dtype=float)
        self._h: Array = np.zeros((0, DIM_X))
        self._hx: Array = np.zeros((0, 1))
        self._dt = 0.02

    # -- model -----------------------------------------------------------------------
    def _predict(self, dt: float, standstill: bool = False) -> None:
        cfg = self.config
        ekf = self.ekf
        f = np.eye(DIM_X)
        f[_D, _V] = dt
        # at standstill the curvature seen from the body cannot change and a slip is not
        # defined: both are held (no walk, no pull to zero)
        decay = 1.0 if standstill else math.exp(-dt / cfg.slip_correlation_s)
        for j in range(3):
            f[_S + j, _S + j] = decay
        ekf.F = f
        v = float(ekf.x[_V, 0])
        q_c = 0.0 if standstill else (cfg.curvature_walk_per_mm2 * abs(v) * dt) ** 2 + \
            cfg.curvature_walk_floor_per_mm ** 2
        q = np.zeros((DIM_X, DIM_X))
        q_v = cfg.speed_walk_mm_s ** 2
        # v is the period-mean speed: d_k = d_(k-1) + (v_(k-1) + w) dt (docstring)
        q[_D, _D] = q_v * dt * dt
        q[_D, _V] = q[_V, _D] = q_v * dt
        q[_V, _V] = q_v
        q[_C1, _C1] = q[_C2, _C2] = q_c
        for j in range(3):
            q[_S + j, _S + j] = 0.0 if standstill else cfg.slip_walk ** 2
        q[_BY, _BY] = q[_BZ, _BZ] = cfg.gyro_bias_walk_rad_s ** 2
        ekf.Q = q
        ekf.predict()

    def _model(self, m: Measurements) -> tuple[Array, Array, Array, Array]:
        """Measurement vector, prediction, Jacobian and noise for what arrived."""
        cfg = self.config
        x = self.ekf.x[:, 0]
        v, c1, c2 = float(x[_V]), float(x[_C1]), float(x[_C2])
        r = cfg.pipe_inner_radius_mm
        rows: list[Array] = []
        pred: list[float] = []
        meas: list[float] = []
        noise: list[float] = []
        dt_noise = math.sqrt(1.0 / 6.0)  # difference of two floor quantisations, counts
        track_pred = []
        track_rows = []
        for j, (u1, u2) in enumerate(self._track_units):
            s = min(float(x[_S + j]), _MAX_SLIP)
            k = 1.0 - r * (c1 * u1 + c2 * u2)
            g = 1.0 / (1.0 - s)
            row = np.zeros(DIM_X)
            row[_V] = k * g
            row[_C1] = -r * u1 * v * g
            row[_C2] = -r * u2 * v * g
            row[_S + j] = k * v * g * g
            track_pred.append(k * v * g)
            track_rows.append(row)
        if m.standstill:  # ZUPT: v = 0 instead of the (all zero) encoder speeds
            row = np.zeros(DIM_X)
            row[_V] = 1.0
            rows.append(row)
            pred.append(v)
            meas.append(0.0)
            noise.append(cfg.zupt_speed_std_mm_s ** 2)
        if m.track_speed_mm_s is not None and not m.standstill:
            sigma = math.hypot(dt_noise * cfg.sprocket_mm_per_count / self._dt,
                               cfg.speed_model_noise_mm_s)
            for j in range(3):
                rows.append(track_rows[j])
                pred.append(track_pred[j])
                meas.append(m.track_speed_mm_s[j])
                noise.append(sigma * sigma)
        if m.shaft_speed_mm_s is not None and not m.standstill:
            rs = cfg.sprocket_diameter_mm / 2.0
            sigma = math.hypot(dt_noise * cfg.shaft_rad_per_count * rs
                               / cfg.differential_ratio / self._dt,
                               cfg.speed_model_noise_mm_s)
            rows.append(sum(w * row for w, row in zip(self._weights, track_rows,
                                                     strict=True)))
            pred.append(float(self._weights @ np.asarray(track_pred)))
            meas.append(m.shaft_speed_mm_s)
            noise.append(sigma * sigma)
        if m.gyro_yz_rad_s is not None:
            gy = np.zeros(DIM_X)
            gy[_V], gy[_C2], gy[_BY] = -c2, -v, 1.0
            gz = np.zeros(DIM_X)
            gz[_V], gz[_C1], gz[_BZ] = c1, v, 1.0
            rows += [gy, gz]
            pred += [-v * c2 + float(x[_BY]), v * c1 + float(x[_BZ])]
            meas += list(m.gyro_yz_rad_s)
            noise += [cfg.gyro_noise_rad_s ** 2] * 2
        if m.odometer_speed_mm_s is not None and not m.standstill:
            u1, u2 = self._odo_unit
            k = 1.0 - r * (c1 * u1 + c2 * u2)
            row = np.zeros(DIM_X)
            row[_V], row[_C1], row[_C2] = k, -r * u1 * v, -r * u2 * v
            rows.append(row)
            pred.append(k * v)
            meas.append(m.odometer_speed_mm_s)
            sigma = math.hypot(dt_noise * cfg.odometer_mm_per_count / self._dt,
                               cfg.speed_model_noise_mm_s)
            noise.append(sigma * sigma)
        return (np.asarray(meas).reshape(-1, 1), np.asarray(pred).reshape(-1, 1),
                np.vstack(rows) if rows else np.zeros((0, DIM_X)), np.diag(noise))

    def step(self, dt: float, m: Measurements) -> None:
        """Predict over ``dt`` seconds, then update with the measurements given.

        At standstill (``m.standstill``) this is a zero-velocity update: curvature and
        slips are held in the prediction, and the measurement ``v = 0`` replaces the
        encoder speeds; the gyro then reads its bias alone (``g = -v c2 + b``), which
        makes the bias observable. The firmware's calibration hold after an ARM
        (``FirmwareConfig.calibration_hold_s``) gives every run such a standstill
        before it moves; any later standstill is used the same way."""
        self._dt = dt
        self._predict(dt, m.standstill)
        z, hx, h, r = self._model(m)
        if z.shape[0]:
            self._h, self._hx = h, hx
            self.ekf.update(z, self._jacobian, self._prediction, R=r)
        x = self.ekf.x
        for j in range(3):
            x[_S + j, 0] = min(max(float(x[_S + j, 0]), -_MAX_SLIP), _MAX_SLIP)

    def _jacobian(self, _x: Array) -> Array:
        return self._h

    def _prediction(self, _x: Array) -> Array:
        return self._hx

    # -- output ----------------------------------------------------------------------
    def estimate(self, time_s: float) -> Estimate:
        cfg = self.config
        x = self.ekf.x[:, 0]
        p = self.ekf.P
        slip_std = tuple(math.sqrt(max(float(p[_S + j, _S + j]), 0.0)) for j in range(3))
        w = np.full(3, 1.0 / 3.0)
        common_std = math.sqrt(max(float(w @ p[_S:_S + 3, _S:_S + 3] @ w), 0.0))
        c1, c2 = float(x[_C1]), float(x[_C2])
        kappa = math.hypot(c1, c2)
        kappa_std = math.sqrt(max(0.5 * float(p[_C1, _C1] + p[_C2, _C2]), 0.0))
        bend = kappa > max(cfg.bend_sigmas * kappa_std, cfg.bend_min_per_mm)
        mu = (-math.degrees(math.atan2(c2, c1))) % 360.0 if bend else 0.0
        return Estimate(
            time_s=time_s,
            distance_mm=float(x[_D]),
            distance_std_mm=math.sqrt(max(float(p[_D, _D]), 0.0)),
            speed_mm_s=float(x[_V]),
            curvature_per_mm=(c1, c2),
            curvature_per_m=kappa * 1000.0,
            bend_orientation_deg=mu,
            bend_valid=bend,
            slip=(float(x[_S]), float(x[_S + 1]), float(x[_S + 2])),
            slip_std=(slip_std[0], slip_std[1], slip_std[2]),
            slip_valid=(slip_std[0] < cfg.valid_std, slip_std[1] < cfg.valid_std,
                        slip_std[2] < cfg.valid_std),
            common_mode_observable=common_std < cfg.common_valid_std,
        )


#: The messages whose samples are distances (speeds come from their differences).
_DISTANCE_FRAMES = ("PLANT_MotorEncoder", "PLANT_TrackEncoders", "PLANT_Odometer")


@dataclass
class _Latest:
    """What arrived since the last step (None: nothing new)."""

    shaft: int | None = None
    tracks: tuple[int, int, int] | None = None
    gyro: tuple[float, float] | None = None
    odometer: int | None = None
    #: Sample periods (alive-counter steps) the new samples cover, per message.
    span: dict[str, int] = field(default_factory=dict)


@dataclass
class _Previous:
    shaft: int | None = None
    tracks: tuple[int, int, int] | None = None
    odometer: int | None = None
    history: list[Estimate] = field(default_factory=list)
    #: Per message: the step time its previous sample was taken at, and the steps since.
    time: dict[str, float] = field(default_factory=dict)
    steps: dict[str, int] = field(default_factory=dict)


class EstimatorFrontEnd:
    """Frames in, estimates and estimate frames out: the firmware's estimation task.

    ``on_frame`` takes every accepted, decoded frame (others are ignored); ``step(now)``
    runs once per control period and returns the estimate; ``frame_signals()`` gives the
    DBC signals of the estimate frames to send.
    """

    def __init__(self, config: EstimatorConfig, codec: Codec) -> None:
        self.config = config
        self.filter = SlipEstimator(config)
        self._shaft = Encoder(codec.wrap_modulus("PLANT_MotorEncoder", "ShaftCount"))
        modulus = codec.wrap_modulus("PLANT_TrackEncoders", "CountA")
        self._tracks = (Encoder(modulus), Encoder(modulus), Encoder(modulus))
        self._odometer = Encoder(codec.wrap_modulus("PLANT_Odometer", "OdometerCount"))
        self._new = _Latest()
        self._prev = _Previous()
        self._counters: dict[str, int] = {}
        self._last_time: float | None = None
        self.last: Estimate | None = None
        self.steps = 0

    def on_frame(self, d: Decoded) -> None:
        s = d.signals
        if d.name in _DISTANCE_FRAMES:
            last = self._counters.get(d.name)
            step = 1 if last is None or d.counter is None else \
                (d.counter - last) % COUNTER_MODULO or 1
            if d.counter is not None:
                self._counters[d.name] = d.counter
            self._new.span[d.name] = self._new.span.get(d.name, 0) + step
        if d.name == "PLANT_MotorEncoder":
            self._new.shaft = self._shaft.update(int(s["ShaftCount"]))
        elif d.name == "PLANT_TrackEncoders":
            self._new.tracks = (self._tracks[0].update(int(s["CountA"])),
                                self._tracks[1].update(int(s["CountB"])),
                                self._tracks[2].update(int(s["CountC"])))
        elif d.name == "PLANT_ImuGyro":
            self._new.gyro = (float(s["GyroY"]), float(s["GyroZ"]))
        elif d.name == "PLANT_Odometer":
            self._new.odometer = self._odometer.update(int(s["OdometerCount"]))

    def _interval(self, name: str, now: float, dt: float) -> float:
        """The time a message's new sample covers since the one before: the step time
        since that one was taken, scaled by the sample periods (alive counters) over the
        steps in between (a sample that arrived after its step, or was lost, covers
        more or fewer steps than one); ``dt`` when each step had its sample."""
        prev = self._prev
        since, steps = prev.time.get(name), prev.steps.get(name, 1)
        span = self._new.span.get(name, 1)
        if since is None or (steps == 1 and span == 1):
            return dt
        return (now - since) * span / steps

    def _measurements(self, now: float, dt: float) -> Measurements:
        cfg = self.config
        new, prev = self._new, self._prev
        tracks = None
        if new.tracks is not None and prev.tracks is not None:
            t_dt = self._interval("PLANT_TrackEncoders", now, dt)
            tracks = tuple((a - b) * cfg.sprocket_mm_per_count / t_dt
                           for a, b in zip(new.tracks, prev.tracks, strict=True))
        shaft = None
        if new.shaft is not None and prev.shaft is not None:
            s_dt = self._interval("PLANT_MotorEncoder", now, dt)
            shaft = ((new.shaft - prev.shaft) * cfg.shaft_rad_per_count / s_dt
                     * cfg.sprocket_diameter_mm / 2.0 / cfg.differential_ratio)
        odometer = None
        if new.odometer is not None and prev.odometer is not None:
            o_dt = self._interval("PLANT_Odometer", now, dt)
            odometer = (new.odometer - prev.odometer) * cfg.odometer_mm_per_count / o_dt
        standstill = (tracks is not None and all(t == 0.0 for t in tracks)
                      and shaft in (None, 0.0) and odometer in (None, 0.0))
        return Measurements(
            track_speed_mm_s=None if tracks is None else (tracks[0], tracks[1], tracks[2]),
            shaft_speed_mm_s=shaft,
            gyro_yz_rad_s=new.gyro,
            odometer_speed_mm_s=odometer,
            standstill=standstill,
        )

    def step(self, now: float) -> Estimate:
        if self._last_time is not None and now > self._last_time:
            dt = now - self._last_time
            self.filter.step(dt, self._measurements(now, dt))
        self._last_time = now
        new, prev = self._new, self._prev
        if new.tracks is not None:
            prev.tracks = new.tracks
        if new.shaft is not None:
            prev.shaft = new.shaft
        if new.odometer is not None:
            prev.odometer = new.odometer
        for name, value in (("PLANT_TrackEncoders", new.tracks),
                            ("PLANT_MotorEncoder", new.shaft), ("PLANT_Odometer", new.odometer)):
            if value is not None:
                prev.time[name], prev.steps[name] = now, 1
            elif name in prev.time:
                prev.steps[name] += 1
        self._new = _Latest()
        self.last = self.filter.estimate(now)
        self.steps += 1
        return self.last

    def frame_signals(self) -> list[tuple[str, dict[str, Value]]]:
        """The estimate frames' signals (physical values), in send order."""
        est = self.last
        if est is None:
            return []
        return estimate_signals(est)


def estimate_signals(est: Estimate) -> list[tuple[str, dict[str, Value]]]:
    va, vb, vc = est.slip_valid
    return [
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
