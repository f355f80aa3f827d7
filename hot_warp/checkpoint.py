"""Checkpoints of hot_warp runs: listed newest first and loaded with ``torch.load(weights_only=True)``.

A checkpoint (``model_<it>.pt``, rsl-rl's dict) holds tensors and plain Python data only: the state dicts, ``iter``
and ``infos`` (the clip sampler's and curriculum's state as lists and numbers, numpy's bit-generator state as a dict
of Python ints). ``weights_only=True`` then loads it and refuses anything that would run code when unpickled.
"""

from __future__ import annotations

import glob
import os
import pickle
import re
import zipfile

import torch

from .cli import UserError, one_line

_NAME = re.compile(r"model_(\d+)\.pt$")


class CheckpointError(UserError):
    """A checkpoint file that is missing, truncated, corrupt or holds more than tensors and plain data."""


def checkpoints(run_dir: str) -> list[str]:
    """The run's ``model_<it>.pt`` files, newest (highest iteration) first."""
    found = [(int(m.group(1)), f) for f in glob.glob(os.path.join(glob.escape(run_dir), "model_*.pt"))
             if (m := _NAME.search(os.path.basename(f)))]
    return [f for _, f in sorted(found, reverse=True)]


def load_checkpoint(path: str, map_location=None) -> dict:
    """The dict saved at ``path``, loaded with ``weights_only=True`` onto ``map_location``.

    Raises:
        CheckpointError: one line naming ``path``: missing, empty, truncated or corrupt, not a dict, or holding
            objects that ``weights_only`` refuses.
    """
    if not os.path.isfile(path):
        raise CheckpointError(f"{path}: no such checkpoint")
    if os.path.getsize(path) == 0:
        raise CheckpointError(f"{path}: empty checkpoint file")
    try:
        state = torch.load(path, weights_only=True, map_location=map_location)
    except pickle.UnpicklingError as e:
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(e))
        if found:
            raise CheckpointError(f"{path}: holds a {found.group(1)}, not only tensors and plain data: torch.load(weights_only=True) "
                                  "refuses it (a checkpoint must not run code when loaded)") from None
        raise CheckpointError(f"{path}: truncated or corrupt checkpoint (not a torch.save file)") from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile) as e:
        if "CUDA" in str(e) and map_location is None:
            raise  # a CUDA checkpoint on a CPU-only machine: the caller chooses map_location
        raise CheckpointError(f"{path}: truncated or corrupt checkpoint ({one_line(e)[:200]})") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: not a hot_warp checkpoint (a {type(state).__name__}, expected a dict)")
    return state
