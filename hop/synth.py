"""The steps of ``python -m hot_warp.hop synth`` as library functions: grasps (load, synthesise, gate, hold test,
select), the skill configuration, and :func:`synthesize_dataset` (grasps → rest poses → clips → train/test splits).

Bad input raises :class:`CliError` (a :class:`~hot_warp.cli.UserError`: one line naming the flag or file). Grasp
synthesis and the hold test are imported where they run: they need torch and Newton, which the parser and the
dataset loaders do not.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import warnings

import numpy as np

from hot_warp.assets.library import load_hand_spec
from hot_warp.cli import UserError, key_value, output_dir

from .clips import ClipDataset, format_stats
from .compose import default_workers, generate_clips, parse_composition
from .grasp_set import GraspSet
from .rest_poses import find_rest_poses
from .skills import DEFAULT_SKILLS, SKILLS, ObjectModel, SkillConfig, check_grasp_timing, check_throw_config

GATE_CHOICES = ("none", "geometry", "all")
"""``--gate`` choices: :data:`hot_warp.hop.grasp_synthesis.GATES`, spelled out so that the parser does not import torch."""


class CliError(UserError):
    """A user error of a ``hop`` command, reported as one line."""


def quiet_warp() -> None:
    """Warp prints warnings only (no module-load lines)."""
    import warp as wp  # noqa: PLC0415  (Warp starts only for commands that simulate)

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING


def load_grasps(path: str) -> GraspSet:
    """The grasp set in the folder ``path``; a :class:`CliError` if there is no such folder."""
    if not os.path.isdir(path):
        raise CliError(f"{path}: no such grasp set folder")
    return GraspSet.load(path)


def hold_config(verify: bool, diagonals: bool = False, carry_moves: int = 0, physics_hz: float = 120.0):
    """The hold test's :class:`~hot_warp.hop.grasp_filter.HoldTestConfig` at ``physics_hz`` [Hz], a multiple of 120."""
    from .grasp_filter import HoldTestConfig  # noqa: PLC0415  (Newton)

    if carry_moves < 0:
        raise CliError(f"--carry-moves {carry_moves}: must be >= 0")
    steps = physics_hz / 120.0
    if physics_hz <= 0 or abs(steps - round(steps)) > 1e-9:
        raise CliError(f"--physics-hz {physics_hz:g}: must be a positive multiple of 120 (the env's 60 Hz control x its substeps)")
    # check_every and the perturbation period keep their durations (0.05 s, 0.1 s) at the finer step
    return HoldTestConfig(verify=verify, diagonals=diagonals, carry_moves=carry_moves, dt=1.0 / physics_hz, check_every=6 * int(round(steps)))


def gate_grasps(grasps: GraspSet, gate: str = "none", overrides=()) -> GraspSet:
    """The candidates of ``grasps`` that pass the hold test's gate (:func:`~hot_warp.hop.grasp_synthesis.gate_thresholds`;
    ``"none"`` and no overrides: all of them), with the gate recorded in ``extra["gate"]``."""
    from .grasp_synthesis import gate_thresholds, passes_thresholds  # noqa: PLC0415  (torch)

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


GROUND_WEIGHT = 100.0
"""Weight of the synthesis' ground term [1/m] that ``--ground-rest-pose`` turns on (E_ground: that of E_pen)."""


def ground_terms(obj: str, rest_pose: int, device: str = "cpu", cache_dir: str | None = None, weight: float = GROUND_WEIGHT) -> dict:
    """:class:`~hot_warp.hop.grasp_synthesis.SynthesisConfig` fields that keep the hand above the table under rest pose
    ``rest_pose`` of ``obj`` (``w_ground``, ``ground_z``, ``ground_normal``; the rest poses from a search, cached in
    ``cache_dir``): grasps a Grasp can reach with the object resting there (an open vessel's held grasps otherwise
    clamp rim and base, the bowl's: docs/objects.md)."""
    rest = find_rest_poses(ObjectModel.load(obj), device=device, cache_dir=cache_dir)
    try:
        up, height = rest.ground_plane(rest_pose)
    except ValueError as e:
        raise CliError(f"--ground-rest-pose: {obj}: {e}") from None
    return {"w_ground": float(weight), "ground_z": height, "ground_normal": tuple(float(x) for x in up)}


def make_grasps(hand: str, obj: str, count: int, seed: int, device: str, steps: int, do_filter: bool,
                contacts: int = 4, verify: bool = False, gate: str = "none", gate_overrides=(), ground: dict | None = None) -> GraspSet:
    """``count`` synthesised grasps of ``hand`` on ``obj`` (``steps`` optimisation steps), hold-tested if ``do_filter``;
    ``ground``: :func:`ground_terms` for the synthesis."""
    try:
        from .grasp_synthesis import SynthesisConfig, gate_thresholds, synthesize_grasps  # noqa: PLC0415  (torch)
    except ImportError as e:
        raise CliError(f"grasp synthesis is not available ({e})") from None
    if contacts < 2:
        raise CliError(f"--contacts {contacts}: a grasp needs at least 2 contacts")
    if not do_filter and (gate != "none" or gate_overrides):
        raise CliError("--gate / --gate-threshold choose the hold test's candidates: they need the hold test")
    try:  # a bad gate is refused before the synthesis, not after it
        gate_thresholds(gate, gate_overrides)
    except ValueError as e:
        raise CliError(str(e)) from None
    t0 = time.time()
    cfg = SynthesisConfig(num_contacts=contacts, **(ground or {}))
    grasps = synthesize_grasps(hand, obj, count, seed=seed, device=device, steps=steps, progress=True, config=cfg)
    print(f"grasps: synthesised {len(grasps)} in {time.time() - t0:.1f} s", file=sys.stderr)
    if do_filter:
        try:
            from .grasp_filter import filter_grasps  # noqa: PLC0415  (Newton)
        except ImportError as e:
            warnings.warn(f"grasp filtering is not available ({e}); keeping unfiltered grasps", stacklevel=2)
            return grasps
        t0 = time.time()
        grasps = gate_grasps(grasps, gate, gate_overrides)
        grasps = filter_grasps(grasps, device=device, seed=seed, config=hold_config(verify))
        print(f"grasps: hold test done in {time.time() - t0:.1f} s ({int(grasps.held.sum())}/{len(grasps)} held)", file=sys.stderr)
    return grasps


def select_grasps(grasps: GraspSet) -> tuple[GraspSet, str]:
    """Held grasps if any; else those passing the synthesis quality thresholds (with a warning).

    Raises:
        CliError: no grasp is held and none passes the thresholds.
    """
    if grasps.held.any():
        return grasps.subset(grasps.held), "held"
    try:
        from .grasp_synthesis import passes_thresholds  # noqa: PLC0415  (torch)

        ok = passes_thresholds(grasps)
    except ImportError:
        ok = np.ones(len(grasps), dtype=bool)
    if not ok.any():
        raise CliError(f"none of the {len(grasps)} grasps is held or passes the quality thresholds")
    warnings.warn(f"no grasp passed the hold test; using the {int(ok.sum())} of {len(grasps)} that pass the quality thresholds", stacklevel=2)
    return grasps.subset(ok), "quality"


def skill_config(pairs) -> tuple[SkillConfig, dict]:
    """A :class:`SkillConfig` with ``KEY=VALUE`` overrides (numbers, or comma-separated for tuple fields), and the overrides."""
    fields = {f.name for f in dataclasses.fields(SkillConfig)}
    base = SkillConfig()
    over = {}
    for pair in pairs:
        key, text = key_value(pair, "--skill-config", fields, f"a SkillConfig field ({', '.join(sorted(fields))})")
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


@dataclasses.dataclass
class SynthConfig:
    """What :func:`synthesize_dataset` makes (the options of ``hop synth``)."""

    hand: str = "mano"
    """Hand asset name."""
    obj: str = "bottle"
    """Object asset name."""
    skills: tuple[str, ...] = tuple(DEFAULT_SKILLS)
    """Meta-skills to generate clips of (:data:`~hot_warp.hop.skills.SKILLS`)."""
    compositions: tuple[str, ...] = ()
    """Compositions, e.g. ``grasp-move-place``."""
    clips: int = 1000
    """Number of clips."""
    grasps: str = ""
    """Grasp set folder ("": synthesise one into OUT/grasps)."""
    grasp_count: int = 256
    """Grasps to synthesise when ``grasps`` is not given."""
    grasp_steps: int = 3000
    """Grasp optimisation steps when synthesising."""
    hold_test: bool = True
    """Hold-test the synthesised grasps (``--no-filter`` turns it off)."""
    verify: bool = False
    """Verify held grasps when synthesising (hold test step 6)."""
    grasp_contacts: int = 4
    """Contact points per synthesised grasp."""
    gate: str = "none"
    """Candidates for the hold test (:data:`GATE_CHOICES`)."""
    gate_thresholds: tuple[str, ...] = ()
    """``TERM=VALUE`` overrides of the gate's thresholds."""
    test_fraction: float = 0.1
    """Share of clips (per skill) in the test split."""
    rest_drops: int = 64
    """Drops for the rest-pose search."""
    seed: int = 0
    """Random seed."""
    device: str = "cpu"
    """Device for grasp synthesis and rest poses."""
    workers: int | None = None
    """Processes generating clips (None: :func:`~hot_warp.hop.compose.default_workers`)."""
    skill_config: tuple[str, ...] = ()
    """``KEY=VALUE`` overrides of :class:`~hot_warp.hop.skills.SkillConfig` fields."""


def embedded_grasps(hand: str, obj: str) -> str | None:
    """The grasp set shipped as ``hop/data/grasps_{hand}_{obj}`` (held in every re-test; made by bench/grasp_bench.py,
    hop/data/README.md), or None."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", f"grasps_{hand}_{obj}")
    return path if os.path.isdir(path) else None


def synthesize_dataset(cfg: SynthConfig, out: str) -> tuple[ClipDataset, ClipDataset | None]:
    """Write a clip dataset to ``out`` (``train/``, ``test/``, the rest-pose cache, ``grasps/`` when synthesised) and
    return its (train, test) splits. Everything is written into a temporary folder that replaces OUT's entries once
    complete (a cached rest-pose search in OUT is reused).

    Raises:
        CliError: an option is out of range, or the grasp set is of another hand or object.
        SkillRejected: a skill found no clip satisfying its constraints.
    """
    for s in cfg.skills:
        if s not in SKILLS:
            raise CliError(f"--skills: unknown skill '{s}' (known: {', '.join(SKILLS)})")
    for c in cfg.compositions:
        parse_composition(c)
    if not cfg.skills and not cfg.compositions:
        raise CliError("--skills and --compositions are both empty")
    if cfg.clips < 1:
        raise CliError("--clips must be >= 1")
    skill_cfg, skill_over = skill_config(cfg.skill_config)
    if not 0.0 <= cfg.test_fraction < 1.0:
        raise CliError("--test-fraction must be in [0, 1)")
    quiet_warp()
    t_start = time.time()
    spec = load_hand_spec(cfg.hand)
    obj = ObjectModel.load(cfg.obj)
    if not cfg.grasps and not cfg.hold_test and cfg.verify:
        raise CliError("--no-filter and --verify: verification is part of the hold test")
    with output_dir(out, keep=("rest_poses_*.npz",)) as tmp:
        if cfg.grasps:
            grasps = load_grasps(cfg.grasps)
        else:
            grasps = make_grasps(cfg.hand, cfg.obj, cfg.grasp_count, cfg.seed, cfg.device, cfg.grasp_steps, cfg.hold_test,
                                 contacts=cfg.grasp_contacts, verify=cfg.verify, gate=cfg.gate, gate_overrides=cfg.gate_thresholds)
            grasps.save(os.path.join(tmp, "grasps"))
        where = f"--grasps {cfg.grasps}: grasp set" if cfg.grasps else "the synthesised grasp set"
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
        rest = find_rest_poses(obj, count=cfg.rest_drops, seed=cfg.seed, device=cfg.device, cache_dir=tmp)
        print(f"rest poses: {len(rest)} from {rest.info['settled']}/{rest.info['drops']} settled drops ({time.time() - t0:.1f} s)", file=sys.stderr)
        t0 = time.time()
        skills, compositions = list(cfg.skills), list(cfg.compositions)
        workers = default_workers() if cfg.workers is None else cfg.workers
        clips = generate_clips(spec, grasps, rest, obj, cfg.clips, seed=cfg.seed, skills=skills, compositions=compositions, cfg=skill_cfg,
                               workers=workers, progress=True)
        t_clips = time.time() - t0
        kinds = list(dict.fromkeys(skills + compositions + [c["skill"] for c in clips]))
        ds = ClipDataset.from_clips(
            clips,
            hand=spec.name,
            dof_names=finger_names,
            object_name=obj.name,
            skills=kinds,
            object_scale=obj.scale,
            seed=cfg.seed,
            fingertips=list(spec.fingertips),
            keypoint_names=[k.name for k in spec.keypoints],
            extra={"grasp_source": source, "num_grasps": len(grasps), "rest_poses": {"pos": rest.pos.tolist(), "quat": rest.quat.tolist(), "frequency": rest.frequency.tolist()},
                   "skill_config": {k: list(v) if isinstance(v, tuple) else v for k, v in skill_over.items()}},
        )
        train, test = ds.split(cfg.test_fraction, seed=cfg.seed)
        train.save(os.path.join(tmp, "train"))
        if test is not None:
            test.save(os.path.join(tmp, "test"))
    print(format_stats(ds.stats()))
    n_test = len(test) if test is not None else 0
    print(f"wrote {out}/train ({len(train)} clips){f' and {out}/test ({n_test} clips)' if n_test else ''}; "
          f"clips generated in {t_clips:.1f} s, total {time.time() - t_start:.1f} s")
    return train, test
