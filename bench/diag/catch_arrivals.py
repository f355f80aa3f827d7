"""Which Catch clips does each Open-Loop pass? The paper rule per clip against the object's arrival speed.

Rolls every Catch test clip ``--seeds`` times in the paper protocol's env (no perturbation, deterministic, to the clip's
end) with the squeezed Open-Loop (``finger_target``) and the paper's (``finger_q``), and prints one row per clip,
sorted by the speed the object arrives at (its manifest's ``catch_velocity``): the speed, its vertical and horizontal
parts, the spin and flight time, and each Open-Loop's share of passing episodes; then, per Open-Loop, how many clips
it fails at least once among those arriving at ``--fast`` m/s or more and among the slower ones.

Usage:
    python bench/diag/catch_arrivals.py --data DIR [--seeds 2] [--fast 3.7] [--device cpu]

30 clips × 2 seeds take about 3 min on 2 CPU cores.
"""

from __future__ import annotations

import argparse

import numpy as np

from hot_warp.cli import UserError, markdown_stdout, run_cli
from hot_warp.config import EnvConfig
from hot_warp.evaluation import _method_policy, make_paper_env, paper_rollout
from hot_warp.runs import eval_split, select_skills

METHODS = ("open_loop_squeezed", "open_loop_paper")


def arrivals(ds, seeds: int, device: str) -> tuple[list[dict], dict[str, dict[int, float]]]:
    """(per clip: arrival speed [m/s], its vertical and horizontal parts, spin [rad/s], flight time [s]; per Open-Loop:
    clip -> share of its episodes passing the paper rule)."""
    meta = ds.manifest.get("clips", [])
    if len(meta) != len(ds.clip_start) or any("catch_velocity" not in m for m in meta):
        raise UserError("the clips' manifest has no catch_velocity per clip (HOP Catch clips carry it)")
    env = make_paper_env(EnvConfig(hand=ds.manifest["hand"], obj=ds.manifest["object"], device=device), ds,
                         len(ds.clip_start) * seeds)
    ids = list(range(env.ref.num_clips))
    passed = {}
    for m in METHODS:
        per = paper_rollout(env, ids, seeds, _method_policy(env, m, None), desc=m)
        passed[m] = {c: float(np.mean([r["success"] for r in rs])) for c, rs in per.items()}
    rows = []
    for c in ids:
        v = np.asarray(meta[c]["catch_velocity"], dtype=np.float64)
        rows.append({"clip": c, "speed": float(np.linalg.norm(v)), "vz": float(v[2]), "vxy": float(np.linalg.norm(v[:2])),
                     "spin": float(np.linalg.norm(meta[c].get("spin", [0.0, 0.0, 0.0]))), "flight": float(meta[c]["flight_time"])})
    return sorted(rows, key=lambda r: r["speed"]), passed


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--data", required=True, help="dataset folder (its test split, else the folder itself)")
    p.add_argument("--seeds", type=int, default=2, help="episodes per clip")
    p.add_argument("--fast", type=float, default=3.7, help="arrival speed [m/s] that splits the fast clips from the slow")
    p.add_argument("--device", default="cpu", help="Warp device")
    a = p.parse_args(argv)
    if a.seeds < 1:
        raise UserError("--seeds must be >= 1")
    ds = select_skills(eval_split(a.data), ["catch"])
    with markdown_stdout():
        rows, passed = arrivals(ds, a.seeds, a.device)
    print(f"# Catch clips of {a.data} by arrival speed: the paper rule per clip ({a.seeds} seeds; device {a.device})\n")
    print("| clip | speed [m/s] | vertical | horizontal | spin [rad/s] | flight [s] | squeezed | paper's |\n|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['clip']} | {r['speed']:.2f} | {r['vz']:.2f} | {r['vxy']:.2f} | {r['spin']:.2f} | {r['flight']:.2f} | "
              f"{passed[METHODS[0]][r['clip']]:.0%} | {passed[METHODS[1]][r['clip']]:.0%} |")
    fast = {r["clip"] for r in rows if r["speed"] >= a.fast}
    print()
    for m in METHODS:
        failed = {c for c, s in passed[m].items() if s < 1.0}
        print(f"{m}: fails {len(failed)} of {len(rows)} clips at least once: {len(failed & fast)} of the {len(fast)} arriving at "
              f">= {a.fast:g} m/s, {len(failed - fast)} of the {len(rows) - len(fast)} slower")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
