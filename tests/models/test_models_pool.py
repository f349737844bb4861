"""Moment pooling (``pool="moment"``): the head reads the mean of the last map and its mean weighted
by the column position, so a mirror image negates the second half; the rest of the network and
the configs of mean-pooled models are unchanged."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from horizon.models import ModelConfig, ModelError, create_model, moment_pooled
from horizon.models.networks import HorizonNet

SMALL = {"input_width": 128, "input_height": 64, "init": "random"}


@functools.cache
def _moment_single() -> HorizonNet:
    return _model(pool="moment")


def _model(name: str = "single_effnet", **extra: object) -> HorizonNet:
    torch.manual_seed(0)
    return create_model(name, **{**SMALL, **extra}).eval()


@settings(max_examples=40, deadline=None)
@given(
    channels=st.integers(1, 5),
    height=st.integers(1, 4),
    width=st.integers(1, 9),
    seed=st.integers(0, 2**16),
)
def test_moment_of_a_mirror_image_is_negated_and_the_mean_kept(
    channels: int, height: int, width: int, seed: int
) -> None:
    model = _moment_single()
    gen = torch.Generator().manual_seed(seed)
    features = torch.randn(2, channels, height, width, generator=gen)
    pooled, mirrored = model.pool(features), model.pool(torch.flip(features, dims=[-1]))
    assert pooled.shape == (2, 2 * channels)
    torch.testing.assert_close(mirrored[:, :channels], pooled[:, :channels])
    torch.testing.assert_close(mirrored[:, channels:], -pooled[:, channels:])
    torch.testing.assert_close(pooled[:, :channels], features.mean(dim=(2, 3)))


@pytest.mark.parametrize("width", [1, 2, 3, 10])
def test_moment_weights_are_the_column_centres(width: int) -> None:
    """A map that is 1 in column j alone pools to x_j = (2j + 1) / w - 1, over w columns and h rows;
    a map constant along the width has no moment."""
    model = _model(pool="moment")
    for j in range(width):
        features = torch.zeros(1, 1, 3, width)
        features[..., j] = 1.0
        moment = float(model.pool(features)[0, 1])
        assert moment == pytest.approx(((2 * j + 1) / width - 1) / width, abs=1e-6)
    assert float(model.pool(torch.ones(1, 1, 3, width))[0, 1]) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("name", ["single_effnet", "tchl_effnet", "tcn_effnet_1335"])
def test_moment_pooled_networks_run_and_double_the_head_input(name: str) -> None:
    mean_model, moment_model = _model(name), _model(name, pool="moment")
    first = moment_model.head[0]
    assert isinstance(first, torch.nn.Linear)
    assert first.in_features == 2 * mean_model.head[0].in_features  # type: ignore[union-attr]
    frames = torch.rand(2, 3, 3, 64, 128) * 255.0
    offset, slope, _ = moment_model(frames)
    assert offset.shape == slope.shape == (2, 3)
    assert torch.isfinite(offset).all() and torch.isfinite(slope).all()


def test_configs_round_trip_and_mean_pooled_configs_read_as_before() -> None:
    mean_cfg = _model().config
    assert "pool" not in mean_cfg.to_dict()
    moment_cfg = _model(pool="moment").config
    assert moment_cfg.to_dict()["pool"] == "moment"
    assert ModelConfig.from_dict(moment_cfg.to_dict()) == moment_cfg
    assert ModelConfig.from_dict(mean_cfg.to_dict()).pool == "mean"
    with pytest.raises(ModelError, match="unknown pool 'max'"):
        create_model("single_effnet", pool="max", init="random")


def test_moment_pooling_exports_with_a_dynamic_width(tmp_path: Path) -> None:
    """The column weights come from the map's own width, so an ONNX graph traced at one width
    (the exporter the project uses, ``dynamo=True``) pools every other width as torch does."""
    model = _model(pool="moment")

    class Pool(torch.nn.Module):
        def forward(self, features: torch.Tensor) -> torch.Tensor:
            return model.pool(features)

    traced = torch.randn(1, 3, 2, 4)
    width = torch.export.Dim("w", min=2, max=64)
    with torch.no_grad():
        program = torch.onnx.export(
            Pool().eval(),
            (traced,),
            dynamo=True,
            dynamic_shapes=({3: width},),
            external_data=False,
        )
    assert program is not None
    path = tmp_path / "pool.onnx"
    program.save(str(path))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for columns in (4, 7, 23):
        features = torch.randn(1, 3, 2, columns)
        (got,) = session.run(None, {session.get_inputs()[0].name: features.numpy()})
        np.testing.assert_allclose(got, model.pool(features).numpy(), atol=1e-6)


@pytest.mark.parametrize("name", ["single_effnet", "tchl_effnet"])
def test_a_mean_pooled_network_widens_to_moment_pooling_unchanged(name: str) -> None:
    model = _model(name)
    torch.nn.init.normal_(model.head[2].weight, std=1.0)  # type: ignore[arg-type]
    wider = moment_pooled(model)
    assert wider.config.pool == "moment" and model.config.pool == "mean"
    frames = torch.rand(2, 3, 3, 64, 128) * 255.0
    with torch.no_grad():
        before, after = model(frames), wider(frames)
    torch.testing.assert_close(after[0], before[0], rtol=0, atol=1e-6)
    torch.testing.assert_close(after[1], before[1], rtol=0, atol=1e-6)
    with pytest.raises(ModelError, match="already moment-pooled"):
        moment_pooled(wider)
