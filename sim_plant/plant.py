"""The plant: drivetrain + geometry + sensors along a pipe network. Knows nothing of CAN.

Inputs come in as :class:`DriveInput` (what the motor driver's power stage does), outputs
go out as :class:`~sim_plant.sensors.SensorReadings` and, for evaluation only,
:class:`Truth`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_plant.drivetrain import Drivetrain
from sim_plant.fit import check_fits
from sim_plant.geometry import GeometryModel, PathRow
from sim_plant.network import Network
from sim_plant.odometer import OdometerWheel
from sim_plant.params import RobotParams
from sim_plant.sensors import SensorModel, SensorReadings


@dataclass(frozen=True)
class DriveInput:
    """Power-stage input: ``brake`` shorts the windings, otherwise ``duty`` in [-1, 1]."""

    brake: bool = True
    duty: float = 0.0


@dataclass(frozen=True)
class Truth:
    """Ground truth at the plant's current time (simulation only)."""

    time_s: float
    position_mm: float
    speed_mm_s: float
    segment: int
    slip: tuple[float, float, float]
    track_speed_mm_s: tuple[float, float, float]
    wall_speed_mm_s: tuple[float, float, float]
    compression_mm: tuple[float, float, float]
    current_a: float
    shaft_speed_rpm: float


class Plant:
    """Robot in a pipe network. ``step(dt, drive)`` integrates with fixed substeps."""

    def __init__(
        self,
        params: RobotParams,
        network: Network,
        orientation_deg: float,
        differential: str,
        rng: np.random.Generator,
    ) -> None:
        self.params = params
        self.network = network
        self.orientation_deg = orientation_deg
        self.drivetrain = Drivetrain(params, differential)
        self.geometry = GeometryModel(params, network, orientation_deg)
        self.sensors = SensorModel(params, rng)
        # its own child stream, so the other sensors' noise does not depend on it
        self.odometer = OdometerWheel(params, self.geometry.roll_deg[0], rng.spawn(1)[0])
        half = params.robot_length_mm / 2.0
        check_fits(params, network)
        self.start_mm = half
        self.end_mm = network.length_mm - half
        self.state = self.drivetrain.initial_state(self.start_mm)
        self.time_s = 0.0
        self._sprocket_radius_mm = params.sprocket_diameter_mm / 2.0
        self._path = self.geometry.path()
        self._geo: PathRow = self._path.row(self.state.position_mm)
        self._accel_m_s2 = 0.0

    @property
    def finished(self) -> bool:
        """The robot's centre has reached L_R / 2 before the network's end."""
        return self.state.position_mm >= self.end_mm

    def step(self, dt: float, drive: DriveInput, substeps: int | None = None) -> None:
        """Integrate ``dt`` seconds in ``substeps`` equal steps (default: the parameters'
        substeps per control period; a real-time plant integrating part of a period
        passes fewer, keeping the step length)."""
        p = self.params
        n = p.substeps_per_period if substeps is None else substeps
        voltage = 0.0 if drive.brake else max(-1.0, min(1.0, drive.duty)) * p.supply_voltage_v
        state = self.state
        v0 = state.body_speed_m_s
        travel, m1, m2 = self.drivetrain.integrate(state, voltage, dt / n, n, self._path,
                                                   p.transient_refinement,
                                                   p.transient_slip_change)
        self.odometer.roll(travel, (m1, m2), self.network.pipe_inner_radius_mm)
        self.odometer.end_period(dt)
        self._geo = self._path.row(state.position_mm)
        self._accel_m_s2 = (state.body_speed_m_s - v0) / dt
        self.time_s += dt

    def sense(self) -> SensorReadings:
        st = self.state
        geo = self._geo
        return self.sensors.read(
            shaft_angle_rad=st.shaft_angle_rad,
            sprocket_angle_rad=st.sprocket_angle_rad,
            current_a=st.current_a,
            frame=self.network.frame_tuple(st.position_mm),
            track_a_roll_deg=self.geometry.roll_deg[0],
            curvature_per_mm=(geo.curvature_1_per_mm, geo.curvature_2_per_mm),
            speed_mm_s=st.body_speed_m_s * 1000.0,
            accel_along_m_s2=self._accel_m_s2,
            compression_mm=(geo.compression_a_mm, geo.compression_b_mm,
                            geo.compression_c_mm),
        )

    def odometer_count(self) -> int:
        """The odometer wheel's unwrapped encoder count."""
        return self.odometer.count()

    def truth(self) -> Truth:
        st = self.state
        geo = self._geo
        w0, w1, w2, w3 = self.drivetrain.shaft_speeds_tuple(st.q)
        rs_mm = self._sprocket_radius_mm
        v = st.body_speed_m_s * 1000.0
        eps = self.params.slip_reference_speed_mm_s
        t1, t2, t3 = rs_mm * w1, rs_mm * w2, rs_mm * w3
        c1, c2, c3 = geo.ratio_a * v, geo.ratio_b * v, geo.ratio_c * v
        return Truth(
            time_s=self.time_s,
            position_mm=st.position_mm,
            speed_mm_s=v,
            segment=self.network.segment_index(st.position_mm),
            slip=((t1 - c1) / max(abs(t1), eps), (t2 - c2) / max(abs(t2), eps),
                  (t3 - c3) / max(abs(t3), eps)),
            track_speed_mm_s=(t1, t2, t3),
            wall_speed_mm_s=(c1, c2, c3),
            compression_mm=(geo.compression_a_mm, geo.compression_b_mm,
                            geo.compression_c_mm),
            current_a=st.current_a,
            shaft_speed_rpm=w0 * 60.0 / (2.0 * math.pi),
        )
