"""The PPO iteration loop of hot_warp's runners and the settings that make it fast on a GPU.

:func:`learn` is rsl-rl's ``OnPolicyRunner.learn`` (same algorithm calls in the same order, same TensorBoard
scalars) with the host synchronisations of every environment step moved to the end of the iteration: rsl-rl's
NaN check and episode bookkeeping read device values back after each step (seven syncs a step), which stalls the
CPU that queues the next step's launches. Here the step's log scalars, the NaN flags and the finished episodes'
returns stay on the device until the iteration ends. :class:`StageClock` marks let ``bench/train_throughput.py``
time each stage of an iteration; the default :class:`NullClock` costs nothing.
"""

from __future__ import annotations

import os
import time

import torch
import warp as wp

from .progress import progress

STAGES = ("policy", "adapter", "mdp", "physics", "sampling", "storage", "logging", "returns", "ppo_update",
          "normalisation", "checkpoint")
"""Stages of one training iteration, as :class:`StageClock` names them (``physics`` and ``mdp`` are marked only by
an instrumented env, ``sampling`` and ``normalisation`` only by instrumented hooks: bench/train_throughput.py)."""


class NullClock:
    """The clock of a normal run: every mark is a no-op."""

    def start(self) -> None:
        pass

    def mark(self, stage: str) -> None:
        pass

    def stop(self) -> None:
        pass


class StageClock:
    """Wall time per stage of one iteration [s]: ``mark(stage)`` attributes the time since the previous mark.

    CUDA: Warp events on the device's stream (Warp's streams are blocking, so they order after torch's work on the
    legacy default stream), read after one synchronisation at :meth:`stop`; CPU: ``time.perf_counter``.
    ``totals`` sums each stage over the iterations timed; ``iterations`` counts them; ``wall_s`` is the host's own
    clock from :meth:`start` to :meth:`stop` (both synchronised), the check that the stages add up.
    """

    def __init__(self, device: str, pool: int = 4096):
        self.cuda = str(device).startswith("cuda")
        self.device = wp.get_device(str(device)) if self.cuda else None
        self._events = [wp.Event(self.device, enable_timing=True) for _ in range(pool)] if self.cuda else []
        self._marks: list = []
        self.totals: dict[str, float] = {}
        self.iterations = 0
        self.wall_s = 0.0
        self._t0 = 0.0

    def _stamp(self):
        if not self.cuda:
            return time.perf_counter()
        e = self._events[len(self._marks)]
        wp.record_event(e)
        return e

    def start(self) -> None:
        if self.cuda:
            wp.synchronize_device(self.device)
            torch.cuda.synchronize()
        self._marks = [(None, self._stamp())]
        self._t0 = time.perf_counter()

    def mark(self, stage: str) -> None:
        if len(self._marks) >= len(self._events) and self.cuda:
            raise RuntimeError(f"StageClock: more than {len(self._events)} marks in one iteration")
        self._marks.append((stage, self._stamp()))

    def stop(self) -> None:
        if self.cuda:
            wp.synchronize_device(self.device)
            torch.cuda.synchronize()
        self.wall_s += time.perf_counter() - self._t0
        for (_, a), (stage, b) in zip(self._marks, self._marks[1:]):
            dt = wp.get_event_elapsed_time(a, b, synchronize=False) * 1e-3 if self.cuda else b - a
            self.totals[stage] = self.totals.get(stage, 0.0) + dt
        self.iterations += 1
        self._marks = []

    def per_iteration_ms(self) -> dict[str, float]:
        n = max(self.iterations, 1)
        return {k: 1e3 * self.totals[k] / n for k in STAGES if k in self.totals} | \
            {k: 1e3 * v / n for k, v in self.totals.items() if k not in STAGES}


def configure_cuda_math(device: str, matmul_precision: str = "high") -> None:
    """Let the policy's float32 matrix products use TF32 tensor cores (``"high"``) or not (``"highest"``).

    The PPO update of the gpu preset (131,072 samples x 5 epochs through two [1024, 512, 512] MLPs) is a few
    TFLOP: in strict float32 it takes longer than the physics of the iteration (bench/train_throughput.py).
    """
    if str(device).startswith("cuda"):
        torch.set_float32_matmul_precision(matmul_precision)


def fuse_optimizer(alg) -> None:
    """Replace the algorithm's Adam by the fused CUDA Adam with the same parameters, hyperparameters and state.

    Called after construction and after a checkpoint's optimizer state was loaded (an unfused one, e.g. a run
    begun before this option, loads unfused); a no-op on CPU or where it is fused already.
    """
    opt = alg.optimizer
    if type(opt) is not torch.optim.Adam or not str(alg.device).startswith("cuda"):
        return
    if all(g.get("fused") for g in opt.param_groups):
        return
    groups = [{k: v for k, v in g.items() if k not in ("fused", "foreach")} for g in opt.param_groups]
    fused = torch.optim.Adam(groups, fused=True)
    for p, st in opt.state.items():
        fused.state[p] = {k: (v.to(device=p.device, dtype=torch.float32) if k == "step" else v) for k, v in st.items()}
    alg.optimizer = fused


class RolloutStats:
    """Device-side accumulation of one iteration's step logs, NaN flags and finished episodes (no host sync)."""

    def __init__(self, num_envs: int, steps: int, device: str):
        self.steps = steps
        self.ret = torch.zeros(num_envs, device=device)
        self.len = torch.zeros(num_envs, device=device)
        self.done_ret = torch.zeros(steps, num_envs, device=device)
        self.done_len = torch.zeros(steps, num_envs, device=device)
        self.done_mask = torch.zeros(steps, num_envs, dtype=torch.bool, device=device)
        self.nan = torch.zeros(3, dtype=torch.int32, device=device)
        self.k = 0
        self._tensor_keys: list[str] | None = None
        self._tensor_sum: torch.Tensor | None = None
        self._host: dict[str, list[float]] = {}

    def add(self, obs, rewards: torch.Tensor, dones: torch.Tensor, log: dict | None) -> None:
        r = rewards.view(-1)
        self.nan[0] += torch.isnan(r).any()
        self.nan[1] += torch.isnan(dones).any() if dones.is_floating_point() else 0
        self.nan[2] += sum(torch.isnan(v).any() for v in obs.values())
        self.ret += r
        self.len += 1.0
        d = dones.view(-1) > 0
        self.done_ret[self.k] = self.ret
        self.done_len[self.k] = self.len
        self.done_mask[self.k] = d
        self.ret.masked_fill_(d, 0.0)
        self.len.masked_fill_(d, 0.0)
        self.k += 1
        if log:
            keys = [k for k, v in log.items() if isinstance(v, torch.Tensor)]
            if self._tensor_keys is None:
                self._tensor_keys = keys
            if keys == self._tensor_keys and keys:
                vals = torch.stack([log[k].reshape(()).float() for k in keys])
                self._tensor_sum = vals if self._tensor_sum is None else self._tensor_sum + vals
            else:  # a step whose log has other tensor keys: keep them apart (rare; costs a sync per key)
                for k in keys:
                    if k not in (self._tensor_keys or ()):
                        self._host.setdefault(k, []).append(float(log[k]))
            for k, v in log.items():
                if not isinstance(v, torch.Tensor):
                    self._host.setdefault(k, []).append(float(v))

    def finish(self) -> tuple[dict[str, float], list[float], list[float]]:
        """(mean log scalar per key, returns and lengths of the episodes that ended): the iteration's one sync.
        Raises ValueError where a step returned NaN, as rsl-rl's ``check_nan`` does."""
        packed = [self.nan.float()]
        if self._tensor_sum is not None:
            packed.append(self._tensor_sum / self.k)
        flat = torch.cat(packed).tolist()
        nan = flat[:3]
        for i, what in enumerate(("rewards", "dones", "observations")):
            if nan[i] > 0:
                raise ValueError(f"The {what} returned by the environment contain NaN values in {int(nan[i])} step(s) of this iteration.")
        means = {}
        if self._tensor_keys is not None and self._tensor_sum is not None:
            means.update(zip(self._tensor_keys, flat[3:]))
        for k, vals in self._host.items():
            means[k] = sum(vals) / len(vals)
        m = self.done_mask[: self.k]
        ended = torch.cat([self.done_ret[: self.k][m], self.done_len[: self.k][m]]).tolist()
        n = len(ended) // 2
        self.nan.zero_()
        self.k = 0
        self._tensor_sum = None
        self._host = {}
        return means, ended[:n], ended[n:]


def learn(runner, num_learning_iterations: int, clock=None) -> None:
    """Run ``num_learning_iterations`` PPO iterations of an rsl-rl ``OnPolicyRunner`` (or subclass).

    The algorithm (``runner.alg``: PPO, hot_warp's anchored PPO or the teacher-student PPO) is driven exactly as
    ``OnPolicyRunner.learn`` drives it; checkpoints go to ``model_<it>.pt`` every ``save_interval`` iterations and
    at the end; then the runner's ``on_iteration`` (if set: a callable of the iteration, e.g. hot_warp.train's
    periodic validation) runs. ``clock`` (a :class:`StageClock`) times the stages; None: no timing.
    """
    clock = clock or NullClock()
    env, alg, logger, cfg = runner.env, runner.alg, runner.logger, runner.cfg
    steps = cfg["num_steps_per_env"]
    obs = env.get_observations().to(runner.device)
    alg.train_mode()
    if runner.is_distributed:
        alg.broadcast_parameters()
    logger.init_logging_writer()
    writer = logger.writer is not None
    stats = RolloutStats(env.num_envs, steps, runner.device)
    start_it = runner.current_learning_iteration
    total_it = start_it + num_learning_iterations
    # below rsl-rl's per-iteration log, which is printed with the bar cleared (only the writing process has a bar)
    bar = progress(total=num_learning_iterations, desc="train", unit="iter", disable=not writer)
    for it in range(start_it, total_it):
        clock.start()
        t0 = time.time()
        with torch.inference_mode():
            for _ in range(steps):
                actions = alg.act(obs)
                clock.mark("policy")
                obs, rewards, dones, extras = env.step(actions.to(env.device))
                clock.mark("adapter")
                obs, rewards, dones = obs.to(runner.device), rewards.to(runner.device), dones.to(runner.device)
                if cfg.get("check_for_nan", True) or writer:
                    stats.add(obs, rewards, dones, extras.get("log") if writer else None)
                clock.mark("logging")
                alg.process_env_step(obs, rewards, dones, extras)
                clock.mark("storage")
            alg.compute_returns(obs)
            clock.mark("returns")
        means, returns, lengths = stats.finish()
        clock.mark("logging")
        collect_time = time.time() - t0
        t1 = time.time()
        loss_dict = alg.update()
        clock.mark("ppo_update")
        learn_time = time.time() - t1
        runner.current_learning_iteration = it
        if writer:
            bar.clear()
            logger.ep_extras = [means] if means else []
            logger.rewbuffer.extend(returns)
            logger.lenbuffer.extend(lengths)
            logger.log(it=it, start_it=start_it, total_it=total_it, collect_time=collect_time, learn_time=learn_time,
                       loss_dict=loss_dict, learning_rate=alg.learning_rate, action_std=alg.get_policy().output_std,
                       rnd_weight=alg.rnd.weight if cfg["algorithm"].get("rnd_cfg") else None)
        bar.update(1)
        clock.mark("logging")
        if writer and it % cfg["save_interval"] == 0:
            runner.save(os.path.join(logger.log_dir, f"model_{it}.pt"))
            clock.mark("checkpoint")
        clock.stop()
        hook = getattr(runner, "on_iteration", None)
        if hook is not None:  # outside the iteration's stages
            hook(it)
    bar.close()
    if writer:
        runner.save(os.path.join(logger.log_dir, f"model_{runner.current_learning_iteration}.pt"))
        logger.stop_logging_writer()
