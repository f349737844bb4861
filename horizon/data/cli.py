"""``horizon data``: build and inspect datasets (kitti, kitti-odometry, yud, synth, rotate, crop, preview).

Each subcommand's module is imported only when it runs, and exposes ``configure_parser(parser)`` and
``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from horizon.data.labels import DatasetError

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "kitti": ("horizon.data.kitti", "build KITTI Horizon from KITTI raw drives"),
    "kitti-odometry": (
        "horizon.data.kitti_odometry",
        "build horizon sequences from KITTI odometry sequences and their raw OXTS",
    ),
    "yud": ("horizon.data.yud", "convert the York Urban Database"),
    "synth": ("horizon.data.synth", "render synthetic driving videos with exact labels"),
    "rotate": ("horizon.data.rotation", "make virtually rotated sequences from a dataset"),
    "crop": ("horizon.data.crop", "centre-crop a dataset to another aspect ratio (e.g. 16:9)"),
    "preview": ("horizon.data.preview", "draw a grid of labelled frames"),
}


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: horizon data {" + ",".join(SUBCOMMANDS) + "} [options]\n")
        for name, (_, help_) in SUBCOMMANDS.items():
            print(f"  {name.ljust(15)} {help_}")
        return 0
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(
            f"horizon data: unknown subcommand {name!r} (expected one of {list(SUBCOMMANDS)})",
            file=sys.stderr,
        )
        return 2
    module_name, help_ = SUBCOMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name != module_name:
            raise
        print(
            f"horizon data {name}: not available in this build ({module_name} is missing)",
            file=sys.stderr,
        )
        return 2
    parser = argparse.ArgumentParser(prog=f"horizon data {name}", description=help_)
    module.configure_parser(parser)
    parsed = parser.parse_args(rest)
    try:
        return int(module.run(parsed) or 0)
    except DatasetError as exc:
        print(f"horizon data {name}: error: {exc}", file=sys.stderr)
        return 1
