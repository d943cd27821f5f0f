"""Map-matched localisation: the gyro's turn rate against the bends of the pipe map.

The firmware is given the pipe network at configuration time (:class:`PipeMap`, built
by hil/ from the same TOML file the plant uses). In a bend of curvature ``K`` the body
turns at ``v K``; entering or leaving it, the turn rate ramps linearly over the robot's
contact length ``L_c`` (the modules straddle the joint), and it is at half its plateau
exactly when the robot's centre is on the joint. :class:`MapMatcher` finds each such
half-level crossing in the curvature the gyro sees, ``|g_yz - b| / v`` (bias and speed
from the filter: where the speed changes with the curvature, as with the cascade
differential, the turn rate alone would put the crossing off), by a least-squares line
through the ramp's samples between 20 % and 80 % of the plateau, as a function of the
filter's own distance ``d``; the map says where the joint
is, so the distance at the crossing is known, and the filter's distance now is corrected
by the difference (:class:`DistanceFix`). Between joints the map gives the curvature
magnitude: ``K`` in a bend's plateau, 0 in straight pipe away from any joint
(:meth:`MapMatcher.curvature_prior`), a pseudo-measurement that pins the gyro's bias in
straight pipe and the speed (``v = |g| / K``) in bends.

Geometry that does not match the map is flagged, never forced: a turn where the map has
straight pipe (``UNKNOWN_BEND``), a mapped bend that does not come (``MISSED_BEND``), a
joint found farther from the map's position than the distance's uncertainty allows, or a
plateau turn rate that does not fit the bend's radius (``GEOMETRY_MISMATCH``). Such a
landmark corrects nothing, and :attr:`MapMatcher.mismatch` stays set until the next joint
matches. The robot is assumed to move forward through the network from its launch
position ``PipeMap.start_mm``; a joint is a landmark only when the straight and bend on
both sides are at least ``L_c`` long (others are passed by dead reckoning).
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np


class MapEventKind(enum.Enum):
    """Event codes (the DBC's FW_MapEvent Event value table)."""

    NONE = 0
    ENTRY = 1
    EXIT = 2
    UNKNOWN_BEND = 3
    MISSED_BEND = 4
    GEOMETRY_MISMATCH = 5


@dataclass(frozen=True)
class MapSegment:
    """One piece of the mapped centre line (arc lengths in mm, curvature in 1/mm)."""

    name: str
    start_mm: float
    length_mm: float
    curvature_per_mm: float  # 0 for straight pipe

    @property
    def end_mm(self) -> float:
        return self.start_mm + self.length_mm

    @property
    def is_bend(self) -> bool:
        return self.curvature_per_mm > 0.0


@dataclass(frozen=True)
class PipeMap:
    """The network as the firmware knows it."""

    segments: tuple[MapSegment, ...]
    #: Arc length of the robot's centre at launch (the plant starts it L_R / 2 in).
    start_mm: float
    #: Length over which the body's turn rate ramps at a joint (the track contact).
    contact_length_mm: float

    def segment_index(self, s_mm: float) -> int:
        for i, seg in enumerate(self.segments):
            if s_mm < seg.end_mm:
                return i
        return len(self.segments) - 1

    def mean_curvature(self, s_mm: float) -> float:
        """Curvature magnitude averaged over the contact length centred at ``s_mm`` (the
        turn rate over the speed, as the body sees it; 1/mm)."""
        lc = self.contact_length_mm
        lo, hi = s_mm - lc / 2.0, s_mm + lc / 2.0
        total = 0.0
        for seg in self.segments:
            if seg.is_bend and seg.end_mm > lo and seg.start_mm < hi:
                total += seg.curvature_per_mm * (min(hi, seg.end_mm) - max(lo, seg.start_mm))
        return total / lc

    def landmark(self, index: int) -> bool:
        """Whether the joints of bend ``index`` can be matched (the bend and its
        neighbours at least a contact length long)."""
        lc = self.contact_length_mm
        segs = self.segments
        return segs[index].length_mm >= lc and all(
            0 <= k < len(segs) and segs[k].length_mm >= lc and not segs[k].is_bend
            for k in (index - 1, index + 1) if 0 <= k < len(segs))


@dataclass(frozen=True)
class MapMatchConfig:
    """Tuning of the matcher (distances in mm, rates in rad/s)."""

    #: White noise of one gyro sample (the IMU's data sheet figure).
    gyro_noise_rad_s: float
    #: Below this speed the matcher takes no samples (standstill, the calibration hold).
    min_speed_mm_s: float = 5.0
    #: A ramp is detected when the turn rate crosses half of the expected plateau (the
    #: speed estimate times the map's curvature) for this many samples in a row.
    trigger_samples: int = 3
    #: Plateau turn rate over the expected one: accepted within this relative tolerance
    #: (the speed estimate's error without the odometer wheel is within it).
    radius_tolerance: float = 0.2
    #: A joint is matched when found within this many sigmas (the distance's and the
    #: fit's) plus ``gate_margin_mm`` of the map's position.
    gate_sigmas: float = 3.0
    gate_margin_mm: float = 10.0
    #: Samples the plateau level is averaged over (about 20 mm at 1 mm per period).
    plateau_samples: int = 20
    #: Floor of a fix's one-sigma (the map's own accuracy, the ramp model's error).
    fix_floor_mm: float = 0.3
    #: A turn rate above this many gyro sigmas for ``unknown_samples`` samples where the
    #: map has no joint within reach is an unknown bend.
    unknown_sigmas: float = 10.0
    unknown_samples: int = 10
    #: One-sigma of the map's curvature as a pseudo-measurement (relative, in bends;
    #: absolute in 1/mm, in straight pipe).
    bend_curvature_rel_std: float = 0.01
    straight_curvature_std_per_mm: float = 2.0e-5
    #: The reported segment is the one at the filter's distance where its one-sigma is
    #: below this (with the odometer wheel), else the joints detected decide
    #: (docs/map-segment-from-joints.md).
    segment_distance_std_mm: float = 2.0


@dataclass(frozen=True)
class MapEvent:
    kind: MapEventKind
    segment: int
    time_s: float
    #: Distance correction applied (mm; 0 when nothing was corrected).
    correction_mm: float
    fix_std_mm: float
    #: Distance (filter's, before the fix) at which the joint was found, and the map's.
    found_mm: float
    expected_mm: float


@dataclass(frozen=True)
class DistanceFix:
    """The filter's distance now, as the matched joint says it is."""

    distance_mm: float
    std_mm: float


class _Phase(enum.Enum):
    STRAIGHT = "straight"
    BEND = "bend"
    UNKNOWN = "unknown"


@dataclass
class _Ramp:
    """A ramp under way: where it triggered and the plateau level it ramps from/to."""

    trigger_mm: float
    plateau_rad_s: float = 0.0


@dataclass
class _Fit:
    found_mm: float
    std_mm: float


def fit_crossing(d: np.ndarray, rate: np.ndarray, level: float,
                 noise: float) -> _Fit | None:
    """The ``d`` at which a least-squares line through (d, rate) reaches ``level``,
    with its one-sigma from the samples' ``noise``; None for a flat or too short ramp."""
    if d.size < 8:
        return None
    mean_d = float(d.mean())
    sxx = float(((d - mean_d) ** 2).sum())
    if sxx <= 0.0:
        return None
    slope = float(((d - mean_d) * (rate - rate.mean())).sum()) / sxx
    if slope == 0.0:
        return None
    found = mean_d + (level - float(rate.mean())) / slope
    residual = rate - (float(rate.mean()) + slope * (d - mean_d))
    sigma = max(float(np.sqrt((residual ** 2).sum() / max(d.size - 2, 1))), noise)
    var = sigma * sigma / (slope * slope) * (1.0 / d.size + (found - mean_d) ** 2 / sxx)
    return _Fit(found, math.sqrt(var))


@dataclass
class MapMatcher:
    """Follows the robot along the map; see the module docstring."""

    pipe_map: PipeMap
    config: MapMatchConfig
    events: list[MapEvent] = field(default_factory=list)
    #: A landmark did not match the map (cleared by the next matched joint).
    mismatch: bool = False
    #: At least one joint matched, and none failed since.
    matched: bool = False

    def __post_init__(self) -> None:
        pm = self.pipe_map
        self._bends = [i for i, s in enumerate(pm.segments) if s.is_bend and pm.landmark(i)]
        self._next = 0  # index into _bends of the bend to enter (or in)
        self._phase = _Phase.STRAIGHT
        self._ramp: _Ramp | None = None
        self._plateau = 0.0
        self._plateau_n = 0
        self._run = 0  # consecutive samples meeting the current trigger condition
        self._unknown_run = 0
        self._missed_late = False
        window = int(4 * self.pipe_map.contact_length_mm) + 64
        self._samples: deque[tuple[float, float, float]] = deque(maxlen=window)  # d, rate, t

    # -- geometry in the filter's distance -------------------------------------------
    def _d(self, s_mm: float) -> float:
        return s_mm - self.pipe_map.start_mm

    def _bend(self) -> tuple[int, MapSegment] | None:
        if self._next >= len(self._bends):
            return None
        index = self._bends[self._next]
        return index, self.pipe_map.segments[index]

    def position(self, distance_mm: float,
                 std_mm: float = math.inf) -> tuple[float, int]:
        """Arc length along the network for the filter's distance (one-sigma
        ``std_mm``), and the segment: the one at that distance where the distance is
        surely right to a sample (``segment_distance_std_mm``), else kept consistent
        with the joints detected so far (see :meth:`_landmark_segment`)."""
        s = self.pipe_map.start_mm + distance_mm
        by_distance = self.pipe_map.segment_index(s)
        if std_mm <= self.config.segment_distance_std_mm:
            return s, by_distance
        return s, self._landmark_segment(by_distance)

    def _landmark_segment(self, by_distance: int) -> int:
        """The segment the joints put the robot in: the turn rate passes half its
        plateau when the robot's centre is on a joint, whatever the distance's error.
        So until the latest turn rate is above half the next bend's plateau (or its
        entry ramp triggered), the robot is in the pipe before that bend; then in the
        bend until the latest rate is below half its plateau (or the exit ramp
        triggered); then after it. The segment by distance is used within those limits,
        and alone while the map does not match (a mismatch, an unknown bend)."""
        if self.mismatch or self._phase is _Phase.UNKNOWN:
            return by_distance
        bend = self._bend()
        # ``_run`` counts the latest samples beyond half the plateau (see the steps)
        if self._phase is _Phase.BEND:
            if bend is None:  # pragma: no cover - the bend phase always has a bend
                return by_distance
            return bend[0] + 1 if self._ramp is not None or self._run > 0 else bend[0]
        if bend is not None and (self._ramp is not None or self._run > 0):
            return bend[0]
        low = 0 if self._next == 0 else self._bends[self._next - 1] + 1
        high = len(self.pipe_map.segments) - 1 if bend is None else max(bend[0] - 1, low)
        return min(max(by_distance, low), high)

    def curvature_prior(self, distance_mm: float, std_mm: float) -> tuple[float, float] | None:
        """The map's curvature magnitude and its one-sigma where the robot's whole
        contact is surely (3 sigma of the distance) in one segment and the map matches;
        None elsewhere (in a joint's ramp the curvature depends on the distance, which
        the joint's own fix corrects)."""
        if self.mismatch or self._phase is _Phase.UNKNOWN:
            return None
        cfg, lc = self.config, self.pipe_map.contact_length_mm
        s = self.pipe_map.start_mm + distance_mm
        reach = lc / 2.0 + 3.0 * std_mm + cfg.gate_margin_mm
        seg = self.pipe_map.segments[self.pipe_map.segment_index(s)]
        if s - reach < seg.start_mm or s + reach > seg.end_mm:
            return None
        if seg.is_bend:
            if self._phase is not _Phase.BEND:
                return None
            return seg.curvature_per_mm, cfg.bend_curvature_rel_std * seg.curvature_per_mm
        return 0.0, cfg.straight_curvature_std_per_mm

    def in_straight(self, distance_mm: float) -> bool:
        """The robot's whole contact is in straight pipe at the filter's distance (no
        margin for its uncertainty)."""
        half = self.pipe_map.contact_length_mm / 2.0
        s = self.pipe_map.start_mm + distance_mm
        seg = self.pipe_map.segments[self.pipe_map.segment_index(s)]
        return not seg.is_bend and seg.start_mm <= s - half and s + half <= seg.end_mm

    def leaving_bend(self, distance_mm: float) -> bool:
        """The robot is on its way out of the latest bend, by the filter's distance: in
        the bend and past its first contact length (its exit ramp is the next joint), or
        after it and less than half a contact length (plus the gate's margin) past its
        end. False while the map does not match."""
        if self.mismatch or self._phase is _Phase.UNKNOWN:
            return False
        lc = self.pipe_map.contact_length_mm
        s = self.pipe_map.start_mm + distance_mm
        if self._phase is _Phase.BEND:
            bend = self._bend()
            return bend is not None and s > bend[1].start_mm + lc
        if self._next == 0:
            return False
        left = self.pipe_map.segments[self._bends[self._next - 1]]
        return s < left.end_mm + lc / 2.0 + self.config.gate_margin_mm

    # -- the step ----------------------------------------------------------------------
    def step(self, time_s: float, distance_mm: float, distance_std_mm: float,
             speed_mm_s: float, speed_rel_std: float,
             turn_rate_rad_s: float | None) -> DistanceFix | None:
        """One control period: the turn-rate magnitude (None: no fresh gyro sample) at
        the filter's distance (and its total one-sigma), speed and the speed scale's
        relative one-sigma. Returns a fix when a joint matched."""
        if turn_rate_rad_s is None or speed_mm_s < self.config.min_speed_mm_s:
            return None
        kappa = turn_rate_rad_s / speed_mm_s
        self._samples.append((distance_mm, kappa, time_s))
        ctx = _Context(time_s, distance_mm, distance_std_mm, speed_mm_s,
                       speed_rel_std, kappa)
        if self._phase is _Phase.UNKNOWN:
            self._step_unknown(ctx)
            return None
        if self._phase is _Phase.BEND:
            return self._step_bend(ctx)
        return self._step_straight(ctx)

    def _count(self, condition: bool) -> bool:
        self._run = self._run + 1 if condition else 0
        return self._run >= self.config.trigger_samples

    def _near_joint(self, ctx: _Context) -> bool:
        """A mapped joint is within reach of the distance's uncertainty."""
        cfg, lc = self.config, self.pipe_map.contact_length_mm
        reach = lc + cfg.gate_sigmas * ctx.std + cfg.gate_margin_mm
        s = self.pipe_map.start_mm + ctx.d
        return any(abs(s - seg.start_mm) < reach or abs(s - seg.end_mm) < reach
                   for seg in self.pipe_map.segments if seg.is_bend)

    def _step_straight(self, ctx: _Context) -> DistanceFix | None:
        cfg, lc = self.config, self.pipe_map.contact_length_mm
        bend = self._bend()
        if self._ramp is None:
            if not self._near_joint(ctx):
                self._unknown_run = self._unknown_run + 1 \
                    if ctx.rate > cfg.unknown_sigmas * cfg.gyro_noise_rad_s / ctx.v else 0
                if self._unknown_run >= cfg.unknown_samples:
                    self._event(MapEventKind.UNKNOWN_BEND, self._segment(ctx), ctx)
                    self._phase = _Phase.UNKNOWN
                    self._unknown_run = 0
                    self._run = 0
                return None
            self._unknown_run = 0
            if bend is None:
                return None
            index, seg = bend
            if self._count(ctx.rate > 0.5 * seg.curvature_per_mm):
                self._ramp = _Ramp(ctx.d)
                return None
            late = self._d(seg.start_mm) + lc + cfg.gate_sigmas * ctx.std + cfg.gate_margin_mm
            if ctx.d > late:
                self._event(MapEventKind.MISSED_BEND, index, ctx,
                            expected=self._d(seg.start_mm))
                self._next += 1
            return None
        if bend is None or ctx.d < self._ramp.trigger_mm + 0.5 * lc + 20.0:
            return None
        index, seg = bend
        plateau = self._mean_rate(ctx.d - 20.0)
        self._phase = _Phase.BEND
        self._plateau, self._plateau_n = plateau, 1
        ramp, self._ramp = self._ramp, None
        self._run = 0
        if abs(plateau / seg.curvature_per_mm - 1.0) > cfg.radius_tolerance:
            self._event(MapEventKind.GEOMETRY_MISMATCH, index, ctx,
                        expected=self._d(seg.start_mm))
            return None
        return self._joint(MapEventKind.ENTRY, index, self._d(seg.start_mm), ramp.trigger_mm,
                           plateau, ctx)

    def _step_bend(self, ctx: _Context) -> DistanceFix | None:
        cfg, lc = self.config, self.pipe_map.contact_length_mm
        bend = self._bend()
        if bend is None:  # pragma: no cover - the bend phase always has a bend
            self._phase = _Phase.STRAIGHT
            return None
        index, seg = bend
        if self._ramp is None:
            if abs(ctx.rate / self._plateau - 1.0) < 0.1:  # follow the plateau level
                self._plateau_n += 1
                self._plateau += (ctx.rate - self._plateau) / min(self._plateau_n, 50)
            if self._count(ctx.rate < 0.5 * self._plateau):
                self._ramp = _Ramp(ctx.d, self._plateau)
                self._run = 0
            late = self._d(seg.end_mm) + lc + cfg.gate_sigmas * ctx.std + cfg.gate_margin_mm
            if ctx.d > late and not self._missed_late:
                self._missed_late = True
                self._event(MapEventKind.GEOMETRY_MISMATCH, index, ctx,
                            expected=self._d(seg.end_mm))
            return None
        ramp = self._ramp
        if not self._count(ctx.rate < 0.2 * ramp.plateau_rad_s) and \
                ctx.d < ramp.trigger_mm + 0.5 * lc + 20.0:
            return None
        # the plateau level from before the ramp began (half a contact length before
        # the half-level trigger), not the running mean the ramp's start has pulled down
        before = [r for d, r, _ in self._samples
                  if ramp.trigger_mm - 0.5 * lc - 50.0 <= d <= ramp.trigger_mm - 0.5 * lc - 5.0]
        if before:
            ramp.plateau_rad_s = float(np.mean(before))
        self._ramp = None
        self._run = 0
        self._phase = _Phase.STRAIGHT
        self._next += 1
        late, self._missed_late = self._missed_late, False
        if late:
            return None
        return self._joint(MapEventKind.EXIT, index, self._d(seg.end_mm), ramp.trigger_mm,
                           ramp.plateau_rad_s, ctx)

    def _step_unknown(self, ctx: _Context) -> None:
        """In a turn the map does not have: wait until it ends."""
        cfg = self.config
        if self._count(ctx.rate < 0.5 * cfg.unknown_sigmas * cfg.gyro_noise_rad_s / ctx.v):
            self._phase = _Phase.STRAIGHT
            self._run = 0

    # -- helpers -----------------------------------------------------------------------
    def _segment(self, ctx: _Context) -> int:
        return self.pipe_map.segment_index(self.pipe_map.start_mm + ctx.d)

    def _mean_rate(self, since_mm: float) -> float:
        rates = [r for d, r, _ in self._samples if d >= since_mm]
        return float(np.mean(rates)) if rates else 0.0

    def _joint(self, kind: MapEventKind, index: int, expected_mm: float, trigger_mm: float,
               plateau: float, ctx: _Context) -> DistanceFix | None:
        """Fit the ramp's half-level crossing, gate it against the map, and fix."""
        cfg, lc = self.config, self.pipe_map.contact_length_mm
        pts = np.array([(d, r) for d, r, _ in self._samples
                        if trigger_mm - lc <= d <= ctx.d
                        and 0.2 * plateau <= r <= 0.8 * plateau])
        fit = None if pts.size == 0 else fit_crossing(pts[:, 0], pts[:, 1], 0.5 * plateau,
                                                      cfg.gyro_noise_rad_s / ctx.v)
        if fit is None:
            self._event(MapEventKind.GEOMETRY_MISMATCH, index, ctx, expected=expected_mm)
            return None
        # the travel since the crossing, by the filter's distance, is off by its speed's
        # scale error; the plateau's curvature (turn rate over the filter's speed) against
        # the map's measures that error, v / v_filter = plateau / K: both combined
        kappa = self.pipe_map.segments[index].curvature_per_mm
        var_plateau = cfg.bend_curvature_rel_std ** 2 + \
            (cfg.gyro_noise_rad_s / ctx.v / kappa) ** 2 / cfg.plateau_samples
        var_filter = ctx.v_std ** 2
        scale = (var_plateau + plateau / kappa * var_filter) / (var_plateau + var_filter)
        travelled = (ctx.d - fit.found_mm) * scale
        std = math.sqrt(fit.std_mm ** 2 + cfg.fix_floor_mm ** 2 + travelled ** 2
                        * var_plateau * var_filter / (var_plateau + var_filter))
        gate = cfg.gate_sigmas * math.hypot(ctx.std, std) + cfg.gate_margin_mm
        if abs(fit.found_mm - expected_mm) > gate:
            self._event(MapEventKind.GEOMETRY_MISMATCH, index, ctx, expected=expected_mm,
                        found=fit.found_mm)
            return None
        correction = expected_mm + travelled - ctx.d
        self.mismatch = False
        self.matched = True
        self.events.append(MapEvent(kind, index, ctx.time, correction, std, fit.found_mm,
                                    expected_mm))
        return DistanceFix(expected_mm + travelled, std)

    def _event(self, kind: MapEventKind, index: int, ctx: _Context,
               expected: float = math.nan, found: float = math.nan) -> None:
        self.mismatch = True
        self.matched = False
        self.events.append(MapEvent(kind, index, ctx.time, 0.0, 0.0,
                                    ctx.d if math.isnan(found) else found, expected))


@dataclass(frozen=True)
class _Context:
    time: float
    d: float
    std: float
    v: float
    #: Relative one-sigma of the filter's speed scale (its reference's calibration).
    v_std: float
    #: Curvature seen by the gyro: turn rate over the filter's speed (1/mm).
    rate: float
