"""``horizon.predictors``: the ONNX predictor steps the golden model like the golden trace; bad files
are refused by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from horizon.predictors import ModelFileError, OnnxPredictor, load_predictor

GOLDEN = Path(__file__).resolve().parent / "golden"


@pytest.mark.parametrize("stream", [0, 1])
def test_onnx_predictor_carries_the_state_like_the_golden_trace(stream: int) -> None:
    golden = np.load(GOLDEN / "tiny_temporal.npz")
    predictor = load_predictor(GOLDEN / "tiny_temporal.onnx")
    assert isinstance(predictor, OnnxPredictor) and predictor.temporal
    predicted = predictor.predict_sequence(iter(golden["frames"][:, stream]))
    expected = np.stack([golden["omega"][:, stream], golden["theta"][:, stream]], axis=1)
    np.testing.assert_allclose(predicted, expected, atol=1e-5)
    # A fresh sequence starts from zero state again: the first frame alone gives the first row.
    again = predictor.predict_sequence(iter(golden["frames"][:1, stream]))
    np.testing.assert_allclose(again, expected[:1], atol=1e-5)


def test_missing_unknown_and_foreign_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="no such model file"):
        load_predictor(tmp_path / "absent.onnx")
    (tmp_path / "weights.h5").write_bytes(b"x")
    with pytest.raises(ModelFileError, match="unknown model type"):
        load_predictor(tmp_path / "weights.h5")
    graph = helper.make_graph(
        [helper.make_node("Identity", ["x"], ["y"])],
        "foreign",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    onnx.save(model, str(tmp_path / "foreign.onnx"))
    with pytest.raises(ModelFileError, match="metadata"):
        load_predictor(tmp_path / "foreign.onnx")
