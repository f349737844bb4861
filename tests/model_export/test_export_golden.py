"""The golden files in tests/golden: the committed ONNX reproduces the committed traces, and
regenerating them gives the same numbers (the fixed-shape pair and the content-shaped one).

Regenerate after an intended change with ``python -m model_export.golden`` (writes tests/golden/);
the service's tests use these files to check the engine without torch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from horizon.imaging import InputShape
from horizon.model_metadata import ModelMetadata
from model_export.golden import (
    CONTENT_INPUT_SHAPE,
    CONTENT_NAME,
    CONTENT_SHAPES,
    GOLDEN_DIR,
    content_frames,
    golden_frames,
    write_golden,
)

KINDS = ("temporal", "single")
REGENERATE = "regenerate with: python -m model_export.golden"


def _files(kind: str) -> tuple[Path, Path]:
    return GOLDEN_DIR / f"tiny_{kind}.onnx", GOLDEN_DIR / f"tiny_{kind}.npz"


def _replay(onnx_path: Path, golden: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Run the ONNX file over the golden frames step by step, feeding the state back (no torch)."""
    meta = ModelMetadata.from_json(str(golden["metadata"]))
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    frames = golden["frames"]
    state = [np.zeros((frames.shape[1], *s.shape), np.float32) for s in meta.states]
    names = ["omega", "theta"] + [s.output for s in meta.states]
    trace: dict[str, list[np.ndarray]] = {n: [] for n in names}
    for frame in frames:
        feed = {"image": frame, **{s.input: v for s, v in zip(meta.states, state, strict=True)}}
        out = session.run(names, feed)
        for name, value in zip(names, out, strict=True):
            trace[name].append(value)
        state = out[2:]
    return {n: np.stack(v) for n, v in trace.items()}


@pytest.mark.parametrize("kind", KINDS)
def test_golden_files_are_small_and_complete(kind: str) -> None:
    onnx_path, npz_path = _files(kind)
    assert onnx_path.is_file() and npz_path.is_file(), REGENERATE
    assert onnx_path.stat().st_size + npz_path.stat().st_size < 1_000_000
    golden = np.load(npz_path)
    meta = ModelMetadata.from_json(str(golden["metadata"]))
    assert golden["frames"].dtype == np.uint8 and golden["frames"].ndim == 5
    steps, streams = golden["frames"].shape[:2]
    assert steps >= 8 and streams == 2
    for spec in meta.states:
        assert golden[spec.output].shape == (steps, streams, *spec.shape)
    assert golden["omega"].shape == golden["theta"].shape == (steps, streams)
    assert meta.temporal == (kind == "temporal")


@pytest.mark.parametrize("kind", KINDS)
def test_committed_onnx_reproduces_committed_trace(kind: str) -> None:
    onnx_path, npz_path = _files(kind)
    golden = dict(np.load(npz_path))
    for name, value in _replay(onnx_path, golden).items():
        np.testing.assert_allclose(value, golden[name], atol=1e-5, err_msg=f"{name}; {REGENERATE}")


@pytest.mark.parametrize("kind", KINDS)
def test_regenerating_gives_the_committed_numbers(kind: str, tmp_path: Path) -> None:
    onnx_path, npz_path = write_golden(tmp_path, kind)
    fresh, committed = np.load(npz_path), np.load(_files(kind)[1])
    assert sorted(fresh.files) == sorted(committed.files)
    assert str(fresh["metadata"]) == str(committed["metadata"]), REGENERATE
    np.testing.assert_array_equal(fresh["frames"], committed["frames"], err_msg=REGENERATE)
    for name in fresh.files:
        if name not in ("frames", "metadata"):
            np.testing.assert_allclose(
                fresh[name], committed[name], atol=1e-6, err_msg=f"{name}; {REGENERATE}"
            )
    # The fresh export runs the committed frames to the committed numbers too.
    for name, value in _replay(onnx_path, dict(committed)).items():
        np.testing.assert_allclose(value, committed[name], atol=1e-5, err_msg=name)


# -- the content-shaped golden pair ----------------------------------------------------------------
CONTENT = (GOLDEN_DIR / f"{CONTENT_NAME}.onnx", GOLDEN_DIR / f"{CONTENT_NAME}.npz")


def _replay_content(
    onnx_path: Path, golden: dict[str, np.ndarray], shape: tuple[int, int]
) -> dict[str, np.ndarray]:
    """The content golden's replay at one shape: tiny_temporal's frames, derived exactly."""
    text = str(golden["metadata"])
    rule = InputShape.from_metadata_json(text)
    assert rule is not None
    meta = ModelMetadata.from_json(text)
    frames = content_frames(np.load(_files("temporal")[1])["frames"], shape)
    width, height = shape
    shapes = rule.state_shapes([s.shape for s in meta.states], width, height)
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    state = [np.zeros((frames.shape[1], *s), np.float32) for s in shapes]
    names = ["omega", "theta"] + [s.output for s in meta.states]
    trace: dict[str, list[np.ndarray]] = {n: [] for n in names}
    for frame in frames:
        feed = {"image": frame, **{s.input: v for s, v in zip(meta.states, state, strict=True)}}
        out = session.run(names, feed)
        for name, value in zip(names, out, strict=True):
            trace[name].append(value)
        state = out[2:]
    return {f"{n}@{width}x{height}": np.stack(v) for n, v in trace.items()}


def test_content_golden_is_small_and_complete() -> None:
    onnx_path, npz_path = CONTENT
    assert onnx_path.is_file() and npz_path.is_file(), REGENERATE
    assert onnx_path.stat().st_size + npz_path.stat().st_size < 100_000
    golden = np.load(npz_path)
    assert "frames" not in golden.files
    assert [tuple(s) for s in golden["shapes"]] == list(CONTENT_SHAPES)
    assert InputShape.from_metadata_json(str(golden["metadata"])) == CONTENT_INPUT_SHAPE
    assert np.array_equal(golden_frames(), np.load(_files("temporal")[1])["frames"])


@pytest.mark.parametrize("shape", CONTENT_SHAPES)
def test_committed_content_onnx_reproduces_committed_trace(shape: tuple[int, int]) -> None:
    golden = dict(np.load(CONTENT[1]))
    replayed = _replay_content(CONTENT[0], golden, shape)
    assert len(replayed) == 4
    for name, value in replayed.items():
        np.testing.assert_allclose(value, golden[name], atol=1e-5, err_msg=f"{name}; {REGENERATE}")


def test_regenerating_the_content_golden_gives_the_committed_numbers(
    content_golden: tuple[Path, Path],
) -> None:
    onnx_path, npz_path = content_golden
    fresh, committed = np.load(npz_path), np.load(CONTENT[1])
    assert sorted(fresh.files) == sorted(committed.files)
    assert str(fresh["metadata"]) == str(committed["metadata"]), REGENERATE
    for name in fresh.files:
        if name not in ("shapes", "metadata"):
            np.testing.assert_allclose(
                fresh[name], committed[name], atol=1e-6, err_msg=f"{name}; {REGENERATE}"
            )
    for shape in CONTENT_SHAPES:
        for name, value in _replay_content(onnx_path, dict(committed), shape).items():
            np.testing.assert_allclose(value, committed[name], atol=1e-5, err_msg=name)


def test_content_frames_are_exact_crops_and_means() -> None:
    frames = golden_frames()
    assert np.array_equal(content_frames(frames, (96, 32)), frames[:, :, 8:40])
    small = content_frames(frames, (48, 24))
    block = frames[0, 0, 2:4, 6:8, 1].astype(int)
    assert small.shape == (8, 2, 24, 48, 3) and small[0, 0, 1, 3, 1] == (block.sum() + 2) // 4
    with pytest.raises(ValueError, match="golden shapes"):
        content_frames(frames, (64, 32))
