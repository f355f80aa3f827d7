"""Rollouts of a policy or of the Open-Loop baseline on test clips, and the paper's metrics (SR, clip SR, E_op, E_or,
E_h, contact accuracy; definitions in :data:`DEFINITIONS` and docs/metrics.md), as a report dict, JSON and markdown.

The Open-Loop baseline drives the PD controllers directly with the reference's next-frame wrist pose and finger
angles, in the same env, on the same clips and seeds.
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np
import torch
from tensordict import TensorDict

from .assets.atomic import atomic_write_text
from .config import EnvConfig, from_dict
from .env import TrackingEnv
from .policy import load_actor
from .progress import progress
from .runs import device_name, read_run_config

DEFINITIONS = {
    "frame_success": "E_op < 5 cm, E_or < 30 deg and E_h < 5 cm (TerminationConfig.success_*; E_or since session 14)",
    "failure": "E_op > 10 cm or E_h > 10 cm (rollout ends; remaining frames unsuccessful)",
    "sr": "successful frames / all frames (pooled per skill)",
    "clip_sr": "rollouts whose every frame succeeded / rollouts",
    "errors": "mean over tracked frames (before failure); E_op, E_h in cm, E_or in deg",
    "contact_acc": "mean over tracked frames of the share of fingertips whose simulated object contact matches the reference label",
}


def rollout_batches(env, clip_ids: list[int], seeds: int, starts=(0,), horizon: int | None = None):
    """Reset ``env`` to each batch of the ``seeds`` × ``clip_ids`` × ``starts`` rollouts in turn and yield
    ``(batch, clips, steps)``: the batch's (clip, seed, start frame) jobs, every world's clip [N] (idle worlds repeat
    the last job's) and its step count [N] (to the clip's end, at most ``horizon``). A start frame at or past a clip's
    last frame is skipped for that clip. The reset seed depends only on the batch's position, so every probe of a
    checkpoint sees the rollouts that :func:`rollout` scores. The eval rolls out from frame 0 only."""
    lens = env.ref.host["clip_len"]
    jobs = [(c, s, f) for s in range(seeds) for c in clip_ids for f in starts if f < lens[c] - 1]
    n = env.num_envs
    for b in range(0, len(jobs), n):
        batch = jobs[b : b + n]
        pad = [batch[-1]] * (n - len(batch))
        clips = np.array([c for c, _, _ in batch + pad], dtype=np.int32)
        frames = np.array([f for _, _, f in batch + pad], dtype=np.int32)
        env.seed = 1000 + b
        env.reset(clips=clips, frames=frames)
        steps = lens[clips] - 1 - frames
        yield batch, clips, steps if horizon is None else np.minimum(steps, horizon)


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
        alive = np.ones(n, dtype=bool)
        alive[len(batch) :] = False
        acc = {k: np.zeros(n) for k in ("e_op", "e_or", "e_h", "success", "tracked", "contact")}
        for t in range(int(steps[: len(batch)].max())):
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
        for i, (c, _, f) in enumerate(batch):
            tr = max(acc["tracked"][i], 1)
            out[c].append({"start": f, "frames": int(steps[i]), "tracked": int(acc["tracked"][i]), "success_frames": int(acc["success"][i]),
                           "e_op": acc["e_op"][i] / tr, "e_or": acc["e_or"][i] / tr, "e_h": acc["e_h"][i] / tr,
                           "contact_acc": acc["contact"][i] / tr})
    bar.close()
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


def evaluate(env, policy, seeds: int, methods=("hot", "open_loop")) -> dict:
    """Each method's :func:`summarise` over every clip of the env × ``seeds`` (``hot``: ``policy``; ``open_loop``)."""
    clip_ids = list(range(env.ref.num_clips))
    skill_of = {c: env.ref.skills[env.ref.skill_id[c]] for c in clip_ids}
    result = {}
    for m in methods:
        t0 = time.time()
        per_clip = rollout(env, clip_ids, seeds, policy if m == "hot" else None, desc=f"eval {m}")
        result[m] = summarise(per_clip, skill_of)
        result[m]["wall_s"] = time.time() - t0
    return result


def load_policy(checkpoint: str, env):
    """The deterministic (mean-action) policy of a checkpoint written by ``hot_warp.train`` (or distill)."""
    saved = read_run_config(os.path.dirname(os.path.abspath(checkpoint)))
    return load_actor(checkpoint, env, saved["preset"]), saved


def make_eval_env(env_cfg: EnvConfig, test_ds, num_envs: int, perturb_scale: float) -> TrackingEnv:
    """The evaluation env on ``test_ds``: ``env_cfg`` with the nominal object, no pushes, episodes as long as the
    longest clip and the initial-state perturbation at ``perturb_scale`` of the training's."""
    env_cfg.num_envs = num_envs
    env_cfg.scale_prob = 0.0  # evaluate on the nominal object
    env_cfg.perturb.push_prob = 0.0  # and without pushes (training-time randomisation)
    env_cfg.episode_length = int(np.max(test_ds.clip_len))
    env_cfg.perturb_scale = perturb_scale
    return TrackingEnv(env_cfg, test_ds)


def evaluate_checkpoint(checkpoint: str, test_ds, seeds: int = 3, device: str | None = None, num_envs: int = 256,
                        perturb_scale: float = 0.3) -> dict:
    """The report (:func:`report_dict`) of a checkpoint and Open-Loop on ``test_ds`` in its run's env."""
    saved = read_run_config(os.path.dirname(os.path.abspath(checkpoint)))
    env_cfg = from_dict(EnvConfig, saved["env"])
    if device:
        env_cfg.device = device
    jobs = len(test_ds.clip_start) * seeds
    env = make_eval_env(env_cfg, test_ds, min(num_envs, jobs), perturb_scale)
    policy, _ = load_policy(checkpoint, env)
    res = evaluate(env, policy, seeds)
    return report_dict(env, res, test_ds, seeds, checkpoint, perturb_scale)


def report_dict(env, res, test_ds, seeds, checkpoint, perturb_scale) -> dict:
    """The report of the results ``res`` (per method: :func:`summarise`'s) with what produced them."""
    return {"device": device_name(env), "hand": env.cfg.hand, "object": env.cfg.obj, "clips": int(len(test_ds.clip_start)),
            "seeds": seeds, "perturb_scale": perturb_scale, "checkpoint": checkpoint, "date": time.strftime("%Y-%m-%d"),
            "definitions": DEFINITIONS, "methods": res}


def markdown(report: dict) -> str:
    """The report as a markdown table, a row per method and skill."""
    lines = [f"# HOT evaluation — {report['hand']} / {report['object']}", "",
             f"device: {report['device']} · clips: {report['clips']} · seeds: {report['seeds']} · perturbation scale: "
             f"{report['perturb_scale']} · date: {report['date']}", f"checkpoint: `{report.get('checkpoint')}`", "",
             "| method | skill | SR | clip SR | E_op [cm] | E_or [deg] | E_h [cm] | contact acc. | rollouts |", "|---|---|---|---|---|---|---|---|---|"]
    for m, r in report["methods"].items():
        for s, v in r["per_skill"].items():
            ca = f"{100 * v['contact_acc']:.1f}%" if "contact_acc" in v else "–"
            lines.append(f"| {m} | {s} | {100 * v['sr']:.1f}% | {100 * v['clip_sr']:.1f}% | {v['e_op_cm']:.2f} | {v['e_or_deg']:.2f} | "
                         f"{v['e_h_cm']:.2f} | {ca} | {v['rollouts']} |")
    lines += ["", "Definitions: " + "; ".join(f"{k}: {v}" for k, v in report["definitions"].items()), ""]
    return "\n".join(lines)


def write_report(report: dict, json_path: str) -> None:
    """Write the report as ``json_path`` and its markdown table beside it (``.md``), and print the table."""
    atomic_write_text(json_path, json.dumps(report, indent=1) + "\n")
    md = markdown(report)
    atomic_write_text(os.path.splitext(json_path)[0] + ".md", md)
    print(md, flush=True)
