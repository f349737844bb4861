"""Recovering a checkpoint from an exported ONNX file: the same function, BatchNorms unfolded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from horizon.models import create_model, load_checkpoint
from model_export import recover
from model_export.onnx_export import export_step_onnx

SMALL = {"input_width": 96, "input_height": 64, "hidden": 8, "head_hidden": 16}


def _trained_looking(preset: str) -> torch.nn.Module:
    """A small network whose BatchNorms have non-trivial statistics, so folding matters."""
    torch.manual_seed(0)
    model = create_model(preset, init="random", reduce_channels=8, **SMALL)
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.5, 0.5)
            module.running_var.uniform_(0.5, 2.0)
            module.weight.data.uniform_(0.5, 1.5)
            module.bias.data.uniform_(-0.2, 0.2)
    return model.eval()


@pytest.mark.parametrize("preset", ["tchl_effnet", "single_effnet"])
def test_recovered_network_computes_what_the_file_computes(preset: str, tmp_path: Path) -> None:
    original = _trained_looking(preset)
    path = export_step_onnx(original, tmp_path / "m.onnx")
    model = recover.recover(path, {"reduce_channels": 8, **SMALL})
    assert recover.max_difference(model, path, steps=6) < 1e-4
    # and it matches the torch original too, state fed back over several steps
    frames = torch.rand(2, 5, 3, 64, 96) * 255
    with torch.inference_mode():
        want = original(frames)
        got = model(frames)
    np.testing.assert_allclose(got[0].numpy(), want[0].numpy(), atol=1e-4)
    np.testing.assert_allclose(got[1].numpy(), want[1].numpy(), atol=1e-4)
    # folded BatchNorms are the identity in eval mode: unit scale, zero mean, variance 1 - eps
    norm = model.backbone._bn0
    assert torch.all(norm.weight == 1) and torch.all(norm.running_mean == 0)


def test_a_checkpoint_of_the_recovered_weights_loads(tmp_path: Path) -> None:
    path = export_step_onnx(_trained_looking("single_effnet"), tmp_path / "m.onnx")
    out = tmp_path / "m.pt"
    # the preset's full size does not match this small file: a named error, nothing written
    assert recover.main([str(path), "--out", str(out)]) == 1
    assert not out.exists()
    model = recover.recover(path, {"reduce_channels": 8, **SMALL})
    from horizon.models import save_checkpoint

    save_checkpoint(out, model)
    loaded, _ = load_checkpoint(out)
    assert loaded.config.name == "single_effnet"


def test_a_file_without_horizon_metadata_is_refused(tmp_path: Path) -> None:
    import onnx

    path = export_step_onnx(_trained_looking("single_effnet"), tmp_path / "m.onnx")
    model = onnx.load(str(path))
    del model.metadata_props[:]
    onnx.save(model, str(tmp_path / "bare.onnx"))
    with pytest.raises(recover.RecoveryError, match="no 'horizon' metadata"):
        recover.recover(tmp_path / "bare.onnx")
