"""Shared fixtures: where the real data lives (skip cleanly when it is absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("HORIZON_SHARED_DATA", REPO.parent / "shared" / "data"))


def _require(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not available: {path} is absent")
    return path


@pytest.fixture(scope="session")
def shared_data() -> Path:
    return _require(SHARED_DATA)


@pytest.fixture(scope="session")
def kitti_raw() -> Path:
    return _require(SHARED_DATA / "kitti_raw")


@pytest.fixture(scope="session")
def yud_root() -> Path:
    return _require(SHARED_DATA / "yud" / "YorkUrbanDB")


@pytest.fixture(scope="session")
def dashcam_clip() -> Path:
    return _require(SHARED_DATA / "dashcam" / "solidWhiteRight.mp4")


@pytest.fixture(scope="session")
def kitti_odometry_root() -> Path:
    return _require(SHARED_DATA / "kitti_odometry")
