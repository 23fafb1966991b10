"""Shared fixtures: one simulated record and its model for the whole session."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

import softctl

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def record_path(tmp_path_factory) -> Path:
    """A 150 s staircase on the nominal unit, seed 0, as a dataset CSV and sidecar."""
    path = tmp_path_factory.mktemp("record") / "data.csv"
    softctl.Simulator(unit=0, seed=0).collect(seconds=150, hold=3, out=path)
    return path


@pytest.fixture(scope="session")
def model(record_path) -> softctl.Model:
    return softctl.identify(record_path)


@pytest.fixture(scope="session")
def cli() -> Path:
    """The `softctl` binary of this workspace (built when no build is there)."""
    for profile in ("debug", "release"):
        exe = REPO / "target" / profile / "softctl"
        if exe.exists():
            return exe
    subprocess.run(
        ["cargo", "build", "--locked", "-q", "-p", "softctl", "--bin", "softctl"],
        cwd=REPO,
        check=True,
        env={**os.environ, "CARGO_TERM_COLOR": "never"},
    )
    return REPO / "target" / "debug" / "softctl"
