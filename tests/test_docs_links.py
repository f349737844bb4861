"""Every relative link of the README, the model card and the docs they lead to names a file."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [
    "README.md",
    "models/MODEL_CARD.md",
    "docs/conventions.md",
    "docs/training.md",
    "docs/contributing.md",
    "docs/service_usage.md",
    "docs/data.md",
    "docs/engine.md",
    "docs/results/campaign.md",
    "docs/results/before_issue32.md",
]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def broken_links(page: Path) -> list[str]:
    """The relative link targets in ``page`` (markdown ``[text](target)``) that name no file."""
    broken = []
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL or an anchor in the same page
        path = target.split("#", 1)[0]
        if not (page.parent / path).exists():
            broken.append(target)
    return broken


@pytest.mark.parametrize("name", PAGES)
def test_every_relative_link_resolves(name: str) -> None:
    page = ROOT / name
    assert broken_links(page) == [], f"{name}: links to nothing"
