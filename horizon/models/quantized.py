"""Quantisation-aware training of an EfficientNet-Lite trunk: fake int8 the way onnxruntime runs it.

``config.qat`` (``horizon train --qat``) replaces the trunk, the backbone and the 1x1 reduction, by
the same convolutions with every BatchNorm folded into its conv (from the running statistics) and
fake quantisation where an int8 engine rounds:

* weights: int8, symmetric per output channel, ``scale = max |w| / 127`` from the current weights
  at every forward (so the scale follows training and the export quantises exactly the same way);
* activations: uint8, asymmetric per tensor, on the output of every conv after its activation
  (ReLU6, or ReLU for the reduction; none after a block's projection) and on every residual sum;
  the trunk's input, ``(x - 127) / 128`` of pixels in [0, 255], is fixed at ``scale = 1/128``,
  ``zero_point = 127``, which represents it exactly.

Every conv input is then a quantised tensor, every conv output is requantised, and a ReLU6 before a
uint8 range that starts at zero and ends at or below 6 is exactly what onnxruntime drops when it
fuses ``DequantizeLinear -> Conv -> Clip -> QuantizeLinear`` into ``QLinearConv``.

Activation ranges are calibrated, then frozen (:class:`ActivationQuantizer`): under
:func:`observing` each quantiser passes its input through and keeps the mean over batches of the
batch minimum and maximum; :func:`freeze` turns those into scales. Before calibration a quantiser is
the identity, so an uncalibrated QAT network computes what the float network computes (up to the
weight rounding). Straight-through gradients come from ``torch.fake_quantize_*``: the identity inside
the range, zero outside it.

The recurrent part (ConvLSTMs), pooling and head stay float.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from horizon.models import efficientnet
from horizon.models.errors import ModelError

ACTIVATION_QMIN, ACTIVATION_QMAX = 0, 255  # uint8, asymmetric
WEIGHT_QMAX = 63
ACTIVATIONS = ("relu6", "relu", "none")
_MIN_SCALE = 1e-8


# Two operators for export only. torch.export has no kernels for ``torch.fake_quantize_*`` (they
# decompose into ``*_cachemask`` ops without fake-tensor support), so an exported trunk calls these
# instead; ``model_export.qat`` translates them to ONNX ``QuantizeLinear``/``DequantizeLinear``.
# Training uses ``torch.fake_quantize_*`` (same numbers, with straight-through gradients).
@torch.library.custom_op("horizon::quantize_dequantize", mutates_args=())
def quantize_dequantize(x: torch.Tensor, scale: float, zero_point: int) -> torch.Tensor:
    """uint8 per-tensor quantise-dequantise: ``(clamp(round(x / scale) + zp, 0, 255) - zp) * scale``."""
    return torch.fake_quantize_per_tensor_affine(
        x, scale, zero_point, ACTIVATION_QMIN, ACTIVATION_QMAX
    )


@quantize_dequantize.register_fake
def _(x: torch.Tensor, scale: float, zero_point: int) -> torch.Tensor:
    return torch.empty_like(x)


@torch.library.custom_op("horizon::dequantize_weight", mutates_args=())
def dequantize_weight(weight_int8: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """int8 conv weights (C_out, ...) times their per-output-channel scales (C_out,)."""
    shape = (-1,) + (1,) * (weight_int8.dim() - 1)
    return weight_int8.float() * scale.view(shape)


@dequantize_weight.register_fake
def _(weight_int8: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return torch.empty(weight_int8.shape, dtype=torch.float32, device=weight_int8.device)


class ActivationQuantizer(nn.Module):
    """Per-tensor uint8 fake quantisation with a calibrated, then frozen, range.

    Buffers (saved with the weights): ``scale`` and ``zero_point`` (what is applied once frozen),
    ``running_min``/``running_max`` (the means of the batch extremes seen while observing),
    ``observations`` (batches seen) and ``frozen``.

    Args:
        fixed: ``(scale, zero_point)`` to freeze at from the start (no calibration).
    """

    scale: torch.Tensor
    zero_point: torch.Tensor
    running_min: torch.Tensor
    running_max: torch.Tensor
    observations: torch.Tensor
    frozen: torch.Tensor

    def __init__(self, fixed: tuple[float, int] | None = None) -> None:
        super().__init__()
        self.register_buffer("scale", torch.tensor(1.0))
        self.register_buffer("zero_point", torch.tensor(0, dtype=torch.int32))
        self.register_buffer("running_min", torch.tensor(0.0))
        self.register_buffer("running_max", torch.tensor(0.0))
        self.register_buffer("observations", torch.tensor(0, dtype=torch.int64))
        self.register_buffer("frozen", torch.tensor(False))
        self.observing = False  # set by :func:`observing`, never saved
        self.exporting = False  # set by :func:`export_mode`, never saved
        # The Python mirror of the ``frozen`` buffer, which forward branches on (an exported
        # graph cannot branch on a buffer's value); loading a state dict updates it.
        # The scale and zero point are mirrored too: the exporter has no kernel for the
        # tensor-parameter fake quantisation, and Python numbers become graph constants.
        self.is_frozen = False
        self.scale_value, self.zero_point_value = 1.0, 0
        if fixed is not None:
            self.scale.fill_(fixed[0])
            self.zero_point.fill_(fixed[1])
            self.frozen.fill_(True)
            self._mirror()

    def _mirror(self) -> None:
        self.is_frozen = bool(self.frozen)
        self.scale_value, self.zero_point_value = float(self.scale), int(self.zero_point)

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
        super()._load_from_state_dict(state_dict, prefix, *args)
        self._mirror()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.exporting:
            out: torch.Tensor = torch.ops.horizon.quantize_dequantize(
                x, self.scale_value, self.zero_point_value
            )
            return out
        if self.is_frozen:
            return torch.fake_quantize_per_tensor_affine(
                x, self.scale_value, self.zero_point_value, ACTIVATION_QMIN, ACTIVATION_QMAX
            )
        if self.observing:
            with torch.no_grad():
                count = int(self.observations) + 1
                self.running_min += (x.min().float() - self.running_min) / count
                self.running_max += (x.max().float() - self.running_max) / count
                self.observations += 1
        return x

    def freeze(self) -> None:
        """Fix the range from the observations (the range always includes zero).

        Raises:
            ModelError: when nothing was observed.
        """
        if self.is_frozen:
            return
        if int(self.observations) == 0:
            raise ModelError(
                "a QAT activation quantiser saw no data: calibrate (horizon train --qat runs "
                "--qat-calibration-steps batches) before freezing"
            )
        low = min(float(self.running_min), 0.0)
        high = max(float(self.running_max), 0.0)
        scale = max((high - low) / (ACTIVATION_QMAX - ACTIVATION_QMIN), _MIN_SCALE)
        zero_point = min(max(round(-low / scale), ACTIVATION_QMIN), ACTIVATION_QMAX)
        self.scale.fill_(scale)
        self.zero_point.fill_(zero_point)
        self.frozen.fill_(True)
        self._mirror()

    def extra_repr(self) -> str:
        if self.is_frozen:
            return f"scale={float(self.scale):.6g}, zero_point={int(self.zero_point)}"
        return f"calibrating ({int(self.observations)} batches seen)"


def weight_scale(weight: torch.Tensor) -> torch.Tensor:
    """The per-output-channel symmetric int8 scale of a conv weight (C_out, C_in/g, k, k)."""
    return (weight.detach().abs().amax(dim=(1, 2, 3)) / WEIGHT_QMAX).clamp_min(_MIN_SCALE).float()


class QuantConv2d(nn.Module):
    """Conv (BatchNorm folded in, with bias) -> activation -> uint8 fake quantisation.

    Args:
        cin, cout, kernel, stride, groups: as for ``nn.Conv2d``.
        activation: ``"relu6"``, ``"relu"`` or ``"none"``.
        same: TensorFlow "SAME" padding (EfficientNet's :class:`~horizon.models.efficientnet.SameConv2d`);
            otherwise symmetric ``kernel // 2``.

    Its input must already be quantised (the previous layer's output quantiser); it quantises its
    own output. Under :func:`export_mode` it holds its weight as int8 with per-channel scales
    (non-persistent buffers), so the exported graph holds them as constants.
    """

    weight_zero_point: torch.Tensor

    def __init__(
        self,
        cin: int,
        cout: int,
        kernel: int,
        stride: int = 1,
        groups: int = 1,
        activation: str = "relu6",
        same: bool = True,
    ) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ModelError(f"unknown activation {activation!r}; choose one of {ACTIVATIONS}")
        self.kernel, self.stride, self.groups = kernel, stride, groups
        self.activation, self.same = activation, same
        self.weight = nn.Parameter(torch.empty(cout, cin // groups, kernel, kernel))
        self.bias = nn.Parameter(torch.zeros(cout))
        nn.init.kaiming_normal_(self.weight, mode="fan_in", nonlinearity="relu")
        self.output_quant = ActivationQuantizer()
        self.register_buffer(
            "weight_zero_point", torch.zeros(cout, dtype=torch.int32), persistent=False
        )
        self.exporting = False
        self.weight_int8: torch.Tensor | None = None
        self.export_scale: torch.Tensor | None = None

    @classmethod
    def from_float(
        cls, conv: nn.Conv2d, bn: nn.BatchNorm2d | None, activation: str, same: bool
    ) -> QuantConv2d:
        """The fused conv of ``conv`` followed by ``bn`` (eval-mode statistics) and ``activation``."""
        k, s = int(conv.kernel_size[0]), int(conv.stride[0])
        module = cls(conv.in_channels, conv.out_channels, k, s, conv.groups, activation, same)
        with torch.no_grad():
            weight = conv.weight.detach().clone()
            bias = (
                conv.bias.detach().clone()
                if conv.bias is not None
                else torch.zeros(conv.out_channels)
            )
            if bn is not None:
                assert bn.running_var is not None and bn.running_mean is not None
                gamma = bn.weight.detach() if bn.weight is not None else torch.ones_like(bias)
                beta = bn.bias.detach() if bn.bias is not None else torch.zeros_like(bias)
                factor = gamma / torch.sqrt(bn.running_var + bn.eps)
                weight = weight * factor.view(-1, 1, 1, 1)
                bias = beta + (bias - bn.running_mean) * factor
            module.weight.copy_(weight)
            module.bias.copy_(bias)
        return module

    def _pad(self, x: torch.Tensor) -> tuple[torch.Tensor, int]:
        k, s = self.kernel, self.stride
        if not self.same or s == 1:
            return x, k // 2
        height, width = x.shape[-2], x.shape[-1]
        if isinstance(height, int) and isinstance(width, int):
            ph = max((math.ceil(height / s) - 1) * s + k - height, 0)
            pw = max((math.ceil(width / s) - 1) * s + k - width, 0)
        else:  # symbolic sizes: multiples of the stride, as in SameConv2d
            ph = pw = max(k - s, 0)
        return F.pad(x, (pw // 2, pw - pw // 2, ph // 2, ph - ph // 2)), 0

    def quantized_weight(self) -> torch.Tensor:
        """The weight as int8 rounds it (dequantised), with a straight-through gradient."""
        if self.exporting:
            assert self.weight_int8 is not None and self.export_scale is not None
            out: torch.Tensor = torch.ops.horizon.dequantize_weight(
                self.weight_int8, self.export_scale
            )
            return out
        return torch.fake_quantize_per_channel_affine(
            self.weight,
            weight_scale(self.weight),
            self.weight_zero_point,
            0,
            -WEIGHT_QMAX - 1,
            WEIGHT_QMAX,
        )

    def int8_weight(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(weight as int8, per-channel scales)``: what the int8 engine multiplies."""
        scale = weight_scale(self.weight)
        view = scale.view(-1, 1, 1, 1)
        q = torch.clamp(torch.round(self.weight.detach() / view), -WEIGHT_QMAX, WEIGHT_QMAX)
        return q.to(torch.int8).contiguous(), scale

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x, padding = self._pad(x)
        y = F.conv2d(x, self.quantized_weight(), self.bias, self.stride, padding, 1, self.groups)
        if self.activation == "relu6":
            y = F.relu6(y)
        elif self.activation == "relu":
            y = F.relu(y)
        out: torch.Tensor = self.output_quant(y)
        return out


class QuantMBConvBlock(nn.Module):
    """:class:`~horizon.models.efficientnet.MBConvBlock` with fused, fake-quantised convs (the same
    names, the ``_bnN`` folded away) and a quantised residual sum."""

    def __init__(self, block: efficientnet.MBConvBlock) -> None:
        super().__init__()
        self.has_expand = block.has_expand
        if self.has_expand:
            self._expand_conv = QuantConv2d.from_float(
                block._expand_conv, block._bn0, "relu6", same=True
            )
        self._depthwise_conv = QuantConv2d.from_float(
            block._depthwise_conv, block._bn1, "relu6", same=True
        )
        self._project_conv = QuantConv2d.from_float(
            block._project_conv, block._bn2, "none", same=True
        )
        self.has_skip = block.has_skip
        if self.has_skip:
            self.add_quant = ActivationQuantizer()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self._expand_conv(x) if self.has_expand else x
        out: torch.Tensor = self._project_conv(self._depthwise_conv(y))
        if self.has_skip:
            out = self.add_quant(out + x)
        return out


# (x - 127) / 128 of integers 0..255 is exactly (q - 127) / 128: uint8 at scale 1/128, zero 127.
INPUT_QUANT = (1.0 / efficientnet.PIXEL_SCALE, int(efficientnet.PIXEL_MEAN))


class QuantEfficientNetLite(nn.Module):
    """An EfficientNet-Lite feature trunk (no head) with fused, fake-quantised convs.

    ``forward`` takes the normalised input (:func:`horizon.models.efficientnet.normalize`) and
    returns the stride-32 features, (B, 320, ceil(H/32), ceil(W/32)), quantised.
    """

    def __init__(self, backbone: efficientnet.EfficientNetLite) -> None:
        super().__init__()
        if backbone.include_head:
            raise ModelError("QAT covers the feature trunk only: build the backbone without head")
        self.input_quant = ActivationQuantizer(fixed=INPUT_QUANT)
        self._conv_stem = QuantConv2d.from_float(
            backbone._conv_stem, backbone._bn0, "relu6", same=True
        )
        blocks = []
        for block in backbone._blocks:
            assert isinstance(block, efficientnet.MBConvBlock)
            blocks.append(QuantMBConvBlock(block))
        self._blocks = nn.ModuleList(blocks)
        self.out_channels = backbone.out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self._conv_stem(self.input_quant(x))
        for block in self._blocks:
            x = block(x)
        return x


def quantize_reduction(reduce: nn.Module) -> QuantConv2d:
    """The 1x1 reduction (``Conv2d -> BatchNorm2d -> ReLU``) as one fused, fake-quantised conv.

    Raises:
        ModelError: when ``reduce`` is not that sequence.
    """
    if not (
        isinstance(reduce, nn.Sequential)
        and len(reduce) == 3
        and isinstance(reduce[0], nn.Conv2d)
        and isinstance(reduce[1], nn.BatchNorm2d)
        and isinstance(reduce[2], nn.ReLU)
    ):
        raise ModelError(f"QAT expects the reduction Conv2d -> BatchNorm2d -> ReLU, got {reduce}")
    return QuantConv2d.from_float(reduce[0], reduce[1], "relu", same=False)


def activation_quantizers(model: nn.Module) -> list[ActivationQuantizer]:
    """Every activation quantiser in ``model``, in module order."""
    return [m for m in model.modules() if isinstance(m, ActivationQuantizer)]


def quantized_convs(model: nn.Module) -> list[QuantConv2d]:
    """Every fake-quantised conv in ``model``, in module (and execution) order."""
    return [m for m in model.modules() if isinstance(m, QuantConv2d)]


def is_calibrated(model: nn.Module) -> bool:
    """Whether every activation quantiser of ``model`` is frozen (``False`` when it has none)."""
    quantizers = activation_quantizers(model)
    return bool(quantizers) and all(q.is_frozen for q in quantizers)


@contextmanager
def observing(model: nn.Module) -> Iterator[None]:
    """Within the block, the unfrozen quantisers of ``model`` record the ranges they see."""
    quantizers = activation_quantizers(model)
    for quantizer in quantizers:
        quantizer.observing = True
    try:
        yield
    finally:
        for quantizer in quantizers:
            quantizer.observing = False


def freeze(model: nn.Module) -> int:
    """Freeze every activation quantiser of ``model`` at its observed range; returns how many.

    Raises:
        ModelError: when one saw no data.
    """
    quantizers = activation_quantizers(model)
    for quantizer in quantizers:
        quantizer.freeze()
    return len(quantizers)


@contextmanager
def export_mode(model: nn.Module) -> Iterator[None]:
    """Within the block, ``model``'s quantised trunk computes with the export operators: every
    conv with its weight as int8 constants (taken on entry) and every activation quantiser as
    ``horizon::quantize_dequantize``. The numbers are those of the fake-quantised model.

    Raises:
        ModelError: when an activation quantiser is not calibrated (frozen).
    """
    quantizers = activation_quantizers(model)
    convs = quantized_convs(model)
    loose = [name for name, m in model.named_modules() if isinstance(m, ActivationQuantizer)]
    loose = [name for name, q in zip(loose, quantizers, strict=True) if not q.is_frozen]
    if loose:
        raise ModelError(
            f"the QAT trunk is not calibrated ({len(loose)} activation ranges not frozen, e.g. "
            f"{loose[0]}): train with --qat (it calibrates before the first step) and export that "
            "checkpoint"
        )
    for conv in convs:
        conv.weight_int8, conv.export_scale = conv.int8_weight()
        conv.exporting = True
    for quantizer in quantizers:
        quantizer.exporting = True
    try:
        yield
    finally:
        for conv in convs:
            conv.exporting = False
            conv.weight_int8 = conv.export_scale = None
        for quantizer in quantizers:
            quantizer.exporting = False
