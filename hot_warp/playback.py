"""Play clips in the tracking env and record what happened: the shared playback of export, render and view.

:func:`add_source_flags` and :func:`add_asset_flags` add the flags their command lines share; :func:`playback_setup` checks a checkpoint (or Open-Loop) against a dataset and returns the env configuration and
the clips; :func:`playback_env` builds a one-world (or N-world) :class:`~hot_warp.env.TrackingEnv` for playback;
:func:`play` steps the worlds through their clips frame by frame; :func:`record` keeps the simulated and the
reference body poses of every frame as a :class:`Trajectory`; :func:`open_loop_fingers` plays clips in batches with
Open-Loop and keeps the simulated finger angles and errors of every frame (``hot_warp.rebase``, ``flight_drift.py``).

Playback differs from training in two ways, both through the env's public inputs: every clip gets its last frame
once more (:func:`padded`), so the world is not reset by the time-out on the clip's last frame and that frame is the
simulated one; and, unless ``terminate``, the failure thresholds are off, so a dropped object is seen falling
instead of the world jumping to a reset. The failure is still reported (:attr:`Trajectory.failed_at`, the eval's
thresholds).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import os
from collections.abc import Iterator

import newton
import numpy as np
import torch
import warp as wp

from .config import EnvConfig, TerminationConfig, from_dict, set_failure_thresholds
from .env import TrackingEnv
from .evaluation import env_obs, padded
from .evaluation import load_policy as load_checkpoint_policy
from .hop.clips import FRAME_KEYS, ClipDataset
from .progress import progress
from .rotations import euler_xyz_from_quat
from .runs import checkpoint_run, dataset_assets, eval_split, select_skills


@dataclasses.dataclass
class Trajectory:
    """One clip as simulated (world 0) and as demonstrated, frame by frame at the clip's fps."""

    skill: str
    """The clip's skill."""
    method: str
    """``hot`` (a policy), ``open_loop`` or ``reference`` (kinematic playback: ``body_q`` is the reference)."""
    fps: int
    body_q: np.ndarray
    """[T, B, 7] simulated body poses (hand bodies in spec order, then the object), world frame, (p [m], q xyzw)."""
    ref_body_q: np.ndarray
    """[T, B, 7] the reference's body poses: forward kinematics of the clip's wrist pose and ``finger_q``, its object."""
    errors: np.ndarray
    """[T, 3] E_op [m], E_or [rad], E_h [m] of each frame (frame 0: the reset state, zeros when unperturbed)."""
    success: np.ndarray
    """[T] bool: the frame succeeds by the eval's rule (``TerminationConfig.success_*``) and no failure came before."""
    failed_at: int | None
    """The first frame past the eval's failure thresholds (``TerminationConfig.fail_*``), or None."""

    @property
    def num_frames(self) -> int:
        return int(self.body_q.shape[0])


def add_source_flags(p: argparse.ArgumentParser, required: bool = True):
    """Add ``--checkpoint`` and ``--open-loop`` (what drives the hand) to ``p`` as a mutually exclusive group, which
    it returns (render adds its ``--clips`` there)."""
    src = p.add_mutually_exclusive_group(required=required)
    src.add_argument("--checkpoint", default=None, help="policy checkpoint (model_<it>.pt of a hot_warp.train or distill run)")
    src.add_argument("--open-loop", action="store_true", help="drive the hand Open-Loop by the reference instead of a policy")
    return src


def add_asset_flags(p: argparse.ArgumentParser) -> None:
    """Add ``--hand``, ``--object`` (checked against the dataset and the checkpoint's run) and ``--device`` to ``p``."""
    p.add_argument("--hand", default=None, help="hand (default: the dataset manifest's; must match it and the checkpoint's run)")
    p.add_argument("--object", default=None, help="object (default: the dataset manifest's; must match it and the checkpoint's run)")
    p.add_argument("--device", default="cpu", help="simulation device (default: %(default)s)")


def playback_setup(data: str, checkpoint: str | None = None, hand: str | None = None, obj: str | None = None,
                   skills: list[str] | None = None) -> tuple[EnvConfig, ClipDataset]:
    """The env configuration and the clip dataset for playing ``data``'s clips with ``checkpoint``'s policy
    (its run's env configuration) or, without one, Open-Loop / the reference (defaults, hand and object by the
    dataset's manifest). The test split is used where ``data`` has one, else the train split.

    Raises:
        UserError: one line naming the checkpoint, its run's config.json, the dataset or the flag at fault.
    """
    if checkpoint is None:
        ds = eval_split(data)
        hand, obj = dataset_assets(ds, data, hand, obj)
        return EnvConfig(hand=hand, obj=obj), select_skills(ds, skills)
    run_dir, saved = checkpoint_run(checkpoint, hand, obj)  # a bad checkpoint is named before any env is built
    cfg = from_dict(EnvConfig, saved["env"])
    ds = eval_split(data)
    cfg_path = os.path.join(run_dir, "config.json")
    dataset_assets(ds, data, cfg.hand, cfg.obj, given=(cfg_path, cfg_path))
    return cfg, select_skills(ds, skills)


def first_frames(ds, n: int):
    """A one-clip dataset ``ds`` cut to its first ``n`` frames."""
    if len(ds.clip_start) != 1:
        raise ValueError(f"first_frames: expected a one-clip dataset, got {len(ds.clip_start)} clips")
    arrays = {k: getattr(ds, k)[:n] for k in FRAME_KEYS}
    arrays.update(clip_start=np.zeros(1, dtype=np.int64), clip_len=np.array([min(n, int(ds.clip_len[0]))], dtype=np.int64),
                  skill_id=ds.skill_id[:1].copy())
    return ClipDataset(manifest=dict(ds.manifest), **arrays)


def playback_env(cfg: EnvConfig, ds: ClipDataset, clips, device: str = "cpu", perturb_scale: float = 0.0, terminate: bool = False,
                 num_envs: int | None = None, same_length: bool = False) -> TrackingEnv:
    """A :class:`~hot_warp.env.TrackingEnv` whose clip ``k`` is ``ds``'s clip ``clips[k]``, padded (:func:`padded`),
    without pushes or object scaling; one world per clip unless ``num_envs``.

    Args:
        cfg: the env configuration (a copy is changed).
        ds: the clip dataset.
        clips: indices of the clips to play.
        device: ``cpu`` or ``cuda``.
        perturb_scale: initial-state perturbation (eval: 0.3; 0 plays the clip from its exact first frame).
        terminate: keep the failure thresholds (a failed world is reset, as in training and eval).
        num_envs: worlds (default: one per clip).
        same_length: pad every clip to the longest one's length + 1, so worlds started together all play to the
            longest clip's end (the shorter ones hold their last reference frame) without a reset.
    """
    cfg = copy.deepcopy(cfg)
    cfg.num_envs = int(num_envs or len(clips))
    cfg.device = device
    cfg.perturb_scale = float(perturb_scale)
    cfg.perturb.push_prob = 0.0
    cfg.scale_prob = 0.0
    cfg.use_cuda_graph = False
    pad = padded(ds, clips, int(np.max(ds.clip_len[np.asarray(clips)])) + 1 if same_length else None)
    cfg.episode_length = int(np.max(pad.clip_len))
    if not terminate:
        set_failure_thresholds(cfg.termination, math.inf)
    return TrackingEnv(cfg, pad)


def load_policy(checkpoint: str, env):
    """The deterministic (mean-action) policy of a ``hot_warp.train`` or ``distill`` checkpoint, for ``env``."""
    return load_checkpoint_policy(checkpoint, env)[0]


def play(env, clip, policy=None, seed: int | None = None) -> Iterator[tuple[int, np.ndarray | None]]:
    """Reset ``env``'s worlds to frame 0 of ``clip`` (env clip indices; one int or one per world) and step them to the
    clip's last frame; yield ``(t, errors)`` with ``env.state_0`` at frame t: ``errors`` is None at t = 0, else the
    env's per-world [N, 3] E_op [m], E_or [rad], E_h [m] of that frame.

    Args:
        env: the env (from :func:`playback_env` for a padded clip, so the last frame is simulated).
        clip: the clip of every world, or [N] clips (the frame count is world 0's clip's, less the padding).
        policy: a callable from observations to actions; None drives Open-Loop.
        seed: the reset's seed (``env.seed``: the perturbation draw); None keeps the env's.
    """
    clips = np.broadcast_to(np.asarray(clip, dtype=np.int32), (env.num_envs,)).copy()
    n_frames = int(env.ref.host["clip_len"][clips[0]]) - 1  # the padded frame is not played
    if seed is not None:
        env.seed = int(seed)
    env.reset(clips=clips, frames=0)
    yield 0, None
    for t in range(1, n_frames):
        with torch.inference_mode():
            actions = policy(env_obs(env)) if policy is not None else None
        _, _, _, info = env.step(actions, open_loop=policy is None)
        yield t, info["metrics"][:, :3].cpu().numpy()


def open_loop_fingers(ds: ClipDataset, env_cfg: EnvConfig, clips: np.ndarray, max_worlds: int = 1024):
    """Play ``ds``'s clips ``clips`` with the squeezed Open-Loop (no perturbation, no pushes, no failure resets).

    Returns:
        ``(q, errors)``: per clip a [len, D] array of the simulated finger angles at each frame (frame 0 is the
        reset, the reference's) and a [len, 3] array of its E_op [m], E_or [rad] and E_h [m] (0 at frame 0).
    """
    q_out, e_out = [], []
    for b in range(0, len(clips), max_worlds):
        chunk = np.asarray(clips[b : b + max_worlds], dtype=np.int64)
        env = playback_env(env_cfg, ds, chunk, device=env_cfg.device, same_length=True)
        lens = ds.clip_len[chunk]
        frames = int(lens.max())
        n, d, cpw = len(chunk), env.num_fingers, env.coords_per_world
        q = np.zeros((n, frames, d), dtype=np.float32)
        err = np.zeros((n, frames, 3), dtype=np.float32)
        cols = np.arange(n)[:, None] * cpw + 6 + np.arange(d)[None, :]  # each world's finger coordinates
        for t, e in play(env, np.arange(n), None):
            if t >= frames:
                break
            q[:, t] = env.state_0.joint_q.numpy()[cols]
            if e is not None:
                err[:, t] = e
        q_out += [q[j, : lens[j]] for j in range(n)]
        e_out += [err[j, : lens[j]] for j in range(n)]
    return q_out, e_out


def body_poses(env, world: int = 0) -> np.ndarray:
    """[B, 7] the body poses of ``world`` (hand bodies, then the object) in ``env.state_0`` (a host copy)."""
    b = env.bodies_per_world
    return env.state_0.body_q.numpy()[world * b : (world + 1) * b].copy()


def reference_poses(model, bodies_per_world: int, coords_per_world: int, ref: dict, frames) -> np.ndarray:
    """[T, B, 7] the reference's body poses at ``frames`` (indices into the clip arrays ``ref``: ``wrist_pos``,
    ``wrist_quat``, ``finger_q``, ``obj_pos``, ``obj_quat``), by Newton's forward kinematics on world 0 of ``model``
    (the env's layout: wrist D6 = translation then intrinsic XYZ Euler angles, fingers, the object's free joint)."""
    frames = np.asarray(frames, dtype=np.int64)
    state = model.state()
    q = model.joint_q.numpy().astype(np.float32)
    wrist = np.concatenate([ref["wrist_pos"][frames], euler_xyz_from_quat(ref["wrist_quat"][frames])], axis=1)
    world0 = np.concatenate([wrist, ref["finger_q"][frames], ref["obj_pos"][frames], ref["obj_quat"][frames]], axis=1).astype(np.float32)
    if world0.shape[1] != coords_per_world:
        raise ValueError(f"reference_poses: {world0.shape[1]} coordinates per frame, the model has {coords_per_world} per world")
    out = np.zeros((len(frames), bodies_per_world, 7), dtype=np.float32)
    joint_q = wp.array(q, dtype=float, device=model.device)
    for i in range(len(frames)):
        q[:coords_per_world] = world0[i]
        joint_q.assign(q)
        newton.eval_fk(model, joint_q, model.joint_qd, state)
        out[i] = state.body_q.numpy()[:bodies_per_world]
    return out


def record(env, clip: int, policy=None, seed: int | None = None, termination=None, progress_desc: str | None = None) -> Trajectory:
    """Play ``clip`` (an env clip index) in world 0 of ``env`` with ``policy`` (None: Open-Loop) and record it.

    Success and failure follow the eval (``hot_warp.eval``): a frame succeeds when its errors are within
    ``success_*``; the first frame past ``fail_*`` fails the rollout and the frames from it on count as unsuccessful
    (``success`` is False there even if the object comes back).

    Args:
        termination: the ``TerminationConfig`` whose thresholds judge the frames (default: the env's, with the
            defaults for thresholds :func:`playback_env` switched off).
        progress_desc: label of a progress bar over the frames (None: no bar).
    """
    host = env.ref.host
    start = int(host["clip_start"][clip])
    n = int(host["clip_len"][clip]) - 1
    term = termination or env.cfg.termination
    base = TerminationConfig()
    fail_pos = term.fail_obj_pos if math.isfinite(term.fail_obj_pos) else base.fail_obj_pos
    fail_hand = term.fail_hand if math.isfinite(term.fail_hand) else base.fail_hand
    fail_rot = term.fail_obj_rot if math.isfinite(term.fail_obj_rot) else base.fail_obj_rot
    body_q = np.zeros((n, env.bodies_per_world, 7), dtype=np.float32)
    errors = np.zeros((n, 3), dtype=np.float32)
    with progress(total=n, desc=progress_desc, unit="frame", disable=not progress_desc) as bar:
        for t, e in play(env, clip, policy, seed):
            body_q[t] = body_poses(env)
            if e is not None:
                errors[t] = e[0]
            bar.update(1)
    ok = (errors[:, 0] < term.success_obj_pos) & (errors[:, 1] < term.success_obj_rot) & (errors[:, 2] < term.success_hand)
    bad = np.flatnonzero((errors[:, 0] > fail_pos) | (errors[:, 2] > fail_hand) | (errors[:, 1] > fail_rot))
    bad = bad[bad >= term.min_steps_before_fail]
    failed_at = int(bad[0]) if len(bad) else None
    if failed_at is not None:
        ok[failed_at:] = False
    ref = reference_poses(env.model, env.bodies_per_world, env.coords_per_world, host, np.arange(start, start + n))
    return Trajectory(skill=env.ref.skills[int(env.ref.skill_id[clip])], method="hot" if policy is not None else "open_loop",
                      fps=int(env.fps), body_q=body_q, ref_body_q=ref, errors=errors, success=ok, failed_at=failed_at)


def reference_trajectory(model, bodies_per_world: int, coords_per_world: int, ds, clip: int, fps: int = 60) -> Trajectory:
    """``ds``'s clip ``clip`` as a kinematic playback (no simulation): ``body_q`` = ``ref_body_q``."""
    c = ds.clip(clip)
    ref = reference_poses(model, bodies_per_world, coords_per_world, c, np.arange(len(c["wrist_pos"])))
    n = len(ref)
    return Trajectory(skill=c["skill"], method="reference", fps=fps, body_q=ref, ref_body_q=ref, errors=np.zeros((n, 3), dtype=np.float32),
                      success=np.ones(n, dtype=bool), failed_at=None)
