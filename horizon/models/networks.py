"""The horizon networks: backbone -> (ConvLSTMs | TCN | nothing) -> pooling -> FC -> ReLU -> FC(2).

One API for every preset (:class:`HorizonNet`):

* input frames are float32 RGB pixel values in [0, 255], (B, S, 3, H, W); the network normalises
  them itself as its backbone expects (so an ONNX export can be fed uint8 cast to float);
* outputs are the normalised horizon of :mod:`horizon.geometry`: ``offset = (omega - H/2) / H``
  and ``slope = theta`` (radians, positive rising to the right);
* the state is a flat tuple of tensors: ``(h_0, c_0, h_1, c_1)`` for the ConvLSTMs, the TCN's
  frame-feature buffers, or ``()`` for memoryless networks (single-frame and non-temporal).
"""

from __future__ import annotations

import torch
from torch import nn

from horizon.models import efficientnet, quantized, resnet
from horizon.models.config import ModelConfig
from horizon.models.convlstm import ConvLSTMStack
from horizon.models.errors import ModelError
from horizon.models.tcn import TCNStack

State = tuple[torch.Tensor, ...]


def _down(n: int, times: int) -> int:
    """Size after ``times`` stride-2 stages (ResNet's padded convs and TF "SAME" both give ceil)."""
    for _ in range(times):
        n = (n + 1) // 2
    return n


class HorizonNet(nn.Module):
    """A horizon-line network built from a :class:`ModelConfig` (see :func:`create_model`).

    Attributes:
        config: the frozen configuration it was built from.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        backbone: resnet.ResNet18 | efficientnet.EfficientNetLite | quantized.QuantEfficientNetLite
        if config.backbone == "resnet18":
            backbone = resnet.ResNet18(include_layer4=config.kind != "tcn")
        else:
            backbone = efficientnet.EfficientNetLite(config.backbone, include_head=False)
        self.backbone: nn.Module = backbone
        channels = backbone.out_channels
        self.reduce: nn.Module = nn.Identity()
        if config.reduce_channels:
            self.reduce = nn.Sequential(
                nn.Conv2d(channels, config.reduce_channels, 1, bias=False),
                nn.BatchNorm2d(config.reduce_channels),
                nn.ReLU(),
            )
            channels = config.reduce_channels
        self.lstm: ConvLSTMStack | None = None
        self.tcn: TCNStack | None = None
        # Stride-2 stages between the input and the map the temporal part sees.
        self._feature_stages = 5
        if config.kind == "temporal":
            self.lstm = ConvLSTMStack(
                channels, config.hidden, config.layers, config.cell, config.temporal
            )
            channels = self.lstm.out_channels
        elif config.kind == "tcn":
            if config.backbone == "resnet18":
                # Replaces layer4 (256 -> 512, stride 2) as in the paper's TCN baseline.
                self.tcn = TCNStack(channels, resnet.FEATURE_CHANNELS, config.tcn_widths, 2)
                self._feature_stages = 4
            else:
                self.tcn = TCNStack(channels, channels, config.tcn_widths, 1)
            channels = self.tcn.out_channels
        if config.pool == "moment":
            channels *= 2
        self.head = nn.Sequential(
            nn.Linear(channels, config.head_hidden), nn.ReLU(), nn.Linear(config.head_hidden, 2)
        )
        last = self.head[2]
        assert isinstance(last, nn.Linear)
        nn.init.normal_(last.weight, std=1e-3)  # start near the image-centre, level horizon
        nn.init.zeros_(last.bias)
        if config.qat:
            self.config = config.replace(qat=False)
            self.quantize_trunk()

    def quantize_trunk(self) -> None:
        """Make the trunk quantisation-aware in place (:mod:`horizon.models.quantized`): fold each
        BatchNorm of the backbone and the reduction into its conv (with the current running
        statistics) and add fake int8; ``config.qat`` becomes true. The recurrent part and the head
        stay float. The activation ranges still need calibrating (``quantized.observing``, then
        ``quantized.freeze``).

        Raises:
            ModelError: when the trunk is already quantisation-aware or not an EfficientNet one
                with a reduction.
        """
        if self.config.qat:
            raise ModelError(f"{self.config.name}: the trunk is already quantisation-aware")
        config = self.config.replace(qat=True)  # validates the combination
        assert isinstance(self.backbone, efficientnet.EfficientNetLite)
        self.backbone = quantized.QuantEfficientNetLite(self.backbone)
        self.reduce = quantized.quantize_reduction(self.reduce)
        self.config = config

    # -- state -------------------------------------------------------------------------------------
    def state_shapes(self, height: int, width: int) -> list[tuple[int, int, int]]:
        """Shape (C, h, w) of every state tensor (without batch) for an input of ``height x width``."""
        h, w = _down(height, self._feature_stages), _down(width, self._feature_stages)
        if self.lstm is not None:
            return [(c, h, w) for c in self.lstm.state_channels()]
        if self.tcn is not None:
            stride = self.tcn.first_stride
            shapes = []
            for channels, at_input in self.tcn.state_specs():
                if at_input or stride == 1:
                    shapes.append((channels, h, w))
                else:
                    shapes.append((channels, _down(h, 1), _down(w, 1)))
            return shapes
        return []

    def initial_state(
        self,
        batch: int,
        height: int,
        width: int,
        device: torch.device | None = None,
        dtype: torch.dtype | None = None,
    ) -> State:
        """The zero state for ``batch`` streams of ``height x width`` frames (``()`` when memoryless)."""
        ref = next(self.parameters())
        device = ref.device if device is None else device
        dtype = ref.dtype if dtype is None else dtype
        return tuple(
            torch.zeros(batch, *shape, device=device, dtype=dtype)
            for shape in self.state_shapes(height, width)
        )

    # -- inference ---------------------------------------------------------------------------------
    def normalize(self, frames: torch.Tensor) -> torch.Tensor:
        """RGB [0, 255] -> the backbone's input convention."""
        if self.config.backbone == "resnet18":
            return resnet.normalize(frames)
        return efficientnet.normalize(frames)

    def forward(
        self,
        frames: torch.Tensor,
        state: State | None = None,
        reset: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, State]:
        """Run a batch of sequences.

        Args:
            frames: (B, S, 3, H, W) float RGB in [0, 255].
            state: the state after the previous frames, or ``None`` to start from zeros.
            reset: optional (B, S) bool: where true, that sequence's state is zeroed before that
                frame, as if its stream started there (training's ``--state-reset``). ConvLSTM
                networks only; memoryless networks ignore it.

        Returns:
            ``(offset (B, S), slope (B, S), state)``.

        Raises:
            ModelError: when ``frames`` is not 5-D with 3 channels.
        """
        if frames.dim() != 5 or frames.shape[2] != 3:
            raise ModelError(
                f"frames must be (B, S, 3, H, W) RGB in [0, 255], got shape {tuple(frames.shape)}"
            )
        b, s, _, height, width = frames.shape
        if reset is not None and tuple(reset.shape) != (b, s):
            raise ModelError(f"reset must be (B, S) = {(b, s)}, got {tuple(reset.shape)}")
        if reset is not None and self.tcn is not None:
            raise ModelError("reset is not supported for TCN networks")
        if state is None:
            state = self.initial_state(int(b), int(height), int(width), frames.device, frames.dtype)
        x = self.normalize(frames.reshape(b * s, 3, height, width))
        features = self.reduce(self.backbone(x))
        features = features.reshape(b, s, *features.shape[1:])
        if self.lstm is not None:
            pooled_steps = []
            for t in range(s):
                if reset is not None:
                    keep = (~reset[:, t]).to(features.dtype).view(b, 1, 1, 1)
                    state = tuple(tensor * keep for tensor in state)
                y, state = self.lstm.step(features[:, t], state)
                pooled_steps.append(self.pool(y))
            pooled = torch.stack(pooled_steps, dim=1)
        elif self.tcn is not None:
            y, state = self.tcn(features, state)
            pooled = self.pool(y.flatten(0, 1)).reshape(b, s, -1)
        else:
            pooled = self.pool(features.flatten(0, 1)).reshape(b, s, -1)
        out = self.head(pooled)  # (B, S, 2)
        return out[..., 0], out[..., 1], state

    def pool(self, features: torch.Tensor) -> torch.Tensor:
        """``(N, C, h, w)`` -> the head's input, ``(N, C)`` (mean) or ``(N, 2C)`` (moment: the mean
        and the mean weighted by each column's centre across the width, in (-1, 1))."""
        mean = features.mean(dim=(2, 3))
        if self.config.pool == "mean":
            return mean
        # Column centres from the map's own width, so any input width (a dynamic ONNX axis) gets
        # its own: x_j = (2j + 1) / w - 1 for j = 0 .. w-1.
        ones = torch.ones_like(features[:1, :1, :1, :])
        width = ones.sum(dim=-1, keepdim=True)
        x = (2.0 * ones.cumsum(dim=-1) - 1.0) / width - 1.0
        return torch.cat([mean, (features * x).mean(dim=(2, 3))], dim=1)

    def step(self, frame: torch.Tensor, state: State) -> tuple[torch.Tensor, torch.Tensor, State]:
        """One frame per stream: (B, 3, H, W) in [0, 255] -> ``(offset (B,), slope (B,), state)``.

        Export-friendly: no branching on tensor values, the state is returned, never mutated.
        """
        offset, slope, new_state = self.forward(frame.unsqueeze(1), state)
        return offset[:, 0], slope[:, 0], new_state


def moment_pooled(model: HorizonNet) -> HorizonNet:
    """A copy of a mean-pooled ``model`` with moment pooling (``pool="moment"``) that computes
    exactly what ``model`` computes: the head's first layer reads the moment half with weights of
    zero, so a fine-tune starts at the given network and learns the moment from there.

    Raises:
        ModelError: when ``model`` is not mean-pooled, or is quantisation-aware (widen first).
    """
    if model.config.pool != "mean":
        raise ModelError(f"{model.config.name}: already {model.config.pool}-pooled")
    if model.config.qat:
        raise ModelError(
            f"{model.config.name}: quantisation-aware; add moment pooling before --qat"
        )
    wider = HorizonNet(model.config.replace(pool="moment"))
    weights = model.state_dict()
    first = weights["head.0.weight"]
    weights["head.0.weight"] = torch.cat([first, torch.zeros_like(first)], dim=1)
    wider.load_state_dict(weights, strict=True)
    return wider.train(model.training)


def build_model(config: ModelConfig, load_weights: bool = True) -> HorizonNet:
    """Build a network from a config and initialise it as ``config.init`` says.

    Args:
        config: the configuration.
        load_weights: ``False`` skips loading pretrained weights (a checkpoint will overwrite them).

    Raises:
        ModelError: when the pretrained weights are missing or do not fit.
    """
    if config.qat and load_weights and config.init != "random":
        # Pretrained weights fit the float trunk: load them there, then fold and quantise.
        model = build_model(config.replace(qat=False), load_weights=True)
        model.quantize_trunk()
        return model
    model = HorizonNet(config)
    if not load_weights or config.init == "random":
        return model
    path = config.init.partition(":")[2] or None
    if config.backbone == "resnet18":
        if path is None:
            raise ModelError(
                f"{config.name}: ResNet18 ImageNet weights are not bundled; pass "
                "init='imagenet:/path/to/resnet18-f37072fd.pth' (a torchvision file) or init='random'"
            )
        assert isinstance(model.backbone, resnet.ResNet18)
        resnet.load_imagenet(model.backbone, path)
    else:
        assert isinstance(model.backbone, efficientnet.EfficientNetLite)
        efficientnet.load_imagenet(model.backbone, path)
    return model
