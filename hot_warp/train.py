"""Train a HOT tracking policy with PPO (rsl-rl) on HOP clips.

Usage:
    python -m hot_warp.train                                   # embedded default: synthesises a small
                                                               # mano/bottle dataset, trains on the CPU in
                                                               # minutes, writes a checkpoint + eval table
    python -m hot_warp.train --hand mano --object bottle --skills grasp --data DIR --num-envs 2048 \\
        --device cuda --preset paper --max-iterations 3000
    python -m hot_warp.train --resume runs/grasp__mano__bottle__0__20261213-101500 --max-iterations 500
    python -m hot_warp.train --data data/bottle data/box --skills grasp     # one policy over several objects

Several ``--data`` folders, one dataset per object (objects from their manifests, one hand for all), train one
policy in a multi-object env (``EnvConfig.objects``: each world tracks one object, on that object's clips); the
run folder's object is ``bottle+box`` and config.json's ``data`` the list of the datasets.

Run folders are ``runs/{task}__{hand}__{object}__{seed}__{time}`` with ``config.json``, ``model_<it>.pt``
checkpoints (written atomically; ``--resume`` continues the same curves from the newest), TensorBoard
scalars (every reward term, tracking errors, success, curriculum stage, sampling entropy) and, at the end,
``eval.json`` / ``eval.md`` on the test split.

A preset with ``validation_clips`` (the ``cpu`` and ``gpu`` presets' 12, ``--validation-clips``) holds that many clips
of each skill out of the train split (never the test split's) and keeps a trained policy only if, on them, it beats its
start by frame SR beyond the noise (:data:`VALIDATION_MARGIN_SE` standard errors of the paired per-rollout difference)
and is not below it by the paper's per-episode SR; otherwise the run's result, evaluated on the test split, is its start
(``start.pt``, the policy before any update), and the output says so (``validation.json``). With ``validate_every``
(the ``gpu`` preset's 50, ``--validate-every``) the policy is also checked every that many iterations
(``validation_curve.jsonl``, TensorBoard ``Validation/*``), and the run's result is the passing check with the
highest paper SR (``best.pt``, named in ``best.json``; :class:`RunValidation`): a run stopped by SIGTERM has one too.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import shutil
import sys
import time

import torch
import torch.distributed as dist

from .anchor import AnchoredPPO
from .assets.atomic import atomic_write_text
from .cli import ArgumentParser, UserError, key_value, one_line, run_cli
from .config import FAILURE_FIELDS, EnvConfig, RewardConfig, SkillOverride, SolverConfig, TerminationConfig, from_dict, to_dict
from .env import TrackingEnv
from .evaluation import Validator, evaluate_checkpoint, paired_gain, write_report
from .hop.clips import ClipDataset
from .hop.skills import SKILL_TABLE
from .kernels.observations import OBS_MODES
from .kernels.reward import TERM, TERM_GROUPS, TERM_NAMES
from .policy import (
    ACTION_STD,
    BASELINES,
    FINGER_RESIDUAL_SCALE,
    PRESETS,
    env_config,
    make_preset,
    make_runner,
    rsl_rl_config,
    start_policy,
    train_iterations,
)
from .runs import (
    BEST_CHECKPOINT,
    BEST_RECORD,
    EVAL_SEEDS,
    SAVE_INTERVAL,
    checked_splits,
    data_dirs,
    dataset_assets,
    dataset_set_assets,
    default_dataset,
    default_device,
    device_name,
    init_distributed,
    latest_checkpoint,
    read_best,
    read_run_config,
    resume_checkpoint,
    run_data,
    run_name,
    run_options,
    select_skills,
    train_split,
    write_run_config,
)
from .sampling import NO_AUGMENTATION, CurriculumConfig, SamplingConfig, clip_budget, held_out_clips
from .vecenv import HotVecEnv

PRESET_FLAGS = ("warm_start", "freeze_iterations", "warm_start_updates", "anchor_weight", "anchor_decay", "learning_rate", "action_std",
                "wrist_action_std", "loop", "cuda_graph_update", "cuda_graph_act", "validation_clips",
                "validate_every")
"""Flags that, given, replace the preset's key of the same name."""
RUNTIME_FLAGS = ("loop", "cuda_graph_update", "cuda_graph_act", "validate_every")
"""Preset flags that change how an iteration runs or is watched, not what it learns: given with ``--resume`` they
replace the run's (the graphed update equals the eager one: tests/test_train_throughput.py); any other preset flag
given with ``--resume`` must be the run's."""
START_CHECKPOINT = "start.pt"
"""A run's policy before its first update (written when its preset validates, ``validation_clips``)."""
CPU_ITERATIONS = 35
"""PPO iterations of a CPU run without ``--max-iterations``: ``make train`` with its validation and evaluation in under
3 minutes on 2 cores (60 until the validation came; docs/experiments/readme-command.md)."""
VALIDATION_CURVE = "validation_curve.jsonl"
"""A validating run's checks, one JSON line each (:meth:`RunValidation.check`)."""
VALIDATION_MARGIN_SE = 2.0
"""The validation keeps the final policy only where its frame SR gain over its start is at least this many standard
errors of the paired per-rollout difference (12 rollouts: a gain within the noise is no evidence of learning)."""
ENV_FLAGS = {
    "scale_prob": ("scale_prob",),
    "episode_length": ("episode_length",),
    "first_frame_prob": ("first_frame_prob",),
    "substeps": ("substeps",),
    "reward_errors": ("reward", "error_form"),
    "reward_contact": ("reward", "contact_form"),
    "noslip_iterations": ("solver", "noslip_iterations"),
    "wrist_feedforward": ("action", "wrist_feedforward"),
    "wrist_around_reference": ("action", "wrist_around_reference"),
    "wrist_velocity_target": ("action", "wrist_velocity_target"),
    "wrist_pos_scale": ("action", "wrist_pos_scale"),
    "wrist_rot_scale": ("action", "wrist_rot_scale"),
    "obs_mode": ("obs_mode",),
}
"""Flags that, given, set the EnvConfig field at their path (after the preset's ``env``)."""


def _by_preset(*path: str) -> str:
    """Each preset's value of its EnvConfig field at ``path`` (for --help)."""
    values = []
    for name, preset in PRESETS.items():
        value = env_config(preset, EnvConfig.hand, EnvConfig.obj, "cpu")
        for key in path:
            value = getattr(value, key)
        values.append(f"{name} {value}")
    return ", ".join(values)


def _preset_values(key: str) -> str:
    """Each preset's value of ``key``, where it has one (for --help)."""
    return ", ".join(f"{name} {preset[key]}" for name, preset in PRESETS.items() if key in preset)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = ArgumentParser(prog="python -m hot_warp.train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hand", default=None, help="hand asset (default: the dataset manifest's; " f"{EnvConfig.hand} for the embedded default)")
    p.add_argument("--object", default=None, help="object asset (default: the dataset manifest's; " f"{EnvConfig.obj} for the embedded default)")
    p.add_argument("--skills", default="grasp", help="comma-separated skills to train on (default: %(default)s)")
    p.add_argument("--data", nargs="+", default=None,
                   help="HOP dataset dir with train/ and test/, or several, one per object (default: synthesise the embedded default; "
                        "with --resume: the run's)")
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help="PPO preset (default: cpu on CPU, gpu on CUDA)")
    p.add_argument("--num-envs", type=int, default=None, help="parallel worlds (default: the preset's)")
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda if available)")
    p.add_argument("--max-iterations", type=int, default=None, help="PPO iterations in this run (default: 35 on CPU, 1000 on CUDA)")
    p.add_argument("--max-minutes", type=float, default=None, help="stop (and checkpoint) after this wall time")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    p.add_argument("--resume", default=None, help="run folder to continue from its newest checkpoint")
    p.add_argument("--runs", default="runs", help="where run folders go (default: %(default)s)")
    p.add_argument("--save-interval", type=int, default=None,
                   help=f"iterations between checkpoints (default: {SAVE_INTERVAL}; with --resume the run's)")
    p.add_argument("--default-clips", type=int, default=120, help="clips in the embedded default dataset (default: %(default)s)")
    p.add_argument("--scale-prob", type=float, default=None,
                   help="share of worlds with the object scaled by U(0.75, 1.5), drawn once per world (paper: 0.2; default: "
                        f"the preset's: {_by_preset('scale_prob')})")
    p.add_argument("--episode-length", type=int, default=None,
                   help="training episode cap [policy steps] (paper: 60; a clip that ends first ends the episode; default: "
                        f"the preset's: {_by_preset('episode_length')}); evaluation plays every clip whole")
    p.add_argument("--first-frame-prob", type=float, default=None,
                   help="share of training resets that start at the clip's first frame, the others at a uniformly drawn "
                        f"frame (default: the preset's: {_by_preset('first_frame_prob')})")
    p.add_argument("--wrist-feedforward", action="store_true", default=None,
                   help="add the reference's wrist step to the accumulated wrist target (not in the paper)")
    p.add_argument("--residual-to-reference", action=argparse.BooleanOptionalAction, default=None,
                   help="actions are residuals around the Open-Loop controller: the wrist feedforward above, finger "
                        "targets = the reference's + --finger-residual-scale x action, and the actor's output layer "
                        "starts at zero, so PPO starts from Open-Loop without a warm start (not in the paper; default: "
                        f"the preset's: on for {' and '.join(n for n, p in PRESETS.items() if p.get('residual_to_reference'))}, off for the others)")
    p.add_argument("--finger-residual-scale", type=float, default=FINGER_RESIDUAL_SCALE,
                   help="finger residual at action 1 [rad] with --residual-to-reference (default: %(default)s)")
    p.add_argument("--reward-errors", default=None, choices=("squared", "hand"),
                   help="how the reward measures errors (kernels/reward.py): hand scale (RMS metres, quaternion-component "
                        "MSE) or squared SI units; the paper gives the λ, not the units (docs/experiments/reward.md; "
                        f"default: {RewardConfig.error_form})")
    p.add_argument("--reward-contact", default=None, choices=("tips", "hand"),
                   help="what r_contact compares: per-fingertip labels, or frame-wise hand-object contact "
                        f"(kernels/reward.py; default: {RewardConfig.contact_form})")
    p.add_argument("--reward-weight", action="append", default=[], metavar="KEY=VALUE",
                   help="override a numeric RewardConfig field, e.g. lam_p=40 (repeatable; hot_warp/config.py lists them)")
    p.add_argument("--termination", action="append", default=[], metavar="KEY=VALUE",
                   help="a failure threshold that ends a training episode, in SI units (m, rad): fail_obj_pos, fail_hand "
                        f"(default {TerminationConfig.fail_obj_pos}, {TerminationConfig.fail_hand} m) or fail_obj_rot "
                        "(default π: never), e.g. fail_obj_pos=0.05 fail_obj_rot=0.5236 fails where the success rule "
                        "does (repeatable; TerminationConfig; the evaluation and the periodic checks keep the defaults)")
    p.add_argument("--skill-override", action="append", default=[], metavar="SKILL.FIELD=VALUE",
                   help="one skill's training term in place of its record's, e.g. regrasp.lam_p=100 (FIELD: "
                        f"{', '.join(f.name for f in dataclasses.fields(SkillOverride))}; repeatable; "
                        "EnvConfig.skill_overrides)")
    p.add_argument("--reward-off", action="append", default=[], metavar="TERM",
                   help="remove a reward term from the product (its λ = 0, so its factor is 1; the reward ablation): one of "
                        f"{', '.join(TERM_NAMES)}, or the paper's "
                        + ", ".join(f"{k} ({' + '.join(v)})" for k, v in TERM_GROUPS.items()) + " "
                        "(repeatable; RewardConfig.off)")
    p.add_argument("--no-augmentation", action="store_true",
                   help="no data augmentation (the ablation): no initial-state perturbation (finger angle/velocity, object "
                        "pose/velocity and wrist noise: resets at the reference state), no pushes, no object-scale "
                        "randomisation (scale_prob 0) and no stage-2 object friction/mass randomisation")
    p.add_argument("--max-clips", type=int, default=None, metavar="N",
                   help="train on N clips of each skill (the data-volume ablation: 10, 100, 1000), a subset drawn by "
                        "--seed and kept in config.json (default: all)")
    p.add_argument("--wrist-pos-scale", type=float, default=None,
                   help=f"wrist translation per step at action 1 [m] (ActionConfig.wrist_pos_scale; default: the preset's: {_by_preset('action', 'wrist_pos_scale')})")
    p.add_argument("--wrist-rot-scale", type=float, default=None,
                   help=f"wrist rotation per step at action 1 [rad] (ActionConfig.wrist_rot_scale; default: the preset's: {_by_preset('action', 'wrist_rot_scale')})")
    p.add_argument("--wrist-velocity-target", action="store_true", default=None,
                   help="the wrist drive damps towards the reference's velocity, not towards rest (ActionConfig.wrist_velocity_target; "
                        "the Open-Loop baseline of the run's evaluation too; not in the paper)")
    p.add_argument("--wrist-around-reference", action="store_true", default=None,
                   help="wrist target = the reference's next pose + this step's offset, not accumulated (ActionConfig.wrist_around_reference)")
    p.add_argument("--exploration-frames", type=float, default=0.0,
                   help="finger exploration noise correlated over this many policy steps (AR(1), same marginal std; "
                        "0: white noise, the paper's) (default: %(default)s)")
    p.add_argument("--noslip-iterations", type=int, default=None,
                   help=f"MuJoCo noslip post-solver iterations (SolverConfig.noslip_iterations; default: {SolverConfig.noslip_iterations} = off)")
    p.add_argument("--substeps", type=int, default=None,
                   help=f"physics substeps per 60 fps policy step (EnvConfig.substeps; default {EnvConfig.substeps} = the paper's 120 Hz)")
    p.add_argument("--warm-start", type=int, default=None,
                   help="DAgger rollouts fitting the actor to the Open-Loop controller before PPO, 0 = off (not in the paper; "
                        f"default: 0 with the residual start, else the preset's: {_preset_values('warm_start')})")
    p.add_argument("--warm-start-updates", type=int, default=None,
                   help=f"Adam steps fitting the actor after each warm-start rollout (default: the preset's: {_preset_values('warm_start_updates')})")
    p.add_argument("--anchor-weight", type=float, default=None,
                   help="weight of the behaviour-cloning pass towards the Open-Loop label after each PPO update, 0 = off "
                        "(hot_warp/anchor.py, not in the paper; default: the preset's)")
    p.add_argument("--anchor-decay", type=float, default=None, help="per-update decay of --anchor-weight (default: the preset's)")
    p.add_argument("--learning-rate", type=float, default=None, help="PPO learning rate (default: the preset's)")
    p.add_argument("--action-std", type=float, default=None,
                   help=f"the fixed std of the Gaussian exploration noise on the actions (default: the paper's {ACTION_STD})")
    p.add_argument("--wrist-action-std", type=float, default=None,
                   help="the same for the 6 wrist components alone (default: --action-std); an accumulated wrist target "
                        "integrates their noise into a random walk")
    p.add_argument("--freeze-iterations", type=int, default=None,
                   help="PPO iterations after the warm start that train only the critic (default: the preset's)")
    p.add_argument("--validation-clips", type=int, default=None,
                   help="clips of each skill held out of the train split to validate the trained policy against its start: "
                        "kept only if better on them by frame SR (by 2 standard errors) and not worse by the paper's SR, "
                        "else the run's result is its start (start.pt); 0 = off (default: the preset's: " + ", ".join(
                            f"{n} {pr.get('validation_clips', 0)}" for n, pr in PRESETS.items()) + ")")
    p.add_argument("--validate-every", type=int, default=None,
                   help="with validation clips, check the policy on them every N iterations (validation_curve.jsonl, "
                        "TensorBoard Validation/*; best.pt: the run's result so far); 0 = only the final policy (default: "
                        "the preset's: " + ", ".join(f"{n} {pr.get('validate_every', 0)}" for n, pr in PRESETS.items()) + ")")
    p.add_argument("--distributed", action="store_true",
                   help="multi-process training under torchrun: one env shard per rank, gradients all-reduced (NCCL/gloo)")
    p.add_argument("--run-name", default=None, help="run folder name (default: {task}__{hand}__{object}__{seed}__{time})")
    p.add_argument("--loop", default=None, choices=("hot", "rsl_rl"),
                   help="iteration loop: hot_warp.learn's (no host sync per step) or rsl-rl's OnPolicyRunner.learn (default: hot)")
    p.add_argument("--cuda-graph-update", action=argparse.BooleanOptionalAction, default=None,
                   help="replay PPO's minibatch step as one CUDA graph (hot_warp.ppo.HotPPO.cuda_graph; CUDA only; "
                        "default: the preset's; gpu: on; with --resume it replaces the run's)")
    p.add_argument("--cuda-graph-act", action=argparse.BooleanOptionalAction, default=None,
                   help="replay the rollout's policy inference as one CUDA graph per step (hot_warp.ppo.HotPPO.cuda_graph_act; "
                        "CUDA only; default: the preset's, off; with --resume it replaces the run's)")
    p.add_argument("--no-eval", action="store_true", help="skip the final evaluation")
    p.add_argument("--eval-seeds", type=int, default=None,
                   help=f"seeds per test clip in the final evaluation (default: {EVAL_SEEDS}; with --resume the run's)")
    p.add_argument("--obs-mode", default=None, choices=OBS_MODES,
                   help="the policy's observation set (EnvConfig.obs_mode): hot (wrist-local), world (no localisation: the "
                        "ablation), skillmimic (no object keypoints), dexgen (no object state, finger PD errors), "
                        "hot_no_wrist_target (hot without wrist_target_pos/rot: the paper's list) "
                        f"(default: {EnvConfig.obs_mode})")
    p.add_argument("--baseline", default=None, choices=sorted(BASELINES),
                   help="train the paper's SkillMimic- or DexGen-style baseline (hot_warp.policy.BASELINES): its --obs-mode, "
                        "absolute actions (--no-residual-to-reference, no warm start or anchor), uniform clip sampling, "
                        "--no-augmentation and, for dexgen, the object-pose and finger-DoF reward terms only")
    return apply_baseline(p.parse_args(argv))


def apply_baseline(args: argparse.Namespace) -> argparse.Namespace:
    """Set the flags ``--baseline`` implies (:data:`~hot_warp.policy.BASELINES`); SystemExit where one given contradicts it."""
    if args.baseline is None:
        return args
    b = BASELINES[args.baseline]
    if args.obs_mode not in (None, b["obs_mode"]):
        raise SystemExit(f"error: --obs-mode {args.obs_mode} with --baseline {args.baseline} (which observes {b['obs_mode']})")
    if args.residual_to_reference:
        raise SystemExit(f"error: --residual-to-reference with --baseline {args.baseline} (which uses absolute actions)")
    args.obs_mode = b["obs_mode"]
    args.residual_to_reference = False
    args.no_augmentation = True
    if b["reward_off"] and not getattr(args, "reward_off", None):
        args.reward_off = list(b["reward_off"])
    return args


def _number(text: str, where: str) -> float:
    """``text`` as a float; SystemExit naming ``where`` (the flag and its key) if it is not a number."""
    try:
        return float(text)
    except ValueError:
        raise SystemExit(f"error: {where}: '{text}' is not a number") from None


def _reward_weights(pairs: list[str]) -> dict[str, float]:
    """``KEY=VALUE`` pairs (``--reward-weight``) as numeric :class:`RewardConfig` overrides; SystemExit on a bad one."""
    numeric = {f.name for f in dataclasses.fields(RewardConfig) if isinstance(getattr(RewardConfig(), f.name), float)}
    out = {}
    for pair in pairs:
        key, text = key_value(pair, "--reward-weight", numeric)
        value = _number(text, f"--reward-weight {key}")
        if not value >= 0.0:
            raise SystemExit(f"error: --reward-weight {key} must be >= 0 (got {text})")
        out[key] = value
    return out


def _termination(pairs: list[str]) -> dict[str, float]:
    """``KEY=VALUE`` pairs (``--termination``) as :class:`TerminationConfig` overrides; SystemExit on a bad one."""
    out = {}
    for pair in pairs:
        key, text = key_value(pair, "--termination", set(FAILURE_FIELDS))
        value = _number(text, f"--termination {key}")
        if not value > 0.0:
            raise SystemExit(f"error: --termination {key} must be > 0 (got {text})")
        out[key] = value
    return out


def _skill_overrides(pairs: list[str]) -> dict[str, SkillOverride]:
    """``SKILL.FIELD=VALUE`` pairs (``--skill-override``) as :class:`SkillOverride` entries; SystemExit on a bad one."""
    fields = {f.name for f in dataclasses.fields(SkillOverride)}
    out: dict[str, SkillOverride] = {}
    for pair in pairs:
        name, dot, rest = pair.partition(".")
        if not dot or name not in SKILL_TABLE:
            raise SystemExit(f"error: --skill-override {pair}: not SKILL.FIELD=VALUE with SKILL one of {', '.join(SKILL_TABLE)}")
        key, text = key_value(rest, f"--skill-override {name}", fields)
        value = _number(text, f"--skill-override {pair}")
        if not value >= 0.0 or (key == "perturb_prob" and value > 1.0):
            raise SystemExit(f"error: --skill-override {pair}: out of range (>= 0; a probability <= 1)")
        setattr(out.setdefault(name, SkillOverride()), key, value)
    return out


def env_overrides(args: argparse.Namespace) -> dict:
    """The EnvConfig changes of the flags given (:data:`ENV_FLAGS`, ``--reward-weight``), nested as in config.json.

    Raises:
        SystemExit: a flag's value is out of range.
    """
    if args.noslip_iterations is not None and args.noslip_iterations < 0:
        raise SystemExit(f"error: --noslip-iterations must be >= 0 (got {args.noslip_iterations})")
    if args.substeps is not None and args.substeps < 1:
        raise SystemExit(f"error: --substeps must be >= 1 (got {args.substeps})")
    if args.episode_length is not None and args.episode_length < 2:
        raise SystemExit(f"error: --episode-length must be >= 2 (got {args.episode_length})")
    if args.first_frame_prob is not None and not 0.0 <= args.first_frame_prob <= 1.0:
        raise SystemExit(f"error: --first-frame-prob must be in [0, 1] (got {args.first_frame_prob})")
    for key in ("wrist_pos_scale", "wrist_rot_scale"):
        v = getattr(args, key)
        if v is not None and not v > 0.0:
            raise SystemExit(f"error: --{key.replace('_', '-')} must be > 0 (got {v})")
    out: dict = {"reward": _reward_weights(args.reward_weight)}
    for flag, path in ENV_FLAGS.items():
        value = getattr(args, flag)
        if value is not None:
            node = out
            for key in path[:-1]:
                node = node.setdefault(key, {})
            node[path[-1]] = value
    if args.reward_off:
        out["reward"]["off"] = reward_off(args.reward_off)
    if args.termination:
        out["termination"] = _termination(args.termination)
    if args.skill_override:
        out["skill_overrides"] = _skill_overrides(args.skill_override)
    if args.no_augmentation:
        if args.scale_prob:
            raise SystemExit(f"error: --scale-prob {args.scale_prob} with --no-augmentation (which sets it to 0)")
        out["scale_prob"] = 0.0
    return out


def reward_off(names: list[str]) -> tuple[str, ...]:
    """The terms ``--reward-off`` names (a term, or a paper group of :data:`TERM_GROUPS`), in ``TERM_NAMES`` order."""
    off = set()
    for name in names:
        terms = TERM_GROUPS.get(name, (name,))
        if any(t not in TERM for t in terms):
            raise SystemExit(f"error: --reward-off {name}: not a reward term (one of {', '.join(TERM_NAMES)}, "
                             f"or {', '.join(TERM_GROUPS)})")
        off.update(terms)
    return tuple(t for t in TERM_NAMES if t in off)


def ablation_options(args: argparse.Namespace, setup) -> dict:
    """The config.json keys of the ablation switches, ``augmentation``, ``max_clips``, ``train_clips`` (per dataset,
    indices into its train split; None: all), ``validation_clips`` (per dataset, the train split's clips held out of
    training by the preset's ``validation_clips``; None: none) and ``curriculum``: a new run's from the flags, a
    resumed run's from its config.json (given again, they must be the run's). Restricts ``setup.train_ds`` to
    ``train_clips`` and sets ``setup.validation_ds``.

    Raises:
        UserError: a bad ``--max-clips``, or a switch given with ``--resume`` that differs from the run's.
    """
    datasets = setup.train_ds if isinstance(setup.train_ds, list) else [setup.train_ds]
    saved = setup.saved
    if saved is None:
        if args.max_clips is not None and args.max_clips < 1:
            raise UserError(f"--max-clips must be >= 1 (got {args.max_clips})")
        curriculum = CurriculumConfig(**(NO_AUGMENTATION if args.no_augmentation else {}))
        held = int(setup.preset.get("validation_clips", 0))
        try:
            val = [held_out_clips(ds, setup.skills, held, setup.seed) for ds in datasets] if held else None
            clips = None if args.max_clips is None and not held else [clip_budget(ds, setup.skills, args.max_clips, setup.seed, held)
                                                                     for ds in datasets]
        except ValueError as e:
            raise UserError(one_line(e)) from None
        opts = {"augmentation": not args.no_augmentation, "max_clips": args.max_clips, "train_clips": clips,
                "validation_clips": val, "curriculum": dataclasses.asdict(curriculum)}
    else:
        cfg_path = os.path.join(setup.run_dir, "config.json")
        opts = {"augmentation": saved.get("augmentation", True), "max_clips": saved.get("max_clips"),
                "train_clips": saved.get("train_clips"), "validation_clips": saved.get("validation_clips"),
                "curriculum": saved.get("curriculum", dataclasses.asdict(CurriculumConfig()))}
        off = tuple(setup.env_cfg.reward.off)
        differs = []
        if args.max_clips is not None and args.max_clips != opts["max_clips"]:
            differs.append((f"--max-clips {args.max_clips}", f"max_clips {opts['max_clips']}"))
        if args.no_augmentation and opts["augmentation"]:
            differs.append(("--no-augmentation", "augmentation true"))
        if args.reward_off and reward_off(args.reward_off) != off:
            differs.append((f"--reward-off {' '.join(args.reward_off)}", f"env.reward.off {list(off)}"))
        for flag, kept in differs[:1]:
            raise UserError(f"{flag}: {cfg_path} has {kept}; --resume continues the run as it was made")
    for key in ("validation_clips", "train_clips"):  # both are subsets of the full train split
        clips = opts[key]
        if clips is None:
            continue
        if len(clips) != len(datasets) or any(max(idx, default=0) >= len(ds.clip_start) for idx, ds in zip(clips, datasets)):
            raise UserError(f"{key} of {os.path.join(setup.run_dir, 'config.json')} do not fit the dataset's train split")
        subsets = [ds.subset(idx) for ds, idx in zip(datasets, clips)]
        if key == "validation_clips":
            setup.validation_ds = subsets
        else:
            setup.train_ds = subsets if isinstance(setup.train_ds, list) else subsets[0]
    return opts


def training_preset(args: argparse.Namespace, device: str) -> dict:
    """The preset a new run trains with: ``--preset`` (default: gpu on CUDA, cpu on CPU) as the flags modify it."""
    name = args.preset or ("gpu" if device.startswith("cuda") else "cpu")
    preset = make_preset(name)
    if args.num_envs:
        preset["num_envs"] = args.num_envs
    residual = preset.get("residual_to_reference", False) if args.residual_to_reference is None else args.residual_to_reference
    preset["residual_to_reference"] = residual
    if residual:
        if args.finger_residual_scale <= 0.0:
            raise SystemExit(f"error: --finger-residual-scale must be > 0 (got {args.finger_residual_scale})")
        # the zero action is Open-Loop already: no warm start unless asked for, and a zero output layer
        preset["warm_start"] = 0
        preset["actor_init"] = "zero_output"
    if args.baseline:
        # the paper's baselines start from scratch with absolute actions and sample clips uniformly; their start is no
        # Open-Loop to fall back to, so no validation against it
        preset.update(baseline=args.baseline, warm_start=0, anchor_weight=0.0, adaptive_sampling=False, validation_clips=0)
    for key in PRESET_FLAGS:
        if getattr(args, key) is not None:
            preset[key] = getattr(args, key)
    for key in ("action_std", "wrist_action_std"):
        v = getattr(args, key)
        if v is not None and not v > 0.0:
            raise SystemExit(f"error: --{key.replace('_', '-')} must be > 0 (got {v})")
    if args.exploration_frames < 0.0:
        raise SystemExit(f"error: --exploration-frames must be >= 0 (got {args.exploration_frames})")
    if args.exploration_frames > 0.0:
        preset["exploration_frames"] = args.exploration_frames
    return preset


@dataclasses.dataclass
class Setup:
    """What a run trains on and with: from the flags (a new run) or from the run's config.json (a resume)."""

    env_cfg: EnvConfig
    preset: dict
    data: list[str]
    """The dataset folders, one per object of ``env_cfg.object_set()`` (in its order)."""
    skills: list[str]
    seed: int
    run_dir: str
    train_ds: list[ClipDataset]
    """Each dataset's train split (all skills)."""
    saved: dict | None = None
    """The run's config.json on a resume."""
    validation_ds: list[ClipDataset] | None = None
    """Each dataset's validation clips (the preset's ``validation_clips``, held out of ``train_ds``), or None."""
    validation: RunValidation | None = None
    """The run's checks on ``validation_ds`` (set by :func:`train` on the process that writes the run), or None."""


def new_setup(args: argparse.Namespace, world: int = 1) -> Setup:
    """A new run's setup; synthesises the embedded default dataset when no ``--data`` is given."""
    device = args.device or default_device()
    preset = training_preset(args, device)
    overrides = env_overrides(args)
    skills = [s for s in args.skills.split(",") if s]
    data = args.data or [default_dataset(args.hand or EnvConfig.hand, args.object or EnvConfig.obj, os.path.join(args.runs, "data"),
                                         args.default_clips, skills, args.seed)]
    if len(data) > 1 and args.object is not None:
        raise UserError(f"--object {args.object}: with several --data datasets the objects are their manifests'")
    train_ds = [train_split(d) for d in data]
    hand, objects = dataset_set_assets(train_ds, data, args.hand)
    if len(objects) == 1:
        dataset_assets(train_ds[0], data[0], hand, args.object)
    env_cfg = env_config(preset, hand, objects[0], device, args.seed, overrides, args.finger_residual_scale)
    if len(objects) > 1:
        env_cfg.objects = objects
    name = args.run_name or run_name("-".join(skills), hand, "+".join(objects), args.seed)
    if world > 1:
        box = [name]
        dist.broadcast_object_list(box, src=0)  # every rank uses rank 0's run folder
        name = box[0]
    return Setup(env_cfg, preset, data, skills, args.seed, os.path.join(args.runs, name), train_ds)


def _resume_conflict(overrides: dict, saved: dict, prefix: str = "") -> tuple[str, object, object] | None:
    """The first EnvConfig field that a resume's flags (:func:`env_overrides`) set to another value than the run's
    config.json has, as (dotted path, given, kept); None if every flag given agrees with the run."""
    for key, value in overrides.items():
        path = f"{prefix}{key}"
        kept = saved.get(key) if isinstance(saved, dict) else None
        if dataclasses.is_dataclass(value):
            value = {k: v for k, v in to_dict(value).items() if v is not None}
        if isinstance(value, dict):
            found = _resume_conflict(value, kept if isinstance(kept, dict) else {}, path + ".")
            if found:
                return found
        else:
            given, kept = (list(v) if isinstance(v, tuple) else v for v in (value, kept))
            if given != kept:
                return path, given, kept
    return None


def resumed_setup(args: argparse.Namespace) -> Setup:
    """The setup of the run ``--resume`` names, from its config.json (``--data``: the same dataset at another path)."""
    saved, cfg_path = read_run_config(args.resume), os.path.join(args.resume, "config.json")
    env_cfg = from_dict(EnvConfig, saved["env"])
    for flag, given, kept in (("--hand", args.hand, env_cfg.hand), ("--object", args.object, env_cfg.obj)):
        if given is not None and given != kept:
            raise UserError(f"{flag} {given}: {cfg_path} trains on '{kept}'; --resume continues the run as it was made")
    data = args.data or data_dirs(saved["data"])  # a run moved to another machine
    if args.device:
        env_cfg.device = args.device
    train_ds = checked_splits(data, "train", env_cfg.hand, env_cfg.object_set(), (cfg_path, cfg_path))
    preset = dict(saved["preset"])
    for key in PRESET_FLAGS:
        given = getattr(args, key)
        if given is None:
            continue
        if key in RUNTIME_FLAGS:
            preset[key] = given
        elif given != preset.get(key):
            raise UserError(f"--{key.replace('_', '-')} {given}: {cfg_path} has preset.{key} {preset.get(key)}; --resume "
                            "continues the run as it was made")
    return Setup(env_cfg, preset, data, saved["skills"], saved["seed"], args.resume, train_ds, saved)


def train(setup: Setup, opts: dict, args: argparse.Namespace, rank: int = 0, world: int = 1) -> dict:
    """Build the env and the runner, write a new run's config.json, resume or start the policy and train; return
    the run's summary (``signalled``: stopped by SIGTERM)."""
    env_cfg, preset, seed, run_dir = setup.env_cfg, setup.preset, setup.seed, setup.run_dir
    if world > 1:
        env_cfg.seed = seed + 1000 * rank  # per-rank env shard: its own resets and perturbations
    torch.manual_seed(seed)
    train_ds = [select_skills(ds, setup.skills) for ds in setup.train_ds]
    t0 = time.time()
    env = TrackingEnv(env_cfg, train_ds[0] if len(train_ds) == 1 else train_ds)
    sampling = SamplingConfig() if preset.get("adaptive_sampling", True) else SamplingConfig(lambda_s=0.0)  # 0: uniform
    vec = HotVecEnv(env, preset["num_steps_per_env"], sampling=sampling, curriculum=from_dict(CurriculumConfig, opts.get("curriculum", {})),
                   seed=seed + rank)
    train_cfg = rsl_rl_config(preset, seed, save_interval=opts["save_interval"])
    torch_device = (f"cuda:{env.device.ordinal}" if world > 1 else "cuda") if env.device.is_cuda else "cpu"
    anchored = preset.get("anchor_weight", 0.0) > 0.0
    if anchored:
        train_cfg["algorithm"]["class_name"] = AnchoredPPO
    runner = make_runner(vec, copy.deepcopy(train_cfg), run_dir if rank == 0 else None, torch_device)
    if anchored:
        runner.alg.configure(env, preset["anchor_weight"], preset.get("anchor_decay", 0.99), preset.get("anchor_min", 0.0))
    fresh = setup.saved is None and not os.path.isdir(run_dir)
    if setup.saved is None and rank == 0:
        # the run folder appears once the data, the env and the runner are built: a bad input leaves nothing behind
        write_run_config(run_dir, {
            "env": to_dict(env_cfg), "preset": preset, "data": run_data(setup.data), "skills": setup.skills, "seed": seed,
            "sampling": dataclasses.asdict(sampling), "curriculum": dataclasses.asdict(CurriculumConfig()), **opts})
    ckpt = resume_checkpoint(runner, run_dir, " ".join(setup.data), rank)
    if ckpt:
        print(f"[hot_warp.train] resumed {ckpt} at iteration {runner.current_learning_iteration}", flush=True)
    elif setup.saved is not None:
        print(f"[hot_warp.train] {run_dir} has no checkpoint yet: training starts at iteration 0", flush=True)
    print(f"[hot_warp.train] {sum(len(ds.clip_start) for ds in train_ds)} clips{' of ' + '+'.join(env.objects) if env.multi_object else ''}, {env.num_envs} worlds on {env.device}, obs {env.num_obs}, "
          f"actions {env.num_actions}, built in {time.time() - t0:.1f}s -> {run_dir}", flush=True)
    if not ckpt:
        start_policy(runner, vec, env, preset, seed + rank, run_dir if rank == 0 else None)
        if setup.validation_ds and rank == 0:
            runner.save(os.path.join(run_dir, START_CHECKPOINT))  # the policy before any update: validation's baseline
    if setup.validation_ds and rank == 0:
        setup.validation = RunValidation(setup, runner, int(preset.get("validate_every", 0)))
        runner.on_iteration = setup.validation

    iters = args.max_iterations or (CPU_ITERATIONS if torch_device == "cpu" else 1000)
    actor_before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    t_train = time.time()
    done, signalled = train_iterations(runner, vec, iters, run_dir, args.max_minutes, fresh=fresh and rank == 0)
    checks = setup.validation.seconds if setup.validation else 0.0  # the periodic validation's, apart
    wall = time.time() - t_train - checks
    steps = done * preset["num_steps_per_env"] * env.num_envs * world
    # how far the actor moved in this run: 0 after updates beyond the critic-only ones means it was never trained
    moved = max((float((p.detach() - q).abs().max()) for p, q in zip(runner.alg.actor.parameters(), actor_before)), default=0.0)
    summary = {"iterations": runner.current_learning_iteration, "iterations_this_run": done, "wall_s": wall,
               "env_steps_per_s_incl_learning": steps / max(wall, 1e-9), "device": device_name(env),
               "checkpoint": latest_checkpoint(run_dir), "ranks": world, "actor_max_change": moved, "validation_s": checks}
    if moved == 0.0 and done > (0 if ckpt else int(preset.get("freeze_iterations", 0))) + 1:
        print(f"[hot_warp.train] warning: {done} iterations left every actor parameter as it was: the policy did not "
              "train", flush=True)
    if world > 1:
        # every rank must hold the same parameters after the all-reduced updates: record each rank's checksum
        local = float(sum(p.detach().double().sum().item() for p in runner.alg.actor.parameters()))
        sums = [None] * world
        dist.all_gather_object(sums, local)
        summary["rank_actor_checksums"] = sums
        # the last collective: leave the group now, so no rank exits with gloo/NCCL threads still running (a rank
        # that exits first can otherwise abort with "terminate called without an active exception")
        dist.destroy_process_group()
    return dict(summary, signalled=signalled)


class RunValidation:
    """A validating run's checks (``setup.validation_ds``, the clips its preset's ``validation_clips`` held out of
    training; 1 seed, both protocols, the envs built at the first check): each checkpoint checked is rolled out beside
    the run's start (``start.pt``) on the same rollouts, and passes where its frame SR beats the start's by at least
    :data:`VALIDATION_MARGIN_SE` standard errors of the paired per-rollout difference and its paper SR is not below the
    start's. Each check appends a line to ``validation_curve.jsonl`` and TensorBoard's ``Validation/*``; ``best.pt``
    (``best.json``) is the run's result so far: the passing checkpoint with the highest paper SR, then frame SR, else
    the start. Every ``every`` iterations of the hot loop (the preset's ``validate_every``; 0: only the final
    checkpoint) it checks the newest policy as ``model_<it>.pt``."""

    def __init__(self, setup: Setup, runner=None, every: int = 0):
        self.setup, self.runner, self.every = setup, runner, int(every)
        self.start = os.path.join(setup.run_dir, START_CHECKPOINT)
        self.validator = None
        self.start_runs = None
        self.checked: dict[str, dict] = {}
        """This process's checks by checkpoint path."""
        self.seconds = 0.0
        """Wall time of this process's checks [s] (not counted in a run's env-steps/s)."""

    def __call__(self, it: int) -> None:
        if self.every <= 0 or it <= 0 or it % self.every:
            return
        if not os.path.exists(self.start):  # e.g. a packed run resumed elsewhere without it
            print(f"[hot_warp.train] {self.start} missing: no periodic validation", flush=True)
            self.every = 0
            return
        checkpoint = os.path.join(self.setup.run_dir, f"model_{it}.pt")
        if not os.path.exists(checkpoint):
            self.runner.save(checkpoint)
        self.check(checkpoint, it)

    def _path(self, name: str) -> str:
        return os.path.join(self.setup.run_dir, name)

    def check(self, checkpoint: str, it: int) -> dict:
        """Roll ``checkpoint`` (iteration ``it``) out beside the start; record and return the check (with ``runs``, the
        paired rollouts, and ``cmp``, :func:`~hot_warp.evaluation.paired_gain`'s comparison)."""
        t0 = time.time()
        if self.validator is None:
            val = self.setup.validation_ds
            self.validator = Validator(self.setup.env_cfg, val if len(val) > 1 else val[0])
            self.start_runs = self.validator.rollouts(self.start, "start")
        runs = self.validator.rollouts(checkpoint, f"iteration {it}")
        cmp = paired_gain(runs, self.start_runs)
        better = cmp["gain"] > 0.0 and cmp["gain"] >= VALIDATION_MARGIN_SE * cmp["gain_se"]
        paper_ok = cmp["new"]["paper_sr"] >= cmp["old"]["paper_sr"]
        entry = {"iteration": it, "checkpoint": checkpoint, "frame_sr": cmp["new"]["frame_sr"], "paper_sr": cmp["new"]["paper_sr"],
                 "start_frame_sr": cmp["old"]["frame_sr"], "start_paper_sr": cmp["old"]["paper_sr"], "gain": cmp["gain"],
                 "gain_se": cmp["gain_se"], "rollouts": cmp["rollouts"], "better": better, "paper_ok": paper_ok,
                 "passes": better and paper_ok}
        with open(self._path(VALIDATION_CURVE), "a") as f:
            f.write(json.dumps(entry) + "\n")
        writer = getattr(getattr(self.runner, "logger", None), "writer", None)
        if writer is not None:
            for key in ("frame_sr", "paper_sr", "gain"):
                writer.add_scalar(f"Validation/{key}", entry[key], it)
        best = read_best(self.setup.run_dir)

        def rank(e: dict) -> tuple:
            return (e["paper_sr"], e["frame_sr"])

        if best is None or (entry["passes"] and (best["checkpoint"] == self.start or rank(entry) > rank(best))):
            chosen = entry if entry["passes"] else {
                "iteration": "start", "checkpoint": self.start, "frame_sr": entry["start_frame_sr"],
                "paper_sr": entry["start_paper_sr"], "start_frame_sr": entry["start_frame_sr"],
                "start_paper_sr": entry["start_paper_sr"], "rollouts": entry["rollouts"]}
            tmp = self._path(BEST_CHECKPOINT + ".tmp")
            shutil.copyfile(chosen["checkpoint"], tmp)
            os.replace(tmp, self._path(BEST_CHECKPOINT))
            atomic_write_text(self._path(BEST_RECORD), json.dumps(chosen, indent=1))
            best = chosen
        print(f"[hot_warp.train] validation at iteration {it} on {cmp['rollouts']} held-out training clips: "
              f"{100 * entry['frame_sr']:.1f}% frame SR / {100 * entry['paper_sr']:.1f}% paper SR, the start "
              f"{100 * entry['start_frame_sr']:.1f}% / {100 * entry['start_paper_sr']:.1f}% (frame gain {100 * cmp['gain']:+.1f} ± "
              f"{100 * cmp['gain_se']:.1f} points); result so far: "
              f"{'the start' if best['checkpoint'] == self.start else 'iteration ' + str(best['iteration'])}", flush=True)
        self.checked[checkpoint] = dict(entry, runs=runs, cmp=cmp)
        self.seconds += time.time() - t0
        return self.checked[checkpoint]


def validated_checkpoint(setup: Setup, final: str, iteration: int) -> str:
    """The run's result: the final policy (``final``) checked (:meth:`RunValidation.check`, unless the periodic checks
    already did), then the checkpoint :class:`RunValidation` chose over every check of the run: the passing one with the
    highest paper SR, else the start. Writes ``validation.json`` (the final policy against the start, and the choice)
    and prints the comparison and the choice. ``final`` is the checkpoint of ``iteration``."""
    validation = setup.validation
    if not os.path.exists(validation.start):
        print(f"[hot_warp.train] {validation.start} missing: the final policy is kept without validation", flush=True)
        return final
    check = validation.checked.get(final) or validation.check(final, iteration)
    best = read_best(setup.run_dir)
    kept = best["checkpoint"] if os.path.exists(best["checkpoint"]) else os.path.join(setup.run_dir, BEST_CHECKPOINT)
    cmp, clips = check["cmp"], sum(len(ds.clip_start) for ds in setup.validation_ds)
    atomic_write_text(os.path.join(setup.run_dir, "validation.json"), json.dumps(
        {"clips": clips, "seeds": 1, "checkpoints": {"final": final, "start": validation.start}, "margin_se": VALIDATION_MARGIN_SE,
         **cmp, "rollouts_detail": {"final": check["runs"], "start": validation.start_runs}, "kept": kept,
         "kept_iteration": best["iteration"]}, indent=1))
    new, old = cmp["new"], cmp["old"]
    why = ("" if check["passes"] else (f"; the final policy's frame gain is under {VALIDATION_MARGIN_SE:g} standard errors" if not check["better"]
                                      else "; the final policy passes fewer episodes by the paper's rule"))
    print(f"[hot_warp.train] validation on {clips} held-out training clips: the final policy {100 * new['frame_sr']:.1f}% frame SR / "
          f"{100 * new['paper_sr']:.1f}% paper SR, its start {100 * old['frame_sr']:.1f}% / {100 * old['paper_sr']:.1f}% (frame gain "
          f"{100 * cmp['gain']:+.1f} ± {100 * cmp['gain_se']:.1f} points){why}: the run's result is " + (
              f"its start ({START_CHECKPOINT})" if best["checkpoint"] == validation.start else
              "the final policy" if best["checkpoint"] == final else f"iteration {best['iteration']} ({os.path.basename(kept)})"), flush=True)
    return kept


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    rank, world = 0, 1
    if args.distributed:
        rank, world, args.device = init_distributed(args.device)
    setup = resumed_setup(args) if args.resume else new_setup(args, world)
    # options a resume keeps (the run's config.json): given again with --resume, they must be the run's
    opts = run_options({"save_interval": args.save_interval, "eval_seeds": args.eval_seeds}, setup.saved,
                       os.path.join(setup.run_dir, "config.json"))
    opts.update(ablation_options(args, setup))  # and the ablation switches, config.json's keys beside them
    conflict = _resume_conflict(env_overrides(args), setup.saved["env"]) if args.resume else None
    if conflict:  # any other flag that sets the env: the run's value or an error, never silently the run's
        path, given, kept = conflict
        flag = next((f"--{f.replace('_', '-')} {given}" for f, p in ENV_FLAGS.items() if ".".join(p) == path),
                    f"the flags' env.{path} {given!r}")
        raise UserError(f"{flag}: {os.path.join(setup.run_dir, 'config.json')} has env.{path} {kept}; --resume continues the "
                        "run as it was made")
    # each dataset's test split, read (and checked against the train split's hand and objects) before the training
    test_ds = None if args.no_eval else checked_splits(setup.data, "test", setup.env_cfg.hand, setup.env_cfg.object_set(),
                                                      ("the train split's",) * 2)
    summary = train(setup, opts, args, rank, world)
    signalled = summary.pop("signalled")
    if rank != 0:
        return 0
    with open(os.path.join(setup.run_dir, "train_summary.json"), "a") as f:
        f.write(json.dumps(summary) + "\n")
    print(f"[hot_warp.train] {summary['iterations_this_run']} iterations in {summary['wall_s']:.0f}s "
          f"({summary['env_steps_per_s_incl_learning']:.0f} env-steps/s incl. learning, actor moved by up to "
          f"{summary['actor_max_change']:.3g}) -> {summary['checkpoint']}", flush=True)
    if signalled:
        if not args.no_eval or setup.validation_ds:
            skipped = "validation and evaluation" if setup.validation_ds else "evaluation"
            print(f"[hot_warp.train] stopped by SIGTERM: skipping {skipped} (resume with --resume RUN)", flush=True)
        return 0
    checkpoint = summary["checkpoint"]
    if setup.validation_ds:  # the run's result: the final policy if it beats its start beyond the noise, else the start
        checkpoint = validated_checkpoint(setup, checkpoint, summary["iterations"])
    if args.no_eval:
        return 0
    if test_ds is None:
        print("[hot_warp.train] no test split: skipping evaluation", flush=True)
        return 0
    test_ds = [select_skills(ds, setup.skills) for ds in test_ds]
    report = evaluate_checkpoint(checkpoint, test_ds[0] if len(test_ds) == 1 else test_ds, seeds=opts["eval_seeds"],
                                 device=setup.env_cfg.device, num_envs=min(256, setup.preset["num_envs"] * 4))
    write_report(report, os.path.join(setup.run_dir, "eval.json"))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
