"""Wrong values in valid frames: the injector's ``set_value`` and ``offset_value`` kinds
(counter and CRC stay live), their plan-file syntax, and the built-in value plans end to
end on the short network (lockstep, full CAN path; ``value_campaign_rows`` in
tests/conftest.py): each latches its own fault and the robot stops, never faster than
the clamp, never driving without the operator's ARM."""

from __future__ import annotations

import pytest

from dbc import E2EState
from hil.faults.plan import BUILTIN_PLANS, VALUE_PLANS, FaultPlan, FaultSpec, load_plan
from inpipe.errors import ConfigError
from tests.helpers import drain

EXPECTED = {
    "supply-0v": "SUPPLY_VOLTAGE", "supply-51v": "SUPPLY_VOLTAGE",
    "accel-32": "IMU_IMPLAUSIBLE", "gyro-3.2": "IMU_IMPLAUSIBLE",
    "spring-20mm": "SPRING_IMPLAUSIBLE", "spring-0mm": "SPRING_IMPLAUSIBLE",
    "odometer-offset": "ODOMETER_MISMATCH",
}


def odometer_frames(codec, counts):
    e2e = E2EState()
    return [codec.message("PLANT_Odometer", {"OdometerCount": c}, e2e, timestamp=0.02 * k)
            for k, c in enumerate(counts)]


def test_set_value_keeps_counter_and_crc_live(codec, faulty_pair):
    plan = FaultPlan("v", (FaultSpec("set_value", start_s=0.05,
                                     values=(("SupplyVoltage", 51.0),)),))
    tx, rx, inj = faulty_pair(plan)
    e2e = E2EState()
    for k in range(6):
        tx.send(codec.message("PLANT_MotorEncoder", {"ShaftCount": 10 * k, "MotorCurrent": 0.1,
                                                     "SupplyVoltage": 24.0}, e2e,
                              timestamp=0.02 * k))
    decoded = [codec.decode(m) for m in drain(rx)]  # every CRC still matches
    assert [float(d.signals["SupplyVoltage"]) for d in decoded] == [24.0] * 3 + [51.0] * 3
    assert [int(d.signals["ShaftCount"]) for d in decoded] == [0, 10, 20, 30, 40, 50]
    assert [d.counter for d in decoded] == list(range(6))
    assert inj.stats.injected["set_value"] == 3


def test_offset_value_wraps_a_counter(codec, faulty_pair):
    plan = FaultPlan("o", (FaultSpec("offset_value", values=(("OdometerCount", 300.0),)),))
    tx, rx, _ = faulty_pair(plan)
    for m in odometer_frames(codec, [0, 65400]):
        tx.send(m)
    assert [int(codec.decode(m).signals["OdometerCount"]) for m in drain(rx)] == [300, 164]


def test_value_kinds_in_a_plan_file(codec, tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('[[fault]]\nkind = "set_value"\nmessages = ["PLANT_Springs"]\n'
                 'values = { CompressionA = 20, CompressionB = 0.5 }\n'
                 '[[fault]]\nkind = "offset_value"\nvalues = { OdometerCount = -40 }\n')
    plan = load_plan(f, codec)
    assert plan.faults[0].values == (("CompressionA", 20.0), ("CompressionB", 0.5))
    assert plan.faults[1].values == (("OdometerCount", -40.0),)


@pytest.mark.parametrize(("text", "needle"), [
    ('[[fault]]\nkind = "set_value"\n', "give the signals' values"),
    ('[[fault]]\nkind = "set_value"\nvalues = ["AccelX"]\n', "'values' must be a table"),
    ('[[fault]]\nkind = "set_value"\nvalues = { AccelX = "x" }\n', "'values' must be a table"),
    ('[[fault]]\nkind = "offset_value"\nvalues = { AccelX = nan }\n', "finite"),
])
def test_bad_value_faults(codec, tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_plan(f, codec)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_value_plans_are_built_in(codec):
    assert set(EXPECTED) == set(VALUE_PLANS) and set(VALUE_PLANS) <= set(BUILTIN_PLANS)
    for name in VALUE_PLANS:
        assert load_plan(name, codec).stop_due


@pytest.mark.slow
@pytest.mark.parametrize("plan", sorted(EXPECTED))
def test_value_plan_latches_its_fault(value_campaign_rows, plan):
    row = value_campaign_rows[plan]
    assert row.outcome == "safe_stop", row
    assert row.fault == EXPECTED[plan]
    cycle = 0.1 if "spring" in plan else 0.02  # the message's cycle (PLANT_Springs 100 ms)
    bound = 0.25 if "spring" in plan else 0.12  # springs: two samples
    assert row.time_to_fault_s is not None and row.time_to_fault_s <= bound, row
    # from the plan's start (its first frame comes up to a cycle later), leaving
    # RUNNING (braked at once, or STOPPING under speed control) in the period it latches
    assert row.time_to_safe_state_s is not None
    assert row.time_to_safe_state_s <= row.time_to_fault_s + cycle + 0.02 + 1e-9, row
    assert row.max_true_speed_mm_s <= 100.0 * 1.05
    assert row.drove_without_arm is False
