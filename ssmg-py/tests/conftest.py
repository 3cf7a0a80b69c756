"""Shared fixtures. The `ssmg` command is a peer: without it a test fails with one line.
The shared floorplans are data: as in the Rust tests, without them a test says so in
one line (a skip, listed by `pytest -rs`) and passes over the data."""

from __future__ import annotations

import os
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))


@pytest.fixture(scope="session")
def floorplans() -> pathlib.Path:
    d = pathlib.Path(os.environ.get("SSMG_FLOORPLANS", ROOT.parent / "shared" / "floorplans"))
    if not (d / "ros_maps").is_dir():
        pytest.skip(f"no floorplans at {d}: set SSMG_FLOORPLANS")
    return d


@pytest.fixture(scope="session")
def ssmg_bin() -> pathlib.Path:
    env = os.environ.get("SSMG_BIN")
    candidates = [pathlib.Path(env)] if env else [ROOT / "target" / p / "ssmg" for p in ("debug", "release")]
    for c in candidates:
        if c.is_file():
            return c
    pytest.fail("no ssmg binary: run `cargo build -p ssmg` or set SSMG_BIN", pytrace=False)
