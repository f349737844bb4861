"""``bench/service.py`` in miniature: each stream runs at the shape the service serves its frames
at (a content-shaped model's own choice per frame size), and a micro-batch holds one shape only
(no timing is asserted)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

from service.engine import Engine

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
KITTI, FULL_HD = (1242, 375), (1920, 1080)


@pytest.fixture
def bench(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("bench/service.py")


def test_content_shaped_streams_run_at_their_own_shapes(bench: ModuleType) -> None:
    engine = Engine(GOLDEN / "tiny_content.onnx", intra_op_threads=1)
    shapes = bench.served_shapes(engine, [KITTI, FULL_HD])
    assert shapes == [(96, 32), (96, 56)]  # width 96, heights rounded to the stride 8
    # Four streams, two per shape: a micro-batch never mixes shapes, so it holds two at most.
    fps, latencies, sizes = bench.measure(engine, 4, 3, True, 1.0, shapes)
    assert fps > 0 and len(latencies) == 12
    assert sum(sizes) == 12 and max(sizes) <= 2


def test_a_fixed_shape_model_serves_every_frame_size_at_its_input(bench: ModuleType) -> None:
    engine = Engine(GOLDEN / "tiny_temporal.onnx", intra_op_threads=1)
    shapes = bench.served_shapes(engine, [KITTI, FULL_HD])
    assert shapes == [engine.fixed_shape] * 2 == [(96, 48)] * 2
    fps, latencies, sizes = bench.measure(engine, 2, 3, True, 1.0, shapes)
    assert fps > 0 and len(latencies) == 6 and sum(sizes) == 6


def test_frame_sizes_parse(bench: ModuleType) -> None:
    assert bench.parse_size("1242x375") == KITTI
    for bad in ("1242", "0x375", "axb"):
        with pytest.raises(argparse.ArgumentTypeError, match=r"WIDTHxHEIGHT|positive"):
            bench.parse_size(bad)
