"""Fuzz: the frame decoder, the log-line parser, the fault-plan reader."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.cli.decode import parse_line
from hil.faults.plan import plan_from_mapping
from inpipe.errors import ConfigError, FrameError
from tests.fuzzing import Sent, corrupted_frames, frames, sent_frames
from tests.helpers import documented_crc

pytestmark = pytest.mark.fuzz


@given(frames)
def test_decode_returns_or_raises_frame_error(codec, msg):
    """Anything: FrameError, or a frame of ours that is intact by every check."""
    try:
        d = codec.decode(msg)
    except FrameError:
        return
    info = codec.info(d.name)
    assert msg.arbitration_id == info.frame_id and not msg.is_extended_id
    assert len(msg.data) == info.length
    assert set(d.signals) == set(info.signals)
    assert (d.counter is not None) == info.protected
    if info.e2e_data_id is not None:
        assert d.counter is not None and 0 <= d.counter <= 14
        assert msg.data[0] == documented_crc(info.e2e_data_id, bytes(msg.data))


@given(sent_frames())
def test_decode_gives_back_the_values_sent(codec, sent: Sent):
    d = codec.decode(sent.msg)
    assert d.name == sent.name and d.counter == sent.counter
    for name, value in sent.values.items():
        assert d.signals[name] == pytest.approx(value, rel=1e-9, abs=1e-9), name


@given(corrupted_frames())
def test_one_corrupted_byte_is_always_caught(codec, msg):
    """The CRC-8 catches every error burst of up to 8 bits: any one byte changed."""
    with pytest.raises(FrameError, match="CRC"):
        codec.decode(msg)


_line_chars = st.sampled_from(list("0123456789abcdefABCDEF#R().  \tvcan-x\x00é"))


@given(st.one_of(st.text(max_size=60), st.text(_line_chars, max_size=60)))
def test_log_line_parser_returns_or_raises_value_error(text):
    try:
        msg = parse_line(text)
    except ValueError:
        return
    if msg.is_error_frame:
        return
    assert len(msg.data) <= (64 if msg.is_fd else 8)
    assert msg.is_extended_id or msg.arbitration_id <= 0x7FF
    if not msg.is_remote_frame:  # the data are the line's
        assert bytes(msg.data).hex().upper() in text.upper()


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
    assert plan.name == data.get("name", "fuzz")  # the file's stem without a name
    assert len(plan.faults) == len(data.get("fault", []))
