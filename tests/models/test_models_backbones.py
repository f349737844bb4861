"""Backbones: torchvision-compatible ResNet18 names, the EfficientNet-Lite0 and -Lite1 wheels'
weights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from horizon.models import ModelError, create_model, efficientnet, resnet

# torchvision's resnet18, written out by hand: (conv name, out, in, kernel) and the BN after it.
_TV_CONVS = [
    ("conv1", "bn1", 64, 3, 7),
    ("layer1.0.conv1", "layer1.0.bn1", 64, 64, 3),
    ("layer1.0.conv2", "layer1.0.bn2", 64, 64, 3),
    ("layer1.1.conv1", "layer1.1.bn1", 64, 64, 3),
    ("layer1.1.conv2", "layer1.1.bn2", 64, 64, 3),
    ("layer2.0.conv1", "layer2.0.bn1", 128, 64, 3),
    ("layer2.0.conv2", "layer2.0.bn2", 128, 128, 3),
    ("layer2.0.downsample.0", "layer2.0.downsample.1", 128, 64, 1),
    ("layer2.1.conv1", "layer2.1.bn1", 128, 128, 3),
    ("layer2.1.conv2", "layer2.1.bn2", 128, 128, 3),
    ("layer3.0.conv1", "layer3.0.bn1", 256, 128, 3),
    ("layer3.0.conv2", "layer3.0.bn2", 256, 256, 3),
    ("layer3.0.downsample.0", "layer3.0.downsample.1", 256, 128, 1),
    ("layer3.1.conv1", "layer3.1.bn1", 256, 256, 3),
    ("layer3.1.conv2", "layer3.1.bn2", 256, 256, 3),
    ("layer4.0.conv1", "layer4.0.bn1", 512, 256, 3),
    ("layer4.0.conv2", "layer4.0.bn2", 512, 512, 3),
    ("layer4.0.downsample.0", "layer4.0.downsample.1", 512, 256, 1),
    ("layer4.1.conv1", "layer4.1.bn1", 512, 512, 3),
    ("layer4.1.conv2", "layer4.1.bn2", 512, 512, 3),
]
TORCHVISION_PARAMS = 11_689_512
EFFNET_PARAMS = 4_652_008
EFFNET_LITE1_PARAMS = 5_416_680
# ImageNet classes that are road vehicles or their parts.
VEHICLE_CLASSES = {
    407, 436, 468, 511, 555, 569, 609, 627, 654, 656, 661, 675, 705, 717, 734, 751, 779, 817,
    864, 867, 874, 479, 581,
}  # fmt: skip


def torchvision_resnet18_shapes() -> dict[str, tuple[int, ...]]:
    shapes: dict[str, tuple[int, ...]] = {}
    for conv, bn, cout, cin, k in _TV_CONVS:
        shapes[f"{conv}.weight"] = (cout, cin, k, k)
        for suffix in ("weight", "bias", "running_mean", "running_var"):
            shapes[f"{bn}.{suffix}"] = (cout,)
        shapes[f"{bn}.num_batches_tracked"] = ()
    shapes["fc.weight"] = (1000, 512)
    shapes["fc.bias"] = (1000,)
    return shapes


def fake_torchvision_file(tmp_path: Path) -> tuple[Path, dict[str, torch.Tensor]]:
    """A file shaped like torchvision's resnet18-*.pth, with random values."""
    gen = torch.Generator().manual_seed(1)
    state = {
        k: (torch.randn(shape, generator=gen) if shape else torch.tensor(7))
        for k, shape in torchvision_resnet18_shapes().items()
    }
    path = tmp_path / "resnet18-fake.pth"
    torch.save(state, path)
    return path, state


def test_resnet18_has_torchvision_keys_and_shapes() -> None:
    expected = torchvision_resnet18_shapes()
    assert len(expected) == 122
    model = resnet.ResNet18(include_top=True)
    own = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert own == expected
    assert sum(p.numel() for p in model.parameters()) == TORCHVISION_PARAMS


def test_resnet18_loads_torchvision_state_strictly(tmp_path: Path) -> None:
    _, state = fake_torchvision_file(tmp_path)
    model = resnet.ResNet18(include_top=True)
    loaded = resnet.load_torchvision_state(model, state)
    assert len(loaded) == 122
    for k, v in model.state_dict().items():
        assert torch.equal(v, state[k]), k


def test_imagenet_init_keeps_first_nine_convs_and_reinitialises_the_rest(tmp_path: Path) -> None:
    path, state = fake_torchvision_file(tmp_path)
    model = create_model("tchl_resnet18", init=f"imagenet:{path}", hidden=8)
    backbone = model.backbone.state_dict()
    kept = [k for k in backbone if k.startswith(resnet.PAPER_PRETRAINED_PREFIXES)]
    convs = {k for k in kept if k.endswith(".weight") and backbone[k].dim() == 4}
    assert len(convs) == 10  # the nine convs of the main path + layer2's 1x1 shortcut
    for k in kept:
        assert torch.equal(backbone[k], state[k]), k
    for k in ("layer3.0.conv1.weight", "layer4.1.conv2.weight"):
        assert not torch.allclose(backbone[k], state[k])
    assert torch.equal(backbone["layer4.1.bn2.weight"], torch.ones(512))


def test_resnet_imagenet_init_errors_are_actionable(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="imagenet:"):
        create_model("single_resnet18", init="imagenet")
    with pytest.raises(ModelError, match="not found"):
        create_model("single_resnet18", init=f"imagenet:{tmp_path / 'missing.pth'}")
    bad = tmp_path / "bad.pth"
    torch.save({"conv1.weight": torch.zeros(1)}, bad)
    with pytest.raises(ModelError, match="torchvision resnet18"):
        create_model("single_resnet18", init=f"imagenet:{bad}")


@pytest.mark.parametrize(
    ("variant", "keys", "params"),
    [("effnet_lite0", 296, EFFNET_PARAMS), ("effnet_lite1", 386, EFFNET_LITE1_PARAMS)],
)
def test_efficientnet_loads_all_wheel_keys_strictly(variant: str, keys: int, params: int) -> None:
    path = efficientnet.imagenet_weights_path(variant)
    state = torch.load(path, map_location="cpu", weights_only=True)
    model = efficientnet.EfficientNetLite(variant, include_head=True)
    assert set(model.state_dict()) == set(state)
    assert len(state) == keys
    efficientnet.load_imagenet(model)
    assert sum(p.numel() for p in model.parameters()) == params
    for k, v in model.state_dict().items():
        assert torch.equal(v, state[k]), k


def test_lite1_trunk_is_lite0_deeper_at_the_same_stride() -> None:
    lite0 = create_model("single_effnet", input_width=128, input_height=64, init="random")
    lite1 = create_model(
        "single_effnet", input_width=128, input_height=64, init="random", backbone="effnet_lite1"
    )
    assert len(lite0.backbone._blocks) == 16
    assert len(lite1.backbone._blocks) == 21
    x = torch.rand(1, 3, 64, 128) * 255
    with torch.no_grad():
        assert (
            lite0.backbone.features(x).shape == lite1.backbone.features(x).shape == (1, 320, 2, 4)
        )
    # a lite0 file does not load into a lite1 trunk (the error names the variant)
    with pytest.raises(ModelError, match="effnet_lite1"):
        efficientnet.load_imagenet(lite1.backbone, efficientnet.imagenet_weights_path())


def test_unknown_efficientnet_variant_is_refused() -> None:
    with pytest.raises(ModelError, match="effnet_lite7"):
        efficientnet.EfficientNetLite("effnet_lite7")
    with pytest.raises(ModelError, match="unknown backbone"):
        create_model("single_effnet", backbone="effnet_lite7")


@pytest.mark.parametrize("variant", ["effnet_lite0", "effnet_lite1"])
def test_effnet_preset_trunk_comes_from_the_wheel(variant: str) -> None:
    path = efficientnet.imagenet_weights_path(variant)
    state = torch.load(path, map_location="cpu", weights_only=True)
    model = create_model(
        "tchl_effnet", input_width=128, input_height=64, hidden=8, backbone=variant
    )
    trunk = model.backbone.state_dict()
    assert len(trunk) == len(state) - 8  # all but _conv_head.weight, the five _bn1 entries and _fc
    for k, v in trunk.items():
        assert torch.equal(v, state[k]), k


def _kitti_frames(root: Path) -> list[np.ndarray]:
    cv2 = pytest.importorskip("cv2")
    frames = []
    for drive in ("0005", "0009"):
        folder = root / "2011_09_26" / f"2011_09_26_drive_{drive}_sync" / "image_02" / "data"
        for index in (0, 25, 49):
            image = cv2.imread(str(folder / f"{index:010d}.png"), cv2.IMREAD_COLOR)
            if image is None:
                pytest.skip(f"cannot read KITTI frame {folder}/{index:010d}.png")
            frames.append(cv2.resize(image[:, :, ::-1], (448, 224), interpolation=cv2.INTER_AREA))
    return frames


def test_efficientnet_imagenet_top5_sees_vehicles_on_kitti(kitti_raw: Path) -> None:
    """Weights, SAME padding and (x - 127) / 128 are right: KITTI street scenes look like vehicles."""
    model = efficientnet.EfficientNetLite(include_head=True)
    efficientnet.load_imagenet(model)
    model.eval()
    frames = _kitti_frames(kitti_raw)
    batch = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float()
    with torch.no_grad():
        top5 = model(efficientnet.normalize(batch)).topk(5, dim=1).indices.tolist()
    hits = [bool(VEHICLE_CLASSES & set(classes)) for classes in top5]
    assert all(hits), f"top-5 classes per frame: {top5}"
