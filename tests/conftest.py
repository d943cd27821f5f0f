from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from dbc import Codec, load_codec
from tests.fault_fixtures import faulty_pair, make_injector  # noqa: F401  (fixtures)

# The fuzz job: ``pytest -m fuzz --hypothesis-profile=fuzz`` (7 receive paths x 10,000).
settings.register_profile("fuzz", max_examples=10_000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow,
                                                 HealthCheck.function_scoped_fixture])
settings.register_profile("default", max_examples=60, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture])
settings.load_profile("default")

DATA = Path(__file__).with_name("data")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def codec() -> Codec:
    return load_codec()


@pytest.fixture(scope="session")
def short_network() -> Path:
    return DATA / "short.toml"
