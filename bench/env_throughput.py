"""Env throughput: env-steps/s vs. worlds, the MDP's share of the step, compile time apart.

Usage:
    python bench/env_throughput.py --data DATA/train --skill grasp --worlds 1024,4096,8192,16384 \\
        --device cuda --json bench/results/env_throughput.json

For each world count: build the env (Grasp clips of the dataset; the hand follows them open-loop, so the
fingers close on the object and contacts are real), time the first step (compile + graph capture) apart, then
time ``--steps`` policy steps of the full CUDA graph (actions ► 2 physics substeps ► contacts ► reward ►
termination/reset ► observations) and of a physics-only graph of the same scene (2 substeps, nothing else).
``mdp_fraction = 1 - t_physics / t_full``. Records are merged into the JSON list (same hand/skill/worlds/device
replaced) and a markdown twin is written beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def time_graph(fn, device, steps: int) -> float:
    import warp as wp  # noqa: PLC0415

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
    fn()
    t = time.perf_counter()
    for _ in range(steps):
        fn()
    wp.synchronize_device(device)
    return (time.perf_counter() - t) / steps


def measure(ds, hand: str, obj: str, worlds: int, device: str, steps: int, skill: str) -> dict:
    import warp as wp  # noqa: PLC0415

    from hot_warp.config import EnvConfig  # noqa: PLC0415
    from hot_warp.env import TrackingEnv  # noqa: PLC0415

    t0 = time.perf_counter()
    env = TrackingEnv(EnvConfig(hand=hand, obj=obj, num_envs=worlds, device=device), ds)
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
    t_phys = time_graph(physics, env.device, steps)
    ncontacts = int(env.contacts.rigid_contact_count.numpy()[0])
    rec = {
        "hand": hand,
        "object": obj,
        "skill": skill,
        "worlds": worlds,
        "env_steps_per_s": worlds / t_full,
        "physics_only_steps_per_s": worlds / t_phys,
        "mdp_fraction": max(0.0, 1.0 - t_phys / t_full),
        "step_ms": 1e3 * t_full,
        "compile_s": compile_s,
        "build_s": build_s,
        "contacts_per_world": ncontacts / worlds,
        "overflow_world_steps": env.counters()["overflow_worlds"],
        "device": device_name(env),
        "date": time.strftime("%Y-%m-%d"),
    }
    if env.device.is_cuda:
        import torch  # noqa: PLC0415

        free, total = torch.cuda.mem_get_info(env.device.ordinal)
        rec["gpu_mem_used_mb"] = (total - free) / 2**20
    return rec


def device_name(env) -> str:
    from hot_warp.train import device_name as dn  # noqa: PLC0415

    return dn(env)


def write(records: list[dict], path: str) -> None:
    from hot_warp.assets.atomic import atomic_write_text  # noqa: PLC0415

    old = []
    if os.path.exists(path):
        with open(path) as f:
            old = json.load(f)
    key = lambda r: (r["hand"], r["skill"], r["worlds"], r["device"])  # noqa: E731
    new_keys = {key(r) for r in records}
    merged = [r for r in old if key(r) not in new_keys] + records
    merged.sort(key=lambda r: (r["device"], r["hand"], r["skill"], r["worlds"]))
    atomic_write_text(path, json.dumps(merged, indent=1) + "\n")
    lines = ["# Env throughput", "", "Command: `python bench/env_throughput.py` (see its docstring). Open-loop tracking of Grasp clips "
             "(contacts real); compile time apart; mdp_fraction = 1 - physics-only time / full step time.", "",
             "| device | hand | skill | worlds | env-steps/s | physics-only steps/s | MDP share | step [ms] | compile [s] | contacts/world | date |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in merged:
        lines.append(f"| {r['device']} | {r['hand']} | {r['skill']} | {r['worlds']} | {r['env_steps_per_s']:,.0f} | "
                     f"{r['physics_only_steps_per_s']:,.0f} | {100 * r['mdp_fraction']:.1f}% | {r['step_ms']:.2f} | {r['compile_s']:.1f} | "
                     f"{r['contacts_per_world']:.1f} | {r['date']} |")
    atomic_write_text(os.path.splitext(path)[0] + ".md", "\n".join(lines) + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="clip dataset dir")
    p.add_argument("--skill", default="grasp", help="skill whose clips drive the hand (default: %(default)s)")
    p.add_argument("--hand", default=None, help="hand (default: the dataset's)")
    p.add_argument("--worlds", default="1024,4096,8192,16384", help="world counts (default: %(default)s)")
    p.add_argument("--device", default="cuda", help="device (default: %(default)s)")
    p.add_argument("--steps", type=int, default=100, help="timed policy steps (default: %(default)s)")
    p.add_argument("--json", default=None, help="merge records into this JSON file (+ .md twin)")
    args = p.parse_args(argv)
    from hot_warp.train import load_split, select_skills  # noqa: PLC0415

    ds = load_split(args.data, "train")
    ds = select_skills(ds, [args.skill])
    hand = args.hand or ds.manifest["hand"]
    records = []
    for n in [int(x) for x in args.worlds.split(",") if x]:
        rec = measure(ds, hand, ds.manifest["object"], n, args.device, args.steps, args.skill)
        records.append(rec)
        print(json.dumps(rec), flush=True)
        if args.json:
            write(records, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
