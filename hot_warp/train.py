"""Train a HOT tracking policy with PPO (rsl-rl) on HOP clips.

Usage:
    python -m hot_warp.train                                   # embedded default: synthesises a small
                                                               # mano/bottle dataset, trains on the CPU in
                                                               # minutes, writes a checkpoint + eval table
    python -m hot_warp.train --hand mano --object bottle --skills grasp --data DIR --num-envs 2048 \\
        --device cuda --preset paper --max-iterations 3000
    python -m hot_warp.train --resume runs/grasp__mano__bottle__0__20261213-101500 --max-iterations 500

Run folders are ``runs/{task}__{hand}__{object}__{seed}__{time}`` with ``config.json``, ``model_<it>.pt``
checkpoints (written atomically; ``--resume`` continues the same curves from the newest), TensorBoard
scalars (every reward term, tracking errors, success, curriculum stage, sampling entropy) and, at the end,
``eval.json`` / ``eval.md`` on the test split.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import shutil
import signal
import sys
import threading
import time

from .checkpoint import CheckpointError, checkpoints, load_checkpoint
from .cli import ArgumentParser, UserError, check_keys, one_line, read_json, run_cli
from .config import EnvConfig, from_dict, to_dict
from .learn import configure_cuda_math, fuse_optimizer
from .learn import learn as learn_loop
from .sampling import CurriculumConfig, SamplingConfig

_WRIST_SCALES = {"wrist_pos_scale": 0.005, "wrist_rot_scale": 0.025}
"""The wrist action scales [m, rad per step at action 1] of the ``gpu`` and ``cpu`` presets, 4× below ActionConfig's
0.02 m / 0.1 rad: each step the fixed exploration noise (std 0.055) jolts the wrist target by noise × scale, and at
the larger scales that alone makes Open-Loop drop the bottle in 110 of 120 Move rollouts (42 without noise; 58 at
these scales; the jolt, not the accumulated drift, does it: docs/design.md); on the CPU A/B of Move (284 iterations from the Open-Loop start) SR stayed 81.5% against 81.2% and E_h fell
from 1.29 to 0.91 cm (docs/status.md, session 11)."""

PRESETS = {
    # The paper's settings (NOTES.md reads the table): 2048 envs x 32 steps = 65,536 samples per update,
    # minibatch 16,384, 6 epochs, lr 2e-5, fixed std exp(-2.9) = 0.055, MLP [1024, 512, 512] ReLU; no warm start.
    "paper": {"num_envs": 2048, "num_steps_per_env": 32, "num_mini_batches": 4, "num_learning_epochs": 6,
              "learning_rate": 2e-5, "hidden_dims": [1024, 512, 512], "value_loss_coef": 5.0,
              "warm_start": 0, "freeze_iterations": 0},
    # One GPU in 10-minute runs: more envs, the policy starting as the Open-Loop controller (residual to the
    # reference with a zeroed output layer, docs/design.md), 20 critic-only iterations, then the paper's learning
    # rate. With --no-residual-to-reference the actor is warm-started from Open-Loop instead (hot_warp/warmstart.py,
    # `warm_start` DAgger rollouts); Adam at 1e-4 or more undoes a warm start within a few updates (docs/design.md).
    "gpu": {"num_envs": 8192, "num_steps_per_env": 16, "num_mini_batches": 4, "num_learning_epochs": 5,
            "learning_rate": 2e-5, "hidden_dims": [1024, 512, 512], "value_loss_coef": 5.0, "residual_to_reference": True,
            "warm_start": 8, "warm_start_updates": 1500, "freeze_iterations": 20, **_WRIST_SCALES},
    # A 2-core CPU in minutes: the same recipe, smaller (its warm start, 16k labelled states, is far too small:
    # 13.9% SR on Move where Open-Loop has 80.2%, docs/status.md session 10; the residual start is Open-Loop itself).
    "cpu": {"num_envs": 64, "num_steps_per_env": 16, "num_mini_batches": 2, "num_learning_epochs": 4,
            "learning_rate": 2e-5, "hidden_dims": [256, 128, 128], "value_loss_coef": 5.0, "residual_to_reference": True,
            "warm_start": 16, "warm_start_updates": 250, "freeze_iterations": 5, **_WRIST_SCALES},
    # Tests: a handful of worlds, two iterations.
    "tiny": {"num_envs": 8, "num_steps_per_env": 4, "num_mini_batches": 1, "num_learning_epochs": 1,
             "learning_rate": 1e-3, "hidden_dims": [64, 64, 64], "value_loss_coef": 5.0,
             "warm_start": 0, "freeze_iterations": 0},
}
SAVE_INTERVAL = 20
"""Iterations between checkpoints unless ``--save-interval`` says otherwise (kept in the run's config.json)."""
EVAL_SEEDS = 2
"""Seeds per test clip in the final evaluation unless ``--eval-seeds`` says otherwise (kept in the run's config.json)."""
ACTION_STD = 0.055
"""Fixed Gaussian action std (paper Table "Action Distribution Variance 0.055" = exp(-2.9), not learned)."""


def rsl_rl_config(preset: dict, seed: int, save_interval: int = 50, experiment: str = "hot") -> dict:
    """The rsl-rl OnPolicyRunner configuration dict (the boundary where typed config becomes a dict)."""
    mlp = {"class_name": "MLPModel", "hidden_dims": list(preset["hidden_dims"]), "activation": "relu", "obs_normalization": True}
    dist = {"class_name": "GaussianDistribution", "init_std": ACTION_STD, "learn_std": False}
    actor = dict(mlp, distribution_cfg=dist)
    if preset.get("exploration_frames", 0.0) > 0.0:
        # finger noise correlated over ~exploration_frames policy steps (hot_warp.exploration); the wrist's 6 stay
        # white; the actor model redraws the noise of worlds that reset
        dist.update(class_name="hot_warp.exploration:CorrelatedGaussianDistribution",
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
    }


def load_actor(checkpoint: str, env, preset: dict):
    """The actor (rsl-rl ``MLPModel``) of a checkpoint, on the env's device, in eval mode (mean actions)."""
    from rsl_rl.models import MLPModel  # noqa: PLC0415
    from tensordict import TensorDict  # noqa: PLC0415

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


def make_runner(vec_env, train_cfg: dict, log_dir: str | None, device: str):
    """An rsl-rl OnPolicyRunner whose checkpoints are atomic and carry the sampler/curriculum state."""
    import torch  # noqa: PLC0415
    from rsl_rl.runners import OnPolicyRunner  # noqa: PLC0415

    class HotRunner(OnPolicyRunner):
        def _configure_multi_gpu(self) -> None:
            # rsl-rl's path assumes NCCL on cuda:<local_rank>; a process group that hot_warp.train already set up
            # (gloo on CPU, NCCL on CUDA) is used as is
            import torch.distributed as dist  # noqa: PLC0415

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
            saved["infos"] = {"env_state": vec_env.state_dict(), **(infos or {})}
            tmp = path + ".tmp"
            torch.save(saved, tmp)
            os.replace(tmp, path)

        def load(self, path: str, load_cfg=None, strict: bool = True, map_location=None) -> dict:
            # OnPolicyRunner.load with weights_only=True (hot_warp.checkpoint), onto this runner's device: a run saved
            # on CUDA resumes on a CPU-only machine (and the other way round)
            loaded = load_checkpoint(path, map_location or self.device)
            if "actor_state_dict" not in loaded or "iter" not in loaded:
                raise CheckpointError(f"{path}: not a training checkpoint (no actor_state_dict or iter)")
            if self.alg.load(loaded, load_cfg, strict):
                self.current_learning_iteration = loaded["iter"]
            infos = loaded.get("infos")
            # the checkpoint's iteration is finished: continue with the next one
            self.current_learning_iteration += 1
            if self.cfg.get("fused_adam", True):
                fuse_optimizer(self.alg)  # a checkpoint from an unfused optimizer loads unfused
            if infos and "env_state" in infos:
                vec_env.load_state_dict(infos["env_state"])
            return infos

        def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
            if self.cfg.get("loop", "hot") == "rsl_rl":
                super().learn(num_learning_iterations, init_at_random_ep_len)
            else:
                learn_loop(self, num_learning_iterations, clock=self.clock)

    configure_cuda_math(device, train_cfg.get("matmul_precision", "high"))
    runner = HotRunner(vec_env, train_cfg, log_dir=log_dir, device=device)
    runner.clock = None
    """A :class:`hot_warp.learn.StageClock` timing the iterations (bench/train_throughput.py), or None."""
    if train_cfg.get("fused_adam", True):
        fuse_optimizer(runner.alg)
    if hasattr(runner.alg, "cuda_graph"):
        runner.alg.cuda_graph = bool(train_cfg.get("cuda_graph_update", False))
    return runner


def init_distributed(device: str | None) -> tuple[int, int, str]:
    """Join the torchrun process group: (rank, world_size, device). NCCL on CUDA (cuda:<local_rank>), gloo on CPU."""
    import torch  # noqa: PLC0415
    import torch.distributed as dist  # noqa: PLC0415

    if "RANK" not in os.environ or "WORLD_SIZE" not in os.environ:
        raise SystemExit("error: --distributed needs torchrun (RANK/WORLD_SIZE not set); e.g. torchrun --nproc-per-node 2 -m hot_warp.train --distributed")
    local = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = (device or ("cuda" if torch.cuda.is_available() else "cpu")).startswith("cuda")
    if cuda:
        torch.cuda.set_device(local)
        os.environ.setdefault("NCCL_NVLS_ENABLE", "0")
    dist.init_process_group(backend="nccl" if cuda else "gloo")
    return dist.get_rank(), dist.get_world_size(), f"cuda:{local}" if cuda else "cpu"


def latest_checkpoint(run_dir: str) -> str | None:
    """The run's newest ``model_<it>.pt`` (None if it has none)."""
    found = checkpoints(run_dir)
    return found[0] if found else None


def resume_checkpoint(runner, run_dir: str, data: str, rank: int = 0) -> str | None:
    """Load the run's newest readable checkpoint into ``runner`` and return its path (None: the run has none).

    A checkpoint that does not load (cut short by a crash, corrupt) is passed over for the one before it; once one
    loads, each passed over is reported in one warning line and moved aside to ``model_<it>.pt.corrupt`` (by rank 0).

    Raises:
        UserError: no checkpoint of the run loads, or one does not fit the dataset ``data``.
    """
    found = checkpoints(run_dir)
    if rank == 0:
        for name in os.listdir(run_dir) if os.path.isdir(run_dir) else ():
            if name.startswith("model_") and name.endswith(".pt.tmp"):  # a save cut short (kill -9)
                os.remove(os.path.join(run_dir, name))
    bad = []
    for path in found:
        try:
            runner.load(path)
        except CheckpointError as e:
            bad.append((path, one_line(e)))
            continue
        except ValueError as e:  # the clip sampler's state does not fit this dataset (hot_warp.sampling)
            raise UserError(f"--data {data} does not match {path}: {e}; resume on the dataset the run trained on") from e
        for b, why in bad:
            moved = ""
            if rank == 0:
                os.replace(b, b + ".corrupt")
                moved = f", moved to {os.path.basename(b)}.corrupt"
            print(f"warning: {why}{moved}; resuming from {os.path.basename(path)}", file=sys.stderr, flush=True)
        return path
    if bad:
        raise UserError(f"{run_dir}: none of its {len(bad)} checkpoints loads; the newest: {bad[0][1]}")
    return None


def read_run_config(run_dir: str, keys=("env", "preset", "data", "skills", "seed")) -> dict:
    """The ``config.json`` of a run folder.

    Raises:
        UserError: naming the folder or the file: no such folder, no config.json, unreadable, or a key missing.
    """
    if not os.path.isdir(run_dir):
        raise UserError(f"{run_dir}: no such run folder")
    path = os.path.join(run_dir, "config.json")
    if not os.path.exists(path):
        raise UserError(f"{run_dir}: not a run folder (no config.json)")
    return check_keys(read_json(path, "run config"), keys, path)


def select_skills(ds, skills: list[str] | None):
    """A ClipDataset restricted to ``skills`` (None = all)."""
    if not skills:
        return ds
    names = ds.manifest["skills"]
    unknown = [s for s in skills if s not in names]
    if unknown:
        raise UserError(f"--skills: {', '.join(unknown)} not in the dataset (its manifest has {', '.join(names)})")
    keep = [i for i in range(len(ds.clip_start)) if names[ds.skill_id[i]] in skills]
    if not keep:
        raise UserError(f"--skills: the dataset has no clips of {', '.join(skills)}")
    return ds.subset(keep)


def default_dataset(hand: str, obj: str, root: str, clips: int, skills: list[str], seed: int) -> str:
    """Synthesise (once) the small embedded HOP dataset the no-argument run trains on."""
    out = os.path.join(root, f"default__{hand}__{obj}__{'-'.join(skills)}__{clips}__{seed}")
    if os.path.exists(os.path.join(out, "train", "manifest.json")):
        return out
    from .hop.__main__ import main as hop_main  # noqa: PLC0415

    print(f"[hot_warp.train] synthesising the embedded default dataset -> {out}", flush=True)
    argv = ["synth", "--hand", hand, "--object", obj, "--skills", ",".join(skills), "--clips", str(clips), "--out", out,
            "--seed", str(seed), "--rest-drops", "32"]
    embedded = os.path.join(os.path.dirname(os.path.abspath(__file__)), "hop", "data", f"grasps_{hand}_{obj}")
    if not os.path.isdir(embedded):  # the source tree keeps hop/ beside hot_warp/
        embedded = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "hop", "data", f"grasps_{hand}_{obj}")
    if os.path.isdir(embedded):
        # grasps shipped with the package (made by bench/grasp_bench.py, see hop/data/README.md): the
        # expensive optimisation is not repeated on a 2-core CPU
        argv += ["--grasps", embedded]
    else:
        argv += ["--grasp-count", "32", "--grasp-steps", "1500"]
    rc = hop_main(argv)
    if rc:
        raise SystemExit(rc)  # hot_warp.hop printed the one-line error
    return out


def train_split(data: str):
    """The train split of the dataset ``data``; a :class:`UserError` if it has none (ValueError: an invalid file)."""
    if not os.path.isdir(data):
        raise UserError(f"--data {data}: no such dataset folder")
    ds = load_split(data, "train")
    if ds is None:
        raise UserError(f"--data {data}: no train split (expected {os.path.join(data, 'train', 'manifest.json')})")
    return ds


def split_dir(data: str, split: str) -> str | None:
    """The folder of ``split`` in the dataset ``data`` (``data/split``; ``data`` itself for a one-split dataset's
    train split), or None."""
    path = os.path.join(data, split)
    if os.path.exists(os.path.join(path, "manifest.json")):
        return path
    if split == "train" and os.path.exists(os.path.join(data, "manifest.json")):
        return data
    return None


def load_split(data: str, split: str):
    """The ``split`` of the dataset ``data`` (a :class:`~hot_warp.hop.clips.ClipDataset`), or None if it has none.

    Raises:
        ValueError: a file of the split is unreadable or invalid (named, with the key).
    """
    from .hop.clips import ClipDataset  # noqa: PLC0415

    path = split_dir(data, split)
    return None if path is None else ClipDataset.load(path)


def dataset_assets(ds, data: str, hand: str | None = None, obj: str | None = None,
                   given: tuple[str, str] = ("--hand", "--object")) -> tuple[str, str]:
    """The (hand, object) the dataset ``ds`` (read from ``data``) holds clips of, by its manifest. A ``hand`` / ``obj``
    given explicitly (by ``given``: the flags, or a run's config.json) must be those, and the hand's finger DoF the clips'.

    Raises:
        UserError: one line naming ``data``'s manifest, the field and what gave the other value.
    """
    from .assets.library import load_hand_spec  # noqa: PLC0415

    where = f"--data {data}: manifest.json"
    m = ds.manifest
    for field, want, by in (("hand", hand, given[0]), ("object", obj, given[1])):
        if want is not None and m[field] != want:
            raise UserError(f"{where} has {field} '{m[field]}', not '{want}' ({by})")
    spec = load_hand_spec(m["hand"])
    names = [d.name for d in spec.finger_dofs]
    if list(m["dof_names"]) != names:
        raise UserError(f"{where} has {len(m['dof_names'])} dof_names, hand '{m['hand']}' has {len(names)} finger DoF "
                        f"({'other names' if len(names) == len(m['dof_names']) else 'another count'}): clips of another hand model")
    return m["hand"], m["object"]


def _reward_weights(pairs: list[str]) -> dict[str, float]:
    """``KEY=VALUE`` pairs (``--reward-weight``) as numeric :class:`RewardConfig` overrides; SystemExit on a bad one."""
    from .config import RewardConfig  # noqa: PLC0415

    numeric = {f.name for f in dataclasses.fields(RewardConfig) if isinstance(getattr(RewardConfig(), f.name), float)}
    out = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in numeric:
            raise SystemExit(f"error: --reward-weight '{pair}' is not KEY=VALUE with KEY one of {', '.join(sorted(numeric))}")
        try:
            value = float(text)
        except ValueError:
            raise SystemExit(f"error: --reward-weight {key}: '{text}' is not a number") from None
        if not value >= 0.0:
            raise SystemExit(f"error: --reward-weight {key} must be >= 0 (got {text})")
        out[key] = value
    return out


def _stop_on_sigterm(vec) -> dict:
    """Turn SIGTERM (``timeout``, a scheduler's pre-emption) into an early stop at the next iteration boundary.

    The handler sets the vec env's deadline to now, so the run ends exactly as when ``--max-minutes`` runs out:
    the last finished iteration is saved as a checkpoint and ``train_summary.json`` is written. Returns
    ``{"signalled": bool, "restore": callable}``; ``restore`` puts the previous handler back.
    """
    state = {"signalled": False, "restore": lambda: None}
    if threading.current_thread() is not threading.main_thread():
        return state  # signal handlers can only be installed from the main thread

    def handler(signum, frame):
        state["signalled"] = True
        vec.deadline = 0.0
        vec.deadline_min_rollouts = 0
        print("[hot_warp.train] SIGTERM: stopping at the next iteration boundary", flush=True)

    previous = signal.signal(signal.SIGTERM, handler)
    state["restore"] = lambda: signal.signal(signal.SIGTERM, previous)
    return state


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="python -m hot_warp.train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hand", default=None, help="hand asset (default: the dataset manifest's; mano for the embedded default)")
    p.add_argument("--object", default=None, help="object asset (default: the dataset manifest's; bottle for the embedded default)")
    p.add_argument("--skills", default="grasp", help="comma-separated skills to train on (default: %(default)s)")
    p.add_argument("--data", default=None, help="HOP dataset dir with train/ and test/ (default: synthesise the embedded default; with --resume: the run's)")
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help="PPO preset (default: cpu on CPU, gpu on CUDA)")
    p.add_argument("--num-envs", type=int, default=None, help="parallel worlds (default: the preset's)")
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda if available)")
    p.add_argument("--max-iterations", type=int, default=None, help="PPO iterations in this run (default: 60 on CPU, 1000 on CUDA)")
    p.add_argument("--max-minutes", type=float, default=None, help="stop (and checkpoint) after this wall time")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    p.add_argument("--resume", default=None, help="run folder to continue from its newest checkpoint")
    p.add_argument("--runs", default="runs", help="where run folders go (default: %(default)s)")
    p.add_argument("--save-interval", type=int, default=None,
                   help=f"iterations between checkpoints (default: {SAVE_INTERVAL}; with --resume the run's)")
    p.add_argument("--default-clips", type=int, default=120, help="clips in the embedded default dataset (default: %(default)s)")
    p.add_argument("--scale-prob", type=float, default=0.2,
                   help="share of worlds with the object scaled by U(0.75, 1.5), drawn once per world (paper: 0.2; default: %(default)s)")
    p.add_argument("--wrist-feedforward", action="store_true",
                   help="add the reference's wrist step to the accumulated wrist target (not in the paper)")
    p.add_argument("--residual-to-reference", action=argparse.BooleanOptionalAction, default=None,
                   help="actions are residuals around the Open-Loop controller: the wrist feedforward above, finger "
                        "targets = the reference's + --finger-residual-scale x action, and the actor's output layer "
                        "starts at zero, so PPO starts from Open-Loop without a warm start (not in the paper; default: "
                        "the preset's: on for gpu and cpu, off for paper and tiny)")
    p.add_argument("--finger-residual-scale", type=float, default=0.5,
                   help="finger residual at action 1 [rad] with --residual-to-reference (default: %(default)s)")
    p.add_argument("--reward-errors", default="hand", choices=("squared", "hand"),
                   help="how the reward measures errors (kernels/reward.py): hand scale (RMS metres, quaternion-component "
                        "MSE) or squared SI units (before session 10); the paper gives the λ, not the units (default: %(default)s)")
    p.add_argument("--reward-contact", default="tips", choices=("tips", "hand"),
                   help="what r_contact compares: per-fingertip labels, or frame-wise hand-object contact "
                        "(kernels/reward.py; default: %(default)s)")
    p.add_argument("--reward-weight", action="append", default=[], metavar="KEY=VALUE",
                   help="override a numeric RewardConfig field, e.g. lam_p=40 (repeatable; hot_warp/config.py lists them)")
    p.add_argument("--wrist-pos-scale", type=float, default=None,
                   help="wrist translation per step at action 1 [m] (ActionConfig.wrist_pos_scale; default: the preset's, else 0.02)")
    p.add_argument("--wrist-rot-scale", type=float, default=None,
                   help="wrist rotation per step at action 1 [rad] (ActionConfig.wrist_rot_scale; default: the preset's, else 0.1)")
    p.add_argument("--wrist-velocity-target", action="store_true",
                   help="the wrist drive damps towards the reference's velocity, not towards rest (ActionConfig.wrist_velocity_target; "
                        "the Open-Loop baseline of the run's evaluation too; not in the paper)")
    p.add_argument("--wrist-around-reference", action="store_true",
                   help="wrist target = the reference's next pose + this step's offset, not accumulated (ActionConfig.wrist_around_reference)")
    p.add_argument("--exploration-frames", type=float, default=0.0,
                   help="finger exploration noise correlated over this many policy steps (AR(1), same marginal std; "
                        "0: white noise, the paper's) (default: %(default)s)")
    p.add_argument("--noslip-iterations", type=int, default=0,
                   help="MuJoCo noslip post-solver iterations (SolverConfig.noslip_iterations; default: %(default)s = off)")
    p.add_argument("--substeps", type=int, default=None,
                   help="physics substeps per 60 fps policy step (EnvConfig.substeps; default 2 = the paper's 120 Hz)")
    p.add_argument("--warm-start", type=int, default=None,
                   help="DAgger rollouts fitting the actor to the Open-Loop controller before PPO, 0 = off (not in the paper; "
                        "default: 0 with the residual start, else the preset's: gpu 8, cpu 16, paper 0)")
    p.add_argument("--warm-start-updates", type=int, default=None,
                   help="Adam steps fitting the actor after each warm-start rollout (default: the preset's: gpu 1500, cpu 250)")
    p.add_argument("--anchor-weight", type=float, default=None,
                   help="weight of the behaviour-cloning pass towards the Open-Loop label after each PPO update, 0 = off "
                        "(hot_warp/anchor.py, not in the paper; default: the preset's)")
    p.add_argument("--anchor-decay", type=float, default=None, help="per-update decay of --anchor-weight (default: the preset's)")
    p.add_argument("--learning-rate", type=float, default=None, help="PPO learning rate (default: the preset's)")
    p.add_argument("--freeze-iterations", type=int, default=None,
                   help="PPO iterations after the warm start that train only the critic (default: the preset's)")
    p.add_argument("--distributed", action="store_true",
                   help="multi-process training under torchrun: one env shard per rank, gradients all-reduced (NCCL/gloo)")
    p.add_argument("--run-name", default=None, help="run folder name (default: {task}__{hand}__{object}__{seed}__{time})")
    p.add_argument("--loop", default=None, choices=("hot", "rsl_rl"),
                   help="iteration loop: hot_warp.learn's (no host sync per step) or rsl-rl's OnPolicyRunner.learn (default: hot)")
    p.add_argument("--no-eval", action="store_true", help="skip the final evaluation")
    p.add_argument("--eval-seeds", type=int, default=None,
                   help=f"seeds per test clip in the final evaluation (default: {EVAL_SEEDS}; with --resume the run's)")
    args = p.parse_args(argv)

    import torch  # noqa: PLC0415
    import warp as wp  # noqa: PLC0415

    from .env import TrackingEnv  # noqa: PLC0415
    from .vecenv import HotVecEnv  # noqa: PLC0415

    rank, world, dist_device = 0, 1, None
    if args.distributed:
        rank, world, dist_device = init_distributed(args.device)
        args.device = dist_device
    if args.resume:
        saved, cfg_path = read_run_config(args.resume), os.path.join(args.resume, "config.json")
        run_dir = args.resume
        env_cfg = from_dict(EnvConfig, saved["env"])
        for flag, given, kept in (("--hand", args.hand, env_cfg.hand), ("--object", args.object, env_cfg.obj)):
            if given is not None and given != kept:
                raise UserError(f"{flag} {given}: {cfg_path} trains on '{kept}'; --resume continues the run as it was made")
        preset = saved["preset"]
        # --data on a resume: the same dataset at another path (a run moved to another machine)
        data = args.data or saved["data"]
        skills = saved["skills"]
        seed = saved["seed"]
        if args.device:
            env_cfg.device = args.device
        train_ds = train_split(data)
        dataset_assets(train_ds, data, env_cfg.hand, env_cfg.obj, given=(cfg_path, cfg_path))
    else:
        device = args.device or ("cuda" if wp.is_cuda_available() else "cpu")
        preset_name = args.preset or ("gpu" if device.startswith("cuda") else "cpu")
        preset = dict(PRESETS[preset_name], name=preset_name)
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
        # flags that override the preset's key of the same name
        for key in ("warm_start", "freeze_iterations", "warm_start_updates", "anchor_weight", "anchor_decay", "learning_rate", "loop"):
            if getattr(args, key) is not None:
                preset[key] = getattr(args, key)
        if args.exploration_frames < 0.0:
            raise SystemExit(f"error: --exploration-frames must be >= 0 (got {args.exploration_frames})")
        if args.exploration_frames > 0.0:
            preset["exploration_frames"] = args.exploration_frames
        skills = [s for s in args.skills.split(",") if s]
        seed = args.seed
        data = args.data or default_dataset(args.hand or "mano", args.object or "bottle", os.path.join(args.runs, "data"),
                                            args.default_clips, skills, seed)
        train_ds = train_split(data)
        hand, obj = dataset_assets(train_ds, data, args.hand, args.object)
        env_cfg = EnvConfig(hand=hand, obj=obj, num_envs=preset["num_envs"], device=device, seed=seed)
        env_cfg.action.wrist_feedforward = args.wrist_feedforward or preset["residual_to_reference"]
        if preset["residual_to_reference"]:
            env_cfg.action.finger_residual = args.finger_residual_scale
        env_cfg.scale_prob = args.scale_prob
        env_cfg.reward.error_form = args.reward_errors
        env_cfg.reward.contact_form = args.reward_contact
        for key, value in _reward_weights(args.reward_weight).items():
            setattr(env_cfg.reward, key, value)
        if args.noslip_iterations < 0:
            raise SystemExit(f"error: --noslip-iterations must be >= 0 (got {args.noslip_iterations})")
        env_cfg.solver.noslip_iterations = args.noslip_iterations
        substeps = args.substeps if args.substeps is not None else preset.get("substeps")
        if substeps is not None:
            if substeps < 1:
                raise SystemExit(f"error: --substeps must be >= 1 (got {substeps})")
            env_cfg.substeps = substeps
        env_cfg.action.wrist_around_reference = args.wrist_around_reference
        env_cfg.action.wrist_velocity_target = args.wrist_velocity_target
        for key in ("wrist_pos_scale", "wrist_rot_scale"):
            v = getattr(args, key)
            if v is None:
                v = preset.get(key)
            if v is not None:
                if not v > 0.0:
                    raise SystemExit(f"error: --{key.replace('_', '-')} must be > 0 (got {v})")
                setattr(env_cfg.action, key, v)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        name = args.run_name or f"{'-'.join(skills)}__{hand}__{obj}__{seed}__{stamp}"
        if world > 1:
            import torch.distributed as dist  # noqa: PLC0415

            box = [name]
            dist.broadcast_object_list(box, src=0)  # every rank uses rank 0's run folder
            name = box[0]
        run_dir = os.path.join(args.runs, name)
    # options a resume keeps (the run's config.json): given again with --resume, they must be the run's
    run_opts = {"save_interval": args.save_interval, "eval_seeds": args.eval_seeds}
    for key, default in (("save_interval", SAVE_INTERVAL), ("eval_seeds", EVAL_SEEDS)):
        if args.resume and key in saved:
            if run_opts[key] is not None and run_opts[key] != saved[key]:
                raise UserError(f"--{key.replace('_', '-')} {run_opts[key]}: {cfg_path} has {key} {saved[key]}; "
                                f"--resume continues the run as it was made")
            run_opts[key] = saved[key]
        elif run_opts[key] is None:
            run_opts[key] = default
        if run_opts[key] < 1:
            raise UserError(f"--{key.replace('_', '-')} must be >= 1 (got {run_opts[key]})")

    if world > 1:
        env_cfg.device = dist_device
        env_cfg.seed = seed + 1000 * rank  # per-rank env shard: its own resets and perturbations
    torch.manual_seed(seed)
    train_ds = select_skills(train_ds, skills)
    t0 = time.time()
    env = TrackingEnv(env_cfg, train_ds)
    vec = HotVecEnv(env, preset["num_steps_per_env"], seed=seed + rank)
    train_cfg = rsl_rl_config(preset, seed, save_interval=run_opts["save_interval"])
    torch_device = (f"cuda:{env.device.ordinal}" if world > 1 else "cuda") if env.device.is_cuda else "cpu"
    anchored = preset.get("anchor_weight", 0.0) > 0.0
    if anchored:
        from .anchor import make_anchored_ppo  # noqa: PLC0415

        train_cfg["algorithm"]["class_name"] = make_anchored_ppo()
    runner = make_runner(vec, copy.deepcopy(train_cfg), run_dir if rank == 0 else None, torch_device)
    if anchored:
        runner.alg.configure(env, preset["anchor_weight"], preset.get("anchor_decay", 0.99), preset.get("anchor_min", 0.0))
    fresh = not args.resume and not os.path.isdir(run_dir)
    if not args.resume and rank == 0:
        # the run folder appears once the data, the env and the runner are built: a bad input leaves nothing behind
        from .assets.atomic import atomic_write_text  # noqa: PLC0415

        atomic_write_text(os.path.join(run_dir, "config.json"), json.dumps(
            {"env": to_dict(env_cfg), "preset": preset, "data": os.path.abspath(data), "skills": skills, "seed": seed,
             "sampling": dataclasses.asdict(SamplingConfig()), "curriculum": dataclasses.asdict(CurriculumConfig()), **run_opts}, indent=1))
    ckpt = resume_checkpoint(runner, run_dir, data, rank)
    if ckpt:
        print(f"[hot_warp.train] resumed {ckpt} at iteration {runner.current_learning_iteration}", flush=True)
    elif args.resume:
        print(f"[hot_warp.train] {run_dir} has no checkpoint yet: training starts at iteration 0", flush=True)
    print(f"[hot_warp.train] {len(train_ds.clip_start)} clips, {env.num_envs} worlds on {env.device}, obs {env.num_obs}, "
          f"actions {env.num_actions}, built in {time.time() - t0:.1f}s -> {run_dir}", flush=True)
    if not ckpt and preset.get("actor_init") == "zero_output":
        zero_output_layer(runner.alg.actor)
        frozen = int(preset.get("freeze_iterations", 0))
        if frozen > 0 and preset.get("warm_start", 0) == 0:
            freeze_for(runner.alg.actor, vec, frozen)
        print(f"[hot_warp.train] actor output layer zeroed: the policy starts as the Open-Loop controller; "
              f"critic-only for {frozen} iterations", flush=True)
    if not ckpt and preset.get("warm_start", 0) > 0:
        warm_start(runner, vec, env, preset, seed + rank, run_dir if rank == 0 else None)

    iters = args.max_iterations or (60 if torch_device == "cpu" else 1000)
    if args.max_minutes:
        vec.deadline = time.time() + 60 * args.max_minutes
        vec.deadline_min_rollouts = vec.rollouts + 2  # at least one finished iteration, even on a cold compile
    from .vecenv import TimeBudgetReached  # noqa: PLC0415

    start_it = runner.current_learning_iteration
    rollouts0 = vec.rollouts
    t_train = time.time()
    test_ds = None if args.no_eval else load_split(data, "test")  # read (and checked) before the training
    if test_ds is not None:
        dataset_assets(test_ds, data, env_cfg.hand, env_cfg.obj, given=("the train split's", "the train split's"))
    stop = _stop_on_sigterm(vec)
    try:
        runner.learn(iters)
        done = iters
    except TimeBudgetReached:
        # raised after a rollout, before its update: that iteration is dropped, the last finished one is saved
        done = vec.rollouts - rollouts0 - 1
        runner.current_learning_iteration = start_it + done - 1
        if runner.logger.writer is not None and done > 0:
            runner.save(os.path.join(run_dir, f"model_{runner.current_learning_iteration}.pt"))
        if runner.logger.writer is not None:
            runner.logger.stop_logging_writer()
        why = "SIGTERM" if stop["signalled"] else "time budget reached"
        print(f"[hot_warp.train] {why} after {done} iterations", flush=True)
    except BaseException:
        if fresh and rank == 0 and not latest_checkpoint(run_dir):
            shutil.rmtree(run_dir, ignore_errors=True)  # failed before its first checkpoint: no half-made run folder
        raise
    finally:
        stop["restore"]()
    wall = time.time() - t_train
    steps = done * preset["num_steps_per_env"] * env.num_envs * world
    ckpt = latest_checkpoint(run_dir)
    summary = {"iterations": runner.current_learning_iteration, "iterations_this_run": done, "wall_s": wall,
               "env_steps_per_s_incl_learning": steps / max(wall, 1e-9), "device": device_name(env), "checkpoint": ckpt}
    summary["ranks"] = world
    if world > 1:
        import torch.distributed as dist  # noqa: PLC0415

        # every rank must hold the same parameters after the all-reduced updates: record each rank's checksum
        local = float(sum(p.detach().double().sum().item() for p in runner.alg.actor.parameters()))
        sums = [None] * world
        dist.all_gather_object(sums, local)
        summary["rank_actor_checksums"] = sums
        # the last collective: leave the group now, so no rank exits with gloo/NCCL threads still running (a rank
        # that exits first can otherwise abort with "terminate called without an active exception")
        dist.destroy_process_group()
    if rank != 0:
        return 0
    with open(os.path.join(run_dir, "train_summary.json"), "a") as f:
        f.write(json.dumps(summary) + "\n")
    print(f"[hot_warp.train] {done} iterations in {wall:.0f}s ({summary['env_steps_per_s_incl_learning']:.0f} env-steps/s incl. learning) -> {ckpt}", flush=True)
    if args.no_eval:
        return 0
    if stop["signalled"]:
        print("[hot_warp.train] stopped by SIGTERM: skipping evaluation (resume with --resume RUN)", flush=True)
        return 0
    if test_ds is None:
        print("[hot_warp.train] no test split: skipping evaluation", flush=True)
        return 0
    from .eval import evaluate_checkpoint, write_report  # noqa: PLC0415

    del runner, vec, env
    report = evaluate_checkpoint(ckpt, select_skills(test_ds, skills), seeds=run_opts["eval_seeds"], device=env_cfg.device, num_envs=min(256, preset["num_envs"] * 4))
    write_report(report, os.path.join(run_dir, "eval.json"))
    return 0


def warm_start(runner, vec, env, preset: dict, seed: int, run_dir: str | None) -> None:
    """Fit the fresh actor to the Open-Loop controller (hot_warp/warmstart.py), then keep it fixed for the first
    ``freeze_iterations`` PPO updates while the critic learns its values."""
    from .warmstart import warm_start_actor  # noqa: PLC0415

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


def freeze_for(actor, vec, frozen: int) -> None:
    """Keep the actor fixed for the next ``frozen`` PPO updates (the critic learns the values of its policy)."""
    from .warmstart import freeze  # noqa: PLC0415

    freeze(actor, True)
    start = vec.rollouts

    def unfreeze(rollouts: int) -> None:
        # hooks run at the boundary before the update of rollout `rollouts`: `frozen` updates stay critic-only
        if rollouts == start + frozen + 1:
            freeze(actor, False)

    vec.iteration_hooks.append(unfreeze)


def zero_output_layer(actor) -> None:
    """Zero the weights and bias of the actor MLP's last linear layer: its mean action is 0 in every state (with
    ``--residual-to-reference``, the Open-Loop controller) and PPO's first gradients reach that layer alone."""
    import torch  # noqa: PLC0415

    last = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()


def device_name(env) -> str:
    if env.device.is_cuda:
        import torch  # noqa: PLC0415

        return torch.cuda.get_device_name(env.device.ordinal)
    import platform  # noqa: PLC0415

    return f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"


if __name__ == "__main__":
    sys.exit(run_cli(main))
