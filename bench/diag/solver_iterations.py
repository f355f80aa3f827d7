"""Solver iterations in the tracking step against the physics-only loop of bench/env_throughput.py.

Usage:
    python bench/diag/solver_iterations.py DATA [--worlds 256] [--steps 60] [--skill grasp] [--device cpu]

``bench/env_throughput.py`` finds the physics stage of the tracking step slower than its physics-only graph, which
steps the same scene under fixed PD targets without resets (MANO at 16,384 worlds on an H100: 39.2 ms against
34.7 ms). MuJoCo-Warp's solver iterates until every world has converged (``wp.capture_while`` on the count of
unconverged worlds), so a substep costs about the *largest* iteration count over the worlds. This script counts
them, device-independently: per substep the mean and the max over worlds of ``solver_niter``, and the constraint
rows, for

* ``tracking``: the env's own step, open-loop actions (moving targets, resets of finished worlds);
* ``fixed``: the physics-only loop of env_throughput (the targets the tracking run left, no resets), from the
  state the tracking run ended in;
* ``replay``: the same physics-only loop fed the PD targets recorded during the tracking run, step by step
  (moving targets, no resets), from the state the tracking run started in; a world that reset during the recording
  gets its new clip's targets without the state reset.

One JSON line per arm, then a short table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def _niter(env) -> np.ndarray:
    return env.solver.mjw_data.solver_niter.numpy().copy()


def _nefc(env) -> np.ndarray:
    return env.solver.mjw_data.nefc.numpy().copy()


def _physics_step(env) -> tuple[list, list]:
    """One policy step of physics only (env_throughput's physics-only loop); per-substep iterations and rows."""
    dt = 1.0 / (env.fps * env.cfg.substeps)
    its, rows = [], []
    for _ in range(env.cfg.substeps):
        env.state_0.clear_forces()
        env.solver.step(env.state_0, env.state_1, env.control, env.contacts, dt)
        env.state_0, env.state_1 = env.state_1, env.state_0
        its.append(_niter(env))
        rows.append(_nefc(env))
    return its, rows


def _summary(name: str, its: list, rows: list, max_iter: int) -> dict:
    its, rows = np.stack(its), np.stack(rows)  # [substeps, worlds]
    return {
        "arm": name,
        "substeps": int(its.shape[0]),
        "niter_mean": float(its.mean()),
        "niter_max_mean": float(its.max(axis=1).mean()),
        "substeps_at_iteration_cap": float((its.max(axis=1) >= max_iter).mean()),
        "world_substeps_at_cap": float((its >= max_iter).mean()),
        "nefc_mean": float(rows.mean()),
        "nefc_max_mean": float(rows.max(axis=1).mean()),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", help="clip dataset dir (its train split is used)")
    p.add_argument("--skill", default="grasp", help="skill whose clips drive the hand (default: %(default)s)")
    p.add_argument("--worlds", type=int, default=256, help="worlds (default: %(default)s)")
    p.add_argument("--steps", type=int, default=60, help="policy steps per arm (default: %(default)s)")
    p.add_argument("--device", default="cpu", help="device (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="env seed (default: %(default)s)")
    args = p.parse_args(argv)

    import warp as wp  # noqa: PLC0415

    from hot_warp.config import EnvConfig  # noqa: PLC0415
    from hot_warp.env import TrackingEnv  # noqa: PLC0415
    from hot_warp.runs import load_split, select_skills  # noqa: PLC0415

    ds = load_split(args.data, "train")
    if ds is None:
        p.error(f"no clip dataset (manifest.json) in {args.data} or {args.data}/train")
    ds = select_skills(ds, [args.skill])
    cfg = EnvConfig(hand=ds.manifest["hand"], obj=ds.manifest["object"], num_envs=args.worlds, device=args.device, seed=args.seed)
    cfg.use_cuda_graph = False  # the counters are read after every substep
    env = TrackingEnv(cfg, ds)
    max_iter = int(env.cfg.solver.iterations)
    env.reset()
    env.step(open_loop=True)  # compile, and leave the reset transient behind
    wp.synchronize_device(env.device)

    # tracking: the env's step, with the counters read after each substep (the env's own loop, unrolled)

    start_q = wp.clone(env.state_0.joint_q)
    start_qd = wp.clone(env.state_0.joint_qd)
    targets, its_t, rows_t = [], [], []
    resets = 0
    dt = 1.0 / (env.fps * env.cfg.substeps)
    for _ in range(args.steps):
        env.apply_actions(open_loop=True)
        env.draw_pushes()
        targets.append(wp.clone(env.control.joint_target_q))
        for _sub in range(env.cfg.substeps):
            env.state_0.clear_forces()
            env.apply_pushes(env.state_0)
            env.solver.step(env.state_0, env.state_1, env.control, env.contacts, dt)
            env.state_0, env.state_1 = env.state_1, env.state_0
            its_t.append(_niter(env))
            rows_t.append(_nefc(env))
        env.advance_frame()
        env.fingertip_contacts()
        env.compute_reward()
        env.advance_and_terminate()
        resets += int(env.done.numpy().sum())
        env.reset_worlds(env.done)
        env.compute_observations()
    out = [_summary("tracking", its_t, rows_t, max_iter) | {"resets_per_step": resets / args.steps}]

    # fixed: env_throughput's physics-only loop from where tracking ended
    its_f, rows_f = [], []
    for _ in range(args.steps):
        a, b = _physics_step(env)
        its_f += a
        rows_f += b
    out.append(_summary("fixed", its_f, rows_f, max_iter))

    # replay: the recorded targets, from the tracking run's start state, no resets
    wp.copy(env.state_0.joint_q, start_q)
    wp.copy(env.state_0.joint_qd, start_qd)
    its_r, rows_r = [], []
    for tgt in targets:
        wp.copy(env.control.joint_target_q, tgt)
        a, b = _physics_step(env)
        its_r += a
        rows_r += b
    out.append(_summary("replay", its_r, rows_r, max_iter))

    for rec in out:
        rec.update(worlds=args.worlds, steps=args.steps, device=str(env.device), skill=args.skill, iterations=max_iter)
        print(json.dumps(rec))
    print(f"\n| arm | mean iterations | max over worlds (mean per substep) | substeps at the cap ({max_iter}) | constraint rows (mean / max) |")
    print("|---|---|---|---|---|")
    for r in out:
        print(f"| {r['arm']} | {r['niter_mean']:.1f} | {r['niter_max_mean']:.1f} | {100 * r['substeps_at_iteration_cap']:.0f}% | "
              f"{r['nefc_mean']:.0f} / {r['nefc_max_mean']:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
