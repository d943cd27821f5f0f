"""Offline replay: a recorded log fed back through a fresh firmware model (so through its
estimator); the estimate frames it sends, to compare with the ones in the log."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from dbc import Codec, load_codec
from firmware_model import Firmware
from firmware_model.estimator import ESTIMATE_FRAMES, MAP_FRAMES
from hil.analysis.estimation import EstimationCollector
from hil.analysis.series import SeriesSetup
from hil.runners.drivers import LockstepDriver
from inpipe.errors import ConfigError


class CaptureBus:
    """A bus port that keeps what the firmware sends and never receives anything."""

    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return None


@dataclass
class ReplayResult:
    """Estimate frames as logged (live) and as recomputed offline, cycle by cycle."""

    live: list[can.Message]
    replayed: list[can.Message]
    collector: EstimationCollector

    @property
    def identical(self) -> bool:
        return len(self.live) == len(self.replayed) and all(
            a.arbitration_id == b.arbitration_id and bytes(a.data) == bytes(b.data)
            for a, b in zip(self.live, self.replayed, strict=True))

    def mismatches(self) -> int:
        count = abs(len(self.live) - len(self.replayed))
        return count + sum(1 for a, b in zip(self.live, self.replayed, strict=False)
                           if a.arbitration_id != b.arbitration_id
                           or bytes(a.data) != bytes(b.data))


def read_log(path: Path) -> Iterator[can.Message]:
    """The frames of a log in any format python-can reads (:mod:`hil.analysis.logfiles`)."""
    from hil.analysis.logfiles import read_frames

    yield from read_frames(path)


def replay_frames(frames: Iterable[can.Message], firmware_config: Any, setup: SeriesSetup,
                  codec: Codec | None = None) -> ReplayResult:
    """Feed a run's frames through a fresh firmware model, as the live firmware got them:
    every frame not sent by the firmware, in log order (the firmware steps on SIM_Sync);
    ``setup``: the network, calibration and speed the estimation figures are taken with.
    """
    codec = codec or load_codec()
    bus = CaptureBus()
    firmware = Firmware(bus, firmware_config, codec)
    driver = LockstepDriver(firmware, bus)
    if firmware.estimator is None:
        raise ConfigError("replay: the firmware configuration has no estimator")
    estimate_ids = {codec.info(name).frame_id for name in MAP_FRAMES + ESTIMATE_FRAMES}
    fw_ids = {i.frame_id for i in codec.messages if "FW" in i.senders}
    collector = EstimationCollector(codec, setup)
    live: list[can.Message] = []
    replayed: list[can.Message] = []
    for msg in frames:
        if msg.is_extended_id:
            continue
        if msg.arbitration_id in estimate_ids:
            live.append(msg)
        if msg.arbitration_id in fw_ids:
            continue
        collector.on_message_received(msg)
        driver.handle(msg)
        for out in bus.sent:
            if out.arbitration_id in estimate_ids:
                replayed.append(out)
                collector.on_message_received(out)
        bus.sent.clear()
    return ReplayResult(live, replayed, collector)


