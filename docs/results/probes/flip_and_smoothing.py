"""Probe: what test-time flip averaging and stronger smoothing buy on the validation sets.

For each model file and set, every sequence is run whole twice (state carried): as recorded and
mirrored left-right (the network input flipped; the mirrored line has the same offset and the
negated slope). Predictions are cached in ``--cache``/NAME (keyed by the model's NAME, not its file:
clear it when a file changes) so variants are cheap. Variants scored: raw and flip-averaged
(``--kinds``; ``const``, the level centre line, whose A_TV is the truth's own motion), each smoothed exponentially, plain and warm-started, at each ``--alphas`` value
(``--split``: every pair of offset and slope alphas).

Usage: python docs/results/probes/flip_and_smoothing.py --models NAME=PATH ... --sets SPEC ...
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

from horizon.evaluation import MethodResult, _iter_sequences, method_metrics
from horizon.geometry import Horizon
from horizon.predictors import OnnxPredictor, Predictor, TorchPredictor


def load(path: str) -> Predictor:
    return OnnxPredictor(path, threads=1) if path.endswith(".onnx") else TorchPredictor(path)


def predictions(model: Predictor, spec: str, cache: Path) -> list[dict]:
    """Per sequence: raw and mirrored normalized predictions, the fits and the sequence (labels)."""
    out = []
    for sequence, frames, fits in _iter_sequences(
        spec, model.input_width, model.input_height, model.fit, model.pad_value
    ):
        key = cache / f"{hashlib.sha1(f'{spec}|{sequence.name}'.encode()).hexdigest()[:16]}.npz"
        if key.is_file():
            with np.load(key) as z:
                raw, flipped = z["raw"], z["flipped"]
        else:
            frames = list(frames)
            raw = model.predict_sequence(iter(frames))
            mirrored = model.predict_sequence(
                iter(np.ascontiguousarray(f[:, ::-1]) for f in frames)
            )
            flipped = mirrored * np.array([1.0, -1.0])
            key.parent.mkdir(parents=True, exist_ok=True)
            np.savez(key, raw=raw, flipped=flipped)
        out.append({"raw": raw, "flipped": flipped, "fits": fits, "sequence": sequence})
    return out


def smooth(values: np.ndarray, alphas: tuple[float, float], warm: bool) -> np.ndarray:
    """Causal exponential smoothing per column (offset, slope); ``warm``: the newest frame's
    weight is ``max(alpha, 1 / (t + 1))``, a running mean until the average is ``1 / alpha``
    frames long (a random-walk Kalman filter started from no knowledge)."""
    out = np.empty_like(values)
    a = np.asarray(alphas, dtype=np.float64)
    for t in range(len(values)):
        w = np.maximum(a, 1.0 / (t + 1)) if warm else (np.ones(2) if t == 0 else a)
        out[t] = values[t] if t == 0 else w * values[t] + (1.0 - w) * out[t - 1]
    return out


def score(model: Predictor, sequences: list[dict], values_of) -> tuple[float, float]:
    """AUC (%) and A_TV of one variant, by ``horizon evaluate``'s own metrics."""
    result = MethodResult()
    for seq in sequences:
        result.horizons[seq["sequence"].name] = [
            fit.inverse(
                Horizon.from_normalized(float(o), float(s), model.input_width, model.input_height)
            )
            for (o, s), fit in zip(values_of(seq), seq["fits"], strict=True)
        ]
    metrics = method_metrics(result, [seq["sequence"] for seq in sequences])
    return 100.0 * metrics["auc_horizon"], metrics["atv"]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--models", nargs="+", required=True)
    parser.add_argument("--sets", nargs="+", required=True)
    parser.add_argument("--alphas", nargs="+", type=float, default=[1.0, 0.5, 0.3, 0.2, 0.1, 0.05])
    parser.add_argument("--kinds", nargs="+", default=["raw", "flip"])
    parser.add_argument("--split", action="store_true", help="offset and slope alphas apart")
    parser.add_argument("--cache", default="runs/probe/flip_cache")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    report = {}
    for item in args.models:
        name, path = item.split("=", 1)
        model = load(path)
        report[name] = {}
        for spec in args.sets:
            seqs = predictions(model, spec, Path(args.cache) / name)
            rows = {}
            pairs = [(a, a) for a in args.alphas]
            if args.split:
                pairs = [(ao, at) for ao in args.alphas for at in args.alphas]
            for kind in args.kinds:
                for warm in (False, True):
                    for ao, at in pairs:

                        def values_of(seq, kind=kind, pair=(ao, at), warm=warm):
                            v = seq["raw"]
                            if kind == "const":  # a fixed line: its A_TV is the truth's motion
                                v = np.zeros_like(v)
                            if kind == "flip":
                                v = 0.5 * (seq["raw"] + seq["flipped"])
                            return smooth(v, pair, warm)

                        auc, atv = score(model, seqs, values_of)
                        tag = "warm" if warm else "exp"
                        rows[f"{kind} {tag} ao={ao:g} at={at:g}"] = {"auc": auc, "atv": atv}
            report[name][spec] = rows
            if not args.split:
                line = "  ".join(
                    f"{k} {v['auc']:.2f}/{1e3 * v['atv']:.2f}" for k, v in rows.items()
                )
                print(f"{name} {spec}: {line}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
