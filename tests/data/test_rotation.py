"""Virtual rotation: exact label transforms, pixel agreement, trajectories, the rotated-dataset writer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from data_frames import (
    HEIGHT,
    INTRINSICS,
    WIDTH,
    horizon_image,
    measure_edge,
    read_image,
    write_sequence,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from horizon.data import rotation
from horizon.data.labels import read_labels
from horizon.geometry import Intrinsics, Pose, horizon_from_pose, horizon_from_up

angles = st.floats(-15.0, 15.0)


@given(angles, angles)
def test_camera_rotation_of_a_level_camera_gives_that_pose(roll: float, pitch: float) -> None:
    up = rotation.camera_rotation(roll, pitch) @ Pose(0.0, 0.0).up()
    np.testing.assert_allclose(up, Pose(roll, pitch).up(), atol=1e-12)


@settings(max_examples=50)
@given(angles, angles, st.floats(-5.0, 5.0), angles, angles)
def test_line_points_map_through_h_onto_the_new_line(
    roll: float, pitch: float, yaw: float, r0: float, p0: float
) -> None:
    k = INTRINSICS.matrix()
    horizon = horizon_from_pose(Pose(r0, p0), INTRINSICS, WIDTH, HEIGHT)
    h = rotation.rotation_homography(k, rotation.camera_rotation(roll, pitch, yaw))
    moved = rotation.transform_horizon(horizon, h)
    xs = np.linspace(-50, WIDTH + 50, 7)
    points = np.stack([xs, horizon.y_at(xs), np.ones_like(xs)])
    mapped = h @ points
    np.testing.assert_allclose(moved.y_at(mapped[0] / mapped[2]), mapped[1] / mapped[2], atol=1e-7)


@settings(max_examples=50)
@given(angles, angles, st.floats(-5.0, 5.0), angles, angles)
def test_rotating_back_gives_the_original_label(
    roll: float, pitch: float, yaw: float, r0: float, p0: float
) -> None:
    horizon = horizon_from_pose(Pose(r0, p0), INTRINSICS, WIDTH, HEIGHT)
    from horizon.data.labels import FrameLabel

    label = FrameLabel.from_geometry("x.png", horizon, INTRINSICS, -Pose(r0, p0).up(), "s", 0, "t")
    dr = rotation.camera_rotation(roll, pitch, yaw)
    there = rotation.rotate_label(label, dr)
    back = rotation.rotate_label(there, dr.T)
    assert back.y_left == pytest.approx(label.y_left, abs=1e-7)
    assert back.y_right == pytest.approx(label.y_right, abs=1e-7)
    np.testing.assert_allclose(back.gravity, label.gravity, atol=1e-12)


@settings(max_examples=30)
@given(angles, angles, st.floats(-5.0, 5.0))
def test_rotated_label_is_the_horizon_of_the_rotated_gravity(
    roll: float, pitch: float, yaw: float
) -> None:
    from horizon.data.labels import FrameLabel

    pose = Pose(2.0, -1.0)
    horizon = horizon_from_pose(pose, INTRINSICS, WIDTH, HEIGHT)
    label = FrameLabel.from_geometry("x.png", horizon, INTRINSICS, -pose.up(), "s", 0, "t")
    moved = rotation.rotate_label(label, rotation.camera_rotation(roll, pitch, yaw))
    expected = horizon_from_up(-np.asarray(moved.gravity), INTRINSICS, WIDTH, HEIGHT)
    assert moved.y_left == pytest.approx(expected.y_left, abs=1e-7)
    assert moved.y_right == pytest.approx(expected.y_right, abs=1e-7)


@pytest.mark.parametrize("fill", rotation.FILL_MODES)
def test_warped_pixels_show_the_rotated_label(fill: str) -> None:
    from horizon.data.labels import FrameLabel

    pose = Pose(1.0, 2.0)
    horizon = horizon_from_pose(pose, INTRINSICS, WIDTH, HEIGHT)
    label = FrameLabel.from_geometry("x.png", horizon, INTRINSICS, -pose.up(), "s", 0, "t")
    dr = rotation.camera_rotation(6.0, -4.0, 1.0)
    warped = rotation.warp_image(
        horizon_image(horizon), rotation.rotation_homography(INTRINSICS.matrix(), dr), fill=fill
    )
    moved = rotation.rotate_label(label, dr)
    assert moved.valid is not None
    x0, _, x1, _ = moved.valid
    columns = np.arange(int(np.ceil(x0)) + 2, int(x1) - 2, 20)
    measured = measure_edge(warped, columns, box=moved.valid)
    np.testing.assert_allclose(measured, moved.horizon.y_at(columns + 0.5), atol=0.5)


def test_valid_box_holds_only_real_content() -> None:
    k = Intrinsics(200.0, 200.0, WIDTH / 2, HEIGHT / 2)
    h = rotation.rotation_homography(k.matrix(), rotation.camera_rotation(8.0, 5.0, 3.0))
    box = rotation.valid_box(h, (0, 0, WIDTH, HEIGHT), (WIDTH, HEIGHT))
    x0, y0, x1, y1 = box
    assert 0 <= x0 < x1 <= WIDTH and 0 <= y0 < y1 <= HEIGHT
    corners = np.array([[x0, y0, 1], [x1, y0, 1], [x1, y1, 1], [x0, y1, 1]], dtype=float).T
    back = np.linalg.inv(h) @ corners
    src = back[:2] / back[2]
    assert (
        np.all(src >= -1e-6) and np.all(src[0] <= WIDTH + 1e-6) and np.all(src[1] <= HEIGHT + 1e-6)
    )


def test_trajectories_are_deterministic_smooth_and_bounded() -> None:
    a = rotation.sample_trajectory(np.random.default_rng(3), 400, rotation.SEQUENCE)
    b = rotation.sample_trajectory(np.random.default_rng(3), 400, rotation.SEQUENCE)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (400, 3)
    assert np.abs(np.diff(a, axis=0)).max() < 1.0  # degrees per frame: smooth, not jumping
    assert np.abs(a[:, :2]).max() < 25.0


def test_remount_keeps_a_fixed_mount_error_with_slow_drift() -> None:
    for seed in range(20):
        traj = rotation.sample_trajectory(np.random.default_rng(seed), 200, rotation.REMOUNT)
        assert np.abs(traj[:, :2]).max() < 8.0 + 3.0
        assert np.std(traj[:, 0]) < 2.0 and np.std(traj[:, 1]) < 2.0
        assert np.abs(np.diff(traj[:, :2], axis=0)).max() < 0.3


def test_unknown_fill_is_an_error() -> None:
    with pytest.raises(rotation.RotationError, match="fill"):
        rotation.warp_image(np.zeros((4, 4, 3), np.uint8), np.eye(3), fill="mirror")


def _dataset_bytes(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.mark.parametrize("mode", ["sequence", "remount"])
def test_rotated_dataset_is_exact_and_deterministic(tmp_path: Path, mode: str) -> None:
    src = tmp_path / "src"
    write_sequence(src / "still", [Pose(1.0, 0.5)], "still")
    write_sequence(src / "video", [Pose(0.1 * t, -0.1 * t) for t in range(5)], "video")
    rotation.build_rotated(
        src, tmp_path / "a", mode, seed=4, copies=2, length=6, log=lambda _: None
    )
    rotation.build_rotated(
        src, tmp_path / "b", mode, seed=4, copies=2, length=6, log=lambda _: None
    )
    assert _dataset_bytes(tmp_path / "a") == _dataset_bytes(tmp_path / "b")
    tag = "rot" if mode == "sequence" else "mount"
    folders = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert folders == [f"still_{tag}00", f"still_{tag}01", f"video_{tag}00", f"video_{tag}01"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left
    for folder in (tmp_path / "a").iterdir():
        labels = read_labels(folder)
        assert len(labels) == (6 if folder.name.startswith("still") else 5)
        for label in labels[::2]:
            image = read_image(folder / label.image)
            assert label.valid is not None and label.source.endswith(f"+{mode}")
            x0, _, x1, _ = label.valid
            columns = np.arange(int(np.ceil(x0)) + 2, int(x1) - 2, 25)
            measured = measure_edge(image, columns, box=label.valid)
            np.testing.assert_allclose(measured, label.horizon.y_at(columns + 0.5), atol=0.6)


def test_sources_sharing_a_sequence_name_get_their_folders_names(tmp_path: Path) -> None:
    src = tmp_path / "src"
    write_sequence(src / "seq06", [Pose(0.1 * t, 0.0) for t in range(3)], "odometry_06")
    write_sequence(src / "more_seq06", [Pose(1.0, 0.5)], "odometry_06")
    written = rotation.build_rotated(src, tmp_path / "out", "remount", seed=1, length=2, log=print)
    assert written == {"more_seq06_mount00": 2, "seq06_mount00": 3}


unit_ups = st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0)).map(lambda rp: Pose(*rp).up())


@given(unit_ups, unit_ups)
def test_minimal_rotation_takes_a_to_b_about_their_common_normal(
    a: np.ndarray, b: np.ndarray
) -> None:
    r = rotation.minimal_rotation(a, b)
    np.testing.assert_allclose(r @ a, b, atol=1e-9)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0)
    normal = np.cross(a, b)
    np.testing.assert_allclose(r @ normal, normal, atol=1e-9)  # no turn about the up vectors


def test_minimal_rotation_of_opposite_directions_is_an_error() -> None:
    np.testing.assert_allclose(rotation.minimal_rotation([0, 1, 0], [0, 1, 0]), np.eye(3))
    with pytest.raises(rotation.RotationError, match="opposite"):
        rotation.minimal_rotation([0, 1, 0], [0, -1, 0])


def test_imu_mode_replays_the_recorded_up_vectors_on_a_level_camera(tmp_path: Path) -> None:
    src = tmp_path / "src"
    write_sequence(src / "video", [Pose(0.0, 0.0)] * 4, "video")  # a level camera, 4 frames
    recorded = [Pose(0.0, 0.0)] + [Pose(0.7 * t, -0.4 * t + 0.2 * t * t) for t in range(1, 7)]
    ups = np.stack([pose.up() for pose in recorded])
    written = rotation.build_rotated(
        src, tmp_path / "out", "imu", seed=1, copies=2, log=lambda _: None, motion=ups
    )
    assert written == {"video_imu00": 4, "video_imu01": 4}
    for name, start in (("video_imu00", 0), ("video_imu01", 3)):  # spread: 0 and N - n
        labels = read_labels(tmp_path / "out" / name)
        for t, label in enumerate(labels):
            # the camera at frame t moved as the recording did from its segment's first frame
            moved = rotation.minimal_rotation(ups[start], ups[start + t]) @ Pose(0.0, 0.0).up()
            expected = horizon_from_up(moved, INTRINSICS, WIDTH, HEIGHT)
            assert label.y_left == pytest.approx(expected.y_left, abs=1e-6)
            assert label.y_right == pytest.approx(expected.y_right, abs=1e-6)
            assert label.extra["motion_frame"] == start + t
            assert label.source.endswith("+imu")
        image = read_image(tmp_path / "out" / name / labels[-1].image)
        assert labels[-1].valid is not None
        x0, _, x1, _ = labels[-1].valid
        columns = np.arange(int(np.ceil(x0)) + 2, int(x1) - 2, 25)
        measured = measure_edge(image, columns, box=labels[-1].valid)
        np.testing.assert_allclose(measured, labels[-1].horizon.y_at(columns + 0.5), atol=0.6)
    # a first segment that starts level moves the level camera to the recorded up exactly
    first = read_labels(tmp_path / "out" / "video_imu00")
    for t, label in enumerate(first):
        expected = horizon_from_up(ups[t], INTRINSICS, WIDTH, HEIGHT)
        assert label.y_right == pytest.approx(expected.y_right, abs=1e-6)


def test_imu_mode_needs_a_motion_long_enough(tmp_path: Path) -> None:
    src = tmp_path / "src"
    write_sequence(src / "video", [Pose(0.0, 0.0)] * 4, "video")
    with pytest.raises(rotation.RotationError, match="needs a recorded motion"):
        rotation.build_rotated(src, tmp_path / "a", "imu", seed=0, log=lambda _: None)
    with pytest.raises(rotation.RotationError, match="needs a recorded motion"):
        rotation.build_rotated(
            src, tmp_path / "b", "remount", seed=0, log=lambda _: None, motion=np.zeros((9, 3))
        )
    short = np.stack([Pose(0.0, 0.0).up()] * 3)
    with pytest.raises(rotation.RotationError, match="3 frames; 4 from frame 0"):
        rotation.build_rotated(src, tmp_path / "c", "imu", seed=0, log=lambda _: None, motion=short)
    assert not (tmp_path / "c").exists()
