"""Training presets, the environment a preset trains in, rsl-rl's configuration and runner, actor loading, the
policy's Open-Loop start and the iteration loop with its time budget.

A preset is one dict: PPO's settings (``num_envs`` worlds × ``num_steps_per_env`` steps per update, minibatches,
epochs, learning rate, MLP ``hidden_dims``), the policy's start (``residual_to_reference``, ``warm_start``,
``freeze_iterations``) and ``env``, the :class:`~hot_warp.config.EnvConfig` fields it changes, nested as in
``config.json``'s ``env``. :func:`env_config` builds a preset's env config; ``python -m hot_warp.train`` and
``bench/train_throughput.py`` both call it. A run's ``config.json`` keeps its preset, as modified by the flags.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import shutil
import time

import torch
import torch.distributed as dist
from rsl_rl.models import MLPModel
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from .checkpoint import CheckpointError, load_checkpoint
from .cli import UserError, one_line
from .config import EnvConfig
from .constants import WRIST_ACTIONS
from .learn import configure_cuda_math, fuse_optimizer
from .learn import learn as learn_loop
from .runs import latest_checkpoint, stop_on_sigterm
from .vecenv import TimeBudgetReached
from .warmstart import freeze, warm_start_actor

ACTION_STD = 0.055
"""Fixed Gaussian action std (paper Table "Action Distribution Variance 0.055" = exp(-2.9), not learned)."""
FINGER_RESIDUAL_SCALE = 0.5
"""Finger residual at action 1 [rad] of a ``residual_to_reference`` preset (``--finger-residual-scale``)."""

_TRAIN_ENV = {"scale_prob": 0.2}
"""Every preset's env: the paper's share of worlds with a scaled object (EnvConfig's 0 is the eval's nominal object)."""
_SMALL_WRIST = {"action": {"wrist_pos_scale": 0.005, "wrist_rot_scale": 0.025}}
"""The ``gpu`` and ``cpu`` presets' wrist action scales [m, rad per step at action 1], 4× below ActionConfig's: at
ActionConfig's the fixed exploration noise alone jolts the wrist target hard enough that Open-Loop drops the bottle in
110 of 120 Move rollouts (docs/experiments/wrist-action-scale.md)."""

PRESETS = {
    # The paper's settings: 2048 envs x 32 steps = 65,536 samples per update, minibatch 16,384, 6 epochs, lr 2e-5,
    # fixed std exp(-2.9) = 0.055, MLP [1024, 512, 512] ReLU; no warm start.
    "paper": {"num_envs": 2048, "num_steps_per_env": 32, "num_mini_batches": 4, "num_learning_epochs": 6,
              "learning_rate": 2e-5, "hidden_dims": [1024, 512, 512], "value_loss_coef": 5.0,
              "warm_start": 0, "freeze_iterations": 0, "env": _TRAIN_ENV},
    # One GPU in 10-minute runs: more envs, the policy starting as the Open-Loop controller (residual to the
    # reference with a zeroed output layer, docs/design.md), 20 critic-only iterations, then the paper's learning
    # rate. With --no-residual-to-reference the actor is warm-started from Open-Loop instead (hot_warp/warmstart.py,
    # `warm_start` DAgger rollouts); Adam at 1e-4 or more undoes a warm start within a few updates (docs/design.md).
    # The minibatch step replays as a CUDA graph (hot_warp.ppo.HotPPO; equal to the eager update, half its time:
    # docs/experiments/training-throughput.md); a capture that fails falls back to the eager update. 12 training clips
    # of each skill are held out and the policy is checked on them against its start every 50 iterations (best.pt: the
    # run's result, hot_warp/train.py RunValidation; docs/experiments/gpu-teachers.md).
    "gpu": {"num_envs": 8192, "num_steps_per_env": 16, "num_mini_batches": 4, "num_learning_epochs": 5,
            "learning_rate": 2e-5, "hidden_dims": [1024, 512, 512], "value_loss_coef": 5.0, "residual_to_reference": True,
            "warm_start": 8, "warm_start_updates": 1500, "freeze_iterations": 20, "cuda_graph_update": True,
            "validation_clips": 12, "validate_every": 50, "env": {**_TRAIN_ENV, **_SMALL_WRIST}},
    # A 2-core CPU in minutes: the same recipe, smaller (its warm start, 16k labelled states, is far too small for
    # Move: docs/experiments/policy-init.md; the residual start is Open-Loop itself), anchored to Open-Loop (weight 1,
    # decay 0.99 per update): without it 55 PPO updates on a critic still learning end below the start. 60 CPU
    # iterations do not learn the lifting Grasp, so 12 training clips of each skill are held out and the run keeps its
    # final policy only if it beats its start on them beyond the noise (hot_warp/train.py validated_checkpoint;
    # docs/experiments/readme-command.md).
    "cpu": {"num_envs": 64, "num_steps_per_env": 16, "num_mini_batches": 2, "num_learning_epochs": 4,
            "learning_rate": 2e-5, "hidden_dims": [256, 128, 128], "value_loss_coef": 5.0, "residual_to_reference": True,
            "warm_start": 16, "warm_start_updates": 250, "freeze_iterations": 5, "anchor_weight": 1.0, "anchor_decay": 0.99,
            "validation_clips": 12, "env": {**_TRAIN_ENV, **_SMALL_WRIST}},
    # Tests: a handful of worlds, two iterations.
    "tiny": {"num_envs": 8, "num_steps_per_env": 4, "num_mini_batches": 1, "num_learning_epochs": 1,
             "learning_rate": 1e-3, "hidden_dims": [64, 64, 64], "value_loss_coef": 5.0,
             "warm_start": 0, "freeze_iterations": 0, "env": _TRAIN_ENV},
}
"""The training presets by name; :func:`make_preset` gives a copy to modify."""


BASELINES = {
    "skillmimic": {"obs_mode": "skillmimic", "reward_off": ()},
    "dexgen": {"obs_mode": "dexgen", "reward_off": ("p", "wp", "wr", "interact", "contact")},
}
"""``hot_warp.train --baseline``: the paper's SkillMimic- and DexGen-style variants of HOT (its appendix table "Comparisons
of Implementation Details"): the observation mode of that name (``EnvConfig.obs_mode``), absolute actions (no
residual-to-reference start, and no warm start or anchor towards Open-Loop), uniform clip sampling (preset
``adaptive_sampling`` False), no data augmentation (``--no-augmentation``) and, for DexGen, the reward of the object
pose and finger DoF terms only (``reward_off``: the terms removed, as ``--reward-off``)."""


def make_preset(name: str, **changes) -> dict:
    """A deep copy of ``PRESETS[name]`` with its ``name`` and ``changes`` (e.g. ``num_envs``)."""
    return dict(copy.deepcopy(PRESETS[name]), name=name, **changes)


def apply_overrides(cfg, changes: dict, where: str = "EnvConfig"):
    """Set the fields of the config dataclass ``cfg`` named in ``changes``, nested dicts for nested configs (the shape
    of :func:`~hot_warp.config.to_dict`); return ``cfg``.

    Raises:
        KeyError: a key that is not a field of the config it is applied to (named with its path).
    """
    fields = {f.name for f in dataclasses.fields(cfg)}
    for key, value in changes.items():
        if key not in fields:
            raise KeyError(f"{where} has no field {key!r}")
        current = getattr(cfg, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            apply_overrides(current, value, f"{where}.{key}")
        else:
            setattr(cfg, key, value)
    return cfg


def env_config(preset: dict, hand: str, obj: str, device: str, seed: int = 0, overrides: dict | None = None,
               finger_residual: float = FINGER_RESIDUAL_SCALE) -> EnvConfig:
    """The env config a preset trains in: EnvConfig's defaults, then the preset's ``env``, then, for a
    ``residual_to_reference`` preset, the residual action map (wrist feedforward, finger residuals of
    ``finger_residual`` rad), then ``overrides`` (the command line's, nested like the preset's ``env``)."""
    cfg = EnvConfig(hand=hand, obj=obj, num_envs=preset["num_envs"], device=device, seed=seed)
    apply_overrides(cfg, preset.get("env", {}))
    if preset.get("residual_to_reference"):
        cfg.action.wrist_feedforward = True
        cfg.action.finger_residual = finger_residual
    return apply_overrides(cfg, overrides or {})


def rsl_rl_config(preset: dict, seed: int, save_interval: int = 50, experiment: str = "hot") -> dict:
    """The rsl-rl OnPolicyRunner configuration dict (the boundary where typed config becomes a dict)."""
    mlp = {"class_name": "MLPModel", "hidden_dims": list(preset["hidden_dims"]), "activation": "relu", "obs_normalization": True}
    dist_cfg = {"class_name": "GaussianDistribution", "init_std": preset.get("action_std", ACTION_STD), "learn_std": False}
    actor = dict(mlp, distribution_cfg=dist_cfg)
    if preset.get("exploration_frames", 0.0) > 0.0:
        # finger noise correlated over ~exploration_frames policy steps (hot_warp.exploration); the wrist's 6 stay
        # white; the actor model redraws the noise of worlds that reset
        dist_cfg.update(class_name="hot_warp.exploration:CorrelatedGaussianDistribution",
                        correlation_frames=float(preset["exploration_frames"]), correlated_from=6)
        actor["class_name"] = "hot_warp.exploration:NoiseResettingMLPModel"
    return {
        "seed": seed,
        "num_steps_per_env": preset["num_steps_per_env"],
        "save_interval": save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["policy", "privileged"]},
        "actor": actor,
        "critic": dict(mlp),
        "algorithm": {
            # hot_warp.ppo.HotPPO: rsl-rl's PPO without a host sync per minibatch ("PPO" with the rsl_rl loop)
            "class_name": "PPO" if preset.get("loop", "hot") == "rsl_rl" else "hot_warp.ppo:HotPPO",
            "num_learning_epochs": preset["num_learning_epochs"],
            "num_mini_batches": preset["num_mini_batches"],
            "clip_param": 0.2,
            "gamma": 0.99,
            "lam": 0.95,
            "value_loss_coef": preset["value_loss_coef"],
            "entropy_coef": 0.0,
            "learning_rate": preset["learning_rate"],
            "max_grad_norm": 1.0,
            "use_clipped_value_loss": True,
            # adaptive: rsl-rl scales the learning rate by 1/1.5 or 1.5 per minibatch to keep the KL near desired_kl
            # (with the fixed std 0.055 a mean shift of ~0.002 per action already costs KL 0.01); it protects a
            # warm-started actor from the first updates of a fresh critic. The paper's preset keeps its fixed 2e-5.
            "schedule": preset.get("schedule", "fixed"),
            "desired_kl": preset.get("desired_kl", 0.01),
        },
        "logger": "tensorboard",
        "experiment_name": experiment,
        "check_for_nan": True,
        # hot_warp.learn: its iteration loop (no host sync per step; "rsl_rl" = OnPolicyRunner.learn), TF32 matrix
        # products on CUDA ("highest" = strict float32) and the fused CUDA Adam
        "loop": preset.get("loop", "hot"),
        "matmul_precision": preset.get("matmul_precision", "high"),
        "fused_adam": preset.get("fused_adam", True),
        # hot_warp.ppo.HotPPO.cuda_graph: the update's minibatch step replayed as one CUDA graph (CUDA, fixed lr)
        "cuda_graph_update": preset.get("cuda_graph_update", False),
        # hot_warp.ppo.HotPPO.cuda_graph_act: policy inference replayed as one CUDA graph per rollout step (CUDA)
        "cuda_graph_act": preset.get("cuda_graph_act", False),
    }


def load_actor(checkpoint: str, env, preset: dict):
    """The actor (rsl-rl ``MLPModel``) of a checkpoint, on the env's device, in eval mode (mean actions)."""
    device = "cuda" if env.device.is_cuda else "cpu"
    t = env.torch
    obs = TensorDict({"policy": t["obs"], "privileged": t["privileged"]}, batch_size=[env.num_envs])
    cfg = rsl_rl_config(preset, 0)["actor"]
    cfg.pop("class_name")
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", env.num_actions, **cfg)
    state = load_checkpoint(checkpoint, map_location=device)
    key = "actor_state_dict" if "actor_state_dict" in state else "student_state_dict"
    if key not in state:
        raise UserError(f"{checkpoint}: no 'actor_state_dict' (not a checkpoint of hot_warp.train or distill)")
    try:
        actor.load_state_dict(state[key])
    except RuntimeError as e:  # another network: the run's config.json does not describe this checkpoint
        raise UserError(f"{checkpoint}: its actor does not fit the run's config.json (preset hidden_dims, the hand's "
                        f"{env.num_actions} actions): {one_line(e)}") from None
    return actor.to(device).eval()


class HotRunner(OnPolicyRunner):
    """rsl-rl's OnPolicyRunner whose checkpoints are atomic and carry the vec env's sampler/curriculum state, loaded
    with ``weights_only=True``, and whose iteration loop is :func:`hot_warp.learn.learn` (unless ``loop`` is rsl_rl)."""

    clock = None
    """A :class:`hot_warp.learn.StageClock` timing the iterations (bench/train_throughput.py), or None."""
    on_iteration = None
    """Called with the iteration's number after each finished iteration of the hot loop (hot_warp.train's periodic
    validation), or None."""

    def _configure_multi_gpu(self) -> None:
        # rsl-rl's path assumes NCCL on cuda:<local_rank>; a process group that hot_warp.train already set up
        # (gloo on CPU, NCCL on CUDA) is used as is
        if not (dist.is_available() and dist.is_initialized()):
            super()._configure_multi_gpu()
            return
        self.gpu_world_size = dist.get_world_size()
        self.gpu_global_rank = dist.get_rank()
        self.gpu_local_rank = int(os.getenv("LOCAL_RANK", "0"))
        self.is_distributed = self.gpu_world_size > 1
        self.cfg["multi_gpu"] = {"global_rank": self.gpu_global_rank, "local_rank": self.gpu_local_rank,
                                 "world_size": self.gpu_world_size} if self.is_distributed else None

    def save(self, path: str, infos: dict | None = None) -> None:
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = {"env_state": self.env.state_dict(), **(infos or {})}
        tmp = path + ".tmp"
        torch.save(saved, tmp)
        os.replace(tmp, path)

    def load(self, path: str, load_cfg=None, strict: bool = True, map_location=None) -> dict:
        # OnPolicyRunner.load with weights_only=True (hot_warp.checkpoint), onto this runner's device: a run saved
        # on CUDA resumes on a CPU-only machine (and the other way round)
        loaded = load_checkpoint(path, map_location or self.device)
        if "actor_state_dict" not in loaded or "iter" not in loaded:
            raise CheckpointError(f"{path}: not a training checkpoint (no actor_state_dict or iter)")
        if "optimizer_state_dict" not in loaded and (load_cfg is None or load_cfg.get("optimizer")):
            # a packed teacher (bench/gpu/teachers.sh, pack_teachers.py) keeps only the networks: Adam starts afresh
            print(f"[hot_warp] {path}: no optimizer state in the checkpoint; the optimizer starts afresh", flush=True)
            load_cfg = dict(load_cfg or dict.fromkeys(("actor", "critic", "iteration", "rnd"), True), optimizer=False)
        if self.alg.load(loaded, load_cfg, strict):
            self.current_learning_iteration = loaded["iter"]
        infos = loaded.get("infos")
        # the checkpoint's iteration is finished: continue with the next one
        self.current_learning_iteration += 1
        if self.cfg.get("fused_adam", True):
            fuse_optimizer(self.alg)  # a checkpoint from an unfused optimizer loads unfused
        if infos and "env_state" in infos:
            self.env.load_state_dict(infos["env_state"])
        return infos

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        if self.cfg.get("loop", "hot") == "rsl_rl":
            super().learn(num_learning_iterations, init_at_random_ep_len)
        else:
            learn_loop(self, num_learning_iterations, clock=self.clock)


def make_runner(vec_env, train_cfg: dict, log_dir: str | None, device: str) -> HotRunner:
    """A :class:`HotRunner` on ``vec_env`` with rsl-rl's ``train_cfg`` (:func:`rsl_rl_config`), logging to ``log_dir``."""
    configure_cuda_math(device, train_cfg.get("matmul_precision", "high"))
    runner = HotRunner(vec_env, train_cfg, log_dir=log_dir, device=device)
    if train_cfg.get("fused_adam", True):
        fuse_optimizer(runner.alg)
    if hasattr(runner.alg, "cuda_graph"):
        runner.alg.cuda_graph = bool(train_cfg.get("cuda_graph_update", False))
        runner.alg.cuda_graph_act = bool(train_cfg.get("cuda_graph_act", False))
    return runner


def zero_output_layer(actor) -> None:
    """Zero the weights and bias of the actor MLP's last linear layer: its mean action is 0 in every state (with
    ``--residual-to-reference``, the Open-Loop controller) and PPO's first gradients reach that layer alone."""
    last = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()


def freeze_for(actor, vec, frozen: int) -> None:
    """Keep the actor fixed for the next ``frozen`` PPO updates (the critic learns the values of its policy)."""
    freeze(actor, True)
    start = vec.rollouts

    def unfreeze(rollouts: int) -> None:
        # hooks run at the boundary before the update of rollout `rollouts`: `frozen` updates stay critic-only
        if rollouts == start + frozen + 1:
            freeze(actor, False)

    vec.iteration_hooks.append(unfreeze)


def warm_start(runner, vec, env, preset: dict, seed: int, run_dir: str | None) -> None:
    """Fit the fresh actor to the Open-Loop controller (hot_warp/warmstart.py), then keep it fixed for the first
    ``freeze_iterations`` PPO updates while the critic learns its values."""
    actor = runner.alg.actor
    summary = warm_start_actor(env, actor, iterations=preset["warm_start"], steps=preset["num_steps_per_env"],
                               minibatch=max(1, env.num_envs * preset["num_steps_per_env"] // preset["num_mini_batches"]), seed=seed,
                               updates=int(preset.get("warm_start_updates", 250)))
    vec.resync()
    frozen = int(preset.get("freeze_iterations", 0))
    summary["freeze_iterations"] = frozen
    print(f"[hot_warp.train] warm start: {summary['samples']} labelled states in {summary['wall_s']:.1f}s, "
          f"action mse {summary['final_mse']:.4f} on the actor's own states; critic-only for {frozen} iterations", flush=True)
    if run_dir:
        with open(os.path.join(run_dir, "warm_start.json"), "w") as f:
            json.dump(summary, f, indent=1)
    if frozen > 0:
        freeze_for(actor, vec, frozen)


def set_wrist_std(actor, std: float) -> None:
    """Set the fixed exploration std of the actor's wrist action components (translation, rotation) to ``std``;
    the finger components keep theirs. The std is part of the actor's state (``distribution.std_param``: rsl-rl's
    scalar parameterisation, every preset's), so checkpoints keep it."""
    with torch.no_grad():
        actor.distribution.std_param[:WRIST_ACTIONS] = std


def start_policy(runner, vec, env, preset: dict, seed: int, run_dir: str | None) -> None:
    """The fresh policy's start by its preset: the wrist's own exploration std (``wrist_action_std``), the zeroed
    output layer of ``actor_init: zero_output`` (the Open-Loop controller with a residual action map), critic-only
    updates, the warm start."""
    if preset.get("wrist_action_std"):
        set_wrist_std(runner.alg.actor, float(preset["wrist_action_std"]))
    if preset.get("actor_init") == "zero_output":
        zero_output_layer(runner.alg.actor)
        frozen = int(preset.get("freeze_iterations", 0))
        if frozen > 0 and preset.get("warm_start", 0) == 0:
            freeze_for(runner.alg.actor, vec, frozen)
        print(f"[hot_warp.train] actor output layer zeroed: the policy starts as the Open-Loop controller; "
              f"critic-only for {frozen} iterations", flush=True)
    if preset.get("warm_start", 0) > 0:
        warm_start(runner, vec, env, preset, seed, run_dir)


def train_iterations(runner, vec, iterations: int, run_dir: str, max_minutes: float | None = None, fresh: bool = False,
                     who: str = "hot_warp.train") -> tuple[int, bool]:
    """Run ``iterations`` iterations of ``runner``, stopping at an iteration boundary after ``max_minutes`` or at SIGTERM.

    An early stop drops the iteration whose rollout hit the deadline and saves the last finished one. A failure before
    the run's first checkpoint removes ``run_dir`` if this process made it (``fresh``). Returns (iterations
    finished, stopped by SIGTERM).
    """
    if max_minutes:
        vec.deadline = time.time() + 60 * max_minutes
        vec.deadline_min_rollouts = vec.rollouts + 2  # at least one finished iteration, even on a cold compile
    start_it = runner.current_learning_iteration
    rollouts0 = vec.rollouts
    stop = stop_on_sigterm(vec, who)
    try:
        runner.learn(iterations)
        done = iterations
    except TimeBudgetReached:
        # raised after a rollout, before its update: that iteration is dropped, the last finished one is saved
        done = vec.rollouts - rollouts0 - 1
        runner.current_learning_iteration = start_it + done - 1
        if runner.logger.writer is not None:  # the process that writes the run (rank 0)
            if done > 0:
                runner.save(os.path.join(run_dir, f"model_{runner.current_learning_iteration}.pt"))
            runner.logger.stop_logging_writer()
        print(f"[{who}] {'SIGTERM' if stop['signalled'] else 'time budget reached'} after {done} iterations", flush=True)
    except BaseException:
        if fresh and not latest_checkpoint(run_dir):
            shutil.rmtree(run_dir, ignore_errors=True)  # failed before its first checkpoint: no half-made run folder
        raise
    finally:
        stop["restore"]()
    return done, stop["signalled"]
