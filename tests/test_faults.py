"""The fault-injecting bus: each fault kind, determinism, plan time from the frames."""

from __future__ import annotations

import can
import pytest

from dbc import E2EState
from hil.faults.plan import FaultPlan, FaultSpec
from inpipe.errors import FrameError
from tests.helpers import drain


def frames(codec, n, name="PLANT_MotorEncoder", t0=0.0, dt=0.02):
    e2e = E2EState()
    return [codec.message(name, {"ShaftCount": k, "MotorCurrent": 0.1, "SupplyVoltage": 24},
                          e2e, timestamp=t0 + k * dt) for k in range(n)]


def send_all(tx, msgs):
    for m in msgs:
        tx.send(m)


def test_no_faults_passes_everything(codec, faulty_pair):
    tx, rx, inj = faulty_pair(FaultPlan("none"))
    msgs = frames(codec, 20)
    send_all(tx, msgs)
    got = drain(rx)
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in msgs]
    assert inj.stats.total == 0


def test_drop_rate_and_determinism(codec, faulty_pair):
    plan = FaultPlan("d", (FaultSpec("drop", probability=0.2),))
    runs = []
    for _ in range(2):
        tx, rx, inj = faulty_pair(plan, seed=7)
        send_all(tx, frames(codec, 2000))
        runs.append([bytes(m.data) for m in drain(rx)])
        assert inj.stats.injected["drop"] == 2000 - len(runs[-1])
    assert runs[0] == runs[1]
    assert 0.17 < 1 - len(runs[0]) / 2000 < 0.23
    tx, rx, _ = faulty_pair(plan, seed=8)
    send_all(tx, frames(codec, 2000))
    assert [bytes(m.data) for m in drain(rx)] != runs[0]


def test_bitflip_is_one_bit_and_caught_by_e2e(codec, faulty_pair):
    tx, rx, inj = faulty_pair(FaultPlan("f", (FaultSpec("bitflip"),)))
    msgs = frames(codec, 50)
    send_all(tx, msgs)
    for sent, got in zip(msgs, drain(rx), strict=True):
        diff = int.from_bytes(sent.data, "big") ^ int.from_bytes(got.data, "big")
        assert bin(diff).count("1") == 1
        assert inj.is_corrupted(got)
        with pytest.raises(FrameError, match="CRC"):
            codec.decode(got)
    assert sum(1 for m in msgs if inj.is_corrupted(m)) == 0


def test_duplicate_reorder_delay(codec, faulty_pair):
    msgs = frames(codec, 6)
    tx, rx, _ = faulty_pair(FaultPlan("dup", (FaultSpec("duplicate"),)))
    send_all(tx, msgs)
    assert len(drain(rx)) == 12
    tx, rx, _ = faulty_pair(FaultPlan("re", (FaultSpec("reorder", probability=1.0),)))
    send_all(tx, msgs[:4])
    order = [codec.decode(m).signals["ShaftCount"] for m in drain(rx)]
    assert order == [1, 0, 3, 2]
    tx, rx, _ = faulty_pair(FaultPlan("de", (FaultSpec("delay", delay_s=0.05,
                                                       end_s=0.001),)))
    send_all(tx, msgs)  # the first frame (t=0) is held 50 ms: out just before the t=0.06 frame
    order = [codec.decode(m).signals["ShaftCount"] for m in drain(rx)]
    assert order == [1, 2, 0, 3, 4, 5]


def test_silence_window_in_frame_time(codec, faulty_pair):
    tx, rx, inj = faulty_pair(FaultPlan("s", (FaultSpec("silence", start_s=0.1, end_s=0.2),)))
    send_all(tx, frames(codec, 20))
    got = [m.timestamp for m in drain(rx)]
    assert all(not 0.1 <= t < 0.2 for t in got) and len(got) == 15
    assert inj.stats.injected["silence"] == 5


def test_silence_filters_by_id(codec, faulty_pair):
    host = codec.info("HOST_Command").frame_id
    tx, rx, _ = faulty_pair(FaultPlan("s", (FaultSpec("silence", ids=(host,)),)))
    send_all(tx, frames(codec, 5))
    assert len(drain(rx)) == 5


def test_freeze_counter_keeps_crc_valid(codec, faulty_pair):
    tx, rx, _ = faulty_pair(FaultPlan("fz", (FaultSpec("freeze_counter", start_s=0.05),)))
    send_all(tx, frames(codec, 10))
    counters = [codec.decode(m).counter for m in drain(rx)]
    assert counters == [0, 1, 2, 3, 3, 3, 3, 3, 3, 3]


def test_replay_resends_an_old_frame(codec, faulty_pair):
    tx, rx, inj = faulty_pair(FaultPlan("rp", (FaultSpec("replay", replay_age=3),)))
    send_all(tx, frames(codec, 6))
    counts = [codec.decode(m).signals["ShaftCount"] for m in drain(rx)]
    assert counts == [0, 1, 2, 3, 0, 4, 1, 5, 2]
    assert inj.stats.injected["replay"] == 3


def test_babble_floods_at_rate_in_plan_time(codec, faulty_pair):
    plan = FaultPlan("b", (FaultSpec("babble", start_s=0.0, end_s=0.5, rate_hz=1000.0),))
    tx, rx, inj = faulty_pair(plan)
    send_all(tx, frames(codec, 50))  # 0 .. 0.98 s
    got = drain(rx)
    flood = [m for m in got if m.arbitration_id == 0]
    assert len(flood) == 500 and inj.stats.injected["babble"] == 500
    assert len(got) == 550


def test_rx_side_wrapper(codec, make_injector):
    from hil.buses import fresh_virtual_channel
    from hil.faults.injector import FaultyBus
    ch = fresh_virtual_channel()
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    rx = FaultyBus(can.Bus(interface="virtual", channel=ch, preserve_timestamps=True),
                   make_injector(FaultPlan("d", (FaultSpec("drop"),))), side="rx")
    try:
        send_all(tx, frames(codec, 5))
        assert drain(rx) == []
    finally:
        tx.shutdown()
        rx.shutdown()


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"kind": "explode"}, "unknown fault kind"),
    ({"kind": "drop", "probability": 1.5}, "probability"),
    ({"kind": "drop", "start_s": 2.0, "end_s": 1.0}, "start_s < end_s"),
    ({"kind": "babble"}, "rate_hz must be > 0"),
    ({"kind": "drop", "ids": (0x800,)}, "11-bit"),
])
def test_bad_specs(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        FaultSpec(**kwargs)


def test_sim_only_frames_spared_unless_asked(codec, faulty_pair):
    sync = [codec.message("SIM_Sync", {"SimTime": k * 0.02, "Cycle": k}, timestamp=k * 0.02)
            for k in range(10)]
    tx, rx, _ = faulty_pair(FaultPlan("d", (FaultSpec("drop"),)))
    send_all(tx, sync + frames(codec, 5))
    assert [m.arbitration_id for m in drain(rx)] == [m.arbitration_id for m in sync]
    tx, rx, _ = faulty_pair(FaultPlan("d", (FaultSpec("drop", sim_only=True),)))
    send_all(tx, sync)
    assert drain(rx) == []
    tx, rx, _ = faulty_pair(FaultPlan("d", (FaultSpec("drop", ids=(sync[0].arbitration_id,)),)))
    send_all(tx, sync)
    assert drain(rx) == []


def test_a_genuine_frame_never_counts_as_made(make_injector):
    """The injector knows its own frames by object id; a made frame that was dropped
    before being sent must not pass its id on to a genuine frame (CPython hands a
    collected object's id to the next one), or genuine frames count as injected."""
    import gc

    injector = make_injector(FaultPlan("none"))
    for _ in range(200):
        injector._made_frame(can.Message(arbitration_id=0x100, data=b"\x00"))
    gc.collect()
    genuine = [can.Message(arbitration_id=0x101, data=b"\x01") for _ in range(200)]
    assert not any(injector.was_made(msg) for msg in genuine)
    assert injector.stats.injected_frames == 0
