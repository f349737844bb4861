"""The contract between an exported ONNX model and whatever runs it (the numpy core, no torch).

An exported model is one recurrent *step*:

* input ``image``: uint8 ``(N, H, W, 3)`` RGB at the model's input size, already fitted (see ``fit``);
  casting and normalisation happen inside the graph;
* for temporal models, state inputs ``h_in_0, c_in_0, h_in_1, c_in_1, ...`` float32 ``(N, C, h, w)``
  and the matching outputs ``h_out_0, c_out_0, ...``; a zero state starts a stream;
* outputs ``omega`` and ``theta`` float32 ``(N,)``: the horizon in the *network input image*, in the
  normalised form of :mod:`horizon.geometry` (``omega`` = offset ``(y_centre - H/2) / H``, positive
  below the centre; ``theta`` = slope in radians, positive rising to the right).

A *content-shaped* model (``horizon export --content-shaped``) leaves the image's height and width and
the state's spatial dims symbolic; its JSON then carries ``input_shape``, the rule
(:class:`horizon.imaging.InputShape`) by which a stream's input size is chosen from its frames, and
``input_width``/``input_height``/``states`` describe its reference size. A fixed-shape model's JSON has
no ``input_shape``.

The JSON under ``metadata_props["horizon"]`` describes all of this, so a server needs only the file.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

from horizon.imaging import INPUT_SHAPE_KEY, InputShape, InputShapeError

METADATA_KEY = "horizon"
FORMAT_VERSION = 1
IMAGE_INPUT = "image"
OFFSET_OUTPUT = "omega"
SLOPE_OUTPUT = "theta"

OUTPUT_MEANING = {
    OFFSET_OUTPUT: "normalised offset (y at the centre column - H/2) / H in the network input image; "
    "y down, positive below the centre",
    SLOPE_OUTPUT: "slope angle in radians; positive when the line rises to the right",
}


class MetadataError(ValueError):
    """The model file's ``horizon`` metadata is missing or malformed."""


@dataclass(frozen=True)
class StateSpec:
    """One recurrent state tensor: graph input and output names and its shape without the batch."""

    input: str
    output: str
    shape: tuple[int, int, int]


def state_specs(shapes: list[tuple[int, int, int]]) -> list[StateSpec]:
    """Names for a flat ``(h_0, c_0, h_1, c_1, ...)`` state, in that order."""
    specs = []
    for index, shape in enumerate(shapes):
        kind = "h" if index % 2 == 0 else "c"
        layer = index // 2
        specs.append(StateSpec(f"{kind}_in_{layer}", f"{kind}_out_{layer}", tuple(shape)))  # type: ignore[arg-type]
    return specs


@dataclass(frozen=True)
class ModelMetadata:
    """What the ``horizon`` metadata JSON holds (see the module docstring).

    ``input_shape`` is the shape rule of a content-shaped model and ``None`` for a fixed-shape one;
    ``input_width``, ``input_height`` and ``states`` are then the rule's reference size and the
    state there.
    """

    preset: str
    input_width: int
    input_height: int
    fit: str  # "letterbox" or "resize"
    pad_value: int = 127
    temporal: bool = True
    states: tuple[StateSpec, ...] = ()
    version: str = "0.1.0"
    precision: str = "fp32"
    training: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    input_shape: InputShape | None = None

    def __post_init__(self) -> None:
        rule = self.input_shape
        if rule is None:
            return
        width, height = self.input_width, self.input_height
        if not rule.accepts(width, height):
            raise MetadataError(
                f"{self.preset}: input_shape (stride {rule.stride}, sides "
                f"{rule.min_side}..{rule.max_side}) does not accept the reference input "
                f"{width}x{height}"
            )
        for spec in self.states:
            if tuple(spec.shape[1:]) != (height // rule.stride, width // rule.stride):
                raise MetadataError(
                    f"{self.preset}: state {spec.input} is {spec.shape} at {width}x{height}, not "
                    f"at the input_shape stride {rule.stride}"
                )

    @property
    def content_shaped(self) -> bool:
        """True when the input shape is chosen per stream (``input_shape`` is set)."""
        return self.input_shape is not None

    def to_json(self) -> str:
        """The metadata JSON; ``input_shape`` appears only for a content-shaped model, so a
        fixed-shape model's JSON is as it was before the field existed."""
        obj = asdict(self)
        obj["states"] = [asdict(s) for s in self.states]
        del obj[INPUT_SHAPE_KEY]
        if self.input_shape is not None:
            obj[INPUT_SHAPE_KEY] = self.input_shape.to_dict()
        obj["outputs"] = OUTPUT_MEANING
        obj["input"] = {
            "name": IMAGE_INPUT,
            "layout": "NHWC",
            "dtype": "uint8",
            "color": "RGB",
            "width": self.input_width,
            "height": self.input_height,
        }
        return json.dumps(obj, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ModelMetadata:
        """Parse the metadata JSON (the inverse of :meth:`to_json`).

        Raises:
            MetadataError: for another format version, an unknown fit, a missing or malformed
                field, or a malformed ``input_shape`` rule.
        """
        try:
            obj = json.loads(text)
            if int(obj.get("format_version", 0)) != FORMAT_VERSION:
                raise MetadataError(
                    f"metadata format_version {obj.get('format_version')} is not {FORMAT_VERSION}"
                )
            states = tuple(
                StateSpec(str(s["input"]), str(s["output"]), tuple(int(v) for v in s["shape"]))  # type: ignore[arg-type]
                for s in obj.get("states", [])
            )
            fit = str(obj["fit"])
            if fit not in ("letterbox", "resize"):
                raise MetadataError(f"unknown fit {fit!r}")
            try:
                input_shape = InputShape.from_metadata_json(text)
            except InputShapeError as exc:
                raise MetadataError(str(exc)) from exc
            return cls(
                preset=str(obj["preset"]),
                input_width=int(obj["input_width"]),
                input_height=int(obj["input_height"]),
                fit=fit,
                pad_value=int(obj.get("pad_value", 127)),
                temporal=bool(obj.get("temporal", bool(states))),
                states=states,
                version=str(obj.get("version", "0")),
                precision=str(obj.get("precision", "fp32")),
                training=dict(obj.get("training", {})),
                metrics=dict(obj.get("metrics", {})),
                input_shape=input_shape,
            )
        except MetadataError:
            raise
        except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
            raise MetadataError(f"malformed horizon metadata: {type(exc).__name__}: {exc}") from exc
