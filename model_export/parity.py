"""Parity: the exported step, run frame by frame with its state fed back, against the torch model.

Both sides see the same uint8 frames. The torch side runs :class:`~model_export.onnx_export.StepGraph`
(the very module that was exported) **in float64**, the reference; the ONNX side runs onnxruntime on
the float32 file. A float32 torch run is not a sound reference for a recurrent model: measured on
the session-5 default over 64 steps, torch float32 was 1.1e-4 (scaled) from the float64 run in the
second layer's state, the ONNX file 3.0e-5, so comparing ONNX with torch float32 (1.3e-4) failed
on torch's own rounding, not on the export. Outputs and every
state tensor are compared at every step, so a drift that only shows after many steps is caught.
By default two streams run side by side (the sequence and its reverse), which also checks the
dynamic batch.

The pass rule: every element must satisfy ``|torch - onnx| <= tolerance * max(1, |torch|)``, i.e. the
tolerance is absolute for values up to 1 in magnitude (omega, theta and the tanh-bounded hidden
states ``h`` always are) and relative beyond. The ConvLSTM cell states ``c`` are unbounded sums
over time (|c| reaches ~64 in the shipped model), and float32 carries about 7 significant digits:
one rounding step at |c| = 64 is 7.6e-6 and a few dozen accumulate over 64 steps, so a purely
absolute 1e-4 on ``c`` would test the float format rather than the export. The raw absolute
differences are reported beside the scaled ones.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import onnxruntime as ort
import torch
from torch import nn

from horizon.model_metadata import OFFSET_OUTPUT, SLOPE_OUTPUT, ModelMetadata
from model_export.onnx_export import StepGraph, read_metadata, session_inputs, zero_state

FP32_TOLERANCE = 1e-4
MIN_STEPS = 64

F32 = npt.NDArray[np.float32]


@dataclass
class StepTrace:
    """Per-step outputs of one run: ``values[name]`` is (T, N, ...) for omega, theta and each state."""

    values: dict[str, F32]

    @property
    def steps(self) -> int:
        return int(next(iter(self.values.values())).shape[0])


@dataclass
class ParityReport:
    """Largest absolute differences between two traces.

    Attributes:
        steps, batch: the run's length and number of parallel streams.
        max_abs: per tensor name, the max |a - b| over all steps.
        per_step: (T,) the max over all tensors at each step of the scaled difference.
        tolerance: the pass threshold on the scaled difference (see the module docstring).
        scales: per tensor name, the max |value| of the reference (to read the differences by).
        max_scaled: per tensor name, the max of |a - b| / max(1, |a|) over all elements.
    """

    steps: int
    batch: int
    max_abs: dict[str, float]
    per_step: F32
    tolerance: float
    scales: dict[str, float]
    max_scaled: dict[str, float]

    @property
    def worst(self) -> float:
        """The largest scaled difference: what the verdict is taken on."""
        return max(self.max_scaled.values())

    @property
    def worst_abs(self) -> float:
        return max(self.max_abs.values())

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.worst)) and self.worst <= self.tolerance

    def format(self) -> str:
        """A few lines for the console: the verdict, then each tensor's max difference."""
        verdict = "PASS" if self.passed else "FAIL"
        lines = [
            f"parity {verdict}: {self.steps} steps x {self.batch} streams, max |torch - onnx| / "
            f"max(1, |torch|) = {self.worst:.3g} (tolerance {self.tolerance:g}); max absolute "
            f"{self.worst_abs:.3g}; worst step {int(np.argmax(self.per_step))}"
        ]
        lines += [
            f"  {name:<10} abs {value:.3g}  scaled {self.max_scaled[name]:.3g}  "
            f"(max |value| {self.scales[name]:.3g})"
            for name, value in self.max_abs.items()
        ]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, object]:
        return {
            "steps": self.steps,
            "batch": self.batch,
            "max_abs": self.max_abs,
            "max_scaled": self.max_scaled,
            "max_value": self.scales,
            "rule": "|torch - onnx| <= tolerance * max(1, |torch|) elementwise, torch run in float64",
            "worst": self.worst,
            "worst_abs": self.worst_abs,
            "tolerance": self.tolerance,
            "passed": self.passed,
        }


def stream_batch(frames: npt.NDArray[np.uint8], streams: int = 2) -> npt.NDArray[np.uint8]:
    """(T, H, W, 3) -> (T, N, H, W, 3): stream 0 forward, stream 1 reversed, then rolled copies."""
    if streams < 1:
        raise ValueError(f"streams must be >= 1, got {streams}")
    columns = []
    for index in range(streams):
        source = frames[::-1] if index % 2 else frames
        columns.append(np.roll(source, index // 2 * 7, axis=0))
    return np.stack(columns, axis=1)


def _names(metadata: ModelMetadata) -> list[str]:
    return [OFFSET_OUTPUT, SLOPE_OUTPUT] + [s.output for s in metadata.states]


def torch_trace(
    model: nn.Module,
    metadata: ModelMetadata,
    batches: npt.NDArray[np.uint8],
    dtype: torch.dtype = torch.float32,
) -> StepTrace:
    """Run the torch step over ``batches`` (T, N, H, W, 3), feeding its state back, in ``dtype``
    (float64 runs a copy of the model; ``model`` itself is left as it is)."""
    if dtype != torch.float32:
        model = copy.deepcopy(model).to(dtype)
    graph = StepGraph(model, dtype).eval()
    model.eval()
    names = _names(metadata)
    collected: dict[str, list[F32]] = {n: [] for n in names}
    start = zero_state(metadata, batches.shape[1], batches.shape[3], batches.shape[2])
    state = tuple(torch.from_numpy(s).to(dtype) for s in start)
    with torch.no_grad():
        for frame in batches:
            out = graph(torch.from_numpy(np.ascontiguousarray(frame)), state)
            for name, value in zip(names, out, strict=True):
                collected[name].append(value.numpy().astype(np.float32, copy=True))
            state = tuple(out[2:])
    return StepTrace({n: np.stack(v) for n, v in collected.items()})


def onnx_trace(
    session: ort.InferenceSession, metadata: ModelMetadata, batches: npt.NDArray[np.uint8]
) -> StepTrace:
    """Run the ONNX step over ``batches`` (T, N, H, W, 3), feeding its state back."""
    names = _names(metadata)
    collected: dict[str, list[F32]] = {n: [] for n in names}
    state: Sequence[np.ndarray] = zero_state(
        metadata, batches.shape[1], batches.shape[3], batches.shape[2]
    )
    for frame in batches:
        out = session.run(names, session_inputs(metadata, frame, state))
        for name, value in zip(names, out, strict=True):
            collected[name].append(np.asarray(value, dtype=np.float32))
        state = out[2:]
    return StepTrace({n: np.stack(v) for n, v in collected.items()})


def compare(a: StepTrace, b: StepTrace, tolerance: float = FP32_TOLERANCE) -> ParityReport:
    """Per-tensor and per-step differences between two traces of the same run (``a`` the reference).

    Raises:
        ValueError: when the traces hold different tensors or shapes.
    """
    if a.values.keys() != b.values.keys():
        raise ValueError(f"traces differ in tensors: {sorted(a.values)} vs {sorted(b.values)}")
    max_abs: dict[str, float] = {}
    max_scaled: dict[str, float] = {}
    scales: dict[str, float] = {}
    per_step = np.zeros(a.steps, dtype=np.float32)
    for name, left in a.values.items():
        right = b.values[name]
        if left.shape != right.shape:
            raise ValueError(f"{name}: shapes differ, {left.shape} vs {right.shape}")
        diff = np.abs(left.astype(np.float64) - right.astype(np.float64))
        diff = np.where(np.isnan(diff), np.inf, diff)
        scaled = diff / np.maximum(1.0, np.abs(left.astype(np.float64)))
        scaled = np.where(np.isnan(scaled), np.inf, scaled)
        max_abs[name] = float(diff.max())
        max_scaled[name] = float(scaled.max())
        scales[name] = float(np.nanmax(np.abs(left))) if left.size else 0.0
        step_max = scaled.reshape(scaled.shape[0], -1).max(axis=1)
        per_step = np.maximum(per_step, step_max.astype(np.float32))
    batch = int(next(iter(a.values.values())).shape[1])
    return ParityReport(a.steps, batch, max_abs, per_step, tolerance, scales, max_scaled)


def cpu_session(
    onnx_path: str | os.PathLike[str], threads: int | None = None
) -> ort.InferenceSession:
    """An onnxruntime CPU session of ``onnx_path`` (``threads`` intra-op threads; ``None``: its
    default), as the parity checks run the exported file."""
    options = ort.SessionOptions()
    if threads:
        options.intra_op_num_threads = threads
    return ort.InferenceSession(os.fspath(onnx_path), options, providers=["CPUExecutionProvider"])


def check_parity(
    model: nn.Module,
    onnx_path: str | os.PathLike[str],
    frames: npt.NDArray[np.uint8],
    *,
    streams: int = 2,
    tolerance: float = FP32_TOLERANCE,
    threads: int | None = None,
) -> ParityReport:
    """Torch model (run in float64) vs the ONNX file over ``frames`` (T, H, W, 3) uint8, step by
    step.

    Args:
        model: the torch network that was exported.
        onnx_path: the exported file (its metadata gives the state names and shapes).
        frames: the sequence, already fitted to the network input (for a content-shaped file, at
            any shape it accepts; the state starts at the matching shape).
        streams: parallel streams (``>= 2`` also exercises the dynamic batch).
        tolerance: max allowed difference, absolute up to |value| 1 and relative beyond.
        threads: onnxruntime intra-op threads (``None``: its default).
    """
    metadata = read_metadata(onnx_path)
    batches = stream_batch(frames, streams)
    session = cpu_session(onnx_path, threads)
    reference = torch_trace(model, metadata, batches, torch.float64)
    exported = onnx_trace(session, metadata, batches)
    return compare(reference, exported, tolerance)


def check_parity_shapes(
    model: nn.Module,
    onnx_path: str | os.PathLike[str],
    frames: dict[tuple[int, int], npt.NDArray[np.uint8]],
    *,
    streams: int = 2,
    tolerance: float = FP32_TOLERANCE,
    threads: int | None = None,
    check: Callable[..., Any] | None = None,
) -> dict[tuple[int, int], Any]:
    """:func:`check_parity` of a content-shaped file at several shapes, one report per shape.

    Args:
        frames: per ``(width, height)``, a sequence (T, height, width, 3) at that shape.
        check: another check of one sequence, ``check(model, onnx_path, frames, streams=,
            threads=)`` with its own tolerance (a QAT file's
            :func:`model_export.qat.check_qat_parity`); its reports are returned.

    Raises:
        ValueError: when a sequence's size is not the shape it is filed under.
    """
    reports: dict[tuple[int, int], ParityReport] = {}
    for (width, height), sequence in frames.items():
        if tuple(sequence.shape[1:3]) != (height, width):
            raise ValueError(
                f"frames filed under {width}x{height} are {sequence.shape[2]}x{sequence.shape[1]}"
            )
        if check is not None:
            reports[(width, height)] = check(
                model, onnx_path, sequence, streams=streams, threads=threads
            )
        else:
            reports[(width, height)] = check_parity(
                model, onnx_path, sequence, streams=streams, tolerance=tolerance, threads=threads
            )
    return reports
