"""Local geometry under each track: bend kinematics (Kim et al. 2013) and compressions.

With the body on the centre line, a track at roll angle alpha touches the wall at a
distance ``R - r cos(mu)`` from the bend axis, so the wall under it moves past the body
``k = (R - r cos mu) / R = 1 - r (K . u)`` times as fast as the centre (K the curvature
vector, u the track's unit direction; the paper's eq. 5).

Compressions: a straight module of contact length L_c against a wall curving away from
it (inner side) touches at its middle and keeps its preload; against a wall curving
towards it (outer side) its two ends are pushed in by the sagitta
``L_c^2 / 8 * kappa_perp``. The body then settles where the three spring forces and
the weight's component across the pipe balance: for three modules 120 degrees apart
``sum u u^T = 1.5 I``, so the body offset is
``e = (m g_perp / k - sum f_i u_i) / 1.5`` and module i is compressed by
``preload + f_i + u_i . e``. At mu = 0 in the paper's bends this gives the same +L_c^2
kappa / 24 on all three modules (the paper's "+1.5 mm, inner and outer alike").
"""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass
from typing import NamedTuple

from sim_plant.network import Network
from sim_plant.params import GRAVITY_M_S2, TRACKS, RobotParams


@dataclass(frozen=True)
class TrackGeometry:
    """Per-track geometry at one arc length (tuples in track order A, B, C)."""

    wall_speed_ratio: tuple[float, ...]  # k_i, wall speed under track / body speed
    compression_mm: tuple[float, ...]
    normal_force_n: tuple[float, ...]
    friction: tuple[float, ...]
    gravity_along_m_s2: float  # gravity component along the direction of travel
    curvature_per_mm: tuple[float, float]  # mean curvature vector in the (n1, n2) frame


def track_roll_angles_deg(orientation_deg: float) -> tuple[float, ...]:
    """Roll angles of tracks A, B, C (B at +120, C at +240 degrees from A)."""
    return tuple((orientation_deg + 120.0 * i) % 360.0 for i in range(len(TRACKS)))


class GeometryModel:
    """Evaluates :class:`TrackGeometry` along a network for one robot orientation."""

    def __init__(self, params: RobotParams, network: Network, orientation_deg: float) -> None:
        self.params = params
        self.network = network
        self.roll_deg = track_roll_angles_deg(orientation_deg)
        self._units = tuple(
            (math.cos(math.radians(a)), math.sin(math.radians(a))) for a in self.roll_deg
        )
        self._path: GeometryPath | None = None

    @property
    def track_units(self) -> tuple[tuple[float, float], ...]:
        return self._units

    def normal_force(self, compression_mm: float) -> float:
        p = self.params
        if compression_mm <= 0.0:
            return 0.0
        force = p.module_stiffness_n_per_mm * min(compression_mm, p.spring_max_mm)
        if compression_mm > p.spring_max_mm:
            force += p.end_stop_stiffness_n_per_mm * (compression_mm - p.spring_max_mm)
        return force

    def at(self, s_mm: float) -> TrackGeometry:
        p = self.params
        net = self.network
        lc = p.contact_length_mm
        k1, k2 = net.mean_curvature(s_mm, lc)
        t, n1, n2 = net.frame_tuple(s_mm)
        g_down = -GRAVITY_M_S2  # gravity is (0, 0, -g) in the world frame
        g_t = t[2] * g_down
        g_1 = n1[2] * g_down
        g_2 = n2[2] * g_down
        r = net.pipe_inner_radius_mm
        ratios = []
        sag = []
        for u1, u2 in self._units:
            towards = k1 * u1 + k2 * u2  # curvature component towards this track's wall
            ratios.append(1.0 - r * towards)
            sag.append(lc * lc / 8.0 * max(0.0, -towards))
        stiffness = p.module_stiffness_n_per_mm
        e1 = (p.mass_kg * g_1 / stiffness - sum(f * u[0] for f, u in zip(sag, self._units,
                                                                          strict=True))) / 1.5
        e2 = (p.mass_kg * g_2 / stiffness - sum(f * u[1] for f, u in zip(sag, self._units,
                                                                          strict=True))) / 1.5
        compression = tuple(
            p.spring_preload_mm + f + u[0] * e1 + u[1] * e2
            for f, u in zip(sag, self._units, strict=True)
        )
        friction = tuple(
            net.contact_friction(s_mm, a, lc, p.wall_friction) for a in self.roll_deg
        )
        return TrackGeometry(
            wall_speed_ratio=tuple(ratios),
            compression_mm=compression,
            normal_force_n=tuple(self.normal_force(c) for c in compression),
            friction=friction,
            gravity_along_m_s2=g_t,
            curvature_per_mm=(k1, k2),
        )

    def path(self) -> GeometryPath:
        """This geometry along the whole network, piecewise linear (built once)."""
        if self._path is None:
            self._path = GeometryPath.along(self)
        return self._path


class PathRow(NamedTuple):
    """The geometry the integrator and the sensors need at one arc length."""

    ratio_a: float  # wall speed ratios k_i
    ratio_b: float
    ratio_c: float
    friction_a: float
    friction_b: float
    friction_c: float
    normal_a_n: float
    normal_b_n: float
    normal_c_n: float
    gravity_along_m_s2: float
    curvature_1_per_mm: float  # mean curvature vector in the (n1, n2) frame
    curvature_2_per_mm: float
    compression_a_mm: float
    compression_b_mm: float
    compression_c_mm: float


def _row(geo: TrackGeometry) -> PathRow:
    k, c, n, f = geo.wall_speed_ratio, geo.compression_mm, geo.normal_force_n, geo.friction
    return PathRow(k[0], k[1], k[2], f[0], f[1], f[2], n[0], n[1], n[2],
                   geo.gravity_along_m_s2, geo.curvature_per_mm[0], geo.curvature_per_mm[1],
                   c[0], c[1], c[2])


ZERO_ROW = PathRow(*([0.0] * len(PathRow._fields)))
#: Largest angle of a bend between two of a :class:`GeometryPath`'s samples [rad].
PATH_STEP_RAD = 0.005
#: A path cell: (lower end, upper end, reference arc length, row there, slope per mm),
#: the rows as plain tuples in :class:`PathRow`'s order (the compiled kernel reads them).
Cell = tuple[float, float, float, tuple[float, ...], tuple[float, ...]]


class GeometryPath:
    """A :class:`GeometryModel` sampled along its network, linear between samples: the
    integrator's substeps look their geometry up here instead of evaluating it.

    Between the breakpoints of the geometry (segment ends, and the points where a
    track's contact window of ``contact_length_mm`` enters or leaves a segment or a wall
    patch) the wall speed ratios, sags and patch frictions are linear in arc length; only
    the frame turns with the angle ``s / R`` inside a bend, and with it gravity's
    components (hence the compressions). So the path samples every breakpoint, every
    point where a sag or a compression meets a kink (``max(0, ...)``: sag starting,
    contact lost, end stop), and inside bends no more than ``step_rad`` of the bend
    apart: interpolation is then exact but for gravity in bends, whose error is at most
    ``g step^2 / 8`` (3e-5 m/s^2 for 0.005 rad, and with it 2e-6 mm of compression).
    Beyond ``contact_length_mm`` past the network's ends the geometry is constant
    (straight pipe, no patches).
    """

    def __init__(self, knots: list[float], rows: list[PathRow]) -> None:
        if not knots or len(knots) != len(rows):
            raise ValueError("need one row per knot, at least one")
        if any(b <= a for a, b in itertools.pairwise(knots)):
            raise ValueError("knots must increase")
        zero = tuple(ZERO_ROW)
        cells: list[Cell] = [(-math.inf, knots[0], knots[0], tuple(rows[0]), zero)]
        for a, b, ra, rb in zip(knots, knots[1:], rows, rows[1:], strict=False):
            slope = tuple([(y - x) / (b - a) for x, y in zip(ra, rb, strict=True)])
            cells.append((a, b, a, tuple(ra), slope))
        cells.append((knots[-1], math.inf, knots[-1], tuple(rows[-1]), zero))
        self.knots = knots
        self._cells = cells

    @classmethod
    def along(cls, model: GeometryModel, step_rad: float = PATH_STEP_RAD) -> GeometryPath:
        """``model`` sampled along its whole network (see the class docstring)."""
        if step_rad <= 0.0:
            raise ValueError("step_rad must be positive")
        knots = _knots(model, step_rad)
        rows = [_row(model.at(s)) for s in knots]
        return cls(*_with_kinks(model, knots, rows))

    @classmethod
    def constant(cls, geo: TrackGeometry) -> GeometryPath:
        """``geo`` everywhere (a step with the geometry held)."""
        return cls([0.0], [_row(geo)])

    def cell(self, s_mm: float) -> Cell:
        """The cell holding ``s_mm``: ``lower <= s_mm < upper``."""
        return self._cells[bisect.bisect_right(self.knots, s_mm)]

    def row(self, s_mm: float) -> PathRow:
        """The interpolated geometry at ``s_mm``."""
        _, _, ref, base, slope = self._cells[bisect.bisect_right(self.knots, s_mm)]
        d = s_mm - ref
        return PathRow._make([b + m * d for b, m in zip(base, slope, strict=True)])


def _breakpoints(model: GeometryModel) -> list[float]:
    net = model.network
    half = model.params.contact_length_mm / 2.0
    edges = {0.0, net.length_mm}
    edges.update(seg.s_end_mm for seg in net.segments)
    for patch in net.patches:
        edges.update((patch.s_start_mm, patch.s_end_mm))
    points = {-2.0 * half, net.length_mm + 2.0 * half}
    for e in edges:
        points.update((e - half, e, e + half))
    return sorted(points)


def _knots(model: GeometryModel, step_rad: float) -> list[float]:
    net = model.network
    points = _breakpoints(model)
    knots = [points[0]]
    for a, b in itertools.pairwise(points):
        if b - a < 1e-9:
            continue
        seg = net.segments[net.segment_index(0.5 * (a + b))]
        if seg.radius_mm is not None and seg.s_start_mm <= a and b <= seg.s_end_mm:
            # inside a bend the frame turns: samples no more than step_rad apart
            pieces = math.ceil((b - a) / (seg.radius_mm * step_rad))
            knots.extend(a + (b - a) * i / pieces for i in range(1, pieces))
        knots.append(b)
    return knots


def _kink_values(model: GeometryModel, row: PathRow) -> tuple[float, ...]:
    """Functions of arc length whose sign changes are kinks of the geometry: the curvature
    towards each track (its sag starts), each compression at zero (contact lost) and at
    the linkage's limit (end stop)."""
    most = model.params.spring_max_mm
    ratios = (row.ratio_a, row.ratio_b, row.ratio_c)
    compressions = (row.compression_a_mm, row.compression_b_mm, row.compression_c_mm)
    return (*(1.0 - k for k in ratios), *compressions, *(c - most for c in compressions))


def _with_kinks(model: GeometryModel, knots: list[float],
                rows: list[PathRow]) -> tuple[list[float], list[PathRow]]:
    """``knots`` and ``rows`` with a sample added at every kink between two samples."""
    out_knots = [knots[0]]
    out_rows = [rows[0]]
    for a, b, ra, rb in zip(knots, knots[1:], rows, rows[1:], strict=False):
        fa, fb = _kink_values(model, ra), _kink_values(model, rb)
        roots = []
        for j, (x, y) in enumerate(zip(fa, fb, strict=True)):
            if x * y < 0.0:
                lo, hi = a, b
                for _ in range(60):  # bisection to rounding
                    mid = 0.5 * (lo + hi)
                    if _kink_values(model, _row(model.at(mid)))[j] * x > 0.0:
                        lo = mid
                    else:
                        hi = mid
                roots.append(0.5 * (lo + hi))
        for root in sorted(roots):
            if out_knots[-1] + 1e-9 < root < b - 1e-9:
                out_knots.append(root)
                out_rows.append(_row(model.at(root)))
        out_knots.append(b)
        out_rows.append(rb)
    return out_knots, out_rows


def kim_track_speeds(
    speed_mm_s: float, pipe_radius_mm: float, bend_radius_mm: float | None,
    mu_deg: float,
) -> tuple[float, ...]:
    """Kim et al.'s theoretical track speeds ``v (R - r cos mu_i) / R`` for A, B, C at
    ``mu``, ``mu + 120``, ``mu + 240`` degrees from the bend's inner side."""
    if bend_radius_mm is None:
        return tuple(speed_mm_s for _ in TRACKS)
    return tuple(
        speed_mm_s * (bend_radius_mm - pipe_radius_mm * math.cos(math.radians(a)))
        / bend_radius_mm
        for a in track_roll_angles_deg(mu_deg)
    )
