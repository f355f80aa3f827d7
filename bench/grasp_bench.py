"""Grasp synthesis throughput: candidates, those passing the quality gate, valid after the hold test.

Usage:
    python bench/grasp_bench.py --hand mano --object bottle --device cuda --count 4096 \\
        --json bench/results/grasp_synthesis.json

Synthesises ``--count`` candidates (:func:`hot_warp.hop.grasp_synthesis.synthesize_grasps`, ``--steps``
annealing steps), keeps those that pass the gate (``--gate geometry``, the default: the penetration and contact-
distance thresholds of :func:`~hot_warp.hop.grasp_synthesis.quality_thresholds`; ``--gate all``: the force-closure
residual too, the definition of the oldest records), runs the in-simulation hold test
(:func:`hot_warp.hop.grasp_filter.filter_grasps`) on them and reports the counts and wall times.
``valid_grasps_per_s`` = grasps held in simulation / total wall time (synthesis + filter); ``valid_fc`` counts the
valid grasps that also meet the residual threshold, and ``fc_epsilon_positive`` is the share of valid grasps (of the
gate-passing ones with ``--skip-filter``) with a positive Ferrari–Canny ε at the object's friction, the independent
force-closure check, at their stored contacts: the hold test's (which its force-closure gate already requires) for
held grasps, the synthesised ones otherwise (records before the gate: the synthesised ones, at μ = 0.8).
With ``--warmup`` a 2-candidate synthesis and hold test run first and are timed apart (``warmup_s``: Warp's and
torch's first compiles), so ``synthesis_s``/``filter_s`` are steady-state times; without it they include them.
``--rounds R`` repeats synthesis and hold test with seeds ``seed+1 ..``: the record's counts and times stay the first
round's (its hold scene built inside ``filter_s``, ``filter_build_s`` of it), and ``steady_valid_grasps_per_s`` is
the later rounds' valid grasps over their wall time, in which the hold scene is reused
(:func:`hot_warp.hop.grasp_filter.hold_scene`; a fixed ``--filter-batch`` keeps one scene size across rounds, the
gate-passing count varies): the sustained rate of a synthesis loop.
Records are appended to the JSON list and a markdown twin is written beside it (same stem, ``.md``). Write
CPU trial runs somewhere else than ``bench/results`` (e.g. ``--json /tmp/grasp_synthesis.json``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time

import numpy as np
import torch
import warp as wp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import newton  # noqa: E402
from hot_warp.assets.atomic import atomic_write_text  # noqa: E402
from hot_warp.hop.force_closure import grasp_epsilons  # noqa: E402
from hot_warp.hop.grasp_filter import HoldTestConfig, filter_grasps  # noqa: E402
from hot_warp.hop.grasp_synthesis import SynthesisConfig, passes_thresholds, quality_thresholds, synthesize_grasps  # noqa: E402
from hot_warp.hop.grasp_synthesis import gate_thresholds as hop_gate  # noqa: E402
from hot_warp.progress import QuietAction, progress  # noqa: E402


def device_name(device: str) -> str:
    """Human-readable accelerator (or CPU) name of a torch/Warp device string."""
    if device.startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.get_device_name(torch.device(device))

    try:
        return f"{wp.get_device(device).name} ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"
    except (RuntimeError, ValueError):
        return platform.processor() or platform.machine()


def gate_thresholds(gate: str, overrides: list[str]) -> tuple[dict[str, float], tuple[str, ...]]:
    """The hold test's gate (:func:`hot_warp.hop.grasp_synthesis.gate_thresholds`, shared with ``hop grasps`` and
    ``hop filter``)."""
    return hop_gate(gate, overrides)


def run(args) -> dict:
    """One benchmark record."""
    syn_cfg = SynthesisConfig(num_contacts=args.contacts, w_eps=args.w_eps, energy_backend=args.energy_backend)
    hold_cfg = HoldTestConfig(verify=args.verify)

    if args.threads:
        torch.set_num_threads(args.threads)
    graph = False if args.no_cuda_graph else None
    t_warm = None
    if args.warmup:
        t = time.perf_counter()
        few = synthesize_grasps(args.hand, args.object, 2, seed=args.seed + 1, device=args.device, steps=20, config=syn_cfg, cuda_graph=graph)
        if not args.skip_filter:
            filter_grasps(few, device=args.device, seed=args.seed, config=hold_cfg)
        t_warm = time.perf_counter() - t
    gate_t, gate_terms = gate_thresholds(args.gate, args.gate_threshold)

    def one_round(seed: int) -> dict:
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        grasps = synthesize_grasps(args.hand, args.object, args.count, seed=seed, device=args.device, steps=args.steps, batch=args.batch,
                                   progress=args.progress, config=syn_cfg, cuda_graph=graph)
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()
        t_synth = time.perf_counter() - t0
        ok = passes_thresholds(grasps, thresholds=gate_t, terms=gate_terms)
        t1 = time.perf_counter()
        filtered = grasps.subset(ok)
        if not args.skip_filter and len(filtered):
            filtered = filter_grasps(filtered, device=args.device, seed=seed, batch=args.filter_batch, config=hold_cfg)
        t_filter = time.perf_counter() - t1
        ht = filtered.extra.get("hold_test", {})
        return {"grasps": grasps, "ok": ok, "filtered": filtered, "t_synth": t_synth, "t_filter": t_filter,
                "held": int(np.sum(filtered.held)) if not args.skip_filter and len(filtered) else 0,
                "build_s": ht.get("build_s"), "simulate_s": ht.get("simulate_s")}

    rounds = [one_round(args.seed + r) for r in progress(range(args.rounds), desc="grasp bench", unit="round")]
    first = rounds[0]
    grasps, ok, filtered, t_synth, t_filter, held = (first[k] for k in ("grasps", "ok", "filtered", "t_synth", "t_filter", "held"))
    ok_all = passes_thresholds(grasps)
    valid = np.asarray(filtered.held, dtype=bool) if not args.skip_filter else np.ones(len(filtered), dtype=bool)
    eps = grasp_epsilons(filtered.subset(valid), contacts="stored")
    valid_fc = int((valid & (np.asarray(filtered.fc_residual) < quality_thresholds()["fc_residual"])).sum()) if not args.skip_filter else None
    if args.out:
        filtered.save(args.out)
    total = t_synth + t_filter
    later = rounds[1:]
    steady = None
    if later and not args.skip_filter:
        steady = round(sum(r["held"] for r in later) / sum(r["t_synth"] + r["t_filter"] for r in later), 4)
    extra_rounds = {
        "filter_build_s": first["build_s"],
        "filter_simulate_s": first["simulate_s"],
        "filter_batch": args.filter_batch,
        "rounds": args.rounds,
        # rounds after the first (seeds seed+1, ...): the hold scene is reused (a fixed --filter-batch keeps its size)
        "round_valid": [r["held"] for r in rounds],
        "round_wall_s": [round(r["t_synth"] + r["t_filter"], 2) for r in rounds],
        "round_filter_build_s": [r["build_s"] for r in rounds],
        "steady_valid_grasps_per_s": steady,
    }
    return {
        "hand": args.hand,
        "object": args.object,
        "device": device_name(args.device),
        "device_arg": args.device,
        "candidates": int(len(grasps)),
        "gate": args.gate,
        "gate_thresholds": {k: gate_t[k] for k in gate_terms},
        "valid_thresholds": int(ok_all.sum()),
        "gate_passed": int(ok.sum()),
        "valid": held,
        "valid_fc": valid_fc,
        "threshold_pass_rate": float(ok_all.mean()),
        "gate_pass_rate": float(ok.mean()),
        "hold_pass_rate": float(held / max(int(ok.sum()), 1)) if not args.skip_filter else None,
        "fc_epsilon_positive": float((eps > 0).mean()) if eps.size else None,
        "median_max_penetration_cm": float(np.median(grasps.max_penetration) * 100),
        "median_contact_distance_cm": float(np.median(grasps.contact_distance) * 100),
        "synthesis_s": round(t_synth, 2),
        "filter_s": round(t_filter, 2),
        "warmup_s": round(t_warm, 2) if t_warm is not None else None,
        "wall_s": round(total, 2),
        "candidates_per_s": round(len(grasps) / t_synth, 3),
        "valid_grasps_per_s": round(held / total, 4) if not args.skip_filter else None,
        "steps": args.steps,
        "batch": args.batch or args.count,
        "seed": args.seed,
        "thresholds": quality_thresholds(),
        "filter_skipped": bool(args.skip_filter),
        "contacts": args.contacts,
        "w_eps": args.w_eps,
        "verified": bool(args.verify),
        "cuda_graph": bool(grasps.extra.get("cuda_graph", False)),
        "energy_backend": grasps.extra.get("energy_backend"),
        "torch_threads": torch.get_num_threads(),
        "versions": {"torch": torch.__version__, "warp": wp.__version__, "newton": newton.__version__, "python": platform.python_version()},
        **extra_rounds,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def write(record: dict, path: str) -> None:
    """Append ``record`` to the JSON list at ``path`` and rewrite the markdown twin."""
    records = []
    if os.path.exists(path):
        with open(path) as f:
            records = json.load(f)
    records.append(record)
    atomic_write_text(path, json.dumps(records, indent=1) + "\n")
    cols = ("date", "hand", "object", "device", "candidates", "valid_thresholds", "gate", "gate_passed", "valid", "valid_fc", "steps", "synthesis_s", "candidates_per_s", "cuda_graph", "energy_backend", "filter_s", "filter_build_s", "warmup_s", "valid_grasps_per_s", "rounds", "steady_valid_grasps_per_s")
    lines = [
        "# Grasp synthesis benchmark",
        "",
        "`python bench/grasp_bench.py` — candidates synthesised, meeting all three quality thresholds "
        "(`valid_thresholds`), passing the gate that selects the hold test's candidates (`gate`: `geometry` = penetration "
        "and contact distance, `all` = the residual too; empty: the oldest records, which gated on all three), "
        "held in the simulated hold test (`valid`; `valid_fc`: of those, meeting the residual threshold), wall times [s]; "
        "`cuda_graph`: the optimisation step replayed as a CUDA graph (empty: records from before it existed, eager); "
        "`energy_backend`: Warp kernels or torch ops for the object distance and self-penetration (empty: older records, torch); "
        "`filter_build_s`: the part of `filter_s` spent building the hold scene (empty: older records); "
        "`steady_valid_grasps_per_s`: valid grasps / wall time over rounds 2..`rounds`, which reuse the hold scene.",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for r in records:
        lines.append("| " + " | ".join("" if r.get(c) is None else str(r[c]) for c in cols) + " |")
    atomic_write_text(os.path.splitext(path)[0] + ".md", "\n".join(lines) + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--hand", default="mano", help="hand asset")
    p.add_argument("--object", default="bottle", help="object asset")
    p.add_argument("--device", default="cuda", help="torch/Warp device (cpu, cuda, cuda:0)")
    p.add_argument("--count", type=int, default=4096, help="grasp candidates")
    p.add_argument("--steps", type=int, default=3000, help="annealing steps")
    p.add_argument("--batch", type=int, default=None, help="grasps optimised together (default: all)")
    p.add_argument("--filter-batch", type=int, default=None,
                   help="worlds per hold-test scene, padded to exactly this (default: one scene of all gate-passing candidates)")
    p.add_argument("--rounds", type=int, default=1,
                   help="synthesis + hold-test rounds (seeds seed, seed+1, ...); the record is the first round's, plus "
                        "steady_valid_grasps_per_s over the later ones, which reuse the hold scene")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--skip-filter", action="store_true", help="do not run the hold test")
    p.add_argument("--gate", choices=("geometry", "all"), default="geometry",
                   help="quality thresholds a candidate must meet to enter the hold test (geometry: penetration and contact distance)")
    p.add_argument("--gate-threshold", action="append", default=[], metavar="TERM=VALUE",
                   help="tighten or add one gate term (fc_residual, max_penetration [m], contact_distance [m]); repeatable, "
                        "e.g. --gate-threshold contact_distance=0.003 --gate-threshold fc_residual=3 (docs/experiments/grasp-synthesis-rate.md)")
    p.add_argument("--contacts", type=int, default=4, help="contact points per grasp")
    p.add_argument("--w-eps", type=float, default=0.0, help="weight of the Ferrari-Canny energy term (SynthesisConfig.w_eps; 0 = off)")
    p.add_argument("--verify", action="store_true", help="hold test with its verification re-test (valid = verified)")
    p.add_argument("--warmup", action="store_true", help="compile first (2 candidates), timed apart as warmup_s")
    p.add_argument("--out", default=None, help="save the gate-passing (and filtered) grasp set here")
    p.add_argument("--json", default=None, help="append the record to this JSON file (+ .md twin)")
    p.add_argument("--quiet", action=QuietAction, help="no progress bar (it is drawn only on a terminal)")
    p.add_argument("--progress", action="store_true", help="show the grasp optimisation's progress bar")
    p.add_argument("--energy-backend", choices=("auto", "warp", "torch"), default="auto",
                   help="Warp kernels or torch ops for the object distance and self-penetration (SynthesisConfig.energy_backend)")
    p.add_argument("--no-cuda-graph", action="store_true", help="step the optimisation eagerly on CUDA (default: replay a captured CUDA graph)")
    args = p.parse_args(argv)
    try:
        gate_thresholds(args.gate, args.gate_threshold)
    except ValueError as e:
        p.error(str(e))
    if args.rounds < 1:
        p.error(f"--rounds must be >= 1 (got {args.rounds})")
    if args.filter_batch is not None and args.filter_batch < 1:
        p.error(f"--filter-batch must be >= 1 (got {args.filter_batch})")
    rec = run(args)
    print(json.dumps(rec, indent=1), flush=True)
    if args.json:
        write(rec, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
