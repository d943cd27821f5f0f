"""Fuzz: the frame decoder, the log-line parser, the fault-plan reader."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbc import Decoded
from hil.cli.decode import parse_line
from hil.faults.plan import FaultPlan, plan_from_mapping
from inpipe.errors import ConfigError, FrameError
from tests.fuzzing import frames

pytestmark = pytest.mark.fuzz


@given(frames)
def test_decode_returns_or_raises_frame_error(codec, msg):
    try:
        d = codec.decode(msg)
    except FrameError:
        return
    assert isinstance(d, Decoded)
    info = codec.info(d.name)
    assert len(msg.data) == info.length
    assert (d.counter is not None) == info.protected
    if d.counter is not None:
        assert 0 <= d.counter <= 14


_line_chars = st.sampled_from(list("0123456789abcdefABCDEF#R().  \tvcan-x\x00é"))


@given(st.one_of(st.text(max_size=60), st.text(_line_chars, max_size=60)))
def test_log_line_parser_returns_or_raises_value_error(text):
    try:
        msg = parse_line(text)
    except ValueError:
        return
    assert len(msg.data) <= 8


_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10, 10**6), st.floats(allow_nan=True),
              st.text(max_size=12), st.sampled_from(["drop", "babble", "HOST_Command"])),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
        st.sampled_from(["kind", "probability", "start_s", "end_s", "messages", "rate_hz",
                         "delay_s", "replay_age", "babble_id", "x"]), inner, max_size=5),
    max_leaves=12)


@given(st.dictionaries(st.sampled_from(["name", "expect_stop", "fault", "other"]),
                       _values, max_size=3))
def test_plan_reader_returns_or_raises_config_error(codec, data):
    try:
        plan = plan_from_mapping(data, codec, "fuzz.toml")
    except ConfigError as err:
        assert "\n" not in str(err)
        return
    assert isinstance(plan, FaultPlan)
