"""Predictors: a trained model (a torch checkpoint or an exported ONNX file) run over whole sequences.

A :class:`Predictor` turns the fitted frames of one sequence, in order, into normalised
``(offset, slope)`` per frame, carrying the recurrent state from frame to frame. ``horizon
evaluate`` runs every method through this interface; :func:`load_predictor` picks the kind from the
file's suffix. The ONNX predictor needs only onnxruntime (torch is imported only for ``.pt`` files).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from horizon.imaging import InputShape

FloatArray = npt.NDArray[np.float64]


class ModelFileError(ValueError):
    """The file is not a model this project can run (missing, unknown type, no metadata)."""


class Predictor:
    """A model that predicts normalised ``(offset, slope)`` in its input image, one sequence at a
    time. Subclasses implement :meth:`predict_sequence`."""

    name: str
    input_width: int
    input_height: int
    fit: str
    pad_value: int
    temporal: bool
    # a content-shaped model's rule: evaluation fits each sequence as a service stream would
    input_shape: InputShape | None = None

    def predict_sequence(self, frames: Iterator[npt.NDArray[np.uint8]]) -> FloatArray:
        """``(T, 2)`` offsets and slopes for the frames of one sequence, in order, state carried.

        Args:
            frames: fitted RGB frames, uint8 ``(H, W, 3)`` at the model's input size.
        """
        raise NotImplementedError


class TorchPredictor(Predictor):
    """A ``horizon.models`` checkpoint; frames run in chunks with the state carried between them
    (the same as one step per frame, but the backbone sees a batch)."""

    def __init__(self, path: str | Path, chunk: int = 16, device: str | None = None) -> None:
        import torch

        from horizon.models import load_checkpoint

        self.torch = torch
        self.model, self.extra = load_checkpoint(path)
        self.source_path = Path(path)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.model.to(self.device).eval()
        config = self.model.config
        self.name = str(config.name)
        self.input_width = int(config.input_width)
        self.input_height = int(config.input_height)
        self.fit = str(config.fit)
        self.pad_value = int(getattr(config, "pad_value", 127))
        self.temporal = bool(config.temporal)
        self.chunk = chunk
        # a run trained content-shaped (horizon train --content-shape): evaluated at its rule
        self.input_shape = InputShape.from_option(self.extra.get("args", {}).get("content_shape"))

    def predict_sequence(self, frames: Iterator[npt.NDArray[np.uint8]]) -> FloatArray:
        torch = self.torch
        outputs: list[FloatArray] = []
        state = None
        batch: list[npt.NDArray[np.uint8]] = []

        def flush() -> None:
            nonlocal state
            array = np.stack(batch).transpose(0, 3, 1, 2)[None]  # (1, S, 3, H, W)
            tensor = torch.from_numpy(np.ascontiguousarray(array)).to(self.device).float()
            with torch.inference_mode():
                offset, slope, state = self.model(tensor, state)
            outputs.append(
                np.stack([offset[0].double().cpu().numpy(), slope[0].double().cpu().numpy()], 1)
            )
            batch.clear()

        for frame in frames:
            batch.append(frame)
            if len(batch) == self.chunk:
                flush()
        if batch:
            flush()
        return np.concatenate(outputs) if outputs else np.zeros((0, 2))


class OnnxPredictor(Predictor):
    """An exported model (see :mod:`horizon.model_metadata`): one step per frame, state fed back."""

    def __init__(self, path: str | Path, threads: int | None = None) -> None:
        import onnxruntime as ort

        from horizon.model_metadata import (
            IMAGE_INPUT,
            METADATA_KEY,
            OFFSET_OUTPUT,
            SLOPE_OUTPUT,
            ModelMetadata,
        )

        self.source_path = Path(path)
        options = ort.SessionOptions()
        if threads:
            options.intra_op_num_threads = threads
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        props = self.session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in props:
            raise ModelFileError(f"{path}: no '{METADATA_KEY}' metadata; was it exported by us?")
        self.metadata = ModelMetadata.from_json(props[METADATA_KEY])
        self.name = self.metadata.preset
        self.input_width = self.metadata.input_width
        self.input_height = self.metadata.input_height
        self.fit = self.metadata.fit
        self.pad_value = self.metadata.pad_value
        self.temporal = self.metadata.temporal
        self.input_shape = self.metadata.input_shape
        self.image_input = IMAGE_INPUT
        self.outputs = [OFFSET_OUTPUT, SLOPE_OUTPUT]
        self.extra: dict[str, Any] = dict(self.metadata.training)

    def predict_sequence(self, frames: Iterator[npt.NDArray[np.uint8]]) -> FloatArray:
        """Normalised ``(offset, slope)`` per fitted HWC frame, state fed back from a zero state
        (at the frames' own shape for a content-shaped model: they all share one)."""
        states: dict[str, npt.NDArray[np.float32]] = {}
        names = self.outputs + [spec.output for spec in self.metadata.states]
        rows = []
        for frame in frames:
            if not states:
                shapes = [spec.shape for spec in self.metadata.states]
                if self.input_shape is not None:
                    height, width = frame.shape[:2]
                    shapes = self.input_shape.state_shapes(shapes, width, height)
                states = {
                    spec.input: np.zeros((1, *shape), dtype=np.float32)
                    for spec, shape in zip(self.metadata.states, shapes, strict=True)
                }
            feeds = {self.image_input: np.ascontiguousarray(frame[None]), **states}
            result = self.session.run(names, feeds)
            rows.append((float(result[0].reshape(-1)[0]), float(result[1].reshape(-1)[0])))
            for spec, value in zip(self.metadata.states, result[2:], strict=True):
                states[spec.input] = value
        return np.asarray(rows, dtype=np.float64).reshape(-1, 2)


def load_predictor(path: str | Path) -> Predictor:
    """A :class:`TorchPredictor` for ``.pt``/``.pth`` files, an :class:`OnnxPredictor` for ``.onnx``."""
    suffix = Path(path).suffix.lower()
    if not Path(path).is_file():
        raise ModelFileError(f"{path}: no such model file")
    if suffix in (".pt", ".pth"):
        return TorchPredictor(path)
    if suffix == ".onnx":
        return OnnxPredictor(path)
    raise ModelFileError(f"{path}: unknown model type {suffix!r} (expected .pt or .onnx)")
