"""``horizon train``: the schedule, exact resume (at and inside an epoch), outputs and logs."""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

import pytest
import torch
from tiny_data import write_tiny_dataset

from horizon import training
from horizon.metrics import horizon_auc
from horizon.models import create_model, load_checkpoint

TINY_MODEL = ["input_width=64", "input_height=32", "hidden=8", "head_hidden=16", "init=random"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tiny")
    write_tiny_dataset(root / "train", sequences=2, frames=12, seed=0)
    write_tiny_dataset(root / "val", sequences=1, frames=8, seed=1)
    return root


def _argv(tiny: Path, out: Path, *extra: str) -> list[str]:
    return [
        "--preset", "tchl_resnet18",
        "--data", str(tiny / "train"), f"rotate:{tiny / 'train'}:0.5",
        "--val", str(tiny / "val"),
        "--epochs", "2",
        "--out", str(out),
        "--batch-sequences", "2",
        "--clip-length", "4",
        "--clips-per-epoch", "6",
        "--workers", "0",
        "--threads", "1",
        "--quiet",
        "--model-option", *TINY_MODEL,
        *extra,
    ]  # fmt: skip


def _weights(path: Path) -> dict[str, torch.Tensor]:
    model, _ = load_checkpoint(path)
    return {k: v.clone() for k, v in model.state_dict().items()}


def _assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def test_schedule_warms_up_then_follows_the_cosine() -> None:
    schedule = training.LearningRateSchedule(0.1, 0.001, total_steps=101, warmup_steps=10)
    assert schedule(0) == pytest.approx(0.001)
    assert schedule(5) == pytest.approx(0.001 + 0.099 * 0.5)
    assert schedule(10) == pytest.approx(0.1)
    assert schedule(100) == pytest.approx(0.001)
    values = [schedule(s) for s in range(10, 101)]
    assert all(a >= b for a, b in itertools.pairwise(values))


def test_default_learning_rate_scales_linearly_with_frames_per_batch() -> None:
    assert training.default_lr(16, 8) == pytest.approx(0.1)
    assert training.default_lr(4, 4) == pytest.approx(0.0125)


def test_epoch_sampler_is_a_seeded_permutation_that_can_skip_a_prefix() -> None:
    full = list(training.EpochSampler(10, seed=3, epoch=1))
    assert sorted(full) == list(range(10))
    assert list(training.EpochSampler(10, seed=3, epoch=1, skip=4)) == full[4:]
    assert full != list(training.EpochSampler(10, seed=3, epoch=2))


def test_model_options_parse_json_values() -> None:
    assert training.parse_model_options(["hidden=8", "init=random", "fit=letterbox"]) == {
        "hidden": 8,
        "init": "random",
        "fit": "letterbox",
    }
    with pytest.raises(training.TrainingError, match="KEY=VALUE"):
        training.parse_model_options(["hidden"])


def test_resume_after_an_epoch_and_inside_one_gives_identical_weights(
    tiny: Path, tmp_path: Path
) -> None:
    straight = tmp_path / "straight"
    assert training.main(_argv(tiny, straight)) == 0
    reference = _weights(straight / "last.pt")

    for stop_at in (3, 4):  # 3 steps = one whole epoch; 4 = one step into the second
        run = tmp_path / f"stop{stop_at}"
        assert training.main(_argv(tiny, run, "--max-steps", str(stop_at))) == 0
        _, extra = load_checkpoint(run / "last.pt")
        assert extra["global_step"] == stop_at
        assert training.main(_argv(tiny, run, "--resume")) == 0
        _, extra = load_checkpoint(run / "last.pt")
        assert (extra["epoch"], extra["global_step"]) == (2, 6)
        _assert_same(reference, _weights(run / "last.pt"))


def test_a_run_writes_checkpoints_logs_and_the_loss_curve(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert training.main(_argv(tiny, out)) == 0
    for name in ("last.pt", "best.pt", "steps.csv", "epochs.csv", "loss.png", "train.log"):
        assert (out / name).is_file(), name
    assert not (out / "epochs").exists()  # only with --keep-epochs
    with (out / "epochs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    for row in rows:
        assert 0.0 <= float(row["data_fraction"]) <= 1.0
        assert 0.0 <= float(row["val_auc"]) <= 1.0
        assert float(row["data_s"]) >= 0 and float(row["compute_s"]) > 0
    with (out / "steps.csv").open() as fh:
        steps = list(csv.DictReader(fh))
    assert len(steps) == 6 and all(math.isfinite(float(s["loss"])) for s in steps)
    # The loss weight follows the adaptive schedule: pure Huber at the start, blending later.
    assert float(steps[0]["loss_weight"]) == pytest.approx(1.0)
    assert float(steps[-1]["loss_weight"]) < 0.5
    _, extra = load_checkpoint(out / "last.pt")
    assert {"optimizer", "rng", "train_mean", "args", "history"} <= set(extra)
    _, best = load_checkpoint(out / "best.pt")
    assert "optimizer" not in best and best["best_auc"] >= 0


def test_keep_epochs_keeps_every_epochs_weights(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert training.main(_argv(tiny, out, "--keep-epochs")) == 0
    kept = sorted(p.name for p in (out / "epochs").iterdir())
    assert kept == ["epoch_001.pt", "epoch_002.pt"]
    _assert_same(_weights(out / "epochs" / "epoch_002.pt"), _weights(out / "last.pt"))
    _, extra = load_checkpoint(out / "epochs" / "epoch_001.pt")
    assert extra["epoch"] == 1 and "optimizer" not in extra


def test_resume_refuses_other_settings(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert training.main(_argv(tiny, out, "--max-steps", "1")) == 0
    argv = _argv(tiny, out, "--resume")
    argv[argv.index("--epochs") + 1] = "3"
    with pytest.raises(training.TrainingError, match="epochs"):
        training.main(argv)


def test_worker_processes_give_the_same_batches(tiny: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert training.main(_argv(tiny, a, "--max-steps", "2")) == 0
    argv = _argv(tiny, b, "--max-steps", "2")
    argv[argv.index("--workers") + 1] = "2"
    assert training.main(argv) == 0
    _assert_same(_weights(a / "last.pt"), _weights(b / "last.pt"))


def test_fit_minutes_shortens_the_plan_so_the_cosine_still_completes(
    tiny: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    argv = _argv(tiny, out, "--fit-minutes", "0.00001")
    argv[argv.index("--epochs") + 1] = "4"
    assert training.main(argv) == 0
    with (out / "epochs.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 2  # cut to epoch + 1 after the first epoch
    with (out / "steps.csv").open() as fh:
        lrs = [float(row["lr"]) for row in csv.DictReader(fh)]
    assert lrs[-1] == pytest.approx(lrs[0] / training.LR_RANGE, rel=1e-3)
    _, extra = load_checkpoint(out / "last.pt")
    assert extra["planned_epochs"] == 2
    assert "instead of 4" in (out / "train.log").read_text()


def test_adamw_resumes_exactly_too(tiny: Path, tmp_path: Path) -> None:
    extra = ("--optimizer", "adamw", "--lr", "0.001", "--warmup-steps", "2")
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    assert training.main(_argv(tiny, straight, *extra)) == 0
    assert training.main(_argv(tiny, resumed, *extra, "--max-steps", "4")) == 0
    assert training.main(_argv(tiny, resumed, *extra, "--resume")) == 0
    _assert_same(_weights(straight / "last.pt"), _weights(resumed / "last.pt"))


def test_init_from_starts_a_second_stage_from_the_weights_with_a_fresh_schedule(
    tiny: Path, tmp_path: Path
) -> None:
    first = tmp_path / "stage1"
    assert training.main(_argv(tiny, first, "--max-steps", "3")) == 0
    stage1 = _weights(first / "last.pt")
    second = tmp_path / "stage2"
    argv = _argv(tiny, second, "--init-from", str(first / "last.pt"), "--max-steps", "1")
    argv[argv.index("--epochs") + 1] = "1"
    assert training.main([*argv, "--lr", "1e-12", "--optimizer", "adamw"]) == 0
    _, extra = load_checkpoint(second / "last.pt")
    assert extra["global_step"] == 1 and extra["args"]["init_from"] == str(first / "last.pt")
    after = _weights(second / "last.pt")
    learned = [k for k in stage1 if "running_" not in k and "num_batches" not in k]
    for key in learned:  # BatchNorm statistics move in one training step; the weights may not
        torch.testing.assert_close(after[key], stage1[key], rtol=0, atol=1e-6, msg=key)

    other = _argv(tiny, tmp_path / "wrong", "--init-from", str(first / "last.pt"))
    other[other.index("--preset") + 1] = "single_resnet18"
    with pytest.raises(training.TrainingError, match="preset"):
        training.main(other)
    wider = _argv(tiny, tmp_path / "wider", "--init-from", str(first / "last.pt"))
    wider[wider.index("hidden=8")] = (
        "hidden=16"  # options may restate the checkpoint, not change it
    )
    with pytest.raises(training.TrainingError, match="hidden=16"):
        training.main(wider)


def test_init_from_may_fine_tune_at_another_input_shape_with_the_same_weights(
    tiny: Path, tmp_path: Path
) -> None:
    first = tmp_path / "stage1"
    assert training.main(_argv(tiny, first, "--max-steps", "1")) == 0
    second = tmp_path / "wider_input"
    argv = _argv(tiny, second, "--init-from", str(first / "last.pt"), "--max-steps", "1")
    argv[argv.index("--epochs") + 1] = "1"
    argv[argv.index("input_width=64")] = "input_width=96"
    assert training.main([*argv, "--lr", "1e-12", "--optimizer", "adamw"]) == 0
    model, _ = load_checkpoint(second / "last.pt")
    assert (model.config.input_width, model.config.input_height) == (96, 32)
    before = _weights(first / "last.pt")
    after = model.state_dict()
    for key in (k for k in before if "running_" not in k and "num_batches" not in k):
        torch.testing.assert_close(after[key], before[key], rtol=0, atol=1e-6, msg=key)
    assert "input shape changed" in (second / "train.log").read_text()
    argv[argv.index("input_width=96")] = "input_width=64"  # the shape is part of the run
    with pytest.raises(training.TrainingError, match="model_option"):
        training.main([*argv, "--lr", "1e-12", "--optimizer", "adamw", "--resume"])


def test_init_from_a_mean_pooled_checkpoint_may_add_moment_pooling(
    tiny: Path, tmp_path: Path
) -> None:
    """``--model-option pool=moment`` on a mean-pooled ``--init-from`` widens its head with zero
    moment weights, so the second stage starts at the first stage's network."""
    first = tmp_path / "stage1"
    assert training.main(_argv(tiny, first, "--max-steps", "1")) == 0
    second = tmp_path / "moment"
    argv = _argv(tiny, second, "--init-from", str(first / "last.pt"), "--max-steps", "1")
    argv[argv.index("--epochs") + 1] = "1"
    argv.insert(argv.index("--model-option") + 1, "pool=moment")
    assert training.main([*argv, "--lr", "1e-12", "--optimizer", "adamw"]) == 0
    model, _ = load_checkpoint(second / "last.pt")
    assert model.config.pool == "moment"
    before = _weights(first / "last.pt")
    head = model.state_dict()["head.0.weight"]
    torch.testing.assert_close(
        head[:, : head.shape[1] // 2], before["head.0.weight"], atol=1e-6, rtol=0
    )
    assert float(head[:, head.shape[1] // 2 :].abs().max()) < 1e-6
    assert "moment pooling added" in (second / "train.log").read_text()


def _tiny_model(preset: str, **extra: object) -> torch.nn.Module:
    from horizon.models import create_model

    options = dict(option.split("=") for option in TINY_MODEL)
    sizes = {k: int(v) for k, v in options.items() if k != "init"}
    return create_model(preset, init="random", **{**sizes, **extra})


def test_a_twin_starts_its_naive_residual_network_exactly_and_the_proposed_one_with_its_weights() -> (
    None
):
    from horizon.training.model_setup import init_from_other_preset

    torch.manual_seed(0)
    twin = _tiny_model("single_resnet18").eval()
    frames = torch.rand(2, 5, 3, 32, 64) * 255
    with torch.no_grad():
        expected = twin(frames)[:2]
        naive = _tiny_model("naive_resnet18").eval()
        fresh = init_from_other_preset(twin, naive)
        assert fresh and all(key.startswith("lstm.") for key in fresh)
        # W = 0 in Y = W*H + X: the state cannot reach the output yet, on any frame
        for got, want in zip(naive(frames)[:2], expected, strict=True):
            torch.testing.assert_close(got, want, rtol=0, atol=1e-6)
        proposed = _tiny_model("tchl_resnet18").eval()
        init_from_other_preset(twin, proposed)
        for key, value in twin.state_dict().items():
            assert torch.equal(proposed.state_dict()[key], value), key
        assert all(not cell.out_proj.weight.any() for cell in proposed.lstm.cells)
        # Y = tanh(X) for the proposed cell: the same weights, not the same output
        assert not torch.allclose(proposed(frames)[0], expected[0], rtol=1e-2, atol=0)

    with pytest.raises(training.TrainingError, match="head_hidden=32"):
        init_from_other_preset(twin, _tiny_model("tchl_resnet18", head_hidden=32))
    with pytest.raises(training.TrainingError, match="pool='moment'"):
        init_from_other_preset(twin, _tiny_model("tchl_resnet18", pool="moment"))
    with pytest.raises(training.TrainingError, match="do not fit"):
        init_from_other_preset(naive, _tiny_model("single_resnet18"))


def test_init_from_a_twin_trains_its_temporal_network(tiny: Path, tmp_path: Path) -> None:
    first = tmp_path / "twin"
    twin_argv = _argv(tiny, first, "--max-steps", "2")
    twin_argv[twin_argv.index("--preset") + 1] = "single_resnet18"
    assert training.main(twin_argv) == 0
    second = tmp_path / "temporal"
    argv = _argv(tiny, second, "--init-from", str(first / "last.pt"), "--max-steps", "1")
    argv[argv.index("--preset") + 1] = "naive_resnet18"
    argv.remove("--quiet")
    assert training.main([*argv, "--lr", "1e-12", "--optimizer", "adamw"]) == 0
    model, extra = load_checkpoint(second / "last.pt")
    assert model.config.name == "naive_resnet18" and model.lstm is not None
    assert extra["args"]["init_from"] == str(first / "last.pt")
    twin = _weights(first / "last.pt")
    after = model.state_dict()
    for key in (k for k in twin if "running_" not in k and "num_batches" not in k):
        torch.testing.assert_close(after[key], twin[key], rtol=0, atol=1e-6, msg=key)
    assert "fresh: lstm.cells.0.gates.weight" in (second / "train.log").read_text()


def test_the_budget_shortens_the_plan_only_when_the_rest_would_not_fit() -> None:
    # 3 epochs done in 300 s (100 s each), 10 planned, 600 s budget: 3 more fit, so 6 in all.
    assert training.epochs_that_fit(300.0, 3, 10, 600.0) == 6
    assert training.epochs_that_fit(300.0, 3, 6, 600.0) is None  # the plan already fits
    assert training.epochs_that_fit(300.0, 3, 10, 0.0) is None  # no budget
    assert training.epochs_that_fit(0.0, 0, 10, 600.0) is None  # nothing measured yet
    # over budget already: one more epoch, so the cosine still ends
    assert training.epochs_that_fit(900.0, 3, 10, 600.0) == 4


def test_stop_reasons() -> None:
    assert training.stop_reason(False, 10, 50.0) is None
    assert training.stop_reason(True, 10, 50.0) == "a stop signal"
    assert training.stop_reason(False, 10, 50.0, max_steps=10) == "--max-steps 10"
    assert training.stop_reason(False, 10, 61.0, max_minutes=1.0) == "--max-minutes 1.0"
    assert training.stop_reason(False, 9, 59.0, max_steps=10, max_minutes=1.0) is None


def test_freeze_all_keeps_every_batchnorm_statistic() -> None:
    from horizon.models import create_model

    model = create_model(
        "tchl_resnet18",
        input_width=64,
        input_height=32,
        hidden=8,
        head_hidden=16,
        init="random",
        reduce_channels=8,  # a BatchNorm outside the backbone, which "freeze" leaves training
    )
    model.train()
    training.set_batchnorm_mode(model, "freeze")
    assert any(m.training for n, m in model.named_modules() if isinstance(m, torch.nn.BatchNorm2d))
    model.train()
    training.set_batchnorm_mode(model, "freeze-all")
    norms = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    before = [m.running_mean.clone() for m in norms]
    model(torch.rand(2, 2, 3, 32, 64) * 255)
    assert all(torch.equal(b, m.running_mean) for b, m in zip(before, norms, strict=True))
    with pytest.raises(training.TrainingError, match="--bn"):
        training.set_batchnorm_mode(model, "sometimes")


def test_ema_decay_warms_up_to_the_given_decay() -> None:
    assert training.effective_decay(0.995, 1) == pytest.approx(2 / 11)
    assert training.effective_decay(0.995, 90) == pytest.approx(91 / 100)
    assert training.effective_decay(0.9, 1000) == pytest.approx(0.9)


def test_weight_average_by_hand_and_swapping_restores_the_weights() -> None:
    model = torch.nn.BatchNorm1d(2)
    average = training.WeightAverage(model, decay=0.5)
    with torch.no_grad():
        model.weight.fill_(3.0)  # was 1
        model.num_batches_tracked.fill_(7)
    average.update(model)  # d_1 = min(0.5, 2/11) = 2/11: 2/11 * 1 + 9/11 * 3
    assert average.weights["weight"].tolist() == pytest.approx([29 / 11] * 2)
    assert int(average.weights["num_batches_tracked"]) == 7  # integers are copied
    with torch.no_grad():
        model.weight.fill_(-1.0)
    with average.swapped_into(model):
        assert model.weight.tolist() == pytest.approx([29 / 11] * 2)
    assert model.weight.tolist() == [-1.0, -1.0]
    with pytest.raises(ValueError, match="decay"):
        training.WeightAverage(model, decay=1.0)


def test_ema_files_hold_the_average_of_every_steps_weights_across_resumes(
    tiny: Path, tmp_path: Path
) -> None:
    """``--ema`` run one step at a time (resuming each time): the saved averages equal the
    recursion applied by hand to the weights after each step, and a straight run's."""
    ema = ("--ema", "0.5", "--keep-epochs")
    stepped = tmp_path / "stepped"
    steps = []
    for step in range(1, 7):
        resume = ("--resume",) if step > 1 else ()
        assert training.main(_argv(tiny, stepped, *ema, *resume, "--max-steps", str(step))) == 0
        steps.append(_weights(stepped / "last.pt"))
    from horizon.models import create_model

    torch.manual_seed(0)  # the average starts from the weights before the first step (seed 0)
    initial = create_model("tchl_resnet18", **training.parse_model_options(TINY_MODEL))
    by_hand = {k: v.detach().clone() for k, v in initial.state_dict().items()}
    expected = {}
    for n, weights in enumerate(steps, start=1):
        keep = training.effective_decay(0.5, n)
        for key, value in weights.items():
            if value.is_floating_point():
                by_hand[key] = keep * by_hand[key] + (1 - keep) * value
            else:
                by_hand[key] = value.clone()
        if n in (3, 6):  # epoch ends
            expected[n] = {k: v.clone() for k, v in by_hand.items()}
    head = next(k for k in steps[-1] if k.startswith("head") and k.endswith("weight"))
    assert not torch.allclose(expected[6][head], steps[-1][head])  # an average, not the last
    for n, name in ((3, "epoch_001_ema.pt"), (6, "epoch_002_ema.pt")):
        saved = _weights(stepped / "epochs" / name)
        for key, value in expected[n].items():
            torch.testing.assert_close(saved[key], value, rtol=1e-5, atol=1e-6, msg=key)
    _assert_same(_weights(stepped / "ema.pt"), _weights(stepped / "epochs" / "epoch_002_ema.pt"))
    _, extra = load_checkpoint(stepped / "ema.pt")
    assert extra["ema_updates"] == 6 and "optimizer" not in extra
    straight = tmp_path / "straight"
    assert training.main(_argv(tiny, straight, *ema)) == 0
    _assert_same(_weights(straight / "ema.pt"), _weights(stepped / "ema.pt"))
    _assert_same(_weights(straight / "last.pt"), steps[-1])  # the average never feeds back


def test_ema_can_be_added_when_resuming_a_run_without_one(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert training.main(_argv(tiny, out, "--max-steps", "3")) == 0
    assert not (out / "ema.pt").exists()
    assert training.main(_argv(tiny, out, "--resume", "--ema", "0.9")) == 0
    assert "the average starts at global step 3" in (out / "train.log").read_text()
    _, extra = load_checkpoint(out / "ema.pt")
    assert extra["ema_updates"] == 3
    other = _argv(tiny, out, "--resume", "--ema", "0.5")  # the average's decay is a setting
    with pytest.raises(training.TrainingError, match="ema"):
        training.main(other)
    with pytest.raises(training.TrainingError, match="decay must lie"):
        training.main(_argv(tiny, tmp_path / "bad", "--ema", "1.5"))


def test_sigterm_to_the_whole_process_group_stops_resumably(tiny: Path, tmp_path: Path) -> None:
    """``kill -- -PGID`` reaches the data worker too, mid-epoch: it ignores the signal and the
    run finishes its step, saves ``last.pt`` and exits 0 (a worker killed by it crashed the run)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    argv = _argv(tiny, out)
    argv[argv.index("--workers") + 1] = "1"
    argv[argv.index("--clips-per-epoch") + 1] = "400"  # 200 steps: the worker lives all along
    command = [sys.executable, "-c", "import sys; from horizon import training; "
               "sys.exit(training.main(sys.argv[1:]))", *argv]  # fmt: skip
    process = subprocess.Popen(command, start_new_session=True, stderr=subprocess.PIPE, text=True)
    steps = out / "steps.csv"
    try:
        deadline = time.monotonic() + 120
        while not steps.is_file() or len(steps.read_text().splitlines()) < 6:
            assert process.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        os.killpg(process.pid, signal.SIGTERM)
        _, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 0, stderr
    assert "stopping after this step" in stderr and "resume with --resume" in stderr
    _, extra = load_checkpoint(out / "last.pt")
    assert extra["epoch"] == 0 and extra["step_in_epoch"] >= 5


def test_validate_scores_a_checkpoint_as_the_run_scored_its_epoch(
    tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from horizon.cli import main as horizon

    out = tmp_path / "run"
    assert training.main(_argv(tiny, out, "--keep-epochs")) == 0
    with (out / "epochs.csv").open() as fh:
        logged = [float(row["val_auc"]) for row in csv.DictReader(fh)]
    scores = tmp_path / "scores.json"
    kept = [str(out / "epochs" / f"epoch_00{n}.pt") for n in (1, 2)]
    assert horizon(["validate", *kept, "--val", str(tiny / "val"), "--json", str(scores)]) == 0
    rows = json.loads(scores.read_text())
    assert [row["checkpoint"] for row in rows] == kept
    # the same function; only float rounding differs (the run used channels-last convolutions)
    assert [row["score"] for row in rows] == pytest.approx(logged, abs=1e-6)
    assert f"{100 * logged[1]:6.2f} %" in capsys.readouterr().out
    # without --val: the sets the run validated on, recorded in the checkpoint
    own = tmp_path / "own.json"
    assert horizon(["validate", *kept, "--json", str(own)]) == 0
    assert [r["score"] for r in json.loads(own.read_text())] == [r["score"] for r in rows]
    assert all("errors" not in row for row in rows)
    # --per-frame: every frame's L_e by set and sequence, from which the set's AUC follows
    frames = tmp_path / "frames.json"
    argv = ["validate", kept[1], "--val", str(tiny / "val"), "--json", str(frames), "--per-frame"]
    assert horizon(argv) == 0
    (row,) = json.loads(frames.read_text())
    (by_sequence,) = row["errors"].values()
    assert [len(errors) for errors in by_sequence.values()] == [8]  # one sequence of 8 frames
    every = [e for errors in by_sequence.values() for e in errors]
    assert horizon_auc(every) == pytest.approx(row["auc_by_set"][str(tiny / "val")])
    assert row["score"] == rows[1]["score"]
    assert horizon(["validate", str(tmp_path / "nothing.pt"), "--val", str(tiny / "val")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    unvalidated = tmp_path / "unvalidated"
    argv = _argv(tiny, unvalidated, "--max-steps", "1")
    argv[argv.index("--val") : argv.index("--val") + 2] = []
    assert training.main(argv) == 0
    assert horizon(["validate", str(unvalidated / "last.pt")]) == 2
    assert "records no validation sets; give --val" in capsys.readouterr().err


def test_a_resume_drops_the_log_rows_logged_after_the_checkpoint(
    tiny: Path, tmp_path: Path
) -> None:
    """A killed run logged steps past its last ``last.pt``; the resumed run redoes them, and
    ``steps.csv`` holds every global step once."""
    out = tmp_path / "run"
    assert training.main(_argv(tiny, out, "--max-steps", "4")) == 0
    with (out / "steps.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    with (out / "steps.csv").open("a", newline="") as fh:  # what the killed run had logged
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        for step in (5, 6):
            writer.writerow({**rows[-1], "global_step": step, "loss": "123"})
    assert training.main(_argv(tiny, out, "--resume")) == 0
    with (out / "steps.csv").open() as fh:
        steps = list(csv.DictReader(fh))
    assert [int(r["global_step"]) for r in steps] == [1, 2, 3, 4, 5, 6]
    assert all(r["loss"] != "123" for r in steps)
    assert "2 log rows past the checkpoint dropped" in (out / "train.log").read_text()


def _assert_resumes_exactly_and_changes_training(
    tiny: Path, tmp_path: Path, flags: tuple[str, ...], stop_at: int
) -> Path:
    """A run with ``flags`` stopped at ``stop_at`` and resumed ends with the weights of a straight
    one, and both differ from a run without ``flags``. Returns the stopped-and-resumed run."""
    straight, stepped, plain = tmp_path / "straight", tmp_path / "stepped", tmp_path / "plain"
    assert training.main(_argv(tiny, straight, *flags)) == 0
    assert training.main(_argv(tiny, stepped, *flags, "--max-steps", str(stop_at))) == 0
    assert training.main(_argv(tiny, stepped, *flags, "--resume")) == 0
    assert training.main(_argv(tiny, plain)) == 0
    _assert_same(_weights(straight / "last.pt"), _weights(stepped / "last.pt"))
    a, b = _weights(straight / "last.pt"), _weights(plain / "last.pt")
    assert any(not torch.equal(a[k], b[k]) for k in a)
    return stepped


def test_state_resets_change_training_and_resume_exactly(tiny: Path, tmp_path: Path) -> None:
    """``--state-reset``'s draws come from (seed, step): a run stopped and resumed ends with the
    weights of a straight one, and both differ from a run without resets."""
    resets = ("--state-reset", "0.5")
    stepped = _assert_resumes_exactly_and_changes_training(tiny, tmp_path, resets, stop_at=2)
    with pytest.raises(training.TrainingError, match="other settings"):
        training.main(_argv(tiny, stepped, "--state-reset", "0.25", "--resume"))
    with pytest.raises(training.TrainingError, match="probability"):
        training.main(_argv(tiny, tmp_path / "bad", "--state-reset", "1.0"))
    single = _argv(tiny, tmp_path / "single", *resets)
    single[single.index("--preset") + 1] = "single_resnet18"
    with pytest.raises(training.TrainingError, match="needs a ConvLSTM"):
        training.main(single)


def test_lr_scale_groups_parameters_by_the_first_matching_prefix() -> None:
    model = create_model("tchl_resnet18", **training.parse_model_options(TINY_MODEL))
    model.head.requires_grad_(False)
    groups = training.parameter_groups(model, ["lstm.cells.0.=10", "lstm.=0.5"], 0.01)
    by_scale = {g["lr_scale"]: {id(p) for p in g["params"]} for g in groups}
    assert sorted(by_scale) == [0.5, 1.0, 10.0]
    assert all(g["weight_decay"] == 0.01 for g in groups)
    named = dict(model.named_parameters())
    first = {id(p) for n, p in named.items() if n.startswith("lstm.cells.0.")}
    second = {id(p) for n, p in named.items() if n.startswith("lstm.cells.1.")}
    assert by_scale[10.0] == first and by_scale[0.5] == second
    frozen = {id(p) for p in model.head.parameters()}
    assert not frozen & set().union(*by_scale.values())
    everything = {id(p) for p in model.parameters() if p.requires_grad}
    assert set().union(*by_scale.values()) == everything
    for bad in ("lstm.", "lstm.=0", "lstm.=-1", "=2", "lstm.=x", "lstm.=inf"):
        with pytest.raises(training.TrainingError, match="PREFIX=FACTOR"):
            training.parameter_groups(model, [bad], 0.0)
    with pytest.raises(training.TrainingError, match="matches no trainable"):
        training.parameter_groups(model, ["head.=2"], 0.0)  # frozen: nothing to scale


def test_lr_scale_moves_its_parameters_by_its_factor_and_resumes_exactly(
    tiny: Path, tmp_path: Path
) -> None:
    """From the same weights, AdamW moves a parameter about lr per step whatever its gradient:
    scaled by 1e-3, the ConvLSTMs move about a thousandth as far, the rest as far as before."""
    start = tmp_path / "start"
    assert training.main(_argv(tiny, start, "--optimizer", "adamw", "--max-steps", "1")) == 0
    init = _weights(start / "last.pt")
    common = ("--optimizer", "adamw", "--init-from", str(start / "last.pt"), "--lr", "0.01")
    scale = ("--lr-scale", "lstm.=0.001")
    scaled, plain = tmp_path / "scaled", tmp_path / "plain"
    assert training.main(_argv(tiny, scaled, *common, *scale)) == 0
    assert training.main(_argv(tiny, plain, *common)) == 0
    a, b = _weights(scaled / "last.pt"), _weights(plain / "last.pt")

    def moved(weights: dict[str, torch.Tensor], prefix: str) -> float:
        return sum(
            float((weights[k].float() - init[k].float()).abs().sum())
            for k in init
            if k.startswith(prefix) and init[k].is_floating_point()
        )

    assert moved(a, "lstm.") < 0.01 * moved(b, "lstm.")
    assert moved(a, "head.") > 0.5 * moved(b, "head.")
    stepped = tmp_path / "stepped"
    assert training.main(_argv(tiny, stepped, *common, *scale, "--max-steps", "2")) == 0
    assert training.main(_argv(tiny, stepped, *common, *scale, "--resume")) == 0
    _assert_same(_weights(scaled / "last.pt"), _weights(stepped / "last.pt"))
    with pytest.raises(training.TrainingError, match="other settings"):
        training.main(_argv(tiny, stepped, *common, "--lr-scale", "lstm.=0.01", "--resume"))


def test_temporal_weight_changes_training_and_resumes_exactly(tiny: Path, tmp_path: Path) -> None:
    """``--temporal-weight`` adds the error line's movement to the loss: the weights end elsewhere
    than with the paper's loss, and a run stopped and resumed ends where a straight one does."""
    term = ("--temporal-weight", "5")
    stepped = _assert_resumes_exactly_and_changes_training(tiny, tmp_path, term, stop_at=3)
    with pytest.raises(training.TrainingError, match="other settings"):
        training.main(_argv(tiny, stepped, "--temporal-weight", "1", "--resume"))
    for bad in ("-1", "nan", "inf"):
        with pytest.raises(training.TrainingError, match="temporal-weight"):
            training.main(_argv(tiny, tmp_path / "bad", "--temporal-weight", bad))
    one = _argv(tiny, tmp_path / "one", *term)
    one[one.index("--clip-length") + 1] = "1"
    with pytest.raises(training.TrainingError, match="at least 2 frames"):
        training.main(one)


def test_temporal_prefix_keeps_the_term_off_the_other_parameters(
    tiny: Path, tmp_path: Path
) -> None:
    """With ``--temporal-prefix lstm.`` the term's gradient reaches only the ConvLSTMs: after one
    step the trunk and head are where the paper's loss puts them, the ConvLSTMs elsewhere; without
    the prefix the term moves the trunk too."""
    start = tmp_path / "start"
    assert training.main(_argv(tiny, start, "--max-steps", "1")) == 0
    init = ("--max-steps", "1", "--init-from", str(start / "last.pt"))
    term = ("--temporal-weight", "5")
    runs = {
        "plain": (),
        "prefixed": (*term, "--temporal-prefix", "lstm."),
        "everywhere": term,
    }
    weights = {}
    for name, extra in runs.items():
        assert training.main(_argv(tiny, tmp_path / name, *init, *extra)) == 0
        weights[name] = _weights(tmp_path / name / "last.pt")

    def same(a: str, b: str, prefix: str) -> bool:
        keys = [k for k in weights[a] if k.startswith(prefix) and weights[a][k].is_floating_point()]
        assert keys, prefix
        return all(torch.equal(weights[a][k], weights[b][k]) for k in keys)

    assert same("prefixed", "plain", "backbone.") and same("prefixed", "plain", "head.")
    assert not same("prefixed", "plain", "lstm.")
    assert not same("everywhere", "plain", "backbone.")
    with pytest.raises(training.TrainingError, match="give both"):
        training.main(_argv(tiny, tmp_path / "bad", "--temporal-prefix", "lstm."))
    with pytest.raises(training.TrainingError, match="no trainable parameter"):
        training.main(_argv(tiny, tmp_path / "bad", *term, "--temporal-prefix", "nothing."))


def test_imu_sources_replay_a_recorded_drive_and_resume_only_with_it(
    tiny: Path, tmp_path: Path, kitti_raw: Path
) -> None:
    drive = kitti_raw / "2011_09_26" / "2011_09_26_drive_0009_sync"
    out = tmp_path / "run"
    argv = _argv(tiny, out, "--max-steps", "1", "--motion-from", str(drive))
    argv[argv.index("--data") + 2] = f"imu:{tiny / 'train'}:0.5"
    assert training.main(argv) == 0
    assert (out / "last.pt").exists()
    without = [a for a in argv if a not in ("--motion-from", str(drive))] + ["--resume"]
    with pytest.raises(training.TrainingError, match="motion_from"):
        training.main(without)


# -- content-shaped training (issue 31) -----------------------------------------------------------
def test_content_shaped_clips_come_in_batches_of_one_shape_and_map_back(tmp_path: Path) -> None:
    from horizon.data.datasets import ClipDataset, parse_spec
    from horizon.geometry import Horizon
    from horizon.imaging import InputShape

    wide = write_tiny_dataset(tmp_path / "wide", sequences=2, frames=12, seed=2, size=(96, 32))
    tall = write_tiny_dataset(tmp_path / "tall", sequences=2, frames=8, seed=3, size=(64, 64))
    rule = InputShape("width", 64, stride=8, min_side=16, max_side=128)

    def dataset() -> ClipDataset:
        specs = [parse_spec(str(wide)), parse_spec(f"{tall}:0.5")]
        return ClipDataset(
            specs, 4, 64, 32, augment=False, clips_per_epoch=10, input_shape=rule, batch_size=3
        )

    ds = dataset()
    seen = set()
    for epoch in range(3):
        ds.set_epoch(epoch)
        assert len(ds) == 9  # 10 // 3 batches of 3
        for start in range(0, 9, 3):
            shapes = {tuple(ds[i]["frames"].shape[-2:]) for i in range(start, start + 3)}
            assert len(shapes) == 1
            seen |= shapes
        for i in range(len(ds)):
            clip, _ = ds.items[i]
            labels = ds.sequences[clip.spec][clip.sequence].labels[clip.start : clip.start + 4]
            item = ds[i]
            height, width = item["frames"].shape[-2:]
            for t, label in enumerate(labels):
                fit = rule.content_fit(label.width, label.height)
                assert (fit.dst_width, fit.dst_height) == (width, height)
                line = Horizon.from_normalized(
                    float(item["offset"][t]), float(item["slope"][t]), width, height
                )
                back = fit.inverse(line)
                assert back.y_left == pytest.approx(label.y_left, abs=1e-3)
                assert back.y_right == pytest.approx(label.y_right, abs=1e-3)
    assert seen == {(24, 64), (64, 64)}  # 96x32 -> 64 x round8(21.3); 64x64 -> 64x64
    again = dataset()
    again.set_epoch(2)
    assert again.items == ds.items  # drawn from (seed, epoch) only


def test_a_content_shaped_run_trains_validates_and_resumes_exactly(
    tiny: Path, tmp_path: Path
) -> None:
    tall = write_tiny_dataset(tmp_path / "tall", sequences=2, frames=8, seed=4, size=(64, 64))
    extra = ("--data", str(tiny / "train"), str(tall), "--content-shape", "width", "128")
    straight = tmp_path / "straight"
    assert training.main(_argv(tiny, straight, *extra)) == 0
    _, saved = load_checkpoint(straight / "last.pt")
    assert saved["args"]["content_shape"] == ["width", "128"]
    with (straight / "epochs.csv").open() as fh:
        logged = [float(row["val_auc"]) for row in csv.DictReader(fh)]
    # `horizon validate` scores it at the rule's shapes (128x64 here), as the run did
    from horizon.training.scoring import score_checkpoints

    (row,) = score_checkpoints([straight / "last.pt"])
    assert row["score"] == pytest.approx(logged[-1], abs=1e-6)
    # and `horizon evaluate` of the checkpoint runs it at its rule too
    from horizon.evaluation import _label_sequences, _predict_model, method_metrics
    from horizon.predictors import load_predictor

    predictor = load_predictor(straight / "last.pt")
    raw, _, _ = _predict_model(predictor, str(tiny / "val"), None)
    sequences = _label_sequences(str(tiny / "val"))
    assert method_metrics(raw, sequences)["auc_horizon"] == pytest.approx(logged[-1], abs=1e-6)
    run = tmp_path / "resumed"
    assert training.main(_argv(tiny, run, *extra, "--max-steps", "4")) == 0
    assert training.main(_argv(tiny, run, *extra, "--resume")) == 0
    _assert_same(_weights(straight / "last.pt"), _weights(run / "last.pt"))
    with pytest.raises(training.TrainingError, match="content_shape"):
        training.main(_argv(tiny, run, "--data", str(tiny / "train"), str(tall), "--resume"))
    with pytest.raises(training.TrainingError, match="--content-shape"):
        training.main(_argv(tiny, tmp_path / "bad", *extra[:3], "--content-shape", "height", "9"))
