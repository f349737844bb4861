"""``horizon evaluate``: hand-checkable metrics on tiny datasets, outputs, and ONNX vs torch."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from horizon import evaluation, predictors
from horizon.baselines import TrainingMean
from horizon.data.datasets import iter_eval_sequences
from horizon.data.labels import FrameLabel, write_labels
from horizon.geometry import Intrinsics, Pose, horizon_from_pose

F, W, H = 80.0, 96, 48


class OraclePredictor(predictors.Predictor):
    """Predicts the truth (in the input canvas) of the sequences of ``data``, in order."""

    def __init__(
        self, data: Path, width: int = 64, height: int = 32, fit: str = "letterbox"
    ) -> None:
        self.name, self.temporal, self.pad_value = "oracle", True, 127
        self.input_width, self.input_height, self.fit = width, height, fit
        self._targets = [s.targets() for s in iter_eval_sequences(data, width, height, fit)]

    def predict_sequence(self, frames):  # type: ignore[no-untyped-def]
        offsets, slopes = self._targets.pop(0)
        assert len(list(frames)) == len(offsets)  # every frame is delivered, in order
        return np.stack([offsets, slopes], axis=1)


class ConstantPredictor(predictors.Predictor):
    """Predicts the centre, level line of its input canvas for every frame."""

    def __init__(self) -> None:
        self.name, self.temporal, self.pad_value = "centre", False, 127
        self.input_width, self.input_height, self.fit = 64, 32, "letterbox"

    def predict_sequence(self, frames):  # type: ignore[no-untyped-def]
        return np.zeros((len(list(frames)), 2))


def _write_pitch_dataset(
    root: Path, pitches_by_sequence: list[list[float]], sizes: list[tuple[int, int]] | None = None
) -> Path:
    """Level (roll 0) frames whose horizon sits f·tan(pitch) below the principal point."""
    rng = np.random.default_rng(0)
    for s, pitches in enumerate(pitches_by_sequence):
        w, h = (W, H) if sizes is None else sizes[s]
        k = Intrinsics(F, F, w / 2.0, h / 2.0)
        folder = root / f"seq{s}"
        folder.mkdir(parents=True)
        labels = []
        for t, pitch_deg in enumerate(pitches):
            pose = Pose(0.0, pitch_deg)
            name = f"{t:03d}.png"
            cv2.imwrite(str(folder / name), rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
            labels.append(
                FrameLabel.from_geometry(
                    name,
                    horizon_from_pose(pose, k, w, h),
                    k,
                    -pose.up(),
                    sequence=f"seq{s}",
                    frame=t,
                    source="test",
                )
            )
        write_labels(folder, labels)
    return root


def _pitch_for_error(error: float) -> float:
    """The pitch (degrees) whose level horizon lies ``error`` image heights below y = cy."""
    return math.degrees(math.atan(error * H / F))


@pytest.fixture()
def pitch_data(tmp_path: Path) -> Path:
    # One sequence whose mount-prior errors are 0.05 and 0.15 (level lines, so L_e is exact).
    return _write_pitch_dataset(
        tmp_path / "data", [[_pitch_for_error(0.05), _pitch_for_error(0.15)]]
    )


def test_perfect_model_scores_one_and_the_mount_prior_scores_as_computed_by_hand(
    pitch_data: Path, tmp_path: Path
) -> None:
    out = tmp_path / "eval"
    doc = evaluation.evaluate_methods(
        str(pitch_data), OraclePredictor(pitch_data), out, train_mean=TrainingMean(0.1, 0.0, 1)
    )
    perfect = doc["methods"]["model"]
    assert perfect["auc_horizon"] == pytest.approx(1.0)
    assert perfect["mse"] == pytest.approx(0.0, abs=1e-20)
    assert perfect["atv"] == pytest.approx(0.0, abs=1e-9)
    assert perfect["auc_pose"] == pytest.approx(1.0, abs=1e-6)
    assert (perfect["n_frames"], perfect["n_sequences"]) == (2, 1)

    prior = doc["methods"]["mount_prior"]
    # Errors 0.05 and 0.15: the curve (0,0)-(0.05,0.5)-(0.15,1)-(0.25,1) has area
    # 0.05·0.25 + 0.1·0.75 + 0.1·1 = 0.1875, over the cut-off 0.25: 0.75.
    assert prior["auc_horizon"] == pytest.approx(0.75)
    assert prior["mse"] == pytest.approx((0.05**2 + 0.15**2) / 2)
    # numpy.gradient of [0.05, 0.15] is [0.1, 0.1].
    assert prior["atv"] == pytest.approx(0.1)
    # Pose: the prior's up is (0, -1, 0), so the angle error is the pitch itself.
    p1, p2 = _pitch_for_error(0.05), _pitch_for_error(0.15)
    assert p1 < 5.0 < p2
    y_cut = 0.5 + 0.5 * (5.0 - p1) / (p2 - p1)
    assert prior["auc_pose"] == pytest.approx((p1 * 0.25 + (5 - p1) * (0.5 + y_cut) / 2) / 5)

    # The training mean (offset 0.1, level) is 0.1 below the centre = cy: errors 0.05 and 0.05.
    mean = doc["methods"]["training_mean"]
    assert mean["mse"] == pytest.approx(0.05**2)
    # Two equal errors: (0,0)-(0.05,0.5), a jump to 1, then flat: (0.0125 + 0.2) / 0.25.
    assert mean["auc_horizon"] == pytest.approx(0.85)
    # Smoothing the perfect model's (offset, slope): the warm start weighs the second frame 1/2 (any
    # alpha <= 1/2, the default's too), so the smoothed line lags by half the step.
    assert doc["methods"]["model_smoothed"]["mse"] == pytest.approx((0.05**2) / 2)


def test_smoothed_rows_use_the_given_alpha_with_a_warm_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Level lines 0.05, 0.15, 0.05, 0.15 image heights below cy. Smoothing the oracle at alpha 0.25
    # gives running means 0.05, 0.10, 0.0833, 0.10: errors 0, 0.05, 0.0333, 0.05 (a plain
    # s_0 = x_0 average would give 0, 0.075, 0.01875, 0.0609).
    errors = [0.05, 0.15, 0.05, 0.15]
    data = _write_pitch_dataset(tmp_path / "data", [[_pitch_for_error(e) for e in errors]])
    doc = evaluation.evaluate_methods(
        str(data), OraclePredictor(data), tmp_path / "a", max_plots=0, smoothing=0.25
    )
    expected = (0.0 + 0.05**2 + (0.05 / 1.5) ** 2 + 0.05**2) / 4
    assert doc["methods"]["model_smoothed"]["mse"] == pytest.approx(expected, rel=1e-6)
    assert doc["smoothing_alpha"] == 0.25
    assert doc["labels"]["model_smoothed"] == "oracle + smoothing (α=0.25)"
    off = evaluation.evaluate_methods(
        str(data), OraclePredictor(data), tmp_path / "b", max_plots=0, smoothing=1.0
    )
    assert off["methods"]["model_smoothed"] == off["methods"]["model"]
    args = ["--model", "unused.pt", "--data", str(data), "--out", str(tmp_path / "c")]
    assert evaluation.main([*args, "--smoothing", "0"]) == 1
    assert "smoothing alpha must be in (0, 1]" in capsys.readouterr().err  # before the model file


def test_outputs_table_csv_and_plots(pitch_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "eval"
    evaluation.evaluate_methods(
        str(pitch_data),
        OraclePredictor(pitch_data),
        out,
        single=ConstantPredictor(),
        vp=True,
        title="tiny",
    )
    doc = json.loads((out / "metrics.json").read_text())
    assert set(doc["methods"]) == {
        "model",
        "model_smoothed",
        "single",
        "single_smoothed",
        "mount_prior",
        "vp",
    }
    for metrics in doc["methods"].values():
        assert set(metrics) >= {
            "auc_horizon",
            "auc_horizon_paper",
            "mse",
            "atv",
            "auc_pose",
            "n_frames",
            "n_sequences",
        }
    # The constant predictor is the centre line; cy is the centre here, so it equals the prior.
    assert doc["methods"]["single"]["mse"] == pytest.approx(doc["methods"]["mount_prior"]["mse"])
    table = (out / "table.md").read_text()
    assert table.startswith("### tiny") and "| oracle | 100.00 |" in table
    assert len((out / "per_frame.csv").read_text().splitlines()) == 3
    assert (out / "cumulative.png").stat().st_size > 1000
    assert len(list((out / "trajectories").glob("*.png"))) == 1
    # Random noise has no vanishing points: the VP baseline falls back and says so.
    assert doc["vp_failures"] is not None


def test_letterboxed_predictions_map_back_into_each_labels_image(tmp_path: Path) -> None:
    # A 96x48 frame letterboxed into 64x64 is shifted by 16 px; the oracle must still be exact.
    data = _write_pitch_dataset(tmp_path / "data", [[1.0, -2.0, 3.0]])
    doc = evaluation.evaluate_methods(
        str(data), OraclePredictor(data, 64, 64), tmp_path / "eval", max_plots=0
    )
    assert doc["methods"]["model"]["mse"] == pytest.approx(0.0, abs=1e-20)


def test_the_cli_evaluates_a_checkpoint(pitch_data: Path, tmp_path: Path) -> None:
    from horizon.models import create_model, save_checkpoint

    model = create_model(
        "tchl_resnet18", input_width=64, input_height=32, hidden=8, head_hidden=16, init="random"
    )
    checkpoint = save_checkpoint(
        tmp_path / "m.pt", model, train_mean=TrainingMean(0.0, 0.0, 5).to_dict()
    )
    out = tmp_path / "eval"
    assert (
        evaluation.main(["--model", str(checkpoint), "--data", str(pitch_data), "--out", str(out)])
        == 0
    )
    doc = json.loads((out / "metrics.json").read_text())
    assert "training_mean" in doc["methods"] and doc["methods"]["model"]["n_frames"] == 2
    assert (
        evaluation.main(
            ["--model", str(tmp_path / "nope.pt"), "--data", str(pitch_data), "--out", str(out)]
        )
        == 1
    )


def test_compared_models_get_their_own_rows(pitch_data: Path, tmp_path: Path) -> None:
    from horizon.models import create_model, save_checkpoint

    def checkpoint(name: str, seed: int) -> Path:
        torch = pytest.importorskip("torch")
        torch.manual_seed(seed)
        model = create_model(
            "tchl_resnet18",
            input_width=64,
            input_height=32,
            hidden=8,
            head_hidden=16,
            init="random",
        )
        return save_checkpoint(tmp_path / name, model)

    main, other = checkpoint("main.pt", 0), checkpoint("other.pt", 1)
    out = tmp_path / "eval"
    args = ["--model", str(main), "--data", str(pitch_data), "--out", str(out), "--max-plots", "0"]
    assert evaluation.main([*args, "--compare", f"stage 1={other}", f"again={main}"]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["labels"]["compare:stage 1"] == "stage 1"
    assert "| stage 1 |" in (out / "table.md").read_text()
    # the same file as the main model gives the main model's numbers exactly
    assert doc["methods"]["compare:again"] == doc["methods"]["model"]
    assert doc["methods"]["compare:stage 1"] != doc["methods"]["model"]
    assert evaluation.main([*args, "--compare", "no-equals-sign"]) == 1


def test_onnx_and_torch_give_the_same_metrics(pitch_data: Path, tmp_path: Path) -> None:
    export = pytest.importorskip(
        "model_export.onnx_export", reason="the ONNX exporter is not there"
    )
    from horizon.models import create_model, save_checkpoint

    model = create_model(
        "tchl_resnet18", input_width=64, input_height=32, hidden=8, head_hidden=16, init="random"
    )
    checkpoint = save_checkpoint(tmp_path / "m.pt", model)
    onnx_path = export.export_step_onnx(model, tmp_path / "m.onnx")
    torch_doc = evaluation.evaluate_methods(
        str(pitch_data), predictors.load_predictor(checkpoint), tmp_path / "t", max_plots=0
    )
    onnx_doc = evaluation.evaluate_methods(
        str(pitch_data), predictors.load_predictor(onnx_path), tmp_path / "o", max_plots=0
    )
    for key in ("auc_horizon", "mse", "atv", "auc_pose"):
        assert onnx_doc["methods"]["model"][key] == pytest.approx(
            torch_doc["methods"]["model"][key], abs=1e-5
        )


def test_mixed_frame_sizes_are_also_reported_one_size_at_a_time(tmp_path: Path) -> None:
    data = _write_pitch_dataset(
        tmp_path / "data", [[1.0, 2.0], [-1.0, 0.5, 3.0]], sizes=[(96, 48), (64, 36)]
    )
    doc = evaluation.evaluate_methods(str(data), ConstantPredictor(), tmp_path / "e", max_plots=0)
    assert set(doc["by_size"]) == {"96x48", "64x36"}
    assert doc["by_size"]["64x36"]["mount_prior"]["n_frames"] == 3
    assert "Frames of 64x36 only:" in (tmp_path / "e" / "table.md").read_text()


def test_the_prediction_cache_is_reused_until_the_model_file_changes(
    pitch_data: Path, tmp_path: Path
) -> None:
    from horizon.models import create_model, save_checkpoint

    model = create_model(
        "single_resnet18", input_width=64, input_height=32, head_hidden=16, init="random"
    )
    checkpoint = save_checkpoint(tmp_path / "m.pt", model)
    cache = tmp_path / "cache"
    first = evaluation.evaluate_methods(
        str(pitch_data), predictors.load_predictor(checkpoint), tmp_path / "a", cache_dir=cache
    )
    assert len(list(cache.glob("*.npz"))) == 1
    predictor = predictors.load_predictor(checkpoint)

    def fail(frames):  # type: ignore[no-untyped-def]
        raise AssertionError("the cached predictions should have been used")

    predictor.predict_sequence = fail  # type: ignore[method-assign]
    again = evaluation.evaluate_methods(str(pitch_data), predictor, tmp_path / "b", cache_dir=cache)
    assert again["methods"]["model"] == first["methods"]["model"]
    save_checkpoint(checkpoint, model)  # a new file: new key, predictions recomputed
    evaluation.evaluate_methods(
        str(pitch_data), predictors.load_predictor(checkpoint), tmp_path / "c", cache_dir=cache
    )
    assert len(list(cache.glob("*.npz"))) == 2
