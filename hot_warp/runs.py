"""Run folders, their ``config.json`` and checkpoints, dataset splits, devices, and the SIGTERM stop of a training.

A run folder ``runs/{task}__{hand}__{object}__{seed}__{time}`` holds ``config.json`` (``env``: the
:class:`~hot_warp.config.EnvConfig` as a dict; ``preset``; ``data``: the dataset's absolute path; ``skills``; ``seed``;
the run options a resume keeps, :data:`RUN_OPTIONS`), ``model_<it>.pt`` checkpoints (:mod:`hot_warp.checkpoint`),
TensorBoard scalars, ``train_summary.json`` and, after the final evaluation, ``eval.json`` / ``eval.md``. A dataset is
a folder with ``train/`` and ``test/`` splits (``clips.npz`` + ``manifest.json`` each), or one split itself.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import signal
import sys
import threading
import time

import torch
import torch.distributed as dist
import warp as wp

from .assets.atomic import atomic_write_text
from .assets.library import load_hand_spec
from .checkpoint import CheckpointError, checkpoints, load_checkpoint
from .cli import UserError, check_keys, one_line, read_json, require_file
from .hop.clips import ClipDataset, concat
from .hop.skills import SkillRejected
from .hop.synth import SynthConfig, embedded_grasps, synthesize_dataset

SAVE_INTERVAL = 20
"""Iterations between checkpoints unless ``--save-interval`` says otherwise (kept in the run's config.json)."""
EVAL_SEEDS = 2
"""Seeds per test clip in the final evaluation unless ``--eval-seeds`` says otherwise (kept in the run's config.json)."""
BEST_CHECKPOINT = "best.pt"
"""A validating run's result so far (hot_warp.train ``RunValidation``: a copy of the checkpoint it chose)."""
BEST_RECORD = "best.json"
"""Beside :data:`BEST_CHECKPOINT`: the check that chose it (iteration, or "start"; SR on the held-out clips)."""
RUN_OPTIONS = {"save_interval": SAVE_INTERVAL, "eval_seeds": EVAL_SEEDS}
"""Options a resume keeps from the run's ``config.json``, with their defaults."""
RUN_KEYS = ("env", "preset", "data", "skills", "seed")
"""The keys every run's ``config.json`` has."""


def run_name(task: str, hand: str, obj: str, seed: int) -> str:
    """``{task}__{hand}__{object}__{seed}__{time}``, the time as ``YYYYmmdd-HHMMSS``."""
    return f"{task}__{hand}__{obj}__{seed}__{time.strftime('%Y%m%d-%H%M%S')}"


def read_run_config(run_dir: str, keys=RUN_KEYS) -> dict:
    """The ``config.json`` of a run folder.

    Raises:
        UserError: naming the folder or the file: no such folder, no config.json, unreadable, or a key missing.
    """
    if not os.path.isdir(run_dir):
        raise UserError(f"{run_dir}: no such run folder")
    path = os.path.join(run_dir, "config.json")
    if not os.path.exists(path):
        raise UserError(f"{run_dir}: not a run folder (no config.json)")
    return check_keys(read_json(path, "run config"), keys, path)


def write_run_config(run_dir: str, cfg: dict) -> None:
    """Write ``cfg`` as the run's ``config.json`` (atomically; the folder is created if missing)."""
    atomic_write_text(os.path.join(run_dir, "config.json"), json.dumps(cfg, indent=1))


def run_options(given: dict, saved: dict | None = None, cfg_path: str = "config.json") -> dict:
    """The run options (:data:`RUN_OPTIONS`): a resumed run's ``saved`` ones, else ``given`` (None: the default).

    Raises:
        UserError: an option given with a resume differs from the run's, or an option is < 1.
    """
    opts = {}
    for key, default in RUN_OPTIONS.items():
        value = given.get(key)
        if saved is not None and key in saved:
            if value is not None and value != saved[key]:
                raise UserError(f"--{key.replace('_', '-')} {value}: {cfg_path} has {key} {saved[key]}; "
                                f"--resume continues the run as it was made")
            value = saved[key]
        elif value is None:
            value = default
        if value < 1:
            raise UserError(f"--{key.replace('_', '-')} must be >= 1 (got {value})")
        opts[key] = value
    return opts


def latest_checkpoint(run_dir: str) -> str | None:
    """The run's newest ``model_<it>.pt`` (None if it has none)."""
    found = checkpoints(run_dir)
    return found[0] if found else None


def resume_checkpoint(runner, run_dir: str, data: str, rank: int = 0) -> str | None:
    """Load the run's newest readable checkpoint into ``runner`` and return its path (None: the run has none).

    A checkpoint that does not load (cut short by a crash, corrupt) is passed over for the one before it; once one
    loads, each passed over is reported in one warning line and moved aside to ``model_<it>.pt.corrupt`` (by rank 0).

    Raises:
        UserError: no checkpoint of the run loads, or one does not fit the dataset ``data``.
    """
    found = checkpoints(run_dir)
    if rank == 0:
        for name in os.listdir(run_dir) if os.path.isdir(run_dir) else ():
            if name.startswith("model_") and name.endswith(".pt.tmp"):  # a save cut short (kill -9)
                os.remove(os.path.join(run_dir, name))
    bad = []
    for path in found:
        try:
            runner.load(path)
        except CheckpointError as e:
            bad.append((path, one_line(e)))
            continue
        except ValueError as e:  # the clip sampler's state does not fit this dataset (hot_warp.sampling)
            raise UserError(f"--data {data} does not match {path}: {e}; resume on the dataset the run trained on") from e
        for b, why in bad:
            moved = ""
            if rank == 0:
                os.replace(b, b + ".corrupt")
                moved = f", moved to {os.path.basename(b)}.corrupt"
            print(f"warning: {why}{moved}; resuming from {os.path.basename(path)}", file=sys.stderr, flush=True)
        return path
    if bad:
        raise UserError(f"{run_dir}: none of its {len(bad)} checkpoints loads; the newest: {bad[0][1]}")
    return None


def checkpoint_run(checkpoint: str, hand: str | None = None, obj: str | None = None) -> tuple[str, dict]:
    """(run folder, its config.json) of a checkpoint, which is read first so that a bad one is named before any env
    is built. ``hand`` / ``obj`` given (``--hand`` / ``--object``) must be the run's.

    Raises:
        UserError: the checkpoint or its run's config.json is missing or unreadable, or a given hand/object differs.
    """
    require_file(checkpoint, "checkpoint", "--checkpoint")
    load_checkpoint(checkpoint, map_location="cpu")
    run_dir = os.path.dirname(os.path.abspath(checkpoint))
    saved = read_run_config(run_dir)
    for flag, given, kept in (("--hand", hand, saved["env"].get("hand")), ("--object", obj, saved["env"].get("obj"))):
        if given is not None and given != kept:
            raise UserError(f"{flag} {given}: the checkpoint's run ({run_dir}/config.json) is for '{kept}'")
    return run_dir, saved


def split_dir(data: str, split: str) -> str | None:
    """The folder of ``split`` in the dataset ``data`` (``data/split``; ``data`` itself for a one-split dataset's
    train split), or None."""
    path = os.path.join(data, split)
    if os.path.exists(os.path.join(path, "manifest.json")):
        return path
    if split == "train" and os.path.exists(os.path.join(data, "manifest.json")):
        return data
    return None


def load_split(data: str, split: str) -> ClipDataset | None:
    """The ``split`` of the dataset ``data``, or None if it has none.

    Raises:
        ValueError: a file of the split is unreadable or invalid (named, with the key).
    """
    path = split_dir(data, split)
    return None if path is None else ClipDataset.load(path)


def train_split(data: str) -> ClipDataset:
    """The train split of the dataset ``data``; a :class:`UserError` if it has none (ValueError: an invalid file)."""
    if not os.path.isdir(data):
        raise UserError(f"--data {data}: no such dataset folder")
    ds = load_split(data, "train")
    if ds is None:
        raise UserError(f"--data {data}: no train split (expected {os.path.join(data, 'train', 'manifest.json')})")
    return ds


def eval_split(data: str) -> ClipDataset:
    """The clips to evaluate or export in ``data``: its test split, else its train split (or ``data`` itself)."""
    if not os.path.isdir(data):
        raise UserError(f"--data {data}: no such dataset folder")
    ds = load_split(data, "test") or load_split(data, "train")
    if ds is None:
        raise UserError(f"--data {data}: no clip dataset (clips.npz + manifest.json, or test/ or train/ holding them)")
    return ds


def select_skills(ds: ClipDataset, skills: list[str] | None) -> ClipDataset:
    """A ClipDataset restricted to ``skills`` (None = all)."""
    if not skills:
        return ds
    names = ds.manifest["skills"]
    unknown = [s for s in skills if s not in names]
    if unknown:
        raise UserError(f"--skills: {', '.join(unknown)} not in the dataset (its manifest has {', '.join(names)})")
    keep = [i for i in range(len(ds.clip_start)) if names[ds.skill_id[i]] in skills]
    if not keep:
        raise UserError(f"--skills: the dataset has no clips of {', '.join(skills)}")
    return ds.subset(keep)


def dataset_assets(ds: ClipDataset, data: str, hand: str | None = None, obj: str | None = None,
                   given: tuple[str, str] = ("--hand", "--object")) -> tuple[str, str]:
    """The (hand, object) the dataset ``ds`` (read from ``data``) holds clips of, by its manifest. A ``hand`` / ``obj``
    given explicitly (by ``given``: the flags, or a run's config.json) must be those, and the hand's finger DoF the clips'.

    Raises:
        UserError: one line naming ``data``'s manifest, the field and what gave the other value.
    """
    where = f"--data {data}: manifest.json"
    m = ds.manifest
    for field, want, by in (("hand", hand, given[0]), ("object", obj, given[1])):
        if want is not None and m[field] != want:
            raise UserError(f"{where} has {field} '{m[field]}', not '{want}' ({by})")
    spec = load_hand_spec(m["hand"])
    names = [d.name for d in spec.finger_dofs]
    if list(m["dof_names"]) != names:
        raise UserError(f"{where} has {len(m['dof_names'])} dof_names, hand '{m['hand']}' has {len(names)} finger DoF "
                        f"({'other names' if len(names) == len(m['dof_names']) else 'another count'}): clips of another hand model")
    return m["hand"], m["object"]


def data_dirs(data: str | list[str]) -> list[str]:
    """The dataset folders of ``data`` as ``--data`` or a run's ``config.json`` gives it: one path (a one-object run)
    or a list, one dataset per object."""
    return [data] if isinstance(data, str) else list(data)


def run_data(dirs: list[str]) -> str | list[str]:
    """``config.json``'s ``data``: the dataset's absolute path (one dataset, as before multi-object runs), else the list."""
    paths = [os.path.abspath(d) for d in dirs]
    return paths[0] if len(paths) == 1 else paths


def dataset_set_assets(datasets: list[ClipDataset], dirs: list[str], hand: str | None = None,
                       objects: tuple[str, ...] | None = None, given: tuple[str, str] = ("--hand", "--object")) -> tuple[str, tuple[str, ...]]:
    """(hand, objects) of datasets read from ``dirs``, one per object (:func:`dataset_assets` on each): every
    manifest's hand must be ``hand`` (None: the first dataset's), the objects distinct and, given, ``objects`` in order.

    Raises:
        UserError: one line naming the dataset and what gave the other value.
    """
    if objects is not None and len(objects) != len(dirs):
        raise UserError(f"--data names {len(dirs)} datasets, {given[1]} has {len(objects)} objects {list(objects)}: one dataset per object")
    by, found = given[0], []
    for i, (ds, d) in enumerate(zip(datasets, dirs)):
        h, o = dataset_assets(ds, d, hand, None if objects is None else objects[i], given=(by, given[1]))
        if hand is None:
            hand, by = h, f"--data {dirs[0]}'s"
        if o in found:
            raise UserError(f"--data {d}: object '{o}' again (--data {dirs[found.index(o)]} has it): give one dataset per object")
        found.append(o)
    return hand, tuple(found)


def checked_splits(dirs: list[str], split: str, hand: str, objects: tuple[str, ...], given: tuple[str, str]) -> list[ClipDataset] | None:
    """Each dataset's ``split`` (``"train"``: :func:`train_split`, a :class:`UserError` where one has none; else None
    where one has none), every manifest checked against ``hand`` and ``objects`` (:func:`dataset_set_assets`)."""
    datasets = [train_split(d) if split == "train" else load_split(d, split) for d in dirs]
    if any(ds is None for ds in datasets):
        return None
    dataset_set_assets(datasets, dirs, hand, objects, given=given)
    return datasets


def default_dataset(hand: str, obj: str, root: str, clips: int, skills: list[str], seed: int) -> str:
    """Synthesise (once) the small embedded HOP dataset the no-argument run trains on; return its folder."""
    out = os.path.join(root, f"default__{hand}__{obj}__{'-'.join(skills)}__{clips}__{seed}")
    if os.path.exists(os.path.join(out, "train", "manifest.json")):
        return out
    print(f"[hot_warp.train] synthesising the embedded default dataset -> {out}", flush=True)
    cfg = SynthConfig(hand=hand, obj=obj, skills=tuple(skills), clips=clips, seed=seed, rest_drops=32)
    grasps = embedded_grasps(hand, obj)
    if grasps:
        # the expensive grasp optimisation is not repeated on a 2-core CPU
        cfg.grasps = grasps
    else:
        cfg.grasp_count, cfg.grasp_steps = 32, 1500
    try:
        synthesize_dataset(cfg, out)
    except SkillRejected as e:
        raise UserError(one_line(e)) from None
    return out


def default_device() -> str:
    """``cuda`` if Warp sees a CUDA device, else ``cpu``."""
    return "cuda" if wp.is_cuda_available() else "cpu"


def device_name(env) -> str:
    """The env's device as a report names it: the GPU's name, or the CPU's architecture and core count."""
    if env.device.is_cuda:
        return torch.cuda.get_device_name(env.device.ordinal)
    return f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"


def init_distributed(device: str | None) -> tuple[int, int, str]:
    """Join the torchrun process group: (rank, world_size, device). NCCL on CUDA (cuda:<local_rank>), gloo on CPU."""
    if "RANK" not in os.environ or "WORLD_SIZE" not in os.environ:
        raise SystemExit("error: --distributed needs torchrun (RANK/WORLD_SIZE not set); e.g. torchrun --nproc-per-node 2 -m hot_warp.train --distributed")
    local = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = (device or ("cuda" if torch.cuda.is_available() else "cpu")).startswith("cuda")
    if cuda:
        torch.cuda.set_device(local)
        os.environ.setdefault("NCCL_NVLS_ENABLE", "0")
    dist.init_process_group(backend="nccl" if cuda else "gloo")
    return dist.get_rank(), dist.get_world_size(), f"cuda:{local}" if cuda else "cpu"


def stop_on_sigterm(vec, who: str = "hot_warp.train") -> dict:
    """Turn SIGTERM (``timeout``, a scheduler's pre-emption) into an early stop at the next iteration boundary.

    The handler sets the vec env's deadline to now, so the run ends exactly as when ``--max-minutes`` runs out:
    the last finished iteration is saved as a checkpoint and ``train_summary.json`` is written. Returns
    ``{"signalled": bool, "restore": callable}``; ``restore`` puts the previous handler back.
    """
    state = {"signalled": False, "restore": lambda: None}
    if threading.current_thread() is not threading.main_thread():
        return state  # signal handlers can only be installed from the main thread

    def handler(signum, frame):
        state["signalled"] = True
        vec.deadline = 0.0
        vec.deadline_min_rollouts = 0
        print(f"[{who}] SIGTERM: stopping at the next iteration boundary", flush=True)

    previous = signal.signal(signal.SIGTERM, handler)
    state["restore"] = lambda: signal.signal(signal.SIGTERM, previous)
    return state


def read_best(run_dir: str) -> dict | None:
    """A validating run's :data:`BEST_RECORD` (the check that chose its ``best.pt``), or None before its first check."""
    path = os.path.join(run_dir, BEST_RECORD)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def best_record(checkpoint: str | None) -> dict | None:
    """What a run's ``best.pt`` is (:func:`read_best`: the iteration chosen, or "start", and its frame and paper SR on
    the held-out clips beside the start's), or None for any other checkpoint."""
    if not checkpoint or os.path.basename(checkpoint) != BEST_CHECKPOINT:
        return None
    best = read_best(os.path.dirname(os.path.abspath(checkpoint)))
    if best is None:
        return None
    return {k: best[k] for k in ("iteration", "frame_sr", "paper_sr", "start_frame_sr", "start_paper_sr", "rollouts") if k in best}


def load_splits(data: str) -> tuple[list[tuple[str, str]], list[ClipDataset]]:
    """``data``'s splits as ``[(name, path)]`` ("" for a one-split folder) and their datasets, every one read and
    checked (``SystemExit`` with a one-line error otherwise)."""
    if os.path.isfile(os.path.join(data, "manifest.json")):
        splits = [("", data)]
    else:
        splits = [(s, os.path.join(data, s)) for s in ("train", "test") if os.path.isdir(os.path.join(data, s))]
        if not splits:
            raise SystemExit(f"error: {data}: neither a dataset (manifest.json) nor a folder with train/ or test/")
    datasets = []
    for _, path in splits:
        try:
            datasets.append(ClipDataset.load(path))
        except ValueError as e:
            raise SystemExit(f"error: {e}") from None
    if len(datasets) > 1:
        try:
            concat(datasets)
        except ValueError as e:
            raise SystemExit(f"error: {data}: its splits cannot be processed together: {e}") from None
    return splits, datasets


def split_back(joint: ClipDataset, datasets: list[ClipDataset], keys: tuple[str, ...], manifest_key: str) -> list[ClipDataset]:
    """The splits ``datasets`` that :func:`load_splits` read and ``concat`` joined, each with its frames of ``joint``'s
    per-frame arrays ``keys``, its part of ``joint``'s manifest ``clips`` and ``joint``'s manifest entry
    ``manifest_key`` (a command's record, e.g. ``refine``)."""
    out, first_clip, first_frame = [], 0, 0
    for ds in datasets:
        n, f = len(ds.clip_start), ds.num_frames
        arrays = {k: getattr(joint, k)[first_frame : first_frame + f].copy() for k in keys}
        manifest = dict(ds.manifest, clips=joint.manifest["clips"][first_clip : first_clip + n])
        manifest[manifest_key] = joint.manifest[manifest_key]
        out.append(dataclasses.replace(ds, manifest=manifest, **arrays))
        first_clip, first_frame = first_clip + n, first_frame + f
    return out
