"""Rebuild a training checkpoint from an exported model: ``python -m model_export.recover``.

A shipped ``.onnx`` is all that survives of a run whose folder is gone. The exporter folds every
BatchNorm into the convolution before it (weight scaled, a ``<conv>.weight_bias`` added) and turns
the head's linear layers into MatMuls with transposed constants. Recovery reverses this onto a fresh
network of the model's preset: each folded convolution gets the folded weight, and its BatchNorm
becomes the identity in eval mode (running mean 0, running variance ``1 - eps``, scale 1) with the
folded bias as its shift. The result computes exactly what the ONNX file computes when its
BatchNorms stay in eval mode (``horizon train --bn freeze-all``), which the recovery checks by
running both on the same frames with the state fed back.

    python -m model_export.recover models/default.onnx --out runs/stage1/default.pt
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from horizon.models import HorizonNet, create_model, save_checkpoint


class RecoveryError(RuntimeError):
    """The ONNX file does not hold the weights of a network this project can rebuild."""


def _conv_batchnorm_pairs(model: HorizonNet) -> list[tuple[str, nn.Conv2d, nn.BatchNorm2d]]:
    """Every convolution directly followed (in registration order) by a BatchNorm."""
    modules = [
        (n, m) for n, m in model.named_modules() if isinstance(m, nn.Conv2d | nn.BatchNorm2d)
    ]
    pairs = []
    for (name, conv), (_, norm) in itertools.pairwise(modules):
        if isinstance(conv, nn.Conv2d) and isinstance(norm, nn.BatchNorm2d):
            pairs.append((name, conv, norm))
    return pairs


def _onnx_weights(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any], Any]:
    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(path))
    metadata = {p.key: p.value for p in model.metadata_props}
    if "horizon" not in metadata:
        raise RecoveryError(f"{path}: no 'horizon' metadata; not a model written by horizon export")
    weights = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
    return weights, json.loads(metadata["horizon"]), model.graph


def _linear_weights(graph: Any, weights: dict[str, np.ndarray], bias_name: str) -> np.ndarray:
    """The (out, in) weight of the linear layer whose bias is ``bias_name``: the constant of the
    MatMul feeding the Add that uses the bias (exported as ``x @ W^T``)."""
    producers = {out: node for node in graph.node for out in node.output}
    for node in graph.node:
        if node.op_type == "Add" and bias_name in node.input:
            other = next(i for i in node.input if i != bias_name)
            matmul = producers.get(other)
            if matmul is not None and matmul.op_type == "MatMul":
                constant = next((i for i in matmul.input if i in weights), None)
                if constant is not None:
                    return np.ascontiguousarray(weights[constant].T)
    raise RecoveryError(f"no MatMul + Add({bias_name}) in the graph")


def _conv_bias(graph: Any, weights: dict[str, np.ndarray], weight_name: str) -> np.ndarray | None:
    """The bias of the Conv node using ``weight_name``, whatever name the exporter gave it."""
    for node in graph.node:
        if node.op_type == "Conv" and len(node.input) > 2 and node.input[1] == weight_name:
            return weights.get(node.input[2])
    return None


def recover(path: str | Path, preset_options: dict[str, Any] | None = None) -> HorizonNet:
    """A network of the file's preset holding the file's weights (see the module docstring).

    Args:
        path: an ``.onnx`` written by ``horizon export`` (fp32).
        preset_options: overrides of the preset the network was trained with (e.g. a small test
            network's sizes); the preset name comes from the file.

    Raises:
        RecoveryError: when a weight is missing or mis-shaped.
    """
    file = Path(path)
    weights, metadata, graph = _onnx_weights(file)
    preset = metadata.get("preset")
    if not preset:
        raise RecoveryError(f"{file}: its metadata names no preset")
    model = create_model(str(preset), **{"init": "random", **(preset_options or {})})
    state = {k: v.clone() for k, v in model.state_dict().items()}
    filled: set[str] = set()

    def put(key: str, value: np.ndarray) -> None:
        if key not in state:
            raise RecoveryError(f"{file}: the network has no parameter {key}")
        if tuple(state[key].shape) != tuple(value.shape):
            raise RecoveryError(
                f"{file}: {key} is {tuple(value.shape)} in the file, "
                f"{tuple(state[key].shape)} in preset {preset}"
            )
        state[key] = torch.from_numpy(np.array(value, dtype=np.float32))
        filled.add(key)

    folded = {name: norm for name, _conv, norm in _conv_batchnorm_pairs(model)}
    norm_names = {id(m): n for n, m in model.named_modules()}
    for name, norm in folded.items():
        weight, bias = f"model.{name}.weight", f"model.{name}.weight_bias"
        if weight not in weights or bias not in weights:
            raise RecoveryError(f"{file}: folded convolution {name} missing ({weight})")
        put(f"{name}.weight", weights[weight])
        prefix = norm_names[id(norm)]
        put(f"{prefix}.bias", weights[bias])
        put(f"{prefix}.weight", np.ones_like(weights[bias]))
        put(f"{prefix}.running_mean", np.zeros_like(weights[bias]))
        put(f"{prefix}.running_var", np.full_like(weights[bias], 1.0 - norm.eps))
        filled.add(f"{prefix}.num_batches_tracked")
    for key in state:
        if key in filled:
            continue
        onnx_name = f"model.{key}"
        if onnx_name in weights:
            put(key, weights[onnx_name])
        elif key.startswith("head.") and key.endswith(".weight"):
            put(key, _linear_weights(graph, weights, onnx_name.replace(".weight", ".bias")))
        elif key.endswith(".bias"):
            conv_bias = _conv_bias(graph, weights, onnx_name.removesuffix(".bias") + ".weight")
            if conv_bias is not None:
                put(key, conv_bias)
    missing = [k for k in state if k not in filled]
    if missing:
        raise RecoveryError(f"{file}: no weights found for {missing[:6]}")
    model.load_state_dict(state, strict=True)
    return model.eval()


def max_difference(model: HorizonNet, path: str | Path, steps: int = 8, seed: int = 0) -> float:
    """Largest |torch - onnxruntime| over the outputs of ``steps`` recurrent steps of random
    frames (two streams), each side feeding back its own state."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    inputs = session.get_inputs()
    image = inputs[0]
    height, width = int(image.shape[1]), int(image.shape[2])
    rng = np.random.default_rng(seed)
    state_t = model.initial_state(2, height, width)
    state_o = [np.zeros((2, *s.shape[1:]), dtype=np.float32) for s in state_t]
    worst = 0.0
    with torch.inference_mode():
        for _ in range(steps):
            frames = rng.integers(0, 256, size=(2, height, width, 3), dtype=np.uint8)
            tensor = torch.from_numpy(frames).permute(0, 3, 1, 2).float()
            offset, slope, state_t = model.step(tensor, state_t)
            feed = {
                image.name: frames,
                **{i.name: s for i, s in zip(inputs[1:], state_o, strict=True)},
            }
            outputs = session.run(None, feed)
            ours = np.stack([offset.numpy(), slope.numpy()], axis=1)
            theirs = np.stack(
                [np.asarray(outputs[0]).reshape(2), np.asarray(outputs[1]).reshape(2)], 1
            )
            worst = max(worst, float(np.abs(ours - theirs).max()))
            state_o = [np.asarray(o, dtype=np.float32) for o in outputs[2:]]
    return worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m model_export.recover", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("onnx", type=Path, help="an fp32 .onnx written by horizon export")
    parser.add_argument("--out", type=Path, required=True, help="checkpoint (.pt) to write")
    parser.add_argument("--tolerance", type=float, default=1e-4, help="max |torch - onnx| output")
    args = parser.parse_args(argv)
    try:
        model = recover(args.onnx)
        difference = max_difference(model, args.onnx)
    except RecoveryError as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 1
    print(f"{args.onnx}: preset {model.config.name}, max |torch - onnx| {difference:.2e}")
    if not difference <= args.tolerance:
        print(f"recover: outputs differ by more than {args.tolerance:g}", file=sys.stderr)
        return 1
    save_checkpoint(args.out, model, recovered_from=str(args.onnx), max_difference=difference)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
