"""A Triton Inference Server model repository for an exported step.

``write_triton_repository(onnx, DIR)`` writes ``DIR/<name>/1/model.onnx`` and
``DIR/<name>/config.pbtxt``. For a recurrent model the config uses the sequence batcher:

* ``oldest`` strategy (requests of different streams are batched dynamically, at most one per
  stream per batch) with ``max_candidate_sequences`` and an explicit
  ``max_sequence_idle_microseconds`` after which an idle stream's state is dropped;
* *implicit state*: one ``state`` entry per ``h``/``c`` tensor, ``h_in_k`` -> ``h_out_k``, kept by
  Triton between the requests of a sequence and started from zeros (``zero_data``);
* control inputs ``START`` and ``READY`` (fp32 ``[N, 1]``, ``0``/``1``). Triton feeds declared
  controls to the model, so the repository's copy of the graph takes them: ``START`` replaces the
  incoming state by zeros (a stream restarts even if its state slot was reused) and a slot with
  ``READY = 0`` passes its state through unchanged. Both use ``Where``, so a ready, non-starting
  slot computes exactly what the plain graph computes.

A *content-shaped* model (its metadata has ``input_shape``) declares the image as ``[-1, -1, 3]``
and each state as ``[C, -1, -1]``; Triton batches only requests of equal shapes, so one execution
holds one shape. Its initial state is ``[C, 1, 1]`` zeros, and the repository's graph broadcasts
the incoming state to the shape the image implies (``Expand`` to ``(N, C, H / stride, W /
stride)``) before the ``START`` gate, so a stream starts at its own shape.

A memoryless model gets the dynamic batcher instead. The ``horizon`` metadata JSON is also copied into
the config's ``parameters`` so a Triton client can learn the input size and fit from the server.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import onnx
from onnx import TensorProto, helper

from horizon.model_metadata import (
    IMAGE_INPUT,
    METADATA_KEY,
    OFFSET_OUTPUT,
    SLOPE_OUTPUT,
    ModelMetadata,
)
from model_export.onnx_export import get_input_shape, get_metadata

START_INPUT = "START"
READY_INPUT = "READY"
DEFAULT_MODEL_NAME = "horizon"


class TritonError(RuntimeError):
    """The repository could not be written (e.g. tritonclient's config schema is not installed)."""


@dataclass(frozen=True)
class TritonOptions:
    """Scheduling settings of the generated config.

    Attributes:
        max_batch_size: largest batch one model execution takes.
        max_candidate_sequences: streams one instance keeps as candidates for a batch.
        max_sequence_idle_us: a stream idle this long is ended and its state freed.
        max_queue_delay_us: how long a request may wait for others to fill a batch.
        preferred_batch_sizes: batch sizes the scheduler tries to form.
        instances: model instances (CPU).
    """

    max_batch_size: int = 8
    max_candidate_sequences: int = 64
    max_sequence_idle_us: int = 5_000_000
    max_queue_delay_us: int = 2_000
    preferred_batch_sizes: tuple[int, ...] = (4, 8)
    instances: int = 1

    def __post_init__(self) -> None:
        if self.max_batch_size < 1:
            raise TritonError(f"max_batch_size must be >= 1, got {self.max_batch_size}")
        if self.max_candidate_sequences < 1 or self.max_sequence_idle_us < 1:
            raise TritonError("max_candidate_sequences and max_sequence_idle_us must be positive")
        if any(b < 1 or b > self.max_batch_size for b in self.preferred_batch_sizes):
            raise TritonError(
                f"preferred batch sizes {self.preferred_batch_sizes} must lie in "
                f"1..{self.max_batch_size}"
            )


def add_sequence_controls(proto: onnx.ModelProto) -> onnx.ModelProto:
    """A copy of a recurrent step graph with ``START`` and ``READY`` inputs (see module docstring)."""
    metadata = get_metadata(proto)
    input_shape = get_input_shape(proto)
    model = onnx.ModelProto()
    model.CopyFrom(proto)
    graph = model.graph
    if not metadata.states:
        return model
    gated = {s.input: f"{s.input}__gated" for s in metadata.states}
    raw = {s.output: f"{s.output}__raw" for s in metadata.states}
    for node in graph.node:
        for index, name in enumerate(node.input):
            # A state output may feed other nodes too (c is used to compute h).
            if name in gated or name in raw:
                node.input[index] = gated.get(name) or raw[name]
        for index, name in enumerate(node.output):
            if name in raw:
                node.output[index] = raw[name]
    nodes = [
        helper.make_node(
            "Constant",
            [],
            ["ctl__shape"],
            value=helper.make_tensor("ctl__shape_value", TensorProto.INT64, [4], [-1, 1, 1, 1]),
        ),
        helper.make_node(
            "Constant",
            [],
            ["ctl__half"],
            value=helper.make_tensor("ctl__half_value", TensorProto.FLOAT, [], [0.5]),
        ),
        helper.make_node(
            "Constant",
            [],
            ["ctl__zero"],
            value=helper.make_tensor("ctl__zero_value", TensorProto.FLOAT, [], [0.0]),
        ),
        helper.make_node("Greater", [START_INPUT, "ctl__half"], ["ctl__start_flat"]),
        helper.make_node("Reshape", ["ctl__start_flat", "ctl__shape"], ["ctl__start"]),
        helper.make_node("Greater", [READY_INPUT, "ctl__half"], ["ctl__ready_flat"]),
        helper.make_node("Reshape", ["ctl__ready_flat", "ctl__shape"], ["ctl__ready"]),
    ]
    incoming = {s.input: s.input for s in metadata.states}
    if input_shape is not None:
        nodes += _expand_state_nodes(metadata, input_shape.stride, incoming)
    for spec in metadata.states:
        nodes.append(
            helper.make_node(
                "Where", ["ctl__start", "ctl__zero", incoming[spec.input]], [gated[spec.input]]
            )
        )
    graph_nodes = list(graph.node)
    tail = [
        helper.make_node("Where", ["ctl__ready", raw[s.output], gated[s.input]], [s.output])
        for s in metadata.states
    ]
    del graph.node[:]
    graph.node.extend(nodes + graph_nodes + tail)
    batch = graph.input[0].type.tensor_type.shape.dim[0].dim_param or "batch"
    for name in (START_INPUT, READY_INPUT):
        graph.input.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, [batch, 1]))
    onnx.checker.check_model(model, full_check=True)
    return model


def _expand_state_nodes(
    metadata: ModelMetadata, stride: int, incoming: dict[str, str]
) -> list[onnx.NodeProto]:
    """Nodes broadcasting each incoming state to ``(N, C, H / stride, W / stride)`` of the image
    (a ``[C, 1, 1]`` initial state grows to the stream's shape; a full one is unchanged).
    ``incoming`` maps each state input to the name its gate reads, updated in place."""

    def constant(name: str, values: list[int]) -> onnx.NodeProto:
        tensor = helper.make_tensor(f"{name}_value", TensorProto.INT64, [len(values)], values)
        return helper.make_node("Constant", [], [name], value=tensor)

    nodes = [
        constant("ctl__stride", [1, stride, stride]),
        constant("ctl__i0", [0]),
        constant("ctl__i1", [1]),
        constant("ctl__i3", [3]),
        helper.make_node("Shape", [IMAGE_INPUT], ["ctl__image_shape"], start=0, end=3),
        # (N, H, W) / (1, stride, stride) -> (N, h, w) of the state.
        helper.make_node("Div", ["ctl__image_shape", "ctl__stride"], ["ctl__nhw"]),
        helper.make_node("Slice", ["ctl__nhw", "ctl__i0", "ctl__i1"], ["ctl__n"]),
        helper.make_node("Slice", ["ctl__nhw", "ctl__i1", "ctl__i3"], ["ctl__hw"]),
    ]
    for spec in metadata.states:
        channels = f"{spec.input}__channels"
        shape = f"{spec.input}__shape"
        nodes.append(constant(channels, [int(spec.shape[0])]))
        nodes.append(helper.make_node("Concat", ["ctl__n", channels, "ctl__hw"], [shape], axis=0))
        expanded = f"{spec.input}__expanded"
        nodes.append(helper.make_node("Expand", [spec.input, shape], [expanded]))
        incoming[spec.input] = expanded
    return nodes


def _dims(value: onnx.ValueInfoProto) -> list[int]:
    """The dims after the batch; a symbolic dim reads -1 (as Triton writes a variable dim)."""
    return [
        d.dim_value if d.HasField("dim_value") else -1 for d in value.type.tensor_type.shape.dim[1:]
    ]


def _state_dims(spec_shape: tuple[int, ...], content_shaped: bool) -> list[int]:
    return [int(spec_shape[0]), -1, -1] if content_shaped else [int(v) for v in spec_shape]


def build_config(
    metadata: ModelMetadata,
    name: str = DEFAULT_MODEL_NAME,
    options: TritonOptions | None = None,
    *,
    content_shaped: bool = False,
    metadata_text: str | None = None,
) -> Any:
    """The ``ModelConfig`` protobuf (tritonclient's schema) for a step with ``metadata``.

    ``content_shaped`` declares a dynamic image height and width (``-1``) and states
    ``[C, -1, -1]`` started from ``[C, 1, 1]`` zeros; ``metadata_text`` is the JSON to publish in
    ``parameters`` (default ``metadata.to_json()``; pass the file's own to keep ``input_shape``).

    Raises:
        TritonError: when ``tritonclient`` (the ``dev`` extra) is not installed.
    """
    try:
        from tritonclient.grpc import model_config_pb2 as pb
    except ImportError as exc:
        raise TritonError(
            "writing a Triton repository needs tritonclient's config schema: "
            "pip install 'tritonclient[grpc]==2.73.0'"
        ) from exc
    opts = options or TritonOptions()
    config = pb.ModelConfig(name=name, backend="onnxruntime", max_batch_size=opts.max_batch_size)
    config.input.add(
        name=IMAGE_INPUT,
        data_type=pb.TYPE_UINT8,
        dims=[-1, -1, 3] if content_shaped else [metadata.input_height, metadata.input_width, 3],
    )
    for output in (OFFSET_OUTPUT, SLOPE_OUTPUT):
        # The graph's (N,) outputs: Triton needs non-empty dims, so [1] reshaped to [].
        entry = config.output.add(name=output, data_type=pb.TYPE_FP32, dims=[1])
        entry.reshape.SetInParent()
    if metadata.states:
        batching = config.sequence_batching
        batching.max_sequence_idle_microseconds = opts.max_sequence_idle_us
        batching.oldest.max_candidate_sequences = opts.max_candidate_sequences
        batching.oldest.preferred_batch_size.extend(opts.preferred_batch_sizes)
        batching.oldest.max_queue_delay_microseconds = opts.max_queue_delay_us
        for control_name, kind in (
            (START_INPUT, pb.ModelSequenceBatching.Control.CONTROL_SEQUENCE_START),
            (READY_INPUT, pb.ModelSequenceBatching.Control.CONTROL_SEQUENCE_READY),
        ):
            control_input = batching.control_input.add(name=control_name)
            control_input.control.add(kind=kind, fp32_false_true=[0.0, 1.0])
        for spec in metadata.states:
            state = batching.state.add(
                input_name=spec.input,
                output_name=spec.output,
                data_type=pb.TYPE_FP32,
                dims=_state_dims(spec.shape, content_shaped),
            )
            initial = [int(spec.shape[0]), 1, 1] if content_shaped else list(spec.shape)
            state.initial_state.add(
                data_type=pb.TYPE_FP32, dims=initial, zero_data=True, name="zero"
            )
    else:
        config.dynamic_batching.preferred_batch_size.extend(opts.preferred_batch_sizes)
        config.dynamic_batching.max_queue_delay_microseconds = opts.max_queue_delay_us
    config.instance_group.add(count=opts.instances, kind=pb.ModelInstanceGroup.KIND_CPU)
    config.parameters[METADATA_KEY].string_value = metadata_text or metadata.to_json()
    return config


def write_triton_repository(
    onnx_path: str | os.PathLike[str],
    repository: str | os.PathLike[str],
    *,
    name: str = DEFAULT_MODEL_NAME,
    version: int = 1,
    options: TritonOptions | None = None,
) -> Path:
    """Write ``repository/name/version/model.onnx`` and ``repository/name/config.pbtxt``.

    Returns:
        The model's folder ``repository/name``.

    Raises:
        TritonError: when the schema is unavailable or the graph's state I/O disagrees with its
            metadata.
    """
    proto = onnx.load(os.fspath(onnx_path))
    metadata = get_metadata(proto)
    content_shaped = get_input_shape(proto) is not None
    model = add_sequence_controls(proto)
    inputs = {v.name: v for v in model.graph.input}
    outputs = {v.name: v for v in model.graph.output}
    for spec in metadata.states:
        expected = _state_dims(spec.shape, content_shaped)
        for role, table, tensor in (
            ("input", inputs, spec.input),
            ("output", outputs, spec.output),
        ):
            if tensor not in table or _dims(table[tensor]) != expected:
                raise TritonError(f"{onnx_path}: state {role} {tensor} missing or not {expected}")
    text = next(p.value for p in proto.metadata_props if p.key == METADATA_KEY)
    config = build_config(
        metadata, name, options, content_shaped=content_shaped, metadata_text=text
    )
    folder = Path(repository) / name
    (folder / str(version)).mkdir(parents=True, exist_ok=True)
    onnx.save_model(model, os.fspath(folder / str(version) / "model.onnx"))
    (folder / "config.pbtxt").write_text(config_text(config))
    return folder


def config_text(config: Any) -> str:
    """``config.pbtxt`` text of a ``ModelConfig``, with a header naming the file it came from.

    proto3 omits fields at their default value, and ``CONTROL_SEQUENCE_START`` is the control enum's
    zero, so it is written back in for readers; the text parses to the same message.
    """
    from google.protobuf import text_format

    body = str(text_format.MessageToString(config))
    explicit = body.replace(
        f'name: "{START_INPUT}"\n    control {{\n',
        f'name: "{START_INPUT}"\n    control {{\n      kind: CONTROL_SEQUENCE_START\n',
    )
    if text_format.Parse(explicit, type(config)()) == config:
        body = explicit
    header = (
        "# Triton Inference Server model configuration, written by `horizon export --triton-repo`.\n"
        "# One recurrent step with implicit state (see model_export/triton.py).\n"
    )
    return header + body
