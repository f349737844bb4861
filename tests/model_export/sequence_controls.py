"""The check that a Triton repository's graph honours START and READY exactly (used by the
Triton and the QAT export tests)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort

from model_export.onnx_export import read_metadata, session_inputs, zero_state


def run_graph(path: Path, feed: dict[str, np.ndarray]) -> list[np.ndarray]:
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return [np.asarray(v) for v in session.run(None, feed)]


def assert_controls_start_and_hold(
    triton_model: Path, plain: Path, width: int, height: int
) -> None:
    """Three slots through ``triton_model`` (the repository's graph of ``plain``) at
    ``width x height``: a running stream is bit-identical to ``plain``, START gives the zero
    state's step, and a slot not READY passes its state through untouched."""
    meta = read_metadata(plain)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (3, height, width, 3), dtype=np.uint8)
    shapes = [z.shape for z in zero_state(meta, 3, width, height)]
    state = [rng.normal(0, 1, shape).astype(np.float32) for shape in shapes]
    running = run_graph(plain, session_inputs(meta, image, state))
    fresh = run_graph(plain, session_inputs(meta, image, zero_state(meta, 3, width, height)))
    start = np.array([[0.0], [1.0], [0.0]], np.float32)
    ready = np.array([[1.0], [1.0], [0.0]], np.float32)
    feed = {**session_inputs(meta, image, state), "START": start, "READY": ready}
    got = run_graph(triton_model, feed)
    for g, p in zip(got, running, strict=True):  # slot 0: a running stream
        np.testing.assert_array_equal(g[0], p[0])
    for g, f in zip(got, fresh, strict=True):  # slot 1: START replaces the state with zeros
        np.testing.assert_array_equal(g[1], f[1])
    for g, s in zip(got[2:], state, strict=True):  # slot 2: not READY, its state untouched
        np.testing.assert_array_equal(g[2], s[2])
