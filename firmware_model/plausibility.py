"""Physics checks of the sensor values: a value that passed E2E is not yet a true value.

The firmware feeds every accepted sensor sample in (:meth:`Plausibility.on_shaft` and
friends, which also judge a sample's jump against the last one before it is used) and
calls :meth:`Plausibility.step` once per control period with what it commands. Each
check names the fault it latches (the DBC's ``FwFault`` choices):

- ``SENSOR_MISMATCH``: the differential's speed law, integrated: the input shaft turns
  G times the weighted mean of the three sprockets at every instant (gears do not slip),
  so shaft and sprocket counts of the same cycle satisfy ``shaft / G = sum w_i track_i``
  up to quantisation, whatever the tracks' slip;
- ``STUCK_SENSOR``: one encoder does not move while the others do, or none moves while
  the motor is driven hard (a driven motor that does not turn draws stall current);
- ``OVERSPEED``: a measured speed beyond the firmware's clamp;
- ``REVERSE_MOTION``: the body (odometer wheel) or the tracks move against the command;
- ``SLIDING``: motion while braked (the worm self-locks: a braked robot that moves is
  sliding down the pipe), the body making no headway while the tracks run (traction
  lost), or free fall (specific force far below g);
- ``OVERCURRENT``: the motor current beyond its limit;
- ``STALE_DATA`` (through :meth:`jump_ok`): a sample whose implied speed jumps further
  from the last one than the robot can accelerate: an old frame replayed with a counter
  that happens to look fresh.

The value checks (docs/value-plausibility.md) judge each accepted sample of the other
sensors on arrival (:meth:`Plausibility.on_supply`, :meth:`~Plausibility.on_accel`,
:meth:`~Plausibility.on_gyro`, :meth:`~Plausibility.on_springs`,
:meth:`~Plausibility.odometer_mismatch`), against the robot's calibration and, where the
firmware holds the pipe map, the curvature at the estimated position:

- ``SUPPLY_VOLTAGE``: the supply outside its band around the nominal, or stepping
  faster than a battery can;
- ``IMU_IMPLAUSIBLE``: a specific force far above g, or a turn rate above the speed
  times the greatest curvature the robot can be in (the map's around the estimated
  position; without it, the tightest bend the pipe and the modules allow);
- ``SPRING_IMPLAUSIBLE``: a compression outside the linkage's travel, a mean
  compression the pipe (its radius in the preload, the map's bends in the sagitta) does
  not give, or compressions whose forces do not balance the weight across the pipe;
- ``ODOMETER_MISMATCH``: the odometer wheel running ahead of the tracks over a window
  by more than the bends' kinematics allow.

Each check keeps the worst it came to its bound (:attr:`Plausibility.margins`), for the
margin table of ``scripts/value_margins.py``.

Nothing here sends a frame or reads a clock. Distances are mm along the pipe (track
surface), speeds mm/s; tuning history is in docs/safety-checks.md.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from firmware_model.calibration import RobotCalibration
    from firmware_model.estimator import Estimate, EstimatorConfig

#: How a sample problem that means a stuck sensor (not stale data) ends.
STUCK = "stuck sensor"
#: Samples further apart than this are not judged for a jump (after a long gap).
MAX_JUDGED_SPAN_S = 0.2
_SQRT3_2 = math.sqrt(3.0) / 2.0


@dataclass(frozen=True)
class PlausibilityConfig:
    """Thresholds of the physics checks."""

    #: Speed-law residual allowed: quantisation, and this fraction of one period's
    #: motion (the encoders of one cycle are sampled together, their frames paired by
    #: the alive counters).
    identity_motion_fraction: float = 0.1
    identity_tolerance_mm: float = 0.1
    #: Consecutive periods in violation that latch.
    identity_periods: int = 2
    #: Largest change of a speed between two consecutive samples, mm/s (the robot
    #: accelerates at a few hundred mm/s^2; a replayed frame jumps by its age x speed).
    jump_limit_mm_s: float = 25.0
    #: The same for the odometer wheel, which follows the body: a sliding body can
    #: accelerate at up to g (1.5 g x 20 ms = 300 mm/s a sample).
    odometer_jump_limit_mm_s: float = 300.0
    #: A sensor is stuck when its last ``stuck_samples`` samples are equal while the
    #: others moved at least ``stuck_motion_mm`` over the same samples.
    stuck_samples: int = 4
    stuck_motion_mm: float = 1.0
    #: No encoder moving for this long while |duty| >= ``stuck_duty`` is a stuck set.
    stuck_drive_s: float = 0.12
    stuck_duty: float = 0.3
    #: Measured speed above max_speed x (1 + margin) for ``overspeed_periods``.
    overspeed_margin: float = 0.05
    overspeed_periods: int = 2
    #: Motion against the command beyond this (from the furthest point reached).
    reverse_limit_mm: float = 2.0
    #: Braked: reference taken this long after the brake is applied; motion beyond
    #: ``braked_motion_mm`` from it is sliding.
    braked_settle_s: float = 0.06
    braked_motion_mm: float = 1.0
    #: Traction lost: the odometer wheel makes less than this fraction of the tracks'
    #: travel over ``headway_window_s`` while the tracks run at least ``headway_min_mm``.
    headway_fraction: float = 0.5
    headway_window_s: float = 0.2
    headway_min_mm: float = 2.0
    #: Free fall: |specific force| below this fraction of g for ``free_fall_samples``.
    free_fall_fraction: float = 0.5
    free_fall_samples: int = 3
    #: Motor current limit, A, for ``overcurrent_samples`` consecutive samples.
    overcurrent_a: float = 6.0
    overcurrent_samples: int = 2
    # -- value checks (docs/value-plausibility.md) ---------------------------------------
    #: Supply voltage band, fractions of the nominal, for ``supply_samples`` samples ...
    supply_low_fraction: float = 0.75
    supply_high_fraction: float = 1.25
    supply_samples: int = 3
    #: ... and its largest change from one sample to the next, V per sample interval.
    supply_step_v: float = 2.0
    #: |specific force| above this multiple of g for ``accel_samples`` samples.
    accel_high_fraction: float = 1.5
    accel_samples: int = 3
    #: |turn rate| at most (speed (1 + margin) + floor) x curvature + ``gyro_floor_rad_s``
    #: (bias and noise), for ``gyro_samples`` samples. The speed is the fastest of the
    #: shaft, sprockets and odometer wheel.
    gyro_floor_rad_s: float = 0.05
    gyro_speed_margin: float = 0.2
    gyro_speed_floor_mm_s: float = 5.0
    gyro_samples: int = 3
    #: The map's curvature is taken over the robot's contact around the estimated
    #: position, widened by this many of its one-sigmas and this margin.
    map_position_sigmas: float = 3.0
    map_position_margin_mm: float = 20.0
    #: Springs: the mean compression within this of the band the pipe gives, the forces'
    #: balance across the pipe within this, for ``spring_samples`` samples.
    spring_mean_tolerance_mm: float = 0.2
    spring_balance_tolerance_mm: float = 0.15
    spring_samples: int = 2
    #: Odometer wheel ahead of the tracks (mean of the three) over the last
    #: ``odometer_window_s`` while driving, beyond ``odometer_fraction`` of their
    #: travel (+ the bends' kinematics) + ``odometer_tolerance_mm``, when they ran at
    #: least ``odometer_min_mm``, for ``odometer_samples`` samples.
    odometer_window_s: float = 1.0
    odometer_min_mm: float = 5.0
    odometer_fraction: float = 0.02
    odometer_tolerance_mm: float = 1.0
    odometer_samples: int = 5
    #: Off the map the bends' allowance is r x (the window's largest turn rate + this)
    #: over the tracks' speed: the gyro's bias and noise.
    odometer_rate_floor_rad_s: float = 0.01

    def __post_init__(self) -> None:
        for name in ("identity_periods", "stuck_samples", "overspeed_periods",
                     "free_fall_samples", "overcurrent_samples", "supply_samples",
                     "accel_samples", "gyro_samples", "spring_samples", "odometer_samples"):
            if getattr(self, name) < 1:
                raise ValueError(f"plausibility {name}: must be >= 1")
        for name in ("jump_limit_mm_s", "odometer_jump_limit_mm_s", "stuck_motion_mm",
                     "stuck_drive_s", "reverse_limit_mm", "braked_motion_mm",
                     "headway_window_s", "overcurrent_a", "supply_low_fraction",
                     "supply_high_fraction", "supply_step_v", "accel_high_fraction",
                     "gyro_floor_rad_s", "spring_mean_tolerance_mm",
                     "spring_balance_tolerance_mm", "odometer_window_s",
                     "odometer_tolerance_mm", "odometer_rate_floor_rad_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"plausibility {name}: must be positive, got {value}")
        for name in ("gyro_speed_margin", "gyro_speed_floor_mm_s", "map_position_sigmas",
                     "map_position_margin_mm", "odometer_min_mm", "odometer_fraction"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"plausibility {name}: must be >= 0, got {value}")
        if not self.supply_low_fraction < 1.0 < self.supply_high_fraction:
            raise ValueError("plausibility supply band: need supply_low_fraction < 1 < "
                             "supply_high_fraction")


@dataclass(frozen=True)
class Margin:
    """The closest a value check came to firing: ``value`` against ``bound`` (same
    units), ``ratio`` value / bound for an upper bound, bound / value for a lower one (1
    or more: beyond it)."""

    ratio: float
    value: float
    bound: float


@dataclass
class _Sensor:
    """The accepted samples of one distance sensor (mm) and its last speed (mm/s)."""

    mm_per_count: float
    history: deque[float] = field(default_factory=lambda: deque(maxlen=8))
    total_mm: float | None = None
    speed_mm_s: float = 0.0
    fresh: bool = False  # a sample arrived since the last control step
    #: Sample index from the alive counters (+ the counter step of each sample) ...
    seq: int = 0
    #: ... the last samples by index, and ``seq - arrival cycle`` of recent samples:
    #: frames are only ever late, so its maximum is the index of the plant cycle 0.
    by_seq: deque[tuple[int, float]] = field(default_factory=lambda: deque(maxlen=16))
    offsets: deque[int] = field(default_factory=lambda: deque(maxlen=16))

    def jump(self, total_mm: float, span_s: float, braking: bool) -> float:
        """|change of speed| the sample would imply (0 for the first sample, after a gap
        too long to judge, where the speed is taken afresh, and, under the brake, for a
        slowing towards a standstill: the self-locking worm stops the drive at once)."""
        if self.total_mm is None or span_s <= 0.0 or span_s > MAX_JUDGED_SPAN_S:
            return 0.0
        speed = (total_mm - self.total_mm) / span_s
        if braking and abs(speed) <= abs(self.speed_mm_s) and speed * self.speed_mm_s >= 0.0:
            return 0.0
        return abs(speed - self.speed_mm_s)

    def take(self, total_mm: float, span_s: float, cycles: int = 1,
             arrival_cycle: int = 0) -> None:
        if self.total_mm is not None and span_s > 0.0:
            self.speed_mm_s = (total_mm - self.total_mm) / span_s
        if self.total_mm is not None:
            self.seq += cycles
        if span_s > MAX_JUDGED_SPAN_S:  # after a long gap the index is re-based
            self.offsets.clear()
        self.total_mm = total_mm
        self.history.append(total_mm)
        self.by_seq.append((self.seq, total_mm))
        self.offsets.append(self.seq - arrival_cycle)
        self.fresh = True

    def at_cycle(self, cycle: int) -> float | None:
        """The sample of plant cycle ``cycle`` (None: not among the recent ones)."""
        if not self.offsets:
            return None
        want = cycle + max(self.offsets)
        for seq, total in reversed(self.by_seq):
            if seq == want:
                return total
        return None

    def latest_cycle(self) -> int | None:
        return None if not self.offsets else self.seq - max(self.offsets)

    def moved(self, samples: int) -> float | None:
        """Distance over the last ``samples`` sample intervals (None: too few)."""
        if len(self.history) <= samples:
            return None
        return self.history[-1] - self.history[-1 - samples]


class Plausibility:
    """State of the physics checks; the returned strings are ``FwFault`` names.
    ``estimator``: the estimator's configuration, for the pipe's radius and map (None:
    the value checks use the robot's calibration alone)."""

    def __init__(self, calibration: RobotCalibration, config: PlausibilityConfig,
                 max_speed_mm_s: float, period_s: float,
                 estimator: EstimatorConfig | None = None) -> None:
        cal = calibration
        self.config = config
        self.max_speed_mm_s = max_speed_mm_s
        self.period_s = period_s
        self.shaft = _Sensor(cal.drive.shaft_mm_per_count)
        self.tracks = tuple(_Sensor(cal.drive.sprocket_mm_per_count) for _ in range(3))
        self.weights = cal.drive.differential_weights
        self.gravity_m_s2 = cal.gravity_m_s2
        self.odometer = None if cal.odometer_mm_per_count is None else \
            _Sensor(cal.odometer_mm_per_count)
        self.current_a = 0.0
        #: The motor command in force is BRAKE (set by the firmware before each frame).
        self.braking = True
        self._identity_ref: float | None = None
        self._identity_cycle: int | None = None
        self._identity_bad = 0
        self._overspeed = 0
        self._overcurrent = 0
        self._free_fall = 0
        self._still_since: float | None = None
        self._braked_since: float | None = None
        self._braked_ref: dict[str, float] | None = None
        self._peak: dict[str, float] = {}
        self._headway: deque[tuple[float, float, float]] = deque()
        self._init_value_checks(calibration, estimator)

    def _init_value_checks(self, cal: RobotCalibration,
                           estimator: EstimatorConfig | None) -> None:
        """What the value checks know (the nominal supply, the springs, the pipe and its
        map) and their state."""
        self.supply_nominal_v = cal.supply_voltage_v
        self.springs = cal.springs
        self.pipe_map = None if estimator is None else estimator.pipe_map
        self._map_starts = [] if self.pipe_map is None else \
            [seg.start_mm for seg in self.pipe_map.segments]
        self.pipe_radius_mm = None if estimator is None else estimator.pipe_inner_radius_mm
        #: The tightest bend the robot can be in, where the map cannot say (mm; the pipe
        #: and the modules' travel each set one; None: neither is known).
        radii = [r for r in (self.pipe_radius_mm, None if self.springs is None
                             else self.springs.min_bend_radius_mm) if r is not None]
        self.min_bend_radius_mm = max(radii) if radii else None
        #: Per rule, the closest it came to firing (see :class:`Margin`).
        self.margins: dict[str, Margin] = {}
        self._supply_last: float | None = None
        self._counts = {"supply": 0, "accel": 0, "gyro": 0, "springs": 0, "odometer": 0}
        self._accel_yz: tuple[float, float] | None = None
        self._odo_window: deque[tuple[float, float, float]] = deque()
        #: Recent turn rates (time, rad/s), for the odometer's bend allowance off the map.
        self._rates: deque[tuple[float, float]] = deque()
        self._tracks_s = 0.0  # when the last sprocket sample arrived

    # -- samples -----------------------------------------------------------------------
    def _jump_problem(self, what: str, sensors: tuple[_Sensor, ...], counts: tuple[int, ...],
                      span_s: float, limit: float) -> str | None:
        """Why a sample cannot be true: its speed jumps beyond what the robot can do
        (ends in STUCK when the jump is to a standstill at an unchanged count, the
        signature of a frozen sensor; otherwise it is stale data)."""
        for k, (sensor, count) in enumerate(zip(sensors, counts, strict=True)):
            total = count * sensor.mm_per_count
            if sensor.jump(total, span_s, self.braking) > limit:
                name = what if len(sensors) == 1 else f"{what} {'ABC'[k]}"
                if total == sensor.total_mm:
                    return f"{name}: stopped dead from {sensor.speed_mm_s:.1f} mm/s: {STUCK}"
                return f"{name}: speed jumps beyond the robot's acceleration"
        return None

    def shaft_problem(self, total: int, span_s: float) -> str | None:
        return self._jump_problem("input shaft", (self.shaft,), (total,), span_s,
                                  self.config.jump_limit_mm_s)

    def tracks_problem(self, totals: tuple[int, int, int], span_s: float) -> str | None:
        return self._jump_problem("sprocket", self.tracks, totals, span_s,
                                  self.config.jump_limit_mm_s)

    def odometer_problem(self, total: int, span_s: float) -> str | None:
        if self.odometer is None:
            return None
        return self._jump_problem("odometer wheel", (self.odometer,), (total,), span_s,
                                  self.config.odometer_jump_limit_mm_s)

    def _cycles(self, span_s: float, now: float) -> tuple[int, int]:
        """Counter steps of a sample and the control cycle it arrived in."""
        return max(1, round(span_s / self.period_s)), round(now / self.period_s)

    def on_shaft(self, total: int, span_s: float, current_a: float, now: float = 0.0) -> None:
        self.shaft.take(total * self.shaft.mm_per_count, span_s, *self._cycles(span_s, now))
        self.current_a = current_a

    def on_tracks(self, totals: tuple[int, int, int], span_s: float, now: float = 0.0) -> None:
        for sensor, count in zip(self.tracks, totals, strict=True):
            sensor.take(count * sensor.mm_per_count, span_s, *self._cycles(span_s, now))
        self._tracks_s = now

    def on_odometer(self, total: int, span_s: float) -> None:
        if self.odometer is not None:
            self.odometer.take(total * self.odometer.mm_per_count, span_s)

    def on_accel(self, ax: float, ay: float, az: float) -> str | None:
        """An accelerometer sample: SLIDING when it shows free fall for long enough,
        IMU_IMPLAUSIBLE when its magnitude is far above g for long enough."""
        cfg, g = self.config, self.gravity_m_s2
        magnitude = math.sqrt(ax * ax + ay * ay + az * az)
        low = magnitude < cfg.free_fall_fraction * g
        self._free_fall = self._free_fall + 1 if low else 0
        self._accel_yz = (ay, az)
        if self._free_fall >= cfg.free_fall_samples:
            return "SLIDING"
        high = self._judge("accel", "accel_high", magnitude, cfg.accel_high_fraction * g)
        return "IMU_IMPLAUSIBLE" if high >= cfg.accel_samples else None

    # -- value checks --------------------------------------------------------------------
    def _margin(self, rule: str, value: float, bound: float, upper: bool = True) -> bool:
        """Record how close ``value`` came to ``bound``; True when it is beyond."""
        if upper:
            ratio = value / bound if bound > 0.0 else (math.inf if value > 0.0 else 0.0)
        else:
            ratio = bound / value if value > 0.0 else (math.inf if bound >= 0.0 else 0.0)
        worst = self.margins.get(rule)
        if worst is None or ratio > worst.ratio or (ratio == worst.ratio and (
                value > worst.value if upper else value < worst.value)):
            self.margins[rule] = Margin(ratio, value, bound)
        return ratio > 1.0

    def _judge(self, check: str, rule: str, value: float, bound: float,
               upper: bool = True) -> int:
        """One sample of a check with one rule: the run of samples beyond the bound."""
        return self._count(check, self._margin(rule, value, bound, upper))

    def _count(self, check: str, beyond: bool) -> int:
        self._counts[check] = self._counts[check] + 1 if beyond else 0
        return self._counts[check]

    def on_supply(self, volts: float, span_s: float) -> str | None:
        """A supply-voltage sample (``span_s``: the time since the last one, from the
        alive counter): outside the band for ``supply_samples`` samples, or one step
        beyond ``supply_step_v`` per sample interval, is SUPPLY_VOLTAGE."""
        cfg, nominal = self.config, self.supply_nominal_v
        low = self._margin("supply_low", volts, cfg.supply_low_fraction * nominal,
                           upper=False)
        high = self._margin("supply_high", volts, cfg.supply_high_fraction * nominal)
        last, self._supply_last = self._supply_last, volts
        step = False
        if last is not None:
            intervals = max(1, round(span_s / self.period_s))
            step = self._margin("supply_step", abs(volts - last),
                                cfg.supply_step_v * intervals)
        band = self._count("supply", low or high)
        return "SUPPLY_VOLTAGE" if step or band >= cfg.supply_samples else None

    def _body_speed_bound(self) -> float:
        """The fastest any distance sensor shows, with the gyro check's margins (mm/s);
        braked, at least the clamp: a braked body can rock on its springs and tracks
        faster than the 20 ms counts show (the simulated locked drive braked in a bend
        swings at up to 43 mm/s while its counts move 8 mm/s)."""
        cfg = self.config
        fastest = max(abs(s.speed_mm_s) for s in (self.shaft, *self.tracks, *self._odometer()))
        bound = fastest * (1.0 + cfg.gyro_speed_margin) + cfg.gyro_speed_floor_mm_s
        return max(bound, self.max_speed_mm_s) if self.braking else bound

    def curvature_range(self, estimate: Estimate | None,
                        behind_mm: float = 0.0) -> tuple[float, float] | None:
        """The least and greatest curvature (1/mm) of the pipe under the robot's contact
        around its estimated position (and ``behind_mm`` further back): the map's
        segments within the contact length plus the position's uncertainty. Where the
        map cannot say (none held, no estimate yet, geometry that does not match it, or
        wholly beyond its ends): 0 and the tightest bend the robot can be in (None: not
        known)."""
        fallback = None if self.min_bend_radius_mm is None else \
            (0.0, 1.0 / self.min_bend_radius_mm)
        pipe_map = self.pipe_map
        pos = None if estimate is None else estimate.map
        if pipe_map is None or pos is None or pos.mismatch:
            return fallback
        cfg = self.config
        reach = pipe_map.contact_length_mm / 2.0 + cfg.map_position_margin_mm + \
            cfg.map_position_sigmas * pos.network_distance_std_mm
        segments = pipe_map.segments
        # no pipe before the map's start or after its end: the window ends there
        lo = max(pos.network_distance_mm - reach - behind_mm, segments[0].start_mm)
        hi = min(pos.network_distance_mm + reach, segments[-1].end_mm)
        first = max(0, bisect.bisect_right(self._map_starts, lo) - 1)
        covered = [seg for seg in segments[first:bisect.bisect_left(self._map_starts, hi)]
                   if seg.end_mm > lo]
        if not covered:
            return fallback
        greatest = max(seg.curvature_per_mm for seg in covered)
        return (covered[0].curvature_per_mm if len(covered) == 1 else 0.0), greatest

    def on_gyro(self, gx: float, gy: float, gz: float, estimate: Estimate | None,
                now: float = 0.0) -> str | None:
        """A gyro sample: its turn rate beyond the fastest speed times the greatest
        curvature the robot can be in (+ the floor) for ``gyro_samples`` samples is
        IMU_IMPLAUSIBLE."""
        cfg = self.config
        curvature = self.curvature_range(estimate)
        if curvature is None:
            return None
        rate = math.sqrt(gx * gx + gy * gy + gz * gz)
        self._rates.append((now, rate))
        while self._rates and now - self._rates[0][0] > cfg.odometer_window_s + 1e-9:
            self._rates.popleft()
        bound = self._body_speed_bound() * curvature[1] + cfg.gyro_floor_rad_s
        run = self._judge("gyro", "gyro_rate", rate, bound)
        return "IMU_IMPLAUSIBLE" if run >= cfg.gyro_samples else None

    def on_springs(self, compression_mm: tuple[float, float, float],
                   estimate: Estimate | None) -> str | None:
        """A spring-compression sample (modules A, B, C, 120 degrees apart):
        SPRING_IMPLAUSIBLE after ``spring_samples`` samples of any of

        - a compression outside the linkage's travel (0, max];
        - a mean compression outside the band the pipe gives: the preload (this pipe's
          radius) plus the mean sagitta of the map's curvature here, L_c^2 K / 24 times
          sqrt(3)/2..1 (the modules' roll), within ``spring_mean_tolerance_mm``;
        - forces that do not balance the weight: ``sum c_i u_i`` (the body's offset)
          must be ``-(m / k)`` times the accelerometer's specific force across the pipe
          (without an accelerometer sample: at most m g / k), within
          ``spring_balance_tolerance_mm``.
        """
        springs, cfg = self.springs, self.config
        if springs is None:
            return None
        c_a, c_b, c_c = compression_mm
        out = self._margin("spring_high", max(compression_mm), springs.max_mm)
        out = self._margin("spring_low", min(compression_mm), 0.0, upper=False) or out
        mean = (c_a + c_b + c_c) / 3.0
        curvature = self.curvature_range(estimate)
        least, greatest = (0.0, math.inf) if curvature is None else curvature
        sag = springs.contact_length_mm ** 2 / 24.0
        # how far outside the band (negative: inside)
        outside = max(mean - (springs.preload_mm + sag * greatest),
                      springs.preload_mm + sag * _SQRT3_2 * least - mean)
        out = self._margin("spring_mean", outside, cfg.spring_mean_tolerance_mm) or out
        # sum c_i u_i in the body frame (y towards A, z 90 degrees on towards B)
        sum_y, sum_z = c_a - (c_b + c_c) / 2.0, _SQRT3_2 * (c_b - c_c)
        weight = springs.weight_compression_mm
        if self._accel_yz is None:
            unbalanced = max(math.hypot(sum_y, sum_z) - weight, 0.0)
        else:
            per_m_s2 = weight / self.gravity_m_s2
            unbalanced = math.hypot(sum_y + per_m_s2 * self._accel_yz[0],
                                    sum_z + per_m_s2 * self._accel_yz[1])
        out = self._margin("spring_balance", unbalanced,
                           cfg.spring_balance_tolerance_mm) or out
        return "SPRING_IMPLAUSIBLE" if self._count("springs", out) >= cfg.spring_samples \
            else None

    def _odometer_bend_allowance(self, estimate: Estimate | None, run_mm: float,
                                 span_s: float) -> float:
        """How much faster than the tracks' mean the wheel's wall can run over a window,
        ``(1 + r K)^2 - 1``, with K the map's greatest curvature over the window's
        travel; off the map the turn rate the gyro showed over it (its largest plus
        ``odometer_rate_floor_rad_s``) over the tracks' speed; 1 without the pipe's
        radius."""
        radius = self.pipe_radius_mm
        if radius is None:
            return 1.0
        curvature = self.curvature_range(estimate, abs(run_mm))
        if curvature is not None and self.pipe_map is not None and estimate is not None \
                and estimate.map is not None and not estimate.map.mismatch:
            spread = radius * curvature[1]
        elif self._rates:
            rate = max(r for _, r in self._rates) + self.config.odometer_rate_floor_rad_s
            spread = radius * rate * span_s / abs(run_mm)
        else:
            return 1.0
        # the wheel's wall up to 1 + r K times the centre, and the tracks' mean down to
        # 1 / (1 + r K) of it where the drive holds the tracks together (locked)
        return min(1.0, (1.0 + spread) ** 2 - 1.0)

    def odometer_mismatch(self, now: float, estimate: Estimate | None) -> str | None:
        """After an odometer sample, while driving: the wheel ahead of the tracks (the
        mean of the three, whose bend kinematics cancel) over ``odometer_window_s`` by
        more than ``odometer_fraction`` of their travel, plus the pipe radius times the
        greatest curvature on the way (the wheel's wall runs up to 1 + r K times the
        centre's), plus ``odometer_tolerance_mm``, for ``odometer_samples`` samples, is
        ODOMETER_MISMATCH. (The wheel behind the tracks is slip, or lost traction:
        SLIDING.)"""
        cfg, window = self.config, self._odo_window
        odo = None if self.odometer is None else self.odometer.total_mm
        totals = [t.total_mm for t in self.tracks]
        if self.braking or odo is None or any(t is None for t in totals):
            window.clear()
            self._counts["odometer"] = 0
            return None
        # the tracks where they are now (their frame may have been lost this cycle)
        tracks = sum(t or 0.0 for t in totals) / 3.0 + (now - self._tracks_s) * sum(
            t.speed_mm_s for t in self.tracks) / 3.0
        window.append((now, tracks, odo))
        while len(window) > 1 and now - window[1][0] >= cfg.odometer_window_s - 1e-9:
            window.popleft()
        t0, tracks0, odo0 = window[0]
        run = tracks - tracks0
        if abs(run) < cfg.odometer_min_mm:
            return None
        bends = self._odometer_bend_allowance(estimate, run, now - t0)
        ahead = (odo - odo0 - run) * math.copysign(1.0, run)
        bound = (cfg.odometer_fraction + bends) * abs(run) + cfg.odometer_tolerance_mm
        run_of = self._judge("odometer", "odometer_ahead", ahead, bound)
        return "ODOMETER_MISMATCH" if run_of >= cfg.odometer_samples else None

    # -- the control step --------------------------------------------------------------
    def step(self, now: float, driving: bool, direction: float, duty: float) -> str | None:
        """Run the checks for one period. ``driving``: the motor command is DRIVE;
        ``direction``: the sign of the commanded speed (0: none)."""
        fault = (self._current() or self._identity() or self._overspeed_check()
                 or self._stuck_under_drive(now, driving, duty))
        fault = fault or (self._against_command(now, direction) if driving
                          else self._while_braked(now))
        if not driving:
            self._peak.clear()
            self._headway.clear()
        for sensor in (self.shaft, *self.tracks, *self._odometer()):
            sensor.fresh = False
        return fault

    def _odometer(self) -> tuple[_Sensor, ...]:
        return () if self.odometer is None else (self.odometer,)

    def _current(self) -> str | None:
        high = abs(self.current_a) > self.config.overcurrent_a
        self._overcurrent = self._overcurrent + 1 if high and self.shaft.fresh else \
            (self._overcurrent if high else 0)
        return "OVERCURRENT" if self._overcurrent >= self.config.overcurrent_samples else None

    def _track_mean_mm(self) -> float | None:
        totals = [t.total_mm for t in self.tracks]
        if any(t is None for t in totals):
            return None
        return sum(w * (t or 0.0) for w, t in zip(self.weights, totals, strict=True))

    def _identity(self) -> str | None:
        """The speed law on the latest plant cycle both encoders have a sample of (their
        frames aligned by the alive counters, so a late frame pairs with its own cycle)."""
        cfg = self.config
        cycle = self.shaft.latest_cycle()
        if cycle is None or cycle == self._identity_cycle:
            return None
        last = cycle - 8 if self._identity_cycle is None else self._identity_cycle
        while cycle > last:  # the newest cycle both have, not yet judged
            shaft = self.shaft.at_cycle(cycle)
            tracks_at = [t.at_cycle(cycle) for t in self.tracks]
            if shaft is not None and all(t is not None for t in tracks_at):
                break
            cycle -= 1
        else:
            return None
        if shaft is None:
            return None
        self._identity_cycle = cycle
        tracks = sum(w * (t or 0.0) for w, t in zip(self.weights, tracks_at, strict=True))
        residual = shaft - tracks
        if self._identity_ref is None:
            self._identity_ref = residual
            return None
        allowed = cfg.identity_tolerance_mm + cfg.identity_motion_fraction * \
            abs(self.shaft.speed_mm_s) * self.period_s
        if abs(residual - self._identity_ref) <= allowed:
            self._identity_bad = 0
            return None
        self._identity_bad += 1
        if self._identity_bad < cfg.identity_periods:
            return None
        return "STUCK_SENSOR" if self._stuck_one() else "SENSOR_MISMATCH"

    def _stuck_one(self) -> bool:
        """One of the four encoders has not moved while the others did."""
        n, motion = self.config.stuck_samples, self.config.stuck_motion_mm
        moved = [s.moved(n) for s in (self.shaft, *self.tracks)]
        if any(m is None for m in moved):
            return False
        still = [abs(m or 0.0) == 0.0 for m in moved]
        return any(still) and not all(still) and \
            max(abs(m or 0.0) for m in moved) >= motion

    def _overspeed_check(self) -> str | None:
        limit = self.max_speed_mm_s * (1.0 + self.config.overspeed_margin)
        track = sum(w * t.speed_mm_s for w, t in zip(self.weights, self.tracks, strict=True))
        fast = max(abs(self.shaft.speed_mm_s), abs(track)) > limit
        self._overspeed = self._overspeed + 1 if fast else 0
        return "OVERSPEED" if self._overspeed >= self.config.overspeed_periods else None

    def _stuck_under_drive(self, now: float, driving: bool, duty: float) -> str | None:
        moving = any(abs(s.speed_mm_s) > 0.0 for s in (self.shaft, *self.tracks))
        if not driving or abs(duty) < self.config.stuck_duty or moving:
            self._still_since = None
            return None
        if self._still_since is None:
            self._still_since = now
        return "STUCK_SENSOR" if now - self._still_since >= \
            self.config.stuck_drive_s - 1e-9 else None

    def _positions(self) -> dict[str, float]:
        out: dict[str, float] = {}
        tracks = self._track_mean_mm()
        if tracks is not None:
            out["tracks"] = tracks
        if self.odometer is not None and self.odometer.total_mm is not None:
            out["odometer"] = self.odometer.total_mm
        return out

    def _against_command(self, now: float, direction: float) -> str | None:
        self._braked_since = None
        self._braked_ref = None
        if direction == 0.0:
            return None
        positions = self._positions()
        for name, pos in positions.items():
            peak = max(self._peak.get(name, pos * direction), pos * direction)
            self._peak[name] = peak
            if peak - pos * direction > self.config.reverse_limit_mm:
                return "REVERSE_MOTION"
        return self._headway_check(now, positions)

    def _headway_check(self, now: float, positions: dict[str, float]) -> str | None:
        cfg = self.config
        if "odometer" not in positions or "tracks" not in positions:
            return None
        window = self._headway
        window.append((now, positions["tracks"], positions["odometer"]))
        while len(window) > 1 and now - window[1][0] >= cfg.headway_window_s - 1e-9:
            window.popleft()
        t0, tracks0, odo0 = window[0]
        if now - t0 < cfg.headway_window_s - 1e-9:
            return None
        track_run = abs(positions["tracks"] - tracks0)
        headway = (positions["odometer"] - odo0) * math.copysign(
            1.0, positions["tracks"] - tracks0)
        if track_run >= cfg.headway_min_mm and headway < cfg.headway_fraction * track_run:
            return "SLIDING"
        return None

    def _while_braked(self, now: float) -> str | None:
        if self._braked_since is None:
            self._braked_since = now
        if now - self._braked_since < self.config.braked_settle_s - 1e-9:
            return None
        positions = self._positions()
        if self._braked_ref is None:
            # the reference from samples taken after the brake: after a gap (the
            # firmware's or the sensors' stall) the last ones are from before it, and the
            # motion they have not shown yet is no sliding
            if not all(t.fresh for t in self.tracks) or \
                    (self.odometer is not None and not self.odometer.fresh):
                return None
            self._braked_ref = positions
            return None
        for name, pos in positions.items():
            ref = self._braked_ref.setdefault(name, pos)
            if abs(pos - ref) > self.config.braked_motion_mm:
                return "SLIDING"
        return None
