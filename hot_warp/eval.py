"""Evaluate a HOT checkpoint and the Open-Loop baseline on test clips, in the paper's metrics.

Usage:
    python -m hot_warp.eval --checkpoint runs/RUN/model_300.pt --data DATA/test [--seeds 3] [--json OUT.json]
    python -m hot_warp.eval --open-loop-only --hand mano --object bottle --data DATA/test
    python -m hot_warp.eval --checkpoint runs/RUN/model_300.pt --data data/bottle data/box   # a multi-object run
    python -m hot_warp.eval --checkpoint runs/RUN/model_300.pt --data data/bowl data/pb_mug --unseen-objects

A multi-object checkpoint (``hot_warp.train --data A B``) is evaluated on one test dataset per object of its run
(``--data``, any order): each test clip runs in a world of its own object, and the report's ``records`` are per
object and skill, each with its ``object``. ``--unseen-objects`` evaluates a checkpoint on objects its run did not
train on (the generalisation study, issue 36; the observation names no object, so only the geometry is new): the
datasets then fix the env's objects. A checkpoint's report names its run's ``train_objects`` and marks every record
``seen`` (its object is among them) or not.

Every test clip is rolled out from its first frame once per seed (seeds vary the initial-state perturbation,
applied at ``--perturb-scale`` of the training strength). Per frame t ≥ 1 the metrics compare the simulated
state with the reference frame t:

* ``E_op`` object position error [cm]; ``E_or`` object rotation error [deg]; ``E_h`` hand MPJPE over the hand's
  keypoints (21 for MANO) [cm] — averaged over the frames tracked before a failure;
* a frame **succeeds** when E_op < 5 cm, E_or < 30° and E_h < 5 cm (``TerminationConfig.success_*``,
  docs/metrics.md);
* a rollout **fails** at the first frame where E_op > 10 cm or E_h > 10 cm (``TerminationConfig.fail_*``, the
  training termination); the frames after a failure count as unsuccessful;
* **SR** (the paper's "average successful execution across all frames") = successful frames / all frames,
  pooled over the rollouts of a skill; ``clip_sr`` = fraction of rollouts whose every frame succeeded.

``--protocol paper`` (or ``both``, the default) scores a second pass over the same clips and seeds by the paper's
per-skill episode rules (``hot_warp/protocol.py``, docs/metrics.md): no initial-state perturbation, deterministic
actions, every rollout to its clip's end (no failure thresholds); SR = successful episodes / episodes, E_op the mean
absolute per-axis error over the object keypoints [cm].

Two Open-Loop baselines drive the PD controllers directly with the reference's next-frame wrist pose, in the same
env, on the same clips and seeds: ``open_loop_squeezed`` towards the clip's squeezed finger targets (the residual
start's zero action; ``open_loop`` in reports before 2026-12-20), ``open_loop_paper`` towards its kinematic finger
angles (the paper's Open-Loop).

``--recover`` (clips in which the hand holds the object, typically ``hop synth --compositions grasp-move-place``)
adds task completion with and without closed-loop recovery after a drop, on the same clips and seeds, to the report
(``recovery``; ``hot_warp/recovery.py``): every clip rolled out to its end without failure thresholds, a drop
re-planned by HOP from the world's state (re-grasp, a Move back onto the clip, the clip's rest) at most
``--max-recoveries`` times per episode; ``--push-scale S`` pushes the object (S × ``PerturbConfig.push_force``) to
cause drops; ``--grasps DIR`` the grasp set (default: the clips' manifest ``grasp_source``).
"""

from __future__ import annotations

import argparse
import copy
import os
import sys

from .cli import ArgumentParser, UserError, run_cli
from .config import EnvConfig
from .evaluation import checkpoint_config, evaluate_checkpoint, evaluate_config, markdown, write_report
from .recovery import evaluate_recovery, holding_skills, load_grasps
from .runs import (
    checkpoint_run,
    dataset_assets,
    dataset_set_assets,
    default_device,
    eval_split,
    select_skills,
)


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="python -m hot_warp.eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=None, help="model_<it>.pt from a hot_warp.train run")
    p.add_argument("--data", required=True, nargs="+", help="test dataset dir (clips.npz + manifest.json), or one per object")
    p.add_argument("--skills", default="", help="comma-separated skills to evaluate (default: all)")
    p.add_argument("--seeds", type=int, default=3, help="rollouts per clip (default: %(default)s)")
    p.add_argument("--num-envs", type=int, default=256, help="parallel worlds (default: %(default)s)")
    p.add_argument("--device", default=None, help="cpu or cuda (default: the run's)")
    p.add_argument("--perturb-scale", type=float, default=0.3, help="initial-state perturbation scale (default: %(default)s)")
    p.add_argument("--protocol", default="both", choices=("paper", "frame", "both"),
                   help="frame: ours (per-frame success); paper: the paper's per-episode rules; both (default: %(default)s)")
    p.add_argument("--open-loop-only", action="store_true", help="evaluate only the Open-Loop baselines (squeezed and the paper's)")
    p.add_argument("--hand", default=None, help="hand (default: the dataset manifest's; must match it and the checkpoint's run)")
    p.add_argument("--object", default=None, help="object (default: the dataset manifest's; must match it and the checkpoint's run)")
    p.add_argument("--wrist-velocity-target", action="store_true",
                   help="with --open-loop-only: the wrist drive damps towards the reference's velocity (ActionConfig.wrist_velocity_target)")
    p.add_argument("--recover", action="store_true", help="also report task completion with and without recovery after a drop")
    p.add_argument("--max-recoveries", type=int, default=2, help="with --recover: recoveries per episode (default: %(default)s)")
    p.add_argument("--push-scale", type=float, default=0.0,
                   help="with --recover: pushes on the object at this multiple of PerturbConfig.push_force (default: %(default)s, none)")
    p.add_argument("--grasps", default=None, help="with --recover: the clips' grasp set (default: their manifest's grasp_source)")
    p.add_argument("--unseen-objects", action="store_true",
                   help="allow test datasets whose objects are not the run's: a subset, or objects it did not train on (their records: seen false)")
    p.add_argument("--json", default=None, help="write the report here (+ a markdown twin)")
    args = p.parse_args(argv)
    if args.seeds < 1 or args.num_envs < 1:
        raise UserError(f"--seeds and --num-envs must be >= 1 (got {args.seeds}, {args.num_envs})")
    if not args.recover and (args.grasps or args.push_scale or args.max_recoveries != 2):
        raise UserError("--grasps, --push-scale and --max-recoveries are for --recover")
    if args.max_recoveries < 0 or not args.push_scale >= 0:
        raise UserError(f"--max-recoveries and --push-scale must be >= 0 (got {args.max_recoveries}, {args.push_scale})")
    if args.unseen_objects and args.open_loop_only:
        raise UserError("--unseen-objects is for a checkpoint's evaluation (the Open-Loop trains on nothing)")
    if not args.open_loop_only:  # the checkpoint and its run first: they fix hand and object
        if not args.checkpoint:
            raise UserError("give --checkpoint (or --open-loop-only)")
        if args.wrist_velocity_target:
            raise UserError("--wrist-velocity-target is for --open-loop-only; a checkpoint's evaluation uses its run's setting")
        run_dir, saved = checkpoint_run(args.checkpoint, args.hand, args.object)
    ds = [eval_split(d) for d in args.data]
    if len(ds) > 1 and args.object is not None:
        raise UserError(f"--object {args.object}: with several --data datasets the objects are their manifests'")
    if args.open_loop_only:
        hand, objects = dataset_set_assets(ds, args.data, args.hand)
        if len(ds) == 1:
            dataset_assets(ds[0], args.data[0], hand, args.object)
    else:
        cfg_path = os.path.join(run_dir, "config.json")
        run_objects = tuple(saved["env"].get("objects") or (saved["env"].get("obj"),))
        one = len(ds) == len(run_objects) == 1 and not args.unseen_objects
        _, objects = dataset_set_assets(ds, args.data, saved["env"].get("hand"), run_objects if one else None, given=(cfg_path, cfg_path))
        if sorted(objects) != sorted(run_objects) and not args.unseen_objects:
            raise UserError(f"--data has test clips of {', '.join(objects)}; the checkpoint's run ({cfg_path}) trains on "
                            f"{', '.join(run_objects)}: give one dataset per object (or --unseen-objects)")
    ds = [select_skills(d, [s for s in args.skills.split(",") if s]) for d in ds]
    ds = ds[0] if len(ds) == 1 else ds
    if args.recover:
        if isinstance(ds, list):
            raise UserError("--recover takes one --data dataset (one object)")
        present = sorted({ds.manifest["skills"][int(i)] for i in ds.skill_id})
        if not holding_skills(present):
            raise UserError(f"--recover needs clips in which the hand holds the object; {args.data[0]} has {', '.join(present)}")
        grasps = load_grasps(args.grasps, ds)
    if args.open_loop_only:
        cfg = EnvConfig(hand=hand, obj=objects[0], objects=objects if len(objects) > 1 else (), device=args.device or default_device())
        cfg.action.wrist_velocity_target = args.wrist_velocity_target
        rec_cfg = copy.deepcopy(cfg)  # the eval's envs change their config (no pushes, ...)
        report = evaluate_config(cfg, ds, args.seeds, args.num_envs, args.perturb_scale, args.protocol)
    else:
        report = evaluate_checkpoint(args.checkpoint, ds, args.seeds, args.device, args.num_envs, args.perturb_scale, args.protocol,
                                     objects if args.unseen_objects else None)
        rec_cfg = checkpoint_config(args.checkpoint, args.device, objects if args.unseen_objects else None)
    if args.recover:
        report["recovery"] = evaluate_recovery(rec_cfg, ds, args.seeds, args.num_envs, grasps, args.checkpoint, args.push_scale, args.max_recoveries)
    if args.json:
        write_report(report, args.json)
    else:
        print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
