"""How the client's pipelining window trades throughput for latency (``horizon stream --window``).

Starts ``horizon serve`` with a model, streams the same frames with windows 1, 2, 4 and 8 (drop
policy ``none``: every frame answered), and prints frames/s and round-trip latency side by side. Run:

    .venv/bin/python bench/client_window.py --model models/default.onnx --source CLIP_OR_FOLDER
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

from clients.session import SessionOptions, StreamSession
from clients.sources import Frame, open_source
from service.process import ServiceProcess


def load_frames(source: str, count: int) -> list[Frame]:
    opened = open_source(source)
    try:
        return list(itertools.islice(opened.frames(), count))
    finally:
        opened.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--model", type=Path, default=Path("models/default.onnx"))
    parser.add_argument("--source", required=True, help="video file or folder of images")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--windows", default="1,2,4,8")
    parser.add_argument("--repeats", type=int, default=2, help="runs per window (best kept)")
    parser.add_argument("--threads", type=int, default=0, help="onnxruntime threads")
    parser.add_argument("--json", type=Path, help="also write the table as JSON")
    args = parser.parse_args()
    frames = load_frames(args.source, args.frames)
    rows = []
    with ServiceProcess(
        args.model, log_path=Path("runs/bench_client_window.log"), threads=args.threads
    ) as service:
        StreamSession(SessionOptions(url=service.ws_url, drop_policy="none")).run(frames[:10])
        for window in (int(w) for w in args.windows.split(",")):
            best = None
            for _ in range(args.repeats):
                options = SessionOptions(url=service.ws_url, window=window, drop_policy="none")
                summary = StreamSession(options).run(frames).to_json()
                if best is None or summary["fps"] > best["fps"]:
                    best = summary
            assert best is not None
            rows.append({"window": window, **best})
    print(f"{len(frames)} frames of {args.source}, model {args.model}")
    print(f"{'window':>6} {'frames/s':>9} {'p50 ms':>8} {'p95 ms':>8} {'model p50 ms':>13}")
    base = rows[0]["fps"]
    for row in rows:
        print(
            f"{row['window']:>6} {row['fps']:>9.1f} {row['latency_ms']['p50']:>8.1f} "
            f"{row['latency_ms']['p95']:>8.1f} {row['server_latency_ms']['p50']:>13.1f}"
            f"   ({row['fps'] / base:.2f}x window {rows[0]['window']})"
        )
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
