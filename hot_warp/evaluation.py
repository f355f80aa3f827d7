"""Rollouts of a policy or of the Open-Loop baseline on test clips, and the paper's metrics (SR, clip SR, E_op, E_or,
E_h, contact accuracy; definitions in :data:`DEFINITIONS` and docs/metrics.md), as a report dict, JSON and markdown.

Two protocols (docs/metrics.md): ``frame`` (ours: per-frame success, the initial-state perturbation, a rollout ends
at the failure thresholds) and ``paper`` (the paper's per-skill episode rules, :mod:`hot_warp.protocol`: no
perturbation, every rollout to its clip's end, a second pass over the same clips and seeds in an env without failure
thresholds). Two Open-Loop baselines drive the PD controllers directly with the reference's next-frame wrist pose and
finger angles, in the same env, on the same clips and seeds: ``open_loop_squeezed`` towards the clip's squeezed
``finger_target`` (the residual start's zero action), ``open_loop_paper`` towards its kinematic ``finger_q``.
"""

from __future__ import annotations

import copy
import json
import math
import os
import time

import numpy as np
import torch
from tensordict import TensorDict

from .assets.atomic import atomic_write_text
from .cli import UserError
from .config import EnvConfig, from_dict, set_failure_thresholds
from .env import TrackingEnv
from .hop.clips import CLIP_KEYS, FRAME_KEYS, ClipDataset
from .hop.skills import SKILL_TABLE
from .policy import load_actor
from .progress import progress
from .protocol import Trace, episode_success, hold_ends, paper_e_op, reference_trace
from .runs import best_record, dataset_assets, device_name, eval_split, read_run_config, select_skills

METHODS = ("hot", "open_loop_squeezed", "open_loop_paper")
"""The eval's methods: the policy; Open-Loop towards the clip's squeezed finger targets; Open-Loop towards its
kinematic finger angles (the paper's)."""
OPEN_LOOP_FINGERS = {"open_loop_squeezed": "target", "open_loop_paper": "kinematic", "open_loop": "target"}
"""Each Open-Loop method's ``ActionConfig.open_loop_fingers`` (``open_loop``: reports before 2026-12-20, squeezed)."""
PROTOCOLS = ("frame", "paper")
"""``frame``: ours (per-frame success, perturbed starts, failure ends a rollout); ``paper``: the paper's episode rules."""

DEFINITIONS = {
    "frame_success": "E_op < 5 cm, E_or < 30 deg and E_h < 5 cm (TerminationConfig.success_*)",
    "failure": "E_op > 10 cm or E_h > 10 cm (rollout ends; remaining frames unsuccessful)",
    "sr": "successful frames / all frames (pooled per skill)",
    "clip_sr": "rollouts whose every frame succeeded / rollouts",
    "errors": "mean over tracked frames (before failure); E_op, E_h in cm, E_or in deg",
    "contact_acc": "mean over tracked frames of the share of fingertips whose simulated object contact matches the reference label",
    "paper": "the paper's protocol (hot_warp/protocol.py): SR = episodes passing the skill's rule (skills without one: Move's) / episodes "
             "(reference SR: the clips' own reference passing it); "
             "no perturbation, deterministic actions, every episode to the clip's end; E_op the mean absolute per-axis keypoint error, "
             "errors averaged over all steps",
    "open_loop_squeezed": "PD towards the reference's next wrist pose and the clip's squeezed finger_target (the residual start's zero action)",
    "open_loop_paper": "PD towards the reference's next wrist pose and kinematic finger angles finger_q (the paper's Open-Loop)",
}


def rollout_batches(env, clip_ids: list[int], seeds: int, starts=(0,), horizon: int | None = None):
    """Reset ``env`` to each batch of the ``seeds`` × ``clip_ids`` × ``starts`` rollouts in turn and yield
    ``(batch, clips, steps)``: the batch's (clip, seed, start frame) jobs, every world's clip [N] (idle worlds repeat
    the last job's) and its step count [N] (to the clip's end, at most ``horizon``). A start frame at or past a clip's
    last frame is skipped for that clip. The reset's draws (seed and step counter) depend only on the batch's position,
    so every probe of a checkpoint sees the rollouts that :func:`rollout` scores, and two passes over one env (two
    checkpoints, or a checkpoint and its start) draw the same perturbations. The eval rolls out from frame 0 only.

    In a multi-object env each job runs in a world of its clip's object (``env.clip_object``, ``env.world_object``):
    ``batch`` then has an entry per world, None where the world idles (it replays its object's first clip)."""
    lens = env.ref.host["clip_len"]
    jobs = [(c, s, f) for s in range(seeds) for c in clip_ids for f in starts if f < lens[c] - 1]
    n = env.num_envs
    for b, batch in enumerate(_world_batches(env, jobs)):
        if env.multi_object:
            idle = [(int(np.nonzero(env.clip_object == o)[0][0]), 0, 0) for o in env.world_object]
            full = [j if j is not None else idle[w] for w, j in enumerate(batch)]
        else:
            full = batch + [batch[-1]] * (n - len(batch))
        clips = np.array([c for c, _, _ in full], dtype=np.int32)
        frames = np.array([f for _, _, f in full], dtype=np.int32)
        env.seed = 1000 + b * n
        env.step_counter.zero_()  # the reset streams are keyed by it: else the steps of earlier passes move them
        env.reset(clips=clips, frames=frames)
        steps = lens[clips] - 1 - frames
        yield batch, clips, steps if horizon is None else np.minimum(steps, horizon)


def _world_batches(env, jobs: list) -> list[list]:
    """``jobs`` in batches of the env's worlds: consecutive runs of ``num_envs`` (a one-object env), or, per batch,
    each world's next job of its object (a multi-object env; None: no job left for that world's object)."""
    n = env.num_envs
    if not env.multi_object:
        return [jobs[b : b + n] for b in range(0, len(jobs), n)]
    queues = [[j for j in jobs if env.clip_object[j[0]] == o] for o in range(len(env.objects))]
    batches = []
    while any(queues):
        batches.append([queues[o].pop(0) if queues[o] else None for o in env.world_object])
    return batches


def _busy(batch: list, n: int) -> np.ndarray:
    """[n] whether each world runs a job of ``batch`` (:func:`rollout_batches`)."""
    busy = np.zeros(n, dtype=bool)
    busy[[i for i, j in enumerate(batch) if j is not None]] = True
    return busy


def rollout(env, clip_ids: list[int], seeds: int, policy=None, starts=(0,), horizon: int | None = None,
            desc: str = "eval") -> dict[int, list[dict]]:
    """Roll out each clip ``seeds`` times from each of ``starts`` (default: frame 0) for at most ``horizon`` steps;
    return per-clip lists of per-rollout stats (``start`` names the rollout's first frame). A progress bar labelled
    ``desc`` counts the policy steps on a terminal."""
    n = env.num_envs
    out: dict[int, list[dict]] = {c: [] for c in clip_ids}
    lens = env.ref.host["clip_len"]
    job_steps = [min(lens[c] - 1 - f, lens[c] if horizon is None else horizon) for _ in range(seeds) for c in clip_ids for f in starts if f < lens[c] - 1]
    bar = progress(total=int(sum(max(job_steps[b : b + n]) for b in range(0, len(job_steps), n))), desc=desc, unit="step")
    for batch, _, steps in rollout_batches(env, clip_ids, seeds, starts, horizon):
        alive = _busy(batch, n)
        acc = {k: np.zeros(n) for k in ("e_op", "e_or", "e_h", "success", "tracked", "contact")}
        for t in range(int(steps[alive].max())):
            with torch.inference_mode():
                actions = policy(env_obs(env)) if policy is not None else None
            obs, _, done, info = env.step(actions, open_loop=policy is None)
            bar.update(1)
            m = info["metrics"].cpu().numpy()
            succ = info["frame_success"].cpu().numpy().astype(bool)
            d = done.cpu().numpy().astype(bool)
            to = info["time_outs"].cpu().numpy().astype(bool)
            bad = info["nonfinite"].cpu().numpy().astype(bool)
            active = alive & (t < steps) & ~bad
            alive &= ~bad  # a blown-up world is a failed rollout
            acc["e_op"][active] += m[active, 0]
            acc["e_or"][active] += m[active, 1]
            acc["e_h"][active] += m[active, 2]
            acc["success"][active] += succ[active]
            # share of fingertips whose simulated contact agrees with the reference label (the reward's metric)
            acc["contact"][active] += m[active, 4]
            acc["tracked"][active] += 1
            failed_now = active & d & ~to
            alive &= ~failed_now
            alive &= t + 1 < steps
        for i, job in enumerate(batch):
            if job is None:
                continue
            c, _, f = job
            tr = max(acc["tracked"][i], 1)
            out[c].append({"start": f, "frames": int(steps[i]), "tracked": int(acc["tracked"][i]), "success_frames": int(acc["success"][i]),
                           "e_op": acc["e_op"][i] / tr, "e_or": acc["e_or"][i] / tr, "e_h": acc["e_h"][i] / tr,
                           "contact_acc": acc["contact"][i] / tr})
    bar.close()
    return out


def paper_traces(env, clip_ids: list[int], seeds: int, policy=None, desc: str = "paper"):
    """Roll out each clip ``seeds`` times from frame 0 to its end in ``env`` (:func:`make_paper_env`: padded clips, no
    failure thresholds, no perturbation) and yield, per episode, ``(clip, trace, rule, reference)``: its
    :class:`~hot_warp.protocol.Trace`, its skill's paper rule (the skill record's ``paper_rule``, Move's for a skill
    without one and for a composition) and the clip's own reference trace (:func:`~hot_warp.protocol.reference_trace`).
    Both carry the clip's keyframe holds (:func:`~hot_warp.protocol.hold_ends` of its ``keyframe_frames``, the env's
    ``ref.clip_meta``), where Rotate checks. A world that blows up ends its trace there (the steps it did not reach fail)."""
    n, nb, ob = env.num_envs, env.bodies_per_world, env.obj_body
    host = env.ref.host
    kp = np.asarray(env.obj_kp_host, dtype=np.float64)
    scales = env.obj_scale.numpy()
    lens = host["clip_len"]
    job_steps = [int(lens[c]) - 2 for _ in range(seeds) for c in clip_ids]
    bar = progress(total=int(sum(max(job_steps[b : b + n]) for b in range(0, len(job_steps), n))), desc=desc, unit="step")
    per_clip: dict[int, tuple] = {}  # clip -> (its keyframe holds, its reference trace), the same for every seed

    def clip_holds_and_reference(c: int, ln: int) -> tuple:
        if c not in per_clip:
            first = int(host["clip_start"][c])
            clip = slice(first, first + ln + 1)  # the clip's own frames 0..ln (without the padding)
            holds = hold_ends(env.ref.clip_meta[c].get("keyframe_frames"), host["obj_pos"][clip], host["obj_quat"][clip])
            per_clip[c] = holds, reference_trace(host["wrist_pos"][clip], host["obj_pos"][clip], fps=float(env.fps), hold_ends=holds)
        return per_clip[c]

    for batch, clips, steps in rollout_batches(env, clip_ids, seeds):
        length = steps - 1  # the clips are padded by one frame: an episode is the original clip's steps
        horizon = int(length[_busy(batch, n)].max())
        wrist, obj, vel = (np.zeros((horizon, n, 3)) for _ in range(3))
        quat = np.zeros((horizon, n, 4))
        err = np.zeros((horizon, n, 3))
        reached = np.full(n, horizon)
        for t in range(horizon):
            with torch.inference_mode():
                actions = policy(env_obs(env)) if policy is not None else None
            _, _, _, info = env.step(actions, open_loop=policy is None)
            bar.update(1)
            q = env.state_0.body_q.numpy().reshape(n, nb, 7)
            qd = env.state_0.body_qd.numpy().reshape(n, nb, 6)
            wrist[t], obj[t], quat[t] = q[:, 0, :3], q[:, ob, :3], q[:, ob, 3:]
            vel[t] = qd[:, ob, :3]  # linear velocity of the object's COM, world frame
            err[t] = info["metrics"][:, :3].cpu().numpy()
            bad = info["nonfinite"].cpu().numpy().astype(bool)
            reached = np.where(bad & (reached == horizon), t, reached)
        for i, job in enumerate(batch):
            if job is None:
                continue
            c = job[0]
            ln = int(length[i])
            k = int(min(reached[i], ln))
            frames = int(host["clip_start"][c]) + 1 + np.arange(k)
            holds, ref = clip_holds_and_reference(c, ln)
            kp_w = kp[i % kp.shape[0]] if kp.ndim == 3 else kp
            e_op = paper_e_op(obj[:k, i], quat[:k, i], host["obj_pos"][frames], host["obj_quat"][frames], kp_w, float(scales[i]))
            trace = Trace(wrist_pos=wrist[:k, i], obj_pos=obj[:k, i], obj_vel=vel[:k, i], e_op=e_op, e_or=np.degrees(err[:k, i, 1]),
                          e_h=100.0 * err[:k, i, 2], table_height=0.0, length=ln, hold_ends=holds)
            skill = env.ref.skills[env.ref.skill_id[c]]
            rule = SKILL_TABLE[skill].paper_rule if skill in SKILL_TABLE else "move"  # a composition: Move's
            yield c, trace, rule, ref
    bar.close()


def paper_rollout(env, clip_ids: list[int], seeds: int, policy=None, desc: str = "paper") -> dict[int, list[dict]]:
    """Score each episode of :func:`paper_traces` by its skill's paper rule (:mod:`hot_warp.protocol`). Return per-clip
    lists of ``{"success", "steps", "length", "e_op", "e_or", "e_h"}`` (errors the episode's means: the paper's E_op
    [cm], E_or [deg], E_h [cm]) and ``reference``: whether the clip's own reference passes the rule."""

    def mean(x):
        return float(np.mean(x)) if len(x) else math.nan

    out: dict[int, list[dict]] = {c: [] for c in clip_ids}
    for c, trace, rule, ref in paper_traces(env, clip_ids, seeds, policy, desc):
        out[c].append({"success": episode_success(rule, trace), "reference": episode_success(rule, ref), "steps": trace.steps,
                       "length": int(trace.length), "rule": rule, "e_op": mean(trace.e_op), "e_or": mean(trace.e_or), "e_h": mean(trace.e_h)})
    return out


def env_obs(env) -> TensorDict:
    """The env's observation groups as the actor takes them (zero-copy views)."""
    t = env.torch
    return TensorDict({"policy": t["obs"], "privileged": t["privileged"]}, batch_size=[env.num_envs])


def summarise(per_clip: dict[int, list[dict]], skill_of: dict[int, str]) -> dict:
    """Per skill: the metrics pooled over its rollouts (SR over frames, clip SR over rollouts, mean errors in cm/deg)."""
    per_skill: dict[str, dict] = {}
    for skill in sorted(set(skill_of.values())):
        rolls = [r for c, rs in per_clip.items() if skill_of[c] == skill for r in rs]
        frames = sum(r["frames"] for r in rolls)
        per_skill[skill] = {
            "sr": sum(r["success_frames"] for r in rolls) / max(frames, 1),
            "clip_sr": float(np.mean([r["success_frames"] == r["frames"] for r in rolls])),
            "e_op_cm": 100.0 * float(np.mean([r["e_op"] for r in rolls])),
            "e_or_deg": math.degrees(float(np.mean([r["e_or"] for r in rolls]))),
            "e_h_cm": 100.0 * float(np.mean([r["e_h"] for r in rolls])),
            "contact_acc": float(np.mean([r["contact_acc"] for r in rolls])),
            "rollouts": len(rolls),
            "frames": frames,
        }
    return {"per_skill": per_skill}


def summarise_paper(per_clip: dict[int, list[dict]], skill_of: dict[int, str]) -> dict:
    """Per skill: the paper protocol's SR (successful episodes / episodes), mean errors (cm / deg) over episodes and
    ``reference_sr``, the share of episodes whose clip's reference itself passes the rule (what a perfect tracker gets)."""
    per_skill: dict[str, dict] = {}
    for skill in sorted(set(skill_of.values())):
        rolls = [r for c, rs in per_clip.items() if skill_of[c] == skill for r in rs]
        per_skill[skill] = {
            "sr": float(np.mean([r["success"] for r in rolls])),
            "e_op_cm": float(np.mean([r["e_op"] for r in rolls])),
            "e_or_deg": float(np.mean([r["e_or"] for r in rolls])),
            "e_h_cm": float(np.mean([r["e_h"] for r in rolls])),
            "episodes": len(rolls),
            "rule": rolls[0]["rule"],
            "reference_sr": float(np.mean([r["reference"] for r in rolls])),
        }
    return {"per_skill": per_skill}


OUTCOMES = ("complete", "recovered_complete", "off_position", "off_orientation", "dropped", "recovered_dropped_again",
            "recovered_off_pose")
"""How an episode of :func:`hot_warp.recovery.recovery_rollout` ended: complete (without a recovery, or after one); never dropped but
off the final pose (by more than ``done_pos``, else by more than ``done_rot`` only); dropped and never recovered (no
plan, or still waiting at the end); recovered and dropped again; recovered, not dropped again, off the final pose."""


def outcome_lines(rows: list[tuple[str, dict]]) -> list[str]:
    """A markdown table of how episodes ended: one row per pass of each (label, per-skill row of
    :func:`hot_warp.recovery.summarise_recovery`)."""
    lines = ["| " + " | ".join(("episodes of", "pass") + OUTCOMES) + " |", "|" + "---|" * (len(OUTCOMES) + 2)]
    for label, v in rows:
        for name, key in (("without", "outcomes"), ("with recovery", "outcomes_recover")):
            if key in v:
                lines.append(f"| {label} | {name} | " + " | ".join(str(v[key][k]) for k in OUTCOMES) + " |")
    return lines


def _method_policy(env, method: str, policy):
    """The rollout policy of ``method`` (None: Open-Loop, with its finger targets set in ``env``)."""
    if method in OPEN_LOOP_FINGERS:
        env.set_open_loop_fingers(OPEN_LOOP_FINGERS[method])
        return None
    return policy


def evaluate(env, policy, seeds: int, methods=METHODS, paper_env=None) -> dict:
    """Each method's frame-protocol :func:`summarise` over every clip of ``env`` × ``seeds`` and, with ``paper_env``
    (:func:`make_paper_env` on the same clips), its paper-protocol :func:`summarise_paper` under ``"paper"``.
    ``hot`` (or any name that is not an Open-Loop's): ``policy``; ``open_loop_squeezed``, ``open_loop_paper``: the
    Open-Loops (:data:`OPEN_LOOP_FINGERS`). ``env`` None: the paper protocol alone. A multi-object env's results add
    ``per_object``: each object's summaries over its own clips (the pooled ones stay beside them)."""
    first = env if env is not None else paper_env
    clip_ids = list(range(first.ref.num_clips))
    skill_of = {c: first.ref.skills[first.ref.skill_id[c]] for c in clip_ids}

    def summary(per_clip, summarise_fn):
        out = summarise_fn(per_clip, skill_of)
        if first.multi_object:
            out["per_object"] = {o: summarise_fn({c: r for c, r in per_clip.items() if first.clip_object[c] == k}, skill_of)["per_skill"]
                                 for k, o in enumerate(first.objects)}
        return out

    result = {}
    for m in methods:
        result[m] = {}
        if env is not None:
            t0 = time.time()
            per_clip = rollout(env, clip_ids, seeds, _method_policy(env, m, policy), desc=f"eval {m}")
            result[m] = summary(per_clip, summarise)
            result[m]["wall_s"] = time.time() - t0
        if paper_env is not None:
            t0 = time.time()
            per_clip = paper_rollout(paper_env, clip_ids, seeds, _method_policy(paper_env, m, policy), desc=f"paper {m}")
            result[m]["paper"] = dict(summary(per_clip, summarise_paper), wall_s=time.time() - t0)
    for e in (env, paper_env):
        if e is not None:
            e.set_open_loop_fingers("target")
    return result


def load_policy(checkpoint: str, env):
    """The deterministic (mean-action) policy of a checkpoint written by ``hot_warp.train`` (or distill)."""
    saved = read_run_config(os.path.dirname(os.path.abspath(checkpoint)))
    return load_actor(checkpoint, env, saved["preset"]), saved


def padded(ds: ClipDataset, clips, length: int | None = None) -> ClipDataset:
    """A :class:`~hot_warp.hop.clips.ClipDataset` of ``clips`` (indices into ``ds``, in that order), each with its last
    frame repeated once, or up to ``length`` frames: stepping into a clip's last frame then does not end the episode
    (the env's time-out is on the padded frame), so that frame's simulated state is not replaced by a reset."""
    idx = np.asarray(clips, dtype=np.int64).reshape(-1)
    lens = np.maximum(ds.clip_len[idx] + 1, length or 0).astype(np.int64)
    frames = np.concatenate([np.minimum(np.arange(n) + ds.clip_start[i], ds.clip_start[i] + ds.clip_len[i] - 1) for i, n in zip(idx, lens)])
    arrays = {k: getattr(ds, k)[frames] for k in FRAME_KEYS}
    arrays.update(clip_len=lens, clip_start=np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64), skill_id=ds.skill_id[idx].copy())
    assert set(arrays) == set(FRAME_KEYS) | set(CLIP_KEYS)
    manifest = dict(ds.manifest)
    if "clips" in manifest:
        manifest["clips"] = [manifest["clips"][int(i)] for i in idx]
    return ClipDataset(manifest=manifest, **arrays)


def clip_count(test_ds) -> int:
    """The clips of ``test_ds``: one ClipDataset, or a list of them (one per object of a multi-object env)."""
    return sum(len(ds.clip_start) for ds in _as_list(test_ds))


def _as_list(test_ds) -> list:
    return list(test_ds) if isinstance(test_ds, (list, tuple)) else [test_ds]


def make_eval_env(env_cfg: EnvConfig, test_ds, num_envs: int, perturb_scale: float) -> TrackingEnv:
    """The evaluation env on ``test_ds`` (a ClipDataset, or a list, one per object of ``env_cfg.objects``):
    ``env_cfg`` with the nominal object, no pushes, episodes as long as the longest clip, the initial-state
    perturbation at ``perturb_scale`` of the training's and the metric's failure thresholds (``TerminationConfig``'s
    defaults, whatever ``--termination`` the run trained with: frame SR stays one rule across runs)."""
    set_failure_thresholds(env_cfg.termination)
    env_cfg.num_envs = num_envs
    env_cfg.scale_prob = 0.0  # evaluate on the nominal object
    env_cfg.perturb.push_prob = 0.0  # and without pushes (training-time randomisation)
    env_cfg.episode_length = int(max(np.max(ds.clip_len) for ds in _as_list(test_ds)))
    env_cfg.perturb_scale = perturb_scale
    return TrackingEnv(env_cfg, test_ds)


def make_paper_env(env_cfg: EnvConfig, test_ds, num_envs: int) -> TrackingEnv:
    """The paper protocol's env on ``test_ds`` (same clip indices): a copy of ``env_cfg`` with the nominal object, no
    pushes, no initial-state perturbation, no failure thresholds, and every clip padded by one frame (:func:`padded`)
    so the state after its last step is simulated, not reset."""
    cfg = copy.deepcopy(env_cfg)
    cfg.num_envs = num_envs
    cfg.scale_prob = 0.0
    cfg.perturb.push_prob = 0.0
    cfg.perturb_scale = 0.0
    set_failure_thresholds(cfg.termination, math.inf)
    pad = [padded(ds, np.arange(len(ds.clip_start))) for ds in _as_list(test_ds)]
    cfg.episode_length = int(max(np.max(p.clip_len) for p in pad))
    return TrackingEnv(cfg, pad if isinstance(test_ds, (list, tuple)) else pad[0])


def run_config(checkpoint: str, device: str | None = None) -> EnvConfig:
    """The env configuration of ``checkpoint``'s run (``device`` overrides its device)."""
    cfg = from_dict(EnvConfig, read_run_config(os.path.dirname(os.path.abspath(checkpoint)))["env"])
    if device:
        cfg.device = device
    return cfg


def checkpoint_config(checkpoint: str, device: str | None = None, objects: tuple[str, ...] | None = None) -> EnvConfig:
    """``checkpoint``'s run env (on ``device``, else the run's); ``objects`` (in the test clips' order) replace the
    run's: a multi-object policy on some of its objects, or on objects it did not train on."""
    return _on_objects(run_config(checkpoint, device), objects)


def _on_objects(env_cfg: EnvConfig, objects: tuple[str, ...] | None) -> EnvConfig:
    """``env_cfg`` with ``objects`` (None: its own) as its object set."""
    if objects is not None and tuple(objects) != env_cfg.object_set():
        env_cfg.obj, env_cfg.objects, env_cfg.object_split = objects[0], tuple(objects) if len(objects) > 1 else (), ()
    return env_cfg


def checkpoint_paper_env(checkpoint: str, test_ds, num_envs: int, device: str | None = None,
                         objects: tuple[str, ...] | None = None):
    """(env, policy): the paper protocol's env (:func:`make_paper_env`) on ``test_ds`` in ``checkpoint``'s run env
    (:func:`checkpoint_config`) and the checkpoint's deterministic policy (:func:`load_policy`)."""
    env = make_paper_env(checkpoint_config(checkpoint, device, objects), test_ds, num_envs)
    return env, load_policy(checkpoint, env)[0]


def diag_paper_env(checkpoint: str, data: str, skill: str, clips: int, seeds: int, num_envs: int, device: str | None = None,
                   residual: bool = False):
    """(ds, env, policy) of the bench/diag scripts: the first ``clips`` test clips of ``skill`` in ``data`` (its test
    split, else its train split), the paper protocol's env on them in the checkpoint's run env on the clips' object (at
    most ``num_envs`` worlds, enough for ``seeds`` rollouts a clip) with the squeezed finger targets (the squeezed
    Open-Loop, and a residual policy's base), and the checkpoint's policy.

    Raises:
        UserError: ``residual`` and the checkpoint's run is not a residual policy (its finger actions are absolute
            targets, so its zero action is not the squeezed Open-Loop).
    """
    ds = select_skills(eval_split(data), [skill])
    ds = ds.subset(list(range(min(clips, len(ds.clip_start)))))
    env, policy = checkpoint_paper_env(checkpoint, ds, min(num_envs, len(ds.clip_start) * seeds), device, (dataset_assets(ds, data)[1],))
    if residual and env.cfg.action.finger_residual <= 0.0:
        raise UserError(f"{checkpoint} is not a residual policy (its finger actions are absolute targets)")
    env.set_open_loop_fingers("target")
    return ds, env, policy


def evaluate_checkpoint(checkpoint: str, test_ds, seeds: int = 3, device: str | None = None, num_envs: int = 256,
                        perturb_scale: float = 0.3, protocol: str = "both", objects: tuple[str, ...] | None = None) -> dict:
    """The report (:func:`report_dict`) of a checkpoint and both Open-Loops on ``test_ds`` in its run's env, under
    ``protocol`` (``frame``, ``paper`` or ``both``). ``objects`` (``test_ds``' objects, in its order) replaces the run's
    objects in that env: a policy evaluated on objects it did not train on; the report's ``train_objects`` are the run's."""
    env_cfg = run_config(checkpoint, device)
    train_objects = env_cfg.object_set()
    env_cfg = _on_objects(env_cfg, objects)
    return evaluate_config(env_cfg, test_ds, seeds, num_envs, perturb_scale, protocol, checkpoint, train_objects)


def evaluate_config(env_cfg: EnvConfig, test_ds, seeds: int, num_envs: int, perturb_scale: float, protocol: str = "both",
                    checkpoint: str | None = None, train_objects: tuple[str, ...] | None = None) -> dict:
    """The report of ``checkpoint``'s policy (None: the Open-Loops alone) and both Open-Loops on ``test_ds`` in envs of
    ``env_cfg`` under ``protocol``: the frame protocol's env (:func:`make_eval_env`) and the paper's
    (:func:`make_paper_env`), the same clips and seeds; ``train_objects``: the policy's (:func:`report_dict`)."""
    if protocol not in ("frame", "paper", "both"):
        raise ValueError(f"protocol must be frame, paper or both, got {protocol!r}")
    jobs = min(num_envs, clip_count(test_ds) * seeds)
    jobs = max(jobs, len(env_cfg.world_pattern()))  # a multi-object env: a world of every object
    paper_env = make_paper_env(env_cfg, test_ds, jobs) if protocol in ("paper", "both") else None
    env = make_eval_env(env_cfg, test_ds, jobs, perturb_scale) if protocol in ("frame", "both") else None
    first = env if env is not None else paper_env
    policy = load_policy(checkpoint, first)[0] if checkpoint else None
    methods = METHODS if checkpoint else METHODS[1:]
    res = evaluate(env, policy, seeds, methods, paper_env)
    return report_dict(first, res, test_ds, seeds, checkpoint, perturb_scale, train_objects)


class Validator:
    """Rollouts of one run's checkpoints on validation clips (never the test split) under both protocols, its two envs
    built once (the frame protocol's at ``perturb_scale``, the paper's): every call sees the same rollouts (clips, seeds,
    perturbations: :func:`rollout_batches`), so the results of two checkpoints pair up. ``env_cfg``: the run's env."""

    def __init__(self, env_cfg: EnvConfig, val_ds, seeds: int = 1, num_envs: int = 256, perturb_scale: float = 0.3):
        cfg = copy.deepcopy(env_cfg)
        jobs = max(min(num_envs, clip_count(val_ds) * seeds), len(cfg.world_pattern()))
        self.paper_env = make_paper_env(cfg, val_ds, jobs)
        self.env = make_eval_env(cfg, val_ds, jobs, perturb_scale)
        self.seeds = seeds
        self.clip_ids = list(range(self.env.ref.num_clips))

    def rollouts(self, checkpoint: str, name: str = "checkpoint") -> dict:
        """``checkpoint``'s deterministic policy on the clips: ``{"success_frames", "frames"}`` per rollout (frame
        protocol) and ``"paper_success"`` per episode (the paper's), in one order for every checkpoint."""
        policy = load_policy(checkpoint, self.env)[0]
        frame = [r for rs in rollout(self.env, self.clip_ids, self.seeds, policy, desc=f"validation {name}").values() for r in rs]
        paper = [r for rs in paper_rollout(self.paper_env, self.clip_ids, self.seeds, policy, desc=f"validation {name}").values()
                 for r in rs]
        return {"success_frames": [r["success_frames"] for r in frame], "frames": [r["frames"] for r in frame],
                "paper_success": [bool(r["success"]) for r in paper]}


def paired_gain(new: dict, old: dict) -> dict:
    """How ``new`` compares with ``old`` on the same rollouts (two results of :meth:`Validator.rollouts`): each one's
    pooled frame SR and paper SR, and the frame SR gain with its standard error over the paired rollouts
    (``gain_se``: std of the per-rollout differences in successful frames, ddof 1, × sqrt(n) / all frames)."""
    frames = float(sum(old["frames"]))
    d = np.asarray(new["success_frames"], dtype=float) - np.asarray(old["success_frames"], dtype=float)
    se = float(np.std(d, ddof=1) * math.sqrt(len(d)) / frames) if len(d) > 1 else math.inf

    def sr(r):
        return {"frame_sr": sum(r["success_frames"]) / frames, "paper_sr": float(np.mean(r["paper_success"]))}

    return {"new": sr(new), "old": sr(old), "gain": float(d.sum() / frames), "gain_se": se, "rollouts": len(d)}


def report_dict(env, res, test_ds, seeds, checkpoint, perturb_scale, train_objects: tuple[str, ...] | None = None) -> dict:
    """The report of the results ``res`` (per method: :func:`summarise`'s, with :func:`summarise_paper`'s under
    ``paper``) with what produced them; ``records`` lists every (method, protocol, skill) row flat.
    A multi-object env's records are per object and skill, each with its ``object``. ``train_objects`` given (the
    objects the policy trained on): the report names them and every record says whether its object was ``seen``."""
    records = []
    for m, r in res.items():
        for protocol, summary in (("frame", r), ("paper", r.get("paper", {}))):
            groups = summary.get("per_object", {}).items() if env.multi_object else [(None, summary.get("per_skill", {}))]
            for obj, rows in groups:
                for skill, v in rows.items():
                    records.append({"skill": skill, "method": m, "protocol": protocol, "sr": v["sr"], "clip_sr": v.get("clip_sr"),
                                    "e_op": v["e_op_cm"], "e_or": v["e_or_deg"], "e_h": v["e_h_cm"],
                                    "episodes": v.get("rollouts", v.get("episodes"))} | ({"object": obj} if obj else {})
                                   | ({"reference_sr": v["reference_sr"]} if "reference_sr" in v else {})
                                   | ({"seen": (obj or env.objects[0]) in train_objects} if train_objects else {}))
    objects = {"objects": list(env.objects)} if env.multi_object else {}
    if train_objects:
        objects["train_objects"] = list(train_objects)
    best = best_record(checkpoint)
    if best:
        objects["best"] = best  # a validating run's best.pt: which check it is
    return {"device": device_name(env), "hand": env.cfg.hand, "object": "+".join(env.objects), **objects, "clips": clip_count(test_ds),
            "seeds": seeds, "perturb_scale": perturb_scale, "checkpoint": checkpoint, "date": time.strftime("%Y-%m-%d"),
            "protocols": sorted({rec["protocol"] for rec in records}, key=PROTOCOLS.index), "definitions": DEFINITIONS,
            "methods": res, "records": records}


def markdown(report: dict) -> str:
    """The report as markdown: a table per protocol (ours per frame, then the paper's per episode), a row per method
    and skill (reports from before the paper protocol have the first one only)."""
    lines = [f"# HOT evaluation — {report['hand']} / {report['object']}", "",
             f"device: {report['device']} · clips: {report['clips']} · seeds: {report['seeds']} · perturbation scale: "
             f"{report['perturb_scale']} · date: {report['date']}", f"checkpoint: `{report.get('checkpoint')}`", ""]
    best = report.get("best")
    if best:  # a validating run's best.pt
        what = "the run's start" if best["iteration"] == "start" else f"iteration {best['iteration']}"
        lines[-1:-1] = [f"best.pt is {what}: on the run's held-out training clips {100 * best['frame_sr']:.1f}% frame SR / "
                        f"{100 * best['paper_sr']:.1f}% paper SR, the start {100 * best['start_frame_sr']:.1f}% / "
                        f"{100 * best['start_paper_sr']:.1f}% (best.json)"]
    def rows(summary: dict) -> list:  # a multi-object report's rows are per object and skill ("bottle: grasp")
        if "per_object" in summary:
            return [(f"{o}: {s}", v) for o, skills in summary["per_object"].items() for s, v in skills.items()]
        return list(summary.get("per_skill", {}).items())

    frame = [(m, s, v) for m, r in report["methods"].items() for s, v in rows(r)]
    paper = [(m, s, v) for m, r in report["methods"].items() for s, v in rows(r.get("paper", {}))]
    if frame:
        if paper:
            lines += [f"## Frame protocol (ours: per-frame success, perturbation scale {report['perturb_scale']}, a rollout ends at failure)", ""]
        lines += ["| method | skill | SR | clip SR | E_op [cm] | E_or [deg] | E_h [cm] | contact acc. | rollouts |", "|---|---|---|---|---|---|---|---|---|"]
        for m, s, v in frame:
            ca = f"{100 * v['contact_acc']:.1f}%" if "contact_acc" in v else "–"
            lines.append(f"| {m} | {s} | {100 * v['sr']:.1f}% | {100 * v['clip_sr']:.1f}% | {v['e_op_cm']:.2f} | {v['e_or_deg']:.2f} | "
                         f"{v['e_h_cm']:.2f} | {ca} | {v['rollouts']} |")
        lines.append("")
    if paper:
        lines += ["## Paper protocol (per-episode rules of hot_warp/protocol.py, no perturbation, every episode to its end)", "",
                  "| method | skill | rule | SR | reference SR | E_op [cm] (keypoints) | E_or [deg] | E_h [cm] | episodes |", "|---|---|---|---|---|---|---|---|---|"]
        for m, s, v in paper:
            lines.append(f"| {m} | {s} | {v['rule']} | {100 * v['sr']:.1f}% | {100 * v['reference_sr']:.1f}% | {v['e_op_cm']:.2f} | {v['e_or_deg']:.2f} | {v['e_h_cm']:.2f} | "
                         f"{v['episodes']} |")
        lines.append("")
    rec = report.get("recovery")
    if rec:
        lines += [f"## Recovery after a drop ({rec['method']}, push scale {rec['push_scale']}, at most {rec['max_recoveries']} per episode)", "",
                  "| skill | completion | completion with recovery | drops | drops with recovery | recoveries | episodes |",
                  "|---|---|---|---|---|---|---|"]
        for s, v in rec["per_skill"].items():
            lines.append(f"| {s} | {100 * v['completion']:.1f}% | {100 * v['completion_recover']:.1f}% | {v['drops']} | {v['drops_recover']} | "
                         f"{v['recoveries']} | {v['episodes']} |")
        lines += ["", "How the episodes ended:", ""] + outcome_lines(list(rec["per_skill"].items()))
        lines += ["", f"Recovery: {rec['definition']}", ""]
    lines += ["Definitions: " + "; ".join(f"{k}: {v}" for k, v in report["definitions"].items()), ""]
    return "\n".join(lines)


def write_report(report: dict, json_path: str) -> None:
    """Write the report as ``json_path`` and its markdown table beside it (``.md``), and print the table."""
    atomic_write_text(json_path, json.dumps(report, indent=1) + "\n")
    md = markdown(report)
    atomic_write_text(os.path.splitext(json_path)[0] + ".md", md)
    print(md, flush=True)
