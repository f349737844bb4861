"""``bench/load.py`` itself, in miniature: synthetic frames when ``../shared`` is absent, every frame
accounted for, the engine timed beside (no timing is asserted)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

from service.process import ServiceProcess

pytestmark = pytest.mark.slow


@pytest.fixture
def bench(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, load_script: Callable[[str], ModuleType]
) -> ModuleType:
    """``bench/load.py`` on synthetic frames (KITTI's taken away)."""
    module = load_script("bench/load.py")
    monkeypatch.setattr(module, "KITTI_FRAMES", tmp_path / "absent")
    return module


def test_the_load_benchmark_runs_on_synthetic_frames(
    toy_models: dict[str, Path], bench: ModuleType
) -> None:
    frames, source = bench.load_frames(3, 80)
    assert len(frames) == 3 and source.startswith("synthetic")
    engine = bench.engine_best(toy_models["temporal"], 1, (1, 2), 0.05, paced_calls=2)
    assert engine["best_fps"] > 0 and engine["paced_batch1_ms_median"] > 0
    for batch in engine["per_batch"].values():  # the fastest call is never slower than the mean
        assert batch["fps_best"] >= batch["fps_sustained"] > 0
    assert engine["sustained_fps"] == max(b["fps_sustained"] for b in engine["per_batch"].values())
    with ServiceProcess(toy_models["temporal"]) as service:
        assert service.process is not None
        case = asyncio.run(
            bench.run_case(service.ws_url, frames, 2, 10.0, 1.0, "latest", service.process.pid)
        )
    assert case["sent"] == 20
    assert case["answered"] + case["dropped"] + case["errors"] == case["sent"]
    assert case["unanswered"] == 0 and case["errors"] == 0
    assert case["rss_mib"] and case["server_cpu_s_per_answered"] is not None
    assert set(case["server_parts_mean_ms"]) == {"queued", "decode", "model", "answer"}


def test_each_variant_is_set_beside_the_engine_of_the_model_it_serves(
    toy_models: dict[str, Path], bench: ModuleType, tmp_path: Path
) -> None:
    other = toy_models["stateless"]
    results = bench.main(
        [
            "--model", str(toy_models["temporal"]), "--streams", "1", "--seconds", "0.5",
            "--frames", "2", "--threads", "1", "--variant", "main:",
            "--variant", f"other:MODEL={other}", "--json", str(tmp_path / "load.json"),
        ]
    )  # fmt: skip
    beside = {case["variant"]: case["engine_beside"]["model"] for case in results["cases"]}
    assert beside == {
        "main": str(toy_models["temporal"].resolve()),
        "other": str(other.resolve()),
    }
