"""Which condition of the paper's rule fails, per skill: a teacher and the squeezed Open-Loop condition by condition.

Rolls out a checkpoint's policy (``hot``, its mean action) and the squeezed Open-Loop (``open_loop_squeezed``) on one
skill's test clips in the paper protocol's env (``hot_warp.evaluation.make_paper_env``: no perturbation, every episode
to its end), builds each episode's ``protocol.Trace`` as the eval does (``evaluation.paper_traces``) and splits the
skill's rule into its conditions (``protocol.frame_conditions``: e.g. Regrasp's dist < 0.3, E_h < 5, E_op < 5,
E_or < 20 at frames 30 and 116, mapped to each clip's length). Prints markdown tables:

1. per method and checked frame (the i-th step the rule reads, with its release frame; Grasp and Place read every
   step: ``--stride``) and per condition: the share of episodes passing it there and the mean of its quantity;
2. per method and condition: the share of episodes failing on it first (the first condition, in the rule's order, that
   fails at the episode's first failing checked step) and at any checked step (Grasp, Place: the condition alone
   fails the frame count); the paper SR, asserted equal to ``protocol.success_rate`` on the same traces.

Usage:
    python bench/diag/rule_breakdown.py --checkpoint CK --data DIR --skill regrasp [--clips 20] [--seeds 1]
                                        [--num-envs 20] [--stride 1] [--device cpu] [--json OUT]

Defaults take about a minute on 2 CPU cores (20 clips × 1 seed × 2 methods of ~100 steps).
"""

from __future__ import annotations

import json

import numpy as np

from hot_warp.cli import markdown_stdout, rollout_parser, run_cli
from hot_warp.evaluation import diag_paper_env, paper_traces
from hot_warp.protocol import COUNT_RULES, PAPER_LENGTHS, episode_success, frame_conditions, success_rate, time_scale

METHODS = ("hot", "open_loop_squeezed")


def episode_failures(rule: str, trace) -> tuple[str | None, list[str]]:
    """(the condition the episode fails on first, every condition it fails) under ``rule`` (module docstring)."""
    conds, checked = frame_conditions(rule, trace)
    fails = np.stack([c.applies & ~c.passed & checked for c in conds])  # [C, length]
    if rule in COUNT_RULES:
        need = COUNT_RULES[rule] * time_scale(rule, int(trace.length))
        if np.logical_and.reduce(~fails).sum() > need:
            return None, []
        anyf = [c.name for c, f in zip(conds, fails) if (~f).sum() <= need]
    else:
        anyf = [c.name for c, f in zip(conds, fails) if f.any()]
    bad = np.flatnonzero(fails.any(axis=0))
    first = conds[int(np.flatnonzero(fails[:, bad[0]])[0])].name if len(bad) else None
    return first, anyf


def main(argv=None) -> int:
    p = rollout_parser(__doc__, "the skill's", clips=20, num_envs=20)
    p.add_argument("--skill", default="regrasp", help="the clips' skill (its paper rule: protocol.py)")
    p.add_argument("--stride", type=int, default=1, help="table 1 shows every N-th checked step (and the last)")
    args = p.parse_args(argv)
    with markdown_stdout():
        traces = measure(args)
    report(args, traces)
    return 0


def measure(args) -> dict[str, list[tuple[str, object]]]:
    """Per method, the (rule, Trace) of every episode."""
    ds, env, policy = diag_paper_env(args.checkpoint, args.data, args.skill, args.clips, args.seeds, args.num_envs, args.device)
    clip_ids = list(range(len(ds.clip_start)))
    return {m: [(rule, tr) for _, tr, rule, _ in paper_traces(env, clip_ids, args.seeds, policy if m == "hot" else None, desc=m)]
            for m in METHODS}


def report(args, traces) -> None:
    """Print the markdown tables (module docstring) and write ``--json``."""
    rules = {r for m in METHODS for r, _ in traces[m]}
    assert len(rules) == 1, f"clips of several rules: {rules}"
    rule = rules.pop()
    summary = {}
    print(f"## {args.skill} (rule: {rule}; {args.data}, {len(traces['hot'])} episodes a method): each condition at the rule's checked steps\n")
    names = [c.name for c in frame_conditions(rule, traces["hot"][0][1])[0]]
    print("| method | checked step (i-th) | release frame (mean) | episodes | " + " | ".join(f"pass {n}" for n in names) + " | "
          + " | ".join(f"mean {n.split()[0]} {n.split()[1] if n.split()[1] not in '<>=' else ''}".rstrip() for n in names) + " |")
    print("|---|---|---|---|" + "---|" * (2 * len(names)))
    for m in METHODS:
        per = []  # per episode: conditions, checked step indices, release frames
        for r, tr in traces[m]:
            conds, checked = frame_conditions(r, tr)
            steps = np.flatnonzero(checked)
            per.append((conds, steps, steps / time_scale(r, int(tr.length))))
        rows = []
        k = max(len(s) for _, s, _ in per)
        for j in sorted(set(range(0, k, max(args.stride, 1))) | {k - 1}):
            have = [(c, s[j], f[j]) for c, s, f in per if j < len(s)]
            row = {"index": j, "release_frame": float(np.mean([f for _, _, f in have])), "episodes": len(have), "conditions": {}}
            cells_p, cells_v = [], []
            for ci, name in enumerate(names):
                app = [(c[ci].passed[t], c[ci].value[t]) for c, t, _ in have if c[ci].applies[t]]
                if app:
                    ps, vs = float(np.mean([a for a, _ in app])), float(np.nanmean([v for _, v in app])) if np.isfinite([v for _, v in app]).any() else float("nan")
                    row["conditions"][name] = {"pass": ps, "mean": vs}
                    cells_p.append(f"{ps:.0%}")
                    cells_v.append(f"{vs:.3g}")
                else:
                    cells_p.append("–")
                    cells_v.append("–")
            rows.append(row)
            print(f"| {m} | {j} | {row['release_frame']:.1f} | {len(have)} | " + " | ".join(cells_p) + " | " + " | ".join(cells_v) + " |")
        summary[m] = {"checks": rows}
    print()

    print(f"## {args.skill}: share of episodes failing on each condition (first failing / any failing) and the paper SR\n")
    print("| method | episodes | paper SR | " + " | ".join(f"{n}: first / any" for n in names) + " |")
    print("|---|---|---|" + "---|" * len(names))
    for m in METHODS:
        fails = [episode_failures(r, tr) for r, tr in traces[m]]
        sr = float(np.mean([episode_success(r, tr) for r, tr in traces[m]]))
        assert sr == success_rate(rule, [tr for _, tr in traces[m]]), "the breakdown's SR differs from protocol.success_rate"
        assert sr == float(np.mean([f is None for f, _ in fails])), "an episode fails without a failing condition"
        first = {n: float(np.mean([f == n for f, _ in fails])) for n in names}
        anyf = {n: float(np.mean([n in a for _, a in fails])) for n in names}
        summary[m].update(episodes=len(fails), paper_sr=sr, first_failing=first, any_failing=anyf)
        print(f"| {m} | {len(fails)} | {sr:.1%} | " + " | ".join(f"{first[n]:.0%} / {anyf[n]:.0%}" for n in names) + " |")
    print()

    if args.json:
        with open(args.json, "w") as f:
            json.dump({"checkpoint": args.checkpoint, "data": args.data, "skill": args.skill, "rule": rule, "paper_length": PAPER_LENGTHS.get(rule),
                       "conditions": names, "device": args.device, "methods": summary}, f, indent=1)


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
