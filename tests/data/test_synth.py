"""The synthetic renderer: exact labels, determinism, the label format and the CLI functions."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from horizon.data import synth
from horizon.data.labels import read_labels
from horizon.data.synth import (
    SynthError,
    frame_label,
    parse_size,
    plan_sequence,
    render_dataset,
    render_frames,
)
from horizon.data.synth_camera import body_rotation, camera_rotation, with_roads
from horizon.data.synth_render import GROUND, SILHOUETTE, SKY, Renderer
from horizon.data.synth_scene import SceneOptions
from horizon.data.synth_texture import TextureError
from horizon.geometry import pose_from_horizon

SIZE = (160, 90)


def _rolled(plan: synth.SequencePlan, roll_deg: float, pitch_deg: float) -> synth.SequencePlan:
    """The plan with every frame's camera set to a given roll and pitch (level mount)."""
    rot = camera_rotation(
        body_rotation(0.02, math.radians(pitch_deg), math.radians(roll_deg)), np.eye(3)
    )
    rotations = np.repeat(rot[None], plan.frames, axis=0)
    return replace(plan, track=replace(plan.track, rotations=rotations))


def _first_ground_rows(classes: np.ndarray) -> np.ndarray:
    """Per column, the row index of the top-most ground pixel (everything above must be sky)."""
    ground = classes == GROUND
    rows = np.argmax(ground, axis=0)
    for col, row in enumerate(rows):
        assert np.all(classes[:row, col] == SKY)
    return np.asarray(rows)


@pytest.mark.parametrize(("roll_deg", "pitch_deg"), [(0.0, 0.0), (4.0, -2.5), (-5.0, 3.0)])
def test_far_edge_of_level_ground_is_the_label(roll_deg: float, pitch_deg: float) -> None:
    plan = _rolled(
        plan_sequence(0, 1, seed=3, size=SIZE, options=SceneOptions.bare()), roll_deg, pitch_deg
    )
    raw = Renderer(plan.track, plan.scene).render(0)
    label = frame_label(plan, 0)
    centres = np.arange(SIZE[0]) + 0.5
    truth = label.horizon.y_at(centres)
    rows = _first_ground_rows(raw.classes)
    # The first ground pixel's centre (row + 0.5) lies just below the line, the one above just over it.
    assert np.max(np.abs(rows - truth)) <= 0.5 + 1e-3
    # The same edge, found in the developed photo by a row scan (sky bright, ground dark).
    rgb, _ = render_frames(plan)[0]
    lum = rgb.astype(np.float64).mean(axis=2)
    mid = 0.5 * (lum[0] + lum[-1])
    edge = np.argmax(lum < mid[None, :], axis=0)
    assert np.max(np.abs(edge - truth)) <= 1.5


def test_silhouettes_and_road_relief_do_not_move_the_label() -> None:
    options = SceneOptions(environment="rural")
    plan = next(
        p
        for seed in range(40)
        if (p := plan_sequence(0, 3, seed=seed, size=SIZE, options=options)).scene.silhouettes
        and abs(p.track.roads[0].grade) > 0.01
    )
    bare = replace(
        plan,
        scene=plan.scene.without_silhouettes(),
        track=with_roads(plan.track, plan.route.flat()),
    )
    assert bare.track.roads[0].grade == 0.0
    for frame in range(plan.frames):
        a, b = frame_label(plan, frame), frame_label(bare, frame)
        assert (a.y_left, a.y_right, a.K, a.gravity) == (b.y_left, b.y_right, b.K, b.gravity)
    with_sil = Renderer(plan.track, plan.scene).render(0)
    without = Renderer(bare.track, bare.scene).render(0)
    assert (with_sil.classes == SILHOUETTE).any()
    assert not (without.classes == SILHOUETTE).any()
    assert np.abs(with_sil.rgb - without.rgb).mean() > 1e-3


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    a = render_dataset(tmp_path / "a", 2, 3, seed=11, size=SIZE)
    b = render_dataset(tmp_path / "b", 2, 3, seed=11, size=SIZE, workers=2)
    c = render_dataset(tmp_path / "c", 1, 3, seed=12, size=SIZE)
    assert [p.name for p in a] == [p.name for p in b] == ["synth_s0000", "synth_s0001"]
    for pa, pb in zip(a, b, strict=True):
        files = sorted(f.name for f in pa.iterdir())
        assert files == sorted(f.name for f in pb.iterdir())
        assert "labels.jsonl" in files and "frame_000002.jpg" in files
        for name in files:
            assert (pa / name).read_bytes() == (pb / name).read_bytes(), name
    assert (c[0] / "labels.jsonl").read_bytes() != (a[0] / "labels.jsonl").read_bytes()


def test_written_frames_are_the_in_memory_frames(tmp_path: Path) -> None:
    plan = plan_sequence(0, 3, seed=7, size=SIZE)
    folder = synth.write_sequence(plan, tmp_path)
    for i, (rgb, _raw) in enumerate(render_frames(plan)):
        written = (folder / frame_label(plan, i).image).read_bytes()
        assert written == synth.encode_jpeg(rgb, plan.camera.jpeg_quality)


def test_labels_round_trip_and_pose_extras(tmp_path: Path) -> None:
    (folder,) = render_dataset(tmp_path, 1, 4, seed=5, size=SIZE)
    labels = read_labels(folder)
    assert [lab.frame for lab in labels] == [0, 1, 2, 3]
    for lab in labels:
        assert lab.source == "synth" and lab.sequence == "synth_s0000"
        assert (lab.width, lab.height) == SIZE
        image = cv2.imread(str(folder / lab.image))
        assert image is not None and image.shape == (SIZE[1], SIZE[0], 3)
        pose = pose_from_horizon(lab.horizon, lab.intrinsics)
        assert pose.roll_deg == pytest.approx(lab.extra["roll_deg"], abs=1e-6)
        assert pose.pitch_deg == pytest.approx(lab.extra["pitch_deg"], abs=1e-6)
        assert np.linalg.norm(lab.gravity) == pytest.approx(1.0)
        assert lab.timestamp is not None
    assert labels[1].timestamp > labels[0].timestamp  # type: ignore[operator]


def test_cli_functions_write_mixed_sizes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser()
    synth.configure_parser(parser)
    args = parser.parse_args(
        [
            "--out",
            str(tmp_path),
            "--sequences",
            "3",
            "--frames",
            "1",
            "--seed",
            "2",
            "--size",
            "mixed",
            "--quiet",
        ]
    )
    assert synth.run(args) == 0
    assert '"sequences": 3' in capsys.readouterr().out
    sizes = {(lab.width, lab.height) for p in sorted(tmp_path.iterdir()) for lab in read_labels(p)}
    assert sizes <= {(621, 188), (640, 360)}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_textures_from_photos_change_appearance_not_labels(tmp_path: Path) -> None:
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for i in range(2):
        cv2.imwrite(
            str(photos / f"p{i}.png"), rng.integers(0, 255, size=(80, 120, 3), dtype=np.uint8)
        )
    options = SceneOptions(environment="urban")
    plain = plan_sequence(0, 1, seed=1, size=SIZE, options=options)
    textured = plan_sequence(
        0, 1, seed=1, size=SIZE, options=options, textures=synth.list_texture_images([photos])
    )
    assert len(textured.scene.photos) > 0
    assert frame_label(plain, 0) == frame_label(textured, 0)
    with pytest.raises(TextureError, match="not a folder"):
        synth.list_texture_images([tmp_path / "missing"])


def test_failed_sequence_leaves_nothing_behind(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    real = synth.encode_jpeg

    def flaky(rgb: np.ndarray, quality: int) -> bytes:
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError("disk full")
        return real(rgb, quality)

    monkeypatch.setattr(synth, "encode_jpeg", flaky)
    with pytest.raises(OSError, match="disk full"):
        render_dataset(tmp_path, 1, 3, seed=0, size=SIZE)
    assert list(tmp_path.iterdir()) == []


def test_parse_size() -> None:
    assert parse_size("625x190") == (625, 190)
    assert parse_size("mixed") == "mixed"
    with pytest.raises(SynthError, match="--size"):
        parse_size("big")
    with pytest.raises(SynthError, match="at least 1"):
        plan_sequence(0, 0, seed=0, size=SIZE)


def test_camera_moves_smoothly_within_real_ranges() -> None:
    for index in range(6):
        plan = plan_sequence(index, 20, seed=9, size=SIZE)
        labels = [frame_label(plan, i) for i in range(plan.frames)]
        roll = np.array([lab.extra["roll_deg"] for lab in labels])
        pitch = np.array([lab.extra["pitch_deg"] for lab in labels])
        speed = np.array([lab.extra["speed_mps"] for lab in labels])
        dt = 1.0 / plan.fps
        assert np.all(np.abs(roll) < 8.0) and np.all(np.abs(pitch) < 10.0)
        # Vibration and suspension: well under 10 deg/s between frames.
        assert np.all(np.abs(np.diff(roll)) < 10.0 * dt + 0.2)
        assert np.all(np.abs(np.diff(pitch)) < 10.0 * dt + 0.2)
        assert np.all((speed >= 0.0) & (speed < 45.0))
        assert np.all(np.abs(np.diff(speed)) <= 6.5 * dt + 1e-6)
