"""Does a teacher beat its start on the objective PPO optimises? Two checkpoints in the run's training env.

Rolls a checkpoint and a baseline (default: the run's ``start.pt``, the policy before any update) out in the env the
run trained in (its config.json: object scaling, pushes, reference state initialisation at random frames, early
termination on failure, the training's perturbation at ``--perturb-scale``), from the same first resets (same env seed and step counter), each
for ``--steps`` policy steps over ``--num-envs`` worlds, with the mean action (``--noise 0``) and with Gaussian noise of
std ``--noise`` on it (``--noise 0``: the mean action only; by default the run's own exploration std per action component, as
the checkpoint's actor holds it: ``Policy/mean_std`` in TensorBoard). Per arm (markdown to stdout):

* ``reward``: the mean per-step reward (the multiplicative imitation reward PPO maximises);
* ``frame SR``: the share of world-steps that pass the frame success rule (the training's ``/metrics/frame_success``);
* ``failures / 1k steps``: episodes ended by a failure threshold (not a time-out) per 1,000 world-steps;
* ``episode``: the mean length of the episodes that ended [steps];
* the mean of each reward term (``r_p`` ... ``r_contact``): which of them the training moved;
* ``E_op / E_h by age``: the mean object-position and wrist errors [cm] in the same bins (a residual wrist target that
  accumulates the wrist actions drifts with age; one around the reference does not);
* ``frame SR by age``: the frame SR of the world-steps binned by the steps since their episode's reset (``--age-bins``
  edges): a policy better just after a reset and worse late in an episode loses over the long horizons that the
  evaluation's full clips from frame 0 have and short training episodes rarely reach.

``--episode-length`` replaces the run's episode length (the training caps an episode at it; a clip that ends first ends
it too), so that late ages are reached.

Not applied: the stage-2 friction/mass multipliers (HotVecEnv redraws them; this script keeps the object as built) and
the difficulty-weighted clip sampling (clips are drawn uniformly).

A training run that lifts the training objective but not the held-out checks points at the objective or the
training distribution; one that lowers both points at the update.

Usage:
    python bench/diag/train_objective.py --checkpoint RUN/model_N.pt --data DIR --skill catch [--split train]
        [--baseline RUN/start.pt] [--steps 300] [--num-envs 128] [--noise STD] [--perturb-scale 1.0]

128 Catch worlds × 300 steps × 4 arms take about 3 minutes on 2 CPU cores.
"""

from __future__ import annotations

import json
import os

import numpy as np
import torch

from hot_warp.cli import markdown_stdout, rollout_parser, run_cli
from hot_warp.constants import WRIST_ACTIONS
from hot_warp.env import TrackingEnv
from hot_warp.evaluation import env_obs, load_policy, run_config
from hot_warp.runs import load_split, select_skills


def measure(env: TrackingEnv, policy, steps: int, noise, seed: int, edges: list[int]) -> dict:
    """One arm: ``policy``'s mean action (+ N(0, noise²); ``noise`` a float or a per-component tensor) for ``steps`` steps from a reset of ``env`` at ``seed``;
    the frame SR binned by steps since reset at ``edges`` (bin k: edges[k-1] <= age < edges[k]; the last open)."""
    env.seed = seed
    env.step_counter.zero_()  # the reset and push streams are keyed by it: every arm draws the same first resets
    env.reset()
    gen = torch.Generator(device=env.torch["obs"].device).manual_seed(seed)
    reward = success = 0.0
    failures = ended = ended_len = 0
    length = torch.zeros(env.num_envs, device=env.torch["obs"].device)
    bins = torch.tensor(edges, dtype=torch.float32, device=length.device)
    hits, counts = np.zeros(len(edges) + 1), np.zeros(len(edges) + 1)
    err = np.zeros((len(edges) + 1, 2))  # summed E_op, E_h [m] per age bin
    terms = np.zeros(len(env.term_names))  # summed mean reward terms
    for _ in range(steps):
        with torch.inference_mode():
            a = policy(env_obs(env))
            if torch.is_tensor(noise) or noise > 0.0:
                a = a + noise * torch.randn(a.shape, generator=gen, device=a.device)
        _, r, done, info = env.step(a, open_loop=False)
        length += 1
        d = done.bool()
        reward += float(r.mean())
        terms += info["reward_terms"].float().mean(dim=0).cpu().numpy()
        ok = info["frame_success"].float()
        success += float(ok.mean())
        k = torch.bucketize(length - 1, bins, right=True)  # this step's age: steps since the reset before it
        hits += torch.bincount(k, weights=ok, minlength=len(edges) + 1).cpu().numpy()
        counts += torch.bincount(k, minlength=len(edges) + 1).cpu().numpy()
        for j, col in enumerate((0, 2)):  # metrics: E_op, E_or, E_h, ...
            err[:, j] += torch.bincount(k, weights=info["metrics"][:, col].float(), minlength=len(edges) + 1).cpu().numpy()
        failures += int((d & ~info["time_outs"].bool()).sum())
        ended += int(d.sum())
        ended_len += float(length[d].sum())
        length[d] = 0
    n = steps * env.num_envs
    return {"reward": reward / steps, "frame_sr": success / steps, "failures_per_1k": 1000.0 * failures / n,
            "episode": ended_len / max(ended, 1), "episodes_ended": ended,
            "terms": dict(zip(env.term_names, (terms / steps).tolist())),
            "sr_by_age": [float(h / c) if c else None for h, c in zip(hits, counts)], "steps_by_age": counts.astype(int).tolist(),
            "e_op_cm_by_age": [100.0 * float(e / c) if c else None for e, c in zip(err[:, 0], counts)],
            "e_h_cm_by_age": [100.0 * float(e / c) if c else None for e, c in zip(err[:, 1], counts)]}


def run_std(checkpoint: str, device) -> tuple[torch.Tensor, str]:
    """The checkpoint's fixed exploration std per action component (its actor's distribution) and a label for it."""
    std = torch.load(checkpoint, map_location="cpu", weights_only=False)["actor_state_dict"]["distribution.std_param"]
    wrist, fingers = float(std[:WRIST_ACTIONS].mean()), float(std[WRIST_ACTIONS:].mean())
    label = f"{wrist:g}" if abs(wrist - fingers) < 1e-9 else f"wrist {wrist:g}, fingers {fingers:g}"
    return std.to(device), label


def main(argv=None) -> int:
    p = rollout_parser(__doc__, "skill", 0, 128)
    p.add_argument("--skill", required=True, help="the skill whose clips are rolled out")
    p.add_argument("--split", default="train", choices=("train", "test"), help="the dataset split")
    p.add_argument("--baseline", default="", help="the checkpoint to compare with (default: start.pt beside --checkpoint)")
    p.add_argument("--steps", type=int, default=300, help="policy steps per arm")
    p.add_argument("--noise", type=float, default=None,
                   help="std of the exploration noise of the noisy arms (default: the run's own, per action component, "
                        "from the checkpoint: 0.055 unless it trained with --action-std / --wrist-action-std)")
    p.add_argument("--perturb-scale", type=float, default=1.0, help="the training's perturbation scale (stage 2: 1.0)")
    p.add_argument("--seed", type=int, default=0, help="the env seed of every arm's reset")
    p.add_argument("--episode-length", type=int, default=0, help="episode length cap [steps] (default: the run's)")
    p.add_argument("--age-bins", default="15,30,45,60", help="edges of the steps-since-reset bins")
    a = p.parse_args(argv)
    baseline = a.baseline or os.path.join(os.path.dirname(os.path.abspath(a.checkpoint)), "start.pt")
    for path in (a.checkpoint, baseline):
        if not os.path.isfile(path):
            raise SystemExit(f"error: {path}: no such checkpoint")
    ds = load_split(a.data, a.split)
    if ds is None:
        raise SystemExit(f"error: --data {a.data}: no {a.split} split")
    ds = select_skills(ds, [a.skill])
    if a.clips:
        ds = ds.subset(list(range(min(a.clips, len(ds.clip_start)))))
    with markdown_stdout():
        cfg = run_config(a.checkpoint, a.device)
        cfg.num_envs = a.num_envs
        if a.episode_length:
            cfg.episode_length = a.episode_length
        edges = [int(x) for x in a.age_bins.split(",") if x]
        env = TrackingEnv(cfg, ds)
        env.set_perturb_scale(a.perturb_scale)
        noise, label = (a.noise, f"{a.noise:g}") if a.noise is not None else run_std(a.checkpoint, env.torch["obs"].device)
        rows = {}
        for name, path in (("baseline", baseline), ("checkpoint", a.checkpoint)):
            policy = load_policy(path, env)[0]
            rows[f"{name}, noise 0"] = measure(env, policy, a.steps, 0.0, a.seed, edges)
            if a.noise is None or a.noise > 0.0:
                rows[f"{name}, noise {label}"] = measure(env, policy, a.steps, noise, a.seed, edges)
    print(f"# {os.path.basename(a.checkpoint)} against {os.path.basename(baseline)} in the run's training env\n")
    print(f"{len(ds.clip_start)} {a.skill} clips ({a.split} split of {a.data}), {a.num_envs} worlds × {a.steps} steps, "
          f"perturbation scale {a.perturb_scale:g}, episode length {cfg.episode_length}, device {env.device}\n")
    ages = [f"{lo}-{hi}" for lo, hi in zip([0] + edges, edges)] + [f"{edges[-1] if edges else 0}+"]
    print("| arm | reward | frame SR | failures / 1k steps | episode [steps] | " + " | ".join(f"SR age {g}" for g in ages) + " |")
    print("|---" * (5 + len(ages)) + "|")
    for name, r in rows.items():
        by_age = " | ".join("" if v is None else f"{v:.3f}" for v in r["sr_by_age"])
        print(f"| {name} | {r['reward']:.4f} | {r['frame_sr']:.3f} | {r['failures_per_1k']:.1f} | {r['episode']:.1f} | {by_age} |")
    print("\nMean E_op / E_h [cm] by age:\n\n| arm | " + " | ".join(ages) + " |\n" + "|---" * (1 + len(ages)) + "|")
    for name, r in rows.items():
        cells = ["" if o is None else f"{o:.2f} / {h:.2f}" for o, h in zip(r["e_op_cm_by_age"], r["e_h_cm_by_age"])]
        print(f"| {name} | " + " | ".join(cells) + " |")
    names = list(next(iter(rows.values()))["terms"])
    print("\nMean reward terms (each exp(-λ e) in (0, 1]; the reward is their product):\n\n| arm | " + " | ".join(names)
          + " |\n" + "|---" * (1 + len(names)) + "|")
    for name, r in rows.items():
        print(f"| {name} | " + " | ".join(f"{r['terms'][t]:.3f}" for t in names) + " |")
    first = next(iter(rows.values()))
    print("\nworld-steps per age bin (first arm): " + ", ".join(f"{g} {n}" for g, n in zip(ages, first["steps_by_age"])))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"checkpoint": a.checkpoint, "baseline": baseline, "data": a.data, "split": a.split, "skill": a.skill,
                       "steps": a.steps, "num_envs": a.num_envs, "perturb_scale": a.perturb_scale,
                       "episode_length": cfg.episode_length, "age_bins": edges, "arms": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
