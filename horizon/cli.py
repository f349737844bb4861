"""The ``horizon`` command: one verb per capability, each implemented in its own module.

Verbs are imported only when run, so ``horizon serve`` never imports torch and ``horizon --help``
is instant. Each verb module exposes ``main(argv: list[str]) -> int`` with its own argparse parser.
"""

from __future__ import annotations

import importlib
import sys

# verb -> (module with main(argv), one-line help)
VERBS: dict[str, tuple[str, str]] = {
    "data": ("horizon.data.cli", "build datasets: kitti, yud, synth, rotate, preview"),
    "models": ("horizon.models.cli", "list model presets with parameters and GFLOPs"),
    "train": ("horizon.training", "train a preset on one or more datasets"),
    "validate": ("horizon.training.scoring", "score checkpoints as training validates epochs"),
    "evaluate": ("horizon.evaluation", "evaluate a checkpoint or ONNX model against baselines"),
    "export": ("model_export.cli", "export a checkpoint to ONNX (and a Triton repository)"),
    "serve": ("service.cli", "run the streaming horizon service"),
    "stream": ("clients.stream", "stream a video, folder or camera to the service"),
    "image": ("clients.image", "send one image to the service's REST endpoint"),
    "demo": ("clients.demo", "run the end-to-end demo (synthetic drive, dashcam clip, KITTI)"),
}


def _usage() -> str:
    width = max(len(v) for v in VERBS)
    lines = [
        "usage: horizon <verb> [options]",
        "",
        "Temporally consistent horizon lines and camera pose from video.",
        "",
        "verbs:",
    ]
    lines += [f"  {verb.ljust(width)}  {help_}" for verb, (_, help_) in VERBS.items()]
    lines += ["", "Run 'horizon <verb> --help' for a verb's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if args[0] in ("-V", "--version"):
        from horizon import __version__

        print(__version__)
        return 0
    verb, rest = args[0], args[1:]
    if verb not in VERBS:
        print(f"horizon: unknown verb {verb!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(VERBS[verb][0])
    result = module.main(rest)
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
