"""What the commands say: the paper's traverse time only for its network, each command's
own header, what a node listens on, a normal end of a node, scripts' --help."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys

import can
import pytest

from dbc import load_codec
from hil.analysis.report import format_table
from hil.buses import describe_bus
from hil.runners.processes import ServeTimeouts, serve_firmware
from hil.scenario import Scenario, make_firmware, prepare_run
from tests.fakes import ListBus
from tests.helpers import ROOT


@pytest.fixture
def short_report(short_run):
    return short_run.result.report


def test_paper_traverse_time_only_for_the_paper_network(short_report):
    assert "60.04" not in format_table(short_report)
    paper = dataclasses.replace(short_report, scenario="paper")
    assert "the paper quotes 60.04 s" in format_table(paper)


def test_plant_table_has_its_own_header(short_report):
    assert format_table(short_report, "inpipe plant").startswith("inpipe plant: network short")
    assert format_table(short_report).startswith("inpipe run: network short")


class _SilentBus(can.BusABC):
    """A bus that keeps python-can's default channel_info ("unknown")."""

    def __init__(self) -> None:
        super().__init__(channel="can3")

    def send(self, msg, timeout=None):
        pass

    def _recv_internal(self, timeout):
        return None, False


def test_listening_on_names_interface_and_channel():
    bus = _SilentBus()
    try:
        assert describe_bus(bus, "pcan", "PCAN_USBBUS1") == "pcan channel PCAN_USBBUS1"
        assert describe_bus(bus, None, None) == "_SilentBus (default channel)"
    finally:
        bus.shutdown()
    virtual = can.Bus(interface="virtual", channel="inpipe-describe")
    try:
        assert describe_bus(virtual, "virtual", None) == virtual.channel_info
    finally:
        virtual.shutdown()


def test_normal_end_of_the_firmware_node(short_network):
    scenario = Scenario(network=short_network)
    setup = prepare_run(scenario, None, None)
    bus = ListBus()
    firmware = make_firmware(scenario, setup.params, setup.network, setup.codec, bus)
    bus.inbox.append(load_codec().message("SIM_Sync", {"SimTime": 0.0, "Cycle": 0}))
    said: list[str] = []
    rc = serve_firmware(firmware, bus,  # type: ignore[arg-type]
                        timeouts=ServeTimeouts(start_s=5.0, idle_s=0.2), say=said.append)
    assert rc == 0
    assert said[-1].startswith("run over: SIM_Sync silent for 0.2 s after cycle")
    assert "FAULT" not in said[-1]


@pytest.mark.parametrize("script", ["results_tables.py", "estimation_table.py"])
def test_scripts_help_runs_nothing(script, capsys, monkeypatch):
    spec = importlib.util.spec_from_file_location("script", ROOT / "scripts" / script)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "script", module)  # dataclasses look it up
    spec.loader.exec_module(module)

    def no_run(*args, **kwargs):
        raise AssertionError("--help ran a traverse")

    monkeypatch.setattr(module, "run_lockstep", no_run, raising=False)
    with pytest.raises(SystemExit) as done:
        module.main(["--help"])
    assert done.value.code == 0 and "usage:" in capsys.readouterr().out
