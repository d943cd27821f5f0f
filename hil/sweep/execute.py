"""Run a study's missing cases on Dask and store each row as it finishes.

By default an embedded ``distributed.LocalCluster`` of worker processes on this machine
(one thread each: a case is one single-threaded lockstep run, so processes are what run
cases side by side); with ``scheduler`` an existing cluster (``dask scheduler`` and
``dask worker`` processes, started by hand). Rows arrive in the order cases finish and
are kept at once (:class:`~hil.sweep.store.ResultStore`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.analysis.schema import check
from hil.sweep.case import case_row_head, run_case
from hil.sweep.sampling import Case, study_cases
from hil.sweep.store import ResultStore
from hil.sweep.study import Study
from inpipe.errors import ConfigError

#: Called with (cases done, cases to do, the finished case's row): once with (0, n, None)
#: when the cases are submitted, then after each finished case.
Progress = Callable[[int, int, dict[str, Any] | None], None]
#: How long to wait for an existing scheduler to answer.
CONNECT_TIMEOUT_S = 20.0


@dataclass(frozen=True)
class SweepRun:
    """What one ``inpipe sweep`` did."""

    cases: list[Case]
    computed: int  # cases run now
    skipped: int  # cases that already had a row
    failed: int  # of the computed ones
    wall_s: float
    workers: int


def check_inputs(cases: Sequence[Case]) -> None:
    """Every network and fault plan the cases name must load (before anything runs)."""
    from dbc import load_codec
    from hil.faults.plan import load_plan
    from sim_plant import load_network

    for network in sorted({str(c.inputs.get("network", "paper")) for c in cases}):
        load_network(network)
    codec = load_codec()
    for plan in sorted({str(c.inputs["faults"]) for c in cases
                        if c.inputs.get("faults") is not None}):
        load_plan(plan, codec)


@contextmanager
def dask_client(workers: int, scheduler: str | None) -> Iterator[Any]:
    """A client of an embedded LocalCluster of ``workers`` processes, or of the cluster
    at ``scheduler``."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as err:
            raise ConfigError(f"no Dask scheduler answers at {scheduler}: {err}") from None
        except ValueError as err:
            raise ConfigError(f"--scheduler {scheduler!r}: {err}") from None
        try:
            yield client
        finally:
            client.close()
        return
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    # loopback only: the scheduler, the workers and the scheduler's HTTP server (health
    # and, with bokeh installed, the dashboard) on a free port of 127.0.0.1
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None,
                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                           silence_logs=logging.CRITICAL)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def run_study(study: Study, out: Path, *, workers: int = 2, scheduler: str | None = None,
              retry_failed: bool = False, progress: Progress | None = None) -> SweepRun:
    """Compute the cases of ``study`` that have no row in ``out`` and write each row
    as it finishes."""
    cases = study_cases(study)
    if not cases:
        raise ConfigError(f"study {study.name}: no cases")
    check_inputs(cases)
    store = ResultStore(out)
    if retry_failed:
        store.drop(store.failed_keys() & {c.key for c in cases})
    done = store.keys
    todo: dict[str, Case] = {}
    for case in cases:
        if case.key not in done:
            todo.setdefault(case.key, case)
    pending = list(todo.values())
    skipped = len({c.key for c in cases} & done)
    t0 = time.perf_counter()
    failed = 0
    n_workers = workers
    if pending:
        with dask_client(workers, scheduler) as client:
            n_workers = len(client.scheduler_info().get("workers", {})) or workers
            failed = _compute(client, study, pending, store, progress)
    return SweepRun(cases, len(pending), skipped, failed, time.perf_counter() - t0,
                    n_workers)


def _compute(client: Any, study: Study, pending: Sequence[Case], store: ResultStore,
             progress: Progress | None) -> int:
    from distributed import as_completed

    futures = {client.submit(run_case, c.key, c.inputs, key=f"inpipe-case-{c.key}",
                             pure=False): c for c in pending}
    failed = 0
    if progress is not None:
        progress(0, len(pending), None)
    try:
        for n, future in enumerate(as_completed(list(futures)), start=1):
            case = futures[future]
            if future.status != "finished":  # the worker died, or the task could not run
                err = future.exception() if future.status == "error" else None
                row = case_row_head(case.key, case.inputs)
                row.update(status="failed", error=f"{type(err).__name__}: {err}"
                           if err is not None else f"task {future.status}")
            else:
                row = future.result()
            row["study"] = study.name
            failed += row["status"] == "failed"
            check("sweep-row", row)
            store.add(row)
            future.release()
            if progress is not None:
                progress(n, len(pending), row)
    finally:
        client.cancel(list(futures))
        store.flush()
    return failed
