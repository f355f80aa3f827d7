"""Training throughput: one PPO iteration split into stages, beside the physics-only rate of the same scene.

    python bench/train_throughput.py --data data/bottle --worlds 4096,8192,16384 --device cuda
    python bench/train_throughput.py --data data/bottle --worlds 8192 --concurrent 1,2,3,4   # K trainings on one card
    python bench/train_throughput.py --data DIR --worlds 8 --device cpu --iterations 2 --warmup 1 --out /tmp/tt

For each world count it builds the training env of ``hot_warp.train`` (``--preset``, ``--skill``), times the physics
alone (the solver substeps as one CUDA graph, ``physics_only_env_steps_per_s``) and the full env step (one graph,
``env_only_env_steps_per_s``) on that env, then trains ``--iterations`` PPO iterations per variant (``--variants``):

* ``hot``: the project's loop (hot_warp/learn.py: no host sync per step, TF32 matrix products, fused Adam);
* ``rsl_rl``: rsl-rl's ``OnPolicyRunner.learn`` and ``PPO`` with strict float32 and unfused Adam (the loop before
  issue 38; the env side, e.g. the stage-2 randomisation interval, is today's);
* ``hot_bf16``: ``hot`` with rsl-rl's bf16 autocast in the PPO update;
* ``hot_graph``: ``hot`` with the update's minibatch step replayed as a CUDA graph (``update_graphed`` says whether
  the capture held);
* ``hot_graph_act``: ``hot_graph`` with the rollout's policy inference replayed as a CUDA graph too.

``env_steps_per_s`` is worlds x steps per iteration / wall time per iteration, measured without stage marks
(``--warmup`` iterations first, compile and graph capture included there, reported as ``warmup_s``). Then the
same number of iterations with a :class:`hot_warp.learn.StageClock` gives ``stages_ms`` (per iteration): policy
inference, the adapter (action copy, per-step log reductions, observation snapshot), the env's MDP kernels and its
physics (the env step launched as three graphs with events between them: actions, substeps, the rest), the
iteration-end sampling/curriculum update, rollout storage, logging, returns, the PPO update, the observation
normalisation and checkpoints. ``stages_sum_ms`` against ``stages_wall_ms`` (the host clock around the same
iterations) is the check that the stages add up. ``ratio`` = env_steps_per_s / physics_only_env_steps_per_s.
GPU memory: torch's peak allocation and Warp's mempool high-water mark, also per world.

``--concurrent K,..``: K worker processes of the ``hot`` variant on one device; each builds and warms up, waits at a
file barrier until all K are ready, then trains ``--iterations``; ``aggregate_env_steps_per_s`` sums their rates.

Results are appended to ``OUT.json`` (a list of records) and ``OUT.md`` is rewritten from it.
"""

from __future__ import annotations

import argparse
import copy
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
import torch  # noqa: E402
import warp as wp  # noqa: E402

from bench.env_throughput import time_graph  # noqa: E402
from hot_warp.env import TrackingEnv  # noqa: E402
from hot_warp.learn import STAGES, StageClock  # noqa: E402
from hot_warp.policy import PRESETS, env_config, make_preset, make_runner, rsl_rl_config  # noqa: E402
from hot_warp.progress import QuietAction, progress, write as write_line  # noqa: E402
from hot_warp.runs import device_name, load_split, select_skills  # noqa: E402
from hot_warp.vecenv import HotVecEnv  # noqa: E402

VARIANTS = {
    "hot": {"loop": "hot", "matmul_precision": "high", "fused_adam": True},
    "rsl_rl": {"loop": "rsl_rl", "matmul_precision": "highest", "fused_adam": False},
    "hot_bf16": {"loop": "hot", "matmul_precision": "high", "fused_adam": True, "mixed_precision": True},
    "hot_graph": {"loop": "hot", "matmul_precision": "high", "fused_adam": True, "cuda_graph_update": True},
    "hot_graph_act": {"loop": "hot", "matmul_precision": "high", "fused_adam": True, "cuda_graph_update": True,
                      "cuda_graph_act": True},
}
"""Training-loop settings compared (``rsl_rl``: the project's loop before issue 38)."""


def build(data: str, skill: str, worlds: int, device: str, preset_name: str, seed: int = 0):
    """(env, vec, preset): the env of ``hot_warp.train --preset P --skills SKILL --num-envs N`` on ``data``."""
    ds = select_skills(load_split(data, "train"), [skill])
    preset = make_preset(preset_name, num_envs=worlds)
    env = TrackingEnv(env_config(preset, ds.manifest["hand"], ds.manifest["object"], device, seed), ds)
    vec = HotVecEnv(env, preset["num_steps_per_env"], seed=seed)
    return env, vec, preset


def physics_fn(env):
    dt = 1.0 / (env.fps * env.cfg.substeps)

    def physics():
        for sub in range(env.cfg.substeps):
            env.state_0.clear_forces()
            env.apply_pushes(env.state_0)
            last = sub == env.cfg.substeps - 1
            env.solver.step(env.state_0, env.state_1, env.control, env.contacts, dt,
                            observables=env.observables if last else None)
            env.state_0, env.state_1 = env.state_1, env.state_0
            if env.overflow is not None and last:
                env.count_overflow()

    return physics


def instrument(env, vec, runner, clock) -> None:
    """Split the env step into actions / physics / rest (three graphs on CUDA) and mark the iteration-end update and
    the normalisation, so that ``clock`` sees the stages (the work is the same as in one graph)."""

    def actions():
        env.apply_actions(open_loop=False)
        env.draw_pushes()

    def rest():
        env.advance_frame()
        env.fingertip_contacts()
        env.compute_reward()
        env.advance_and_terminate()
        env.reset_worlds(env.done)
        env.compute_observations()

    # the substeps swap state_0/state_1: an even substep count leaves them as captured (TrackingEnv._run's rule)
    parts = [("mdp", actions), ("physics", physics_fn(env)), ("mdp", rest)]
    graphs = []
    if env.device.is_cuda:
        for _, fn in parts:
            fn()
        for _, fn in parts:
            with wp.ScopedCapture(device=env.device) as cap:
                fn()
            graphs.append(cap.graph)

    def run(open_loop: bool) -> None:
        clock.mark("adapter")
        for i, (stage, fn) in enumerate(parts):
            if graphs:
                wp.capture_launch(graphs[i])
            else:
                fn()
            clock.mark(stage)

    env._run = run
    end = vec._end_of_iteration

    def end_of_iteration():
        clock.mark("adapter")
        end()
        clock.mark("sampling")

    vec._end_of_iteration = end_of_iteration
    for model in (runner.alg.actor, runner.alg.critic):
        update = model.update_normalization

        def update_normalization(obs, _update=update, _first=model is runner.alg.actor):
            if _first:
                clock.mark("ppo_update")
            _update(obs)
            if not _first:
                clock.mark("normalisation")

        model.update_normalization = update_normalization


def sync(device: str) -> None:
    if device.startswith("cuda"):
        wp.synchronize_device(device)
        torch.cuda.synchronize()


def profile_iteration(runner, path: str) -> str:
    """torch.profiler over one iteration: the 40 costliest ops by device time (CPU time on CPU) written to ``path``."""
    from torch.profiler import ProfilerActivity, profile  # noqa: PLC0415  (torch.profiler: only --profile)

    cuda = str(runner.device).startswith("cuda")
    acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
    with profile(activities=acts) as prof:
        runner.learn(1)
        sync(str(runner.device))
    table = prof.key_averages().table(sort_by="cuda_time_total" if cuda else "cpu_time_total", row_limit=40)
    with open(path, "w") as f:
        f.write(table)
    return path


def train_variant(env, vec, preset: dict, variant: str, iterations: int, warmup: int, log_dir: str | None,
                  stages: bool, profile: str | None = None) -> dict:
    dev = "cuda" if env.device.is_cuda else "cpu"
    settings = dict(VARIANTS[variant])
    mixed = settings.pop("mixed_precision", False)
    cfg = rsl_rl_config(dict(preset, **settings), 0, save_interval=10**9)
    cfg["algorithm"]["use_mixed_precision"] = mixed
    cfg["logger"] = "tensorboard"
    runner = make_runner(vec, copy.deepcopy(cfg), log_dir, dev)
    steps = preset["num_steps_per_env"] * env.num_envs
    sync(dev)
    t0 = time.perf_counter()
    runner.learn(warmup)
    sync(dev)
    warmup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    runner.learn(iterations)
    sync(dev)
    wall = (time.perf_counter() - t0) / iterations
    rec = {"variant": variant, **VARIANTS[variant], "iterations": iterations, "warmup_iterations": warmup,
           "warmup_s": warmup_s, "iteration_ms": 1e3 * wall, "env_steps_per_s": steps / wall,
           "float32_matmul_precision": torch.get_float32_matmul_precision(), "algorithm": type(runner.alg).__name__,
           "update_graphed": getattr(runner.alg, "_graph", None) is not None}
    if profile:
        rec["profile"] = profile_iteration(runner, profile)
    if stages and settings["loop"] == "hot":
        clock = StageClock(dev)
        instrument(env, vec, runner, clock)
        runner.clock = clock
        runner.learn(1)  # captures the three graphs' first launch outside the timed iterations
        clock.totals, clock.iterations, clock.wall_s = {}, 0, 0.0
        runner.learn(iterations)
        rec["stages_ms"] = clock.per_iteration_ms()
        rec["stages_sum_ms"] = sum(rec["stages_ms"].values())
        rec["stages_wall_ms"] = 1e3 * clock.wall_s / max(clock.iterations, 1)
        rec["stages_env_steps_per_s"] = steps / (clock.wall_s / max(clock.iterations, 1))
        env._run = TrackingEnv._run.__get__(env)
    del runner
    return rec


def gpu_memory(env) -> dict:
    if not env.device.is_cuda:
        return {}
    torch_peak = torch.cuda.max_memory_allocated() / 2**20
    warp_peak = wp.get_mempool_used_mem_high(env.device) / 2**20 if wp.is_mempool_enabled(env.device) else 0.0
    return {"gpu_mem_torch_peak_mb": torch_peak, "gpu_mem_warp_peak_mb": warp_peak,
            "gpu_mem_per_world_mb": (torch_peak + warp_peak) / env.num_envs}


def measure(args, worlds: int) -> dict:
    t0 = time.perf_counter()
    env, vec, preset = build(args.data, args.skill, worlds, args.device, args.preset)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    env.step(torch.zeros_like(env.torch["actions"]))  # compile (and capture) outside every timing
    sync(args.device)
    compile_s = time.perf_counter() - t0
    t_phys = time_graph(physics_fn(env), env.device, args.physics_steps)
    t_env = time_graph(lambda: env._simulate(False), env.device, args.physics_steps)
    vec.resync()
    rec = {"hand": env.cfg.hand, "object": env.cfg.obj, "skill": args.skill, "preset": args.preset, "worlds": worlds,
           "steps_per_iteration": preset["num_steps_per_env"], "device": device_name(env),
           "physics_only_env_steps_per_s": worlds / t_phys, "env_only_env_steps_per_s": worlds / t_env,
           "build_s": build_s, "compile_s": compile_s, "variants": []}
    with tempfile.TemporaryDirectory() as tmp:
        for variant in progress(args.variants, desc=f"train throughput ({worlds} worlds)", unit="variant"):
            prof = f"{args.profile}_{worlds}_{variant}.txt" if args.profile else None
            v = train_variant(env, vec, preset, variant, args.iterations, args.warmup, os.path.join(tmp, variant),
                              stages=not args.no_stages, profile=prof)
            v["ratio"] = v["env_steps_per_s"] / rec["physics_only_env_steps_per_s"]
            rec["variants"].append(v)
            write_line(f"[train_throughput] {worlds} worlds {variant}: {v['env_steps_per_s']:,.0f} env-steps/s "
                       f"(physics only {rec['physics_only_env_steps_per_s']:,.0f}, ratio {v['ratio']:.2f})", file=sys.stdout)
    head = rec["variants"][0]
    rec.update({k: head[k] for k in ("env_steps_per_s", "ratio") if k in head})
    if "stages_ms" in head:
        rec["stages_ms"] = head["stages_ms"]
    rec.update(gpu_memory(env))
    return rec


def worker(args) -> int:
    """One of ``--concurrent K`` processes: build, warm up, wait for the others, train, write the rate."""
    env, vec, preset = build(args.data, args.skill, args.worlds[0], args.device, args.preset, seed=args.worker_index)
    dev = "cuda" if env.device.is_cuda else "cpu"
    cfg = rsl_rl_config(dict(preset, **VARIANTS["hot"]), args.worker_index, save_interval=10**9)
    with tempfile.TemporaryDirectory() as tmp:
        runner = make_runner(vec, cfg, tmp, dev)
        runner.learn(args.warmup)
        sync(dev)
        open(os.path.join(args.barrier, f"ready{args.worker_index}"), "w").close()
        deadline = time.time() + 600
        while len([f for f in os.listdir(args.barrier) if f.startswith("ready")]) < args.concurrent_k and time.time() < deadline:
            time.sleep(0.05)
        t0 = time.perf_counter()
        runner.learn(args.iterations)
        sync(dev)
        wall = time.perf_counter() - t0
    rate = preset["num_steps_per_env"] * env.num_envs * args.iterations / wall
    mem = torch.cuda.max_memory_allocated() / 2**20 if dev == "cuda" else 0.0
    with open(os.path.join(args.barrier, f"rate{args.worker_index}.json"), "w") as f:
        json.dump({"env_steps_per_s": rate, "wall_s": wall, "gpu_mem_torch_peak_mb": mem}, f)
    return 0


def concurrent(args, k: int) -> dict:
    with tempfile.TemporaryDirectory() as barrier:
        base = [sys.executable, os.path.abspath(__file__), "--data", args.data, "--skill", args.skill, "--device", args.device,
                "--preset", args.preset, "--worlds", str(args.worlds[0]), "--iterations", str(args.iterations),
                "--warmup", str(args.warmup), "--barrier", barrier, "--concurrent-k", str(k)]
        procs = [subprocess.Popen(base + ["--worker-index", str(i)]) for i in range(k)]
        codes = [p.wait() for p in procs]
        rates = []
        for i in range(k):
            path = os.path.join(barrier, f"rate{i}.json")
            if os.path.exists(path):
                with open(path) as f:
                    rates.append(json.load(f))
    if any(codes) or len(rates) != k:
        raise SystemExit(f"error: concurrent K={k}: worker exit codes {codes}")
    per = [r["env_steps_per_s"] for r in rates]
    return {"processes": k, "worlds_per_process": args.worlds[0], "env_steps_per_s_per_process": per,
            "aggregate_env_steps_per_s": float(sum(per)), "iterations": args.iterations}


def write_markdown(records: list, path: str) -> None:
    lines = ["# Training throughput", "",
             "`python bench/train_throughput.py` (its docstring says what each column is). env-steps/s include learning; "
             "ratio = env-steps/s / physics-only env-steps/s of the same scene in the same run.", "",
             "| device | hand | skill | worlds | variant | env-steps/s | physics-only | env only | ratio | iteration [ms] | "
             "warm-up [s] | GPU mem / world [MB] | date |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    stage_rows = []
    conc_rows = []
    for r in records:
        if "concurrent" in r:
            for c in r["concurrent"]:
                conc_rows.append(f"| {r['device']} | {r['hand']} | {c['worlds_per_process']} | {c['processes']} | "
                                 f"{c['aggregate_env_steps_per_s']:,.0f} | {', '.join(f'{x:,.0f}' for x in c['env_steps_per_s_per_process'])} | {r['date'][:10]} |")
            continue
        mem = r.get("gpu_mem_per_world_mb")
        for v in r["variants"]:
            lines.append(f"| {r['device']} | {r['hand']} | {r['skill']} | {r['worlds']} | {v['variant']} | {v['env_steps_per_s']:,.0f} | "
                         f"{r['physics_only_env_steps_per_s']:,.0f} | {r['env_only_env_steps_per_s']:,.0f} | {v['ratio']:.2f} | "
                         f"{v['iteration_ms']:.1f} | {v['warmup_s']:.1f} | {'–' if mem is None else f'{mem:.2f}'} | {r['date'][:10]} |")
            if "stages_ms" in v:
                s = v["stages_ms"]
                stage_rows.append(f"| {r['device']} | {r['worlds']} | {v['variant']} | " + " | ".join(f"{s.get(k, 0.0):.1f}" for k in STAGES)
                                  + f" | {v['stages_sum_ms']:.1f} | {v['stages_wall_ms']:.1f} |")
    if stage_rows:
        lines += ["", "Stages of one iteration [ms] (StageClock: CUDA events on the device's stream; CPU: host clock):", "",
                  "| device | worlds | variant | " + " | ".join(STAGES) + " | sum | wall |",
                  "|---|---|---|" + "---|" * (len(STAGES) + 2)] + stage_rows
    if conc_rows:
        lines += ["", "Concurrent trainings on one device (`--concurrent`; each process the `hot` variant):", "",
                  "| device | hand | worlds / process | processes | aggregate env-steps/s | per process | date |",
                  "|---|---|---|---|---|---|---|"] + conc_rows
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="HOP dataset dir (train/ split)")
    p.add_argument("--quiet", action=QuietAction, help="no progress bar (it is drawn only on a terminal)")
    p.add_argument("--skill", default="grasp")
    p.add_argument("--worlds", default="4096,8192,16384", help="comma-separated world counts")
    p.add_argument("--device", default="cuda")
    p.add_argument("--preset", default="gpu", choices=sorted(PRESETS))
    p.add_argument("--variants", default="hot,rsl_rl", help=f"comma-separated, of {', '.join(VARIANTS)}")
    p.add_argument("--iterations", type=int, default=5, help="timed PPO iterations per variant")
    p.add_argument("--warmup", type=int, default=2, help="PPO iterations before timing (compile, capture)")
    p.add_argument("--physics-steps", type=int, default=20, help="steps timed for the physics-only and env-only rates")
    p.add_argument("--no-stages", action="store_true", help="skip the stage-marked iterations")
    p.add_argument("--profile", default=None, help="PREFIX: also write torch.profiler's op table of one iteration to PREFIX_<worlds>_<variant>.txt")
    p.add_argument("--concurrent", default="", help="comma-separated process counts K (uses the first --worlds)")
    p.add_argument("--out", default="bench/results/train_throughput", help="OUT.json / OUT.md")
    p.add_argument("--barrier", help=argparse.SUPPRESS)
    p.add_argument("--worker-index", type=int, default=-1, help=argparse.SUPPRESS)
    p.add_argument("--concurrent-k", type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    args.worlds = [int(w) for w in args.worlds.split(",") if w]
    args.variants = [v for v in args.variants.split(",") if v]
    bad = [v for v in args.variants if v not in VARIANTS]
    if bad:
        raise SystemExit(f"error: --variants: unknown {bad} (known: {', '.join(VARIANTS)})")
    if load_split(args.data, "train") is None:
        raise SystemExit(f"error: --data {args.data}: no train split (expected {args.data}/train/manifest.json)")
    wp.init()
    if args.worker_index >= 0:
        return worker(args)
    date = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    command = "python bench/train_throughput.py " + " ".join(argv if argv is not None else sys.argv[1:])
    records = []
    json_path = args.out + ".json"
    if os.path.exists(json_path):
        with open(json_path) as f:
            records = json.load(f)

    def save(rec):
        records.append(rec)
        os.makedirs(os.path.dirname(os.path.abspath(json_path)), exist_ok=True)
        with open(json_path, "w") as f:
            json.dump(records, f, indent=1)
        write_markdown(records, args.out + ".md")

    if args.concurrent:
        ks = [int(k) for k in args.concurrent.split(",") if k]
        rec = {"hand": None, "worlds": args.worlds[0], "device": None, "date": date, "command": command, "concurrent": []}
        for k in ks:
            c = concurrent(args, k)
            rec["concurrent"].append(c)
            print(f"[train_throughput] K={k}: aggregate {c['aggregate_env_steps_per_s']:,.0f} env-steps/s", flush=True)
        ds = load_split(args.data, "train")
        rec["hand"] = ds.manifest["hand"]
        rec["device"] = torch.cuda.get_device_name() if args.device.startswith("cuda") else "cpu"
        save(rec)
        return 0
    for w in args.worlds:
        rec = measure(args, w)
        rec.update(date=date, command=command)
        save(rec)
        torch.cuda.empty_cache() if args.device.startswith("cuda") else None
    return 0


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    sys.exit(main())
