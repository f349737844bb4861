"""Losses: Huber, the maximum horizon error (== horizon.geometry), the adaptive schedule."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from horizon import geometry
from horizon.losses import (
    AdaptiveLoss,
    LossError,
    error_change,
    huber_loss,
    max_horizon_error,
)


def test_huber_is_delta_one_on_both_outputs() -> None:
    o, s = torch.tensor([0.5, 3.0]), torch.tensor([0.0, -2.0])
    zero = torch.zeros(2)
    # Huber(0.5) = 0.125, Huber(3) = 2.5; Huber(0) = 0, Huber(2) = 1.5
    assert float(huber_loss(o, s, zero, zero)) == pytest.approx((0.125 + 2.5) / 2 + 1.5 / 2)
    assert float(huber_loss(o, s, zero, zero)) == pytest.approx(
        float(F.huber_loss(o, zero) + F.huber_loss(s, zero))
    )


@pytest.mark.parametrize(("width", "height"), [(625, 190), (448, 224), (640, 480)])
def test_max_horizon_error_equals_geometry(width: int, height: int) -> None:
    rng = np.random.default_rng(0)
    n = 200
    est = rng.uniform(-0.6, 0.6, (n, 2)) * [1.0, 1.2]
    true = rng.uniform(-0.6, 0.6, (n, 2)) * [1.0, 1.2]
    ours = max_horizon_error(
        torch.tensor(est[:, 0]),
        torch.tensor(est[:, 1]),
        torch.tensor(true[:, 0]),
        torch.tensor(true[:, 1]),
        aspect=width / height,
    ).numpy()
    for i in range(n):
        expected = geometry.max_horizon_error(
            geometry.Horizon.from_normalized(est[i, 0], est[i, 1], width, height),
            geometry.Horizon.from_normalized(true[i, 0], true[i, 1], width, height),
        )
        assert ours[i] == pytest.approx(expected, abs=1e-9)


def test_max_horizon_error_has_finite_gradients_at_the_edges() -> None:
    slope = torch.tensor([math.pi / 2, -math.pi / 2 + 1e-7, 0.3, 0.0], requires_grad=True)
    offset = torch.tensor([0.1, 0.0, 0.2, 0.0], requires_grad=True)
    target = torch.tensor([0.0, 0.0, 0.2, 0.0])
    err = max_horizon_error(offset, slope, target, torch.tensor([0.0, 0.0, 0.3, 0.0]), 625 / 190)
    assert torch.isfinite(err).all()
    assert float(err[3].detach()) == 0.0
    err.sum().backward()  # type: ignore[no-untyped-call]
    assert offset.grad is not None and slope.grad is not None
    assert torch.isfinite(offset.grad).all() and torch.isfinite(slope.grad).all()


def test_adaptive_schedule() -> None:
    loss = AdaptiveLoss(total_epochs=10)
    assert loss.weight(0) == 1.0
    assert loss.weight(10) == pytest.approx(0.0, abs=1e-12)
    assert loss.weight(5) == pytest.approx(0.5)
    assert loss.weight(2.5) == pytest.approx(0.5 + 0.5 * math.cos(math.pi / 4))
    assert loss.weight(-1) == 1.0 and loss.weight(20) == pytest.approx(0.0, abs=1e-12)
    weights = [loss.weight(t) for t in np.linspace(0, 10, 21)]
    assert all(a >= b for a, b in itertools.pairwise(weights))
    assert AdaptiveLoss(10, mode="huber").weight(10) == 1.0


def test_adaptive_loss_blends_huber_into_max_error() -> None:
    o, s = torch.tensor([0.1, -0.2]), torch.tensor([0.05, 0.1])
    to, ts = torch.tensor([0.0, 0.0]), torch.tensor([0.0, 0.2])
    aspect = 448 / 224
    loss = AdaptiveLoss(4, aspect=aspect)
    h = float(huber_loss(o, s, to, ts))
    e = float(max_horizon_error(o, s, to, ts, aspect).mean())
    assert float(loss(o, s, to, ts, epoch=0)) == pytest.approx(h)
    assert float(loss(o, s, to, ts, epoch=4)) == pytest.approx(e)
    assert float(loss(o, s, to, ts, epoch=2)) == pytest.approx(0.5 * h + 0.5 * e)
    assert float(AdaptiveLoss(4, mode="huber")(o, s, to, ts, epoch=4)) == pytest.approx(h)


def test_invalid_settings() -> None:
    with pytest.raises(LossError):
        AdaptiveLoss(0)
    with pytest.raises(LossError):
        AdaptiveLoss(5, mode="l2")
    with pytest.raises(LossError):
        max_horizon_error(torch.zeros(1), torch.zeros(1), torch.zeros(1), torch.zeros(1), 0.0)


def test_error_change_by_hand() -> None:
    """Aspect 2: a slope error of atan(0.1) is a border error of +-0.1 (dv = 0.1)."""
    true_offset, true_slope = torch.zeros(1, 3), torch.zeros(1, 3)
    offset = torch.tensor([[0.0, 0.05, 0.05]])
    slope = torch.tensor([[0.0, 0.0, math.atan(0.1)]])
    change = error_change(offset, slope, true_offset, true_slope, aspect=2.0)
    assert change.shape == (1, 2)
    assert change[0].tolist() == pytest.approx([0.05, 0.1])


def test_error_change_ignores_what_the_truth_does_and_a_constant_error() -> None:
    rng = np.random.default_rng(3)
    true_offset = torch.tensor(rng.uniform(-0.3, 0.3, (4, 6)))
    true_slope = torch.tensor(rng.uniform(-0.4, 0.4, (4, 6)))
    # a prediction that tracks the truth with a fixed offset error (slope exact): no change
    change = error_change(true_offset + 0.07, true_slope, true_offset, true_slope, aspect=3.0)
    assert float(change.abs().max()) == pytest.approx(0.0, abs=1e-12)
    # a prediction frozen at frame 0 while the truth moves: the truth's own movement
    frozen_o, frozen_s = true_offset[:, :1].expand(-1, 6), true_slope[:, :1].expand(-1, 6)
    change = error_change(frozen_o, frozen_s, true_offset, true_slope, aspect=3.0)
    tan = torch.tan(true_slope)
    expected = (true_offset.diff(dim=1)).abs() + 1.5 * tan.diff(dim=1).abs()
    assert torch.allclose(change, expected)


def test_error_change_bounds_the_step_of_the_total_variation() -> None:
    """|L_e(t) - L_e(t-1)| <= error_change: the term bounds A_TV's summand."""
    rng = np.random.default_rng(4)
    args = [torch.tensor(rng.uniform(-0.5, 0.5, (50, 8))) for _ in range(4)]
    err = max_horizon_error(*args, aspect=625 / 190)
    change = error_change(*args, aspect=625 / 190)
    assert bool((err.diff(dim=1).abs() <= change + 1e-12).all())
    assert bool((change > err.diff(dim=1).abs() + 1e-3).any())  # a bound, not the same thing


def test_error_change_refuses_single_frames_and_bad_aspects() -> None:
    one = torch.zeros(2, 1)
    with pytest.raises(LossError, match="S >= 2"):
        error_change(one, one, one, one, aspect=2.0)
    two = torch.zeros(2, 2)
    with pytest.raises(LossError, match="aspect"):
        error_change(two, two, two, two, aspect=0.0)
