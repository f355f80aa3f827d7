"""The search over a clip dataset's finger PD commands in simulation (a HOP step; not in the paper; CLI: refine).

HOP's Rotate clips turn the object by re-grasping it at each keyframe's angle: the reference fingers jump between
grasps and the PD commands that Open-Loop replays (``finger_target``) barely turn it, while finger offsets held over
short blocks, found by a sampling search, do (docs/experiments/rotate.md, clip-refinement.md). This module runs that
search for every clip of the chosen skills, all clips of a batch in parallel (worlds = clips × samples), and writes
the found offsets into the clips' PD commands. What the clip asks for, the reference hand (``finger_q``, keypoints,
contact labels) and object, is not changed: only the command that produces it, as ``finger_target`` already differs
from ``finger_q``.

The search, per clip (all worlds start at frame 0, no perturbation, wrist on the reference; the simulation is
deterministic, so a world replays a prefix exactly):

1. The offset of finger DoF i over frame t is ``residual · a[t, i]``, a in [-1, 1], piecewise constant over blocks
   of ``block`` frames, added to the clip's command of the next frame (``ActionConfig.finger_residual``).
2. For block k, the clip's ``samples`` worlds replay the current plan up to the block, then each tries a
   candidate for the block and the ``lookahead`` blocks after it (candidate 0: the plan unchanged; 1: the previous
   block's offsets held on; the others: those plus a Gaussian step of std ``sigma``) and the plan after that. Cost
   per frame: E_or [deg] while the object is held (E_op < the eval's 5 cm), ``drop_cost`` once it is not or the
   rollout failed. The candidate with the least cost from the block to the clip's end becomes the plan, so the
   plan's total cost does not rise (up to MuJoCo-Warp's slight dependence of a world's result on the rest of its
   batch, see below).
3. With ``restart_weight`` > 0 every candidate is also rolled out from the reference state at its block's first
   frame for ``restart_horizon`` frames (the candidate, then the plan), as training's episodes start (reference state
   initialisation, 60-step episodes), and that cost, times the weight, joins the score: a command searched from
   frame 0 only is searched for the states its own rollout reaches, not for mid-clip starts, which is where a residual
   policy trained with RSI mostly starts (docs/experiments/clip-refinement.md). This doubles the worlds per clip.
   A later block's choice is not re-scored from earlier blocks' restarts, so only the frame-0 part of the score is
   monotone over the sweep; the final check (4) then uses the same mix: frame-0 cost + weight × the mean cost of
   restarts at every block's first frame, for Open-Loop and for the plan.
4. ``passes`` > 1 sweeps again over the plan. Open-Loop and the final plan are then each rolled out on their own,
   every world of a clip's group running the same command; a clip keeps the refined command only if that replayed
   cost is below Open-Loop's (``accepted``), so a stored command is never worse than Open-Loop in that layout. The
   manifest records both costs per clip.

On a GPU the batch is thousands of worlds; on 2 CPU cores 32 samples cost about 1–4 min per clip.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import shutil
import time
from dataclasses import dataclass

import numpy as np
import torch

from .assets.atomic import atomic_write_bytes, atomic_write_text
from .config import EnvConfig
from .evaluation import make_eval_env
from .hop.clips import ARRAY_KEYS, ClipDataset
from .progress import progress


@dataclass
class RefineConfig:
    """Sampling search over finger PD offsets (:func:`refine_dataset`)."""

    samples: int = 32
    """Candidates per clip and block (worlds per clip)."""
    block: int = 10
    """Frames each offset is held [frames at 60 fps]."""
    sigma: float = 0.5
    """Std of a candidate's step from the previous block's offsets (in units of ``residual``)."""
    residual: float = 0.5
    """Finger offset at |a| = 1 [rad]."""
    lookahead: int = 1
    """Further blocks a candidate's offsets also cover (then the plan's)."""
    passes: int = 1
    """Sweeps over the blocks."""
    drop_cost: float = 180.0
    """Cost per frame once the object is not held or the rollout failed [deg-equivalent]."""
    seed: int = 0
    """Seed of the candidates' draws."""
    restart_weight: float = 0.0
    """Weight of the cost from the reference state at the block's first frame (0: frame-0 rollouts only)."""
    restart_horizon: int = 60
    """Frames a restart rollout runs (training's episode length)."""

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field that is out of range."""
        for name in ("samples", "block", "passes", "restart_horizon"):
            if getattr(self, name) < 1:
                raise ValueError(f"RefineConfig.{name} must be >= 1 (got {getattr(self, name)})")
        for name in ("lookahead", "restart_weight"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"RefineConfig.{name} must be >= 0 (got {getattr(self, name)})")
        for name in ("sigma", "residual", "drop_cost"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"RefineConfig.{name} must be > 0 (got {getattr(self, name)})")


def _rollout(env, clips: np.ndarray, steps: np.ndarray, offsets: np.ndarray, frames: int, drop_cost: float,
             starts: np.ndarray | None = None) -> np.ndarray:
    """Roll every world out from frame ``starts`` [N] (default 0) of ``clips`` [N] for ``frames`` steps, step t taking
    the finger actions ``offsets[:, starts + t]`` ([N, T, D], indexed by the step's frame from the clip's start);
    return the per-step cost [N, frames] (0 from a world's ``steps`` on)."""
    n, D = env.num_envs, env.num_fingers
    env.seed = 1000
    starts = np.zeros(n, dtype=np.int64) if starts is None else np.asarray(starts, dtype=np.int64)
    env.reset(clips=clips, frames=starts)
    dev = env.torch["obs"].device
    rows = np.arange(n)
    act = torch.zeros(n, 6 + D, device=dev)
    cost = np.zeros((n, frames))
    alive = np.ones(n, dtype=bool)
    held_r = env.cfg.termination.success_obj_pos
    for t in range(frames):
        act[:, 6:] = torch.from_numpy(offsets[rows, np.minimum(starts + t, offsets.shape[1] - 1)]).to(dev)
        _, _, done, info = env.step(act, open_loop=False)
        m = info["metrics"].cpu().numpy()
        d = done.cpu().numpy().astype(bool)
        fail = (d & ~info["time_outs"].cpu().numpy().astype(bool)) | info["nonfinite"].cpu().numpy().astype(bool)
        alive &= ~fail
        held = alive & (m[:, 0] < held_r)
        cost[:, t] = np.where(held, np.degrees(m[:, 1]), drop_cost) * (t < steps)
    return cost


def make_search_env(ds: ClipDataset, env_cfg: EnvConfig, num_envs: int, residual: float):
    """The env the search runs in: eval settings (nominal object, no pushes, no perturbation), wrist on the reference,
    finger actions as offsets of ``residual`` rad around the clips' commands."""
    cfg = dataclasses.replace(env_cfg, action=dataclasses.replace(env_cfg.action, wrist_around_reference=True,
                                                                   finger_residual=residual, wrist_feedforward=False))
    return make_eval_env(cfg, ds, num_envs, 0.0)


def search_offsets(env, clip_ids: np.ndarray, cfg: RefineConfig, rng: np.random.Generator, log=None):
    """Search offsets for the clips ``clip_ids`` (at most ``env.num_envs // (cfg.samples * lanes)``, lanes = 2 with
    restarts, else 1) of the env's dataset.

    Returns ``(offsets [C, T_max, D] in [-1, 1], cost_open_loop [C], cost_refined [C], restarts)``, costs as the mean
    per frame of the frame-0 rollout; ``restarts`` is None without restarts, else ``(open_loop [C], refined [C])``, the
    mean cost per frame of rollouts from the reference state at every block's first frame."""
    P, H = cfg.samples, cfg.block
    lanes = 2 if cfg.restart_weight > 0 else 1
    C = len(clip_ids)
    n, D = env.num_envs, env.num_fingers
    if C * P * lanes > n:
        raise ValueError(f"{C} clips x {P} samples x {lanes} lanes need {C * P * lanes} worlds, the env has {n}")
    groups = n // (P * lanes)
    G = groups * P  # worlds per lane: lane 0 starts at frame 0, lane 1 (restarts) at the block's first frame
    padded = np.concatenate([clip_ids, np.full(groups - C, clip_ids[-1])]).astype(np.int32)
    clips = np.concatenate([np.tile(np.repeat(padded, P), lanes), np.full(n - lanes * G, padded[-1], dtype=np.int32)])
    steps = env.ref.host["clip_len"][clips] - 1  # the eval tracks clip_len - 1 frames
    T = int(steps.max())
    best = np.zeros((groups, T, D), dtype=np.float32)
    g_of = np.arange(G) // P

    def per_group(cost):
        return cost[:G].reshape(groups, P, -1)

    def every_lane(offs_g):
        offs = np.zeros((n, T, D), dtype=np.float32)
        for k in range(lanes):
            offs[k * G : (k + 1) * G] = offs_g
        return offs

    def frame0_cost(offs_g):
        # every lane from frame 0: the restart lane repeats lane 0 (the env's worlds are fixed)
        c = per_group(_rollout(env, clips, steps, every_lane(offs_g), T, cfg.drop_cost))[:, 0]
        return c.sum(axis=1) / steps[:G:P]

    def restart_cost(offs_g):
        # mean cost per frame of restarts at every block's first frame: world j of a group's restart lane takes block
        # chunk·P + j (lane 0 runs from frame 0 alongside, as in the search)
        total, frames = np.zeros(groups), np.zeros(groups)
        for chunk in range(0, blocks, P):
            starts = np.zeros(n, dtype=np.int64)
            starts[G : 2 * G] = H * (chunk + np.arange(G) % P)
            run_steps = steps.copy()
            run_steps[G : 2 * G] = np.clip(steps[G : 2 * G] - starts[G : 2 * G], 0, cfg.restart_horizon)
            c = _rollout(env, clips, run_steps, every_lane(offs_g), T, cfg.drop_cost, starts)
            total += c[G : 2 * G].sum(axis=1).reshape(groups, P).sum(axis=1)
            frames += run_steps[G : 2 * G].reshape(groups, P).sum(axis=1)
        return total / np.maximum(frames, 1)

    # Open-Loop and the final plan get rollouts of their own rather than the search's candidate-0 costs: a world's result
    # depends slightly on what the other worlds of its batch do, and these two are what accepted/the manifest report
    blocks = (T + H - 1) // H
    zero = np.zeros((G, T, D), dtype=np.float32)
    cost_ol = frame0_cost(zero)
    restart_ol = restart_cost(zero) if lanes == 2 else None
    bar = progress(total=cfg.passes * blocks, desc=f"refine clips {clip_ids[0]}..{clip_ids[-1]}", unit="block")
    for p in range(cfg.passes):
        for k in range(blocks):
            lo = k * H
            end = min(lo + (1 + cfg.lookahead) * H, T)
            prev = best[:, lo - 1] if lo > 0 else np.zeros((groups, D), dtype=np.float32)
            cand = np.clip(prev[:, None] + cfg.sigma * rng.standard_normal((groups, P, D)), -1.0, 1.0).astype(np.float32)
            offs = best[g_of]
            offs[:, lo:end] = cand.reshape(G, 1, D)
            # candidate 0 is the current plan unchanged, candidate 1 (P > 1) holds the previous block's offsets on
            offs[::P] = best
            if P > 1:
                offs[1::P, lo:end] = prev[:, None]
            starts = np.zeros(n, dtype=np.int64)
            run_steps = steps.copy()
            if lanes == 2:
                starts[G : 2 * G] = lo
                run_steps[G : 2 * G] = np.clip(steps[G : 2 * G] - lo, 0, cfg.restart_horizon)
            cost = _rollout(env, clips, run_steps, every_lane(offs), T, cfg.drop_cost, starts)
            # scored over the rest of the clip, so without restarts the kept plan's cost never rises (final <= Open-Loop's)
            score = per_group(cost)[:, :, lo:].sum(axis=2)
            if lanes == 2:
                score = score + cfg.restart_weight * cost[G : 2 * G].sum(axis=1).reshape(groups, P)
            w = np.argmin(score, axis=1)
            best = offs.reshape(groups, P, T, D)[np.arange(groups), w].copy()
            if log is not None:
                log(f"  clips {clip_ids[0]}..{clip_ids[-1]}: pass {p + 1}/{cfg.passes}, block {k + 1}/{blocks}, plan's "
                    f"score {score[:C, 0].mean():.0f} -> {np.take_along_axis(score[:C], w[:C, None], 1).mean():.0f}")
            bar.update(1)
    bar.close()
    cost_ref = frame0_cost(best[g_of])
    if lanes == 1:
        return best[:C], cost_ol[:C], cost_ref[:C], None
    restart_ref = restart_cost(best[g_of])
    return best[:C], cost_ol[:C], cost_ref[:C], (restart_ol[:C], restart_ref[:C])


def refine_dataset(ds: ClipDataset, env_cfg: EnvConfig, cfg: RefineConfig | None = None, skills=("rotate",),
                   max_worlds: int = 1024, log=None, cache: str | None = None) -> ClipDataset:
    """A copy of ``ds`` whose clips of ``skills`` have their ``finger_target`` refined by :func:`search_offsets`.

    Args:
        ds: the dataset (one split).
        env_cfg: hand, object and device of the simulation (other fields as for training).
        cfg: the search.
        skills: skill names whose clips are refined; the others are copied unchanged.
        max_worlds: worlds per batch (clips per batch = max_worlds // (cfg.samples · lanes), at least 1).
        log: ``print``-like progress callback, or None.
        cache: a folder where each searched batch is kept (its offsets, costs and the random state after it) and from
            where a later call with the same dataset and settings takes it instead of searching it again, so a run
            stopped part-way (a time limit) resumes with the result an uninterrupted one gives; None: no cache. The
            caller removes it once the result is saved.

    Returns:
        The refined dataset; its manifest has ``refine`` (the config) and, per refined clip in ``clips[i]["refine"]``,
        ``cost_open_loop``, ``cost_refined`` (mean cost per frame [deg-equivalent] from frame 0), with restarts
        ``restart_cost_open_loop`` and ``restart_cost_refined`` (the same from every block's first frame), and
        ``accepted``.
    """
    cfg = cfg or RefineConfig()
    cfg.validate()
    names = ds.manifest["skills"]
    unknown = [s for s in skills if s not in names]
    if unknown:
        raise ValueError(f"skills {unknown} are not in the dataset (it has {names})")
    idx = np.array([i for i in range(len(ds.clip_start)) if names[ds.skill_id[i]] in skills], dtype=np.int32)
    target = ds.finger_target.copy()
    manifest = dict(ds.manifest)
    per_clip = [dict(c) for c in manifest.get("clips", [{} for _ in range(len(ds.clip_start))])]
    manifest["refine"] = dict(dataclasses.asdict(cfg), skills=list(skills))
    if len(idx):
        lanes = 2 if cfg.restart_weight > 0 else 1
        per_batch = max(1, max_worlds // (cfg.samples * lanes))
        env = make_search_env(ds, env_cfg, min(per_batch, len(idx)) * cfg.samples * lanes, cfg.residual)
        lower = env.finger_lower.numpy()
        upper = env.finger_upper.numpy()
        rng = np.random.default_rng(cfg.seed)
        t0 = time.time()
        batches = _BatchCache(cache, ds, env_cfg, cfg, skills, per_batch)
        for b in range(0, len(idx), per_batch):
            chunk = idx[b : b + per_batch]
            found = batches.load(b, chunk, rng)
            if found is None:
                found = search_offsets(env, chunk, cfg, rng, log=log)
                batches.save(b, chunk, found, rng)
            offs, c_ol, c_ref, restarts = found
            for j, c in enumerate(chunk):
                s0, T = int(ds.clip_start[c]), int(ds.clip_len[c]) - 1
                rec = {"cost_open_loop": float(c_ol[j]), "cost_refined": float(c_ref[j])}
                if restarts is None:
                    ok = bool(c_ref[j] < c_ol[j])
                else:
                    rec |= {"restart_cost_open_loop": float(restarts[0][j]), "restart_cost_refined": float(restarts[1][j])}
                    w = cfg.restart_weight
                    ok = bool(c_ref[j] + w * restarts[1][j] < c_ol[j] + w * restarts[0][j])
                if ok:
                    # step t drives towards the command of frame t + 1 (kernels/action.py)
                    rows = slice(s0 + 1, s0 + 1 + T)
                    target[rows] = np.clip(target[rows] + cfg.residual * offs[j, :T], lower, upper)
                per_clip[c]["refine"] = rec | {"accepted": ok}
            if log is not None:
                done = min(b + per_batch, len(idx))
                log(f"refined {done}/{len(idx)} clips ({time.time() - t0:.0f} s); this batch's mean cost per frame "
                    f"{c_ol.mean():.1f} -> {np.minimum(c_ref, c_ol).mean():.1f}")
    manifest["clips"] = per_clip
    return dataclasses.replace(ds, finger_target=target.astype(ds.finger_target.dtype), manifest=manifest)


class _BatchCache:
    """Searched batches of :func:`refine_dataset` kept on disk (``cache`` folder; a no-op without one). The folder's
    ``key.json`` fingerprints the input (its arrays' bytes) and the settings; a folder made for another key is
    emptied. A batch file holds the search's result and the random generator's state after it."""

    def __init__(self, folder: str | None, ds: ClipDataset, env_cfg: EnvConfig, cfg: RefineConfig, skills, per_batch: int):
        self.folder = folder
        if folder is None:
            return
        h = hashlib.sha256()
        for k in ARRAY_KEYS:
            h.update(np.ascontiguousarray(getattr(ds, k)).tobytes())
        key = {"data": h.hexdigest(), "hand": env_cfg.hand, "object": env_cfg.obj, "device": str(env_cfg.device),
               "config": dataclasses.asdict(cfg), "skills": list(skills), "per_batch": per_batch}
        path = os.path.join(folder, "key.json")
        try:
            with open(path) as f:
                same = json.load(f) == key
        except (OSError, ValueError):
            same = False
        if not same:
            shutil.rmtree(folder, ignore_errors=True)
            os.makedirs(folder)
            atomic_write_text(path, json.dumps(key, sort_keys=True))

    def _file(self, b: int) -> str:
        return os.path.join(self.folder, f"batch_{b:06d}.npz")

    def load(self, b: int, chunk: np.ndarray, rng: np.random.Generator):
        """The kept result of the batch starting at clip ``b`` (and ``rng`` set to the state after it), else None."""
        if self.folder is None or not os.path.isfile(self._file(b)):
            return None
        with np.load(self._file(b)) as z:
            if not np.array_equal(z["chunk"], chunk):
                return None
            restarts = (z["restart_ol"], z["restart_ref"]) if "restart_ol" in z else None
            found = (z["offsets"], z["cost_open_loop"], z["cost_refined"], restarts)
            rng.bit_generator.state = json.loads(str(z["rng_state"]))
        return found

    def save(self, b: int, chunk: np.ndarray, found, rng: np.random.Generator) -> None:
        if self.folder is None:
            return
        offs, c_ol, c_ref, restarts = found
        extra = {} if restarts is None else {"restart_ol": restarts[0], "restart_ref": restarts[1]}
        buf = io.BytesIO()
        np.savez(buf, chunk=chunk, offsets=offs, cost_open_loop=c_ol, cost_refined=c_ref,
                 rng_state=np.array(json.dumps(rng.bit_generator.state)), **extra)
        atomic_write_bytes(self._file(b), buf.getvalue())
