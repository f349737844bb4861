"""Timing an exported step in onnxruntime: milliseconds per frame at a given batch, state fed back.

A small, shared measure for ``horizon export --int8`` (int8 against fp32, side by side) and
``bench/engine.py``. Runs alternate between the models being compared, so load from other
processes on a shared machine hits all of them alike; the best of the repeats is reported.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np
import onnx
import onnxruntime as ort

from horizon.model_metadata import OFFSET_OUTPUT, SLOPE_OUTPUT
from model_export.onnx_export import get_metadata, session_inputs, zero_state


class OnnxStepper:
    """One onnxruntime session of an exported step, run repeatedly with its state fed back."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        batch: int,
        threads: int | None = None,
        size: tuple[int, int] | None = None,
    ) -> None:
        """``size`` ``(width, height)``: run a content-shaped model at that shape (default: the
        metadata's input size)."""
        self.metadata = get_metadata(onnx.load(os.fspath(path), load_external_data=False))
        options = ort.SessionOptions()
        if threads:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(
            os.fspath(path), options, providers=["CPUExecutionProvider"]
        )
        self.batch = batch
        self.names = [OFFSET_OUTPUT, SLOPE_OUTPUT] + [s.output for s in self.metadata.states]
        rng = np.random.default_rng(0)
        width, height = size or (self.metadata.input_width, self.metadata.input_height)
        self.size = (width, height)
        self.image = rng.integers(0, 256, (batch, height, width, 3), dtype=np.uint8)
        self.state: list[np.ndarray] = zero_state(self.metadata, batch, width, height)

    def step(self) -> None:
        out = self.session.run(self.names, session_inputs(self.metadata, self.image, self.state))
        self.state = list(out[2:])


def interleaved_ms_per_frame(
    steppers: Sequence[OnnxStepper], repeats: int = 15, warmup: int = 2
) -> list[float]:
    """Best ms per frame of each stepper, timing them in turn so they share the machine's load.

    The best of the repeats, not the median: on a shared machine it is the steadiest estimate of
    the uncontended speed, and the comparison between models is what matters.
    """
    for stepper in steppers:
        for _ in range(warmup):
            stepper.step()
    times: list[list[float]] = [[] for _ in steppers]
    for _ in range(repeats):
        for index, stepper in enumerate(steppers):
            start = time.perf_counter()
            stepper.step()
            times[index].append((time.perf_counter() - start) / stepper.batch)
    return [1000.0 * min(t) for t in times]
