"""Progress bars (hot_warp.progress): drawn on a terminal only, silenced by --quiet or HOT_WARP_QUIET."""

import io

import pytest

from hot_warp import progress as prog
from hot_warp.cli import ArgumentParser


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def terminal(monkeypatch):
    monkeypatch.delenv("HOT_WARP_QUIET", raising=False)
    monkeypatch.setattr(prog, "_quiet", False)
    return _Terminal()


def test_a_bar_on_a_terminal_shows_rate_and_eta(terminal):
    assert sum(prog.progress(range(5), desc="work", unit="clip", mininterval=0, file=terminal)) == 10
    out = terminal.getvalue()
    assert "work" in out and "clip/s" in out and "<" in out  # "elapsed<remaining, rate"


def test_no_bar_when_output_is_not_a_terminal(terminal):
    err = io.StringIO()
    assert list(prog.progress(range(3), desc="work", file=err)) == [0, 1, 2]
    assert err.getvalue() == ""


def test_quiet_flag_and_environment_silence_the_bars(terminal, monkeypatch):
    monkeypatch.setenv("HOT_WARP_QUIET", "1")
    list(prog.progress(range(3), desc="env", file=terminal))
    monkeypatch.delenv("HOT_WARP_QUIET")
    p = ArgumentParser(prog="x")
    sub = p.add_subparsers(dest="cmd")
    sub.add_parser("run")
    args = p.parse_args(["--quiet", "run"])  # before a subcommand, whose own default must not undo it
    assert args.cmd == "run" and not prog.enabled(terminal)
    list(prog.progress(range(3), desc="flag", file=terminal))
    assert terminal.getvalue() == ""
