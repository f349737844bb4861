"""``docs/results/campaign_files.py``: a superseded campaign file from the tree, a copy, or git."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest


@pytest.fixture
def campaign_files(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/campaign_files.py")


def _put(path: Path, data: bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def test_the_tree_comes_first_then_a_recovered_copy(
    campaign_files: ModuleType, tmp_path: Path
) -> None:
    root, out = tmp_path / "repo", tmp_path / "recovered"
    copy = _put(out / "stage1_default.onnx", b"copy")
    assert campaign_files.recover("stage1_default.onnx", root=root, out=out) == copy
    in_tree = _put(root / "models/campaign/stage1_default.onnx", b"tree")
    assert campaign_files.recover("stage1_default.onnx", root=root, out=out) == in_tree


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_a_file_that_left_the_tree_comes_back_from_its_commit(
    campaign_files: ModuleType, tmp_path: Path
) -> None:
    root = tmp_path / "repo"
    _put(root / "models/campaign/old.onnx", b"\x00weights\xff")

    def git(*args: str) -> str:
        command = ["git", "-C", str(root), "-c", "user.name=t", "-c", "user.email=t@t", *args]
        return subprocess.run(command, check=True, capture_output=True, text=True).stdout

    git("init", "-q")
    git("add", ".")
    git("commit", "-q", "-m", "campaign")
    commit = git("rev-parse", "HEAD").strip()
    git("rm", "-q", "models/campaign/old.onnx")
    git("commit", "-q", "-m", "lean tree")
    got = campaign_files.recover("old.onnx", root=root, commit=commit)
    assert got == root / "runs/recovered/old.onnx"
    assert got.read_bytes() == b"\x00weights\xff"
    assert not list(got.parent.glob(".*.partial"))
    with pytest.raises(campaign_files.CampaignFileError, match="does not exist"):
        campaign_files.recover("never.onnx", root=root, commit=commit)


def test_without_git_the_error_names_every_place_tried(
    campaign_files: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root, out = tmp_path / "repo", tmp_path / "recovered"
    root.mkdir()
    with pytest.raises(campaign_files.CampaignFileError) as caught:
        campaign_files.recover(
            "stage1_single.onnx", root=root, out=out, git=str(tmp_path / "no-git")
        )
    message = str(caught.value)
    assert str(root / "models/campaign/stage1_single.onnx") in message
    assert str(out / "stage1_single.onnx") in message
    assert "git show 20d642f03c55:models/campaign/stage1_single.onnx" in message
    assert "git could not run" in message
    assert not (out / "stage1_single.onnx").exists() and not list(out.glob(".*"))
    with pytest.raises(campaign_files.CampaignFileError, match="no folders"):
        campaign_files.recover("../default.onnx", root=root, out=out)
    # the command line: 1 and the message on stderr (this tmp root is no git repository)
    assert campaign_files.main(["../x.onnx"]) == 1
    assert "no folders" in capsys.readouterr().err
