"""Pixel operations that go with :class:`horizon.geometry.ImageFit` (numpy + OpenCV, no torch).

The service and the data pipeline both fit frames to a network's input with these, so training and
serving see identical pixels. :class:`InputShape` is the rule a content-shaped model (one exported
with ``horizon export --content-shaped``) gives for choosing a stream's input shape from its frames.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from horizon.geometry import ImageFit

# Mid-grey: 127 maps to ~0 under EfficientNet-Lite's (x - 127) / 128 normalisation.
DEFAULT_PAD_VALUE = 127

UInt8Image = npt.NDArray[np.uint8]


def apply_fit(image: UInt8Image, fit: ImageFit, pad_value: int = DEFAULT_PAD_VALUE) -> UInt8Image:
    """Resize and pad ``image`` (H, W, C uint8) into the canvas described by ``fit``.

    The content is resampled with area interpolation when shrinking and bilinear when enlarging, and
    placed so that the image's corner coordinates map exactly as ``fit`` says (sub-pixel padding is
    realised by the warp, not rounded away).
    """
    height, width = image.shape[:2]
    if (width, height) != (int(fit.src_width), int(fit.src_height)):
        raise ValueError(
            f"image is {width}x{height} but the fit was made for {fit.src_width}x{fit.src_height}"
        )
    dst_w, dst_h = int(fit.dst_width), int(fit.dst_height)
    shrinking = fit.scale_x < 1.0 and fit.scale_y < 1.0
    integral_pad = float(fit.pad_left).is_integer() and float(fit.pad_top).is_integer()
    content_w = fit.src_width * fit.scale_x
    content_h = fit.src_height * fit.scale_y
    if integral_pad and float(content_w).is_integer() and float(content_h).is_integer():
        interp = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
        resized = cv2.resize(image, (int(content_w), int(content_h)), interpolation=interp)
        canvas = np.full((dst_h, dst_w, *image.shape[2:]), pad_value, dtype=np.uint8)
        x0, y0 = int(fit.pad_left), int(fit.pad_top)
        canvas[y0 : y0 + resized.shape[0], x0 : x0 + resized.shape[1]] = resized
        return canvas
    # General case: one affine warp in corner coordinates. OpenCV's warp uses pixel-centre
    # coordinates, so shift by half a pixel on both sides of the map.
    sx, sy = fit.scale_x, fit.scale_y
    tx = fit.pad_left + 0.5 * sx - 0.5
    ty = fit.pad_top + 0.5 * sy - 0.5
    matrix = np.array([[sx, 0.0, tx], [0.0, sy, ty]], dtype=np.float64)
    source = image
    if shrinking and min(sx, sy) < 0.5:
        # Pre-shrink with area averaging to avoid aliasing, then warp the remainder.
        pre_w = max(1, int(round(width * sx * 2)))
        pre_h = max(1, int(round(height * sy * 2)))
        source = np.asarray(
            cv2.resize(image, (pre_w, pre_h), interpolation=cv2.INTER_AREA), dtype=np.uint8
        )
        fx, fy = pre_w / width, pre_h / height
        matrix = np.array(
            [
                [sx / fx, 0.0, fit.pad_left + 0.5 * sx / fx - 0.5],
                [0.0, sy / fy, fit.pad_top + 0.5 * sy / fy - 0.5],
            ],
            dtype=np.float64,
        )
    border = (pad_value,) * (image.shape[2] if image.ndim == 3 else 1)
    warped = cv2.warpAffine(
        source,
        matrix,
        (dst_w, dst_h),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=border,
    )
    return np.asarray(warped, dtype=np.uint8)


# -- content-shaped input ---------------------------------------------------------------------------
INPUT_SHAPE_KEY = "input_shape"
SHAPE_MODES = ("width", "area")


class InputShapeError(ValueError):
    """An input-shape rule is malformed, or a shape does not fit a content-shaped model."""


@dataclass(frozen=True)
class InputShape:
    """How a content-shaped model's input size is chosen: the frame at its own aspect, no letterbox.

    The frame is scaled to ``target`` (a width in pixels for ``mode="width"``, an area in pixels for
    ``mode="area"``) keeping its aspect; both sides are then rounded to the nearest multiple of
    ``stride`` (ties up) and clamped to ``[min_side, max_side]``. The frame fills the whole input
    (:meth:`content_fit`, a stretch whose two scales differ only by the rounding), so no FLOPs run
    on padding. The recurrent state of such a model is ``(C, height / stride, width / stride)``.

    Attributes:
        mode: ``"width"`` or ``"area"``.
        target: the target width (px) or area (px^2).
        stride: the trunk's total stride; every chosen side is a multiple of it.
        min_side, max_side: the smallest and largest side the model accepts (multiples of ``stride``).
    """

    mode: str
    target: int
    stride: int = 32
    min_side: int = 64
    max_side: int = 896

    def __post_init__(self) -> None:
        if self.mode not in SHAPE_MODES:
            raise InputShapeError(f"input_shape mode {self.mode!r}: choose one of {SHAPE_MODES}")
        if int(self.stride) < 1 or int(self.target) < 1:
            raise InputShapeError(
                f"input_shape stride and target must be positive, got {self.stride}, {self.target}"
            )
        if self.min_side % self.stride or self.max_side % self.stride:
            raise InputShapeError(
                f"input_shape min_side {self.min_side} and max_side {self.max_side} must be "
                f"multiples of the stride {self.stride}"
            )
        if not self.stride <= self.min_side <= self.max_side:
            raise InputShapeError(
                f"input_shape needs stride <= min_side <= max_side, got {self.stride}, "
                f"{self.min_side}, {self.max_side}"
            )

    def _side(self, value: float) -> int:
        rounded = self.stride * max(1, math.floor(value / self.stride + 0.5))
        return int(min(max(rounded, self.min_side), self.max_side))

    def choose(self, frame_width: int, frame_height: int) -> tuple[int, int]:
        """The input ``(width, height)`` for frames of ``frame_width x frame_height``.

        Raises:
            InputShapeError: for a non-positive frame size.
        """
        if frame_width < 1 or frame_height < 1:
            raise InputShapeError(f"frame size {frame_width}x{frame_height} must be positive")
        if self.mode == "width":
            scale = self.target / frame_width
        else:
            scale = math.sqrt(self.target / (frame_width * frame_height))
        return self._side(frame_width * scale), self._side(frame_height * scale)

    @classmethod
    def from_option(cls, option: Sequence[Any] | None) -> InputShape | None:
        """``[MODE, TARGET]`` (``horizon train --content-shape``, as a checkpoint records it) as a
        rule with the default stride and sides; None for an empty or missing option.

        Raises:
            InputShapeError: for a malformed mode or target.
        """
        if not option:
            return None
        if len(option) != 2:
            raise InputShapeError(f"a content shape is MODE TARGET, got {list(option)}")
        mode, target = option
        try:
            value = int(target)
        except ValueError as exc:
            raise InputShapeError(f"a content shape's target is a number, got {target!r}") from exc
        return cls(str(mode), value)

    def accepts(self, width: int, height: int) -> bool:
        """Whether the model runs at ``width x height`` (stride multiples within the bounds)."""
        return all(
            side % self.stride == 0 and self.min_side <= side <= self.max_side
            for side in (width, height)
        )

    def content_fit(self, frame_width: int, frame_height: int) -> ImageFit:
        """The exact fit of a frame into its own chosen shape (a stretch filling the input)."""
        width, height = self.choose(frame_width, frame_height)
        return ImageFit.stretch(frame_width, frame_height, width, height)

    def fit_for_frame(
        self, frame_width: int, frame_height: int, shape: tuple[int, int]
    ) -> ImageFit:
        """The fit of a frame into a stream whose shape is already ``shape`` (width, height).

        A frame whose own choice is ``shape`` gets :meth:`content_fit`; any other (a stream whose
        frames changed size) is letterboxed into ``shape``, so the stream's state keeps its shape.

        Raises:
            InputShapeError: when the model does not accept ``shape``.
        """
        width, height = int(shape[0]), int(shape[1])
        if not self.accepts(width, height):
            raise InputShapeError(
                f"shape {width}x{height} is not a multiple of {self.stride} within "
                f"{self.min_side}..{self.max_side}"
            )
        if self.choose(frame_width, frame_height) == (width, height):
            return ImageFit.stretch(frame_width, frame_height, width, height)
        return ImageFit.letterbox(frame_width, frame_height, width, height)

    def state_shapes(
        self,
        reference: list[tuple[int, int, int]] | tuple[tuple[int, int, int], ...],
        width: int,
        height: int,
    ) -> list[tuple[int, int, int]]:
        """The state shapes ``(C, h, w)`` at ``width x height``, given their channels in ``reference``
        (e.g. the metadata's state shapes at the reference input size).

        Raises:
            InputShapeError: when the model does not accept ``width x height``.
        """
        if not self.accepts(width, height):
            raise InputShapeError(
                f"shape {width}x{height} is not a multiple of {self.stride} within "
                f"{self.min_side}..{self.max_side}"
            )
        return [(int(c), height // self.stride, width // self.stride) for c, _h, _w in reference]

    def to_dict(self) -> dict[str, Any]:
        """The metadata entry (``input_shape`` in the model's ``horizon`` JSON)."""
        return {
            "mode": self.mode,
            "target": int(self.target),
            "stride": int(self.stride),
            "min_side": int(self.min_side),
            "max_side": int(self.max_side),
            "fit": "resize",
            "rounding": "nearest multiple of stride, ties up, then clamped to min_side..max_side",
        }

    @classmethod
    def from_dict(cls, obj: dict[str, Any]) -> InputShape:
        """Inverse of :meth:`to_dict` (the descriptive ``fit`` and ``rounding`` are not read).

        Raises:
            InputShapeError: for a missing or malformed field.
        """
        try:
            return cls(
                mode=str(obj["mode"]),
                target=int(obj["target"]),
                stride=int(obj["stride"]),
                min_side=int(obj.get("min_side", 64)),
                max_side=int(obj.get("max_side", 896)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, InputShapeError):
                raise
            raise InputShapeError(
                f"malformed input_shape {obj!r}: {type(exc).__name__}: {exc}"
            ) from exc

    @classmethod
    def from_metadata_json(cls, text: str) -> InputShape | None:
        """The rule in a model's ``horizon`` metadata JSON, or ``None`` for a fixed-shape model.

        Raises:
            InputShapeError: when the JSON or its ``input_shape`` entry is malformed.
        """
        try:
            document = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputShapeError(f"horizon metadata is not JSON: {exc}") from exc
        entry = document.get(INPUT_SHAPE_KEY) if isinstance(document, dict) else None
        if entry is None:
            return None
        if not isinstance(entry, dict):
            raise InputShapeError(f"input_shape must be a JSON object, got {entry!r}")
        return cls.from_dict(entry)
