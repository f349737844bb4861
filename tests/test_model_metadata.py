"""ModelMetadata carries a content-shaped model's shape rule (``input_shape``), checked against its
reference size and state, and leaves a fixed-shape model's JSON exactly as it was.

Uses the golden files in tests/golden (regenerate with ``python -m model_export.golden``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import onnxruntime as ort
import pytest

from horizon.imaging import InputShape
from horizon.model_metadata import METADATA_KEY, MetadataError, ModelMetadata

GOLDEN = Path(__file__).resolve().parent / "golden"
CONTENT_RULE = InputShape("width", 96, stride=8, min_side=16, max_side=192)


def stored_json(name: str) -> str:
    """The ``horizon`` metadata JSON of a golden file, as onnxruntime reads it."""
    session = ort.InferenceSession(str(GOLDEN / f"{name}.onnx"), providers=["CPUExecutionProvider"])
    return str(session.get_modelmeta().custom_metadata_map[METADATA_KEY])


def test_content_golden_reports_its_rule() -> None:
    text = stored_json("tiny_content")
    meta = ModelMetadata.from_json(text)
    assert meta.content_shaped and meta.input_shape == CONTENT_RULE
    assert (meta.input_width, meta.input_height) == (96, 48)
    # Writing it back gives the stored bytes, the descriptive "fit" and "rounding" included.
    assert meta.to_json() == text
    assert json.loads(meta.to_json())["input_shape"]["rounding"].startswith("nearest multiple")


@pytest.mark.parametrize("name", ["tiny_temporal", "tiny_single"])
def test_fixed_shape_goldens_have_no_rule(name: str) -> None:
    text = stored_json(name)
    meta = ModelMetadata.from_json(text)
    assert meta.input_shape is None and not meta.content_shaped
    assert meta.to_json() == text and "input_shape" not in json.loads(meta.to_json())


def test_a_fixed_shape_model_can_be_given_a_rule_and_round_trips() -> None:
    fixed = ModelMetadata.from_json(stored_json("tiny_temporal"))  # 96x48, states at stride 8
    content = dataclasses.replace(fixed, input_shape=CONTENT_RULE)
    assert ModelMetadata.from_json(content.to_json()) == content
    assert dataclasses.replace(content, input_shape=None).to_json() == fixed.to_json()


def test_a_malformed_rule_is_a_metadata_error() -> None:
    document = json.loads(stored_json("tiny_content"))
    document["input_shape"] = {"mode": "height", "target": 96, "stride": 8}
    with pytest.raises(MetadataError, match="mode 'height'"):
        ModelMetadata.from_json(json.dumps(document))
    document["input_shape"] = [96]
    with pytest.raises(MetadataError, match="JSON object"):
        ModelMetadata.from_json(json.dumps(document))


def test_a_rule_must_fit_the_reference_size_and_state() -> None:
    fixed = ModelMetadata.from_json(stored_json("tiny_temporal"))
    with pytest.raises(MetadataError, match="does not accept the reference input 96x48"):
        dataclasses.replace(fixed, input_shape=InputShape("width", 96, stride=32, max_side=192))
    with pytest.raises(MetadataError, match="not at the input_shape stride 16"):
        dataclasses.replace(
            fixed, input_shape=InputShape("width", 96, stride=16, min_side=16, max_side=192)
        )
    document = json.loads(fixed.to_json())
    document["input_shape"] = InputShape("width", 96, stride=32, max_side=192).to_dict()
    with pytest.raises(MetadataError, match="reference input"):
        ModelMetadata.from_json(json.dumps(document))
