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

import math
from dataclasses import dataclass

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
        self._gravity = (0.0, 0.0, -GRAVITY_M_S2)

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
        frame = net.frame(s_mm)
        g = self._gravity
        g_t = float(frame.t[0] * g[0] + frame.t[1] * g[1] + frame.t[2] * g[2])
        g_1 = float(frame.n1[0] * g[0] + frame.n1[1] * g[1] + frame.n1[2] * g[2])
        g_2 = float(frame.n2[0] * g[0] + frame.n2[1] * g[1] + frame.n2[2] * g[2])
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
            gravity_along_m_s2=float(g_t),
            curvature_per_mm=(k1, k2),
        )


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
