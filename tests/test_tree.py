"""The clone a newcomer downloads stays lean (issue 32): tracked files at most 60 MB, and
``models/`` holds only what is served, each served file described by the model card."""

from __future__ import annotations

import hashlib
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIMIT_BYTES = 60_000_000
# what `horizon serve`, `make demo` and the tests load, with the export metadata beside each
SERVED = {"default.onnx", "default_int8.onnx", "single.onnx"}


def _tracked() -> list[Path]:
    try:
        listed = subprocess.run(
            ["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / name for name in listed.decode().split("\0") if name]


def test_tracked_files_fit_the_limit() -> None:
    sizes = {path: path.stat().st_size for path in _tracked() if path.is_file()}
    total = sum(sizes.values())
    largest = sorted(sizes, key=sizes.__getitem__, reverse=True)[:5]
    detail = ", ".join(f"{p.relative_to(ROOT)} {sizes[p] / 1e6:.1f} MB" for p in largest)
    assert total <= LIMIT_BYTES, f"tracked files {total / 1e6:.1f} MB > 60 MB; largest: {detail}"


def test_models_holds_only_served_files() -> None:
    models = {p.name for p in _tracked() if p.parent == ROOT / "models"}
    assert not any(p.parent.parent == ROOT / "models" for p in _tracked()), "no subfolders"
    onnx = {name for name in models if name.endswith(".onnx")}
    assert onnx == SERVED
    metadata = {name for name in models if name.endswith(".export.json")}
    assert metadata <= {f"{Path(name).stem}.export.json" for name in SERVED}
    assert models - onnx - metadata == {"MODEL_CARD.md"}


def test_the_model_card_gives_each_served_file_its_checksum() -> None:
    card = (ROOT / "models" / "MODEL_CARD.md").read_text()
    for name in sorted(SERVED):
        digest = hashlib.sha256((ROOT / "models" / name).read_bytes()).hexdigest()
        row = re.search(rf"^\| `models/{re.escape(name)}` \|.*$", card, re.MULTILINE)
        assert row, f"the card's file table has no row for models/{name}"
        assert digest in row.group(0), f"models/{name}: the card's sha256 is not the file's"
