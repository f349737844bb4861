"""Baselines: training mean, mount prior and the VP detector on OpenCV 5."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from horizon.baselines import (
    BaselineError,
    TrainingMean,
    VanishingPointBaseline,
    VanishingPointError,
    mount_prior,
    zenith_from_vps,
)
from horizon.data.labels import FrameLabel
from horizon.geometry import Horizon, Intrinsics, horizon_from_up, max_horizon_error


def _label(y_left: float, y_right: float, width: int = 100, height: int = 50) -> FrameLabel:
    k = Intrinsics(80.0, 80.0, 48.0, 20.0)
    return FrameLabel.from_geometry(
        "x.png", Horizon(width, height, y_left, y_right), k, (0, 1, 0), "s", 0, "test"
    )


def test_training_mean_is_taken_in_each_labels_own_normalised_form() -> None:
    # offsets (25 - 25)/50 = 0 and (40 - 25)/50 = 0.3 in a 100x50 image; slopes 0 and atan2(10, 100)
    mean = TrainingMean.from_labels([_label(25, 25), _label(45, 35)])
    assert mean.offset == pytest.approx(0.15)
    assert mean.slope == pytest.approx(np.arctan2(10, 100) / 2)
    assert mean.n_labels == 2
    # Applied in an image of another size it keeps its normalised form.
    line = mean.predict(200, 100)
    assert line.offset == pytest.approx(0.15) and line.slope == pytest.approx(mean.slope)
    assert TrainingMean.from_dict(mean.to_dict()) == mean
    with pytest.raises(BaselineError):
        TrainingMean.from_labels([])


def test_mount_prior_is_the_level_line_through_the_principal_point() -> None:
    line = mount_prior(_label(10, 30))
    assert (line.y_left, line.y_right) == (20.0, 20.0)


def test_zenith_is_the_most_vertical_direction_pointing_up() -> None:
    directions = np.array([[1, 0.1, 0.2], [0.05, 0.9, 0.1], [0.1, 0.0, 1.0]])
    z = zenith_from_vps(directions)
    assert z[1] < 0 and np.linalg.norm(z) == pytest.approx(1.0)
    np.testing.assert_allclose(z, -directions[1] / np.linalg.norm(directions[1]))


def test_blank_image_raises_and_predict_falls_back_to_the_mount_prior(tmp_path: Path) -> None:
    import cv2

    baseline = VanishingPointBaseline()
    blank = np.full((50, 100, 3), 128, dtype=np.uint8)
    with pytest.raises(VanishingPointError):
        baseline.estimate(blank, Intrinsics(80, 80, 48, 20))
    cv2.imwrite(str(tmp_path / "x.png"), blank)
    label = _label(10, 30)
    assert baseline.predict(label, tmp_path) == mount_prior(label)
    assert (baseline.failures, baseline.frames) == (1, 1)


YUD_F, YUD_PP = 674.918, (307.551, 251.454)


@pytest.mark.parametrize("name", ["P1020171", "P1020177", "P1020822"])
def test_vp_baseline_finds_the_york_urban_horizon(yud_root: Path, name: str) -> None:
    import cv2
    import scipy.io

    k = Intrinsics(YUD_F, YUD_F, *YUD_PP)
    vp = scipy.io.loadmat(str(yud_root / name / f"{name}GroundTruthVP_CamParams.mat"))["vp"]
    directions = vp.T.copy()
    directions[:, 1] *= -1  # the database's camera frame has y up
    truth = horizon_from_up(zenith_from_vps(directions), k, 640, 480)
    image = cv2.imread(str(yud_root / name / f"{name}.jpg"))
    estimate = VanishingPointBaseline().estimate(image, k)
    assert max_horizon_error(estimate, truth) < 0.05
