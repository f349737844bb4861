"""The Triton repository: config.pbtxt parsed with Triton's own schema, checked against the graph;
the repository's graph honours START and READY exactly; a content-shaped model's dims are -1."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
from google.protobuf import text_format
from sequence_controls import assert_controls_start_and_hold, run_graph
from tritonclient.grpc import model_config_pb2 as pb

from horizon.imaging import InputShape
from model_export.golden import CONTENT_INPUT_SHAPE, content_frames, golden_frames
from model_export.onnx_export import read_metadata, session_inputs
from model_export.triton import TritonError, TritonOptions, write_triton_repository

ONNX_TO_TRITON: dict[int, int] = {
    int(onnx.TensorProto.FLOAT): pb.TYPE_FP32,
    int(onnx.TensorProto.UINT8): pb.TYPE_UINT8,
}


@pytest.fixture(scope="module")
def repository(temporal_onnx: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_triton_repository(temporal_onnx, tmp_path_factory.mktemp("triton"))


def _config(folder: Path) -> pb.ModelConfig:
    return text_format.Parse((folder / "config.pbtxt").read_text(), pb.ModelConfig())


def _graph_io(path: Path) -> dict[str, tuple[int, list[int | str]]]:
    proto = onnx.load(str(path))
    table = {}
    for value in [*proto.graph.input, *proto.graph.output]:
        tensor = value.type.tensor_type
        dims = [d.dim_value if d.HasField("dim_value") else d.dim_param for d in tensor.shape.dim]
        table[value.name] = (tensor.elem_type, dims)
    return table


def test_layout_and_scheduler(repository: Path) -> None:
    assert repository.name == "horizon"
    assert (repository / "1" / "model.onnx").is_file()
    config = _config(repository)
    assert config.name == "horizon" and config.backend == "onnxruntime"
    assert config.max_batch_size == 8
    batching = config.sequence_batching
    assert batching.WhichOneof("strategy_choice") == "oldest"
    assert batching.oldest.max_candidate_sequences == 64
    assert batching.max_sequence_idle_microseconds == 5_000_000
    kinds = {c.name: c.control[0].kind for c in batching.control_input}
    assert kinds == {
        "START": pb.ModelSequenceBatching.Control.CONTROL_SEQUENCE_START,
        "READY": pb.ModelSequenceBatching.Control.CONTROL_SEQUENCE_READY,
    }
    assert all(list(c.control[0].fp32_false_true) == [0.0, 1.0] for c in batching.control_input)


def test_state_entries_match_the_graph(repository: Path, temporal_onnx: Path) -> None:
    config = _config(repository)
    io = _graph_io(repository / "1" / "model.onnx")
    meta = read_metadata(temporal_onnx)
    states = config.sequence_batching.state
    assert [(s.input_name, s.output_name) for s in states] == [
        (spec.input, spec.output) for spec in meta.states
    ]
    for state in states:
        for name in (state.input_name, state.output_name):
            dtype, dims = io[name]
            assert ONNX_TO_TRITON[dtype] == state.data_type == pb.TYPE_FP32
            assert isinstance(dims[0], str) and dims[1:] == list(state.dims)
        (initial,) = state.initial_state
        assert initial.zero_data and list(initial.dims) == list(state.dims)
        assert initial.data_type == pb.TYPE_FP32


def test_inputs_outputs_and_controls_match_the_graph(repository: Path) -> None:
    config = _config(repository)
    io = _graph_io(repository / "1" / "model.onnx")
    (image,) = config.input
    dtype, dims = io[image.name]
    assert image.name == "image" and ONNX_TO_TRITON[dtype] == image.data_type
    assert dims[1:] == list(image.dims) == [48, 96, 3]
    for output in config.output:
        dtype, dims = io[output.name]
        assert ONNX_TO_TRITON[dtype] == output.data_type and len(dims) == 1
        assert list(output.dims) == [1] and list(output.reshape.shape) == []
    for control in config.sequence_batching.control_input:
        dtype, dims = io[control.name]
        assert dtype == onnx.TensorProto.FLOAT and dims[1:] == [1]
    assert "horizon" in config.parameters  # the metadata JSON, for Triton clients


def test_controls_start_and_hold_the_state_exactly(repository: Path, temporal_onnx: Path) -> None:
    assert_controls_start_and_hold(repository / "1" / "model.onnx", temporal_onnx, 96, 48)


def test_single_frame_model_gets_the_dynamic_batcher(single_onnx: Path, tmp_path: Path) -> None:
    folder = write_triton_repository(single_onnx, tmp_path, name="single")
    config = _config(folder)
    assert not config.HasField("sequence_batching") and config.HasField("dynamic_batching")
    assert [i.name for i in onnx.load(str(folder / "1" / "model.onnx")).graph.input] == ["image"]


def test_options_are_validated() -> None:
    with pytest.raises(TritonError):
        TritonOptions(max_batch_size=4, preferred_batch_sizes=(8,))
    with pytest.raises(TritonError):
        TritonOptions(max_sequence_idle_us=0)


def test_config_text_is_readable(repository: Path) -> None:
    text = (repository / "config.pbtxt").read_text()
    assert text.startswith("# Triton Inference Server model configuration")
    assert "kind: CONTROL_SEQUENCE_START" in text and "kind: CONTROL_SEQUENCE_READY" in text
    assert 'backend: "onnxruntime"' in text


# -- a content-shaped model --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def content_repository(
    content_golden: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory
) -> Path:
    return write_triton_repository(content_golden[0], tmp_path_factory.mktemp("triton_content"))


def test_content_shaped_config_has_dynamic_height_and_width(content_repository: Path) -> None:
    config = _config(content_repository)
    (image,) = config.input
    assert list(image.dims) == [-1, -1, 3]
    io = _graph_io(content_repository / "1" / "model.onnx")
    assert all(isinstance(d, str) for d in io["image"][1][:3])
    for state in config.sequence_batching.state:
        assert list(state.dims) == [4, -1, -1]
        (initial,) = state.initial_state
        assert initial.zero_data and list(initial.dims) == [4, 1, 1]
        for name in (state.input_name, state.output_name):
            assert io[name][1][1] == 4 and all(isinstance(d, str) for d in io[name][1][2:])
    published = config.parameters["horizon"].string_value
    assert InputShape.from_metadata_json(published) == CONTENT_INPUT_SHAPE


def test_content_shaped_stream_starts_from_the_initial_state_at_its_shape(
    content_repository: Path, content_golden: tuple[Path, Path]
) -> None:
    """Triton's [C, 1, 1] initial state grows to the stream's shape; then the state runs on."""
    onnx_path, npz_path = content_golden
    golden = np.load(npz_path)
    frames = content_frames(golden_frames(), (96, 32))
    meta = read_metadata(onnx_path)
    state = [np.zeros((2, 4, 1, 1), np.float32) for _ in meta.states]
    ready = np.ones((2, 1), np.float32)
    for step in range(3):
        start = np.full((2, 1), 1.0 if step == 0 else 0.0, np.float32)
        feed = {**session_inputs(meta, frames[step], state), "START": start, "READY": ready}
        out = run_graph(content_repository / "1" / "model.onnx", feed)
        np.testing.assert_allclose(out[0], golden["omega@96x32"][step], atol=1e-5)
        np.testing.assert_allclose(out[3], golden["c_out_0@96x32"][step], atol=1e-5)
        state = out[2:]
