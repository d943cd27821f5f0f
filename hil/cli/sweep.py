"""``inpipe sweep``: a design study, every case a full lockstep run, on Dask."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path
from typing import Any

from hil.cli.options import int_at_least, output_path
from hil.runners.interrupt import Interrupted, handle_signals, interrupted_line
from inpipe.errors import ConfigError
from inpipe.extras import install_hint


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "sweep", help="run a design study (sweep, Monte Carlo, sensitivity) on Dask",
        description="Run every case of a study as a full `inpipe run` (lockstep, full CAN "
                    "path) on Dask: an embedded cluster of worker processes on this machine, "
                    "or an existing one (--scheduler). Rows go to DIR/results.parquet and "
                    "DIR/results.csv as cases finish; running again computes only the "
                    "missing cases. Built-in studies: orientation, climb-envelope, "
                    "estimation-monte-carlo, fault-seeds, sensitivity.")
    parser.add_argument("study", metavar="STUDY",
                        help="a built-in study name or a study TOML file")
    parser.add_argument("--axis", action="append", default=[], metavar="NAME=VALUES",
                        help="vary an input: NAME=V1,V2,... or NAME=START:STOP:NUM (grid), "
                             "NAME=START:STOP (bounds, for random/sobol/morris); replaces "
                             "the study's axis of that name; repeatable")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="fix an input (e.g. seed=2, param.mass_kg=6, network=FILE); "
                             "takes it off the axes; repeatable")
    parser.add_argument("--samples", type=_samples, default=None, metavar="N",
                        help="the sampler's n (random: samples; sobol: base samples; "
                             "morris: trajectories) instead of the study's")
    parser.add_argument("--workers", type=_workers, default=os.cpu_count() or 1,
                        metavar="N", help="worker processes of the embedded cluster "
                        "(default: the number of cores)")
    parser.add_argument("--scheduler", metavar="ADDRESS", default=None,
                        help="use an existing Dask cluster, e.g. tcp://127.0.0.1:8786")
    parser.add_argument("--out", type=output_path, metavar="DIR", default=None,
                        help="results folder (default: sweep-STUDYNAME)")
    parser.add_argument("--retry-failed", action="store_true",
                        help="run again the cases whose rows say they failed")
    parser.add_argument("--list", action="store_true",
                        help="print the cases and their keys; run nothing")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=_do_sweep)


def _workers(text: str) -> int:
    return int_at_least(text, 1, "number of workers")


def _samples(text: str) -> int:
    return int_at_least(text, 1, "number of samples")


def _do_sweep(args: argparse.Namespace) -> int:
    try:
        import distributed  # its import sets its loggers' levels: quieten them after it

        from hil.sweep.execute import run_study
        from hil.sweep.sampling import study_cases
        from hil.sweep.study import load_study, with_cli
        from hil.sweep.summary import write_summary
    except ModuleNotFoundError as err:
        raise ConfigError(f"inpipe sweep needs {err.name}: {install_hint('sweep')}") from None
    if not getattr(args, "verbose", False):  # Dask's own INFO lines (cluster start, close)
        logging.getLogger(distributed.__name__).setLevel(logging.ERROR)
    study = with_cli(load_study(args.study), args.axis, args.set, args.samples)
    if args.list:
        for case in study_cases(study):
            values = ", ".join(f"{k}={v}" for k, v in case.inputs.items())
            print(f"{case.key}  {values}")
        return 0
    out: Path = args.out if args.out is not None else Path(f"sweep-{study.name}")
    bar = None if args.quiet else _ProgressBar()
    with handle_signals(polled=False):  # the finished cases' rows are stored as they come
        try:
            run = run_study(study, out, workers=args.workers, scheduler=args.scheduler,
                            retry_failed=args.retry_failed,
                            progress=None if bar is None else bar.update)
        except Interrupted as err:
            if bar is not None:
                bar.close()
            print(interrupted_line("inpipe sweep", err.signum,
                                   f"the finished cases' rows are in {out}; run again to "
                                   "compute the rest"), file=sys.stderr, flush=True)
            return err.exit_status
        finally:
            if bar is not None:
                bar.close()
    from hil.sweep.store import ResultStore

    summary = write_summary(study, run, ResultStore(out).frame(), out)
    print(f"study {study.name}: {len(run.cases)} cases, {run.computed} computed "
          f"({run.failed} failed), {run.skipped} from earlier runs, {run.wall_s:.1f} s on "
          f"{run.workers} worker(s); results in {out}/results.parquet, summary {summary}")
    return 0


class _ProgressBar:
    """tqdm on stderr (rate and ETA), from the moment the cases are submitted."""

    def __init__(self) -> None:
        self._bar: Any = None

    def update(self, done: int, total: int, row: dict[str, Any] | None) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit="case", file=sys.stderr, dynamic_ncols=True)
        self._bar.update(done - self._bar.n)
        if row is not None and row.get("status") == "failed":
            self._bar.set_postfix_str(f"last failed: {row.get('error')}"[:60])

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
