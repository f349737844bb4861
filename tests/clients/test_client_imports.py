"""The clients (and the demo driving them) never import torch or the training code."""

from __future__ import annotations

import subprocess
import sys

MODULES = (
    "clients.stream",
    "clients.image",
    "clients.session",
    "clients.sources",
    "clients.annotate",
    "clients.plot",
    "clients.evaluation",
    "clients.demo",
    "clients.lanes",
    "horizon.data.synth",  # what the demo imports when it runs
    "horizon.data.kitti",
)


def test_clients_do_not_import_torch() -> None:
    code = (
        "import importlib, sys\n"
        f"for name in {MODULES!r}:\n"
        "    importlib.import_module(name)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'torch'"
        " or m.startswith(('horizon.models', 'horizon.training', 'horizon.evaluation')))\n"
        "print(','.join(bad))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == ""
