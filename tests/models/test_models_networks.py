"""Every preset: shapes, finite outputs and gradients, sequence == steps, state, TCN causality."""

from __future__ import annotations

import pytest
import torch

from horizon.models import (
    PRESETS,
    HorizonNet,
    ModelConfig,
    ModelError,
    create_model,
    receptive_field,
)

SMALL = {"input_width": 128, "input_height": 64, "hidden": 16, "init": "random"}
STATEFUL = [name for name, cfg in PRESETS.items() if cfg.stateful]
TCNS = [name for name, cfg in PRESETS.items() if cfg.kind == "tcn"]


def small_model(name: str, **extra: object) -> HorizonNet:
    torch.manual_seed(0)
    model = create_model(name, **{**SMALL, **extra})
    # A large last layer makes output differences visible (it starts near zero by design).
    last = model.head[2]
    assert isinstance(last, torch.nn.Linear)
    torch.nn.init.normal_(last.weight, std=1.0)
    return model.eval()


def frames(batch: int, steps: int, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return torch.rand(batch, steps, 3, 64, 128, generator=gen) * 255.0


@pytest.mark.parametrize("name", list(PRESETS))
def test_shapes_finite_outputs_and_gradients(name: str) -> None:
    model = small_model(name).train()
    offset, slope, state = model(frames(2, 3))
    assert offset.shape == (2, 3) and slope.shape == (2, 3)
    assert torch.isfinite(offset).all() and torch.isfinite(slope).all()
    assert [tuple(s.shape[1:]) for s in state] == model.state_shapes(64, 128)
    assert all(s.shape[0] == 2 for s in state)
    (offset.square().sum() + slope.square().sum()).backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert any(float(g.abs().sum()) > 0 for g in grads if g is not None)


@pytest.mark.parametrize("name", list(PRESETS))
def test_step_shapes_and_initial_state(name: str) -> None:
    model = small_model(name)
    state = model.initial_state(3, 64, 128)
    assert all(float(s.abs().sum()) == 0 for s in state)
    with torch.no_grad():
        offset, slope, new_state = model.step(frames(3, 1)[:, 0], state)
    assert offset.shape == (3,) and slope.shape == (3,)
    assert [s.shape for s in new_state] == [s.shape for s in state]
    assert (len(state) > 0) == PRESETS[name].stateful


@pytest.mark.parametrize("name", list(PRESETS))
def test_sequence_forward_equals_repeated_steps(name: str) -> None:
    model = small_model(name)
    x = frames(2, 5)
    with torch.no_grad():
        offset, slope, state = model(x)
        step_state = model.initial_state(2, 64, 128)
        step_offsets, step_slopes = [], []
        for t in range(x.shape[1]):
            o, s, step_state = model.step(x[:, t], step_state)
            step_offsets.append(o)
            step_slopes.append(s)
        # Two chunks carrying the state equal one sequence too.
        o1, _s1, mid = model(x[:, :2])
        o2, _s2, end = model(x[:, 2:], mid)
    assert float(offset.abs().max()) > 1e-2  # the comparison is not between near-zeros
    assert torch.allclose(torch.stack(step_offsets, 1), offset, atol=1e-5, rtol=0)
    assert torch.allclose(torch.stack(step_slopes, 1), slope, atol=1e-5, rtol=0)
    assert torch.allclose(torch.cat([o1, o2], 1), offset, atol=1e-5, rtol=0)
    for a, b, c in zip(state, step_state, end, strict=True):
        assert torch.allclose(a, b, atol=1e-5) and torch.allclose(a, c, atol=1e-5)


@pytest.mark.parametrize("name", STATEFUL)
def test_stateful_outputs_depend_on_the_past(name: str) -> None:
    model = small_model(name)
    x = frames(1, 3)
    y = x.clone()
    y[:, 1] = 255.0 - y[:, 1]
    with torch.no_grad():
        a = model(x)[0][:, 2]
        b = model(y)[0][:, 2]
    assert not torch.allclose(a, b, atol=1e-6)


@pytest.mark.parametrize("name", [n for n, c in PRESETS.items() if not c.stateful])
def test_memoryless_outputs_depend_on_the_frame_only(name: str) -> None:
    model = small_model(name)
    x = frames(1, 3)
    y = x.clone()
    y[:, :2] = 255.0 - y[:, :2]
    with torch.no_grad():
        a, _, state = model(x)
        b, _, _ = model(y)
    assert state == ()
    assert torch.allclose(a[:, 2], b[:, 2], atol=1e-6)


@pytest.mark.parametrize("name", TCNS)
def test_tcn_is_causal_with_the_stated_receptive_field(name: str) -> None:
    widths = PRESETS[name].tcn_widths
    fov = receptive_field(widths)
    assert fov == 1 - len(widths) + sum(widths) == 9
    model = small_model(name)
    steps, t = fov + 3, fov + 1
    x = frames(1, steps)
    with torch.no_grad():
        base = model(x)[0]
        future = x.clone()
        future[:, t + 1 :] = 255.0 - future[:, t + 1 :]
        assert torch.allclose(model(future)[0][:, : t + 1], base[:, : t + 1], atol=1e-6)
        assert not torch.allclose(model(future)[0][:, t + 1], base[:, t + 1], atol=1e-6)
        too_old = x.clone()
        too_old[:, t - fov] = 255.0 - too_old[:, t - fov]
        assert torch.allclose(model(too_old)[0][:, t], base[:, t], atol=1e-6)
        oldest_seen = x.clone()
        oldest_seen[:, t - fov + 1] = 255.0 - oldest_seen[:, t - fov + 1]
        assert not torch.allclose(model(oldest_seen)[0][:, t], base[:, t], atol=1e-6)


def test_nontemporal_shares_weights_layout_with_tchl() -> None:
    a = create_model("tchl_effnet", **SMALL).state_dict()
    b = create_model("nontemporal_effnet", **SMALL).state_dict()
    assert {k: v.shape for k, v in a.items()} == {k: v.shape for k, v in b.items()}


def test_single_effnet_is_the_tchl_twin_without_lstm() -> None:
    tchl = create_model("tchl_effnet", init="random").state_dict()
    single = create_model("single_effnet", init="random").state_dict()
    shared = {k: v.shape for k, v in tchl.items() if not k.startswith(("lstm.", "head."))}
    assert {k: v.shape for k, v in single.items() if not k.startswith("head.")} == shared


def test_tchl_effnet_fits_the_size_budget_at_full_size() -> None:
    model = create_model("tchl_effnet").eval()
    params = sum(p.numel() for p in model.parameters())
    assert params <= 5_500_000
    cfg = model.config
    assert (cfg.input_width, cfg.input_height, cfg.fit, cfg.init) == (
        448,
        224,
        "letterbox",
        "imagenet",
    )
    state = model.initial_state(1, 224, 448)
    assert [tuple(s.shape) for s in state] == [(1, 128, 7, 14)] * 4
    with torch.no_grad():
        offset, slope, state = model.step(torch.full((1, 3, 224, 448), 128.0), state)
    assert abs(float(offset)) < 0.1 and abs(float(slope)) < 0.1  # starts near a level, centred line


def test_tchl_resnet18_is_the_paper_network_at_full_size() -> None:
    model = create_model("tchl_resnet18").eval()
    cfg = model.config
    assert (cfg.input_width, cfg.input_height, cfg.hidden, cfg.cell, cfg.fit) == (
        625, 190, 128, "proposed", "resize"
    )  # fmt: skip
    assert model.state_shapes(190, 625) == [(128, 6, 20)] * 4
    with torch.no_grad():
        offset, slope, _ = model(torch.rand(1, 2, 3, 190, 625) * 255)
    assert offset.shape == (1, 2) and torch.isfinite(slope).all()


def test_config_round_trip_and_validation() -> None:
    for cfg in PRESETS.values():
        assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ModelError, match="unknown model preset"):
        create_model("tchl_vgg")
    with pytest.raises(ModelError, match="unknown model option"):
        create_model("tchl_effnet", hiden=3)
    with pytest.raises(ModelError, match="cell"):
        create_model("tchl_effnet", cell="gru")
    with pytest.raises(ModelError, match=r"pairs|even"):
        create_model("tcn_effnet_1335", tcn_widths=(1, 3, 5), init="random")
    with pytest.raises(ModelError, match="unknown keys"):
        ModelConfig.from_dict({"name": "x", "colour": "red"})


def test_forward_rejects_wrong_input_shape() -> None:
    model = small_model("single_effnet")
    with pytest.raises(ModelError, match=r"\(B, S, 3, H, W\)"):
        model(torch.zeros(1, 3, 64, 128))


@pytest.mark.parametrize("name", [n for n, c in PRESETS.items() if c.kind == "temporal"])
def test_a_reset_restarts_that_sequence_only(name: str) -> None:
    """Where ``reset`` is set, that sequence's outputs from there on are those of a stream that
    starts at that frame; the other sequence and the frames before are unchanged."""
    model = small_model(name)
    x = frames(2, 5)
    reset = torch.zeros(2, 5, dtype=torch.bool)
    reset[0, 2] = True
    with torch.no_grad():
        plain, _, _ = model(x)
        offset, slope, _ = model(x, reset=reset)
        restarted, restarted_slope, _ = model(x[:1, 2:])
    assert torch.allclose(offset[0, 2:], restarted[0], atol=1e-5, rtol=0)
    assert torch.allclose(slope[0, 2:], restarted_slope[0], atol=1e-5, rtol=0)
    assert torch.allclose(offset[0, :2], plain[0, :2], atol=1e-6, rtol=0)
    assert torch.allclose(offset[1], plain[1], atol=1e-6, rtol=0)
    if PRESETS[name].stateful:  # the reset changed something: the state mattered
        assert not torch.allclose(offset[0, 2:], plain[0, 2:], atol=1e-5)
    with pytest.raises(ModelError, match="reset must be"):
        model(x, reset=reset[:, :4])
