"""The fast plant's arithmetic against the model written out: the closed-form step against
``numpy.linalg.solve`` of the step's matrices, the geometry path against the geometry,
and the default (coarse, refined in transients) substeps against the old fixed 20."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_plant import PAPER_ROBOT, DriveInput, Plant, load_network
from sim_plant import drivetrain as drivetrain_module
from sim_plant import kernel as python_kernel
from sim_plant.drivetrain import DriveState, Drivetrain
from sim_plant.geometry import GeometryModel, GeometryPath, _row
from sim_plant.network import NETWORKS_DIR

DIFFS = ("three_output", "cascade", "locked")


def states(differential: str, rng: np.random.Generator) -> list[DriveState]:
    """Driving, braking, sliding back, tracks fighting each other."""
    d = Drivetrain(PAPER_ROBOT, differential)
    out = []
    for v, w_out, spread, current in ((0.05, 1.25, 0.0, 0.4), (0.0, 0.0, 0.0, 0.0),
                                      (-0.03, 0.2, 0.3, -0.5), (0.04, 1.0, 1.5, 2.0)):
        w = w_out + spread * rng.standard_normal(3)
        q = (PAPER_ROBOT.differential_ratio * w_out,) if d.locked else tuple(w.tolist())
        out.append(DriveState(current, q, v, 1500.0, 3.0, (1.0, 2.0, 3.0)))
    return out


@pytest.mark.parametrize("differential", DIFFS)
@pytest.mark.parametrize("h", [0.001, 0.005])
def test_closed_form_step_is_the_dense_solve(differential, h):
    d = Drivetrain(PAPER_ROBOT, differential)
    geometry = GeometryModel(PAPER_ROBOT, load_network("paper"), 30.0)
    rng = np.random.default_rng(5)
    for s_mm in (300.0, 600.0, 1800.0):  # vertical, entering the elbow, in the U-bend
        geo = geometry.at(s_mm)
        for state in states(differential, rng):
            for voltage in (0.0, 13.0, -24.0):
                start = dataclasses.replace(state, position_mm=s_mm)
                matrix, rhs = d.linear_system(start, voltage, geo, h)
                dx = np.linalg.solve(matrix, rhs)
                after = start.copy()
                d.step(after, voltage, geo, h)
                x0 = np.array((start.current_a, *start.q, start.body_speed_m_s))
                x1 = np.array((after.current_a, *after.q, after.body_speed_m_s))
                np.testing.assert_allclose(x1 - x0, dx, rtol=1e-9, atol=1e-12)
                w = d.shaft_speeds(np.array(after.q))
                assert after.position_mm == pytest.approx(s_mm + h * x1[-1] * 1000.0)
                assert after.shaft_angle_rad == pytest.approx(3.0 + h * w[0])
                assert after.sprocket_angle_rad == pytest.approx(
                    np.array((1.0, 2.0, 3.0)) + h * w[1:])


def test_dense_fallback_gives_the_same_step(monkeypatch):
    """The LU fallback (taken where an output's pivot is near zero) solves the same
    system: forced on every step, a traverse stretch ends where Sherman-Morrison does."""
    def run():
        plant = Plant(PAPER_ROBOT, load_network("paper"), 0.0, "three_output",
                      np.random.default_rng(0))
        for _ in range(60):
            plant.step(0.02, DriveInput(brake=False, duty=0.55))
        return plant.state
    fast = run()
    monkeypatch.setattr(drivetrain_module, "_PIVOT_FRACTION", 1e12)
    dense = run()
    assert dense.position_mm == pytest.approx(fast.position_mm, rel=1e-12)
    assert dense.q == pytest.approx(fast.q, rel=1e-9)


@pytest.mark.parametrize("name", ["paper", "paper-oil-patch", "s-bend-horizontal",
                                  "bends-45-out-of-plane"])
@pytest.mark.parametrize("orientation", [0.0, 30.0, 100.0])
def test_path_is_the_geometry(name, orientation):
    network = load_network(NETWORKS_DIR / f"{name}.toml")
    model = GeometryModel(PAPER_ROBOT, network, orientation)
    path = GeometryPath.along(model)
    fields = path.row(0.0)._fields
    for s_mm in np.linspace(-300.0, network.length_mm + 300.0, 3001):
        exact, interpolated = _row(model.at(float(s_mm))), path.row(float(s_mm))
        for field, a, b in zip(fields, exact, interpolated, strict=True):
            # linear but for gravity in bends: its error is g step^2 / 8
            tol = 2e-4 if field.startswith("normal") else \
                5e-5 if field.startswith("gravity") else 1e-5 if field.startswith(
                    "compression") else 1e-12
            assert b == pytest.approx(a, abs=tol), (field, s_mm)


def test_noise_is_drawn_as_one_draw_per_sensor():
    """SensorModel draws a reading's ten noise values at once: the same numbers, in the
    same order, as three, three, three and one draw."""
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    batch = a.standard_normal(10) * 0.5
    apart = np.concatenate([b.normal(0.0, 0.5, 3), b.normal(0.0, 0.5, 3),
                            b.normal(0.0, 0.5, 3), [b.normal(0.0, 0.5)]])
    assert batch.tolist() == apart.tolist()


def _sections(differential: str, params):
    """Section mean track and wall speeds (from the truth, over each section's steady
    part) of a plant-only traverse at the firmware's typical duty."""
    network = load_network("paper")
    plant = Plant(params, network, 30.0, differential, np.random.default_rng(1))
    drive = DriveInput(brake=False, duty=0.55)
    samples: list[tuple[float, ...]] = []
    while not plant.finished and len(samples) < 5000:
        plant.step(0.02, drive)
        t = plant.truth()
        samples.append((t.time_s, t.position_mm, *t.track_speed_mm_s, *t.slip))
    rows = np.array(samples)[:, 1:]
    after_start = np.array(samples)[:, 0] > 4.0  # the start-up transient left out
    out = []
    for seg in network.segments:
        inside = after_start & (rows[:, 0] > seg.s_start_mm + 100.0) \
            & (rows[:, 0] < seg.s_end_mm - 100.0)
        if inside.sum() > 10:
            out.append((rows[inside, 1:4].mean(axis=0), np.abs(rows[inside, 4:]).max(axis=0)))
    return len(samples), out


@pytest.mark.parametrize("differential", DIFFS)
def test_default_substeps_keep_the_old_fixed_step_figures(differential):
    """4 substeps per period (refined in hard transients) against the old fixed 20: the
    same traverse, steady track speeds within 0.002 %, the sections' largest slips within
    2e-4 (the locked drive's U-bend, where a track's slip climbs steeply at the window's
    end, differs most: 1.6e-4; the old step's own error there, against 100 substeps, is
    3e-5)."""
    fixed = dataclasses.replace(PAPER_ROBOT, substeps_per_period=20, transient_refinement=1)
    periods, new = _sections(differential, PAPER_ROBOT)
    periods_old, old = _sections(differential, fixed)
    assert abs(periods - periods_old) <= 1
    for (speed, slip), (speed_old, slip_old) in zip(new, old, strict=True):
        np.testing.assert_allclose(speed, speed_old, rtol=2e-5)
        np.testing.assert_allclose(slip, slip_old, atol=2e-4)


def test_hard_transient_steps_are_refined():
    plant = Plant(PAPER_ROBOT, load_network("paper"), 0.0, "three_output",
                  np.random.default_rng(0))
    plant.state.position_mm = 1700.0  # in the U-bend, past its ramp
    for _ in range(100):
        plant.step(0.02, DriveInput(brake=False, duty=0.45))
    before = plant.drivetrain.refined_steps
    for _ in range(50):
        plant.step(0.02, DriveInput(brake=False, duty=0.45))
    assert plant.drivetrain.refined_steps == before  # steady driving: coarse steps only
    plant.step(0.02, DriveInput(brake=False, duty=-0.95))
    assert plant.drivetrain.refined_steps > before


#: Drive state after :func:`_kicked_in_the_u_bend` (float.hex) and the refined steps, as
#: main's two kernels (before the fold into one, 88d7da8) left them: every state field,
#: bit for bit. A change of the integrator's arithmetic changes these; re-record them
#: once then, as the golden log, and say so.
KERNEL_BITS: dict[str, tuple[int, tuple[str, ...]]] = {
    "three_output": (601, (
        "0x1.c8838a616dc89p-5", "-0x1.25504c6b249d3p+3", "0x1.667562f28b4cep+3",
        "0x1.e439dd667df30p+0", "0x1.f7d8eaf65ad7cp-4", "0x1.22a003f354467p+11",
        "0x1.2bd949568aa86p+6", "0x1.60c96da9502b7p+0", "0x1.a3843fd6587cbp+3",
        "0x1.0005a8ddca47ap+3",
    )),
    "cascade": (601, (
        "0x1.6587074d093b8p-3", "0x1.980e1ce0dcc24p-2", "0x1.36871e630cc30p+1",
        "0x1.e35692b85cfa8p+0", "0x1.34bfbaf826c62p-4", "0x1.2802bc858517ep+11",
        "0x1.2c61494aba8f8p+6", "0x1.be07e29633af5p+1", "0x1.d1f709937e05fp+3",
        "0x1.103c561089ebap+3",
    )),
    "locked": (413, (
        "0x1.42cd766b9e345p-2", "0x1.9239a78be3f3cp+3", "0x1.9c5d3a5c32417p-5",
        "0x1.f3825eb0e58bep+10", "0x1.245f2ec3a2061p+6", "0x1.d3cb7e05d00b2p+2",
        "0x1.d3cb7e05d00b2p+2", "0x1.d3cb7e05d00b2p+2",
    )),
}


def _kicked_in_the_u_bend(differential: str) -> Plant:
    """300 periods from the U-bend at 30 deg, with a reverse kick (3 periods of -100 %)
    and a forward one (2 of +100 %): refined steps, tracks fighting, outputs spinning."""
    plant = Plant(PAPER_ROBOT, load_network("paper"), 30.0, differential,
                  np.random.default_rng(0))
    plant.state.position_mm = 1700.0
    for k in range(300):
        duty = -1.0 if 150 <= k < 153 else 1.0 if 250 <= k < 252 else 0.55
        plant.step(0.02, DriveInput(brake=False, duty=duty))
    return plant


@pytest.fixture(params=["python", "compiled"])
def kernel(request, monkeypatch):
    """Each kernel in turn: the Python one and its compiled twin (which the project's
    install builds: its absence is a failure, not a skip)."""
    module = drivetrain_module.load_kernel(request.param)
    monkeypatch.setattr(drivetrain_module, "KERNEL", module)
    return module


@pytest.mark.parametrize("differential", DIFFS)
def test_kernel_keeps_its_bits(differential, kernel):
    """The one kernel, Python or compiled, gives every differential the bits of its
    former own kernel."""
    plant = _kicked_in_the_u_bend(differential)
    st = plant.state
    values = (st.current_a, *st.q, st.body_speed_m_s, st.position_mm, st.shaft_angle_rad,
              *st.sprocket_angle_rad)
    refined, expected = KERNEL_BITS[differential]
    assert tuple(v.hex() for v in values) == expected
    assert plant.drivetrain.refined_steps == refined


@pytest.mark.parametrize("differential", DIFFS)
@pytest.mark.parametrize("orientation", [0.0, 100.0])
def test_compiled_kernel_is_the_python_kernel_bit_for_bit(differential, orientation,
                                                          monkeypatch):
    """Every period of a paper traverse with kicks (refined steps, the dense fallback
    forced for a stretch): the same state bits from both kernels."""
    def trace(name: str) -> list[str]:
        monkeypatch.setattr(drivetrain_module, "KERNEL", drivetrain_module.load_kernel(name))
        plant = Plant(PAPER_ROBOT, load_network("paper"), orientation, differential,
                      np.random.default_rng(0))
        out = []
        for k in range(3000):
            if plant.finished:
                break
            if k in (900, 1000):  # a stretch with the LU fallback on every step
                consts = plant.drivetrain._consts
                pivot = 1e12 if k == 900 else drivetrain_module._PIVOT_FRACTION \
                    * PAPER_ROBOT.output_inertia_kg_m2
                plant.drivetrain._consts = (*consts[:14], pivot, consts[15])
            duty = -1.0 if k % 400 == 399 else 0.55
            plant.step(0.02, DriveInput(brake=False, duty=duty))
            st = plant.state
            out.append(" ".join(v.hex() for v in (
                st.current_a, *st.q, st.body_speed_m_s, st.position_mm, st.shaft_angle_rad,
                *st.sprocket_angle_rad)) + f" {plant.drivetrain.refined_steps}")
        return out
    python, compiled = trace("python"), trace("compiled")
    assert len(python) > 2000
    assert python == compiled


def test_a_stale_or_missing_compiled_kernel_is_not_used(monkeypatch, caplog):
    from inpipe.errors import ConfigError

    compiled = drivetrain_module.load_kernel("compiled")
    assert compiled.__name__ == drivetrain_module.COMPILED_KERNEL
    # built with kernel.pxd's C types: the track force is a C function, not in the module
    assert hasattr(python_kernel, "track") and not hasattr(compiled, "track")
    assert drivetrain_module.load_kernel("python") is python_kernel
    monkeypatch.setattr(drivetrain_module, "kernel_sources_sha256", lambda: "0" * 64)
    assert drivetrain_module.load_kernel("auto") is python_kernel
    assert "built from other sources" in caplog.text
    with pytest.raises(ConfigError, match="rebuild it"):
        drivetrain_module.load_kernel("compiled")
    monkeypatch.setattr(drivetrain_module, "COMPILED_KERNEL", "sim_plant._no_such_kernel")
    caplog.clear()
    assert drivetrain_module.load_kernel("auto") is python_kernel
    # installed without a C compiler: one line says the Python kernel runs
    assert [r.getMessage() for r in caplog.records] == [
        "sim_plant._no_such_kernel is not built (installed without a C compiler or Cython): "
        "the plant runs the Python kernel (slower: docs/physics-speed.md)"]
    with pytest.raises(ConfigError, match="not built"):
        drivetrain_module.load_kernel("compiled")
    with pytest.raises(ConfigError, match="choose from auto, python, compiled"):
        drivetrain_module.load_kernel("fast")


def test_a_bad_kernel_choice_is_the_commands_one_line_error(monkeypatch, capsys):
    from hil.cli import main

    monkeypatch.setattr(drivetrain_module, "KERNEL", None)  # chosen again by the run
    monkeypatch.setenv("INPIPE_KERNEL", "fast")
    assert main(["run", "-q", "--network", "tests/data/short.toml"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "INPIPE_KERNEL='fast': choose from" in err[0]
