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
#: Highest friction coefficient of a track on a pipe wall (parameter and wall patches):
#: soft rubber on clean dry steel reaches about 1.2; 2 leaves room (docs/input-bounds.md).
MAX_FRICTION = 2.0
#: Largest encoder resolution, counts per revolution (a 20-bit optical encoder).
MAX_CPR = 1 << 20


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
            low, high = PARAM_RANGES[f.name]
            if not low <= value <= high:
                raise ConfigError(f"parameter {f.name}: {value:g} is outside its physical "
                                  f"range {low:.10g}..{high:.10g} (docs/input-bounds.md)")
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


#: The range every parameter must lie in (inclusive), from physics: what a tracked robot
#: for pipes of a few centimetres to two metres bore can be. The reasons, per parameter:
#: docs/input-bounds.md. Cross-checks between parameters (preload within the linkage's
#: travel, the input speed below the motor's no-load speed) and against the network
#: (sim_plant/fit.py) come on top.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "robot_length_mm": (50.0, 2000.0),
    "sprocket_diameter_mm": (10.0, 500.0),
    "differential_ratio": (1.0, 100.0),
    "spring_preload_mm": (0.0, 100.0),
    "spring_max_mm": (0.5, 100.0),
    "input_speed_rpm": (1.0, 1000.0),
    "mass_kg": (0.1, 100.0),
    "module_stiffness_n_per_mm": (1.0, 10_000.0),
    "end_stop_stiffness_n_per_mm": (10.0, 1.0e6),
    "contact_length_mm": (1.0, 2000.0),
    "wall_friction": (0.0, MAX_FRICTION),
    "traction_slip_scale": (1.0e-5, 1.0),
    "slip_reference_speed_mm_s": (0.01, 100.0),
    "rolling_resistance": (0.0, 0.5),
    "rolling_reference_speed_mm_s": (0.01, 100.0),
    "supply_voltage_v": (1.0, 100.0),
    "motor_resistance_ohm": (0.01, 1000.0),
    "motor_inductance_h": (1.0e-6, 1.0),
    "motor_torque_constant_nm_per_a": (1.0e-4, 10.0),
    "motor_inertia_kg_m2": (1.0e-9, 1.0e-2),
    "motor_viscous_nm_s": (0.0, 1.0e-2),
    "worm_ratio": (0.1, 1000.0),
    "worm_friction_nm": (0.0, 100.0),
    "worm_friction_speed_rad_s": (1.0e-6, 10.0),
    "input_shaft_inertia_kg_m2": (1.0e-8, 1.0),
    "output_inertia_kg_m2": (1.0e-8, 1.0),
    "output_viscous_nm_s": (0.0, 10.0),
    "shaft_encoder_cpr": (1, MAX_CPR),
    "sprocket_encoder_cpr": (1, MAX_CPR),
    "gyro_noise_rad_s": (0.0, 1.0),
    "gyro_bias_rad_s": (0.0, 1.0),
    "accel_noise_m_s2": (0.0, 10.0),
    "accel_bias_m_s2": (0.0, 10.0),
    "spring_sensor_noise_mm": (0.0, 10.0),
    "current_sensor_noise_a": (0.0, 10.0),
    "odometer_wheel_diameter_mm": (5.0, 500.0),
    "odometer_encoder_cpr": (1, MAX_CPR),
    "odometer_roll_deg": (0.0, 360.0),
    "odometer_scale_error": (0.0, 0.5),
    "odometer_slip": (0.0, 0.5),
    "odometer_slip_noise": (0.0, 0.5),
    "power_stage_timeout_s": (0.001, 10.0),
    "substeps_per_period": (1, 400),
    "transient_refinement": (1, 100),
    "transient_slip_change": (0.001, 100.0),
}


PAPER_ROBOT = RobotParams().validate()
