"""Fixtures: the tiny golden networks (real ConvLSTM cells, small trunk) exported once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from model_export.golden import TinyHorizonNet, tiny_model
from model_export.onnx_export import export_step_onnx


@pytest.fixture(scope="session")
def tiny_temporal() -> TinyHorizonNet:
    return tiny_model("temporal")


@pytest.fixture(scope="session")
def tiny_single() -> TinyHorizonNet:
    return tiny_model("single")


@pytest.fixture(scope="session")
def temporal_onnx(tiny_temporal: TinyHorizonNet, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_step_onnx(tiny_temporal, tmp_path_factory.mktemp("export") / "tiny_temporal.onnx")


@pytest.fixture(scope="session")
def single_onnx(tiny_single: TinyHorizonNet, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_step_onnx(tiny_single, tmp_path_factory.mktemp("export") / "tiny_single.onnx")


@pytest.fixture(scope="session")
def content_golden(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A fresh content-shaped golden pair (``tiny_content.onnx``, ``.npz``), exported once."""
    from model_export.golden import write_content_golden

    return write_content_golden(tmp_path_factory.mktemp("content_golden"))


@pytest.fixture(scope="session")
def single_content_onnx(
    tiny_single: TinyHorizonNet, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    """The memoryless tiny network exported content-shaped."""
    from model_export.golden import CONTENT_INPUT_SHAPE

    folder = tmp_path_factory.mktemp("content_single")
    return export_step_onnx(tiny_single, folder / "single.onnx", input_shape=CONTENT_INPUT_SHAPE)
