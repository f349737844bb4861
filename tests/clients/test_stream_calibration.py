"""``horizon stream`` and the service's mount estimate: the options it sends, what it shows."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest
from live_service import ServiceProcess, read_jsonl

from clients.evaluation import steadiness
from clients.plot import estimates
from clients.results import read_results
from clients.stream import build_parser, calibration_option, format_mount, main


def test_calibration_options_from_the_command_line() -> None:
    parse = build_parser().parse_args
    assert calibration_option(parse(["src"])) is None
    assert calibration_option(parse(["src", "--no-calibration"])) == {"enabled": False}
    assert calibration_option(
        parse(["src", "--mount", "1.5,-2", "--calibration-time-constant", "80"])
    ) == {"time_constant_frames": 80.0, "mount": {"roll_deg": 1.5, "pitch_deg": -2.0}}
    assert calibration_option(parse(["src", "--no-edges"])) == {"edges": False}
    assert calibration_option(parse(["src", "--no-motion"])) == {"motion": False}
    with pytest.raises(SystemExit):
        parse(["src", "--mount", "1"])


def test_stream_shows_the_mount_and_plots_the_calibrated_line(
    service: ServiceProcess,
    image_folder: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    jsonl, plot, summary = tmp_path / "r.jsonl", tmp_path / "p.png", tmp_path / "s.json"
    argv = [str(image_folder), "--url", service.ws_url, "--jsonl", str(jsonl), "--quiet"]
    argv += ["--plot", str(plot), "--summary-json", str(summary), "--mount", "0.5,-1,0.3"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    rows = read_jsonl(jsonl)
    last = rows[-1]
    assert last["mount"]["frames"] == len(rows)
    assert f"mount: {format_mount(last)}" in printed
    assert json.loads(summary.read_text())["mount"] == last["mount"]
    results = read_results(jsonl)
    assert set(estimates(results)) == {"raw", "smoothed", "calibrated"}
    assert "calibrated" in steadiness(results)
    picture = cv2.imread(str(plot))
    assert picture is not None

    off = tmp_path / "off.jsonl"
    argv = [str(image_folder), "--url", service.ws_url, "--jsonl", str(off), "--quiet"]
    assert main([*argv, "--no-calibration"]) == 0
    assert all("calibrated" not in r and "mount" not in r for r in read_jsonl(off))
    assert set(estimates(read_results(off))) == {"raw", "smoothed"}
