"""docs/results/folds/probe.py: held-out R^2 by hand, a ridge probe that finds a linear target
and not an independent one, column bands that keep left from right, and a probe of a real
(untrained) network end to end on a tiny data set."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import torch
from tiny_data import write_tiny_dataset

from horizon.models import create_model, save_checkpoint


@pytest.fixture(scope="module")
def probe(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/folds/probe.py")


def test_r2_by_hand(probe: ModuleType) -> None:
    truth = np.array([[1.0], [2.0], [3.0], [6.0]])  # mean 3, total sum of squares 14
    assert probe.r2(truth, truth)[0] == 1.0
    assert probe.r2(np.full_like(truth, 3.0), truth)[0] == 0.0
    # residuals 1, 0, 0, 1 -> 1 - 2/14
    assert probe.r2(truth + np.array([[1.0], [0.0], [0.0], [-1.0]]), truth)[0] == pytest.approx(
        1 - 2 / 14
    )


@pytest.mark.parametrize("alpha", [1.0, 0.0])
def test_ridge_finds_a_linear_target_and_not_an_independent_one(
    probe: ModuleType, alpha: float
) -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 8))
    y = np.stack([x @ rng.normal(size=8) + 0.05 * rng.normal(size=400),
                  rng.normal(size=400)], axis=1)  # fmt: skip
    score = probe.ridge_r2(x[:300], y[:300], x[300:], y[300:], alpha)
    assert score[0] > 0.99
    assert score[1] < 0.05


def test_column_bands_keep_left_from_right(probe: ModuleType) -> None:
    features = torch.zeros(1, 2, 3, 4)
    features[0, 0, :, :2] = 1.0  # channel 0 lives in the left half
    features[0, 1, :, 2:] = 1.0  # channel 1 in the right half
    assert probe.columns(features, 2).tolist() == [[1.0, 0.0, 0.0, 1.0]]
    assert features.mean(dim=(2, 3)).tolist() == [[0.5, 0.5]]  # the mean cannot tell them apart


def test_probe_of_an_untrained_network_end_to_end(
    probe: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    train = write_tiny_dataset(tmp_path / "train", sequences=2, frames=12, seed=0)
    val = write_tiny_dataset(tmp_path / "val", sequences=1, frames=8, seed=1)
    moment = create_model("single_effnet", input_width=128, input_height=64, pool="moment")
    checkpoint = save_checkpoint(tmp_path / "moment.pt", moment)
    status = probe.main(
        ["imagenet:single_effnet:128x64", str(checkpoint), "--data", f"rotate:{train}",
         "--val", str(val), "--frames", "12"]
    )  # fmt: skip
    printed = capsys.readouterr().out
    assert status == 0
    for name in ("imagenet:", str(checkpoint)):
        rows = [line for line in printed.splitlines() if line.startswith(name)]
        assert [row.split(" | ")[1] for row in rows] == [*probe.LAYERS, "own output"]
        for row in rows:
            assert all(np.isfinite(float(v.split()[0])) for v in row.split(" | ")[2:])
