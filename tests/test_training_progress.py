"""The training bar is drawn on a terminal only: a redirected run writes plain lines (issue 32)."""

from __future__ import annotations

import io
import sys

import pytest

from horizon.training.trainer import epoch_bar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _draw(stream: io.StringIO, monkeypatch: pytest.MonkeyPatch, *, quiet: bool = False) -> str:
    monkeypatch.setattr(sys, "stderr", stream)
    bar = epoch_bar(4, 0, "epoch 1/1", quiet=quiet)
    for _ in range(4):
        bar.update(1)
    bar.close()
    return stream.getvalue()


def test_a_redirected_stderr_gets_no_carriage_returns(monkeypatch: pytest.MonkeyPatch) -> None:
    assert "\r" not in _draw(io.StringIO(), monkeypatch)


def test_a_terminal_gets_the_bar_unless_quiet(monkeypatch: pytest.MonkeyPatch) -> None:
    drawn = _draw(_Terminal(), monkeypatch)
    assert "\r" in drawn and "epoch 1/1" in drawn
    assert _draw(_Terminal(), monkeypatch, quiet=True) == ""
