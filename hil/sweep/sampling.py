"""The cases of a study: the grid's cross product, or random, Sobol or Morris samples
(SALib), each a full set of ``inpipe run`` inputs with a key that hashes them."""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.sweep.study import PARAM_PREFIX, RUN_DEFAULTS, Study, Value, coerce
from inpipe.errors import ConfigError
from sim_plant import PAPER_ROBOT


@dataclass(frozen=True)
class Case:
    """One run of a study: its place in the study, its inputs and their key."""

    index: int
    inputs: dict[str, Value]
    key: str


def canonical_inputs(inputs: dict[str, Value]) -> dict[str, Value]:
    """``inputs`` with every run default filled in and every parameter that equals its
    default left out, so that equal runs have equal keys however they were written."""
    out: dict[str, Value] = dict(RUN_DEFAULTS)
    for name, value in inputs.items():
        if name.startswith(PARAM_PREFIX):
            default = getattr(PAPER_ROBOT, name[len(PARAM_PREFIX):])
            if value == default:
                continue
        out[name] = value
    return dict(sorted(out.items()))


def case_key(inputs: dict[str, Value]) -> str:
    """The case's key: SHA-256 (first 16 hex digits) of its canonical inputs as JSON."""
    text = json.dumps(canonical_inputs(inputs), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def salib_problem(study: Study) -> dict[str, Any]:
    """The SALib problem of a sampled study (every axis has bounds)."""
    bounds = []
    for axis in study.axes:
        if axis.bounds is None:
            raise ConfigError(f"axis {axis.name}: sampling needs bounds")
        bounds.append(list(axis.bounds))
    return {"num_vars": len(study.axes), "names": [a.name for a in study.axes],
            "bounds": bounds}


def sample_matrix(study: Study) -> np.ndarray:
    """The sampled axis values, one row per case (random, sobol, morris)."""
    s = study.sampling
    if s.n is None:
        raise ConfigError(f"sampling {s.method!r} needs n")
    problem = salib_problem(study)
    if s.method == "random":
        rng = np.random.default_rng(s.seed)
        low = np.array([b[0] for b in problem["bounds"]])
        high = np.array([b[1] for b in problem["bounds"]])
        return np.asarray(rng.uniform(low, high, size=(s.n, len(low))))
    if s.method == "sobol":
        from SALib.sample import sobol

        return np.asarray(sobol.sample(problem, s.n, calc_second_order=False, seed=s.seed))
    if s.method == "morris":
        from SALib.sample import morris

        return np.asarray(morris.sample(problem, s.n, num_levels=s.num_levels, seed=s.seed))
    raise ConfigError(f"sampling method {s.method!r} draws no samples")


def study_cases(study: Study) -> list[Case]:
    """Every case of ``study`` in order. Grid cases that repeat one another (equal keys)
    are run once; sampled cases keep their rows, since SALib's analysis needs them."""
    base = {name: value for name, value in study.base.items()}
    rows: list[dict[str, Value]]
    if study.sampling.method == "grid":
        names = [a.name for a in study.axes]
        rows = [dict(zip(names, combo, strict=True))
                for combo in itertools.product(*(a.values for a in study.axes))]
    else:
        matrix = sample_matrix(study)
        rows = [{a.name: coerce(a.name, float(x)) for a, x in zip(study.axes, row, strict=True)}
                for row in matrix]
    cases: list[Case] = []
    seen: set[str] = set()
    for values in rows:
        inputs = {**base, **values}
        check_case(inputs)
        key = case_key(inputs)
        if study.sampling.method == "grid" and key in seen:
            continue
        seen.add(key)
        cases.append(Case(len(cases), inputs, key))
    return cases


def check_case(inputs: dict[str, Value]) -> None:
    """The case's parameters must make a valid robot (a one-line error otherwise)."""
    overrides = {name[len(PARAM_PREFIX):]: repr(value) for name, value in inputs.items()
                 if name.startswith(PARAM_PREFIX)}
    if overrides:
        try:
            PAPER_ROBOT.with_overrides(overrides)
        except ConfigError as err:
            where = ", ".join(f"{k}={v}" for k, v in inputs.items())
            raise ConfigError(f"case {where}: {err}") from None


def sensitivity_indices(study: Study, matrix: np.ndarray,
                        outputs: Sequence[float] | np.ndarray) -> dict[str, list[float]]:
    """SALib's indices of one output over the sampled cases, in axis order: Morris
    ``mu_star`` and ``sigma``, or Sobol first-order ``S1`` and total ``ST`` (with their
    confidence half-widths)."""
    problem = salib_problem(study)
    y = np.asarray(outputs, dtype=float)
    s = study.sampling
    if s.method == "morris":
        from SALib.analyze import morris

        res = morris.analyze(problem, matrix, y, num_levels=s.num_levels, seed=s.seed)
        keys: tuple[str, ...] = ("mu_star", "sigma", "mu_star_conf")
    elif s.method == "sobol":
        from SALib.analyze import sobol

        res = sobol.analyze(problem, y, calc_second_order=False, seed=s.seed)
        keys = ("S1", "ST", "S1_conf", "ST_conf")
    else:
        raise ConfigError(f"sampling {s.method!r} has no sensitivity indices")
    return {k: [float(v) for v in np.asarray(res[k], dtype=float)] for k in keys}
