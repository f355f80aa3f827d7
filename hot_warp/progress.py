"""Progress bars for long work: one library (tqdm) for every command, with rate and ETA on a terminal.

A bar is drawn on stderr only when stderr is a terminal; it is silent when output goes to a file or a pipe, after
:func:`set_quiet` (every command's ``--quiet``, through :class:`hot_warp.cli.ArgumentParser`) or with
``HOT_WARP_QUIET=1``. Bars vanish when done (``leave=False``), so a command's own summary lines stay the record.

Usage::

    from hot_warp.progress import progress

    for clip in progress(range(n), desc="render", unit="frame"):
        ...
    with progress(total=steps, desc="hold test", unit="step") as bar:
        bar.update(1)
"""

from __future__ import annotations

import argparse
import os
import sys

from tqdm import tqdm

_quiet = False


def set_quiet(quiet: bool = True) -> None:
    """Silence (or re-enable) every progress bar of this process."""
    global _quiet
    _quiet = bool(quiet)


class QuietAction(argparse.Action):
    """An argparse ``--quiet`` flag that silences the bars as soon as it is parsed (also before a subcommand, whose
    own default would overwrite a plain ``store_true``). Every :class:`hot_warp.cli.ArgumentParser` has one; a bench
    script's plain parser adds it with ``p.add_argument("--quiet", action=QuietAction, help=...)``."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=False, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, True)
        set_quiet(True)


def enabled(file=None) -> bool:
    """Whether a bar would be drawn now on ``file`` (default: stderr): it is a terminal and nothing asked for quiet."""
    if _quiet or os.environ.get("HOT_WARP_QUIET", "") not in ("", "0"):
        return False
    try:
        return (file or sys.stderr).isatty()
    except (AttributeError, ValueError):  # a replaced or closed stream
        return False


def progress(iterable=None, total: int | None = None, desc: str | None = None, unit: str = "it", **kwargs) -> tqdm:
    """A tqdm bar over ``iterable`` (or a manual one of ``total`` steps), disabled unless :func:`enabled`.

    Args:
        iterable: what to iterate over; None for a bar advanced by ``bar.update(n)``.
        total: the number of steps [-] (default: ``len(iterable)`` where it has one).
        desc: the label in front of the bar.
        unit: what one step is (``clip``, ``frame``, ``iter``), shown in the rate.
        kwargs: passed to ``tqdm`` (``leave``, ``unit_scale``, ``postfix``, ``file``: default stderr, ...);
            ``disable=True`` turns this bar off, ``disable=False`` still leaves it off where :func:`enabled` is False.
    """
    file = kwargs.pop("file", None) or sys.stderr
    kwargs.setdefault("leave", False)
    kwargs.setdefault("dynamic_ncols", True)
    kwargs["disable"] = bool(kwargs.get("disable", False)) or not enabled(file)
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=file, **kwargs)


def write(message: str, file=None) -> None:
    """Print ``message`` on its own line above any open bar (stderr by default), so bar and log lines do not mix."""
    tqdm.write(message, file=file or sys.stderr)
