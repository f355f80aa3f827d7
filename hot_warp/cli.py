"""One error path for every command line (``python -m hot_warp.<verb>``, ``hot_warp.hop``, ``hot_warp.assets``).

A bad file, argument or mismatch ends a command with one line ``error: ...`` on stderr, naming the file and the
field or argument, and exit code 2; ``--debug`` anywhere on the command line (or ``HOT_WARP_DEBUG=1``) shows the
traceback instead. A command raises :class:`UserError` (or lets through the ``ValueError`` / ``OSError`` that the
loaders raise naming their file), and its ``__main__`` runs it through :func:`run_cli`. :func:`output_dir` gives a
command a temporary folder that replaces its output only once complete, so a failure leaves nothing behind.

Usage::

    def main(argv=None) -> int:
        p = ArgumentParser(prog="python -m hot_warp.verb", description=__doc__)
        ...
        with output_dir(args.out) as tmp:
            write_everything_into(tmp)
        return 0

    if __name__ == "__main__":
        sys.exit(run_cli(main))
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import json
import os
import shutil
import sys
import tempfile
import traceback
import zipfile

from .assets.errors import AssetError
from .progress import QuietAction

EXIT_USER_ERROR = 2
"""Exit code of a user error (argparse's code for a bad argument)."""


class UserError(SystemExit):
    """A bad file, argument or mismatch: ``str()`` is one line naming the file and the field or argument.

    A ``SystemExit``, so that no ``except Exception`` on the way swallows it and a command called without
    :func:`run_cli` still ends with the message and no traceback (exit code 1 there).
    """


USER_ERRORS: tuple[type[BaseException], ...] = (UserError, AssetError, ValueError, OSError, EOFError, zipfile.BadZipFile)
"""What :func:`run_cli` reports as one line: the loaders (clips, grasps, assets, checkpoints) raise these naming
their file. Anything else is a bug and keeps its traceback."""


def one_line(e: BaseException | str) -> str:
    """The first non-empty line of an exception's message (its type name if it has none), without ``error:``."""
    text = e if isinstance(e, str) else str(e)
    lines = [s.strip() for s in text.strip().splitlines() if s.strip()]
    line = lines[0] if lines else type(e).__name__
    return line[len("error:"):].strip() if line.startswith("error:") else line


def run_cli(main, argv: list[str] | None = None, errors: tuple[type[BaseException], ...] = ()) -> int:
    """Run ``main(argv)`` and return its exit code; a user error (:data:`USER_ERRORS`, ``errors``, or a
    ``SystemExit`` with a message) is printed as one ``error:`` line on stderr and returns 2.

    ``--debug`` is taken out of ``argv`` (wherever it is) and makes an error print its traceback first.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("HOT_WARP_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]
    try:
        return int(main(argv) or 0)
    except SystemExit as e:
        if not isinstance(e, UserError) and (e.code is None or isinstance(e.code, int)):
            raise  # sys.exit(n), argparse's --help and its one-line usage errors
        if debug:
            traceback.print_exc()
        print(f"error: {one_line(e)}", file=sys.stderr, flush=True)
        return EXIT_USER_ERROR
    except (*USER_ERRORS, *errors) as e:
        if debug:
            traceback.print_exc()
        print(f"error: {one_line(e)}", file=sys.stderr, flush=True)
        return EXIT_USER_ERROR


class DocFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Help with the module docstring as written and every option's default."""


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` with a ``--debug`` flag (read by :func:`run_cli`), a ``--quiet`` flag (no
    progress bars, :mod:`hot_warp.progress`) and one-line usage errors: ``error: PROG: MESSAGE`` and exit code 2,
    without the usage block (``--help`` prints that)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)
        self.add_argument("--debug", action="store_true", help="on an error, show its traceback")
        self.add_argument("--quiet", action=QuietAction, help="no progress bars (they are drawn only on a terminal)")

    def error(self, message: str):
        self.exit(EXIT_USER_ERROR, f"error: {self.prog}: {one_line(message)} (--help for usage)\n")


def rollout_parser(doc: str, skill: str, clips: int, num_envs: int) -> argparse.ArgumentParser:
    """The parser of a script that rolls a checkpoint out on the first test clips of one skill (bench/diag): its
    description the first paragraph of ``doc``, the options every such script takes."""
    p = argparse.ArgumentParser(description=doc.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--checkpoint", required=True, help=f"a {skill} teacher's model_N.pt (its run's config.json beside it)")
    p.add_argument("--data", required=True, help=f"dataset folder whose test split has {skill} clips")
    p.add_argument("--clips", type=int, default=clips, help=f"first N {skill} clips of the split")
    p.add_argument("--seeds", type=int, default=1, help="rollouts per clip (no perturbation: seeds differ only by batch)")
    p.add_argument("--num-envs", type=int, default=num_envs, help="worlds")
    p.add_argument("--device", default="cpu", help="Warp/torch device")
    p.add_argument("--json", default="", help="also write the summaries here")
    return p


@contextlib.contextmanager
def markdown_stdout():
    """Warp quiet, and whatever else prints (its banner, module loads) on stderr: stdout carries a script's markdown."""
    import warp as wp  # noqa: PLC0415  (hot_warp.cli stays free of Warp and Newton)

    wp.config.quiet = True
    with contextlib.redirect_stdout(sys.stderr):
        yield


@contextlib.contextmanager
def output_dir(path: str, arg: str = "--out", keep: tuple[str, ...] = ()):
    """A fresh temporary folder beside ``path`` to write a command's output into; once the block completes, each
    of its entries replaces the entry of that name in ``path`` (created if missing; other entries there stay), and
    if the block raises, the temporary folder and any parent folders it created are removed.

    Args:
        path: the output folder.
        arg: the argument that named it (for the error when ``path`` is a file).
        keep: names (glob patterns) of entries of an existing ``path`` copied into the temporary folder first,
            e.g. caches the command reads back.

    Raises:
        UserError: ``path`` exists and is not a folder.
    """
    path = os.path.abspath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise UserError(f"{arg} {path}: exists and is not a folder")
    created = []
    parent = os.path.dirname(path)
    while not os.path.exists(parent):
        created.append(parent)
        parent = os.path.dirname(parent)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(path)}.tmp-", dir=os.path.dirname(path))
    try:
        if os.path.isdir(path):
            for pattern in keep:
                for src in glob.glob(os.path.join(glob.escape(path), pattern)):
                    if os.path.isfile(src):
                        shutil.copy2(src, tmp)
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for d in created:  # innermost first
            with contextlib.suppress(OSError):
                os.rmdir(d)
        raise
    if not os.path.isdir(path):
        os.replace(tmp, path)
        return
    for name in sorted(os.listdir(tmp)):
        src, dst = os.path.join(tmp, name), os.path.join(path, name)
        if os.path.isdir(dst) and not os.path.islink(dst):
            old = tempfile.mkdtemp(prefix=f".{name}.old-", dir=path)
            os.replace(dst, os.path.join(old, name))
            os.replace(src, dst)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(src, dst)
    shutil.rmtree(tmp, ignore_errors=True)


def require_file(path: str, what: str, arg: str | None = None) -> str:
    """``path`` if it is a file; else a :class:`UserError` naming ``arg`` (e.g. ``--checkpoint``) and ``what``."""
    if not os.path.isfile(path):
        where = f"{arg} {path}" if arg else path
        raise UserError(f"{where}: no such {what}" if not os.path.exists(path) else f"{where}: not a {what} (a folder)")
    return path


def read_json(path: str, what: str = "JSON file") -> dict:
    """The JSON object in ``path``; a :class:`UserError` naming the file when it is missing, unreadable or no object."""
    try:
        with open(path) as f:
            data = json.load(f)
    except FileNotFoundError:
        raise UserError(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{path}: cannot read {what}: {one_line(e)}") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: not a {what} (a JSON {type(data).__name__}, expected an object)")
    return data


def key_value(pair: str, flag: str, keys, what: str = "") -> tuple[str, str]:
    """``(KEY, VALUE)`` of a ``KEY=VALUE`` argument (``-`` in KEY read as ``_``) whose KEY is one of ``keys``; else a
    :class:`UserError` naming ``flag`` and the keys (as ``what``, if given)."""
    key, sep, text = pair.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or key not in keys:
        raise UserError(f"{flag}: '{pair}' is not KEY=VALUE with KEY {what or 'one of ' + ', '.join(sorted(keys))}")
    return key, text


def check_keys(d: dict, keys, path: str) -> dict:
    """``d`` if it holds every key of ``keys``; else a :class:`UserError` naming ``path`` and the first missing key."""
    for key in keys:
        if key not in d:
            raise UserError(f"{path}: missing key '{key}'")
    return d
