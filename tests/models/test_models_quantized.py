"""The quantisation-aware trunk: folding, calibration, fake int8 close to float, checkpoints, errors."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch

from horizon.models import ModelError, create_model, load_checkpoint, quantized, save_checkpoint
from horizon.models.efficientnet import SameConv2d

TINY = {"init": "random", "input_width": 64, "input_height": 32, "hidden": 8, "head_hidden": 16}


def _frames(seed: int = 0) -> torch.Tensor:
    """(2, 3, 3, 32, 64) smooth frames in [0, 255] (random noise would be a poor calibration)."""
    generator = torch.Generator().manual_seed(seed)
    coarse = torch.rand(2, 3, 3, 4, 8, generator=generator) * 255
    return torch.nn.functional.interpolate(
        coarse.reshape(6, 3, 4, 8), size=(32, 64), mode="bilinear"
    ).reshape(2, 3, 3, 32, 64)


def _float_model() -> torch.nn.Module:
    torch.manual_seed(0)
    model = create_model("naive_effnet", **TINY).eval()
    with torch.no_grad():  # BatchNorm statistics that make folding do something
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.uniform_(-0.2, 0.2)
                module.running_var.uniform_(0.5, 2.0)
                module.weight.uniform_(0.5, 1.5)
                module.bias.uniform_(-0.2, 0.2)
    return model


def _calibrated(model: torch.nn.Module) -> torch.nn.Module:
    qat = copy.deepcopy(model)
    qat.quantize_trunk()
    with quantized.observing(qat), torch.no_grad():
        qat(_frames(1))
    quantized.freeze(qat)
    return qat


def _features(model: torch.nn.Module, frames: torch.Tensor) -> torch.Tensor:
    x = model.normalize(frames.reshape(-1, *frames.shape[2:]))
    out: torch.Tensor = model.reduce(model.backbone(x))
    return out


def test_folding_keeps_the_convolution_and_its_batchnorm() -> None:
    torch.manual_seed(0)
    conv = SameConv2d(8, 16, 3, stride=2)
    bn = torch.nn.BatchNorm2d(16, eps=1e-3).eval()
    with torch.no_grad():
        bn.running_mean.uniform_(-1, 1)
        bn.running_var.uniform_(0.5, 2)
        bn.weight.uniform_(0.5, 1.5)
        bn.bias.uniform_(-1, 1)
    fused = quantized.QuantConv2d.from_float(conv, bn, "relu6", same=True)
    x = torch.rand(2, 8, 12, 10)
    with torch.no_grad():
        expected = torch.nn.functional.relu6(bn(conv(x)))
        got = fused(x)  # output quantiser uncalibrated: the identity; weights in int8
    assert got.shape == expected.shape
    assert (got - expected).abs().max() < 0.05 * expected.abs().max()


def test_the_fake_int8_network_stays_close_to_the_float_one() -> None:
    model = _float_model()
    qat = _calibrated(model)
    frames = _frames(2)
    with torch.no_grad():
        reference, quantised = _features(model, frames), _features(qat, frames)
        uncalibrated = copy.deepcopy(model)
        uncalibrated.quantize_trunk()  # quantisers are the identity: only the weights round
        weights_only = _features(uncalibrated, frames)
    assert qat.config.qat and quantized.is_calibrated(qat)
    relative = float((quantised - reference).norm() / reference.norm())
    assert relative < 0.2  # measured 0.10 on this random network; 0.057 on the served weights
    assert float((weights_only - reference).norm() / reference.norm()) < relative


def test_calibrated_ranges_suit_the_int8_engine() -> None:
    qat = _calibrated(_float_model())
    backbone = qat.backbone
    assert isinstance(backbone, quantized.QuantEfficientNetLite)
    assert (backbone.input_quant.scale_value, backbone.input_quant.zero_point_value) == (
        1 / 128,
        127,
    )
    convs = quantized.quantized_convs(qat)
    assert len(convs) == 49  # stem, 16 blocks (the first without expansion), the reduction
    for conv in convs:
        quantizer = conv.output_quant
        if conv.activation != "none":  # ReLU/ReLU6 outputs: zero point 0, range within [0, 6]
            assert quantizer.zero_point_value == 0
        if conv.activation == "relu6":
            assert quantizer.scale_value * 255 <= 6 + 1e-6
        q, scale = conv.int8_weight()
        assert q.dtype == torch.int8 and int(q.abs().max()) <= quantized.WEIGHT_QMAX
        assert scale.shape == (conv.weight.shape[0],)


def test_straight_through_gradients_reach_every_trunk_weight() -> None:
    qat = _calibrated(_float_model()).train()
    offset, slope, _ = qat(_frames(3))
    (offset.square().mean() + slope.square().mean()).backward()
    for conv in quantized.quantized_convs(qat):
        assert conv.weight.grad is not None and conv.weight.grad.abs().sum() > 0


def test_a_qat_checkpoint_round_trips_with_its_calibration(tmp_path: Path) -> None:
    qat = _calibrated(_float_model())
    path = save_checkpoint(tmp_path / "qat.pt", qat, epoch=1)
    loaded, extra = load_checkpoint(path)
    assert loaded.config.qat and extra["epoch"] == 1 and quantized.is_calibrated(loaded)
    frames = _frames(4)
    with torch.no_grad():
        for a, b in zip(qat(frames)[:2], loaded(frames)[:2], strict=True):
            assert torch.equal(a, b)
    assert "qat" not in create_model("naive_effnet", **TINY).config.to_dict()


def test_unsupported_combinations_say_what_is_supported() -> None:
    with pytest.raises(ModelError, match="EfficientNet-Lite trunk"):
        create_model("tchl_resnet18", init="random", qat=True)
    with pytest.raises(ModelError, match="reduce_channels=0"):
        create_model("naive_effnet", **TINY, reduce_channels=0, qat=True)
    lite1 = create_model("naive_effnet", **TINY, backbone="effnet_lite1", qat=True)
    assert len(quantized.quantized_convs(lite1)) == 64  # stem, 21 blocks, the reduction
    qat = create_model("naive_effnet", **TINY, qat=True)
    with pytest.raises(ModelError, match="already"):
        qat.quantize_trunk()
    with pytest.raises(ModelError, match="saw no data"):
        quantized.freeze(qat)
    with pytest.raises(ModelError, match="not calibrated"), quantized.export_mode(qat):
        pass
