"""Fixtures: the codec, the short network, the fault injector's buses, and the runs that
several test modules assert different things about (each run once per session; the
longest in a background process, tests/background.py)."""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, settings

import hil.buses
from dbc import Codec, load_codec
from firmware_model.config import FirmwareConfig
from hil.analysis.reports import CampaignRow
from hil.buses import fresh_virtual_channel
from hil.faults.injector import FaultInjector, FaultyBus
from hil.faults.plan import VALUE_PLANS, FaultPlan
from hil.runners.lockstep import run_lockstep
from hil.scenario import RunResult, Scenario
from tests import background
from tests.helpers import DATA, ROOT, SHORT, cli
from tests.multicast import multicast_unavailable

# Every JSON the suite's commands write (in this process and in the ones it starts) is
# checked against its schema before it is written (hil.analysis.schema.check).
os.environ["INPIPE_CHECK_SCHEMAS"] = "1"

# tests/test_estimator*.py and tests/test_map_match.py still import these from here.
__all__ = ["DATA", "ROOT"]

# The fuzz job: ``pytest -m fuzz --hypothesis-profile=fuzz`` (7 receive paths x 10,000).
settings.register_profile("fuzz", max_examples=10_000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow,
                                                 HealthCheck.function_scoped_fixture])
settings.register_profile("default", max_examples=60, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture])
settings.load_profile("default")


@pytest.fixture(scope="session")
def codec() -> Codec:
    return load_codec()


@pytest.fixture(scope="session")
def short_network() -> Path:
    return SHORT


@pytest.fixture
def multicast() -> None:
    """Skip, with the reason, where the nodes cannot run as processes on udp_multicast
    in a private network namespace (tests/multicast.py)."""
    reason = multicast_unavailable()
    if reason is not None:
        pytest.skip(reason)


# -- fault injection ---------------------------------------------------------------------
@pytest.fixture
def make_injector(codec: Codec) -> Callable[..., FaultInjector]:
    """``make_injector(plan, seed=0, clock=None)``: an injector with a seeded RNG."""
    def make(plan: FaultPlan, seed: int = 0,
             clock: Callable[[], float] | None = None) -> FaultInjector:
        return FaultInjector(plan, np.random.default_rng(seed), codec, clock)
    return make


@pytest.fixture
def faulty_pair(make_injector: Callable[..., FaultInjector]
                ) -> Iterator[Callable[..., tuple[FaultyBus, can.BusABC, FaultInjector]]]:
    """``faulty_pair(plan, seed=0)``: (faulty sender, plain receiver, injector) on a fresh
    virtual channel; shut down after the test."""
    opened: list[can.BusABC] = []

    def make(plan: FaultPlan, seed: int = 0, clock: Callable[[], float] | None = None
             ) -> tuple[FaultyBus, can.BusABC, FaultInjector]:
        channel = fresh_virtual_channel()
        injector = make_injector(plan, seed, clock)
        tx = FaultyBus(can.Bus(interface="virtual", channel=channel,
                               preserve_timestamps=True), injector)
        rx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        opened.extend([tx, rx])
        return tx, rx, injector

    yield make
    for bus in opened:
        bus.shutdown()


# -- shared runs -------------------------------------------------------------------------
class RunAndLog(NamedTuple):
    result: RunResult
    log: Path


@pytest.fixture(scope="session")
def short_run(tmp_path_factory: pytest.TempPathFactory) -> RunAndLog:
    """The short network in lockstep, seed 1 (the golden log's run), with its candump
    log."""
    log = tmp_path_factory.mktemp("short-seed1") / "run.log"
    return RunAndLog(run_lockstep(Scenario(network=SHORT, seed=1), log_path=log,
                                  keep_series=True), log)


class CliRun(NamedTuple):
    status: int
    out: str
    err: str
    folder: Path
    #: The bit rate of every bus the run opened.
    bitrates: list[Any]


def _cli_run(folder: Path, argv: list[str]) -> CliRun:
    """``inpipe ARGV`` in process with umask 022, its output captured and the bit rate of
    every bus it opens recorded."""
    seen: list[Any] = []
    real_open_bus = hil.buses.open_bus

    def recording_open_bus(interface: Any, channel: Any, bitrate: Any = None,
                           **kwargs: Any) -> can.BusABC:
        seen.append(bitrate)
        return real_open_bus(interface, channel, bitrate, **kwargs)

    out, err = io.StringIO(), io.StringIO()
    old_umask = os.umask(0o022)
    try:
        with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(err):
            mp.setattr(hil.buses, "open_bus", recording_open_bus)
            status = cli(argv)
    finally:
        os.umask(old_umask)
    return CliRun(status, out.getvalue(), err.getvalue(), folder, seen)


@pytest.fixture(scope="session")
def cli_short_run(tmp_path_factory: pytest.TempPathFactory) -> CliRun:
    """``inpipe run -q --network short.toml --bitrate 250000 --json r.json --log r.log
    --plot r.png``: the same run as ``short_run`` (seed 1), through the command line."""
    folder = tmp_path_factory.mktemp("cli-short")
    return _cli_run(folder, ["run", "-q", "--network", str(SHORT), "--bitrate", "250000",
                             "--json", str(folder / "r.json"), "--log", str(folder / "r.log"),
                             "--plot", str(folder / "r.png")])


@pytest.fixture(scope="session")
def cli_fault_run(tmp_path_factory: pytest.TempPathFactory) -> CliRun:
    """``inpipe run -q --network short.toml --faults host-silence --param mass_kg=6
    --json r.json``: a run the firmware stops safely, with a robot parameter changed."""
    folder = tmp_path_factory.mktemp("cli-fault")
    return _cli_run(folder, ["run", "-q", "--network", str(SHORT), "--faults",
                             "host-silence", "--param", "mass_kg=6", "--json",
                             str(folder / "r.json")])


# -- runs in the background process ----------------------------------------------------
#: Faults begin 1 s into the drive on the short network (after the calibration hold).
CAMPAIGN_START_S = FirmwareConfig.calibration_hold_s + 1.0
#: tests/test_faults_campaign.py: the plans the fault issue requires (through the CLI).
FAULTS_CAMPAIGN_PLANS = ["drop5-flip1", "host-silence", "sensor-silence", "babbling"]
#: tests/test_faults_stale_campaign.py: the stale-data plans.
STALE_PLANS = ["frozen-shaft-value", "frozen-track-value", "replay-encoder-old",
               "replay-host-arm", "lost-disarm", "babbling-intermittent", "babbling-40",
               "can-fd"]

#: Fixture name -> (job name, function, arguments) of the runs it needs, in the order the
#: worker takes them (the suite's order of first use).
BACKGROUND_JOBS: dict[str, list[tuple[str, Callable[..., Any], tuple[Any, ...]]]] = {
    "short_seed2": [("short-seed2", background.report_and_log, ({"network": SHORT, "seed": 2},))],
    "faults_campaign": [("faults-campaign", background.cli_json, (
        ["faults", *FAULTS_CAMPAIGN_PLANS, "--network", str(SHORT), "--start",
         str(CAMPAIGN_START_S), "--seed", "1", "-q"],))],
    "stale_campaign_rows": [("stale-campaign", background.campaign_rows, (
        STALE_PLANS, {"network": SHORT, "seed": 2}, CAMPAIGN_START_S))],
    "value_campaign_rows": [("value-campaign", background.campaign_rows, (
        list(VALUE_PLANS), {"network": SHORT, "seed": 1}, CAMPAIGN_START_S))],
    "locked_short_report": [("locked-short", background.traverse_report,
                             ({"network": SHORT, "differential": "locked"},))],
    "cascade_climb_report": [("cascade-climb", background.traverse_report,
                              ({"network": DATA / "climb.toml", "differential": "cascade"},))],
    "paper_reports": [(f"paper-{mu:g}", background.traverse_report,
                       ({"orientation_deg": mu},)) for mu in (0.0, 30.0, 60.0)],
}
_BACKGROUND = background.Background()


def pytest_collection_finish(session: pytest.Session) -> None:
    """Hand the runs the selected tests need to the background process (not in a
    pytest-xdist worker: there the other worker has the second core)."""
    if session.config.option.collectonly or _in_xdist_worker(session.config):
        return
    wanted = {name for item in session.items for name in getattr(item, "fixturenames", ())}
    for fixture, jobs in BACKGROUND_JOBS.items():
        if fixture in wanted:
            for name, fn, args in jobs:
                _BACKGROUND.submit(name, fn, *args)


def pytest_sessionfinish(session: pytest.Session) -> None:
    _BACKGROUND.close()


# -- on both cores: pytest-xdist with --dist loadgroup (make test) -----------------------
#: The session runs, besides the background ones, that tests of several modules share.
SHARED_RUNS = frozenset({"short_run", "cli_short_run", "cli_fault_run", *BACKGROUND_JOBS})


def _in_xdist_worker(config: pytest.Config) -> bool:
    return hasattr(config, "workerinput")


def _runs_of(item: pytest.Item) -> set[str]:
    """The runs ``item`` needs that a process computes once: the session runs of
    SHARED_RUNS and the module-scoped fixtures of the test modules."""
    if not isinstance(item, pytest.Function):
        return set()
    runs = set()
    for name, defs in item._fixtureinfo.name2fixturedefs.items():
        fixture = defs[-1]  # the definition that applies to this test
        if fixture.baseid.startswith("tests") and (
                fixture.scope == "module" or (fixture.scope == "session" and name in SHARED_RUNS)):
            runs.add(f"{fixture.baseid}::{name}")
    return runs


def _groups_by_shared_run(items: list[pytest.Item]) -> dict[str, str]:
    """Node id -> group: tests linked by a shared run (directly or through other tests)
    get one group, so that one worker computes each run once."""
    parent: dict[str, str] = {}

    def root(run: str) -> str:
        while parent.setdefault(run, run) != run:
            run = parent[run]
        return run

    needs = {item.nodeid: sorted(_runs_of(item)) for item in items}
    for runs in needs.values():
        for run in runs[1:]:
            parent[root(run)] = root(runs[0])
    return {node: "runs:" + root(runs[0]) for node, runs in needs.items() if runs}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """In a pytest-xdist worker (``make test``: ``--dist loadgroup
    --no-loadscope-reorder``): the real-time tests in one group (one worker runs them one
    after another, never two at once) and first, so that their wall time passes while the
    other workers compute; each set of tests that share a run in one group. Then the
    longest work first, so that no long test is left for the end: the groups and tests
    with a slow test (the largest groups first), the other groups, the rest in their
    order."""
    if not _in_xdist_worker(config):
        return
    groups = _groups_by_shared_run(items)
    sizes: dict[str, int] = {}
    slow: set[str] = set()
    for item in items:
        group = "realtime" if item.get_closest_marker("realtime") else groups.get(item.nodeid)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
            sizes[group] = sizes.get(group, 0) + 1
        if item.get_closest_marker("slow") is not None:
            slow.add(group or item.nodeid)

    def rank(item: pytest.Item) -> tuple[int, int]:
        group = "realtime" if item.get_closest_marker("realtime") else groups.get(item.nodeid)
        if group == "realtime":
            return 0, 0
        unit = group or item.nodeid
        return (1 if unit in slow else 2 if group else 3), -sizes.get(unit, 1)

    items.sort(key=rank)  # stable: each group keeps its tests' order


@pytest.fixture
def quiet_background() -> None:
    """For the real-time tests: wait until the background runs are over, so that the
    wall-clock nodes do not share the machine's cores with them."""
    _BACKGROUND.wait_all()


def _background(fixture: str) -> list[Any]:
    return [_BACKGROUND.result(name, fn, *args) for name, fn, args in BACKGROUND_JOBS[fixture]]


@pytest.fixture(scope="session")
def short_seed2() -> tuple[dict[str, Any], bytes]:
    """The short network, seed 2: report and log bytes."""
    result: tuple[dict[str, Any], bytes] = _background("short_seed2")[0]
    return result


@pytest.fixture(scope="session")
def locked_short_report() -> dict[str, Any]:
    """The locked drive (no differential) on the short network."""
    report: dict[str, Any] = _background("locked_short_report")[0]
    return report


@pytest.fixture(scope="session")
def cascade_climb_report() -> dict[str, Any]:
    """The cascaded differential (1/2, 1/4, 1/4) on tests/data/climb.toml."""
    report: dict[str, Any] = _background("cascade_climb_report")[0]
    return report


@pytest.fixture(scope="session")
def paper_reports() -> dict[float, dict[str, Any]]:
    """The paper's scenario at its three orientations mu = 0, 30, 60 deg."""
    return dict(zip((0.0, 30.0, 60.0), _background("paper_reports"), strict=True))


@pytest.fixture(scope="session")
def faults_campaign() -> tuple[int, str, str, Any]:
    """``inpipe faults PLANS --network short.toml --start 4 --seed 1 -q --json FILE``:
    exit status, stdout, stderr and the rows."""
    result: tuple[int, str, str, Any] = _background("faults_campaign")[0]
    return result


@pytest.fixture(scope="session")
def stale_campaign_rows() -> dict[str, CampaignRow]:
    """``run_campaign`` of the stale-data plans on the short network, seed 2, by plan."""
    return {r.plan: r for r in _background("stale_campaign_rows")[0]}


@pytest.fixture(scope="session")
def value_campaign_rows() -> dict[str, CampaignRow]:
    """``run_campaign`` of the value plans (wrong values in valid frames) on the short
    network, seed 1, by plan."""
    return {r.plan: r for r in _background("value_campaign_rows")[0]}
