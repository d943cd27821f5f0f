"""Long deterministic runs computed in one background process while the suite goes on.

The suite is one process; on a machine with a second core that core would idle. The
session's longest runs (the paper traverses, the other differentials, the second seed,
the fault campaigns) only return plain data (report dicts, rows, log bytes), so
``tests/conftest.py`` hands them, after collection and only when a collected test needs
them, to a single worker process started with ``spawn`` (a fresh interpreter: nothing
of the suite's state is inherited). A fixture that needs one waits for its result. The
runs are seeded, so where they run does not change a byte (the golden log's run stays in
the suite's own process all the same).

The jobs are module-level functions of this module so that the worker can import them.
"""

from __future__ import annotations

import contextlib
import io
import json
import multiprocessing
import tempfile
from collections.abc import Callable
from multiprocessing.pool import AsyncResult, Pool
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hil.analysis.reports import CampaignRow


def traverse_report(kwargs: dict[str, Any], log: Path | None = None) -> dict[str, Any]:
    """The report of ``run_lockstep(Scenario(**kwargs))`` (and its log at ``log``)."""
    from hil.runners.lockstep import run_lockstep
    from hil.scenario import Scenario

    return run_lockstep(Scenario(**kwargs), log_path=log).report.to_json()


def report_and_log(kwargs: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    """:func:`traverse_report` and the bytes of the run's candump log."""
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "run.log"
        return traverse_report(kwargs, log), log.read_bytes()


def campaign_rows(plans: list[str], kwargs: dict[str, Any], start_s: float
                  ) -> list[CampaignRow]:
    """The rows of ``run_campaign`` for the built-in ``plans`` on ``Scenario(**kwargs)``."""
    from dbc import load_codec
    from hil.faults.campaign import run_campaign
    from hil.faults.plan import load_plan
    from hil.scenario import Scenario

    codec = load_codec()
    return run_campaign([load_plan(name, codec) for name in plans], Scenario(**kwargs),
                        start_s=start_s, codec=codec)


def cli_json(argv: list[str]) -> tuple[int, str, str, Any]:
    """``inpipe ARGV --json FILE`` in the worker: exit status, stdout, stderr and the
    JSON it wrote (None: none)."""
    from tests.helpers import cli

    with tempfile.TemporaryDirectory() as folder:
        out_file = Path(folder) / "out.json"
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = cli([*argv, "--json", str(out_file)])
        data = json.loads(out_file.read_text()) if out_file.exists() else None
    return status, out.getvalue(), err.getvalue(), data


class Background:
    """One worker process and the jobs given to it, by name."""

    def __init__(self) -> None:
        self._pool: Pool | None = None
        self._jobs: dict[str, AsyncResult[Any]] = {}

    def submit(self, name: str, fn: Callable[..., Any], *args: Any) -> None:
        if name in self._jobs:
            return
        if self._pool is None:
            self._pool = multiprocessing.get_context("spawn").Pool(1)
        self._jobs[name] = self._pool.apply_async(fn, args)

    def result(self, name: str, fn: Callable[..., Any], *args: Any) -> Any:
        """The job's result; computed here and now if it was never submitted."""
        job = self._jobs.get(name)
        return fn(*args) if job is None else job.get()

    def wait_all(self) -> None:
        """Wait until every submitted job has finished (the worker then idles)."""
        for job in self._jobs.values():
            job.wait()

    def close(self) -> None:
        """End the worker (jobs not collected are dropped)."""
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None
        self._jobs.clear()
