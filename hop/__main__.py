"""HOP command line: grasps, rest poses, meta-skill clips, keyframe plans, dataset statistics, USD export.

Usage:
    python -m hot_warp.hop grasps --hand mano --object bottle --count 256 --out DIR [--filter] [--verify] [--contacts 4]
                                  [--device cpu] [--seed 0] [--steps 3000] [--gate geometry] [--gate-threshold TERM=VALUE]
    python -m hot_warp.hop filter GRASPS_DIR --out DIR [--device cpu] [--seed 0] [--verify | --verify-only] [--diagonal-loads]
                                  [--gate geometry] [--gate-threshold TERM=VALUE]
    python -m hot_warp.hop merge GRASPS_DIR [GRASPS_DIR ...] --out DIR [--held-only]
    python -m hot_warp.hop rest-poses --object bottle [--count 64] [--seed 0] [--device cpu] [--out FILE.npz]
    python -m hot_warp.hop synth --hand mano --object bottle --clips 1000 --out DIR [--skills grasp,move,...]
                                 [--compositions grasp-move-place,...] [--grasps DIR] [--test-fraction 0.1] [--seed 0]
    python -m hot_warp.hop keyframes PLAN.json --grasps DIR --out DIR [--hand mano] [--object NAME]
    python -m hot_warp.hop stats DATASET [--json]
    python -m hot_warp.hop export-usd DATASET --clip I --out clip.usda

Bad input ends with a one-line ``error: ...`` on stderr and exit code 2 (``--debug``: with its traceback;
hot_warp/cli.py); a command that fails leaves no output behind.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
import warnings

from hot_warp.cli import ArgumentParser, UserError, output_dir, run_cli

from .compose import default_workers
from .skills import DEFAULT_SKILLS, SKILLS

GATE_CHOICES = ("none", "geometry", "all")
"""``--gate`` choices: :data:`hot_warp.hop.grasp_synthesis.GATES`, spelled out so that the parser does not import torch."""


class CliError(UserError):
    """A user error reported as one line."""


def _one_line_warnings() -> None:
    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(f"warning: {message}\n")

    warnings.showwarning = show


def _quiet_warp() -> None:
    import warp as wp  # noqa: PLC0415

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING


def _load_grasps(path: str):
    from .grasp_set import GraspSet  # noqa: PLC0415

    if not os.path.isdir(path):
        raise CliError(f"{path}: no such grasp set folder")
    return GraspSet.load(path)


def _hold_config(verify: bool, diagonals: bool = False, carry_moves: int = 0, physics_hz: float = 120.0):
    from .grasp_filter import HoldTestConfig  # noqa: PLC0415

    if carry_moves < 0:
        raise CliError(f"--carry-moves {carry_moves}: must be >= 0")
    steps = physics_hz / 120.0
    if physics_hz <= 0 or abs(steps - round(steps)) > 1e-9:
        raise CliError(f"--physics-hz {physics_hz:g}: must be a positive multiple of 120 (the env's 60 Hz control x its substeps)")
    # check_every and the perturbation period keep their durations (0.05 s, 0.1 s) at the finer step
    return HoldTestConfig(verify=verify, diagonals=diagonals, carry_moves=carry_moves, dt=1.0 / physics_hz, check_every=6 * int(round(steps)))


def _gate(grasps, gate: str = "none", overrides=()):
    """The candidates of ``grasps`` that pass the hold test's gate (:func:`~hot_warp.hop.grasp_synthesis.gate_thresholds`;
    ``"none"`` and no overrides: all of them), with the gate recorded in ``extra["gate"]``."""
    from .grasp_synthesis import gate_thresholds, passes_thresholds  # noqa: PLC0415

    try:
        thresholds, terms = gate_thresholds(gate, overrides)
    except ValueError as e:
        raise CliError(str(e)) from None
    if not terms:
        return grasps
    ok = passes_thresholds(grasps, thresholds=thresholds, terms=terms)
    used = {k: thresholds[k] for k in terms}
    print(f"gate {gate} {used}: {int(ok.sum())} of {len(grasps)} candidates go to the hold test, the others are left out",
          file=sys.stderr)
    out = grasps.subset(ok)
    out.extra["gate"] = {"gate": gate, "thresholds": used, "candidates": len(grasps)}
    return out


def _synthesize(hand: str, obj: str, count: int, seed: int, device: str, steps: int, do_filter: bool,
                contacts: int = 4, verify: bool = False, gate: str = "none", gate_overrides=()):
    try:
        from .grasp_synthesis import SynthesisConfig, synthesize_grasps  # noqa: PLC0415
    except ImportError as e:
        raise CliError(f"grasp synthesis is not available ({e})") from None
    if contacts < 2:
        raise CliError(f"--contacts {contacts}: a grasp needs at least 2 contacts")
    if not do_filter and (gate != "none" or gate_overrides):
        raise CliError("--gate / --gate-threshold choose the hold test's candidates: they need the hold test")
    try:  # a bad gate is refused before the synthesis, not after it
        from .grasp_synthesis import gate_thresholds  # noqa: PLC0415

        gate_thresholds(gate, gate_overrides)
    except ValueError as e:
        raise CliError(str(e)) from None
    t0 = time.time()
    cfg = SynthesisConfig(num_contacts=contacts)
    grasps = synthesize_grasps(hand, obj, count, seed=seed, device=device, steps=steps, progress=True, config=cfg)
    print(f"grasps: synthesised {len(grasps)} in {time.time() - t0:.1f} s", file=sys.stderr)
    if do_filter:
        try:
            from .grasp_filter import filter_grasps  # noqa: PLC0415
        except ImportError as e:
            warnings.warn(f"grasp filtering is not available ({e}); keeping unfiltered grasps", stacklevel=2)
            return grasps
        t0 = time.time()
        grasps = _gate(grasps, gate, gate_overrides)
        grasps = filter_grasps(grasps, device=device, seed=seed, config=_hold_config(verify))
        print(f"grasps: hold test done in {time.time() - t0:.1f} s ({int(grasps.held.sum())}/{len(grasps)} held)", file=sys.stderr)
    return grasps


def select_grasps(grasps):
    """Held grasps if any; else those passing the synthesis quality thresholds (with a warning).

    Raises:
        CliError: no grasp is held and none passes the thresholds.
    """
    import numpy as np  # noqa: PLC0415

    if grasps.held.any():
        return grasps.subset(grasps.held), "held"
    try:
        from .grasp_synthesis import passes_thresholds  # noqa: PLC0415

        ok = passes_thresholds(grasps)
    except ImportError:
        ok = np.ones(len(grasps), dtype=bool)
    if not ok.any():
        raise CliError(f"none of the {len(grasps)} grasps is held or passes the quality thresholds")
    warnings.warn(f"no grasp passed the hold test; using the {int(ok.sum())} of {len(grasps)} that pass the quality thresholds", stacklevel=2)
    return grasps.subset(ok), "quality"


def _split_list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _skill_config(pairs: list[str]):
    """A :class:`SkillConfig` with ``KEY=VALUE`` overrides (numbers, or comma-separated for tuple fields)."""
    from .skills import SkillConfig, check_grasp_timing, check_throw_config  # noqa: PLC0415

    fields = {f.name for f in dataclasses.fields(SkillConfig)}
    base = SkillConfig()
    over = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in fields:
            raise CliError(f"--skill-config: '{pair}' is not KEY=VALUE with KEY a SkillConfig field ({', '.join(sorted(fields))})")
        default = getattr(base, key)
        try:
            if isinstance(default, tuple):
                over[key] = tuple(type(d)(float(v)) if isinstance(d, int) else float(v) for d, v in zip(default, text.split(","), strict=True))
            elif isinstance(default, bool):
                over[key] = {"true": True, "1": True, "false": False, "0": False}[text.strip().lower()]
            elif isinstance(default, int):
                over[key] = int(text)
            else:
                over[key] = float(text)
        except (ValueError, KeyError) as e:
            raise CliError(f"--skill-config {key}: cannot read '{text}' like the default {default!r}") from e
    cfg = dataclasses.replace(base, **over)
    try:
        check_grasp_timing(cfg)
        check_throw_config(cfg)
    except ValueError as e:
        raise CliError(f"--skill-config: {e}") from e
    return cfg, over


# ---- commands --------------------------------------------------------------------------------------------
def cmd_grasps(args) -> None:
    _quiet_warp()
    grasps = _synthesize(args.hand, args.object, args.count, args.seed, args.device, args.steps, args.filter or args.verify,
                         contacts=args.contacts, verify=args.verify, gate=args.gate, gate_overrides=args.gate_threshold)
    with output_dir(args.out) as tmp:
        grasps.save(tmp)
    print(f"wrote {args.out}: {len(grasps)} grasps, {int(grasps.held.sum())} held")


def cmd_filter(args) -> None:
    try:
        from .grasp_filter import filter_grasps, verify_grasps  # noqa: PLC0415
    except ImportError as e:
        raise CliError(f"grasp filtering is not available ({e})") from None
    _quiet_warp()
    if args.verify_only and args.verify:
        raise CliError("--verify-only and --verify: choose one (--verify runs the whole hold test, then verifies)")
    if args.verify_only and (args.gate != "none" or args.gate_threshold):
        raise CliError("--verify-only re-tests the held grasps as stored: --gate does not apply")
    run = verify_grasps if args.verify_only else filter_grasps
    source = _gate(_load_grasps(args.grasps), args.gate, args.gate_threshold)
    if not args.verify_only and source.held.any():
        # a held grasp's finger_q already is its squeezed PD target: the whole hold test squeezes it once more
        print(f"note: {int(source.held.sum())} held grasps of {args.grasps} store the squeezed targets of an earlier hold "
              "test, which this hold test squeezes again; --verify-only re-tests them as stored", file=sys.stderr)
    grasps = run(source, device=args.device, seed=args.seed, config=_hold_config(args.verify, args.diagonal_loads, args.carry_moves, args.physics_hz))
    with output_dir(args.out) as tmp:
        grasps.save(tmp)
    print(f"wrote {args.out}: {len(grasps)} grasps, {int(grasps.held.sum())} held")


def cmd_merge(args) -> None:
    from .grasp_set import GraspSet  # noqa: PLC0415

    sets = [_load_grasps(path) for path in args.grasps]
    try:
        merged = GraspSet.concat(sets, sources=list(args.grasps))
    except ValueError as e:
        raise CliError(str(e)) from None
    if args.held_only:
        merged = merged.subset(merged.held)
    with output_dir(args.out) as tmp:
        merged.save(tmp)
    print(f"wrote {args.out}: {len(merged)} grasps, {int(merged.held.sum())} held (from {len(sets)} sets)")


def cmd_rest_poses(args) -> None:
    from .rest_poses import find_rest_poses  # noqa: PLC0415
    from .skills import ObjectModel  # noqa: PLC0415

    _quiet_warp()
    obj = ObjectModel.load(args.object)
    t0 = time.time()
    rest = find_rest_poses(obj, count=args.count, seed=args.seed, device=args.device)
    print(f"{len(rest)} rest poses of '{obj.name}' from {rest.info['settled']}/{rest.info['drops']} settled drops ({time.time() - t0:.1f} s)")
    for k in range(len(rest)):
        q = ", ".join(f"{v:+.3f}" for v in rest.quat[k])
        print(f"  {k}: height {rest.pos[k, 2]:.4f} m, quat [{q}], frequency {rest.frequency[k]:.3f}")
    if args.out:
        rest.save(args.out)
        print(f"wrote {args.out}")


def cmd_synth(args) -> None:
    from hot_warp.assets.library import load_hand_spec  # noqa: PLC0415

    from .clips import ClipDataset, format_stats  # noqa: PLC0415
    from .compose import generate_clips, parse_composition  # noqa: PLC0415
    from .rest_poses import find_rest_poses  # noqa: PLC0415
    from .skills import ObjectModel  # noqa: PLC0415

    skills = _split_list(args.skills)
    for s in skills:
        if s not in SKILLS:
            raise CliError(f"--skills: unknown skill '{s}' (known: {', '.join(SKILLS)})")
    compositions = _split_list(args.compositions)
    for c in compositions:
        parse_composition(c)
    if not skills and not compositions:
        raise CliError("--skills and --compositions are both empty")
    if args.clips < 1:
        raise CliError("--clips must be >= 1")
    cfg, cfg_over = _skill_config(args.skill_config)
    if not 0.0 <= args.test_fraction < 1.0:
        raise CliError("--test-fraction must be in [0, 1)")
    _quiet_warp()
    t_start = time.time()
    spec = load_hand_spec(args.hand)
    obj = ObjectModel.load(args.object)
    if not args.grasps and args.no_filter and args.verify:
        raise CliError("--no-filter and --verify: verification is part of the hold test")
    # everything is written into a temporary folder that replaces OUT's entries once complete (a cached rest-pose
    # search in OUT is reused)
    with output_dir(args.out, keep=("rest_poses_*.npz",)) as out:
        if args.grasps:
            grasps = _load_grasps(args.grasps)
        else:
            grasps = _synthesize(args.hand, args.object, args.grasp_count, args.seed, args.device, args.grasp_steps, not args.no_filter,
                                 contacts=args.grasp_contacts, verify=args.verify, gate=args.gate, gate_overrides=args.gate_threshold)
            grasps.save(os.path.join(out, "grasps"))
        where = f"--grasps {args.grasps}: grasp set" if args.grasps else "the synthesised grasp set"
        if grasps.hand != spec.name:
            raise CliError(f"{where} is for hand '{grasps.hand}', not '{spec.name}' (--hand)")
        if grasps.object != obj.name:
            raise CliError(f"{where} is for object '{grasps.object}', not '{obj.name}' (--object)")
        finger_names = [d.name for d in spec.finger_dofs]
        if list(grasps.dof_names) != finger_names:
            raise CliError(f"{where}: dof_names do not match hand '{spec.name}' ({len(grasps.dof_names)} vs {len(finger_names)} DoF)")
        grasps, source = select_grasps(grasps)
        print(f"grasps: {len(grasps)} ({source})", file=sys.stderr)
        t0 = time.time()
        rest = find_rest_poses(obj, count=args.rest_drops, seed=args.seed, device=args.device, cache_dir=out)
        print(f"rest poses: {len(rest)} from {rest.info['settled']}/{rest.info['drops']} settled drops ({time.time() - t0:.1f} s)", file=sys.stderr)
        t0 = time.time()
        clips = generate_clips(spec, grasps, rest, obj, args.clips, seed=args.seed, skills=skills, compositions=compositions, cfg=cfg, workers=args.workers, progress=True)
        t_clips = time.time() - t0
        kinds = list(dict.fromkeys(skills + compositions + [c["skill"] for c in clips]))
        ds = ClipDataset.from_clips(
            clips,
            hand=spec.name,
            dof_names=finger_names,
            object_name=obj.name,
            skills=kinds,
            object_scale=obj.scale,
            seed=args.seed,
            fingertips=list(spec.fingertips),
            keypoint_names=[k.name for k in spec.keypoints],
            extra={"grasp_source": source, "num_grasps": len(grasps), "rest_poses": {"pos": rest.pos.tolist(), "quat": rest.quat.tolist(), "frequency": rest.frequency.tolist()},
                   "skill_config": {k: list(v) if isinstance(v, tuple) else v for k, v in cfg_over.items()}},
        )
        train, test = ds.split(args.test_fraction, seed=args.seed)
        train.save(os.path.join(out, "train"))
        if test is not None:
            test.save(os.path.join(out, "test"))
    print(format_stats(ds.stats()))
    n_test = len(test) if test is not None else 0
    print(f"wrote {args.out}/train ({len(train)} clips){f' and {args.out}/test ({n_test} clips)' if n_test else ''}; "
          f"clips generated in {t_clips:.1f} s, total {time.time() - t_start:.1f} s")


def cmd_keyframes(args) -> None:
    from hot_warp.assets.library import load_hand_spec  # noqa: PLC0415

    from .clips import ClipDataset  # noqa: PLC0415
    from .keyframes import build_plan, load_plan  # noqa: PLC0415
    from .skills import ObjectModel  # noqa: PLC0415

    plan = load_plan(args.plan)
    grasps = _load_grasps(args.grasps)
    spec = load_hand_spec(args.hand or grasps.hand)
    obj = ObjectModel.load(args.object or plan.get("object") or grasps.object)
    clip = build_plan(plan, spec, grasps, obj, samples_per_keypoint=args.samples_per_keypoint)
    if clip["meta"]["min_keypoint_z"] < 0.0:
        warnings.warn(f"the plan puts a hand keypoint {-100 * clip['meta']['min_keypoint_z']:.1f} cm below the ground", stacklevel=2)
    ds = ClipDataset.from_clips(
        [clip], hand=spec.name, dof_names=[d.name for d in spec.finger_dofs], object_name=obj.name, skills=["plan"], object_scale=obj.scale,
        fingertips=list(spec.fingertips), keypoint_names=[k.name for k in spec.keypoints], extra={"plan": os.path.abspath(args.plan)},
    )
    with output_dir(args.out) as tmp:
        ds.save(tmp)
    print(f"wrote {args.out}: 1 clip, {ds.num_frames} frames (grasp at frame {clip['meta']['grasp_frame']}, release at {clip['meta']['release_frame']})")


def cmd_stats(args) -> None:
    from .clips import ClipDataset, format_stats  # noqa: PLC0415

    if not os.path.isdir(args.dataset):
        raise CliError(f"{args.dataset}: no such dataset folder")
    stats = ClipDataset.load(args.dataset).stats()
    print(json.dumps(stats, indent=1) if args.json else format_stats(stats))


def cmd_export_usd(args) -> None:
    from .export_usd import export_clip_usd  # noqa: PLC0415

    if not os.path.isdir(args.dataset):
        raise CliError(f"{args.dataset}: no such dataset folder")
    if not args.out.endswith((".usda", ".usdc", ".usd")):
        raise CliError(f"--out {args.out}: expected a .usda, .usdc or .usd path")
    export_clip_usd(args.dataset, args.clip, args.out, hand=args.hand)
    print(f"wrote {args.out}")


# ---- argument parsing ------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    p = ArgumentParser(prog="python -m hot_warp.hop", description="Hand-Object Planner (HOP).", formatter_class=fmt)
    sub = p.add_subparsers(dest="command", required=True)

    g = sub.add_parser("grasps", help="synthesise a grasp set", formatter_class=fmt)
    g.add_argument("--hand", default="mano", help="hand asset name")
    g.add_argument("--object", default="bottle", help="object asset name")
    g.add_argument("--count", type=int, default=256, help="number of grasps")
    g.add_argument("--out", required=True, help="output grasp set folder")
    g.add_argument("--device", default="cpu", help="torch device")
    g.add_argument("--seed", type=int, default=0, help="random seed")
    g.add_argument("--steps", type=int, default=3000, help="optimisation steps")
    g.add_argument("--filter", action="store_true", help="run the in-simulation hold test afterwards")
    g.add_argument("--verify", action="store_true", help="hold test plus its verification re-test (implies --filter)")
    g.add_argument("--contacts", type=int, default=4, help="contact points per grasp")
    g.add_argument("--gate", choices=GATE_CHOICES, default="none",
                   help="candidates for the hold test: all, those meeting the penetration and contact-distance thresholds "
                        "(geometry: the GPU benchmark's gate), or all three thresholds; the others are left out of the output")
    g.add_argument("--gate-threshold", action="append", default=[], metavar="TERM=VALUE",
                   help="replace a gate term's threshold or add a term, e.g. contact_distance=0.003 or fc_residual=3 (repeatable)")
    g.set_defaults(func=cmd_grasps)

    f = sub.add_parser("filter", help="run the hold test on a grasp set", formatter_class=fmt)
    f.add_argument("grasps", help="grasp set folder")
    f.add_argument("--out", required=True, help="output grasp set folder")
    f.add_argument("--device", default="cpu", help="device")
    f.add_argument("--seed", type=int, default=0, help="random seed")
    f.add_argument("--verify-only", action="store_true",
                   help="only re-test the held grasps as stored (for sets filtered before the verification step)")
    f.add_argument("--verify", action="store_true", help="the hold test, then its verification re-test of the held grasps")
    f.add_argument("--diagonal-loads", action="store_true",
                   help="also load along the 8 cube diagonals after the 6 axes (HoldTestConfig.diagonals)")
    f.add_argument("--carry-moves", type=int, default=0,
                   help="carry phase: turn and move the grasp this many times with the wrist (HoldTestConfig.carry_moves; 0 = off)")
    f.add_argument("--physics-hz", type=float, default=120.0,
                   help="physics rate of the test (HoldTestConfig.dt = 1/rate): 120 matches the env's 2 substeps, 240 hot_warp.train --substeps 4")
    f.add_argument("--gate", choices=GATE_CHOICES, default="none",
                   help="candidates for the hold test: all, those meeting the penetration and contact-distance thresholds "
                        "(geometry: the GPU benchmark's gate), or all three thresholds; the others are left out of the output")
    f.add_argument("--gate-threshold", action="append", default=[], metavar="TERM=VALUE",
                   help="replace a gate term's threshold or add a term, e.g. contact_distance=0.003 or fc_residual=3 (repeatable)")
    f.set_defaults(func=cmd_filter)

    m = sub.add_parser("merge", help="concatenate grasp sets of one hand and object", formatter_class=fmt)
    m.add_argument("grasps", nargs="+", help="grasp set folders")
    m.add_argument("--out", required=True, help="output grasp set folder")
    m.add_argument("--held-only", action="store_true", help="keep only the grasps that passed the hold test")
    m.set_defaults(func=cmd_merge)

    r = sub.add_parser("rest-poses", help="find stable rest poses by dropping the object", formatter_class=fmt)
    r.add_argument("--object", default="bottle", help="object asset name")
    r.add_argument("--count", type=int, default=64, help="number of drops")
    r.add_argument("--seed", type=int, default=0, help="random seed")
    r.add_argument("--device", default="cpu", help="Warp device")
    r.add_argument("--out", default="", help="optional .npz to write")
    r.set_defaults(func=cmd_rest_poses)

    s = sub.add_parser("synth", help="generate a clip dataset (train/test)", formatter_class=fmt)
    s.add_argument("--hand", default="mano", help="hand asset name")
    s.add_argument("--object", default="bottle", help="object asset name")
    s.add_argument("--skills", default=",".join(DEFAULT_SKILLS), help=f"comma-separated skills ({', '.join(SKILLS)})")
    s.add_argument("--compositions", default="", help="comma-separated compositions, e.g. grasp-move-place,catch-rotate-move")
    s.add_argument("--clips", type=int, default=1000, help="number of clips")
    s.add_argument("--out", required=True, help="output folder (gets train/, test/, rest poses, grasps/)")
    s.add_argument("--grasps", default="", help="grasp set folder (default: synthesise one into OUT/grasps)")
    s.add_argument("--grasp-count", type=int, default=256, help="grasps to synthesise when --grasps is not given")
    s.add_argument("--grasp-steps", type=int, default=3000, help="grasp optimisation steps when synthesising")
    s.add_argument("--no-filter", action="store_true", help="skip the hold test when synthesising grasps")
    s.add_argument("--verify", action="store_true", help="verify held grasps when synthesising (hold test step 6)")
    s.add_argument("--grasp-contacts", type=int, default=4, help="contact points per grasp when synthesising")
    s.add_argument("--gate", choices=GATE_CHOICES, default="none",
                   help="candidates for the hold test: all, those meeting the penetration and contact-distance thresholds "
                        "(geometry: the GPU benchmark's gate), or all three thresholds; the others are left out of the output")
    s.add_argument("--gate-threshold", action="append", default=[], metavar="TERM=VALUE",
                   help="replace a gate term's threshold or add a term, e.g. contact_distance=0.003 or fc_residual=3 (repeatable)")
    s.add_argument("--test-fraction", type=float, default=0.1, help="share of clips (per skill) in the test split")
    s.add_argument("--rest-drops", type=int, default=64, help="drops for the rest-pose search")
    s.add_argument("--seed", type=int, default=0, help="random seed")
    s.add_argument("--device", default="cpu", help="device for grasp synthesis and rest poses")
    s.add_argument("--workers", type=int, default=default_workers(), help="processes generating clips")
    s.add_argument("--skill-config", action="append", default=[], metavar="KEY=VALUE",
                   help="override a hot_warp.hop.skills.SkillConfig field (repeatable), e.g. finger_settle_frames=4")
    s.set_defaults(func=cmd_synth)

    k = sub.add_parser("keyframes", help="turn a keyframe plan (JSON) into a one-clip dataset", formatter_class=fmt)
    k.add_argument("plan", help="plan JSON (schema hop/keyframe_schema.json)")
    k.add_argument("--grasps", required=True, help="grasp set folder the plan's grasp_candidate indexes")
    k.add_argument("--out", required=True, help="output dataset folder")
    k.add_argument("--hand", default="", help="hand asset name (default: the grasp set's)")
    k.add_argument("--object", default="", help="object asset name (default: the plan's, else the grasp set's)")
    k.add_argument("--samples-per-keypoint", type=int, default=None, help="frames per keyframe interval (default: the plan's, else 20)")
    k.set_defaults(func=cmd_keyframes)

    st = sub.add_parser("stats", help="print dataset statistics", formatter_class=fmt)
    st.add_argument("dataset", help="dataset folder")
    st.add_argument("--json", action="store_true", help="print JSON")
    st.set_defaults(func=cmd_stats)

    e = sub.add_parser("export-usd", help="write one clip as a time-sampled USD stage", formatter_class=fmt)
    e.add_argument("dataset", help="dataset folder")
    e.add_argument("--clip", type=int, default=0, help="clip index")
    e.add_argument("--out", required=True, help="output .usda/.usdc")
    e.add_argument("--hand", default=None, help="hand asset name (default: the dataset's)")
    e.set_defaults(func=cmd_export_usd)
    return p


def _run(argv) -> int:
    _one_line_warnings()
    args = build_parser().parse_args(argv)
    args.func(args)
    return 0


def main(argv=None) -> int:
    """Run the CLI; returns the exit code (0, or 2 for bad input: hot_warp/cli.py)."""
    from hot_warp.assets.errors import AssetError  # noqa: PLC0415

    from .skills import SkillRejected  # noqa: PLC0415

    return run_cli(_run, argv, errors=(AssetError, SkillRejected))


if __name__ == "__main__":
    sys.exit(main())
