"""The model as the service runs it: one onnxruntime session plus the ``horizon`` metadata.

The ONNX contract is :mod:`horizon.model_metadata`: input ``image`` uint8 ``(N, H, W, 3)`` RGB at the
model input size, recurrent state ``h_in_i/c_in_i -> h_out_i/c_out_i`` and outputs ``omega``
(normalised offset) and ``theta`` (slope, radians) in the network input image. The engine owns no
stream state: callers pass each stream's arrays in and get the next ones back, so several streams'
frames can share one call (states stacked along the batch axis and scattered back, like Triton's
sequence batcher; see :mod:`service.batching`).

A *content-shaped* model (its metadata has ``input_shape``, :class:`horizon.imaging.InputShape`)
runs each stream at a shape chosen from the stream's first frame (the frame at its own aspect, no
letterbox); its recurrent state's spatial size follows that shape. The engine exposes the rule as
:attr:`Engine.input_shape` and takes a ``shape`` wherever a fit or a zero state is made; ``None``
means "not chosen yet" (the frame's own choice). A fixed-shape model ignores ``shape``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import onnxruntime as ort

from horizon.geometry import ImageFit
from horizon.imaging import InputShape, InputShapeError
from horizon.model_metadata import (
    IMAGE_INPUT,
    METADATA_KEY,
    OFFSET_OUTPUT,
    SLOPE_OUTPUT,
    MetadataError,
    ModelMetadata,
)
from service.framing import PreparedFrame, prepare_encoded, prepare_rgb
from service.images import ImageHeader

__all__ = [
    "Engine",
    "ModelError",
    "PreparedFrame",
    "RecurrentState",
    "Shape",
    "StepResult",
    "UInt8Image",
]

UInt8Image = npt.NDArray[np.uint8]
Float32Array = npt.NDArray[np.float32]
RecurrentState = tuple[Float32Array, ...]
Shape = tuple[int, int]  # a model input size, (width, height)


class ModelError(RuntimeError):
    """The model file is missing, unreadable, or does not follow the ONNX contract."""


@dataclass(frozen=True)
class StepResult:
    """One frame's model output: the line in the *network input* image, and the next state.

    Attributes:
        offset: ``omega`` output, ``(y_centre - H/2) / H`` of the network input.
        slope: ``theta`` output, radians, positive rising to the right.
        state: the next recurrent state, one ``(1, C, h, w)`` float32 array per state input.
    """

    offset: float
    slope: float
    state: RecurrentState


class Engine:
    """An onnxruntime session of a horizon model, validated against its metadata.

    Args:
        path: the ``.onnx`` file.
        intra_op_threads: onnxruntime intra-op threads (0: its default).
        inter_op_threads: onnxruntime inter-op threads (0: its default).
        intra_op_spinning: let idle intra-op threads spin-wait for the next call (onnxruntime's
            default); False makes them sleep, which frees the cores for other work.

    Raises:
        ModelError: the file is missing or its inputs, outputs or metadata break the contract.
    """

    def __init__(
        self,
        path: Path,
        intra_op_threads: int = 0,
        inter_op_threads: int = 1,
        intra_op_spinning: bool = True,
    ) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ModelError(
                f"model file {self.path} does not exist; export one with `horizon export` "
                "or pass --model / HORIZON_MODEL"
            )
        options = ort.SessionOptions()
        options.intra_op_num_threads = intra_op_threads
        options.inter_op_num_threads = inter_op_threads
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3
        options.add_session_config_entry(
            "session.intra_op.allow_spinning", "1" if intra_op_spinning else "0"
        )
        try:
            self.session = ort.InferenceSession(
                str(self.path), sess_options=options, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises its own untyped errors
            raise ModelError(f"onnxruntime cannot load {self.path}: {exc}") from exc
        self.metadata = self._read_metadata()
        self.input_shape: InputShape | None = self.metadata.input_shape
        self.max_batch_size = self._validate()
        with self.path.open("rb") as handle:
            self.sha256 = hashlib.sha256(handle.read()).hexdigest()

    # -- loading ----------------------------------------------------------------------------------
    def _read_metadata(self) -> ModelMetadata:
        props = self.session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in props:
            raise ModelError(
                f"{self.path} has no '{METADATA_KEY}' metadata; export it with `horizon export`"
            )
        try:
            return ModelMetadata.from_json(props[METADATA_KEY])
        except MetadataError as exc:
            raise ModelError(f"{self.path}: {exc}") from exc

    def _validate(self) -> int | None:
        meta = self.metadata
        inputs = {i.name: i for i in self.session.get_inputs()}
        outputs = {o.name for o in self.session.get_outputs()}
        if IMAGE_INPUT not in inputs:
            raise ModelError(f"{self.path} has no input '{IMAGE_INPUT}' (inputs: {sorted(inputs)})")
        image = inputs[IMAGE_INPUT]
        if image.type != "tensor(uint8)" or len(image.shape) != 4:
            raise ModelError(
                f"{self.path}: input '{IMAGE_INPUT}' is {image.type} {image.shape}, "
                "expected uint8 (N, H, W, 3)"
            )
        _, height, width, channels = image.shape
        expected = (meta.input_height, meta.input_width, 3)
        for got, want, what in zip(
            (height, width, channels), expected, ("H", "W", "C"), strict=True
        ):
            if self.input_shape is not None and what != "C":
                continue  # content-shaped: H and W follow the chosen shape
            if isinstance(got, int) and got != want:
                raise ModelError(
                    f"{self.path}: input '{IMAGE_INPUT}' has {what}={got} but the metadata says {want}"
                )
        for name in (OFFSET_OUTPUT, SLOPE_OUTPUT):
            if name not in outputs:
                raise ModelError(f"{self.path} has no output '{name}' (outputs: {sorted(outputs)})")
        for spec in meta.states:
            if spec.input not in inputs or spec.output not in outputs:
                raise ModelError(
                    f"{self.path}: state {spec.input}->{spec.output} from the metadata is not in the graph"
                )
        state_names = {s.input for s in meta.states}
        extra = set(inputs) - state_names - {IMAGE_INPUT}
        if extra:
            raise ModelError(
                f"{self.path} has inputs the metadata does not describe: {sorted(extra)}"
            )
        batch = image.shape[0]
        return batch if isinstance(batch, int) and batch > 0 else None

    # -- running ----------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def temporal(self) -> bool:
        return bool(self.metadata.states)

    @property
    def content_shaped(self) -> bool:
        """True when the input shape is chosen per stream (the metadata has ``input_shape``)."""
        return self.input_shape is not None

    @property
    def fixed_shape(self) -> Shape:
        """The metadata's input ``(width, height)`` (a content-shaped model's reference size)."""
        return self.metadata.input_width, self.metadata.input_height

    def shape_for(self, width: int, height: int, shape: Shape | None = None) -> Shape:
        """The input ``(width, height)`` a frame of ``width x height`` runs at.

        Args:
            width, height: the sent frame's size.
            shape: the stream's committed shape, or None when it has none yet (the frame's own
                choice, :meth:`InputShape.choose`); a fixed-shape model ignores it.
        """
        if self.input_shape is None:
            return self.fixed_shape
        if shape is not None:
            return int(shape[0]), int(shape[1])
        return self.input_shape.choose(width, height)

    def zero_state(self, shape: Shape | None = None) -> RecurrentState:
        """The state that starts a stream: zeros, one ``(1, C, h, w)`` array per state input.

        A content-shaped model's state at input ``shape`` (None: the metadata's reference size).
        """
        specs = [s.shape for s in self.metadata.states]
        if self.input_shape is not None and shape is not None and shape != self.fixed_shape:
            try:
                specs = self.input_shape.state_shapes(specs, int(shape[0]), int(shape[1]))
            except InputShapeError as exc:
                raise ValueError(f"{self.path}: {exc}") from exc
        return tuple(np.zeros((1, *s), dtype=np.float32) for s in specs)

    def fit_for(self, width: int, height: int, shape: Shape | None = None) -> ImageFit:
        """How an image of ``width x height`` maps into the model input.

        A fixed-shape model: the metadata's ``fit`` into its input size. A content-shaped model: a
        stretch into the frame's own choice when ``shape`` is None or equals it, else a letterbox
        into ``shape`` (:meth:`InputShape.fit_for_frame`).
        """
        meta = self.metadata
        if self.input_shape is None:
            return ImageFit.create(meta.fit, width, height, meta.input_width, meta.input_height)
        if shape is None:
            return self.input_shape.content_fit(width, height)
        return self.input_shape.fit_for_frame(width, height, shape)

    def prepare(
        self,
        rgb: UInt8Image,
        reduce: bool = True,
        shape: Shape | None = None,
        edges: bool = False,
        motion: bool = False,
    ) -> PreparedFrame:
        """Fit a decoded RGB ``(H, W, 3)`` frame to the model input (see :mod:`service.framing`);
        ``shape`` as in :meth:`fit_for`; ``edges``: also find its line segments; ``motion``: also
        keep its grey frame for :mod:`horizon.motion`."""
        height, width = rgb.shape[:2]
        fit = self.fit_for(width, height, shape)
        return prepare_rgb(rgb, fit, self.metadata.pad_value, reduce, edges, motion)

    def prepare_encoded(
        self,
        data: bytes,
        header: ImageHeader,
        reduce: bool = True,
        shape: Shape | None = None,
        edges: bool = False,
        motion: bool = False,
    ) -> PreparedFrame:
        """Decode an encoded frame (at reduced scale where the fit shrinks it) and fit it;
        ``shape`` as in :meth:`fit_for`; ``edges``: also keep what
        :meth:`PreparedFrame.find_segments` needs; ``motion``: also keep its grey frame for
        :mod:`horizon.motion`.

        Raises:
            BadImage: the bytes do not decode, or decode to another size than the header's.
        """
        fit = self.fit_for(header.width, header.height, shape)
        return prepare_encoded(data, header, fit, self.metadata.pad_value, reduce, edges, motion)

    def run(
        self, images: Sequence[UInt8Image], states: Sequence[RecurrentState]
    ) -> list[StepResult]:
        """One model step for several independent frames (one per stream), in one call.

        Args:
            images: fitted ``(input_height, input_width, 3)`` uint8 images, all of one shape (a
                content-shaped model's streams of different shapes never share a call).
            states: each frame's current state (as :meth:`zero_state`), same order.

        Returns:
            One :class:`StepResult` per frame, in order.

        Raises:
            ValueError: the counts differ, or the images are not all of one shape.
        """
        count = len(images)
        if count != len(states):
            raise ValueError(f"{count} images but {len(states)} states")
        if count == 0:
            return []
        shapes = {image.shape for image in images}
        if len(shapes) > 1:
            raise ValueError(f"one call takes images of one shape, got {sorted(shapes)}")
        if self.max_batch_size is not None and count > self.max_batch_size:
            head = self.run(images[: self.max_batch_size], states[: self.max_batch_size])
            return head + self.run(images[self.max_batch_size :], states[self.max_batch_size :])
        if self.max_batch_size is not None and count < self.max_batch_size:
            # A fixed batch size: fill it with copies of the last frame, keep the real answers.
            fill = self.max_batch_size - count
            padded = self.run([*images, *[images[-1]] * fill], [*states, *[states[-1]] * fill])
            return padded[:count]
        feeds: dict[str, Any] = {IMAGE_INPUT: np.stack(images) if count > 1 else images[0][None]}
        for index, spec in enumerate(self.metadata.states):
            parts = [state[index] for state in states]
            feeds[spec.input] = np.concatenate(parts) if count > 1 else parts[0]
        names = [OFFSET_OUTPUT, SLOPE_OUTPUT, *(s.output for s in self.metadata.states)]
        values = self.session.run(names, feeds)
        offsets = np.asarray(values[0], dtype=np.float32).reshape(count)
        slopes = np.asarray(values[1], dtype=np.float32).reshape(count)
        new_states = [np.asarray(v, dtype=np.float32) for v in values[2:]]
        return [
            StepResult(
                float(offsets[i]),
                float(slopes[i]),
                tuple(np.array(state[i : i + 1]) for state in new_states),
            )
            for i in range(count)
        ]

    def info(self) -> dict[str, Any]:
        """What ``GET /v1/models`` and the ``started`` message say about the model."""
        meta = asdict(self.metadata)
        meta["states"] = [asdict(s) for s in self.metadata.states]
        del meta["input_shape"]  # a fixed-shape model's info stays as it was
        if self.input_shape is not None:
            meta["input_shape"] = self.input_shape.to_dict()
        return {
            "name": self.name,
            "file": self.path.name,
            "sha256": self.sha256,
            "preset": self.metadata.preset,
            "version": self.metadata.version,
            "input_width": self.metadata.input_width,
            "input_height": self.metadata.input_height,
            "fit": self.metadata.fit,
            "temporal": self.temporal,
            "max_batch_size": self.max_batch_size,
            "metadata": meta,
        }
