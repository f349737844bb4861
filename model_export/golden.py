"""Golden files: tiny random-weight horizon networks exported with the real exporter, plus traces.

``tests/golden/tiny_temporal.{onnx,npz}`` and ``tests/golden/tiny_single.{onnx,npz}`` let the
service's tests check an engine against known numbers without torch. Each ``.npz`` holds:

* ``frames``: (T, N, H, W, 3) uint8, the inputs (N parallel streams, T steps);
* ``omega``, ``theta``: (T, N) float32, the outputs at every step with the state fed back from a
  zero start;
* ``h_out_0``, ``c_out_0``, ...: (T, N, C, h, w) float32, the state after every step;
* ``metadata``: the file's ``horizon`` metadata JSON (a 0-d string array).

``tests/golden/tiny_content.{onnx,npz}`` is a content-shaped export (dynamic height and width,
multiples of 8) of a smaller temporal network (one ConvLSTM of 4 channels, so the pair stays under
100 KB). Its ``.npz`` stores no frames: it replays ``tiny_temporal.npz``'s frames at two shapes,
derived exactly (:func:`content_frames`), and holds ``shapes`` (S, 2) ``(width, height)``,
``metadata`` and, per shape, ``omega@WxH``, ``theta@WxH``, ``h_out_0@WxH``, ``c_out_0@WxH``.

The networks are built from the real parts (:class:`horizon.models.convlstm.ConvLSTMStack` and the
same FC -> ReLU -> FC head) around a small strided-conv trunk, since every preset backbone is
megabytes. Regenerate with ``python -m model_export.golden`` (writes ``tests/golden/``).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from horizon.imaging import InputShape
from horizon.models.convlstm import ConvLSTMStack
from model_export.frames import synthetic_frames
from model_export.onnx_export import export_step_onnx, read_metadata, read_raw_metadata
from model_export.parity import stream_batch, torch_trace

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "tests" / "golden"
TINY_WIDTH, TINY_HEIGHT = 96, 48
GOLDEN_STEPS, GOLDEN_STREAMS = 8, 2
SEED = 0
CONTENT_NAME = "tiny_content"
# The tiny trunk's stride is 8; 96 is the golden frames' own width.
CONTENT_INPUT_SHAPE = InputShape("width", TINY_WIDTH, stride=8, min_side=16, max_side=192)
# (width, height): a 3:1 centre crop of the golden frames and their 2x2 mean.
CONTENT_SHAPES: tuple[tuple[int, int], ...] = ((96, 32), (48, 24))


@dataclass(frozen=True)
class TinyConfig:
    """The part of :class:`horizon.models.ModelConfig` that export reads."""

    name: str
    input_width: int = TINY_WIDTH
    input_height: int = TINY_HEIGHT
    fit: str = "letterbox"
    kind: str = "temporal"
    hidden: int = 8
    layers: int = 2


class TinyHorizonNet(nn.Module):
    """A three-conv stride-8 trunk, optionally two proposed-cell ConvLSTMs, mean pooling and the head.

    Same API as :class:`horizon.models.HorizonNet`: ``step(frame (B, 3, H, W) in [0, 255], state)``
    returns ``(offset (B,), slope (B,), new_state)``.
    """

    def __init__(self, config: TinyConfig) -> None:
        super().__init__()
        self.config = config
        self.trunk = nn.Sequential(
            nn.Conv2d(3, 8, 3, 2, 1),
            nn.BatchNorm2d(8),
            nn.ReLU(),
            nn.Conv2d(8, 12, 3, 2, 1),
            nn.ReLU(),
            nn.Conv2d(12, 16, 3, 2, 1),
            nn.ReLU(),
        )
        self.lstm = (
            ConvLSTMStack(16, config.hidden, config.layers, "proposed")
            if config.kind == "temporal"
            else None
        )
        self.head = nn.Sequential(nn.Linear(16, 16), nn.ReLU(), nn.Linear(16, 2))
        with (
            torch.no_grad()
        ):  # non-trivial BatchNorm statistics, so the export must fold them right
            bn = self.trunk[1]
            assert isinstance(bn, nn.BatchNorm2d)
            assert bn.running_mean is not None and bn.running_var is not None
            bn.running_mean.uniform_(-0.2, 0.2)
            bn.running_var.uniform_(0.5, 1.5)

    def state_shapes(self, height: int, width: int) -> list[tuple[int, int, int]]:
        if self.lstm is None:
            return []
        h, w = height, width
        for _ in range(3):
            h, w = (h + 1) // 2, (w + 1) // 2
        return [(c, h, w) for c in self.lstm.state_channels()]

    def step(
        self, frame: torch.Tensor, state: tuple[torch.Tensor, ...]
    ) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, ...]]:
        x = self.trunk((frame - 127.0) / 128.0)
        if self.lstm is not None:
            x, state = self.lstm.step(x, state)
        out = self.head(x.mean(dim=(2, 3)))
        return out[:, 0], out[:, 1], state


def tiny_model(kind: str = "temporal", seed: int = SEED) -> TinyHorizonNet:
    """The golden network of ``kind`` (``"temporal"`` or ``"single"``), deterministic per seed."""
    torch.manual_seed(seed)
    name = "tiny_temporal" if kind == "temporal" else "tiny_single"
    return TinyHorizonNet(TinyConfig(name=name, kind=kind)).eval()


def tiny_content_model(seed: int = SEED) -> TinyHorizonNet:
    """The content-shaped golden network: the tiny trunk, one ConvLSTM(4), deterministic per seed."""
    torch.manual_seed(seed)
    return TinyHorizonNet(TinyConfig(name=CONTENT_NAME, hidden=4, layers=1)).eval()


def golden_frames() -> np.ndarray:
    """The frames of ``tiny_temporal.npz`` / ``tiny_single.npz``: (T, N, 48, 96, 3) uint8."""
    frames, _ = synthetic_frames(GOLDEN_STEPS, TINY_WIDTH, TINY_HEIGHT, seed=SEED)
    return np.asarray(stream_batch(frames, GOLDEN_STREAMS), dtype=np.uint8)


def content_frames(frames: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The golden frames (T, N, 48, 96, 3) at a content shape, exactly (integer arithmetic):
    ``96x32`` is rows 8..39 (a centre crop), ``48x24`` the 2x2 mean rounded half up,
    ``(a + b + c + d + 2) // 4``.

    Raises:
        ValueError: for another shape.
    """
    if tuple(shape) == (96, 32):
        return np.ascontiguousarray(frames[:, :, 8:40])
    if tuple(shape) == (48, 24):
        t, n, h, w, c = frames.shape
        blocks = frames.astype(np.uint16).reshape(t, n, h // 2, 2, w // 2, 2, c)
        means: np.ndarray = (blocks.sum(axis=(3, 5)) + 2) // 4
        return means.astype(np.uint8)
    raise ValueError(f"no content frames for {shape}; the golden shapes are {CONTENT_SHAPES}")


def write_content_golden(out_dir: str | Path = GOLDEN_DIR) -> tuple[Path, Path]:
    """Export the content-shaped golden network and write its ``.onnx`` and ``.npz``.

    Returns:
        ``(onnx_path, npz_path)``.
    """
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    model = tiny_content_model()
    onnx_path = export_step_onnx(
        model, folder / f"{CONTENT_NAME}.onnx", input_shape=CONTENT_INPUT_SHAPE
    )
    metadata = read_metadata(onnx_path)
    frames = golden_frames()
    arrays: dict[str, np.ndarray] = {}
    for width, height in CONTENT_SHAPES:
        trace = torch_trace(model, metadata, content_frames(frames, (width, height)))
        for name, value in trace.values.items():
            arrays[f"{name}@{width}x{height}"] = value.astype(np.float32)
    npz_path = folder / f"{CONTENT_NAME}.npz"
    np.savez_compressed(
        npz_path,
        shapes=np.array(CONTENT_SHAPES, dtype=np.int64),
        metadata=np.array(read_raw_metadata(onnx_path)),
        **arrays,  # type: ignore[arg-type]
    )
    return onnx_path, npz_path


def write_golden(out_dir: str | Path = GOLDEN_DIR, kind: str = "temporal") -> tuple[Path, Path]:
    """Export the ``kind`` golden network and write its ``.onnx`` and ``.npz`` into ``out_dir``.

    Returns:
        ``(onnx_path, npz_path)``.
    """
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    model = tiny_model(kind)
    name = model.config.name
    onnx_path = export_step_onnx(model, folder / f"{name}.onnx")
    metadata = read_metadata(onnx_path)
    frames, _ = synthetic_frames(GOLDEN_STEPS, TINY_WIDTH, TINY_HEIGHT, seed=SEED)
    batches = stream_batch(frames, GOLDEN_STREAMS)
    trace = torch_trace(model, metadata, batches)
    npz_path = folder / f"{name}.npz"
    np.savez_compressed(
        npz_path,
        frames=batches,
        metadata=np.array(metadata.to_json()),
        **trace.values,  # type: ignore[arg-type]
    )
    return onnx_path, npz_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m model_export.golden", description="Regenerate the golden ONNX files."
    )
    parser.add_argument(
        "--out", type=Path, default=GOLDEN_DIR, help="folder (default tests/golden)"
    )
    args = parser.parse_args(argv)
    for kind in ("temporal", "single"):
        onnx_path, npz_path = write_golden(args.out, kind)
        meta = json.loads(str(np.load(npz_path)["metadata"]))
        print(
            f"wrote {onnx_path} ({onnx_path.stat().st_size} B) and {npz_path} "
            f"({npz_path.stat().st_size} B); states {[s['input'] for s in meta['states']]}"
        )
    onnx_path, npz_path = write_content_golden(args.out)
    print(
        f"wrote {onnx_path} ({onnx_path.stat().st_size} B) and {npz_path} "
        f"({npz_path.stat().st_size} B); content shapes {list(CONTENT_SHAPES)}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
