"""Shared fixtures: the three vehicles of SPEC §2 and a helper to write bad config files."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.model.params import VehicleParams, load_named_vehicle

VEHICLES = ("modulo_x8", "dji_s500", "tarot650")


@pytest.fixture(params=VEHICLES)
def vehicle(request: pytest.FixtureRequest) -> VehicleParams:
    return load_named_vehicle(request.param)


@pytest.fixture
def x8() -> VehicleParams:
    return load_named_vehicle("modulo_x8")


@pytest.fixture
def tarot() -> VehicleParams:
    return load_named_vehicle("tarot650")


@pytest.fixture
def write_toml(tmp_path: Path):
    """Write ``text`` to a TOML file in a temporary folder and return its path."""

    def write(text: str, name: str = "bad.toml") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write
