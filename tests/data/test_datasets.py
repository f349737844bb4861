"""Training clips and evaluation sequences: the contract the training and evaluation code rely on."""

from __future__ import annotations

import pickle
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from data_frames import measure_edge, recorded_motion, write_sequence

from horizon.data.augment import AugmentConfig
from horizon.data.datasets import ClipDataset, DataSpec, iter_eval_sequences, parse_spec
from horizon.data.labels import DatasetError
from horizon.geometry import Horizon, Pose


def test_parse_spec() -> None:
    assert parse_spec("data/kitti") == DataSpec(Path("data/kitti"), 1.0, False)
    assert parse_spec("data/kitti:2.5") == DataSpec(Path("data/kitti"), 2.5, False)
    assert parse_spec("rotate:data/yud/train:3") == DataSpec(Path("data/yud/train"), 3.0, True)
    assert parse_spec("rotate:data/yud") == DataSpec(Path("data/yud"), 1.0, True)
    with pytest.raises(DatasetError, match="weight"):
        parse_spec("data/kitti:0")


def test_clip_items_follow_the_contract(make_dataset: Callable[..., Path]) -> None:
    root = make_dataset(2, 9)
    ds = ClipDataset([parse_spec(str(root))], 4, 128, 64, seed=3)
    assert len(ds) == 4  # two non-overlapping clips of 4 in each 9-frame sequence
    item = ds[0]
    assert item["frames"].shape == (4, 3, 64, 128) and item["frames"].dtype == torch.uint8
    for key in ("offset", "slope"):
        assert item[key].shape == (4,) and item[key].dtype == torch.float32
    assert item["up"].shape == (4, 3) and item["up"].dtype == torch.float32
    np.testing.assert_allclose(item["up"].norm(dim=1).numpy(), 1.0, atol=1e-6)
    assert item["source"] == "test" and item["sequence"].startswith("ds")


@pytest.mark.parametrize("augment", [False, True])
@pytest.mark.parametrize("motion", ["none", "rotate", "imu"])
def test_clip_labels_match_the_clip_pixels(
    make_dataset: Callable[..., Path], augment: bool, motion: str
) -> None:
    root = make_dataset(1, 8)
    spec = DataSpec(root, 1.0, rotate=motion == "rotate", imu=motion == "imu")
    no_cutout = AugmentConfig(cutout_probability=0.0)
    ds = ClipDataset(
        [spec],
        4,
        160,
        80,
        fit="resize",
        augment=augment,
        seed=1,
        augment_config=no_cutout,
        motions=[recorded_motion()],
    )
    for i in range(len(ds)):
        item = ds[i]
        for t in (0, 3):
            image = item["frames"][t].permute(1, 2, 0).numpy()
            horizon = Horizon.from_normalized(
                float(item["offset"][t]), float(item["slope"][t]), 160, 80
            )
            columns = np.arange(24, 136, 16)
            # Fills may add edges of their own: take the crossing nearest the label, which must
            # then agree to sub-pixel accuracy.
            expected = horizon.y_at(columns + 0.5)
            grey = image.mean(axis=2)
            above = grey[np.clip(expected - 5, 0, 79).astype(int), columns]
            below = grey[np.clip(expected + 5, 0, 79).astype(int), columns]
            level = 0.5 * (np.median(above) + np.median(below))
            measured = measure_edge(image, columns, level=level, near=expected)
            ok = np.isfinite(measured)
            assert ok.sum() >= 4
            np.testing.assert_allclose(measured[ok], expected[ok], atol=0.8)


def test_stills_need_rotation(tmp_path: Path) -> None:
    write_sequence(tmp_path / "yud" / "a", [Pose(1, 1)], "a")
    with pytest.raises(DatasetError, match="rotate:"):
        ClipDataset([DataSpec(tmp_path / "yud")], 4, 64, 32)
    ds = ClipDataset([DataSpec(tmp_path / "yud", rotate=True)], 4, 64, 32)
    item = ds[0]
    assert item["frames"].shape == (4, 3, 32, 64)
    assert len(set(item["offset"].tolist())) > 1  # a moving virtual camera, not a frozen still


def test_epochs_are_deterministic_and_reshuffled(make_dataset: Callable[..., Path]) -> None:
    root = make_dataset(3, 12)
    a = ClipDataset([parse_spec(str(root))], 4, 64, 32, seed=5)
    b = ClipDataset([parse_spec(str(root))], 4, 64, 32, seed=5)
    first = [(c.sequence, c.start, s) for c, s in a.items]
    assert first == [(c.sequence, c.start, s) for c, s in b.items]
    assert torch.equal(a[2]["frames"], b[2]["frames"])
    a.set_epoch(1)
    assert [(c.sequence, c.start, s) for c, s in a.items] != first
    a.set_epoch(0)
    assert [(c.sequence, c.start, s) for c, s in a.items] == first


def test_clips_within_an_epoch_do_not_overlap(make_dataset: Callable[..., Path]) -> None:
    root = make_dataset(2, 11)
    ds = ClipDataset([parse_spec(str(root))], 3, 64, 32)
    for epoch in range(4):
        ds.set_epoch(epoch)
        used: Counter[tuple[int, int]] = Counter()
        for clip, _ in ds.items:
            for t in range(clip.start, clip.start + 3):
                used[(clip.sequence, t)] += 1
        assert max(used.values()) == 1


def test_sources_mix_by_weight(make_dataset: Callable[..., Path]) -> None:
    a = make_dataset(2, 8, name="a", source="a")
    b = make_dataset(2, 8, name="b", source="b")
    ds = ClipDataset([DataSpec(a, 3.0), DataSpec(b, 1.0)], 4, 64, 32, clips_per_epoch=40)
    counts = Counter(ds.specs[c.spec].path.name for c, _ in ds.items)
    assert counts == {"a": 30, "b": 10}


def test_dataset_pickles_for_worker_processes(make_dataset: Callable[..., Path]) -> None:
    ds = ClipDataset([parse_spec(str(make_dataset(1, 8)))], 4, 64, 32, seed=2)
    clone = pickle.loads(pickle.dumps(ds))
    assert torch.equal(clone[1]["frames"], ds[1]["frames"])


@pytest.mark.slow
def test_dataloader_with_workers(make_dataset: Callable[..., Path]) -> None:
    ds = ClipDataset([parse_spec(str(make_dataset(2, 8)))], 4, 64, 32, seed=2)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, num_workers=2)
    batches = list(loader)
    assert sum(b["frames"].shape[0] for b in batches) == len(ds)
    assert torch.equal(batches[0]["frames"][0], ds[0]["frames"])


@pytest.mark.parametrize("fit", ["letterbox", "resize"])
def test_eval_sequences_map_back_to_the_original_labels(
    make_dataset: Callable[..., Path], fit: str
) -> None:
    root = make_dataset(2, 5)
    sequences = list(iter_eval_sequences(root, 100, 70, fit))
    assert [len(s) for s in sequences] == [5, 5]
    seq = sequences[0]
    frames = seq.frames()
    assert frames.shape == (5, 3, 70, 100) and frames.dtype == torch.uint8
    assert torch.equal(frames[2], torch.from_numpy(seq.frame(2)))
    offsets, slopes = seq.targets()
    for offset, slope, fitted, label in zip(offsets, slopes, seq.fits, seq.labels, strict=True):
        back = fitted.inverse(Horizon.from_normalized(offset, slope, 100, 70))
        assert back.y_left == pytest.approx(label.y_left, abs=1e-6)
        assert back.y_right == pytest.approx(label.y_right, abs=1e-6)


def test_eval_refuses_rotate_specs(make_dataset: Callable[..., Path]) -> None:
    root = make_dataset(1, 3)
    with pytest.raises(DatasetError, match="horizon data rotate"):
        list(iter_eval_sequences(f"rotate:{root}", 64, 32))
    assert len(list(iter_eval_sequences(f"{root}:2", 64, 32))) == 1


def test_frame_cache_changes_nothing_but_speed(make_dataset: Callable[..., Path]) -> None:
    root = make_dataset(1, 8)
    cached = ClipDataset([DataSpec(root, rotate=True)], 4, 64, 32, seed=4)
    assert cached.preload() == 8
    plain = ClipDataset([DataSpec(root, rotate=True)], 4, 64, 32, seed=4, cache_mb=0)
    assert plain.preload() == 0
    for i in range(len(plain)):
        assert torch.equal(cached[i]["frames"], plain[i]["frames"])
    assert pickle.loads(pickle.dumps(cached))._cache == {}
