"""The moments of a real bus's life on the three nodes as processes (``inpipe firmware``,
``host``, ``plant`` with ``--clock wall`` on udp_multicast in a private network
namespace, started at the same moment; ``devtools/busevents.py``): a node stopped for
0.3 s and 2 s, killed, a second host, a rogue sender. In every case no DRIVE command
reaches the power stage after its watchdog braked (without a fresh ARM), the true speed
stays under the clamp, the fault named is the true cause and no node that latched a
fault exits 0.

The cases run one after another (each in its own namespace); skipped where
udp_multicast in a namespace or SCHED_FIFO is not available. A loaded machine can stop
all three nodes at once for a few hundred milliseconds (seen in CI: host and plant
silent together for 0.26 s): the firmware then names the node it missed (HOST_TIMEOUT),
rightly. A case whose first fault is not its own is therefore run once more, and the
second run must show it; the safety rules (no drive out of a brake, the clamp, no exit
0 after a fault) hold in every run.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from devtools.busevents import CASES, EventResult, multicast_unavailable, run_case
from hil.runners.drivers import realtime_allowed

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

#: The firmware's speed clamp (FirmwareConfig.max_speed_mm_s).
CLAMP_MM_S = 100.0
#: The first fault each case must show (None: none; a tuple: one of them).
FIRST_FAULT: dict[str, str | tuple[str, ...] | None] = {
    "start-together": None,
    "stop-firmware-0.3": "OVERRUN",
    "stop-firmware-2": "OVERRUN",
    "stop-plant-0.3": "SENSOR_TIMEOUT",
    "stop-plant-2": "SENSOR_TIMEOUT",
    "stop-host-0.3": "HOST_TIMEOUT",
    "stop-host-2": "HOST_TIMEOUT",
    "kill-firmware": None,
    "kill-plant": "SENSOR_TIMEOUT",
    "kill-host": "HOST_TIMEOUT",
    # an interrupted plant says so (SIM_RunEnd INTERRUPTED): firmware and host end with
    # it, the firmware sending BRAKE as it leaves; nothing is a fault
    "term-plant": None,
    "second-host": None,
    # a rogue's counters either interleave (SECOND_SENDER) or jump (STALE_DATA) first
    "rogue-host": ("SECOND_SENDER", "STALE_DATA"),
}


@pytest.fixture(scope="module")
def events(tmp_path_factory: pytest.TempPathFactory) -> dict[str, EventResult]:
    reason = multicast_unavailable()
    if reason is not None:
        pytest.skip(reason)
    if not realtime_allowed():
        pytest.skip("SCHED_FIFO not permitted here")
    root = tmp_path_factory.mktemp("bus-events")
    results = {}
    for case in CASES:
        first = run_case(case, root / case.name)
        _safe(first)
        if not _true_cause(first):
            again = run_case(case, root / f"{case.name}-again")
            _safe(again)
            first = again
        results[case.name] = first
    return results


def _first_fault(r: EventResult) -> str | None:
    return r.faults[0] if r.faults else None


def _true_cause(r: EventResult) -> bool:
    expected = FIRST_FAULT[r.case]
    first = _first_fault(r)
    return first in expected if isinstance(expected, tuple) else first == expected


def _safe(r: EventResult) -> None:
    """The rules every run keeps, whatever the machine did."""
    assert r.reached_running, r
    assert r.drive_after_brake == 0, r
    assert r.drive_refused_by_plant in (0, None), r
    assert r.max_true_speed_mm_s is not None and r.max_true_speed_mm_s <= CLAMP_MM_S, r
    first = _first_fault(r)
    if first is not None and r.case != "kill-firmware":
        assert r.exit_status["firmware"] == 4, r  # a fault latched: never exit 0
        assert "exit 4: fault " + first in r.last_lines["firmware"], r


def _stderr(folder: Path) -> str:
    return "".join(p.read_text(errors="replace") for p in folder.glob("*.err"))


@pytest.mark.parametrize("name", [c.name for c in CASES])
def test_no_drive_out_of_a_brake_and_the_true_cause(events: dict[str, EventResult],
                                                    tmp_path_factory: pytest.TempPathFactory,
                                                    name: str) -> None:
    r = events[name]
    _safe(r)
    assert _true_cause(r), r


def test_the_cases_end_as_each_node_should(events: dict[str, EventResult]) -> None:
    e = events
    assert e["start-together"].exit_status == {"firmware": 0, "host": 0, "plant": 0}
    assert e["start-together"].plant_outcome == "completed"
    for name in ("stop-firmware-0.3", "stop-firmware-2", "stop-host-0.3", "stop-host-2",
                 "kill-host", "rogue-host"):
        assert e[name].plant_outcome == "safe_stop", e[name]
    # a stalled firmware: the power stage braked ~100 ms after the last command, before
    # the firmware woke (0.3 s) and latched OVERRUN
    for name in ("stop-firmware-0.3", "stop-firmware-2"):
        brakes = e[name].power_stage_brakes_s
        assert brakes and 0.05 <= brakes[0] <= 0.2, e[name]
    kill = e["kill-firmware"]
    assert kill.exit_status["firmware"] == -9 and kill.plant_outcome == "failed"
    assert kill.power_stage_brakes_s and kill.power_stage_brakes_s[0] <= 0.2, kill
    killed = e["kill-plant"]
    assert killed.exit_status["plant"] == -9 and killed.plant_log == "plant.log.partial"
    # the partial log holds every frame up to its last flush: at least all the bus
    # carried until a second before the kill (the plant records what it sends and gets)
    assert killed.plant_log_frames is not None and \
        killed.plant_log_frames >= killed.recorded_before_event_1s * 0.95, killed
    term = e["term-plant"]
    assert term.exit_status["plant"] == 143 and term.plant_outcome == "interrupted", term
    assert term.plant_log == "plant.log" and term.plant_log_frames is not None
    assert term.exit_status["firmware"] == 0
    assert "the plant ended the run (INTERRUPTED)" in term.last_lines["firmware"]
    second = e["second-host"]
    assert second.exit_status["host2"] == 5 and "refused to start" in \
        second.last_lines["host2"], second
    assert second.plant_outcome == "completed" and second.exit_status["firmware"] == 0
    rogue = e["rogue-host"]
    assert rogue.exit_status["host"] == 5 and "another host" in rogue.last_lines["host"]
