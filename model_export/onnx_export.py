"""Export one recurrent step of a horizon network to ONNX, with its state as explicit graph I/O.

The graph follows the contract of :mod:`horizon.model_metadata`: input ``image`` uint8
``(N, H, W, 3)`` RGB, state inputs ``h_in_0, c_in_0, ...`` float32 ``(N, C, h, w)``, outputs
``omega`` and ``theta`` float32 ``(N,)`` and the new state ``h_out_0, c_out_0, ...``; the batch
dimension ``N`` is dynamic and the ``horizon`` metadata JSON describes it all.

One exporter and one opset, always: the ``torch.export``-based exporter (``dynamo=True``, the
TorchScript one is deprecated) at opset :data:`DEFAULT_OPSET`, weights inside the file
(``external_data=False``), traced from a batch-2 example (a batch-1 example pins the batch). The
exporter's per-node debugging metadata (stack traces with local paths) is removed so the file
depends only on the weights and the library versions.

A *content-shaped* export (``input_shape=`` an :class:`horizon.imaging.InputShape`) also leaves the
image's height and width symbolic, as multiples of the trunk's stride (``stride * hs``), and the
state's spatial dims follow them (``hs``, ``ws``); the rule for choosing the shape is written into
the metadata JSON as ``input_shape``. The metadata's ``input_width``/``input_height`` stay the
reference (training) shape, at which the graph computes exactly what the fixed export computes.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import io
import json
import logging
import os
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import onnx
import torch
from torch import nn

from horizon.imaging import INPUT_SHAPE_KEY, InputShape, InputShapeError
from horizon.model_metadata import (
    IMAGE_INPUT,
    METADATA_KEY,
    OFFSET_OUTPUT,
    SLOPE_OUTPUT,
    MetadataError,
    ModelMetadata,
    StateSpec,
    state_specs,
)

DEFAULT_OPSET = 18
EXPORTER = "torch.onnx.export(dynamo=True)"
try:
    PACKAGE_VERSION = importlib.metadata.version("horizon")
except importlib.metadata.PackageNotFoundError:  # running from a plain checkout
    PACKAGE_VERSION = "0+unknown"
# The example batch the graph is traced with; any batch >= 2 keeps N symbolic.
_EXAMPLE_BATCH = 2


class ExportError(RuntimeError):
    """The model could not be exported, or the exported file does not meet the contract."""


class StepModel(Protocol):
    """What the exporter needs from a network (:class:`horizon.models.HorizonNet` has it)."""

    config: Any  # name, input_width, input_height, fit (see horizon.models.ModelConfig)

    def step(
        self, frame: torch.Tensor, state: tuple[torch.Tensor, ...]
    ) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, ...]]: ...

    def state_shapes(self, height: int, width: int) -> list[tuple[int, int, int]]: ...

    def eval(self) -> Any: ...


class StepGraph(nn.Module):
    """The exported function: ``(image uint8 NHWC, *state) -> (omega, theta, *new_state)``.

    Only layout and dtype change here (NHWC -> NCHW, uint8 -> float32 in [0, 255]); the network
    normalises its input itself, so the graph takes the same pixels the network was trained on.
    """

    def __init__(self, model: nn.Module, dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        self.model = model
        self.dtype = dtype  # float64 only for the parity check's reference run, never exported

    def forward(
        self, image: torch.Tensor, state: tuple[torch.Tensor, ...] = ()
    ) -> tuple[torch.Tensor, ...]:
        frame = image.permute(0, 3, 1, 2).to(self.dtype)
        offset, slope, new_state = self.model.step(frame, tuple(state))  # type: ignore[operator]
        return (offset, slope, *new_state)


def model_states(model: StepModel) -> list[StateSpec]:
    """The state specs (graph names and shapes without batch) of ``model`` at its input size."""
    config = model.config
    shapes = model.state_shapes(int(config.input_height), int(config.input_width))
    return state_specs([tuple(int(v) for v in shape) for shape in shapes])  # type: ignore[misc]


def build_metadata(
    model: StepModel,
    *,
    precision: str = "fp32",
    training: dict[str, Any] | None = None,
    metrics: dict[str, Any] | None = None,
    pad_value: int = 127,
    version: str = PACKAGE_VERSION,
) -> ModelMetadata:
    """The ``horizon`` metadata for ``model`` (preset, input size and fit, states, provenance).

    Args:
        model: the network; its ``config`` gives preset name, input size and fit.
        precision: ``"fp32"`` or ``"int8"``.
        training: a summary of the training run (datasets, epochs, ...), JSON-able.
        metrics: evaluation metrics from the model card, JSON-able.
        pad_value: the grey level of letterbox padding the network was trained with.
        version: the package version that wrote the file.
    """
    config = model.config
    states = model_states(model)
    return ModelMetadata(
        preset=str(config.name),
        input_width=int(config.input_width),
        input_height=int(config.input_height),
        fit=str(config.fit),
        pad_value=int(pad_value),
        temporal=bool(states),
        states=tuple(states),
        version=version,
        precision=precision,
        training=dict(training or {}),
        metrics=dict(metrics or {}),
    )


def metadata_json(metadata: ModelMetadata, input_shape: InputShape | None = None) -> str:
    """The ``horizon`` metadata JSON: ``metadata``'s, with ``input_shape`` (when given) in place of
    ``metadata.input_shape`` (a fixed-shape model's JSON is exactly ``metadata.to_json()``)."""
    text = metadata.to_json()
    if input_shape is None:
        return text
    document = json.loads(text)
    document[INPUT_SHAPE_KEY] = input_shape.to_dict()
    return json.dumps(document, sort_keys=True)


def set_metadata(
    proto: onnx.ModelProto, metadata: ModelMetadata, input_shape: InputShape | None = None
) -> None:
    """Write ``metadata`` as the file's ``horizon`` metadata_props entry (replacing an old one).

    ``input_shape`` records a content-shaped model's shape rule; when omitted, ``metadata``'s own
    rule is written, or else the rule of the entry being replaced (if any) is kept, so rewriting a
    content-shaped file's metadata (the int8 copy, the model card) keeps it content-shaped.
    """
    if input_shape is None:
        input_shape = metadata.input_shape or get_input_shape(proto)
    kept = [p for p in proto.metadata_props if p.key != METADATA_KEY]
    del proto.metadata_props[:]
    proto.metadata_props.extend(kept)
    entry = proto.metadata_props.add()
    entry.key = METADATA_KEY
    entry.value = metadata_json(metadata, input_shape)


def get_input_shape(proto: onnx.ModelProto) -> InputShape | None:
    """The shape rule of a content-shaped model, ``None`` for a fixed-shape one.

    Raises:
        MetadataError: when the ``input_shape`` entry is malformed.
    """
    for prop in proto.metadata_props:
        if prop.key == METADATA_KEY:
            try:
                return InputShape.from_metadata_json(prop.value)
            except InputShapeError as exc:
                raise MetadataError(str(exc)) from exc
    return None


def read_raw_metadata(path: str | os.PathLike[str]) -> str:
    """The ``horizon`` metadata JSON text of an ONNX file, as stored (``input_shape`` included).

    Raises:
        MetadataError: when the entry is missing.
    """
    proto = onnx.load(os.fspath(path), load_external_data=False)
    for prop in proto.metadata_props:
        if prop.key == METADATA_KEY:
            return str(prop.value)
    raise MetadataError(f"{path}: no {METADATA_KEY!r} metadata_props entry")


def read_input_shape(path: str | os.PathLike[str]) -> InputShape | None:
    """The shape rule of an ONNX file (``None``: fixed shape); weights are not loaded."""
    proto = onnx.load(os.fspath(path), load_external_data=False)
    try:
        return get_input_shape(proto)
    except MetadataError as exc:
        raise MetadataError(f"{path}: {exc}") from exc


def get_metadata(proto: onnx.ModelProto) -> ModelMetadata:
    """Parse the ``horizon`` metadata of a loaded model.

    Raises:
        MetadataError: when the entry is missing or malformed.
    """
    for prop in proto.metadata_props:
        if prop.key == METADATA_KEY:
            return ModelMetadata.from_json(prop.value)
    raise MetadataError(f"the model has no {METADATA_KEY!r} metadata_props entry")


def read_metadata(path: str | os.PathLike[str]) -> ModelMetadata:
    """The ``horizon`` metadata of an ONNX file (weights are not loaded)."""
    proto = onnx.load(os.fspath(path), load_external_data=False)
    try:
        return get_metadata(proto)
    except MetadataError as exc:
        raise MetadataError(f"{path}: {exc}") from exc


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence the exporter's progress prints and warnings (they go to stdout/stderr otherwise)."""
    sink = io.StringIO()
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    with (
        warnings.catch_warnings(),
        contextlib.redirect_stdout(sink),
        contextlib.redirect_stderr(sink),
    ):
        warnings.simplefilter("ignore")
        try:
            yield
        finally:
            logger.setLevel(level)


def _strip_debug_metadata(proto: onnx.ModelProto) -> None:
    for node in proto.graph.node:
        del node.metadata_props[:]
    proto.doc_string = ""


def check_contract(proto: onnx.ModelProto, metadata: ModelMetadata) -> None:
    """Check the graph's I/O names, dtypes and shapes against the contract and the metadata.

    A content-shaped graph (its metadata has ``input_shape``) must leave the image's height and
    width and the state's spatial dims symbolic; every other dim is as for a fixed-shape graph.

    Raises:
        ExportError: naming the first tensor that does not match.
    """
    t = onnx.TensorProto
    content = get_input_shape(proto) is not None
    image_size: tuple[int | None, int | None] = (
        (None, None) if content else (metadata.input_height, metadata.input_width)
    )
    expected_in: list[tuple[str, int, Sequence[int | None]]] = [
        (IMAGE_INPUT, t.UINT8, (None, *image_size, 3))
    ]
    expected_out: list[tuple[str, int, Sequence[int | None]]] = [
        (OFFSET_OUTPUT, t.FLOAT, (None,)),
        (SLOPE_OUTPUT, t.FLOAT, (None,)),
    ]
    for spec in metadata.states:
        state_dims: tuple[int | None, ...] = (spec.shape[0], None, None) if content else spec.shape
        expected_in.append((spec.input, t.FLOAT, (None, *state_dims)))
        expected_out.append((spec.output, t.FLOAT, (None, *state_dims)))
    for role, values, expected in (
        ("input", proto.graph.input, expected_in),
        ("output", proto.graph.output, expected_out),
    ):
        names = [v.name for v in values]
        if names != [e[0] for e in expected]:
            raise ExportError(f"graph {role}s are {names}, expected {[e[0] for e in expected]}")
        for value, (name, dtype, shape) in zip(values, expected, strict=True):
            tensor = value.type.tensor_type
            dims = [d.dim_value if d.HasField("dim_value") else None for d in tensor.shape.dim]
            if tensor.elem_type != dtype or len(dims) != len(shape):
                raise ExportError(
                    f"{role} {name}: dtype {tensor.elem_type} rank {len(dims)}, "
                    f"expected dtype {dtype} rank {len(shape)}"
                )
            if dims[0] is not None:
                raise ExportError(f"{role} {name}: batch dimension is fixed to {dims[0]}")
            if list(dims[1:]) != list(shape[1:]):
                raise ExportError(f"{role} {name}: shape {dims}, expected (N, {list(shape[1:])})")


def export_step_onnx(
    model: StepModel,
    path: str | os.PathLike[str],
    *,
    metadata: ModelMetadata | None = None,
    opset: int = DEFAULT_OPSET,
    input_shape: InputShape | None = None,
    translations: dict[Any, Any] | None = None,
) -> Path:
    """Export one step of ``model`` to ``path`` and check the result.

    Args:
        model: a network with ``step``, ``state_shapes`` and ``config`` (put in eval mode here).
        path: the ``.onnx`` file to write (its folder is created).
        metadata: the ``horizon`` metadata; :func:`build_metadata` of ``model`` when omitted.
        opset: ONNX opset (>= 18: the exporter's down-conversion to 17 breaks ``Split``).
        input_shape: export content-shaped with this shape rule (see the module docstring);
            ``None`` fixes the input at the model's size.
        translations: ONNX translations of custom torch operators (the exporter's
            ``custom_translation_table``; :mod:`model_export.qat` passes its quantisation ops).

    Returns:
        The path written.

    Raises:
        ExportError: when export fails, the opset is too old, or the graph breaks the contract.
    """
    if opset < 18:
        raise ExportError(
            f"opset {opset} is not supported: the exporter's conversion below 18 writes a Split "
            "that onnxruntime rejects; use --opset 18 or newer"
        )
    meta = metadata or build_metadata(model)
    config = model.config
    height, width = int(config.input_height), int(config.input_width)
    if input_shape is not None:
        check_content_shape(meta, input_shape)
    graph = StepGraph(model)  # type: ignore[arg-type]
    # eval() on the wrapper too: the exporter restores the wrapper's mode recursively afterwards.
    model.eval()
    graph.eval()
    generator = torch.Generator().manual_seed(0)
    image = torch.randint(
        0, 256, (_EXAMPLE_BATCH, height, width, 3), dtype=torch.uint8, generator=generator
    )
    state = tuple(torch.zeros(_EXAMPLE_BATCH, *spec.shape) for spec in meta.states)
    batch = torch.export.Dim("batch")
    image_dims: dict[int, Any] = {0: batch}
    state_dims: dict[int, Any] = {0: batch}
    if input_shape is not None:
        stride = input_shape.stride
        rows = torch.export.Dim(
            "hs", min=input_shape.min_side // stride, max=input_shape.max_side // stride
        )
        columns = torch.export.Dim(
            "ws", min=input_shape.min_side // stride, max=input_shape.max_side // stride
        )
        image_dims = {0: batch, 1: stride * rows, 2: stride * columns}
        state_dims = {0: batch, 2: rows, 3: columns}
    input_names = [IMAGE_INPUT] + [s.input for s in meta.states]
    output_names = [OFFSET_OUTPUT, SLOPE_OUTPUT] + [s.output for s in meta.states]
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    # A memoryless model is traced with the image alone (an empty state tuple has no shapes).
    args: tuple[Any, ...] = (image, state) if state else (image,)
    shapes: tuple[Any, ...] = (
        (image_dims, tuple(dict(state_dims) for _ in state)) if state else (image_dims,)
    )
    try:
        with _quiet(), torch.no_grad():
            program = torch.onnx.export(
                graph,
                args,
                dynamo=True,
                opset_version=opset,
                external_data=False,
                input_names=input_names,
                output_names=output_names,
                dynamic_shapes=shapes,
                custom_translation_table=translations,
            )
    except Exception as exc:  # the exporter raises many unrelated types
        raise ExportError(
            f"{config.name}: ONNX export failed: {type(exc).__name__}: {exc}"
        ) from exc
    if program is None:
        raise ExportError(f"{config.name}: the exporter returned no program")
    proto = program.model_proto
    _strip_debug_metadata(proto)
    set_metadata(proto, meta, input_shape)
    check_contract(proto, meta)
    try:
        onnx.checker.check_model(proto, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as exc:
        raise ExportError(f"{config.name}: exported graph fails onnx.checker: {exc}") from exc
    onnx.save_model(proto, os.fspath(target))
    return target


def check_content_shape(metadata: ModelMetadata, input_shape: InputShape) -> None:
    """Whether a model with ``metadata`` can be exported content-shaped under ``input_shape``.

    Its reference input must be a shape the rule accepts, every state must sit at the rule's
    stride there (``(C, height / stride, width / stride)``), and the smallest side must be at
    least two strides (the exporter specialises a symbolic size of 1).

    Raises:
        ExportError: naming what does not fit.
    """
    width, height, stride = metadata.input_width, metadata.input_height, input_shape.stride
    if not input_shape.accepts(width, height):
        raise ExportError(
            f"{metadata.preset}: its input {width}x{height} is not a multiple of the stride "
            f"{stride} within {input_shape.min_side}..{input_shape.max_side}"
        )
    if input_shape.min_side < 2 * stride:
        raise ExportError(
            f"content-shaped export needs min_side >= 2 strides ({2 * stride}), "
            f"got {input_shape.min_side}"
        )
    for spec in metadata.states:
        if tuple(spec.shape[1:]) != (height // stride, width // stride):
            raise ExportError(
                f"{metadata.preset}: state {spec.input} is {spec.shape} at {width}x{height}, not "
                f"at stride {stride}; only models whose state sits at the trunk's stride export "
                "content-shaped"
            )


def state_shapes_at(
    metadata: ModelMetadata, width: int | None = None, height: int | None = None
) -> list[tuple[int, ...]]:
    """The state shapes (without batch) at an input of ``width x height`` (default: the
    reference size); other sizes scale the spatial dims with the input (content-shaped models).

    Raises:
        ExportError: when the size does not divide into the state's resolution.
    """
    width = metadata.input_width if width is None else int(width)
    height = metadata.input_height if height is None else int(height)
    shapes: list[tuple[int, ...]] = []
    for spec in metadata.states:
        channels, rows, columns = spec.shape
        if (width, height) == (metadata.input_width, metadata.input_height):
            shapes.append(tuple(spec.shape))
            continue
        row_stride, column_stride = metadata.input_height // rows, metadata.input_width // columns
        if height % row_stride or width % column_stride:
            raise ExportError(
                f"input {width}x{height} is not a multiple of the state's stride "
                f"{column_stride}x{row_stride}"
            )
        shapes.append((channels, height // row_stride, width // column_stride))
    return shapes


def session_inputs(
    metadata: ModelMetadata, image: np.ndarray, state: Sequence[np.ndarray]
) -> dict[str, np.ndarray]:
    """The onnxruntime feed for one step: ``image`` (N, H, W, 3) uint8 and the flat state."""
    feed = {IMAGE_INPUT: np.ascontiguousarray(image, dtype=np.uint8)}
    for spec, value in zip(metadata.states, state, strict=True):
        feed[spec.input] = np.ascontiguousarray(value, dtype=np.float32)
    return feed


def zero_state(
    metadata: ModelMetadata, batch: int, width: int | None = None, height: int | None = None
) -> list[np.ndarray]:
    """The zero state that starts ``batch`` streams (at ``width x height`` for a content-shaped
    model; the reference size by default)."""
    return [
        np.zeros((batch, *shape), dtype=np.float32)
        for shape in state_shapes_at(metadata, width, height)
    ]
