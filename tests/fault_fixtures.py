"""Pytest fixtures for fault injection (registered in tests/conftest.py)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import can
import numpy as np
import pytest

from dbc import Codec
from hil.buses import fresh_virtual_channel
from hil.faults.injector import FaultInjector, FaultyBus
from hil.faults.plan import FaultPlan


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
