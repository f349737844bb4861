"""Validation during training: AUC per validation set on whole sequences, state carried."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from horizon.imaging import InputShape, InputShapeError
from horizon.models import HorizonNet
from horizon.training.errors import TrainingError


def validate(
    model: HorizonNet,
    specs: Sequence[str],
    device: torch.device,
    max_sequences: int = 0,
    chunk_frames: int = 16,
    errors_out: dict[str, dict[str, list[float]]] | None = None,
    input_shape: InputShape | None = None,
) -> tuple[dict[str, float], float]:
    """Validation AUC per spec and the mean ``L_e`` over all of them.

    Every sequence runs whole (in chunks of ``chunk_frames``), its state carried from chunk to
    chunk; predictions are mapped back into each label's image before ``L_e``. The caller's
    selection score is the mean of the per-spec AUCs, so a small real set weighs as much as a
    large synthetic one. The model is left in eval mode; the caller restores training mode.

    Args:
        model: the network.
        specs: dataset specs (label-format folders).
        device: where the model runs.
        max_sequences: at most this many sequences per spec (0: all).
        chunk_frames: frames per forward call.
        errors_out: if given, filled with every frame's ``L_e`` as ``{spec: {sequence name:
            [L_e per frame, in order]}}`` (what a bootstrap over sequences resamples).
        input_shape: a content-shaped run's rule: each sequence at its own shape, as served.

    Returns:
        ``({spec: AUC}, mean L_e)``; ``({}, nan)`` when no frame was evaluated.
    """
    from horizon.data.datasets import iter_eval_sequences
    from horizon.geometry import Horizon, max_horizon_error
    from horizon.metrics import horizon_auc

    config = model.config
    model.eval()
    errors: dict[str, list[float]] = {}
    with torch.inference_mode():
        for spec in specs:
            spec_errors = errors.setdefault(spec, [])
            for count, item in enumerate(
                iter_eval_sequences(
                    spec, config.input_width, config.input_height, config.fit, 127, input_shape
                )
            ):
                if max_sequences and count >= max_sequences:
                    break
                state = None
                predictions: list[tuple[float, float]] = []
                for start in range(0, len(item), chunk_frames):
                    tensor = item.frames(start, min(len(item), start + chunk_frames))[None]
                    offset, slope, state = model(tensor.to(device).float(), state)
                    predictions += list(zip(offset[0].tolist(), slope[0].tolist(), strict=True))
                sequence_errors = []
                for (o, s), fit, label in zip(predictions, item.fits, item.labels, strict=True):
                    estimate = fit.inverse(
                        Horizon.from_normalized(o, s, fit.dst_width, fit.dst_height)
                    )
                    sequence_errors.append(max_horizon_error(estimate, label.horizon))
                spec_errors += sequence_errors
                if errors_out is not None:
                    errors_out.setdefault(spec, {})[item.name] = sequence_errors
    everything = [e for values in errors.values() for e in values]
    if not everything:
        return {}, float("nan")
    by_set = {spec: horizon_auc(values) for spec, values in errors.items() if values}
    return by_set, float(np.mean(everything))


def content_rule(option: Sequence[str] | None) -> InputShape | None:
    """``--content-shape MODE TARGET`` as a shape rule (stride 32), None without it.

    Raises:
        TrainingError: a malformed mode or target.
    """
    try:
        return InputShape.from_option(option)
    except InputShapeError as exc:
        raise TrainingError(f"--content-shape: {exc}") from exc
