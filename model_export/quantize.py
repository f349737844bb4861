"""Static int8 quantisation (QDQ) of an exported step, calibrated on real and synthetic sequences.

Activations are uint8 (asymmetric), weights int8 per output channel, calibrated with min/max over
the calibration frames. A recurrent model is calibrated with its *own* state: each calibration
sequence is run through the fp32 graph from a zero state and every step's state is recorded, so the
state ranges the quantiser sees are the ones the engine will feed.

``scope="backbone"`` quantises only the feed-forward part: every node that depends on a state
input (the ConvLSTMs, pooling and head) stays fp32, found from the graph rather than from layer names,
so it holds for any preset. ``scope="all"`` quantises the recurrent part too. ``keep_first_convs=N``
also leaves the first N convolutions of the graph (the stem and the first blocks, at the highest
resolution) in fp32: on the session-12 default, int8 of everything lost 4.71 AUC points on the
validation frames and int8 of everything but the first 16 convolutions 0.20-0.33. ``keep_fp32``
takes any other choice of nodes (``docs/results/probes/int8_exclude.py`` measures groups of them). Which is faster depends
on the model (int8 made a small ConvLSTM *slower* in /work/shared/STACK.md, while the 128-channel
ConvLSTMs of the presets gained; see docs/engine.md), so ``horizon export --int8`` measures both.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process

from horizon.geometry import Horizon, max_horizon_error
from horizon.metrics import horizon_auc
from horizon.model_metadata import IMAGE_INPUT, OFFSET_OUTPUT, SLOPE_OUTPUT
from model_export.frames import FrameSet
from model_export.onnx_export import (
    ExportError,
    check_contract,
    get_input_shape,
    get_metadata,
    session_inputs,
    set_metadata,
    zero_state,
)

SCOPES = ("backbone", "all")
# How activation ranges are taken from the calibration frames: the extremes, or the 0.001st and
# 99.999th percentiles (clips rare outliers so the common values get finer steps).
CALIBRATIONS = ("minmax", "percentile")
PERCENTILE = 99.999
# onnxruntime's histogram calibrator keeps every activation of every calibration frame in memory
# (about 60 MB per 448x224 frame for tchl_effnet: 302 frames ran out of 24 GB), so percentile
# calibration uses an evenly spaced subset of the frames; each still gets the state its sequence
# produced up to it.
PERCENTILE_MAX_FRAMES = 96


class QuantizationError(RuntimeError):
    """Quantisation failed or its inputs are unusable."""


@dataclass(frozen=True)
class QuantizationInfo:
    """What was quantised and how (recorded in the int8 file's metadata under ``training``)."""

    scope: str
    calibration: str
    calibration_frames: int
    calibration_sources: tuple[str, ...]
    excluded_nodes: int
    quantized_nodes: int
    fp32_first_convs: int = 0

    def to_dict(self) -> dict[str, object]:
        return {
            "scheme": "static QDQ, uint8 activations (asymmetric), int8 per-channel weights",
            "scope": self.scope,
            "calibration": (
                f"percentile {PERCENTILE}" if self.calibration == "percentile" else "min/max"
            ),
            "calibration_frames": self.calibration_frames,
            "calibration_sources": list(self.calibration_sources),
            "excluded_nodes": self.excluded_nodes,
            "quantized_nodes": self.quantized_nodes,
            "fp32_first_convs": self.fp32_first_convs,
        }


class SequenceCalibrationReader(CalibrationDataReader):  # type: ignore[misc]
    """Feeds the quantiser one frame at a time with the state the fp32 graph produced before it."""

    def __init__(
        self, fp32_path: str | os.PathLike[str], frames: FrameSet, max_feeds: int | None = None
    ) -> None:
        feeds = list(_calibration_feeds(fp32_path, frames))
        if max_feeds is not None and len(feeds) > max_feeds:
            keep = np.linspace(0, len(feeds) - 1, max_feeds).round().astype(int)
            feeds = [feeds[i] for i in keep]
        self._feeds = feeds
        self._next = 0

    def __len__(self) -> int:
        return len(self._feeds)

    def get_next(self) -> dict[str, np.ndarray] | None:
        if self._next >= len(self._feeds):
            return None
        feed = self._feeds[self._next]
        self._next += 1
        return feed

    def rewind(self) -> None:
        self._next = 0


def _calibration_feeds(
    fp32_path: str | os.PathLike[str], frames: FrameSet
) -> Iterator[dict[str, np.ndarray]]:
    metadata = get_metadata(onnx.load(os.fspath(fp32_path), load_external_data=False))
    session = ort.InferenceSession(os.fspath(fp32_path), providers=["CPUExecutionProvider"])
    outputs = [s.output for s in metadata.states]
    for start, stop in frames.sequences():
        state: list[np.ndarray] = zero_state(metadata, 1)
        for index in range(start, stop):
            feed = session_inputs(metadata, frames.frames[index : index + 1], state)
            yield feed
            if outputs:
                state = list(session.run(outputs, feed))


def recurrent_nodes(graph: onnx.GraphProto, state_inputs: list[str]) -> list[str]:
    """Names of the nodes that (transitively) consume a state input, in graph order."""
    tainted = set(state_inputs)
    names: list[str] = []
    for node in graph.node:  # ONNX graphs are topologically sorted
        if any(name in tainted for name in node.input):
            tainted.update(node.output)
            names.append(node.name)
    return names


def first_convs(graph: onnx.GraphProto, count: int) -> list[str]:
    """Names of the first ``count`` Conv nodes in graph order (fewer if the graph has fewer)."""
    return [n.name for n in graph.node if n.op_type == "Conv"][:count]


def _name_nodes(proto: onnx.ModelProto) -> None:
    """Give every unnamed node a unique name (the quantiser's exclusion list works by name)."""
    used = {n.name for n in proto.graph.node if n.name}
    for index, node in enumerate(proto.graph.node):
        if not node.name:
            candidate = f"{node.op_type}_{index}"
            while candidate in used:
                candidate += "_"
            node.name = candidate
            used.add(candidate)


def quantize_int8(
    fp32_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    calibration: FrameSet,
    *,
    scope: str = "backbone",
    calibration_method: str = "minmax",
    keep_first_convs: int = 0,
    keep_fp32: Callable[[onnx.GraphProto], Iterable[str]] | None = None,
) -> QuantizationInfo:
    """Write a static-QDQ int8 copy of ``fp32_path`` to ``out_path``, calibrated on ``calibration``.

    Args:
        fp32_path: an exported fp32 step (with ``horizon`` metadata).
        out_path: the int8 file to write; its metadata says ``precision: int8`` and records how it
            was quantised under ``training["quantization"]``.
        calibration: frames at the model's input size, in sequences.
        scope: ``"backbone"`` (leave the recurrent part fp32) or ``"all"``.
        calibration_method: ``"minmax"`` or ``"percentile"`` (see :data:`CALIBRATIONS`).
        keep_first_convs: leave the first this many Conv nodes (graph order) in fp32 as well.
        keep_fp32: names more nodes to leave in fp32, given the graph with every node named.

    Raises:
        QuantizationError: for an unknown scope or method, no frames, or a failed quantisation.
    """
    if scope not in SCOPES:
        raise QuantizationError(f"unknown quantisation scope {scope!r}; choose one of {SCOPES}")
    if calibration_method not in CALIBRATIONS:
        raise QuantizationError(
            f"unknown calibration {calibration_method!r}; choose one of {CALIBRATIONS}"
        )
    if len(calibration) == 0:
        raise QuantizationError("no calibration frames")
    if keep_first_convs < 0:
        raise QuantizationError(f"keep_first_convs must be >= 0, got {keep_first_convs}")
    source = onnx.load(os.fspath(fp32_path))
    metadata = get_metadata(source)
    if get_input_shape(source) is not None:
        raise QuantizationError(
            f"{fp32_path} is content-shaped (dynamic height and width); static int8 calibration "
            "runs at one shape: quantise a fixed-shape export instead"
        )
    if calibration.frames.shape[1:] != (metadata.input_height, metadata.input_width, 3):
        raise QuantizationError(
            f"calibration frames are {calibration.frames.shape[1:]}, the model takes "
            f"{(metadata.input_height, metadata.input_width, 3)}"
        )
    target = Path(out_path)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="horizon-int8-") as work:
        prepared = Path(work) / "prepared.onnx"
        quant_pre_process(os.fspath(fp32_path), os.fspath(prepared), skip_symbolic_shape=True)
        proto = onnx.load(os.fspath(prepared))
        _name_nodes(proto)
        onnx.save_model(proto, os.fspath(prepared))
        excluded: list[str] = []
        if scope == "backbone":
            excluded = recurrent_nodes(proto.graph, [s.input for s in metadata.states])
        early = first_convs(proto.graph, keep_first_convs)
        chosen = list(keep_fp32(proto.graph)) if keep_fp32 is not None else []
        known = {n.name for n in proto.graph.node}
        unknown = [name for name in chosen if name not in known]
        if unknown:
            raise QuantizationError(f"keep_fp32 named nodes the graph does not have: {unknown[:3]}")
        excluded = list(dict.fromkeys(early + excluded + chosen))
        reader = SequenceCalibrationReader(
            fp32_path,
            calibration,
            PERCENTILE_MAX_FRAMES if calibration_method == "percentile" else None,
        )
        raw = Path(work) / "int8.onnx"
        try:
            quantize_static(
                os.fspath(prepared),
                os.fspath(raw),
                reader,
                quant_format=QuantFormat.QDQ,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
                per_channel=True,
                calibrate_method=(
                    CalibrationMethod.Percentile
                    if calibration_method == "percentile"
                    else CalibrationMethod.MinMax
                ),
                nodes_to_exclude=excluded,
                extra_options={"CalibPercentile": PERCENTILE},
            )
        except Exception as exc:  # onnxruntime raises assorted types
            raise QuantizationError(f"{fp32_path}: static quantisation failed: {exc}") from exc
        quantized = onnx.load(os.fspath(raw))
    quantized_nodes = sum(1 for n in quantized.graph.node if n.op_type == "DequantizeLinear")
    info = QuantizationInfo(
        scope=scope,
        calibration=calibration_method,
        calibration_frames=len(reader),
        calibration_sources=tuple(calibration.sources),
        excluded_nodes=len(excluded),
        quantized_nodes=quantized_nodes,
        fp32_first_convs=len(early),
    )
    training = dict(metadata.training)
    training["quantization"] = info.to_dict()
    int8_meta = dataclasses.replace(metadata, precision="int8", training=training)
    set_metadata(quantized, int8_meta)
    try:
        check_contract(quantized, int8_meta)
    except ExportError as exc:
        raise QuantizationError(f"the int8 graph breaks the I/O contract: {exc}") from exc
    if quantized.graph.input[0].name != IMAGE_INPUT:
        raise QuantizationError("the int8 graph lost its image input")
    onnx.save_model(quantized, os.fspath(target))
    return info


@dataclass(frozen=True)
class PrecisionComparison:
    """int8 against fp32 on the same frames, each sequence run whole with its state fed back.

    Attributes:
        frames: frames compared.
        mean_le, max_le: ``L_e`` between the int8 and the fp32 lines (in each frame's original
            image, over its height).
        auc_fp32, auc_int8: horizon AUC (%) of each against the truth, where the frames have labels.
        sources: where the frames came from.
    """

    frames: int
    mean_le: float
    max_le: float
    auc_fp32: float | None
    auc_int8: float | None
    sources: tuple[str, ...]

    @property
    def auc_change(self) -> float | None:
        """int8 minus fp32 AUC, in percentage points."""
        if self.auc_fp32 is None or self.auc_int8 is None:
            return None
        return self.auc_int8 - self.auc_fp32

    def qualifies(self, max_change_points: float = 0.5, max_mean_le: float = 0.005) -> bool:
        """Whether int8 is faithful: AUC within ``max_change_points`` of fp32 either way (needs
        labelled frames) and its lines on average within ``max_mean_le`` of the fp32 lines.

        A change either way counts: on a 500-frame stream, quantising the ConvLSTM state drifted
        the lines by 0.9% of the image height on average and *raised* the AUC by a point by chance.
        """
        change = self.auc_change
        return (
            change is not None and abs(change) <= max_change_points and self.mean_le <= max_mean_le
        )

    def to_dict(self) -> dict[str, object]:
        return {
            "frames": self.frames,
            "mean_le_vs_fp32": self.mean_le,
            "max_le_vs_fp32": self.max_le,
            "auc_fp32_percent": self.auc_fp32,
            "auc_int8_percent": self.auc_int8,
            "auc_change_points": self.auc_change,
            "sources": list(self.sources),
        }


def predict_sequences(path: str | os.PathLike[str], frames: FrameSet) -> np.ndarray:
    """``(T, 2)`` offsets and slopes of the ONNX model at ``path`` over ``frames``, batch 1."""
    metadata = get_metadata(onnx.load(os.fspath(path), load_external_data=False))
    session = ort.InferenceSession(os.fspath(path), providers=["CPUExecutionProvider"])
    names = [OFFSET_OUTPUT, SLOPE_OUTPUT] + [s.output for s in metadata.states]
    rows = np.zeros((len(frames), 2), dtype=np.float64)
    for start, stop in frames.sequences():
        state: list[np.ndarray] = zero_state(metadata, 1)
        for index in range(start, stop):
            out = session.run(
                names, session_inputs(metadata, frames.frames[index : index + 1], state)
            )
            rows[index] = (float(out[0][0]), float(out[1][0]))
            state = list(out[2:])
    return rows


def _lines(predictions: np.ndarray, frames: FrameSet) -> list[Horizon]:
    height, width = frames.frames.shape[1:3]
    lines = []
    for (offset, slope), fit in zip(predictions, frames.fits, strict=True):
        line = Horizon.from_normalized(float(offset), float(slope), width, height)
        lines.append(fit.inverse(line) if fit is not None else line)
    return lines


def compare_precision(
    fp32_path: str | os.PathLike[str], int8_path: str | os.PathLike[str], frames: FrameSet
) -> PrecisionComparison:
    """Run both files over ``frames`` and compare their lines with each other and with the truth."""
    fp32 = _lines(predict_sequences(fp32_path, frames), frames)
    int8 = _lines(predict_sequences(int8_path, frames), frames)
    between = np.array([max_horizon_error(a, b) for a, b in zip(int8, fp32, strict=True)])
    auc_fp32 = auc_int8 = None
    if frames.labelled():
        truths = [h for h in frames.horizons if h is not None]
        auc_fp32 = 100 * horizon_auc(
            [max_horizon_error(e, t) for e, t in zip(fp32, truths, strict=True)]
        )
        auc_int8 = 100 * horizon_auc(
            [max_horizon_error(e, t) for e, t in zip(int8, truths, strict=True)]
        )
    return PrecisionComparison(
        frames=len(frames),
        mean_le=float(between.mean()),
        max_le=float(between.max()),
        auc_fp32=auc_fp32,
        auc_int8=auc_int8,
        sources=tuple(frames.sources),
    )
