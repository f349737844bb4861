"""Does a network's trunk know the roll? A linear probe of its pooled features (issue 30).

    python docs/results/folds/probe.py MODEL [MODEL...] --data SPEC [SPEC...] --val SPEC [...]
        [--frames 480] [--motion-from DRIVE]

``MODEL`` is a ``.pt`` checkpoint, or ``imagenet:PRESET:WxH`` for the untrained network of a
preset at that input (its ImageNet trunk). For each model, draws ``--frames`` training frames
from the ``--data`` mix (clips of one frame, augmented and rotated as in training) and as many
from ``--val``, pools three feature maps (the trunk's output, the reduction's output and the
head's hidden layer) and fits a ridge regression from each to the normalised offset and slope on
the training frames. It prints the held-out R^2 of each probe next to that of the network's own
outputs. A trunk whose pooled features predict the slope (R^2 well above 0) while the network's
own slope output does not has the roll in it and an optimisation that never reads it; a trunk
whose probes fail too has not got it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from horizon.data.datasets import MOUNT_DEG, ClipDataset, parse_spec
from horizon.models import create_model
from horizon.models.checkpoint import load_checkpoint
from horizon.models.networks import HorizonNet

LAYERS = ("trunk", "reduce", "hidden", "trunk_cols2", "reduce_cols4", "trunk_xmoment")
ALPHAS = (1.0, 10.0, 100.0, 1000.0, 10000.0)


def load_model(text: str) -> HorizonNet:
    """A checkpoint path, or ``imagenet:PRESET:WxH`` (the preset's untrained network)."""
    if text.startswith("imagenet:"):
        _, preset, size = text.split(":")
        width, height = (int(v) for v in size.split("x"))
        model = create_model(preset, input_width=width, input_height=height, fit="letterbox")
        return model.eval()
    return load_checkpoint(text)[0]


def pooled_features(
    model: HorizonNet, frames: torch.Tensor
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Pooled features of each layer in :data:`LAYERS` and the network's ``(offset, slope)``
    for a batch of single frames ``(N, 3, H, W)`` (a memoryless view: no recurrent state)."""
    with torch.no_grad():
        x = model.normalize(frames.float())
        trunk = model.backbone(x)
        reduced = model.reduce(trunk)
        pooled = reduced.mean(dim=(2, 3))
        hidden = model.head[1](model.head[0](model.pool(reduced)))
        out = model.head[2](hidden) if model.lstm is None and model.tcn is None else None
    feats = {"trunk": trunk.mean(dim=(2, 3)).numpy(), "reduce": pooled.numpy()}
    feats["hidden"] = hidden.numpy()
    # column bins keep where along the width a feature is (left vs right: the roll's sign)
    feats["trunk_cols2"] = columns(trunk, 2)
    feats["reduce_cols4"] = columns(reduced, 4)
    x_coord = torch.linspace(-1.0, 1.0, trunk.shape[-1])
    feats["trunk_xmoment"] = torch.cat(
        [trunk.mean(dim=(2, 3)), (trunk * x_coord).mean(dim=(2, 3))], dim=1
    ).numpy()
    own = out.numpy() if out is not None else np.full((len(frames), 2), np.nan)
    return feats, own


def columns(features: torch.Tensor, bins: int) -> np.ndarray:
    """``(N, C * bins)``: the map averaged over its height and over ``bins`` column bands."""
    pooled = torch.nn.functional.adaptive_avg_pool2d(features, (1, bins))
    return pooled.flatten(1).numpy()


def draw(dataset: ClipDataset, count: int) -> tuple[torch.Tensor, np.ndarray]:
    """``count`` frames and their ``(offset, slope)`` targets, spread over the dataset."""
    index = np.linspace(0, len(dataset) - 1, count).astype(int)
    items = [dataset[int(i)] for i in index]
    frames = torch.stack([item["frames"][0] for item in items])
    targets = np.array([[float(item["offset"][0]), float(item["slope"][0])] for item in items])
    return frames, targets


def ridge_r2(
    train_x: np.ndarray, train_y: np.ndarray, test_x: np.ndarray, test_y: np.ndarray, alpha: float
) -> np.ndarray:
    """Held-out R^2 per target column of a ridge fit on standardised features (``alpha`` <= 0:
    chosen per column from :data:`ALPHAS` by 4-fold cross-validation on the training rows)."""
    if alpha <= 0:
        folds = np.arange(len(train_x)) % 4
        best = []
        for column in range(train_y.shape[1]):
            scores = [
                np.mean(
                    [
                        ridge_r2(
                            train_x[folds != k],
                            train_y[folds != k, column : column + 1],
                            train_x[folds == k],
                            train_y[folds == k, column : column + 1],
                            a,
                        )[0]
                        for k in range(4)
                    ]
                )
                for a in ALPHAS
            ]
            chosen = ALPHAS[int(np.argmax(scores))]
            best.append(
                ridge_r2(
                    train_x,
                    train_y[:, column : column + 1],
                    test_x,
                    test_y[:, column : column + 1],
                    chosen,
                )[0]
            )
        return np.array(best)
    mean, sd = train_x.mean(0), train_x.std(0) + 1e-6
    a, b = (train_x - mean) / sd, (test_x - mean) / sd
    a = np.hstack([a, np.ones((len(a), 1))])
    b = np.hstack([b, np.ones((len(b), 1))])
    penalty = alpha * np.eye(a.shape[1])
    penalty[-1, -1] = 0.0
    weights = np.linalg.solve(a.T @ a + penalty, a.T @ train_y)
    return r2(b @ weights, test_y)


def r2(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """R^2 per column (1 = exact, 0 = no better than the held-out mean)."""
    residual = ((pred - truth) ** 2).sum(0)
    total = ((truth - truth.mean(0)) ** 2).sum(0)
    return np.asarray(1.0 - residual / total)


def batched(
    model: HorizonNet, frames: torch.Tensor, size: int = 32
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """:func:`pooled_features` over ``frames`` in batches of ``size``."""
    feats: dict[str, list[np.ndarray]] = {name: [] for name in LAYERS}
    own = []
    for start in range(0, len(frames), size):
        f, o = pooled_features(model, frames[start : start + size])
        for name in LAYERS:
            feats[name].append(f[name])
        own.append(o)
    return {name: np.concatenate(v) for name, v in feats.items()}, np.concatenate(own)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+")
    parser.add_argument("--data", nargs="+", required=True)
    parser.add_argument("--val", nargs="+", required=True)
    parser.add_argument("--frames", type=int, default=480)
    parser.add_argument("--motion-from", nargs="*", default=[])
    parser.add_argument("--alpha", type=float, default=0.0, help="ridge penalty (0: by CV)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    motions = []
    if args.motion_from:
        from horizon.data.kitti import drive_up_vectors

        motions = [drive_up_vectors(Path(drive)) for drive in args.motion_from]
    sets: dict[tuple[int, int], tuple] = {}
    print("model | layer | R2 offset | R2 slope (held-out frames)")
    for text in args.models:
        model = load_model(text)
        size = (model.config.input_width, model.config.input_height)
        if size not in sets:
            made = []
            for specs, seed in ((args.data, 0), (args.val, 1)):
                dataset = ClipDataset(
                    [parse_spec(s) for s in specs],
                    1,
                    *size,
                    fit=model.config.fit,
                    seed=seed,
                    motions=motions,
                    mount_deg=MOUNT_DEG,
                    cache_mb=0,
                )
                made.append(draw(dataset, args.frames))
            sets[size] = tuple(made)
            (_, ty), (_, vy) = made
            print(
                f"targets {size}: sd offset {ty[:, 0].std():.4f} / {vy[:, 0].std():.4f}, "
                f"sd slope {ty[:, 1].std():.4f} / {vy[:, 1].std():.4f} (train / held-out)"
            )
        (tx, ty), (vx, vy) = sets[size]
        train_f, _ = batched(model, tx)
        val_f, own = batched(model, vx)
        for name in LAYERS:
            score = ridge_r2(train_f[name], ty, val_f[name], vy, args.alpha)
            print(f"{text} | {name} | {score[0]:.3f} | {score[1]:.3f}")
        if not np.isnan(own).any():
            score = r2(own, vy)
            print(
                f"{text} | own output | {score[0]:.3f} | {score[1]:.3f}  "
                f"(sd slope {own[:, 1].std():.4f})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
