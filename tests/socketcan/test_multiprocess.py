"""The three nodes as separate processes on a real vcan0 (``inpipe plant|firmware|host``),
with can-utils on the same bus. Run inside the VM by ``.ci/socketcan``.

The guest is slow (TCG software emulation: Python runs 8 to 40 times slower than on the
host, with the host's load), so the traverses run on a network of 419 mm with one bend
(tests/data/one-bend.toml), every wait has a generous wall timeout and nothing checks
speed; every subprocess is killed at the end of its test. The wall-clock test records
the real-HIL figures as junit properties (``.ci/socketcan`` prints them); on the emulated
guest they say how slow it is, not how the firmware would do on hardware.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import pytest

from dbc import E2EState, load_codec
from firmware_model.config import FirmwareConfig
from hil.wiring import control_period_s
from tests.socketcan.conftest import CHANNEL, require_tool, require_vcan
from tests.socketcan.forked import ForkedCommand

pytestmark = pytest.mark.socketcan

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "one-bend.toml"
DBC = ROOT / "dbc" / "inpipe.dbc"
WALL = {"wall_time_s", "real_time_factor"}
START_S = 400.0  # a node's import and bus opening in the guest, with two others starting
RUN_S = 400.0  # a whole one-bend traverse, three processes, in the guest
#: Idle timeout of the nodes that must outlast the plant's 5 s wait for a dead host
#: (simulated time stands still then): the guest can stall a process for seconds.
LONG_IDLE = "12"
BUS = ["--interface", "socketcan", "--channel", CHANNEL, "--allow-transmit"]
#: The guest can stall a process for seconds (seen: a plant starved for over 3 s while a
#: fourth process ran, and its nodes ended on the silence): 10 s before a node ends.
SERVE = [*BUS, "--start-timeout", "600", "--idle-timeout", "10"]
#: Every frame the firmware sends, from the DBC (it answers the replay itself).
FW_IDS = {m.frame_id for m in load_codec().messages if "FW" in m.senders}
#: Cycles the canplayer test replays: past the firmware's standstill calibration hold
#: (ARMED, braked), so the replayed host commands make it drive.
PERIOD_S = control_period_s(load_codec())  # from the DBC (FW_MotorCommand's cycle time)
REPLAY_CYCLES = round(FirmwareConfig.calibration_hold_s / PERIOD_S) + 30


@dataclass
class Node:
    name: str
    proc: ForkedCommand
    err: Path

    def stderr(self) -> str:
        return self.err.read_text(errors="replace")

    def wait_for(self, text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.stderr():
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        pytest.fail(f"{self.name}: no {text!r} (exit {self.proc.poll()}): {self.stderr()}")

    def wait(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} still running after {timeout_s:g} s: {self.stderr()}")


class Nodes:
    """Spawns ``inpipe <command>`` processes (forked from this one, which has imported
    the project: tests/socketcan/forked.py); kills leftovers at the end."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.all: list[Node] = []

    def spawn(self, name: str, *args: str, stdin: bool = False) -> Node:
        err = self.tmp / f"{name}.err"
        with open(self.tmp / f"{name}.out", "wb") as out, open(err, "wb") as errf:
            proc = ForkedCommand([name, *args], stdout=out, stderr=errf, stdin=stdin)
        node = Node(name, proc, err)
        self.all.append(node)
        return node

    def kill_all(self) -> None:
        for node in self.all:
            if node.proc.poll() is None:
                node.proc.kill()
                node.proc.wait(timeout=30)


@pytest.fixture
def nodes(tmp_path: Path) -> Iterator[Nodes]:
    require_vcan(CHANNEL)
    spawned = Nodes(tmp_path)
    try:
        yield spawned
    finally:
        spawned.kill_all()


def _serving(nodes: Nodes, *scenario: str, host: bool = True,
             serve: tuple[str, ...] = tuple(SERVE)) -> tuple[Node, Node | None]:
    fw = nodes.spawn("firmware", *scenario, *serve)
    hs = nodes.spawn("host", *scenario, *serve) if host else None
    fw.wait_for("listening on", START_S)
    if hs is not None:
        hs.wait_for("listening on", START_S)
    return fw, hs


@contextlib.contextmanager
def candump_to(candump: str, path: Path) -> Iterator[None]:
    """``candump -L vcan0 > path`` while the block runs; stopped with SIGINT (it then
    flushes its output), killed if it does not end within 30 s."""
    with open(path, "wb") as out:
        dump = subprocess.Popen([candump, "-L", CHANNEL], stdout=out,
                                stderr=subprocess.DEVNULL)
        try:
            yield
        finally:
            dump.send_signal(signal.SIGINT)
            try:
                dump.wait(timeout=30)
            except subprocess.TimeoutExpired:
                dump.kill()
                dump.wait()


class Capture:
    """A python-can listener on vcan0 in a thread (so the socket never overflows)."""

    def __init__(self) -> None:
        self.bus = can.Bus(interface="socketcan", channel=CHANNEL)
        self.frames: list[can.Message] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.1)
            if msg is not None:
                self.frames.append(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.bus.shutdown()


# -- (a) and (b): one multi-process traverse, captured by candump -------------------------

def _start_traverse(spawned: Nodes, tmp: Path, *plant_args: str) -> tuple[Node, Node, Node]:
    """Firmware, host and plant (waiting for 'go' on stdin) of the short traverse."""
    scenario = ["--network", str(SHORT), "--seed", "5"]
    fw = spawned.spawn("firmware", *scenario, *SERVE)
    hs = spawned.spawn("host", *scenario, *SERVE)
    plant = spawned.spawn("plant", *scenario, *BUS, "--firmware-timeout", "15",
                          "--host-timeout", "15", "--log", str(tmp / "multi.log"),
                          "--json", str(tmp / "multi.json"), "-q", "--wait-stdin",
                          *plant_args, stdin=True)
    return fw, hs, plant


def _go(fw: Node, hs: Node, plant: Node, after_s: float = 60.0) -> dict[str, Any]:
    """Start the traverse once all three listen; wait for all three to end (firmware and
    host within ``after_s`` of the plant)."""
    fw.wait_for("listening on", START_S)
    hs.wait_for("listening on", START_S)
    plant.wait_for("ready", START_S)
    t0 = time.monotonic()
    assert plant.proc.stdin is not None
    plant.proc.stdin.write(b"go\n")
    plant.proc.stdin.close()
    plant_rc = plant.wait(RUN_S)
    wall = time.monotonic() - t0
    fw_rc, host_rc = fw.wait(after_s), hs.wait(after_s)
    return {"plant": plant, "plant_rc": plant_rc, "fw": fw, "fw_rc": fw_rc, "host": hs,
            "host_rc": host_rc, "wall": wall}


@pytest.fixture(scope="module")
def traverse(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    require_vcan(CHANNEL)
    candump = require_tool("candump")
    tmp = tmp_path_factory.mktemp("traverse")
    spawned = Nodes(tmp)
    try:
        with candump_to(candump, tmp / "candump.log"):
            # all three import at once (slow in the guest) while the reference runs here
            # --realtime: the same barrier, paced on the wall clock; the result must
            # still be the lockstep result, byte for byte
            nodes = _start_traverse(spawned, tmp, "--realtime")
            # the single-process reference, `inpipe run` on the virtual bus, meanwhile
            ref = spawned.spawn("run", "--network", str(SHORT), "--seed", "5", "--log",
                                str(tmp / "single.log"), "--json", str(tmp / "single.json"),
                                "-q")
            run = _go(*nodes)
            assert ref.wait(RUN_S) == 0, ref.stderr()
        single = json.loads((tmp / "single.json").read_text())
        yield {"tmp": tmp, "single": single, **run}
    finally:
        spawned.kill_all()


def test_multiprocess_lockstep_equals_single_process(traverse: dict[str, Any],
                                                    record_property: Any) -> None:
    import json

    tmp: Path = traverse["tmp"]
    assert traverse["plant_rc"] == 0, traverse["plant"].stderr()
    multi = json.loads((tmp / "multi.json").read_text())
    single = traverse["single"]
    assert multi["outcome"] == "completed"
    assert (tmp / "multi.log").read_bytes() == (tmp / "single.log").read_bytes()
    assert {k: v for k, v in multi.items() if k not in WALL | {"realtime"}} == \
        {k: v for k, v in single.items() if k not in WALL}
    # the others end on SYNC silence with one line each, status 0
    assert traverse["fw_rc"] == 0, traverse["fw"].stderr()
    assert traverse["host_rc"] == 0, traverse["host"].stderr()
    assert "SIM_Sync silent for 10 s" in traverse["fw"].stderr()
    assert "run over" in traverse["fw"].stderr()  # a normal end, not a fault
    assert "SIM_Sync silent for 10 s" in traverse["host"].stderr()
    assert "Traceback" not in traverse["fw"].stderr() + traverse["host"].stderr()
    record_property("lockstep_wall_s", round(traverse["wall"], 1))
    record_property("sim_time_s", multi["sim_time_s"])


def test_candump_capture_decodes_with_the_dbc(traverse: dict[str, Any]) -> None:
    tmp: Path = traverse["tmp"]
    captured = (tmp / "candump.log").read_text().splitlines()
    logged = (tmp / "multi.log").read_text().splitlines()
    frame = [line.split()[2] for line in captured]
    # every frame the plant recorded went over vcan0 (in arrival order, not canonical);
    # the only extra one allowed is the firmware's BRAKE command on SYNC loss
    missing = Counter(line.split()[2] for line in logged) - Counter(frame)
    extra = Counter(frame) - Counter(line.split()[2] for line in logged)
    assert not missing
    assert sum(extra.values()) <= 1 and all(f.startswith("100#") for f in extra)
    with open(tmp / "candump.log", "rb") as src:
        done = subprocess.run([sys.executable, "-m", "cantools", "decode", str(DBC)],
                              stdin=src, capture_output=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    out = done.stdout.decode()
    assert out.count("SIM_Sync(") == sum(1 for f in frame if f.startswith("010#"))
    assert "FW_MotorCommand(" in out and "HOST_Command(" in out
    assert "Unknown frame" not in out


# -- real-time mode: the plant paces on the wall clock ------------------------------------

def test_realtime_mode_reports_jitter_and_keeps_the_lockstep_result(
        traverse: dict[str, Any], record_property: Any) -> None:
    """The traverse above ran ``inpipe plant --realtime``: the report carries the period
    jitter and the deadline misses, and pacing changed nothing else (the barrier still
    waits for every motor command; equality with the single-process run is checked
    above)."""
    import json

    multi = json.loads((traverse["tmp"] / "multi.json").read_text())
    rt = multi["realtime"]
    jitter = rt["period_jitter_ms"]
    assert rt["period_ms"] == pytest.approx(PERIOD_S * 1000.0)
    assert rt["cycles"] == round(multi["sim_time_s"] / PERIOD_S)
    assert 0.0 <= jitter["median"] <= jitter["p99"] <= jitter["max"]
    assert 0 <= rt["deadline_misses"] <= rt["cycles"]
    for key in ("median", "p99", "max"):
        record_property(f"realtime_jitter_{key}_ms", jitter[key])
    record_property("realtime_deadline_misses", f"{rt['deadline_misses']}/{rt['cycles']}")


# -- real HIL: all three nodes on their own wall clocks ---------------------------------

#: The real-HIL targets the wall-clock figures are compared with (README "Real time").
TARGET_JITTER_P99_MS = 1.0
TARGET_LATENCY_P99_MS = 5.0


def _log_timing(log: Path) -> dict[str, dict[str, float | None]]:
    """The motor command's timing from a candump log of vcan0 (kernel stamps): the
    period between consecutive FW_MotorCommand frames (|period - 20 ms|) and the latency
    from each period's PLANT_MotorEncoder frame (the first sensor frame) to the next
    command. Every command on the bus counts, also those the plant did not read in time
    or refused as stale (a plant that cannot keep up with wall time catches up on its
    ticks first and reads the bus only when it is ahead)."""
    from hil.analysis.reports import as_json
    from hil.runners.drivers import percentiles_ms

    command = f"{load_codec().info('FW_MotorCommand').frame_id:03X}#"
    encoder = f"{load_codec().info('PLANT_MotorEncoder').frame_id:03X}#"
    stamps: list[float] = []
    latencies: list[float] = []
    sensors: float | None = None
    for line in log.read_text().splitlines():
        stamp, _, frame = line.split()[:3]
        t = float(stamp.strip("()"))
        if frame.startswith(encoder):
            sensors = t
        elif frame.startswith(command):
            stamps.append(t)
            if sensors is not None:
                latencies.append(t - sensors)
                sensors = None
    periods = [abs(b - a - PERIOD_S) for a, b in itertools.pairwise(stamps)]
    return {"command_period_jitter": as_json(percentiles_ms(periods)),
            "command_latency": as_json(percentiles_ms(latencies))}


def test_wall_clock_three_processes_report_the_timing(
        nodes: Nodes, tmp_path: Path, record_property: Any) -> None:
    """``inpipe firmware|host|plant --clock wall`` on vcan0: no SIM_Sync, nobody waits
    for anybody. Every figure of the real-HIL issue is recorded: the motor command's
    period (|period - 20 ms|) and latency (median, p99, max) from a candump of vcan0, the
    plant's own figures (over the commands it accepted), missed commands, overruns,
    whether SCHED_FIFO was granted, the outcome, and the amount by which the guest
    misses the 1 ms jitter and 5 ms latency targets.

    The emulated guest cannot keep real time (each node needs several periods of
    wall time per period of work), so the traverse is not required to complete: the
    firmware's and the plant's checks then judge the late frames stale and brake, which
    is their job. What must hold: the three run on their own clocks over vcan0, the
    firmware answers the sensor frames with motor commands, the plant writes its
    report, and all three end without a crash."""
    scenario = ["--network", str(SHORT), "--seed", "5", "--clock", "wall"]
    fw = nodes.spawn("firmware", *scenario, *SERVE)
    hs = nodes.spawn("host", *scenario, *SERVE)
    plant = nodes.spawn("plant", *scenario, *BUS, "--firmware-timeout", "15",
                        "--log", str(tmp_path / "wall.log"),
                        "--json", str(tmp_path / "wall.json"), "-q", "--wait-stdin",
                        stdin=True)
    # a firmware that fell behind works off the frames queued in its socket (up to a
    # minute of traffic, devtools.vcan_vm.GUEST_RMEM_BYTES) before it sees the silence
    with candump_to(require_tool("candump"), tmp_path / "wall-candump.log"):
        run = _go(fw, hs, plant, after_s=RUN_S)
    report = json.loads((tmp_path / "wall.json").read_text())
    rt = report["realtime"]
    record_property("wall_outcome", report["outcome"])
    record_property("wall_error", report.get("error", "-"))
    record_property("wall_firmware_end", (fw.stderr().strip().splitlines() or ["-"])[-1])
    assert run["plant_rc"] in (0, 1, 3), plant.stderr()  # completed, failed, safe_stop
    assert rt["clock"] == "wall" and rt["sim_sync_frames"] == 0
    log = (tmp_path / "wall.log").read_text()
    assert "010#" not in log  # no SIM_Sync on vcan0
    timing = _log_timing(tmp_path / "wall-candump.log")
    assert timing["command_latency"]["median"] is not None  # the firmware answered
    for key, figures in timing.items():
        assert figures["median"] <= figures["p99"] <= figures["max"]  # type: ignore[operator]
        for stat, value in figures.items():
            record_property(f"wall_{key}_{stat}_ms", value)
    for key in ("command_period_jitter_ms", "command_latency_ms"):
        record_property(f"wall_plant_{key}", "/".join(str(rt[key][k])
                                                       for k in ("median", "p99", "max")))
    record_property("wall_commands_accepted", rt["commands"])
    record_property("wall_missed_commands", rt["missed_commands"])
    record_property("wall_overruns", rt["overruns"])
    record_property("wall_realtime_scheduling", rt["realtime_scheduling"])
    for name, figures, target in (("jitter", timing["command_period_jitter"],
                                   TARGET_JITTER_P99_MS),
                                  ("latency", timing["command_latency"],
                                   TARGET_LATENCY_P99_MS)):
        p99 = figures["p99"]
        assert p99 is not None
        record_property(f"wall_{name}_p99_over_target_ms", round(max(0.0, p99 - target), 3))
    record_property("wall_s", round(run["wall"], 1))
    # firmware and host end once the plant's frames are silent, one line each
    assert run["host_rc"] == 0, hs.stderr()
    assert run["fw_rc"] in (0, 4), fw.stderr()  # 4: a fault latched while the plant ran
    # both end on the plant's SIM_RunEnd, one line each, or, where the emulated guest's
    # reader lost those frames, on the sensor frames' silence
    for err in (fw.stderr(), hs.stderr()):
        assert "the plant ended the run" in err or "sensor frames silent" in err, err
    assert "Traceback" not in fw.stderr() + hs.stderr() + plant.stderr()


# -- (c) cansend injects a host command --------------------------------------------------

def test_cansend_host_command_arms_a_listening_firmware(nodes: Nodes) -> None:
    """As an engineer would with can-utils: a SYNC makes the firmware step and send its
    heartbeat with the ARM token on offer; cansend an ARM carrying it, then encoder
    frames and SYNCs until the next heartbeat, which must say ARMED."""
    cansend = require_tool("cansend")
    codec = load_codec()
    fw, _ = _serving(nodes, host=False)
    heartbeat = codec.info("FW_Heartbeat").frame_id
    plant_e2e = E2EState()
    capture = Capture()

    def send(msg: can.Message) -> None:
        subprocess.run([cansend, CHANNEL, f"{msg.arbitration_id:03X}#{msg.data.hex()}"],
                       check=True, timeout=30)

    def beats() -> list[dict[str, float]]:
        return [dict(codec.decode(m).signals) for m in list(capture.frames)
                if m.arbitration_id == heartbeat]

    def wait_beats(n: int) -> list[dict[str, float]]:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(beats()) < n:
            time.sleep(0.1)
        return beats()

    try:
        send(codec.message("SIM_Sync", {"SimTime": 0.0, "Cycle": 0}))
        first = wait_beats(1)
        assert first, fw.stderr()
        token = int(first[0]["ArmToken"])
        send(codec.message("HOST_Command", {"Request": 1, "TargetSpeed": 0.0,
                                            "ArmToken": token}, E2EState()))
        assert codec.choices("HOST_Command", "Request")[1] == "ARM"
        for cycle in range(1, 6):  # encoder frames keep the sensor watchdog quiet
            send(codec.message("PLANT_MotorEncoder", {"ShaftCount": 0, "MotorCurrent": 0.0,
                                                      "SupplyVoltage": 24.0}, plant_e2e))
            send(codec.message("SIM_Sync", {"SimTime": cycle * 0.02, "Cycle": cycle}))
        states = [codec.choices("FW_Heartbeat", "State")[int(b["State"])]
                  for b in wait_beats(2)]
    finally:
        capture.close()
    assert states == ["IDLE", "ARMED"], fw.stderr()
    assert fw.wait(60) == 0  # SYNC silence: SYNC_TIMEOUT latched (ARMED is active)
    assert "run over" in fw.stderr()


# -- (d) canplayer replays a recorded log into listening nodes ---------------------------

def test_canplayer_replays_a_recorded_log_into_the_firmware(
        traverse: dict[str, Any], nodes: Nodes, tmp_path: Path) -> None:
    canplayer = require_tool("canplayer")
    codec = load_codec()
    rec = traverse["tmp"] / "multi.log"  # the plant's log of the traverse above
    # the plant's and host's frames of the first REPLAY_CYCLES cycles (the firmware
    # answers itself)
    lines: list[str] = []
    syncs = 0
    for line in rec.read_text().splitlines():
        stamp, channel, frame = line.split()[:3]
        if int(frame.split("#")[0], 16) in FW_IDS:
            continue
        syncs += frame.startswith("010#")
        lines.append(f"{stamp} {channel} {frame}")
        if syncs == REPLAY_CYCLES:
            break
    (tmp_path / "slice.log").write_text("\n".join(lines) + "\n")
    # a long idle timeout: the guest can stall a node for seconds (seen: the listening
    # firmware stopped after 31 replayed cycles on a 3 s idle timeout)
    fw, _ = _serving(nodes, "--network", str(SHORT), host=False,
                     serve=(*BUS, "--start-timeout", "600", "--idle-timeout", LONG_IDLE))
    dump_path = tmp_path / "replayed.log"
    with candump_to(require_tool("candump"), dump_path):
        time.sleep(2.0)  # candump's socket is bound before the replay starts
        # 5 ms gaps (200 frames/s; the firmware handles ~1500 frames/s in an idle
        # guest). A guest stalled by a busy host can fall behind: the VM's 8 MiB
        # socket buffers (devtools.vcan_vm.GUEST_RMEM_BYTES) hold the whole slice, so it
        # catches up without losing a frame (the stock 208 KiB holds 278 frames).
        subprocess.run([canplayer, "-t", "-g", "5", "-I", str(tmp_path / "slice.log"),
                        f"{CHANNEL}=inpipe"], check=True, timeout=600)
        assert fw.wait(180) == 0, fw.stderr()
    from hil.cli.decode import parse_line

    captured = [parse_line(line) for line in dump_path.read_text().splitlines()
                if line.strip()]
    replayed = [m for m in captured if m.arbitration_id not in FW_IDS]
    assert [f"{m.arbitration_id:03X}#{m.data.hex().upper()}" for m in replayed] == \
        [line.split()[2] for line in lines]
    assert all(codec.decode(m).name for m in replayed)
    commands = [codec.decode(m) for m in captured if m.arbitration_id == 0x100]
    # one motor command per replayed SYNC, plus the BRAKE on SYNC loss; the replayed
    # host commands armed it and it drove
    assert [int(d.signals["SyncCycle"]) for d in commands[:REPLAY_CYCLES]] == \
        list(range(REPLAY_CYCLES))
    assert any(int(d.signals["Mode"]) == 1 for d in commands)
    assert f"{REPLAY_CYCLES} control steps" in fw.stderr()


# -- (e) a node killed mid-run -------------------------------------------------------------

STRAIGHT = """name = "straight"
pipe_inner_radius_mm = 137.96
start_direction = [1.0, 0.0, 0.0]
start_normal = [0.0, 0.0, -1.0]

[[segment]]
name = "only"
kind = "straight"
length_mm = 360.0
"""


def _start_run(nodes: Nodes, tmp: Path, fw_timeout: str) -> tuple[Node, Node | None, Node]:
    net = tmp / "straight.toml"
    net.write_text(STRAIGHT)
    scenario = ["--network", str(net)]
    # idle timeout well above the plant's 5 s wait for a dead host, so the firmware keeps
    # answering (braked) after that wait instead of ending on the SYNC silence
    fw, hs = _serving(nodes, *scenario,
                      serve=(*BUS, "--start-timeout", "600", "--idle-timeout", LONG_IDLE))
    plant = nodes.spawn("plant", *scenario, *BUS, "--firmware-timeout", fw_timeout,
                        "--host-timeout", "5", "--json", str(tmp / "report.json"))
    plant.wait_for("% of travel", RUN_S)  # running: 10 % of the travel done
    return fw, hs, plant


def test_killed_host_firmware_latches_host_timeout(nodes: Nodes, tmp_path: Path) -> None:
    import json

    fw, hs, plant = _start_run(nodes, tmp_path, "15")
    assert hs is not None
    hs.proc.send_signal(signal.SIGKILL)
    assert plant.wait(RUN_S) == 3, plant.stderr()  # safe_stop
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["outcome"] == "safe_stop"
    # While the plant waits (wall time) for the dead host, simulated time stands still
    # and the firmware's wall-clock SYNC watchdog may fire first: either fault is its
    # safe state.
    assert report["firmware"]["fault"] in ("HOST_TIMEOUT", "SYNC_TIMEOUT")
    assert "going on without the host" in plant.stderr()
    # exits on SYNC silence: 4 with HOST_TIMEOUT latched, 0 when SYNC_TIMEOUT came first
    expected = 4 if report["firmware"]["fault"] == "HOST_TIMEOUT" else 0
    assert fw.wait(90) == expected, fw.stderr()
    assert f"fault {report['firmware']['fault']}" in fw.stderr()


def test_killed_firmware_plant_brakes_and_fails(nodes: Nodes, tmp_path: Path,
                                                record_property: Any) -> None:
    import json

    fw, hs, plant = _start_run(nodes, tmp_path, "5")
    assert hs is not None
    os.kill(fw.proc.pid, signal.SIGKILL)
    t0 = time.monotonic()
    assert plant.wait(120) == 1, plant.stderr()
    waited = time.monotonic() - t0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["outcome"] == "failed"
    assert "no FW_MotorCommand for cycle" in report["error"]
    err = plant.stderr().strip().splitlines()
    assert err[-1].startswith("inpipe plant: error: lockstep: no FW_MotorCommand"), err
    assert "Traceback" not in plant.stderr()
    assert hs.wait(60) == 0, hs.stderr()
    assert "SIM_Sync silent" in hs.stderr()
    record_property("plant_noticed_dead_firmware_after_s", round(waited, 1))
