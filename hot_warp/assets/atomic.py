"""Atomic file writes: a temp file in the target's directory, then ``os.replace`` (never a half-written asset); and
checked ``.npz`` and JSON reads (a truncated or foreign file is a ``ValueError`` naming it)."""

import json
import os
import tempfile
import zipfile
import zlib

import numpy as np


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (readers see the old file or the new one, never a part)."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=os.path.basename(path), dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def read_json(path: str, what: str = "JSON") -> object:
    """The JSON value in the file at ``path``.

    Raises:
        ValueError: ``{path}: cannot read {what}: ...`` for a missing, unreadable or malformed file.
    """
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: cannot read {what}: {e}") from None


def read_npz(path: str, what: str = "arrays") -> dict:
    """Every array of the ``.npz`` at ``path`` (no pickles), read in full.

    Raises:
        ValueError: ``{path}: cannot read {what}: ...`` for a missing, truncated, corrupt or non-zip file.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
        why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        if isinstance(e, zipfile.BadZipFile | EOFError | zlib.error):
            why = f"truncated or corrupt ({why})"
        raise ValueError(f"{path}: cannot read {what}: {why}") from None
