"""Every physical constant of the robot and its simulation, in one place, with units.

The paper gives the geometry (robot length, sprocket diameter, differential ratio, spring
preload and limit, input speed); everything else it leaves out (mass, stiffness, friction,
motor constants, inertias, losses, sensors) is chosen here, documented, and overridable:
``dataclasses.replace(PAPER_ROBOT, mass_kg=6.0)`` or ``--param mass_kg=6`` on the CLI.
The numbers are chosen so that the robot climbs the vertical section with an open
differential and a safety factor of about 2 on traction: per track the normal force must
be at least ``m g / (3 mu)`` (reference: robot-and-paper.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any

from inpipe.errors import ConfigError

#: Standard gravity [m/s^2]: the plant's, and what the firmware is told (hil/wiring.py).
GRAVITY_M_S2 = 9.80665
#: Number of tracked modules, 120 degrees apart; tracks are named in this order.
TRACKS = ("A", "B", "C")


@dataclass(frozen=True)
class RobotParams:
    """Robot, drivetrain and sensor parameters. Field names carry their units."""

    # -- from the paper ------------------------------------------------------------------
    robot_length_mm: float = 200.0  # L_R
    sprocket_diameter_mm: float = 80.0  # D_s
    differential_ratio: float = 10.0  # G: input-shaft rpm / output rpm under equal load
    spring_preload_mm: float = 1.25  # module compression in straight pipe
    spring_max_mm: float = 16.0  # linkage travel limit
    input_speed_rpm: float = 120.0  # the paper's input-shaft speed
    # -- chosen here (the paper gives none) ---------------------------------------------
    mass_kg: float = 5.0
    #: Radial stiffness of one module (four linkage springs together).
    module_stiffness_n_per_mm: float = 52.0
    #: Stiffness of the end stop once a module is compressed past spring_max_mm.
    end_stop_stiffness_n_per_mm: float = 2000.0
    #: Length of a module's wall contact (outer rollers). 122 mm makes the bend
    #: compression grow by the paper's ~1.5 mm in R = 418.79 mm bends (see geometry.py).
    contact_length_mm: float = 122.0
    #: Track-on-wall friction coefficient (rubber on steel, dry).
    wall_friction: float = 0.5
    #: Janosi-Hanamoto shear modulus over contact length, K / L, as a slip fraction.
    #: F = mu N [1 - (K/(s L)) (1 - exp(-s L / K))].
    traction_slip_scale: float = 0.003
    #: Speed below which slip is regularised (s = dv / sqrt(v_t^2 + v_ref^2)).
    slip_reference_speed_mm_s: float = 2.0
    rolling_resistance: float = 0.02  # force per unit normal force
    rolling_reference_speed_mm_s: float = 0.5
    # motor: 24 V brushed DC
    supply_voltage_v: float = 24.0
    motor_resistance_ohm: float = 2.0
    motor_inductance_h: float = 1.0e-3
    motor_torque_constant_nm_per_a: float = 0.05  # = back-EMF constant in V s/rad
    motor_inertia_kg_m2: float = 5.0e-6
    motor_viscous_nm_s: float = 1.0e-6
    worm_ratio: float = 20.0  # motor turns per input-shaft turn
    #: Worm-gear Coulomb friction at the input shaft. Above the back-driving torque of
    #: the robot's weight (m g D_s / 2 / G = 0.196 N m), so the worm self-locks.
    worm_friction_nm: float = 0.3
    worm_friction_speed_rad_s: float = 1.0e-3
    input_shaft_inertia_kg_m2: float = 1.0e-4
    output_inertia_kg_m2: float = 2.0e-4  # one output shaft + sprocket + track
    output_viscous_nm_s: float = 1.0e-4
    # sensors
    shaft_encoder_cpr: int = 4096  # input shaft, counts per revolution
    sprocket_encoder_cpr: int = 16384  # each output, counts per revolution
    gyro_noise_rad_s: float = 0.002  # white noise per sample, 1 sigma
    gyro_bias_rad_s: float = 0.001  # per-axis constant bias drawn at start, 1 sigma
    accel_noise_m_s2: float = 0.02
    accel_bias_m_s2: float = 0.02
    spring_sensor_noise_mm: float = 0.02
    current_sensor_noise_a: float = 0.005
    #: Odometer (idler) wheel: an unloaded measuring wheel on the body, spring-held
    #: against the wall at this roll angle from track A (between A and B).
    odometer_wheel_diameter_mm: float = 40.0
    odometer_encoder_cpr: int = 8192
    odometer_roll_deg: float = 60.0
    #: True wheel diameter / nominal diameter - 1 (the firmware assumes nominal).
    odometer_scale_error: float = 0.001
    #: Mean slip of the unloaded wheel (it turns this fraction slower than the wall)
    #: and the spread of its slow random variation (1 sigma, first-order, 2 s).
    odometer_slip: float = 0.0005
    odometer_slip_noise: float = 0.0003
    #: The motor driver's power stage holds the last valid motor command this long,
    #: then brakes (the worm self-locks).
    power_stage_timeout_s: float = 0.1
    # simulation
    substeps_per_period: int = 4
    #: A substep that would change a track's slip argument |s| / traction_slip_scale by
    #: more than transient_slip_change (a hard transient, where the linearly implicit
    #: step's linearised traction is far off) is redone as transient_refinement equal
    #: steps: 4 x 5 = the 20 substeps per period of the old fixed step
    #: (docs/physics-speed.md).
    transient_refinement: int = 5
    transient_slip_change: float = 0.25

    @property
    def sprocket_radius_m(self) -> float:
        return self.sprocket_diameter_mm / 2000.0

    @property
    def sprocket_mm_per_count(self) -> float:
        """Track travel per sprocket-encoder count [mm]."""
        return math.pi * self.sprocket_diameter_mm / self.sprocket_encoder_cpr

    @property
    def odometer_mm_per_count(self) -> float:
        """Wheel travel per odometer-encoder count [mm] (nominal diameter)."""
        return math.pi * self.odometer_wheel_diameter_mm / self.odometer_encoder_cpr

    @property
    def nominal_track_speed_mm_s(self) -> float:
        """Track speed for the paper's input speed under equal load: 50.265 mm/s."""
        output_rpm = self.input_speed_rpm / self.differential_ratio
        return output_rpm * math.pi * self.sprocket_diameter_mm / 60.0

    def validate(self) -> RobotParams:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ConfigError(f"parameter {f.name}: not a finite number")
            if value < 0:
                raise ConfigError(f"parameter {f.name}: must not be negative (got {value})")
        positive = (
            "robot_length_mm", "sprocket_diameter_mm", "differential_ratio", "mass_kg",
            "module_stiffness_n_per_mm", "motor_resistance_ohm", "motor_inductance_h",
            "worm_ratio", "shaft_encoder_cpr", "supply_voltage_v", "input_speed_rpm",
            "motor_torque_constant_nm_per_a", "sprocket_encoder_cpr", "substeps_per_period",
            "transient_refinement", "transient_slip_change",
            "contact_length_mm", "traction_slip_scale", "slip_reference_speed_mm_s",
            "rolling_reference_speed_mm_s", "worm_friction_speed_rad_s",
            "odometer_wheel_diameter_mm", "odometer_encoder_cpr", "power_stage_timeout_s",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"parameter {name}: must be positive")
        if self.spring_preload_mm > self.spring_max_mm:
            raise ConfigError(
                f"parameter spring_preload_mm: {self.spring_preload_mm:g} mm is beyond the "
                f"linkage's maximum compression spring_max_mm = {self.spring_max_mm:g} mm")
        if self.input_speed_rpm > self.no_load_input_speed_rpm:
            raise ConfigError(
                f"parameter input_speed_rpm: {self.input_speed_rpm:g} rpm is beyond the "
                f"motor's no-load speed at the input shaft, "
                f"{self.no_load_input_speed_rpm:.4g} rpm (supply_voltage_v / "
                "motor_torque_constant_nm_per_a / worm_ratio)")
        return self

    @property
    def no_load_input_speed_rpm(self) -> float:
        """Input-shaft speed of the unloaded motor at the supply voltage."""
        motor_rad_s = self.supply_voltage_v / self.motor_torque_constant_nm_per_a
        return motor_rad_s / self.worm_ratio * 60.0 / (2.0 * math.pi)

    def with_overrides(self, overrides: dict[str, str]) -> RobotParams:
        """Apply ``name=value`` overrides (CLI ``--param``), checking names and types."""
        known = {f.name: f for f in fields(self)}
        changes: dict[str, Any] = {}
        for name, text in overrides.items():
            if name not in known:
                raise ConfigError(f"unknown parameter {name!r}")
            try:
                value = float(text)
            except ValueError:
                raise ConfigError(f"parameter {name}: {text!r} is not a number") from None
            if isinstance(getattr(self, name), int):
                if not value.is_integer():
                    raise ConfigError(f"parameter {name}: {text!r} is not an integer")
                changes[name] = int(value)
            else:
                changes[name] = value
        return dataclasses.replace(self, **changes).validate()


PAPER_ROBOT = RobotParams().validate()
