"""inpipe's plant as an FMI 2.0 co-simulation slave (pythonfmu).

``inpipe export-fmu`` copies this module into the FMU as its slave module; the importing
tool's Python then imports it from the FMU's ``resources/`` folder, and it imports the
plant (``sim_plant``, ``hil.plant_setup``) from the inpipe installed there. The exported
set-up (network, parameters, orientation, differential, seed, control period) comes from
the FMU's resources (:mod:`hil.fmu.config`).

Per communication step of ``n`` substeps (the substep is the control period over
``substeps_per_period``: a 20 ms step is the lockstep's period, 5 ms steps are allowed),
the slave integrates the plant with the duty and brake inputs held, then reads its
sensors once: the same calls, in the same order, as the lockstep's plant node, so the same
input sequence gives the same numbers. Steps it cannot take (not a whole number of
substeps, not at the slave's time, a non-finite duty, past the network's end or with
the robot's centre backed out of its entry) are refused: ``doStep`` returns fmi2Discard
and nothing changes.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path
from typing import Any
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import (
    Boolean,
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
    String,
)
from pythonfmu.enums import Fmi2Status

from hil.fmu.config import NETWORK_NAME, FmuConfig
from hil.fmu.variables import OUTPUTS, UNITS, Sample, param_descriptions, param_unit
from hil.plant_setup import build_plant
from inpipe.errors import InpipeError
from sim_plant import DIFFERENTIALS, DriveInput, Plant, RobotParams, load_network

#: A communication step within this fraction of a substep of a whole number of them is
#: that number (masters add step sizes in floating point).
STEP_TOLERANCE = 1e-9


class _Real(Real):  # type: ignore[misc]
    """pythonfmu's Real with FMI 2.0's ``unit``, ``min`` and ``max``."""

    def __init__(self, name: str, unit: str, *, low: float | None = None,
                 high: float | None = None, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.unit = unit
        self.bounds = {"min": low, "max": high}

    def to_xml(self) -> Element:
        node: Element = super().to_xml()
        real = node.find("Real")
        assert real is not None  # pythonfmu's Real.to_xml always writes it
        real.set("unit", self.unit)
        for key, value in self.bounds.items():
            if value is not None:
                real.set(key, f"{value:.16g}")
        return node


class InpipePlant(Fmi2Slave):  # type: ignore[misc]
    """The robot in its pipe network: duty and brake in; encoders, current, IMU, springs,
    odometer and (for evaluation) the truth out."""

    author = "inpipe"
    description = ("In-pipe robot plant (motor, worm gear, passive differential, three "
                   "tracks, springs, pipe network) of inpipe's sim_plant")

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.config = FmuConfig.read(Path(self.resources))
        self.network = load_network(Path(self.resources) / NETWORK_NAME)
        self.duty = 0.0
        self.brake = True
        self.values: dict[str, Any] = dataclasses.asdict(self.config.params)
        self.values.update(orientation_deg=self.config.orientation_deg,
                           differential=self.config.differential, seed=self.config.seed,
                           control_period_s=self.config.control_period_s)
        self.plant: Plant | None = None
        self.sample: Sample | None = None
        self.start_time = 0.0
        #: Substeps integrated since initialisation (the slave's clock).
        self.substeps_done = 0
        #: Why there is no plant to step (until initialisation builds it).
        self.not_started = "not initialised"
        self.default_experiment = DefaultExperiment(start_time=0.0,
                                                    step_size=self.config.control_period_s)
        self._register_inputs()
        self._register_parameters()
        for out in OUTPUTS:
            self._register_output(out.name, out.kind, out.unit, out.description, out.value)

    # -- variables -----------------------------------------------------------------------
    def _register_inputs(self) -> None:
        self.register_variable(_Real(
            "duty", "1", low=-1.0, high=1.0, causality=Fmi2Causality.input,
            variability=Fmi2Variability.discrete,
            description="power-stage duty in [-1, 1] (the supply voltage times duty is "
                        "applied to the motor), held over the step; ignored while brake",
            getter=lambda: self.duty, setter=self._set_duty))
        self.register_variable(Boolean(
            "brake", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete,
            description="true: the power stage shorts the windings (the worm self-locks); "
                        "false: it drives at duty",
            getter=lambda: self.brake, setter=self._set_brake))

    def _set_duty(self, value: float) -> None:
        self.duty = float(value)

    def _set_brake(self, value: bool) -> None:
        self.brake = bool(value)

    def _register_parameters(self) -> None:
        described = param_descriptions()
        for name, start in dataclasses.asdict(self.config.params).items():
            common = dict(causality=Fmi2Causality.parameter,
                          variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                          description=described[name], getter=self._getter(name),
                          setter=self._setter(name))
            var = Integer(name, **common) if isinstance(start, int) else \
                _Real(name, param_unit(name), **common)
            self.register_variable(var)
        fixed = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                     initial=Fmi2Initial.exact)
        self.register_variable(_Real(
            "orientation_deg", "deg", description="roll orientation mu of track A from the "
            "bends' inner side", getter=self._getter("orientation_deg"),
            setter=self._setter("orientation_deg"), **fixed))
        self.register_variable(String(
            "differential", description="drive train: " + ", ".join(DIFFERENTIALS) +
            " (three_output: the paper's)", getter=self._getter("differential"),
            setter=self._setter("differential"), **fixed))
        self.register_variable(Integer(
            "seed", description="seed of the sensor noise (numpy default_rng); the same "
            "seed and inputs give the same outputs", getter=self._getter("seed"),
            setter=self._setter("seed"), **fixed))
        self.register_variable(_Real(
            "control_period_s", "s", low=0.0, description="the control period (the DBC's "
            "FW_MotorCommand cycle); communication steps are whole numbers of its "
            "substeps_per_period substeps", getter=self._getter("control_period_s"),
            setter=self._setter("control_period_s"), **fixed))

    def _getter(self, name: str) -> Any:
        return lambda: self.values[name]

    def _setter(self, name: str) -> Any:
        def set_value(value: Any) -> None:
            # pythonfmu turns an exception into fmi2Fatal and drops the instance: a
            # master's mistake is logged and ignored instead
            if self.plant is not None:
                self.log(f"parameter {name} is fixed once initialised: {value!r} ignored",
                         Fmi2Status.warning)
                return
            self.values[name] = value
        return set_value

    def _register_output(self, name: str, kind: str, unit: str | None, description: str,
                         value: Any) -> None:
        def get() -> Any:
            return 0 if self.sample is None else value(self.sample)
        common = dict(causality=Fmi2Causality.output, description=description, getter=get)
        if kind == "Real":
            assert unit is not None
            self.register_variable(_Real(name, unit, variability=Fmi2Variability.continuous,
                                         **common))
        elif kind == "Integer":
            self.register_variable(Integer(name, variability=Fmi2Variability.discrete,
                                           **common))
        else:
            self.register_variable(Boolean(name, variability=Fmi2Variability.discrete,
                                           **common))

    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """pythonfmu's model description with the units the variables use and the
        outputs as initial unknowns (computed in initialisation, from the parameters)."""
        root: Element = super().to_xml(model_options or {})
        structure = root.find("ModelStructure")
        assert structure is not None  # pythonfmu always writes it
        initial = SubElement(structure, "InitialUnknowns")
        for index, var in enumerate(self.vars.values(), start=1):
            if var.causality == Fmi2Causality.output:
                SubElement(initial, "Unknown", index=str(index))
        used = sorted({v.unit for v in self.vars.values() if isinstance(v, _Real)})
        units = Element("UnitDefinitions")
        for name in used:
            exponents, factor = UNITS[name]
            unit = SubElement(units, "Unit", name=name)
            base = {k: str(e) for k, e in exponents.items()}
            if factor != 1.0:
                base["factor"] = f"{factor:.16g}"
            SubElement(unit, "BaseUnit", base)
        cosim = root.find("CoSimulation")
        assert cosim is not None  # pythonfmu always writes it
        root.insert(list(root).index(cosim) + 1, units)
        return root

    # -- the FMI calls ---------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self.start_time = start_time

    def exit_initialization_mode(self) -> None:
        """Build the plant from the parameters. A set-up it refuses is logged (fmi2Error)
        and every step then refused with the reason: raising here would be fmi2Fatal, and
        pythonfmu 0.7 releases the slave's Python objects twice after that (once when the
        exception passes, again in fmi2FreeInstance), corrupting the importer's heap."""
        v = self.values
        try:
            params = RobotParams(**{f.name: v[f.name]
                                    for f in dataclasses.fields(RobotParams)}).validate()
            self.plant = build_plant(self.network, params, float(v["orientation_deg"]),
                                     str(v["differential"]), int(v["seed"]))
        except InpipeError as err:
            self.not_started = f"the plant did not start: {err}"
            self.log(self.not_started, Fmi2Status.error)
            return
        self.sample = self._sense(self.plant)

    @staticmethod
    def _sense(plant: Plant) -> Sample:
        return Sample(plant.sense(), plant.truth(), plant.odometer_count(), plant.finished)

    def _refuse(self, why: str) -> bool:
        self.log(f"doStep refused: {why}", Fmi2Status.discard)
        return False

    def do_step(self, current_time: float, step_size: float) -> bool:
        plant = self.plant
        if plant is None:
            return self._refuse(self.not_started)
        period = float(self.values["control_period_s"])
        n_period = plant.params.substeps_per_period
        substep = period / n_period
        n = round(step_size / substep)
        if n < 1 or abs(step_size - n * substep) > STEP_TOLERANCE * substep:
            return self._refuse(f"a step of {step_size:.9g} s is not a whole number of "
                                f"{substep:.9g} s substeps")
        now = self.start_time + self.substeps_done * substep
        if abs(current_time - now) > STEP_TOLERANCE * substep + 1e-12 * abs(now):
            return self._refuse(f"the step starts at {current_time:.9g} s, the plant is at "
                                f"{now:.9g} s")
        if not math.isfinite(self.duty):
            return self._refuse(f"duty {self.duty} is not a finite number")
        if plant.finished:
            return self._refuse("the robot has reached the network's end")
        if plant.state.position_mm < 0.0:
            return self._refuse("the robot has backed out of the network's entry")
        # a whole control period is the lockstep's step exactly (the same dt, bit for bit)
        dt = period if n == n_period else n * substep
        plant.step(dt, DriveInput(brake=self.brake, duty=self.duty), substeps=n)
        self.substeps_done += n
        self.sample = self._sense(plant)
        return True

    # -- state (fmi2GetFMUstate / fmi2SetFMUstate) -------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        return copy.deepcopy({"plant": self.plant, "sample": self.sample, "duty": self.duty,
                              "brake": self.brake, "values": self.values,
                              "start_time": self.start_time,
                              "substeps_done": self.substeps_done})

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)  # the master may set the same state again
        self.plant, self.sample = state["plant"], state["sample"]
        self.duty, self.brake = state["duty"], state["brake"]
        self.values, self.start_time = state["values"], state["start_time"]
        self.substeps_done = state["substeps_done"]
