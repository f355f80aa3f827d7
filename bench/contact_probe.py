"""Collision shapes, candidate pairs, contacts, constraint rows and solver iterations of each hand's env.

Usage:
    python bench/contact_probe.py --data allegro=DATA_ALLEGRO mano=DATA_MANO shadow=DATA_SHADOW \\
        --worlds 128 --steps 60 --json /tmp/probe.json
    python bench/contact_probe.py --data dense:allegro=DATA_ALLEGRO,jacobian=auto,ls_iterations=20 \\
        allegro=DATA_ALLEGRO --worlds 128 --steps 60       # two arms: SolverConfig fields, or root=ASSET_ROOT

(DATA_*: Grasp clips of that hand, ``python -m hot_warp.hop synth --hand H --object bottle --skills grasp ...`` as in
bench/README.md's env-throughput section.) For each arm, the env of ``bench/env_throughput.py`` (Grasp clips
tracked open-loop) is stepped ``--steps`` policy steps; after every solver substep the probe reads MuJoCo-Warp's data:
the pairs the broadphase passed to the narrowphase (``ncollision``), the contacts per world by kind (hand-object,
hand-ground, hand-hand, object-ground), the active ones among them (with a constraint row, ``efc_address >= 0``;
inside the gap band MuJoCo reports contacts without rows), the most contacts one geom pair made, ``nefc`` (constraint
rows per world), ``solver_niter`` (mean, tail, and the max over worlds: MuJoCo-Warp iterates until every world has
converged) and the per-world overflow flags (``ls_iterations``: the line search stopped at its limit). It also lists
the collision shapes per world (type and, for meshes, vertex count), Newton's shape pairs per world by kind and the
geom pairs MuJoCo-Warp's broadphase tests (``nxn_geom_pair_filtered``, after contype/conaffinity and the
parent-child and explicit exclusions). Then ``--rounds`` interleaved timings of ``--time-steps`` env steps per arm in
this process: the whole step and, inside it, MuJoCo-Warp's collision detection (``collision_driver.collision``),
constraint assembly (``constraint.make_constraint``) and solve (``solver.solve``), timed by wrapping those functions
(synchronised before and after; on CPU Warp launches are synchronous anyway). Counts are what to compare; times are
noisy on a shared CPU, and on CUDA they are plain launches, not the env's CUDA graph.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import os
import sys
import time

import mujoco
import newton
import numpy as np
import warp as wp
from mujoco_warp._src import forward

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hot_warp import env as env_module  # noqa: E402
from hot_warp.config import EnvConfig, SolverConfig  # noqa: E402
from hot_warp.env import TrackingEnv  # noqa: E402
from hot_warp.runs import load_split, select_skills  # noqa: E402

ROLE = {0: "ground", 1: "hand", 2: "object"}


def kind(ra: str, rb: str) -> str:
    """Pair kind from two roles: hand-object, hand-ground, hand-hand, object-ground."""
    order = ("hand", "object", "ground")
    a, b = sorted((ra, rb), key=order.index)
    return f"{a}-{b}"


def shape_table(env) -> tuple[list, dict]:
    """World 0's collision shapes ``[(role, body, type, vertices)]`` and Newton's shape pairs per world by kind."""
    m = env.model
    role = env.shape_role.numpy()
    world = m.shape_world.numpy()
    body = m.shape_body.numpy()
    stype = m.shape_type.numpy()
    flags = m.shape_flags.numpy()
    collide = (flags & int(newton.ShapeFlags.COLLIDE_SHAPES)) != 0
    labels = list(m.body_label)
    shapes = []
    for s in np.where(((world == 0) | (world == -1)) & collide)[0]:
        src = m.shape_source[s]
        verts = int(len(src.vertices)) if src is not None and hasattr(src, "vertices") else 0
        name = labels[body[s]].rsplit("/", 1)[-1] if body[s] >= 0 else "world"
        shapes.append((ROLE[int(role[s])], name, newton.GeoType(int(stype[s])).name, verts))
    pairs = m.shape_contact_pairs.numpy().reshape(-1, 2)
    pw = world[pairs].max(axis=1)
    per = collections.Counter(kind(ROLE[int(role[a])], ROLE[int(role[b])]) for a, b in pairs[pw == 0])
    return shapes, dict(per)


def geom_pairs(env) -> dict:
    """MuJoCo-Warp's broadphase candidate geom pairs (one world's template) by kind."""
    mjw = env.solver.mjw_model
    mj = env.solver.mj_model
    gp = mjw.nxn_geom_pair_filtered.numpy().reshape(-1, 2)
    groles = geom_roles(env)
    c = collections.Counter(kind(groles[a], groles[b]) for a, b in gp)
    return {"total": int(len(gp)), **dict(c), "ngeom": int(mj.ngeom), "nexclude": int(mj.nexclude), "nv": int(mj.nv)}


def geom_roles(env) -> list:
    """Role of each MuJoCo geom of the template: the world body's geoms are ground, the object's body the object."""
    mj = env.solver.mj_model
    roles = []
    for g in range(mj.ngeom):
        b = int(mj.geom_bodyid[g])
        if b == 0:
            roles.append("ground")
            continue
        # the object's body carries the free joint; the hand's root hangs from the world by the wrist's 6 DoF
        jnt = int(mj.body_jntadr[b])
        is_free = mj.body_jntnum[b] > 0 and int(mj.jnt_type[jnt]) == int(mujoco.mjtJoint.mjJNT_FREE)
        roles.append("object" if is_free else "hand")
    return roles


class Recorder:
    """Wraps ``env.solver.step`` to read contacts, rows, iterations and overflow after every substep."""

    def __init__(self, env):
        self.env = env
        self.roles = geom_roles(env)
        self.rows = collections.defaultdict(list)
        self.iters = []
        self.orig = env.solver.step
        env.solver.step = self.step

    def step(self, *a, **k):
        out = self.orig(*a, **k)
        d = self.env.solver.mjw_data
        n = int(d.nacon.numpy()[0])
        nw = int(d.nefc.shape[0])
        geom = d.contact.geom.numpy()[:n]
        wid = d.contact.worldid.numpy()[:n]
        active = d.contact.efc_address.numpy()[:n, 0] >= 0
        kinds = np.array([kind(self.roles[a], self.roles[b]) for a, b in geom]) if n else np.zeros(0, dtype=str)
        for kd in ("hand-object", "hand-ground", "hand-hand", "object-ground"):
            sel = kinds == kd
            self.rows[f"contacts_{kd}"].append(sel.sum() / nw)
            self.rows[f"active_{kd}"].append((sel & active).sum() / nw)
        self.rows["broadphase_pairs"].append(int(d.ncollision.numpy()[0]) / nw)  # pairs sent to the narrowphase
        self.rows["contacts"].append(n / nw)
        self.rows["active"].append(active.sum() / nw)
        if n:
            key = wid.astype(np.int64) * 10**6 + np.minimum(geom[:, 0], geom[:, 1]) * 1000 + np.maximum(geom[:, 0], geom[:, 1])
            _, counts = np.unique(key, return_counts=True)
            self.rows["pairs_touching"].append(len(counts) / nw)
            self.rows["max_contacts_per_pair"].append(int(counts.max()))
        nefc = d.nefc.numpy()
        it = d.solver_niter.numpy()
        self.rows["nefc_mean"].append(float(nefc.mean()))
        self.rows["nefc_max"].append(int(nefc.max()))
        self.rows["iter_mean"].append(float(it.mean()))
        self.rows["iter_max"].append(int(it.max()))
        self.iters.append(it.copy())
        ov = d.overflow.numpy()  # MuJoCo-Warp's per-world OverflowType bits of this substep
        self.rows["overflow_worlds"].append(int((ov != 0).sum()))
        self.rows["ls_overflow_worlds"].append(int(((ov & (1 << 10)) != 0).sum()))
        self.rows["iter_overflow_worlds"].append(int(((ov & (1 << 9)) != 0).sum()))
        return out

    def summary(self) -> dict:
        out = {}
        for k, v in self.rows.items():
            v = np.asarray(v, dtype=float)
            out[k] = float(v.max()) if k in ("max_contacts_per_pair", "nefc_max", "iter_max") else float(v.mean())
        out["iter_max_p50"] = float(np.median(self.rows["iter_max"]))
        it = np.concatenate(self.iters)
        out["iter_p99"] = float(np.percentile(it, 99))
        out["iter_p999"] = float(np.percentile(it, 99.9))
        out["world_substeps"] = int(it.size)
        out["world_substeps_ge20_iter"] = int((it >= 20).sum())
        out["world_substeps_at_iter_cap"] = int((it >= self.env.cfg.solver.iterations).sum())
        for k in ("overflow_worlds", "ls_overflow_worlds", "iter_overflow_worlds"):
            out[k.replace("_worlds", "_world_substeps")] = int(np.sum(self.rows[k]))
            del out[k]
        out["substeps"] = len(self.rows["iter_max"])
        return out


class Timers:
    """Wall-clock totals of MuJoCo-Warp's collision, constraint and solve functions (patched module attributes) and,
    with ``kernels``, of every ``wp.launch`` by kernel name (``wp.launch`` patched)."""

    def __init__(self, kernels: bool = False):
        self.t = collections.Counter()
        self.k = collections.Counter()
        self.on = False
        if kernels:
            launch = wp.launch

            def timed_launch(kernel, *a, **k):
                if not self.on:
                    return launch(kernel, *a, **k)
                wp.synchronize()
                t = time.perf_counter()
                r = launch(kernel, *a, **k)
                wp.synchronize()
                self.k[str(getattr(kernel, "key", kernel)).split("__locals__")[0]] += time.perf_counter() - t
                return r

            wp.launch = timed_launch
        for mod, name, label in ((forward.collision_driver, "collision", "collision"),
                                 (forward.constraint, "make_constraint", "constraint"),
                                 (forward.solver, "solve", "solve")):
            fn = getattr(mod, name)
            setattr(mod, name, self.wrap(fn, label))

    def wrap(self, fn, label):
        def w(*a, **k):
            if not self.on:
                return fn(*a, **k)
            wp.synchronize()  # no-op cost on CPU, where Warp launches are synchronous
            t = time.perf_counter()
            r = fn(*a, **k)
            wp.synchronize()
            self.t[label] += time.perf_counter() - t
            return r
        return w


def value(key: str, text: str):
    """A ``SolverConfig`` field's value from its text: int, float or string (``jacobian=sparse``)."""
    if key not in {f.name for f in dataclasses.fields(SolverConfig)}:
        raise SystemExit(f"error: {key} is not a SolverConfig field")
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def build(hand: str, data: str, worlds: int, root: str | None = None, device: str = "cpu", **solver) -> TrackingEnv:
    """The env of ``hand`` on the Grasp clips in ``data``; ``root``: an asset root holding another version of the
    hand (``ROOT/hands/HAND.usda`` + ``.json``, e.g. a collider variant), read instead of the installed one."""
    ds = select_skills(load_split(data, "train"), ["grasp"])
    cfg = EnvConfig(hand=hand, obj=ds.manifest["object"], num_envs=worlds, device=device)
    for k, v in solver.items():
        setattr(cfg.solver, k, v)
    saved = env_module.hand_usd_path, env_module.load_hand_spec
    if root is not None:
        env_module.hand_usd_path = lambda name, r=None: saved[0](name, root)
        env_module.load_hand_spec = lambda name, r=None: saved[1](name, root)
    try:
        env = TrackingEnv(cfg, ds)
    finally:
        env_module.hand_usd_path, env_module.load_hand_spec = saved
    env.reset()
    return env


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", required=True,
                   help="one env per item: [ARM:]HAND=DIR[,KEY=VALUE...] (Grasp clips of HAND in DIR; KEY a SolverConfig "
                   "field, or root=ASSET_ROOT for another version of the hand asset)")
    p.add_argument("--worlds", type=int, default=16, help="worlds per env (default: %(default)s)")
    p.add_argument("--steps", type=int, default=40, help="policy steps of the counting run (default: %(default)s)")
    p.add_argument("--time-steps", type=int, default=5, help="env steps per timing round (default: %(default)s)")
    p.add_argument("--rounds", type=int, default=4, help="interleaved timing rounds (default: %(default)s)")
    p.add_argument("--kernels", type=int, default=0, help="also time every Warp launch by kernel and report the N slowest "
                   "(default: %(default)s = off; the synchronisation around each launch slows the step)")
    p.add_argument("--device", default="cpu", help="Warp device (default: %(default)s; on CUDA plain launches, synchronised "
                   "around each timed function, no graph)")
    p.add_argument("--json", default=None, help="write the records here")
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    timers = Timers(kernels=args.kernels > 0)
    envs, recs = {}, {}
    for item in args.data:
        name, rest = item.split("=", 1)
        hand = name.split(":")[-1]
        data, *sets = rest.split(",")
        solver = dict(x.split("=", 1) for x in sets)
        root = solver.pop("root", None)
        solver = {k: value(k, v) for k, v in solver.items()}
        env = build(hand, data, args.worlds, root=root, device=args.device, **solver)
        shapes, pairs = shape_table(env)
        rec = {"arm": name, "hand": hand, "solver_settings": solver, "asset_root": root, "worlds": args.worlds,
               "jacobian": env.cfg.solver.jacobian, "nconmax": env.nconmax, "njmax": env.cfg.solver.njmax,
               "iterations": env.cfg.solver.iterations, "ls_iterations": env.cfg.solver.ls_iterations,
               "contact_gap": env.cfg.solver.contact_gap,
               "shapes": dict(collections.Counter(f"{r}:{t}" + (f"({v} verts)" if v else "") for r, _, t, v in shapes)),
               "newton_shape_pairs": pairs, "newton_shape_pairs_total": env.shape_pairs_per_world,
               "mujoco_geom_pairs": geom_pairs(env)}
        env.step(open_loop=True)  # compile
        recorder = Recorder(env)
        for _ in range(args.steps):
            env.step(open_loop=True)
        env.solver.step = recorder.orig
        rec.update(recorder.summary())
        rec["env_overflow"] = env.counters()
        envs[name], recs[name] = env, rec
        print(json.dumps(rec), flush=True)
    wall = collections.defaultdict(list)
    split = collections.defaultdict(collections.Counter)
    per_kernel = collections.defaultdict(collections.Counter)
    for _ in range(args.rounds):
        for name, env in envs.items():
            timers.t.clear()
            timers.k.clear()
            timers.on = True
            t = time.perf_counter()
            for _ in range(args.time_steps):
                env.step(open_loop=True)
            wp.synchronize()
            wall[name].append((time.perf_counter() - t) / args.time_steps)
            timers.on = False
            split[name].update(timers.t)
            per_kernel[name].update(timers.k)
    for name in envs:
        steps = args.rounds * args.time_steps
        best = min(wall[name])
        recs[name]["step_ms_median"] = 1e3 * float(np.median(wall[name]))
        recs[name]["step_ms_min"] = 1e3 * best
        recs[name]["env_steps_per_s_median"] = args.worlds / float(np.median(wall[name]))
        recs[name]["ms_per_step"] = {k: 1e3 * v / steps for k, v in split[name].items()}
        if args.kernels:
            recs[name]["kernel_ms_per_step"] = {k: 1e3 * v / steps for k, v in per_kernel[name].most_common(args.kernels)}
        print(name, f"step {recs[name]['step_ms_median']:.1f} ms (median of {args.rounds}),",
              {k: round(v, 2) for k, v in recs[name]["ms_per_step"].items()}, flush=True)
        if args.kernels:
            slowest = {k: round(v, 2) for k, v in recs[name]["kernel_ms_per_step"].items()}
            print(f"  {name} slowest kernels [ms a step]:", slowest, flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(list(recs.values()), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
