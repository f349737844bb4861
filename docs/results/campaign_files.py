"""Recover a superseded campaign model file (``models/campaign/NAME``) that left the tree (issue 32).

Only the served files stay in ``models/``; every file the campaign superseded can still be had from
commit ``20d642f03c55``, the last one that holds all of ``models/campaign/``. This script finds one,
in this order, and prints its path on stdout (so a script can write
``STAGE1=$(python docs/results/campaign_files.py stage1_default.onnx)``):

1. ``models/campaign/NAME``, if it is still in the tree;
2. ``OUT/NAME``, a copy recovered earlier (``OUT`` defaults to ``runs/recovered/``, ignored by git);
3. ``git show 20d642f03c55:models/campaign/NAME``, written to ``OUT/NAME``;

else it exits 1 naming what it tried (a copy of the file put at 1 or 2 by hand is enough; git is
not needed then)::

    .venv/bin/python docs/results/campaign_files.py stage1_default.onnx [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

COMMIT = "20d642f03c55"
CAMPAIGN = Path("models/campaign")
ROOT = Path(__file__).resolve().parents[2]


class CampaignFileError(RuntimeError):
    """A campaign file is in none of the places tried; the message lists them."""


def recover(
    name: str,
    *,
    root: Path = ROOT,
    out: Path | None = None,
    commit: str = COMMIT,
    git: str = "git",
) -> Path:
    """The path of campaign file ``name``, recovering it from git into ``out`` when needed.

    Args:
        name: a file name of ``models/campaign/`` (``stage1_default.onnx``), no folders.
        root: the repository root.
        out: where recovered copies go; ``root/runs/recovered`` by default.
        commit: the commit that still holds the file.
        git: the git executable.

    Returns:
        ``root/models/campaign/name`` if present, else ``out/name``.

    Raises:
        CampaignFileError: the name is not a plain file name, or the file is in none of the places.
    """
    if not name or Path(name).name != name or name in {".", ".."}:
        raise CampaignFileError(f"{name!r}: give a file name of models/campaign/, no folders")
    out = root / "runs" / "recovered" if out is None else out
    in_tree = root / CAMPAIGN / name
    if in_tree.is_file():
        return in_tree
    copy = out / name
    if copy.is_file():
        return copy
    source = f"{commit}:{CAMPAIGN.as_posix()}/{name}"
    why = _git_show(git, root, source, copy)
    if why is None:
        return copy
    raise CampaignFileError(
        f"{name}: not found. Tried {in_tree} (absent), {copy} (absent) and "
        f"`git show {source}` in {root} ({why}). Put a copy at {copy}, or run from a clone "
        f"whose history holds commit {commit}."
    )


def _git_show(git: str, root: Path, source: str, dest: Path) -> str | None:
    """Write ``git show source`` to ``dest`` atomically; ``None`` on success, else why not."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    partial = dest.with_name(f".{dest.name}.partial")
    try:
        with partial.open("wb") as sink:
            done = subprocess.run(
                [git, "-C", str(root), "show", source],
                stdout=sink,
                stderr=subprocess.PIPE,
                check=False,
            )
    except OSError as error:  # no git executable
        partial.unlink(missing_ok=True)
        return f"git could not run: {error.strerror or error}"
    if done.returncode != 0:
        partial.unlink(missing_ok=True)
        message = done.stderr.decode(errors="replace").strip().splitlines()
        return message[-1] if message else f"git exited {done.returncode}"
    os.replace(partial, dest)
    return None


def main(argv: list[str] | None = None) -> int:
    """Print the recovered file's path; 1 with the places tried when there is none."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", help="a file name of models/campaign/, e.g. stage1_default.onnx")
    parser.add_argument("--out", type=Path, default=None, help="default: runs/recovered/")
    parser.add_argument("--commit", default=COMMIT, help=f"default: {COMMIT}")
    args = parser.parse_args(argv)
    try:
        path = recover(args.name, out=args.out, commit=args.commit)
    except CampaignFileError as error:
        print(f"campaign_files: {error}", file=sys.stderr)
        return 1
    print(_shown(path))
    return 0


def _shown(path: Path) -> str:
    """``path`` relative to the working folder when inside it (as the scripts write paths)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


if __name__ == "__main__":
    sys.exit(main())
