"""The plant's FMU (``inpipe export-fmu``) checked by FMPy, an FMI master written by others:
its model description, a recorded lockstep run reproduced through ``simulate_fmu``, the
paper's bend speeds against Kim's formula under a PI speed loop in FMPy's master API, step
rejection, state and reset, determinism (docs/fmu.md)."""

from __future__ import annotations

import importlib.util
import math
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from types import ModuleType
from typing import Any

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from dbc import load_codec
from hil.analysis.logfiles import read_frames
from hil.plant_setup import build_plant
from sim_plant import PAPER_ROBOT, DriveInput, RobotParams, load_network
from sim_plant.geometry import kim_track_speeds
from tests.helpers import DATA, ROOT, SHORT, cli, one_line_error

GOLDEN = DATA / "golden-short-seed1.log"
PERIOD_S = 0.02
#: The README's paper table: every steady bend within 0.04 % of Kim's speeds (worst track).
KIM_APE_PERCENT = 0.04
#: Physical values of the recorded run: FMU against the in-process plant.
RELATIVE = 1e-9


def _export(folder: Path, *argv: str) -> Path:
    folder.mkdir(exist_ok=True)
    out = folder / "plant.fmu"
    assert cli(["export-fmu", *argv, "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def short_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _export(tmp_path_factory.mktemp("fmu-short"), "--network", str(SHORT))


@pytest.fixture(scope="module")
def paper_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _export(tmp_path_factory.mktemp("fmu-paper"))


# -- the model description -----------------------------------------------------------
def test_fmpy_validates_the_model_description(short_fmu, capsys):
    assert validate_fmu(str(short_fmu)) == []
    fmpy.dump(str(short_fmu))
    assert "Co-Simulation" in capsys.readouterr().out
    md = fmpy.read_model_description(str(short_fmu), validate_model_structure=True)
    assert md.fmiVersion == "2.0"
    assert md.defaultExperiment.stepSize == str(PERIOD_S)
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, v.name
    by = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "input"] == ["duty", "brake"]
    assert (by["duty"].min, by["duty"].max) == ("-1", "1")
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    assert {"shaft.count", "shaft.speed", "motor.current", "odometer.count",
            "truth.position", "truth.speed", "truth.segment"} <= outputs
    for t in "ABC":
        assert {f"track.{t}.count", f"track.{t}.speed", f"spring.{t}.compression",
                f"truth.slip.{t}"} <= outputs
    for axis in "xyz":
        assert {f"imu.gyro.{axis}", f"imu.accel.{axis}"} <= outputs
    assert (by["mass_kg"].unit, by["spring_preload_mm"].unit, by["input_speed_rpm"].unit,
            by["motor_torque_constant_nm_per_a"].unit) == ("kg", "mm", "rpm", "N.m/A")
    for f in fields(RobotParams):  # every robot parameter, at its start value
        var = by[f.name]
        assert (var.causality, var.variability) == ("parameter", "fixed")
        assert var.type == ("Integer" if f.type == "int" else "Real")
        assert float(var.start) == getattr(PAPER_ROBOT, f.name)
    with zipfile.ZipFile(short_fmu) as z:  # the network travels inside the FMU
        assert z.read("resources/network.toml") == SHORT.read_bytes()


def test_export_takes_the_scenario_options(tmp_path):
    fmu = _export(tmp_path, "--network", str(DATA / "tiny.toml"), "--param", "mass_kg=6",
                  "--orientation", "30", "--differential", "cascade", "--seed", "7")
    by = {v.name: v for v in fmpy.read_model_description(str(fmu)).modelVariables}
    assert (by["mass_kg"].start, by["orientation_deg"].start, by["differential"].start,
            by["seed"].start) == ("6", "30", "cascade", "7")
    # a network's [robot] table is in the start values, as a run applies it
    weak = _export(tmp_path / "weak", "--network", "paper-weak-preload")
    by = {v.name: v for v in fmpy.read_model_description(str(weak)).modelVariables}
    assert float(by["spring_preload_mm"].start) == 0.68


def test_bad_export_is_one_line_and_keeps_the_old_file(tmp_path, capsys):
    old = tmp_path / "old.fmu"
    old.write_bytes(b"keep me")
    for argv, said in ((["--param", "nope=1"], "unknown parameter"),
                       (["--network", str(tmp_path / "none.toml")], "none.toml"),
                       (["--orientation", "nan"], "angle")):
        err = one_line_error(capsys, ["export-fmu", *argv, "-o", str(old)],
                             2 if argv[0] == "--orientation" else 1)
        assert said in err
        assert old.read_bytes() == b"keep me"
    assert "ends in .fmu" in one_line_error(capsys, ["export-fmu", "-o",
                                                     str(tmp_path / "x.zip")])
    assert "does not exist" in one_line_error(capsys, ["export-fmu", "-o",
                                                       str(tmp_path / "no" / "x.fmu")])


def test_export_without_pythonfmu_says_what_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pythonfmu", None)  # as if not installed
    err = one_line_error(capsys, ["export-fmu", "-o", str(tmp_path / "x.fmu")])
    assert "pip install 'inpipe[fmu]'" in err
    assert not (tmp_path / "x.fmu").exists()


def test_the_slave_imports_no_can():
    probe = ("import sys, hil.fmu.inpipe_plant, hil.fmu.export; "
             "print(sorted(m for m in ('can', 'cantools', 'dbc') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         cwd=ROOT, timeout=120, check=True)
    assert out.stdout.strip() == "[]"


# -- a recorded lockstep run, reproduced ---------------------------------------------
def _recorded_run() -> tuple[list[DriveInput], dict[str, list[Mapping[str, Any]]]]:
    """The motor commands of the golden log's run, one a cycle, and its plant frames."""
    codec = load_codec()
    drive_mode = {v: k for k, v in codec.choices("FW_MotorCommand", "Mode").items()}["DRIVE"]
    drives: list[DriveInput] = []
    frames: dict[str, list[Mapping[str, Any]]] = {
        n: [] for n in ("PLANT_MotorEncoder", "PLANT_TrackEncoders", "PLANT_Odometer",
                        "PLANT_ImuGyro", "PLANT_ImuAccel", "SIM_TruthBody", "SIM_TruthSlip")}
    for msg in read_frames(GOLDEN):
        d = codec.decode(msg)
        if d.name == "FW_MotorCommand":  # as the plant node takes it
            drives.append(DriveInput(brake=int(d.signals["Mode"]) != drive_mode,
                                     duty=float(d.signals["Duty"]) / 100.0))
        elif d.name in frames:
            frames[d.name].append(d.signals)
    return drives, frames


def _in_process(drives: list[DriveInput], steps: int) -> dict[str, list[float]]:
    """The seed-1 short-network plant driven in this process, read as the FMU reads it."""
    plant = build_plant(load_network(SHORT), PAPER_ROBOT, 0.0, "three_output", 1)
    out: dict[str, list[float]] = {}
    for k in range(steps + 1):
        r, t = plant.sense(), plant.truth()
        values = {"shaft.count": r.shaft_count, "shaft.speed": t.shaft_speed_rpm,
                  "motor.current": r.motor_current_a, "odometer.count": plant.odometer_count(),
                  "truth.position": t.position_mm, "truth.speed": t.speed_mm_s,
                  "truth.segment": t.segment, "truth.current": t.current_a}
        for i, name in enumerate("ABC"):
            values |= {f"track.{name}.count": r.sprocket_counts[i],
                       f"track.{name}.speed": t.track_speed_mm_s[i],
                       f"spring.{name}.compression": r.compression_mm[i],
                       f"truth.slip.{name}": t.slip[i]}
        for i, axis in enumerate("xyz"):
            values |= {f"imu.gyro.{axis}": r.gyro_rad_s[i],
                       f"imu.accel.{axis}": r.accel_m_s2[i]}
        for name, value in values.items():
            out.setdefault(name, []).append(value)
        if k < steps:
            plant.step(PERIOD_S, drives[k])
    return out


def test_simulate_fmu_reproduces_a_recorded_lockstep_run(short_fmu):
    drives, frames = _recorded_run()
    steps = len(frames["PLANT_MotorEncoder"]) - 1  # the frames of cycles 0..steps
    assert steps > 500 and len(drives) >= steps
    signal = np.array([(k * PERIOD_S, d.duty, d.brake) for k, d in enumerate(drives)],
                      dtype=[("time", np.float64), ("duty", np.float64), ("brake", np.bool_)])
    expected = _in_process(drives, steps)
    result = fmpy.simulate_fmu(str(short_fmu), stop_time=steps * PERIOD_S,
                               output_interval=PERIOD_S, input=signal,
                               output=list(expected))
    assert len(result) == steps + 1
    # the encoder counts exactly as the run sent them (the frames carry them modulo 2^16)
    for name, frame, signal_name in (
            ("shaft.count", "PLANT_MotorEncoder", "ShaftCount"),
            ("track.A.count", "PLANT_TrackEncoders", "CountA"),
            ("track.B.count", "PLANT_TrackEncoders", "CountB"),
            ("track.C.count", "PLANT_TrackEncoders", "CountC"),
            ("odometer.count", "PLANT_Odometer", "OdometerCount")):
        sent = np.array([f[signal_name] for f in frames[frame]])
        np.testing.assert_array_equal(result[name] % 65536, sent, err_msg=name)
    truth = frames["SIM_TruthBody"]
    np.testing.assert_array_equal(result["truth.segment"], [f["Segment"] for f in truth])
    # the physical values as the frames carry them: within half the signal's resolution
    db = load_codec().db
    for name, frame, signal_name in (
            ("motor.current", "PLANT_MotorEncoder", "MotorCurrent"),
            *((f"imu.gyro.{a}", "PLANT_ImuGyro", f"Gyro{a.upper()}") for a in "xyz"),
            *((f"imu.accel.{a}", "PLANT_ImuAccel", f"Accel{a.upper()}") for a in "xyz"),
            ("truth.position", "SIM_TruthBody", "Position"),
            ("truth.speed", "SIM_TruthBody", "Speed"),
            *((f"truth.slip.{t}", "SIM_TruthSlip", f"Slip{t}") for t in "ABC")):
        sig = db.get_message_by_name(frame).get_signal_by_name(signal_name)
        sent = np.array([f[signal_name] for f in frames[frame]], dtype=float)
        np.testing.assert_allclose(np.clip(result[name], sig.minimum, sig.maximum), sent,
                                   rtol=0, atol=sig.scale / 2 + 1e-12, err_msg=name)
    assert result["truth.position"][-1] > 700.0  # the robot went through the bend
    # every output as the plant gives it in this process: counts exactly, the rest 1e-9
    for name, values in expected.items():
        if isinstance(values[0], int):
            np.testing.assert_array_equal(result[name], values, err_msg=name)
        else:
            np.testing.assert_allclose(result[name], values, rtol=RELATIVE, atol=1e-300,
                                       err_msg=name)


# -- Kim's bend speeds, the speed held by a PI loop in FMPy's master -----------------
def _speed_loop_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("fmu_speed_loop",
                                                  ROOT / "scripts" / "fmu_speed_loop.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("mu", [0.0, 30.0, 60.0])
def test_paper_bends_match_kim_with_the_input_speed_held(paper_fmu, mu):
    script = _speed_loop_script()
    series = script.speed_loop(paper_fmu, orientation_deg=mu)
    assert series["truth.position"][-1] >= load_network("paper").length_mm - 100.0 - 1e-6
    network, p = load_network("paper"), PAPER_ROBOT
    rows = {network.segments[r.segment].name: r for r in script.steady_track_speeds(
        series, p.robot_length_mm, p.sprocket_mm_per_count)}
    for name in ("elbow", "u-bend"):
        seg = network.segments[[s.name for s in network.segments].index(name)]
        theory = np.array(kim_track_speeds(p.nominal_track_speed_mm_s,
                                           network.pipe_inner_radius_mm, seg.radius_mm,
                                           mu - seg.plane_deg))
        measured = np.array(rows[name].track_speed_mm_s)
        assert rows[name].window_s[1] - rows[name].window_s[0] > 5.0
        ape = np.abs(measured - theory) / theory * 100.0
        assert ape.max() <= KIM_APE_PERCENT, (name, measured, theory)
        assert np.ptp(theory) > 20.0  # a bend: the tracks differ


# -- doStep, state, reset, determinism -------------------------------------------------
class Slave:
    """One FMU instance through FMPy's FMI 2.0 API, by variable name."""

    def __init__(self, fmu: Path, folder: Path, **start: float | int) -> None:
        self.md = fmpy.read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables
                        if v.causality == "output" and v.type == "Real"]
        self.folder = fmpy.extract(str(fmu), str(folder))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.folder,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName="plant")
        self.fmu.instantiate()
        self.start(**start)

    def start(self, **start: float | int) -> None:
        for name, value in start.items():
            if isinstance(value, int):
                self.fmu.setInteger([self.vr[name]], [value])
            else:
                self.fmu.setReal([self.vr[name]], [value])
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.time = 0.0

    def drive(self, duty: float, brake: bool = False) -> None:
        self.fmu.setReal([self.vr["duty"]], [duty])
        self.fmu.setBoolean([self.vr["brake"]], [brake])

    def step(self, dt: float = PERIOD_S, at: float | None = None) -> None:
        self.fmu.doStep(currentCommunicationPoint=self.time if at is None else at,
                        communicationStepSize=dt)
        self.time += dt

    def read(self) -> list[float]:
        return [*self.fmu.getReal([self.vr[n] for n in self.outputs]),
                *self.fmu.getInteger([self.vr["shaft.count"], self.vr["odometer.count"]])]

    def run(self, steps: int, duty: float = 0.6) -> list[list[float]]:
        out = []
        for _ in range(steps):
            self.drive(duty)
            self.step()
            out.append(self.read())
        return out

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.folder, ignore_errors=True)


@pytest.fixture
def slaves(short_fmu, tmp_path):
    opened: list[Slave] = []

    def make(**start: float | int) -> Slave:
        slave = Slave(short_fmu, tmp_path / f"s{len(opened)}", **start)
        opened.append(slave)
        return slave

    yield make
    for slave in opened:
        slave.close()


def _refused(slave: Slave, **step: float) -> None:
    with pytest.raises(FMICallException) as err:
        slave.step(**step)
    assert "discard" in str(err.value)


def test_steps_it_cannot_take_are_refused_and_change_nothing(slaves):
    a, b = slaves(), slaves()
    a.run(10)
    b.run(10)
    a.drive(0.6)
    _refused(a, dt=0.007)  # not a whole number of 5 ms substeps
    _refused(a, dt=PERIOD_S, at=0.5)  # not at the slave's time
    a.drive(math.nan)
    _refused(a)
    a.drive(0.6)
    a.step()
    b.drive(0.6)
    b.step()
    assert a.read() == b.read()


def test_no_step_once_the_robot_has_backed_out_of_the_network(slaves):
    slave = slaves()
    position = slave.outputs.index("truth.position")
    with pytest.raises(FMICallException, match="discard"):
        for _ in range(500):
            slave.run(1, duty=-1.0)
    assert -5.0 < slave.read()[position] < 0.0  # refused at the first step past the entry


def test_smaller_steps_are_substeps_of_the_period(slaves):
    whole, quarters = slaves(), slaves()
    whole.run(25)
    for _ in range(25 * 4):
        quarters.drive(0.6)
        quarters.step(PERIOD_S / 4)
    position = whole.outputs.index("truth.position")
    # the same physics on the same substeps; only the once-a-step noise draws differ
    assert whole.read()[position] == pytest.approx(quarters.read()[position], rel=1e-6)
    assert whole.read()[position] > 100.0 + 20.0  # it moved


def test_state_and_reset_give_the_same_numbers_again(slaves):
    slave = slaves()
    first = slave.run(30)
    state = slave.fmu.getFMUstate()
    after = slave.run(20)
    slave.fmu.setFMUstate(state)
    slave.time = 30 * PERIOD_S
    assert slave.run(20) == after
    slave.fmu.setFMUstate(state)  # a state can be set again
    slave.time = 30 * PERIOD_S
    assert slave.run(20) == after
    slave.fmu.freeFMUstate(state)
    slave.fmu.reset()
    slave.start()
    assert slave.run(30) == first


def test_the_seed_parameter_decides_the_noise(slaves):
    one = slaves().run(20)
    assert slaves().run(20) == one
    assert slaves(seed=2).run(20) != one


def test_bad_parameters_fail_initialisation_and_fixed_ones_stay_fixed(slaves, short_fmu,
                                                                      tmp_path):
    slave, same = slaves(), slaves()
    slave.fmu.setReal([slave.vr["mass_kg"]], [6.0])  # fixed once initialised: ignored
    assert slave.fmu.getReal([slave.vr["mass_kg"]]) == [PAPER_ROBOT.mass_kg]
    assert slave.run(20) == same.run(20)
    for name, value in (("differential", "bogus"), ("mass_kg", -1.0)):
        messages: list[bytes] = []
        result = fmpy.simulate_fmu(str(short_fmu), stop_time=1.0, start_values={name: value},
                                   debug_logging=True,
                                   logger=lambda *args, into=messages: into.append(args[-1]))
        # initialisation logs fmi2Error (pythonfmu cannot return it), the steps are refused
        assert list(result["time"]) == [0.0, 0.0]
        said = b"".join(messages)
        assert b"did not start" in said and str(value).removesuffix(".0").encode() in said, \
            messages
