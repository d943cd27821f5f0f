from __future__ import annotations

from pathlib import Path

import pytest

from dbc import Codec, load_codec

DATA = Path(__file__).with_name("data")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def codec() -> Codec:
    return load_codec()


@pytest.fixture(scope="session")
def short_network() -> Path:
    return DATA / "short.toml"
