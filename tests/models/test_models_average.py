"""Weight averaging: the soup's weights are the (weighted) means, hand-checked on two checkpoints."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from horizon.models import ModelError, create_model, load_checkpoint, save_checkpoint
from horizon.models.average import average_checkpoints, main


def _saved(
    tmp_path: Path, name: str, seed: int, preset: str = "single_effnet", **extra: object
) -> Path:
    torch.manual_seed(seed)
    model = create_model(preset, input_width=64, input_height=64, init="random")
    with torch.no_grad():
        for p in model.parameters():
            p.uniform_(-1, 1)
    return save_checkpoint(tmp_path / name, model, **extra)


def test_weights_are_the_weighted_mean_and_integers_the_first(tmp_path: Path) -> None:
    a = _saved(tmp_path, "a.pt", 0, global_step=10, train_mean={"offset": 0.1})
    b = _saved(tmp_path, "b.pt", 1, global_step=30, train_mean={"offset": 0.2}, args={"lr": 1})
    sa, sb = (load_checkpoint(p)[0].state_dict() for p in (a, b))
    soup, record = average_checkpoints([a, b], [3.0, 1.0])
    for key, value in soup.state_dict().items():
        if value.is_floating_point():
            torch.testing.assert_close(value, 0.75 * sa[key] + 0.25 * sb[key])
        else:
            assert torch.equal(value, sa[key])
    assert any(not v.is_floating_point() for v in sa.values())  # the integer rule was exercised
    assert record == {"global_step": 30, "train_mean": {"offset": 0.2}, "args": {"lr": 1}}
    same, _ = average_checkpoints([a, a])
    for key, value in same.state_dict().items():
        torch.testing.assert_close(value, sa[key])


def test_cli_writes_a_checkpoint_that_loads(tmp_path: Path) -> None:
    a, b = _saved(tmp_path, "a.pt", 0, global_step=5), _saved(tmp_path, "b.pt", 1)
    assert main([str(a), str(b), "--out", str(tmp_path / "soup.pt")]) == 0
    model, extra = load_checkpoint(tmp_path / "soup.pt")
    assert extra["averaged_from"] == [str(a), str(b)]
    assert extra["averaged_weights"] == [1.0, 1.0]
    assert extra["global_step"] == 5
    assert model.config == load_checkpoint(a)[0].config


def test_mismatches_are_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _saved(tmp_path, "a.pt", 0)
    other = _saved(tmp_path, "o.pt", 0, preset="tchl_effnet")
    with pytest.raises(ModelError, match="another configuration"):
        average_checkpoints([a, other])
    with pytest.raises(ModelError, match="2 checkpoints but 1 weights"):
        average_checkpoints([a, a], [1.0])
    with pytest.raises(ModelError, match="positive sum"):
        average_checkpoints([a, a], [0.0, 0.0])
    with pytest.raises(ModelError, match="at least one"):
        average_checkpoints([])
    assert main([str(a), str(other), "--out", str(tmp_path / "x.pt")]) == 2
    assert "another configuration" in capsys.readouterr().err
