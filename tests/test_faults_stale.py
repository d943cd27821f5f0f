"""The injector's stale-data kinds: replay of any age, a stored frame replayed, frozen
values with a live counter, CAN FD, intermittent babble, and the accounting of injected
frames by what the receiver did with them."""

from __future__ import annotations

import can
import pytest

from dbc import E2EState
from hil.faults.injector import FaultyBus, _Channel
from hil.faults.plan import FaultPlan, FaultSpec, load_plan
from inpipe.errors import FrameError
from tests.helpers import drain


def encoder_frames(codec, n, e2e=None, t0=0.0):
    e2e = e2e or E2EState()
    return [codec.message("PLANT_MotorEncoder", {"ShaftCount": 10 * k, "MotorCurrent": 0.1,
                                                 "SupplyVoltage": 24}, e2e,
                          timestamp=t0 + 0.02 * k) for k in range(n)]


@pytest.mark.parametrize("age", [5, 13, 14, 15, 40])
def test_replay_of_any_age(codec, faulty_pair, age):
    tx, rx, inj = faulty_pair(FaultPlan("r", (FaultSpec("replay", replay_age=age),)))
    sent = encoder_frames(codec, age + 10)
    for m in sent:
        tx.send(m)
    got = drain(rx)
    assert inj.stats.injected["replay"] == 10
    # after frame k comes a copy of frame k - age
    first = got.index(next(m for m in got if bytes(m.data) == bytes(sent[age].data)))
    assert bytes(got[first + 1].data) == bytes(sent[0].data)


def test_stored_frame_replayed_after_each_match(codec, faulty_pair):
    plan = FaultPlan("s", (FaultSpec("replay", start_s=1.0, store_match="Request=ARM"),))
    tx, rx, inj = faulty_pair(plan)
    e2e = E2EState()

    def host(request, t):
        return codec.message("HOST_Command", {"Request": request, "TargetSpeed": 50.0,
                                              "ArmToken": 7}, e2e, timestamp=t)
    arm = host(1, 0.0)
    tx.send(arm)
    for k in range(1, 10):
        tx.send(host(2, 0.2 * k))
    got = drain(rx)
    replays = [m for m in got if bytes(m.data) == bytes(arm.data)]
    assert len(replays) == 1 + 5  # the original, then one after each frame from 1 s on
    assert inj.stats.injected["replay"] == 5


def test_frozen_value_keeps_counter_and_crc_live(codec, faulty_pair):
    plan = FaultPlan("v", (FaultSpec("freeze_value", start_s=0.1, signals=("ShaftCount",)),))
    tx, rx, inj = faulty_pair(plan)
    for m in encoder_frames(codec, 20):
        tx.send(m)
    decoded = [codec.decode(m) for m in drain(rx)]  # every CRC still matches
    counts = [int(d.signals["ShaftCount"]) for d in decoded]
    counters = [d.counter for d in decoded]
    assert counts[5:] == [counts[5]] * 15 and counts[:5] == [0, 10, 20, 30, 40]
    assert counters == [k % 15 for k in range(20)]
    assert inj.stats.injected["freeze_value"] == 14


def test_fd_frames(codec, faulty_pair):
    tx, rx, _ = faulty_pair(FaultPlan("fd", (FaultSpec("fd"),)))
    for m in encoder_frames(codec, 3):
        tx.send(m)
    got = drain(rx)
    assert all(m.is_fd for m in got)
    with pytest.raises(FrameError, match="CAN FD"):
        codec.decode(got[0])


def test_intermittent_babble_floods_only_in_its_on_phases(codec, make_injector):
    spec = FaultSpec("babble", start_s=1.0, end_s=2.0, rate_hz=3000.0, on_s=0.02, off_s=0.02)
    inj = make_injector(FaultPlan("b", (spec,)))
    inj.process(encoder_frames(codec, 1, t0=2.5)[0], _Channel())
    assert inj.stats.injected["babble"] == 1500  # half of 1 s at 3000 frames/s


def test_accounting_of_injected_frames(codec, make_injector):
    """Two wrapped buses on one virtual channel: the receiver learns which frames were
    injected and the stats count what its checks did with them."""
    from hil.buses import fresh_virtual_channel
    channel = fresh_virtual_channel()
    inj = make_injector(FaultPlan("d", (FaultSpec("duplicate"),)))
    inj.track_receivers = True
    tx = FaultyBus(can.Bus(interface="virtual", channel=channel), inj)
    rx = FaultyBus(can.Bus(interface="virtual", channel=channel), inj)
    try:
        for m in encoder_frames(codec, 5):
            tx.send(m)
        seen = []
        while (m := rx.recv(timeout=0.0)) is not None:
            seen.append(rx.last_injected)
            (rx.rejected if rx.last_injected else rx.accepted)(m)
        assert seen == [False, True] * 5
        assert inj.stats.injected_frames == 5
        assert inj.stats.injected_rejected == 5 and inj.stats.injected_accepted == 0
        assert inj.stats.collateral_rejected == 0
    finally:
        tx.shutdown()
        rx.shutdown()


@pytest.mark.parametrize("name", ["frozen-shaft-value", "frozen-track-value",
                                  "replay-encoder-old", "replay-host-arm", "lost-disarm",
                                  "babbling-intermittent", "babbling-40", "can-fd"])
def test_new_builtin_plans_load(codec, name):
    plan = load_plan(name, codec)
    assert plan.name == name and plan.faults and plan.stop_due
