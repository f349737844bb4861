"""Soak: 8 streams x 10 Hz for 10 minutes against a real ``horizon serve``; memory must stay flat.

Usage (from the repository root)::

    .venv/bin/python bench/soak.py [--model models/default.onnx] [--streams 8] [--rate 10] \\
        [--minutes 10] [--warmup-s 60] --json runs/load/soak.json --png runs/load/soak.png

It is one long case of ``bench/load.py`` (same frames, open loop, ``drop_policy`` latest, RSS of
the server sampled every 0.5 s). It checks, and prints PASS or FAIL for each:

* RSS after the warm-up stays within 10 % of its value at the end of the warm-up;
* no ``error`` answers and no dropped connections;
* every frame sent is accounted for: answered or dropped, none unanswered.

Latency p50/p95/p99 is reported per minute (and the engine's own speed before and after, in this
process, as in ``bench/load.py``).
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("bench_load", HERE / "load.py")
assert _spec is not None and _spec.loader is not None
load = importlib.util.module_from_spec(_spec)
sys.modules["bench_load"] = load
_spec.loader.exec_module(load)


def per_minute(series: list[tuple[float, float]]) -> list[dict[str, float]]:
    minutes: dict[int, list[float]] = {}
    for t, value in series:
        minutes.setdefault(int(t // 60), []).append(value)
    rows = []
    for minute in sorted(minutes):
        q = np.percentile(minutes[minute], [50, 95, 99])
        rows.append(
            {
                "minute": minute,
                "answers": len(minutes[minute]),
                "p50": float(q[0]),
                "p95": float(q[1]),
                "p99": float(q[2]),
            }
        )
    return rows


def verdicts(case: dict[str, Any], warmup_s: float) -> dict[str, Any]:
    rss = [(t, v) for t, v in case["rss_mib"] if t >= warmup_s]
    baseline = rss[0][1] if rss else float("nan")
    peak = max(v for _, v in rss) if rss else float("nan")
    return {
        "rss_after_warmup_mib": baseline,
        "rss_peak_after_warmup_mib": peak,
        "rss_final_mib": rss[-1][1] if rss else float("nan"),
        "rss_growth_fraction": peak / baseline - 1.0 if rss else float("nan"),
        "rss_flat_within_10_percent": bool(rss) and peak <= 1.10 * baseline,
        "no_errors": case["errors"] == 0,
        "all_accounted": case["unanswered"] == 0,
    }


def plot(case: dict[str, Any], minutes: list[dict[str, float]], title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    series = case["latency_series"]
    if series:
        t, v = zip(*series, strict=True)
        top.scatter(t, v, s=1, alpha=0.25, color="tab:blue", label="answers")
    centres = [60 * m["minute"] + 30 for m in minutes]
    for key, colour in (("p50", "black"), ("p95", "tab:orange"), ("p99", "tab:red")):
        top.plot(centres, [m[key] for m in minutes], color=colour, marker="o", label=key)
    top.set_yscale("log")
    top.set_ylabel("latency send -> answer (ms)")
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    t, v = zip(*case["rss_mib"], strict=True)
    bottom.plot(t, v, color="tab:green")
    bottom.set_ylabel("server RSS (MiB)")
    bottom.set_xlabel("seconds")
    bottom.grid(alpha=0.3)
    figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, default=Path("models/default.onnx"))
    parser.add_argument("--streams", type=int, default=8)
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--warmup-s", type=float, default=60.0)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--png", type=Path)
    args = parser.parse_args()

    frames, source = load.load_frames(50, 90)
    engine_before = load.engine_best(args.model, args.threads, (1, 8), 1.0)
    log = load.REPO / "runs" / "load" / "soak-server.log"
    with load.ServiceProcess(args.model, log_path=log, threads=args.threads) as service:
        assert service.process is not None
        case = asyncio.run(
            load.run_case(
                service.ws_url,
                frames,
                args.streams,
                args.rate,
                60.0 * args.minutes,
                "latest",
                service.process.pid,
            )
        )
    engine_after = load.engine_best(args.model, args.threads, (1, 8), 1.0)
    minutes = per_minute(case["latency_series"])
    checks = verdicts(case, args.warmup_s)
    title = (
        f"soak: {args.streams} streams x {args.rate:g} Hz, {args.minutes:g} min, "
        f"{args.model.name}; {case['answered']} answered, {case['dropped']} dropped, "
        f"{case['errors']} errors; RSS growth after warm-up "
        f"{100 * checks['rss_growth_fraction']:.1f} %"
    )
    print(f"frames: {source}")
    print(title)
    for row in minutes:
        print(
            f"  minute {row['minute']:>2}: {row['answers']} answers, p50/p95/p99 "
            f"{row['p50']:.0f}/{row['p95']:.0f}/{row['p99']:.0f} ms"
        )
    for name, value in checks.items():
        if isinstance(value, bool):
            print(f"  {'PASS' if value else 'FAIL'}: {name}")
    print(
        f"  RSS {checks['rss_after_warmup_mib']:.0f} MiB after warm-up, peak "
        f"{checks['rss_peak_after_warmup_mib']:.0f}, final {checks['rss_final_mib']:.0f}; "
        f"load average {case['load_average_before']} -> {case['load_average_after']}; "
        f"server CPU {1e3 * (case['server_cpu_s_per_answered'] or 0):.1f} ms per answered frame; "
        f"engine best {engine_before['best_fps']:.0f} / {engine_after['best_fps']:.0f} "
        f"frames/s before / after"
    )
    result = {
        "frames": source,
        "model": str(args.model),
        "case": case,
        "per_minute": minutes,
        "checks": checks,
        "engine_before": engine_before,
        "engine_after": engine_after,
        "title": title,
    }
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    if args.png:
        plot(case, minutes, title, args.png)


if __name__ == "__main__":
    main()
