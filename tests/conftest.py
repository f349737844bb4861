"""Shared fixtures: where the real data lives (skip cleanly when it is absent), and scripts that
are not packages (``bench/``, ``docs/results/``, test helpers) loaded by path."""

from __future__ import annotations

import importlib.util
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("HORIZON_SHARED_DATA", REPO.parent / "shared" / "data"))


def _load_by_path(relative: str) -> ModuleType:
    """The module at ``REPO / relative`` (once per session), or a skip when the file is absent
    (the serve-only runtime test copies the service and its tests only)."""
    path = REPO / relative
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    name = "repo_" + relative.removesuffix(".py").replace("/", "_")
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # before exec: dataclasses look their module up
        spec.loader.exec_module(module)
    return sys.modules[name]


@pytest.fixture(scope="session")
def load_script() -> Callable[[str], ModuleType]:
    """``load_script("bench/load.py")``: a script of the repository as a module."""
    return _load_by_path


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
