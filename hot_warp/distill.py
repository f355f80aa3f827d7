"""Teacher-student distillation: one student policy across skills, from per-skill teachers (paper appendix
"Policy Distillation").

Usage:
    python -m hot_warp.distill --teachers runs/GRASP_RUN runs/MOVE_RUN --data DATA [--num-envs N] \\
        [--stage1-iters 50 --stage2-iters 400] [--max-iterations 600] [--device cuda] [--max-minutes M]
    python -m hot_warp.distill --resume runs/distill-grasp-move__mano__bottle__0__20261221-221318 --max-iterations 300
    python -m hot_warp.distill --teachers runs/GRASP_RUN runs/MOVE_RUN --data data/bottle data/box   # multi-object teachers

Teachers trained over several objects (``hot_warp.train --data A B``) must share one object set; ``--data`` then
names one dataset per object, in the teachers' order (``env.objects`` of their config.json), and the student is
distilled in the same multi-object env (its eval's records per object and skill, as ``hot_warp.eval``'s).

``--resume`` continues a run from its newest checkpoint (student, critic, optimizer, schedule stage, clip sampler
and curriculum) with the run's teachers, data and schedule; ``--teachers`` / ``--data`` there name the same
teachers and dataset at another path (a run moved to another machine), and ``--device`` / ``--num-envs`` move it
to another device or world count. ``--ev-threshold`` given with ``--resume`` replaces the run's threshold from the
newest checkpoint on (e.g. ``0.6`` turns RL on in a run that ran DAgger only with ``--ev-threshold=2``, above any
explained variance); the run's ``config.json`` records the change under ``ev_threshold_changes``.

Each world's teacher is the one trained on its clip's skill. The schedule follows the paper:

* **Stage I** (``< stage1-iters``): pure DAgger — the executed actions are the teachers'; the student is
  trained by behaviour cloning (MSE between its mean action and the teacher's) on the states it visits.
* **Stage II** (``< stage2-iters``): per-world teacher execution probability decays linearly 1 → 0.
* **Stage III/IV**: the critic is trained throughout (value regression on the rollouts' returns); once its
  explained variance exceeds ``--ev-threshold`` (0.6) for three consecutive iterations, the PPO loss is added
  to the behaviour-cloning loss (whose weight then decays by ``--bc-decay`` per iteration, not below
  ``--bc-min``).

All teachers must share one action map (``--residual-to-reference``, ``--wrist-around-reference``): the student acts
in one env. Teachers trained with ``--wrist-around-reference`` give a student whose wrist stays on the reference; with
the paper's accumulated wrist target the student's target drifts ahead of it and it completes about half as many
Place clips (docs/experiments/distillation.md). The algorithm is :class:`hot_warp.distillation.TeacherStudentPPO`.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time

from .cli import ArgumentParser, UserError, run_cli
from .config import EnvConfig, from_dict, to_dict
from .distillation import TeacherStudentPPO, load_teacher_actor, routed_actions, teacher_index
from .env import TrackingEnv
from .evaluation import clip_count, evaluate, make_eval_env, report_dict, write_report
from .policy import load_actor, make_runner, rsl_rl_config, train_iterations
from .runs import (
    checked_splits,
    data_dirs,
    device_name,
    latest_checkpoint,
    read_run_config,
    resume_checkpoint,
    run_data,
    run_name,
    select_skills,
    write_run_config,
)
from .vecenv import HotVecEnv


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="python -m hot_warp.distill", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--teachers", nargs="+", default=None, help="teacher run folders (from hot_warp.train)")
    p.add_argument("--data", nargs="+", default=None,
                   help="dataset dir with train/ and test/ covering the teachers' skills (multi-object teachers: one per object)")
    p.add_argument("--resume", default=None, help="distillation run folder to continue from its newest checkpoint")
    p.add_argument("--num-envs", type=int, default=None, help="worlds (default: the first teacher's)")
    p.add_argument("--device", default=None, help="cpu or cuda (default: the first teacher's)")
    p.add_argument("--max-iterations", type=int, default=600, help="iterations (this many more with --resume; default: %(default)s)")
    p.add_argument("--stage1-iters", type=int, default=50, help="pure-DAgger iterations (default: %(default)s)")
    p.add_argument("--stage2-iters", type=int, default=400, help="end of the teacher-probability decay (default: %(default)s)")
    p.add_argument("--ev-threshold", type=float, default=None,
                   help="critic explained variance that enables RL (default: 0.6; with --resume the run's, unless given: "
                        "then it replaces the run's from here on, e.g. RL after a DAgger-only run)")
    p.add_argument("--runs", default="runs", help="where the run folder goes (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    p.add_argument("--eval-seeds", type=int, default=2, help="seeds per test clip in the final evaluation (default: %(default)s)")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop after this wall time (or at SIGTERM) at an iteration boundary, save that iteration and evaluate it")
    args = p.parse_args(argv)
    if args.max_minutes is not None and not args.max_minutes > 0:
        raise SystemExit(f"error: --max-minutes must be > 0 (got {args.max_minutes})")
    saved, ev_change = None, None
    if args.resume:
        saved = read_run_config(args.resume)
        if "teachers" not in saved:
            raise SystemExit(f"error: {args.resume} is not a distillation run (its config.json names no teachers)")
        if args.teachers and len(args.teachers) != len(saved["teachers"]):
            raise SystemExit(f"error: --teachers names {len(args.teachers)} teachers, {args.resume} was distilled from "
                             f"{len(saved['teachers'])}: {saved['teachers']}")
        args.teachers = args.teachers or saved["teachers"]
        args.data = args.data or data_dirs(saved["data"])
        args.stage1_iters, args.stage2_iters = saved["stage1_iters"], saved["stage2_iters"]
        if args.ev_threshold is None:
            args.ev_threshold = saved.get("ev_threshold", 0.6)
        elif args.ev_threshold != saved.get("ev_threshold", 0.6):
            ev_change = {"from": saved.get("ev_threshold", 0.6), "to": args.ev_threshold}  # written once the run is checked
        args.seed = saved["seed"]
    elif not args.teachers or not args.data:
        raise SystemExit("error: --teachers and --data are required (or --resume RUN)")
    else:
        args.ev_threshold = 0.6 if args.ev_threshold is None else args.ev_threshold

    first = read_run_config(args.teachers[0])
    env_cfg = from_dict(EnvConfig, (saved or first)["env"])
    if args.device:
        env_cfg.device = args.device
    if args.num_envs:
        env_cfg.num_envs = args.num_envs
    preset = dict(first["preset"])
    skills_all = []
    for t in args.teachers:
        c = read_run_config(t)
        objects = "+".join(c["env"].get("objects") or (c["env"]["obj"],))
        if (c["env"]["hand"], objects) != (env_cfg.hand, "+".join(env_cfg.object_set())):
            raise SystemExit(f"error: teacher {t} is for {c['env']['hand']}/{objects}, not {env_cfg.hand}/{'+'.join(env_cfg.object_set())}")
        if c["env"].get("action") != first["env"].get("action"):
            # the student acts in one env: every teacher's actions must mean the same PD targets
            raise SystemExit(f"error: teacher {t} has another action map ({c['env'].get('action')}) than {args.teachers[0]} "
                             f"({first['env'].get('action')}): train the teachers with the same action flags "
                             f"(--residual-to-reference, --wrist-around-reference, ...)")
        skills_all += c["skills"]
    by = (f"{args.teachers[0]}/config.json",) * 2
    train_ds = [select_skills(ds, skills_all) for ds in checked_splits(args.data, "train", env_cfg.hand, env_cfg.object_set(), by)]
    test_ds = checked_splits(args.data, "test", env_cfg.hand, env_cfg.object_set(), by)  # read (and checked) before the distillation
    env = TrackingEnv(env_cfg, train_ds[0] if len(train_ds) == 1 else train_ds)
    device = "cuda" if env.device.is_cuda else "cpu"
    teachers, skill_to_teacher = [], {}
    for k, t in enumerate(args.teachers):
        actor, skills = load_teacher_actor(t, env)
        teachers.append(actor)
        for s in skills:
            skill_to_teacher[s] = k
    teacher_of_env = teacher_index(env, skill_to_teacher, device)

    if saved is not None:
        if skills_all != saved["skills"]:
            raise SystemExit(f"error: the teachers cover {skills_all}, {args.resume} was distilled on {saved['skills']}")
        run_dir = args.resume
        if ev_change is not None:
            # in the run's config, so that a later resume keeps it and the run says from which checkpoint it holds
            ckpt0 = latest_checkpoint(run_dir)
            if ckpt0 is None:  # before the config is touched
                raise SystemExit(f"error: {run_dir} has no checkpoint to resume from")
            ev_change["checkpoint"] = os.path.basename(ckpt0)
            saved.setdefault("ev_threshold_changes", []).append(ev_change)
            saved["ev_threshold"] = args.ev_threshold
            write_run_config(run_dir, saved)
            print(f"[hot_warp.distill] --ev-threshold {ev_change['to']} replaces the run's {ev_change['from']} from "
                  f"{ev_change['checkpoint']} on", flush=True)
    else:
        run_dir = os.path.join(args.runs, run_name(f"distill-{'-'.join(skills_all)}", env_cfg.hand, "+".join(env_cfg.object_set()), args.seed))
        write_run_config(run_dir, {
            "env": to_dict(env_cfg), "preset": preset, "data": run_data(args.data), "skills": skills_all, "seed": args.seed,
            "teachers": [os.path.abspath(t) for t in args.teachers], "stage1_iters": args.stage1_iters,
            "stage2_iters": args.stage2_iters, "ev_threshold": args.ev_threshold})
    vec = HotVecEnv(env, preset["num_steps_per_env"], seed=args.seed)
    cfg = rsl_rl_config(preset, args.seed, save_interval=20)
    cfg["algorithm"]["class_name"] = TeacherStudentPPO
    runner = make_runner(vec, copy.deepcopy(cfg), run_dir, device)
    runner.alg.configure(teachers, teacher_of_env, args.stage1_iters, args.stage2_iters, args.ev_threshold)
    ckpt = None
    if saved is not None:
        # the student, critic, optimizer, the schedule's state and the env's sampler/curriculum, from the newest
        # checkpoint that loads (a corrupt one is reported and the one before it used)
        ckpt = resume_checkpoint(runner, run_dir, " ".join(args.data))
        if ckpt is None:
            raise UserError(f"{run_dir} has no checkpoint to resume from")
        print(f"[hot_warp.distill] resumed {ckpt} at iteration {runner.current_learning_iteration} "
              f"(teacher probability {runner.alg.teacher_prob:.2f}, RL {'on' if runner.alg.rl_enabled else 'off'})", flush=True)
    start_it = runner.current_learning_iteration
    t0 = time.time()
    done, _ = train_iterations(runner, vec, args.max_iterations, run_dir, args.max_minutes, fresh=saved is None, who="hot_warp.distill")
    wall = time.time() - t0
    steps = done * preset["num_steps_per_env"] * env.num_envs
    with open(os.path.join(run_dir, "train_summary.json"), "w") as f:
        json.dump({"iterations": start_it + done, "iterations_this_run": done, "wall_s": wall, "env_steps": steps,
                   "env_steps_per_s_incl_learning": steps / max(wall, 1e-9), "device": device_name(env),
                   "stage1_iters": args.stage1_iters, "stage2_iters": args.stage2_iters, "resumed_from": ckpt}, f, indent=1)
    print(f"[hot_warp.distill] {done} iterations in {wall:.0f}s ({steps / max(wall, 1e-9):.0f} env-steps/s incl. learning) -> {run_dir}",
          flush=True)
    if latest_checkpoint(run_dir) is None:
        raise SystemExit(f"error: {run_dir}: stopped before the first iteration finished, nothing to evaluate")

    if test_ds is None:
        return 0
    test_ds = [select_skills(ds, skills_all) for ds in test_ds]
    test_ds = test_ds[0] if len(test_ds) == 1 else test_ds
    del runner, vec, env
    seeds = args.eval_seeds
    worlds = max(min(256, clip_count(test_ds) * seeds), len(env_cfg.world_pattern()))
    ev_env = make_eval_env(copy.deepcopy(env_cfg), test_ds, worlds, 0.3)
    student = load_actor(latest_checkpoint(run_dir), ev_env, preset)
    t_actors = [load_teacher_actor(t, ev_env)[0] for t in args.teachers]
    ev_teacher = teacher_index(ev_env, skill_to_teacher, device)

    def teachers_policy(obs):
        return routed_actions(t_actors, ev_teacher(), obs)

    res = {"student": evaluate(ev_env, student, seeds, methods=("hot",))["hot"],
           "teachers": evaluate(ev_env, teachers_policy, seeds, methods=("hot",))["hot"],
           "open_loop_squeezed": evaluate(ev_env, None, seeds, methods=("open_loop_squeezed",))["open_loop_squeezed"]}
    write_report(report_dict(ev_env, res, test_ds, seeds, latest_checkpoint(run_dir), 0.3, env_cfg.object_set()), os.path.join(run_dir, "eval.json"))
    return 0



if __name__ == "__main__":
    sys.exit(run_cli(main))
