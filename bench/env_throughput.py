"""Env throughput: env-steps/s vs. worlds, the MDP's share of the step, a per-stage breakdown, compile time apart.

Usage:
    python bench/env_throughput.py --data DATA/train --skill grasp --worlds 1024,4096,8192,16384 \\
        --device cuda --json bench/results/env_throughput.json
    python bench/env_throughput.py --data /tmp/synth_allegro --hand allegro --worlds 8 --steps 3 --device cpu \\
        --json /tmp/et.json

For each world count (ascending): build the env (Grasp clips of the dataset, any hand: mano, allegro, shadow;
the hand follows them open-loop, so the fingers close on the object and contacts are real), time the first step
(compile + graph capture) apart, then time ``--steps`` policy steps of

* the full CUDA graph (actions ► 2 physics substeps ► contacts ► reward ► termination/reset ► observations):
  ``step_ms``, ``env_steps_per_s``;
* the same step as plain launches, no graph: ``step_ms_no_graph``, ``graph_speedup`` (CUDA only; on CPU there
  is no graph and ``step_ms`` already is plain launches);
* each stage of :meth:`hot_warp.env.TrackingEnv._simulate` on its own (:data:`STAGES`), in step order, so the
  state evolves as in the full step: on CUDA one CUDA graph per stage, replayed between CUDA events; on CPU
  plain launches with a device synchronisation after each stage: ``stage_ms``;
* a physics-only graph of the same scene (2 substeps, nothing else): ``physics_only_steps_per_s``;
* the same physics-only graph fed, step by step, the PD targets the tracking step set (recorded beforehand, copied
  into the control by one small kernel per step, from the state the recording started in; no resets):
  ``physics_replay_steps_per_s``, ``mdp_fraction_replay``. MuJoCo-Warp's solver iterates until every world has
  converged, and moving targets need more iterations than fixed ones (docs/experiments/env-throughput.md), so this
  baseline gives the solver the work the tracking step gives it.
* the rsl-rl adapter's observation snapshot (outside the env step; where the feature-major observation is
  transposed into contiguous [N, O]): ``obs_snapshot_ms``.

``mdp_fraction = 1 - t_physics / t_full`` (the issue's definition, fixed targets); ``mdp_fraction_replay = 1 -
t_replay / t_full`` (the same with the recorded targets); ``mdp_fraction_stages = 1 - physics stage /
sum of stages`` (the MDP kernels against the solver in the same run of the step: the physics-only graph replays the
scene under fixed targets, without resets, and its solver work differs). Peak GPU memory is Warp's mempool high-water mark (``gpu_mem_peak_mb``,
monotonic over the process, hence ascending world counts with the previous env freed) and the env's live Warp
allocations (``gpu_mem_warp_mb``); both null on CPU. Records are merged into the JSON list (same
hand/skill/worlds/device replaced) and a markdown twin is written beside it.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import sys
import time

import torch
import warp as wp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.figures import save_png  # noqa: E402
from bench.physics_replay import advance_counter_kernel, replay_targets_kernel  # noqa: E402
from hot_warp.assets.atomic import atomic_write_text  # noqa: E402
from hot_warp.config import EnvConfig  # noqa: E402
from hot_warp.env import TrackingEnv  # noqa: E402
from hot_warp.progress import QuietAction, progress, write as write_line  # noqa: E402
from hot_warp.runs import device_name, load_split, select_skills  # noqa: E402
from hot_warp.vecenv import snapshot_observations  # noqa: E402


STAGES = ("apply_actions", "physics", "advance_frame", "contacts", "reward", "terminate_reset", "observations")
"""Stages of one policy step, in :meth:`TrackingEnv._simulate`'s order (``contacts`` includes the overflow
count of the last substep; ``terminate_reset`` is ``advance_and_terminate`` + ``reset_worlds(done)``)."""


def stage_fns(env) -> list:
    """``(name, fn)`` per :data:`STAGES`: the launches of :meth:`TrackingEnv._simulate` (open-loop actions), split."""

    def physics():
        dt = 1.0 / (env.fps * env.cfg.substeps)
        for sub in range(env.cfg.substeps):
            env.state_0.clear_forces()
            env.apply_pushes(env.state_0)  # the object push (an MDP kernel, µs) rides with the substep
            last = sub == env.cfg.substeps - 1
            env.solver.step(env.state_0, env.state_1, env.control, env.contacts, dt, observables=env.observables if last else None)
            env.state_0, env.state_1 = env.state_1, env.state_0

    def contacts():
        if env.overflow is not None:
            env.count_overflow()
        env.fingertip_contacts()

    def terminate_reset():
        env.advance_and_terminate()
        env.reset_worlds(env.done)

    def actions():
        env.apply_actions(open_loop=True)
        env.draw_pushes()

    fns = {
        "apply_actions": actions,
        "physics": physics,
        "advance_frame": lambda: env.advance_frame(),
        "contacts": contacts,
        "reward": lambda: env.compute_reward(),
        "terminate_reset": terminate_reset,
        "observations": lambda: env.compute_observations(),
    }
    return [(name, fns[name]) for name in STAGES]


def time_stages(stages: list, device, steps: int) -> dict:
    """Mean time per step of each stage [s], the stages run in order ``steps`` times.

    CUDA: each stage captured in its own graph, CUDA events recorded between the graph launches (one sync at
    the end). CPU: wall clock around each stage's plain launches, synchronised after each.
    """
    total = [0.0] * len(stages)
    if device.is_cuda:
        graphs = []
        for _, fn in stages:
            with wp.ScopedCapture(device=device) as cap:
                fn()
            graphs.append(cap.graph)
        for _ in range(3):
            for g in graphs:
                wp.capture_launch(g)
        events = [[wp.Event(device, enable_timing=True) for _ in range(len(graphs) + 1)] for _ in range(steps)]
        for ev in events:
            for e, g in zip(ev, graphs):
                wp.record_event(e)
                wp.capture_launch(g)
            wp.record_event(ev[-1])
        wp.synchronize_device(device)
        for ev in events:
            for i in range(len(graphs)):
                total[i] += 1e-3 * wp.get_event_elapsed_time(ev[i], ev[i + 1], synchronize=False)
    else:
        for _, fn in stages:
            fn()
        wp.synchronize_device(device)
        for _ in range(steps):
            for i, (_, fn) in enumerate(stages):
                t = time.perf_counter()
                fn()
                wp.synchronize_device(device)
                total[i] += time.perf_counter() - t
    return {name: t / steps for (name, _), t in zip(stages, total)}


def time_plain(fn, device, steps: int) -> float:
    """Mean time per call of ``fn`` as plain launches (no graph) [s]."""
    fn()
    wp.synchronize_device(device)
    t = time.perf_counter()
    for _ in range(steps):
        fn()
    wp.synchronize_device(device)
    return (time.perf_counter() - t) / steps


def time_snapshot(env, steps: int) -> float:
    """Mean time [s] of the rsl-rl adapter's observation snapshot (``hot_warp.vecenv.snapshot_observations``: the
    transposing copy of the feature-major observation into contiguous [N, O] buffers, plus the non-finite check),
    outside the env step. Plain torch calls, timed with device synchronisation around the loop."""
    t = env.torch
    td = {"policy": t["obs"].clone(memory_format=torch.contiguous_format),
          "privileged": t["privileged"].clone(memory_format=torch.contiguous_format)}
    return time_plain(lambda: snapshot_observations(td, t), env.device, steps)


def gpu_memory_mb(device) -> tuple:
    """(Warp mempool high-water mark, Warp mempool in use) [MiB] on CUDA, (None, None) elsewhere or without a mempool."""
    if not device.is_cuda or not wp.is_mempool_enabled(device):
        return None, None
    return wp.get_mempool_used_mem_high(device) / 2**20, wp.get_mempool_used_mem_current(device) / 2**20


def time_graph(fn, device, steps: int) -> float:
    if device.is_cuda:
        with wp.ScopedCapture(device=device) as cap:
            fn()
        graph = cap.graph
        for _ in range(3):
            wp.capture_launch(graph)
        wp.synchronize_device(device)
        t = time.perf_counter()
        for _ in range(steps):
            wp.capture_launch(graph)
        wp.synchronize_device(device)
        return (time.perf_counter() - t) / steps
    return time_plain(fn, device, steps)


def time_replay(env, steps: int) -> float:
    """Mean time [s] of a physics-only step fed the PD targets of the tracking step.

    Records the targets of ``steps + 4`` open-loop tracking steps (after the action stage, before physics), restores
    the state the recording started in, then times :func:`time_graph` of (copy the next recorded row into
    ``control.joint_target_q`` ► the substeps), so each timed step replays one recorded step in order. A world that
    reset during the recording gets its new clip's targets without the state reset, a jump the tracking step does not
    have (2.7 of 128 worlds a step on MANO Grasp clips, docs/experiments/env-throughput.md), so this baseline errs
    towards more solver work, i.e. a smaller MDP share.
    """
    count = steps + 4  # time_graph's 3 warm-up launches (CUDA) or 1 warm-up call (CPU), then `steps`
    n = env.control.joint_target_q.shape[0]
    recorded = wp.empty((count, n), dtype=float, device=env.device)
    counter = wp.zeros(1, dtype=int, device=env.device)
    q0, qd0 = wp.clone(env.state_0.joint_q), wp.clone(env.state_0.joint_qd)
    fns = dict(stage_fns(env))
    for k in range(count):
        fns["apply_actions"]()
        wp.copy(recorded, env.control.joint_target_q, dest_offset=k * n, count=n)
        for name in STAGES[1:]:
            fns[name]()
    wp.copy(env.state_0.joint_q, q0)
    wp.copy(env.state_0.joint_qd, qd0)
    dt = 1.0 / (env.fps * env.cfg.substeps)

    def replay():
        wp.launch(replay_targets_kernel, dim=n, inputs=[recorded, counter], outputs=[env.control.joint_target_q], device=env.device)
        wp.launch(advance_counter_kernel, dim=1, inputs=[count, counter], device=env.device)
        for _ in range(env.cfg.substeps):
            env.state_0.clear_forces()
            env.solver.step(env.state_0, env.state_1, env.control, env.contacts, dt)
            env.state_0, env.state_1 = env.state_1, env.state_0

    return time_graph(replay, env.device, steps)


def measure(ds, hand: str, obj: str, worlds: int, device: str, steps: int, skill: str, substeps: int | None = None,
            contact_gap: float | None = None) -> dict:
    t0 = time.perf_counter()
    cfg = EnvConfig(hand=hand, obj=obj, num_envs=worlds, device=device)
    if substeps is not None:
        cfg.substeps = substeps
    if contact_gap is not None:
        cfg.solver.contact_gap = contact_gap
    env = TrackingEnv(cfg, ds)
    build_s = time.perf_counter() - t0
    env.reset()
    wp.synchronize_device(env.device)
    t0 = time.perf_counter()
    env.step(open_loop=True)  # compiles every module (and captures the graph on CUDA)
    wp.synchronize_device(env.device)
    compile_s = time.perf_counter() - t0

    def full():
        env._simulate(True)

    def physics():
        dt = 1.0 / (env.fps * env.cfg.substeps)
        for _ in range(env.cfg.substeps):
            env.state_0.clear_forces()
            env.solver.step(env.state_0, env.state_1, env.control, env.contacts, dt)
            env.state_0, env.state_1 = env.state_1, env.state_0

    t_full = time_graph(full, env.device, steps)
    t_plain = time_plain(full, env.device, steps) if env.device.is_cuda else t_full
    stage_s = time_stages(stage_fns(env), env.device, steps)
    t_phys = time_graph(physics, env.device, steps)
    t_replay = time_replay(env, steps)
    t_snap = time_snapshot(env, steps)
    ncontacts = int(env.contacts.rigid_contact_count.numpy()[0])
    counters = env.counters()
    mem_peak, mem_warp = gpu_memory_mb(env.device)
    rec = {
        "hand": hand,
        "object": obj,
        "skill": skill,
        "worlds": worlds,
        "substeps": env.cfg.substeps,
        "contact_gap": env.cfg.solver.contact_gap,
        "jacobian": env.cfg.solver.jacobian,
        "ls_iterations": env.cfg.solver.ls_iterations,
        "env_steps_per_s": worlds / t_full,
        "physics_only_steps_per_s": worlds / t_phys,
        "mdp_fraction": max(0.0, 1.0 - t_phys / t_full),
        "physics_replay_steps_per_s": worlds / t_replay,
        "mdp_fraction_replay": max(0.0, 1.0 - t_replay / t_full),
        "step_ms": 1e3 * t_full,
        "cuda_graph": bool(env.device.is_cuda),
        "step_ms_no_graph": 1e3 * t_plain,
        "graph_speedup": t_plain / t_full if env.device.is_cuda else None,
        "stage_ms": {k: 1e3 * v for k, v in stage_s.items()},
        "obs_snapshot_ms": 1e3 * t_snap,
        "stage_sum_ms": 1e3 * sum(stage_s.values()),
        "mdp_fraction_stages": mdp_fraction_stages(stage_s),
        "stage_timing": "cuda graph per stage, CUDA events" if env.device.is_cuda else "plain launches, synchronised per stage",
        "steps": steps,
        "compile_s": compile_s,
        "build_s": build_s,
        "contacts_per_world": ncontacts / worlds,
        "overflow_world_steps": counters["overflow_worlds"],
        "overflow_by_kind": counters["overflow_by_kind"],
        "nconmax": int(env.nconmax),
        "gpu_mem_peak_mb": mem_peak,
        "gpu_mem_warp_mb": mem_warp,
        "device": device_name(env),
        "date": time.strftime("%Y-%m-%d"),
    }
    if env.device.is_cuda:
        free, total = torch.cuda.mem_get_info(env.device.ordinal)
        rec["gpu_mem_used_mb"] = (total - free) / 2**20
    return rec


def mdp_fraction_stages(stage_ms: dict) -> float:
    """The MDP kernels' share of the per-stage timing: 1 - physics stage / sum of the stages. Unlike
    ``mdp_fraction`` it compares the solver with itself in the same evolving state (moving targets, resets), not
    with a physics-only graph that replays the scene under fixed targets."""
    total = sum(stage_ms.values())
    return max(0.0, 1.0 - stage_ms["physics"] / total) if total > 0 else float("nan")


def free_env() -> None:
    """Release the last env's buffers (and graphs) so the next world count's memory numbers are its own."""
    gc.collect()
    wp.synchronize()


def write(records: list[dict], path: str) -> None:
    old = []
    if os.path.exists(path):
        with open(path) as f:
            old = json.load(f)
    # the oldest records have neither key: 2 substeps and Newton's 0.1 m contact gap
    key = lambda r: (r["hand"], r["skill"], r["worlds"], r["device"], r.get("substeps", 2), r.get("contact_gap", 0.1))  # noqa: E731
    new_keys = {key(r) for r in records}
    merged = [r for r in old if key(r) not in new_keys] + records
    merged.sort(key=lambda r: (r["device"], r["hand"], r["skill"], r["worlds"], r.get("substeps", 2), -r.get("contact_gap", 0.1)))
    atomic_write_text(path, json.dumps(merged, indent=1) + "\n")
    lines = ["# Env throughput", "", "Command: `python bench/env_throughput.py` (see its docstring). Open-loop tracking of Grasp clips "
             "(contacts real); compile time apart; mdp_fraction = 1 - physics-only time / full step time; MDP share (replay) = the same with the physics-only graph fed the tracking step's recorded PD targets (– in older records); MDP share (stages) = 1 - "
             "physics stage / sum of the per-stage times (the kernels against the solver in the same evolving state); no-graph = the same "
             "step as plain launches (CUDA); peak mem = Warp mempool high-water mark; overflow = world-steps in which MuJoCo-Warp "
             "ran out of a capacity, counted over the full-step and per-stage timings and the replay's recording (about 4 × `steps` + 8 steps per world, "
             "3 × `steps` + 4 in older records: a count near that many world-steps × worlds means every world-step overflowed and the contacts beyond the capacity were "
             "dropped); nconmax = contacts per "
             "world the run had (– = 200, before it was recorded); substeps / gap = physics substeps per step and contact "
             "gap [m] (the oldest records: 2 and Newton's 0.1).", "",
             "| device | hand | skill | worlds | substeps | gap [m] | env-steps/s | physics-only steps/s | MDP share | replay steps/s | MDP share (replay) | MDP share (stages) | step [ms] | no-graph [ms] "
             "| compile [s] | contacts/world | nconmax | overflow | peak mem [MB] | date |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in merged:
        lines.append(f"| {r['device']} | {r['hand']} | {r['skill']} | {r['worlds']} | {r.get('substeps', 2)} | {r.get('contact_gap', 0.1):g} | "
                     f"{r['env_steps_per_s']:,.0f} | "
                     f"{r['physics_only_steps_per_s']:,.0f} | {100 * r['mdp_fraction']:.1f}% | "
                     f"{_fmt(r.get('physics_replay_steps_per_s'), ',.0f')} | "
                     f"{_fmt(100 * r['mdp_fraction_replay'] if 'mdp_fraction_replay' in r else None, '.1f')}{'%' if 'mdp_fraction_replay' in r else ''} | "
                     f"{_fmt(100 * mdp_fraction_stages(r['stage_ms']) if 'stage_ms' in r else None, '.1f')}{'%' if 'stage_ms' in r else ''} | {r['step_ms']:.2f} | "
                     f"{_fmt(r.get('step_ms_no_graph') if r.get('cuda_graph') else None, '.2f')} | {r['compile_s']:.1f} | "
                     f"{r['contacts_per_world']:.1f} | {r.get('nconmax', '–')} | {r.get('overflow_world_steps', '–'):,} | "
                     f"{_fmt(r.get('gpu_mem_peak_mb'), ',.0f')} | {r['date']} |")
    lines += ["", "Per-stage time of one step [ms] (`stage_ms`; CUDA: one graph per stage between CUDA events; CPU: plain "
              "launches, synchronised per stage):", "",
              "| device | hand | worlds | " + " | ".join(STAGES) + " | sum | step | adapter snapshot (outside the step) |",
              "|---|---|---|" + "---|" * (len(STAGES) + 3)]
    for r in merged:
        if "stage_ms" in r:
            lines.append(f"| {r['device']} | {r['hand']} | {r['worlds']} | " + " | ".join(_fmt(r["stage_ms"].get(k), ".3f") for k in STAGES)
                         + f" | {r['stage_sum_ms']:.3f} | {r['step_ms']:.3f} | {_fmt(r.get('obs_snapshot_ms'), '.3f')} |")
    atomic_write_text(os.path.splitext(path)[0] + ".md", "\n".join(lines) + "\n")
    plot(merged, os.path.splitext(path)[0] + ".png")


def plot(records: list[dict], path: str) -> None:
    """env-steps/s vs worlds (log-log), one line per device, hand, substeps and contact gap, physics alone dashed beside
    it (records of one hand at another gap are another scene: joined into one line they would zig-zag)."""
    try:
        import matplotlib  # noqa: PLC0415  (matplotlib: optional, the dev extra)

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: optional, the dev extra)
    except ImportError:  # plotting is optional; the JSON and markdown are the record
        return
    fig, ax = plt.subplots(figsize=(7.6, 5.2))
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["device"], r["hand"], r["skill"], r.get("substeps", 2), r.get("contact_gap", 0.1)), []).append(r)
    for i, ((dev, hand, skill, substeps, gap), rs) in enumerate(sorted(groups.items())):
        rs = sorted(rs, key=lambda r: r["worlds"])
        w = [r["worlds"] for r in rs]
        color = f"C{i % 10}"
        scene = f"{hand} {skill}, gap {gap:g} m" + (f", {substeps} substeps" if substeps != 2 else "")
        ax.plot(w, [r["env_steps_per_s"] for r in rs], "o-", color=color, label=f"{scene}, {dev}")
        ax.plot(w, [r["physics_only_steps_per_s"] for r in rs], "x--", color=color, alpha=0.6, label=f"{scene}, physics only")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("worlds")
    ax.set_ylabel("env-steps/s")
    ax.set_title("Env throughput (bench/env_throughput.py)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 0.1))
    fig.tight_layout()
    save_png(fig, path, dpi=120)
    plt.close(fig)


def _fmt(v, spec: str) -> str:
    """``v`` formatted, or a dash for a missing / non-finite value."""
    return "–" if v is None or not math.isfinite(v) else format(v, spec)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="clip dataset dir")
    p.add_argument("--skill", default="grasp", help="skill whose clips drive the hand (default: %(default)s)")
    p.add_argument("--hand", default=None, help="hand: mano, allegro, shadow; must be the dataset's (default: the dataset's)")
    p.add_argument("--worlds", default="1024,4096,8192,16384", help="world counts (default: %(default)s)")
    p.add_argument("--device", default="cuda", help="device (default: %(default)s)")
    p.add_argument("--steps", type=int, default=100, help="timed policy steps (default: %(default)s)")
    p.add_argument("--substeps", type=int, default=None, help="physics substeps per policy step (default: the env's)")
    p.add_argument("--contact-gap", type=float, default=None, help="SolverConfig.contact_gap [m] (default: the env's)")
    p.add_argument("--json", default=None, help="merge records into this JSON file (+ .md twin)")
    p.add_argument("--quiet", action=QuietAction, help="no progress bar (it is drawn only on a terminal)")
    args = p.parse_args(argv)

    ds = load_split(args.data, "train")
    if ds is None:
        p.error(f"no clip dataset (manifest.json) in {args.data} or {args.data}/train")
    ds = select_skills(ds, [args.skill])
    hand = args.hand or ds.manifest["hand"]
    if hand != ds.manifest["hand"]:
        p.error(f"--hand {hand}: the dataset's clips are of the {ds.manifest['hand']} hand (synthesise clips of {hand} first)")
    records = []
    worlds = sorted(int(x) for x in args.worlds.split(",") if x)  # ascending: the mempool high-water mark only grows
    for n in progress(worlds, desc="env throughput", unit="config"):
        rec = measure(ds, hand, ds.manifest["object"], n, args.device, args.steps, args.skill, args.substeps, args.contact_gap)
        free_env()
        records.append(rec)
        write_line(json.dumps(rec), file=sys.stdout)
        if args.json:
            write(records, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
