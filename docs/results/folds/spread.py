"""Has a run collapsed to a constant line? Its prediction spread over held-out stills.

    python docs/results/folds/spread.py MODEL [MODEL...] [--data data_cache/yud/test] [--count 12]

For each model (a ``.pt`` checkpoint or an exported ``.onnx``), predicts the first ``count``
sequences of ``--data`` one frame at a time and prints the standard deviation of its normalised
offset and slope (units of the input's height, and of tan(slope)). A model that reads its frames
spreads like the truth does (York Urban test: about 0.1 in offset); a collapsed run gives ~0. The
fold protocol (``README.md`` here) checks this before a run's score is read.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from horizon.data.datasets import iter_eval_sequences
from horizon.predictors import load_predictor


def prediction_spread(model: str, data: str, count: int) -> tuple[float, float, int]:
    """``(sd of offset, sd of slope, frames)`` of ``model``'s predictions on ``data``."""
    predictor = load_predictor(model)
    rows = []
    sequences = iter_eval_sequences(
        data, predictor.input_width, predictor.input_height, predictor.fit, predictor.pad_value
    )
    for index, item in enumerate(sequences):
        if index == count:
            break
        frames = (np.ascontiguousarray(f.transpose(1, 2, 0)) for f in item.iter_frames())
        rows.append(predictor.predict_sequence(frames))
    values = np.concatenate(rows) if rows else np.zeros((0, 2))
    return float(values[:, 0].std()), float(values[:, 1].std()), len(values)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+")
    parser.add_argument("--data", default="data_cache/yud/test")
    parser.add_argument("--count", type=int, default=12, help="sequences (York Urban: one image)")
    args = parser.parse_args(argv)
    for model in args.models:
        offset_sd, slope_sd, frames = prediction_spread(model, args.data, args.count)
        print(f"{model}: {frames} frames, sd offset {offset_sd:.4f}, sd slope {slope_sd:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
