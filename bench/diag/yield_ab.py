"""A/B of grasp-synthesis options on the yield of verified grasps per candidate (MANO hand, bottle, CPU).

Usage:
    OMP_NUM_THREADS=1 python bench/diag/yield_ab.py run ARM [--count 512] [--seed 0] [--steps 1000] [--contacts 5] \\
        [--jsonl /tmp/yield_ab.jsonl] [--out /tmp/yield_ab_ARM_SEED]
    python bench/diag/yield_ab.py summary /tmp/yield_ab.jsonl

``run`` synthesises ``--count`` candidates with :class:`SynthesisConfig` changed by ARM (``base`` = the defaults,
else ``field=value[,field=value...]``, e.g. ``w_eps=1``), keeps those that pass the quality thresholds, runs the
hold test with its verification (``HoldTestConfig(verify=True)``, 3 draws, unchanged) and prints one JSON line
(appended to ``--jsonl``): candidates, ``thresholds`` (passing), ``held`` (first test), ``verified``, the first failed
phase of the passing grasps (settle / load), how many passing grasps have a Ferrari–Canny ε ≥ 0.1 (mu 0.8;
``eps_ge_0.1``; of the verified: ``verified_eps_ge_0.1``), and the synthesis and hold-test wall times [s]. Same seed and count
give the same initial poses and contacts in every arm.

``summary`` adds the lines up per arm and prints candidates, threshold pass rate, held and verified per candidate
(with Wilson 95% intervals), and for every arm against ``base`` a two-sided Fisher exact p on verified per candidate.

Session 6 (CPU, 1 thread each, 2 shared cores; 512 candidates x 1000 steps per run, 5-8.5 min synthesis + 1-2.5 min
hold test; seeds 0-6 of both arms):

    for s in 0 1 2 3 4 5 6; do for a in base w_eps=5; do
      OMP_NUM_THREADS=1 python bench/diag/yield_ab.py run $a --count 512 --seed $s --jsonl /tmp/yield_ab.jsonl
    done; done; python bench/diag/yield_ab.py summary /tmp/yield_ab.jsonl

base: 3584 candidates, 335 pass (9.3%), 41 held, 33 verified (0.92%, CI 0.66-1.29%); ``w_eps=5``: 382 pass (10.7%),
53 held, 39 verified (1.09%, CI 0.80-1.48%), Fisher p = 0.55 (verified per passing grasp 9.9% vs 10.2%). E_eps doubles
the passing grasps with ε ≥ 0.1 (48/292 -> 97/338, seeds 1-6) but those verify less often than the naturally high-ε
ones (32/97 vs 20/48) and the rest worse (3/241 vs 11/244): no measurable yield gain, so it stays off. One seed of
``w_eps=1`` (2/512 verified) and of a proximal-phalanx clearance term (0/512, 24 pass; since removed) did no better.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections import defaultdict

import numpy as np


def parse_arm(arm: str) -> dict:
    """SynthesisConfig overrides of an arm name (``base`` or ``field=value,...``)."""
    from hot_warp.hop.grasp_synthesis import SynthesisConfig  # noqa: PLC0415

    if arm == "base":
        return {}
    types = {f.name: f.type for f in dataclasses.fields(SynthesisConfig)}
    out = {}
    for item in arm.split(","):
        k, v = item.split("=")
        if k not in types:
            raise SystemExit(f"unknown SynthesisConfig field '{k}'")
        out[k] = {"float": float, "int": int, "bool": lambda x: x.lower() in ("1", "true")}.get(str(types[k]), float)(v)
    return out


def run(args) -> dict:
    import torch  # noqa: PLC0415

    from hot_warp.hop.force_closure import ferrari_canny  # noqa: PLC0415
    from hot_warp.hop.grasp_filter import HoldTestConfig, filter_grasps  # noqa: PLC0415
    from hot_warp.hop.grasp_synthesis import SynthesisConfig, passes_thresholds, synthesize_grasps  # noqa: PLC0415

    torch.set_num_threads(1)
    cfg = dataclasses.replace(SynthesisConfig(num_contacts=args.contacts), **parse_arm(args.arm))
    t0 = time.time()
    grasps = synthesize_grasps("mano", "bottle", args.count, seed=args.seed, device="cpu", steps=args.steps, config=cfg)
    t_syn = time.time() - t0
    ok = grasps.subset(passes_thresholds(grasps))
    if args.out:
        ok.save(args.out + "_synthesised")
    hold_cfg = HoldTestConfig(verify=True)
    rec = {"arm": args.arm, "seed": args.seed, "steps": args.steps, "contacts": args.contacts, "candidates": args.count,
           "thresholds": len(ok), "held": 0, "verified": 0, "settle_fail": 0, "load_fail": 0, "eps_ge_0.1": 0}
    t1 = time.time()
    if len(ok):
        eps = np.array([ferrari_canny(ok.contact_points[i], ok.contact_normals[i]) for i in range(len(ok))])
        out = filter_grasps(ok, device="cpu", seed=args.seed, config=hold_cfg)
        if args.out:
            out.save(args.out)
        ht = out.extra["hold_test"]
        phase = np.array(ht["first_failed_phase"])
        rec.update(held=int(np.sum(ht["held_first_test"])), verified=int(out.held.sum()), settle_fail=int((phase == 0).sum()),
                   load_fail=int((phase > 0).sum()), **{"eps_ge_0.1": int((eps >= 0.1).sum()),
                                                        "verified_eps_ge_0.1": int((eps[out.held] >= 0.1).sum())})
    rec.update(synthesis_s=round(t_syn, 1), filter_s=round(time.time() - t1, 1))
    return rec


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (c - h, c + h)


def summary(path: str) -> None:
    from scipy.stats import fisher_exact  # noqa: PLC0415

    tot = defaultdict(lambda: defaultdict(int))
    seeds = defaultdict(list)
    with open(path) as f:
        for line in f:
            if not line.strip():
                continue
            r = json.loads(line)
            key = f"{r['arm']} (steps {r['steps']}, {r['contacts']} contacts)"
            seeds[key].append(r["seed"])
            for k in ("candidates", "thresholds", "held", "verified", "settle_fail", "load_fail", "eps_ge_0.1", "verified_eps_ge_0.1", "synthesis_s", "filter_s"):
                tot[key][k] += r.get(k, 0)
    base = {k: v for k, v in tot.items() if k.startswith("base ")}
    for key, t in tot.items():
        n = t["candidates"]
        lo, hi = wilson(t["verified"], n)
        line = (f"{key}: seeds {sorted(seeds[key])}; {n} candidates, {t['thresholds']} pass thresholds ({t['thresholds'] / n:.1%}), "
                f"{t['held']} held ({t['held'] / n:.2%}), {t['verified']} verified ({t['verified'] / n:.2%}, 95% CI {lo:.2%}-{hi:.2%}); "
                f"of the passing: {t['settle_fail']} fail settle, {t['load_fail']} fail a load, {t['eps_ge_0.1']} have eps >= 0.1 "
                f"({t['verified_eps_ge_0.1']} of them verified); "
                f"synthesis {t['synthesis_s']:.0f} s, hold test {t['filter_s']:.0f} s")
        ref = next((b for b in base if b.split(" ", 1)[1] == key.split(" ", 1)[1]), None)
        if ref and ref != key:
            b = base[ref]
            _, p = fisher_exact([[t["verified"], n - t["verified"]], [b["verified"], b["candidates"] - b["verified"]]])
            line += f"; vs base: verified {t['verified']}/{n} vs {b['verified']}/{b['candidates']}, Fisher p = {p:.3g}"
        print(line)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="one arm, one seed")
    r.add_argument("arm", help="'base' or SynthesisConfig overrides 'field=value,...'")
    r.add_argument("--count", type=int, default=512, help="candidates")
    r.add_argument("--seed", type=int, default=0, help="seed of the synthesis and the hold test")
    r.add_argument("--steps", type=int, default=1000, help="annealing steps")
    r.add_argument("--contacts", type=int, default=5, help="contacts per grasp")
    r.add_argument("--jsonl", default=None, help="append the record to this file")
    r.add_argument("--out", default=None, help="save the hold-tested passing grasps here (and, as synthesised, at OUT_synthesised)")
    s = sub.add_parser("summary", help="add up the records of a JSONL file per arm")
    s.add_argument("jsonl")
    args = p.parse_args(argv)
    if args.cmd == "summary":
        summary(args.jsonl)
        return 0
    rec = run(args)
    print(json.dumps(rec), flush=True)
    if args.jsonl:
        with open(args.jsonl, "a") as f:
            f.write(json.dumps(rec) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
