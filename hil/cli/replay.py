"""``inpipe replay LOG``: feed a recorded run back through the firmware's estimator.

The firmware model (and so its estimator) gets every frame of the log that it got live,
in the same order; the estimate frames it sends are compared byte for byte with the
ones in the log, and the estimation metrics are recomputed from the log's truth frames.
The robot, network and differential must be those of the recorded run.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import can

from dbc import load_codec
from hil.analysis.estimation import estimation_metrics, format_estimation
from hil.analysis.logfiles import log_format, read_frames
from hil.analysis.replay import replay_frames
from hil.analysis.reports import ReplayReport, as_json
from hil.analysis.series import SeriesSetup
from hil.cli.options import add_map_option, add_scenario_options, output_path, write_json_atomic
from hil.outputs import check_writable
from hil.plant_setup import plant_params
from hil.wiring import estimator_config_for, firmware_config_from
from inpipe.errors import ConfigError
from sim_plant import PAPER_ROBOT, load_network


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "replay", help="re-run the firmware's estimator on a recorded log",
        description="Feed a recorded bus log (any format inpipe run writes) back through the "
                    "firmware model offline; check its estimate frames against the log's "
                    "and print the estimation metrics.")
    parser.add_argument("log", type=Path, metavar="LOG", help="bus log of an inpipe run")
    add_scenario_options(parser)
    add_map_option(parser)
    parser.add_argument("--json", type=output_path, metavar="FILE",
                        help="write the recomputed estimation section as JSON")
    parser.set_defaults(func=_do_replay)


def _do_replay(args: argparse.Namespace) -> int:
    log_format(args.log)
    if not args.log.is_file():
        raise ConfigError(f"{args.log}: log file not found")
    if args.json is not None:
        check_writable(args.json, "JSON report")
    codec = load_codec()
    network = load_network(args.network)
    params = PAPER_ROBOT.with_overrides(dict(args.param)) if args.param else PAPER_ROBOT
    params = plant_params(params, network)
    estimator = estimator_config_for(params, network, args.differential,
                                     map_matching=not args.no_map)
    frames = _Counted(read_frames(args.log))
    result = replay_frames(frames, firmware_config_from(params, codec, args.differential,
                                                        estimator=estimator),
                           SeriesSetup.for_run(network, params,
                                               params.nominal_track_speed_mm_s), codec)
    if frames.count == 0:
        raise ConfigError(f"{args.log}: no frames (empty log)")
    if not result.live and not result.replayed:
        raise ConfigError(f"{args.log}: no estimate frames in the log and none recomputed "
                          f"from its {frames.count} frame(s): not a log of an inpipe run "
                          f"with {codec.path.name}")
    metrics = estimation_metrics(result.collector)
    print(format_estimation(metrics))
    same = result.identical
    print(f"replay: {len(result.replayed)} estimate frames recomputed, "
          f"{len(result.live)} in the log: "
          f"{'identical' if same else f'{result.mismatches()} differ'}")
    if args.json is not None:
        write_json_atomic(args.json, as_json(ReplayReport(identical=same, estimation=metrics)),
                          "replay")
    if not same:
        print("replay: the estimates differ from the log (wrong --network, --differential, "
              "--param or --no-map?)", file=sys.stderr)
        return 4
    return 0


class _Counted:
    """An iterable of frames that counts what went through."""

    def __init__(self, frames: Iterable[can.Message]) -> None:
        self.frames = frames
        self.count = 0

    def __iter__(self) -> Iterator[can.Message]:
        for msg in self.frames:
            self.count += 1
            yield msg
