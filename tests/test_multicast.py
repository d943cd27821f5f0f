"""The three nodes as separate processes (``inpipe firmware``, ``host``, ``plant``) on
python-can's ``udp_multicast`` interface, on this host without a kernel CAN stack: inside
a private network namespace whose only interface is the loopback (``unshare -n``), as the
README's recipe runs them (firmware and host in the background, the plant once both say
``listening on``).

- Lockstep (``--clock sim``): the log and the JSON report equal those of the
  single-process run with the same seed (wall-clock entries aside), as on vcan0
  (``tests/socketcan/test_multiprocess.py``).
- Wall clock (``--clock wall``): the traverse completes and the report carries the
  real-HIL figures (command period jitter, command latency, missed commands, overruns,
  real-time scheduling). Their values depend on the machine's load: nothing here
  checks them against a target.

Skipped, with the reason, where python-can's multicast extra (msgpack) is missing or no
network namespace with loopback multicast can be made (``unshare -n`` needs root or
CAP_SYS_ADMIN), and the wall-clock test where SCHED_FIFO is not permitted.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
from pathlib import Path
from typing import Any

import pytest

from hil.runners.drivers import realtime_allowed
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario
from tests.multicast import GROUP, RUN_TIMEOUT_S, in_namespace, run_three

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
NETWORK = ROOT / "tests" / "data" / "one-bend.toml"
WALL = {"wall_time_s", "real_time_factor"}
SEED = 5


def _command_stamps(log: Path) -> list[float]:
    """The stamps of the motor commands (FW_MotorCommand, 0x100) in a candump log."""
    stamps = []
    for line in log.read_text().splitlines():
        stamp, _, frame = line.split(" ", 2)
        if frame.startswith("100#"):
            stamps.append(float(stamp.strip("()")))
    return stamps


def test_lockstep_on_udp_multicast_equals_the_single_process_run(
        multicast: None, tmp_path: Path) -> None:
    scenario = ["--network", str(NETWORK), "--seed", str(SEED)]
    run = run_three(tmp_path, scenario,
                    ["--log", str(tmp_path / "multi.log"), "--json",
                     str(tmp_path / "multi.json"), "-q", "--firmware-timeout", "15",
                     "--host-timeout", "15"])
    assert run["rc"] == {"plant": 0, "fw": 0, "host": 0}, run["stderr"]
    single = run_lockstep(Scenario(network=NETWORK, seed=SEED),
                          log_path=tmp_path / "single.log")
    multi = json.loads((tmp_path / "multi.json").read_text())
    expected = json.loads(json.dumps(single.report.to_json()))
    assert multi["outcome"] == "completed"
    assert (tmp_path / "multi.log").read_bytes() == (tmp_path / "single.log").read_bytes()
    assert {k: v for k, v in multi.items() if k not in WALL} == \
        {k: v for k, v in expected.items() if k not in WALL}
    # firmware and host end on the SYNC silence after the run, one line each
    assert "run over" in run["stderr"]["fw"]
    assert "SIM_Sync silent" in run["stderr"]["host"]
    assert "Traceback" not in "".join(run["stderr"].values())


@pytest.mark.realtime
@pytest.mark.skipif(not realtime_allowed(), reason="SCHED_FIFO not permitted here")
def test_wall_clock_on_udp_multicast_completes_and_reports_the_timing(
        multicast: None, tmp_path: Path, record_property: Any) -> None:
    scenario = ["--network", str(NETWORK), "--seed", str(SEED), "--clock", "wall"]
    run = run_three(tmp_path, scenario,
                    ["--log", str(tmp_path / "wall.log"), "--json",
                     str(tmp_path / "wall.json"), "-q"])
    assert run["rc"] == {"plant": 0, "fw": 0, "host": 0}, run["stderr"]
    report = json.loads((tmp_path / "wall.json").read_text())
    assert report["outcome"] == "completed"
    rt = report["realtime"]
    assert rt["clock"] == "wall"
    assert rt["sim_sync_frames"] == 0
    assert "010#" not in (tmp_path / "wall.log").read_text()  # no SIM_Sync on the bus
    # one command per firmware period: at most one per 20 ms over the span the logged
    # commands cover (wall stamps: the plant's integrated time lags the wall clock when
    # the machine is loaded), and most of the traverse's periods
    stamps = _command_stamps(tmp_path / "wall.log")
    assert rt["commands"] <= len(stamps)  # the valid ones among those logged
    assert len(stamps) <= (stamps[-1] - stamps[0]) / 0.02 + 3
    assert rt["commands"] > 0.5 * report["sim_time_s"] / 0.02
    for key in ("command_period_jitter_ms", "command_latency_ms"):
        figures = rt[key]
        assert set(figures) == {"median", "p99", "max"}
        assert 0.0 <= figures["median"] <= figures["p99"] <= figures["max"]
        for stat, value in figures.items():
            record_property(f"{key.removesuffix('_ms')}_{stat}_ms", value)
    assert isinstance(rt["missed_commands"], int) and rt["missed_commands"] >= 0
    assert isinstance(rt["overruns"], int) and rt["overruns"] >= 0
    assert rt["realtime_scheduling"] is True  # SCHED_FIFO was granted (checked above)
    record_property("missed_commands", rt["missed_commands"])
    record_property("overruns", rt["overruns"])
    record_property("realtime_scheduling", rt["realtime_scheduling"])
    # the firmware's own account at its end: its loop, jitter and scheduling
    assert "SCHED_FIFO" in run["stderr"]["fw"]
    assert "the plant ended the run (completed" in run["stderr"]["host"].lower()
    assert "the plant ended the run (completed" in run["stderr"]["fw"].lower()
    assert run["rc"]["fw"] == 0  # no fault: the run's end is announced, not a silence


@pytest.mark.realtime  # the monitor must keep up with a lockstep run going flat out
def test_a_run_watched_from_another_process(multicast, quiet_background, tmp_path):
    """docs/watching.md: ``inpipe run --interface udp_multicast`` and, in another process
    in the same namespace, ``inpipe monitor`` on the same channel: the monitor sees the
    run's frames in order (all of them unless it fell behind: UDP drops what a late
    reader's socket cannot hold), each decoded, and its log names the channel."""
    network = ROOT / "tests" / "data" / "short.toml"
    expected = run_lockstep(Scenario(network=network, seed=1)).report.bus.frames
    inpipe = shlex.join([sys.executable, "-m", "hil.cli"])
    bus = shlex.join(["--interface", "udp_multicast", "--channel", GROUP])
    out = shlex.quote(str(tmp_path))
    script = tmp_path / "watch.sh"
    script.write_text(f"""\
{inpipe} monitor {bus} --lines --count {expected} --duration 120 --log {out}/mon.log \
    >{out}/mon.out 2>{out}/mon.err & mon=$!
n=0
until grep -qs "listening on" {out}/mon.err; do
    n=$((n + 1)); [ $n -gt 1200 ] && {{ kill $mon; exit 90; }}; sleep 0.1
done
{inpipe} run -q {bus} --allow-transmit --network {shlex.quote(str(network))} \
    --log {out}/run.log >{out}/run.out 2>{out}/run.err || exit 91
wait $mon || exit 92
""")
    done = in_namespace(["sh", str(script)], cwd=ROOT, timeout=RUN_TIMEOUT_S,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, (done.returncode, *(
        (tmp_path / f).read_text() for f in ("mon.err", "run.err") if (tmp_path / f).exists()))
    lines = (tmp_path / "mon.out").read_text().splitlines()
    assert not [line for line in lines if "(" in line]  # every frame decoded, E2E intact
    logged = (tmp_path / "mon.log").read_text().splitlines()
    assert len(logged) == len(lines) >= 0.9 * expected
    assert {line.split()[1] for line in logged} == {GROUP}
    ran = iter(line.split()[2] for line in (tmp_path / "run.log").read_text().splitlines())
    assert all(frame in ran for frame in (line.split()[2] for line in logged))  # in order
