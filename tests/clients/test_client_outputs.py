"""The client's pieces without a service: sources, drawing, video, results files, scores."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from pathlib import Path

import av
import numpy as np
import pytest

from clients.annotate import (
    CALIBRATED_COLOUR,
    SMOOTHED_COLOUR,
    TRUTH_COLOUR,
    LegendEntry,
    VideoWriter,
    annotate,
    draw_legend,
    draw_line,
)
from clients.evaluation import baseline_scores, evaluate, steadiness
from clients.results import FrameResult, StreamSummary, read_results, write_results
from clients.sources import Frame, SourceError, VideoFileSource, latest_only, open_source
from horizon.data.labels import FrameLabel
from horizon.geometry import Horizon, Intrinsics
from horizon.metrics import horizon_auc


def _line_message(h: Horizon) -> dict[str, object]:
    return {"left": [0.0, h.y_left], "right": [h.width, h.y_right]}


def _result(seq: int, raw: Horizon, smoothed: Horizon | None = None) -> FrameResult:
    smoothed = smoothed or raw
    message = {
        "type": "horizon",
        "frame": seq,
        "seq": seq,
        "image_size": [int(raw.width), int(raw.height)],
        "horizon": _line_message(raw),
        "smoothed": _line_message(smoothed),
        "pose": {"up": [0.0, -1.0, 0.0], "roll_deg": 1.5, "pitch_deg": -0.5},
        "latency_ms": 2.0,
        "dropped": 0,
    }
    return FrameResult(seq, seq, "ok", message, rtt_ms=4.0)


def _label(i: int, h: Horizon) -> FrameLabel:
    k = Intrinsics.default_for(h.width, h.height)
    return FrameLabel.from_geometry(f"{i}.png", h, k, (0.0, 1.0, 0.0), "s", i, "test")


def test_draw_line_marks_the_line_rows() -> None:
    image = np.zeros((90, 160, 3), dtype=np.uint8)
    draw_line(image, Horizon(160, 90, 30.0, 60.0), SMOOTHED_COLOUR, 3)
    for x in (10, 80, 150):
        y = 30.0 + 30.0 * (x + 0.5) / 160
        weights = image[:, x, 1].astype(np.float64)
        centre = float(np.sum(np.arange(90) * weights) / np.sum(weights)) + 0.5  # pixel centres
        assert centre == pytest.approx(y, abs=0.3)
    # A line for another image size is resized onto this one.
    other = np.zeros((180, 320, 3), dtype=np.uint8)
    draw_line(other, Horizon(160, 90, 45.0, 45.0), SMOOTHED_COLOUR, 1)
    weights = other[:, 200, 1].astype(np.float64)
    assert float(np.sum(np.arange(180) * weights) / np.sum(weights)) + 0.5 == pytest.approx(
        90, abs=0.3
    )


def test_annotate_does_not_touch_the_input_and_handles_drops() -> None:
    image = np.full((90, 160, 3), 30, dtype=np.uint8)
    result = _result(0, Horizon(160, 90, 50.0, 40.0))
    out = annotate(image, result, truth=Horizon(160, 90, 45.0, 45.0))
    assert (image == 30).all() and (out != 30).any()
    dropped = annotate(image, FrameResult(1, 1, "dropped"))
    assert dropped.shape == image.shape


def _calibrated_result(calibrated: Horizon | None) -> FrameResult:
    result = _result(0, Horizon(320, 180, 50.0, 50.0))
    if calibrated is not None:
        result.message["calibrated"] = _line_message(calibrated)
        result.message["mount"] = {
            "roll_deg": 0.25, "pitch_deg": -1.5, "roll_sd_deg": 0.8, "pitch_sd_deg": 0.9,
            "frames": 12, "status": "calibrating",
        }  # fmt: skip
    return result


def test_annotate_draws_the_calibrated_line_dashed_in_its_colour() -> None:
    image = np.full((180, 320, 3), 30, dtype=np.uint8)
    # Smoothed and raw at y = 50, calibrated at y = 120 (level), so they never overlap.
    drawn = annotate(image, _calibrated_result(Horizon(320, 180, 120.0, 120.0)))
    plain = annotate(image, _calibrated_result(None))
    # Right of the legend: dashes 8 px long with gaps of 8 (max(8, 320 / 40)) from x = 0.
    dashes, gaps = range(196, 320, 16), range(204, 320, 16)
    for x in dashes:
        assert tuple(drawn[119, x]) == tuple(drawn[120, x]) == CALIBRATED_COLOUR, x
    for x in gaps:  # the dashes' round caps reach in, faintly, from both sides
        assert (drawn[116:124, x, 2] < 128).all() and (drawn[116:124, x] == 30).any(), x
    assert (plain[100:140, 120:] == 30).all()  # no calibrated line, nothing drawn there
    # The smoothed line is where it was either way.
    assert (drawn[40:60, 120:] == plain[40:60, 120:]).all()
    assert SMOOTHED_COLOUR in {tuple(int(v) for v in pixel) for pixel in drawn[45:55, 250]}


def test_the_legend_names_the_calibrated_line_only_when_drawn() -> None:
    image = np.full((180, 320, 3), 30, dtype=np.uint8)
    drawn = annotate(image, _calibrated_result(Horizon(320, 180, 120.0, 120.0)))
    plain = annotate(image, _calibrated_result(None))

    def pink(part: np.ndarray) -> int:
        return int(np.all(part == CALIBRATED_COLOUR, axis=-1).sum())

    assert pink(drawn[130:, :100]) > 0 and pink(plain) == 0
    # A dashed entry's swatch has gaps between its first and last lit pixel; a solid one none.
    for dashed in (True, False):
        legend = np.zeros((90, 160, 3), dtype=np.uint8)
        draw_legend(legend, [LegendEntry("truth", TRUTH_COLOUR, dashed=dashed)])
        swatch = np.all(legend[:, :14] == TRUTH_COLOUR, axis=-1)  # the text starts at x = 16
        row = swatch[int(np.argmax(swatch.sum(axis=1)))]
        lit = np.flatnonzero(row)
        assert len(lit) >= 6 and row[lit[0] : lit[-1] + 1].all() == (not dashed)


def test_video_writer_pads_odd_sizes_to_even(tmp_path: Path) -> None:
    path = tmp_path / "odd.mp4"
    with VideoWriter(path, fps=25) as writer:
        for i in range(5):
            writer.write(np.full((91, 161, 3), 20 * i, dtype=np.uint8))
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert (stream.codec_context.width, stream.codec_context.height) == (162, 92)
        assert stream.codec_context.name == "h264"
        assert sum(1 for _ in container.decode(video=0)) == 5
    source = VideoFileSource(path)
    assert source.fps == pytest.approx(25.0)
    frames = list(source.frames())
    source.close()
    assert len(frames) == 5 and frames[0].image.shape == (92, 162, 3)


def test_video_writer_rejects_a_size_change(tmp_path: Path) -> None:
    writer = VideoWriter(tmp_path / "x.mp4", fps=10)
    writer.write(np.zeros((40, 60, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="60x40"):
        writer.write(np.zeros((42, 60, 3), dtype=np.uint8))
    writer.close()


def test_sources_refuse_what_they_cannot_read(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="no such video file"):
        open_source(str(tmp_path / "missing.mp4"))
    with pytest.raises(SourceError, match="no image files"):
        open_source(str(tmp_path))
    bogus = tmp_path / "bogus.mp4"
    bogus.write_bytes(b"not a video")
    with pytest.raises(SourceError, match="cannot open as a video"):
        open_source(str(bogus))
    with pytest.raises(SourceError, match="camera 9"):
        open_source("9")


def test_results_round_trip_through_jsonl(tmp_path: Path) -> None:
    results = [_result(0, Horizon(160, 90, 50.0, 40.0)), FrameResult(1, 1, "dropped", {"frame": 1})]
    path = write_results(tmp_path / "r.jsonl", results)
    back = read_results(path)
    assert [r.status for r in back] == ["ok", "dropped"]
    assert back[0].raw == results[0].raw and back[0].rtt_ms == 4.0
    assert back[1].seq == 1


def test_summary_percentiles() -> None:
    summary = StreamSummary(sent=4, answered=4, duration_s=2.0, rtt_ms=[1.0, 2.0, 3.0, 4.0])
    obj = summary.to_json()
    assert obj["latency_ms"]["p50"] == pytest.approx(2.5)
    assert obj["fps"] == 2.0
    assert obj["server_latency_ms"]["p50"] is None
    assert "answered 4" in summary.format()


def test_evaluate_scores_perfect_and_offset_estimates() -> None:
    truth = [Horizon(160, 90, 45.0 + i, 44.0) for i in range(6)]
    labels = [_label(i, h) for i, h in enumerate(truth)]
    perfect = evaluate([_result(i, h) for i, h in enumerate(truth)], labels)
    assert perfect["raw"]["auc"] == pytest.approx(1.0)
    assert perfect["raw"]["mse"] == pytest.approx(0.0)
    assert perfect["frames"] == 6 and perfect["missing"] == 0
    # 9 px off in a 90 px image is L_e = 0.1 everywhere.
    shifted = [Horizon(160, 90, h.y_left + 9, h.y_right + 9) for h in truth]
    # Results for an image twice the size are measured in the label's image.
    doubled = [h.resize(320, 180) for h in shifted]
    scores = evaluate([_result(i, h) for i, h in enumerate(doubled)], labels)
    assert scores["raw"]["mean_error"] == pytest.approx(0.1)
    assert scores["raw"]["auc"] == pytest.approx(horizon_auc([0.1] * 6))
    assert scores["raw"]["a_tv"] == pytest.approx(0.0, abs=1e-12)


def test_baselines_and_steadiness() -> None:
    truth = [Horizon(160, 90, 45.0, 45.0)] * 4
    labels = [_label(i, h) for i, h in enumerate(truth)]
    # The default intrinsics put the principal point at the centre: the mount prior is exact.
    assert baseline_scores(labels)["auc"] == pytest.approx(1.0)
    mean = baseline_scores(labels, offset=0.1, slope=0.0)
    assert mean["mean_error"] == pytest.approx(0.1)
    results = [_result(i, Horizon(160, 90, 45.0 + (i % 2), 45.0)) for i in range(4)]
    steady = steadiness(results)
    assert steady["frames"] == 4
    assert steady["raw"]["mean_abs_change_offset"] == pytest.approx(0.5 / 90)
    assert math.isclose(steady["roll_deg"]["std"], 0.0)


def test_latest_only_skips_what_a_slow_consumer_missed() -> None:
    produced = threading.Event()

    def camera() -> Iterator[Frame]:
        for index in range(50):
            yield Frame(index, np.zeros((2, 2, 3), dtype=np.uint8))
        produced.set()

    taken = []
    for frame in latest_only(camera()):
        taken.append(frame.index)
        produced.wait(timeout=10)  # the consumer is busy while the camera delivers everything
    # Whatever came first, the next frame handed out is the newest: everything between is skipped.
    assert taken[-1] == 49 and len(taken) <= 2


def test_latest_only_passes_errors_on() -> None:
    def broken() -> Iterator[Frame]:
        yield Frame(0, np.zeros((2, 2, 3), dtype=np.uint8))
        raise SourceError("camera unplugged")

    with pytest.raises(SourceError, match="unplugged"):
        for _ in latest_only(broken()):
            pass
