"""Typed configuration of the tracking environment (defaults follow the paper's hyperparameter table)."""

from __future__ import annotations

import dataclasses
import math
import typing

from .constants import MUJOCO_JACOBIAN, WRIST_ARMATURE
from .hop.skills import SKILL_TABLE, Skill


@dataclasses.dataclass
class SolverConfig:
    """Newton ``SolverMuJoCo`` settings (Isaac Lab's Allegro preset is the starting point)."""

    solver: str = "newton"
    """MuJoCo constraint solver."""
    integrator: str = "implicitfast"
    """Integrator; implicitfast integrates the position actuators' damping implicitly."""
    cone: str = "elliptic"
    """Friction cone."""
    impratio: float = 10.0
    """Frictional-to-normal constraint impedance ratio."""
    iterations: int = 50
    """Solver iterations."""
    ls_iterations: int = 50
    """Line-search iterations (MuJoCo's default and the hold test's; at 20 up to 1 world-step in 3,000 stopped at the
    limit, the env's only overflow kind; docs/experiments/allegro-physics.md)."""
    jacobian: str = MUJOCO_JACOBIAN
    """MuJoCo constraint-Jacobian layout: ``"sparse"``, ``"dense"`` or ``"auto"`` (MuJoCo-Warp: dense at <= 32 DoF;
    :data:`hot_warp.constants.MUJOCO_JACOBIAN` says why sparse)."""
    njmax: int = 400
    """Constraint rows per world (overflow is detected and reported)."""
    nconmax: int | None = None
    """Contacts per world (overflow is detected and reported); ``None``: max(200, 3 × the world's collision shape
    pairs), 267 / 327 / 477 for MANO / Allegro / Shadow with the bottle (docs/experiments/env-throughput.md)."""
    use_mujoco_cpu: bool = False
    """MuJoCo C instead of MuJoCo-Warp (one world, debugging only)."""
    condim: int = 3
    """MuJoCo contact dimensionality of every shape: 3 = sliding friction only (MuJoCo's default), 4 adds torsional
    friction (Newton's ``mu_torsional``, 5 mm by default), 6 adds rolling friction too."""
    contact_gap: float = 0.01
    """Band beyond touching in which MuJoCo still reports inactive, force-free contacts [m] (every shape's Newton
    ``gap``); 0.01 m has the physics of Newton's 0.1 m default with a quarter of the contacts (docs/experiments/env-throughput.md)."""
    noslip_iterations: int = 0
    """MuJoCo's noslip post-solver iterations (0 = off): re-solves the friction forces without the soft-constraint
    regularisation that lets a squeezed object creep under a sustained tangential load."""
    wrist_armature: float | None = WRIST_ARMATURE
    """Armature of the wrist's three rotational DoFs [kg·m²] (``None``: the hand asset's, 0 for the built-in hands);
    without it a turning wrist spins a held object out of the grip at 120 Hz (docs/design.md, "Wrist armature")."""


@dataclasses.dataclass
class ActionConfig:
    wrist_pos_scale: float = 0.02
    """Wrist translation per step at action 1 [m] (the gpu and cpu presets of ``hot_warp.policy.PRESETS`` use 0.005)."""
    wrist_rot_scale: float = 0.1
    """Wrist rotation per step at action 1 [rad] (the gpu and cpu presets use 0.025)."""
    wrist_around_reference: bool = False
    """The wrist target is the reference's next pose plus this step's action offset instead of the accumulated
    actions (overrides ``wrist_feedforward``; not in the paper; docs/experiments/wrist-target.md)."""
    wrist_velocity_target: bool = False
    """The wrist drive's velocity target is the reference wrist's velocity over the step, for the policy and Open-Loop
    alike (not in the paper, whose position-only PD lags by kd/ke, 40 ms for MANO; docs/experiments/wrist-velocity-target.md)."""
    wrist_velocity_max_accel: float = 20.0
    """With ``wrist_velocity_target``: a reference step whose velocity differs from a neighbouring step's by more than
    this [m/s^2] is a jump between keyframes and gets no velocity target (the drive damps towards rest there)."""
    wrist_velocity_max_ang_accel: float = 50.0
    """The same limit for the angular velocity [rad/s^2]."""
    wrist_feedforward: bool = False
    """Add the reference's frame-to-frame wrist motion to the accumulated target (not in the paper; off = paper)."""
    finger_residual: float = 0.0
    """> 0: finger actions are residuals of this scale [rad at action 1] around the reference's next PD target
    instead of absolute targets over the joint range (not in the paper; 0 = paper). With ``wrist_feedforward`` the
    zero action is the Open-Loop controller, so a zero-initialised actor starts from it (``hot_warp.train
    --residual-to-reference``)."""
    open_loop_fingers: str = "target"
    """The reference finger angles the Open-Loop mode's PD targets follow at t+1: "target" (the clip's
    ``finger_target``, squeezed into the object and refined where refined: our Open-Loop, ``open_loop_squeezed``) or
    "kinematic" (the clip's ``finger_q``: the paper's Open-Loop, ``open_loop_paper``). Policy actions are unaffected."""


@dataclasses.dataclass
class RewardConfig:
    """λ of each sub-reward ``exp(-λ e)`` (paper Table: p 20, r 20, wp 20, wr 20, op 50, or 50, interact 20, contact 5)."""

    lam_p: float = 20.0
    lam_r: float = 20.0
    lam_wp: float = 20.0
    lam_wr: float = 20.0
    lam_op: float = 50.0
    lam_or: float = 50.0
    lam_interact: float = 20.0
    lam_contact: float = 5.0
    interact_boost: float = 4.0
    """λ_interact is multiplied by up to (1 + boost) as the reference hand-object distance goes to 0."""
    interact_d0: float = 0.10
    """Reference hand-object distance below which λ_interact starts to rise [m]."""
    error_form: str = "hand"
    """How the errors are measured (kernels/reward.py): "hand" (RMS distances [m], quaternion-component MSE) or
    "squared" (squared SI units, as in SkillMimic's code); the paper gives no units (docs/experiments/reward.md)."""
    contact_form: str = "tips"
    """What r_contact compares (kernels/reward.py): "tips" (the share of fingertips whose contact differs from its
    label) or "hand" (frame-wise: does the hand touch the object where any tip is labelled in contact)."""
    off: tuple[str, ...] = ()
    """Terms removed from the product (``kernels.reward.TERM_NAMES``; the reward ablation, ``hot_warp.train --reward-off``):
    their λ is 0, every skill's too, so the term is exp(-0·e) = 1 exactly and ``reward`` is the product of the others."""


@dataclasses.dataclass
class TerminationConfig:
    success_obj_pos: float = 0.05
    """A frame succeeds when the object position error is below this [m] ..."""
    success_hand: float = 0.05
    """... and the hand MPJPE is below this [m] ..."""
    success_obj_rot: float = math.radians(30.0)
    """... and the object rotation error is below this [rad] (30°: our choice, the paper gives no thresholds;
    docs/experiments/success-rule.md)."""
    fail_obj_pos: float = 0.10
    """Episode ends (tracking failure) when the object position error exceeds this [m] ..."""
    fail_hand: float = 0.10
    """... or the hand MPJPE exceeds this [m] ..."""
    fail_obj_rot: float = math.pi
    """... or the object rotation error exceeds this [rad] (π, the default: never; ``hot_warp.train --termination
    fail_obj_rot=0.5236`` ends an episode where the success rule's orientation check fails)."""
    min_steps_before_fail: int = 2
    """Failure is not checked in the first steps after a reset."""
    max_body_speed: float = 50.0
    """A body faster than this [m/s] counts as a blown-up (non-finite) world and is reset."""


FAILURE_FIELDS = ("fail_obj_pos", "fail_hand", "fail_obj_rot")
"""The :class:`TerminationConfig` thresholds that end an episode as a failure (``hot_warp.train --termination``)."""


def set_failure_thresholds(term: TerminationConfig, value: float | None = None) -> TerminationConfig:
    """Set every failure threshold of ``term`` to ``value`` (``math.inf``: no failure ends an episode), or with None
    to :class:`TerminationConfig`'s defaults (the metric's rule, whatever a run trained with); returns ``term``."""
    base = TerminationConfig()
    for name in FAILURE_FIELDS:
        setattr(term, name, getattr(base, name) if value is None else value)
    return term


@dataclasses.dataclass
class PerturbConfig:
    """Initial-state perturbations (paper Table): probability 0.3 (0.5 for Regrasp), amplitudes below."""

    prob: float = 0.3
    amp_dof: float = 0.39269908169872414
    """Finger angle noise, π/8 [rad]."""
    amp_dof_vel: float = 0.1
    """Finger velocity noise [rad/s]."""
    amp_obj_vel: float = 0.02
    """Object velocity noise [m/s]."""
    amp_obj_rot: float = 0.02
    """Object rotation noise [rad]."""
    amp_obj_pos_free: float = 0.02
    """Object position noise on non-contact frames [m] (not in the paper's table)."""
    amp_obj_pos_contact: float = 0.003
    """Object position noise on contact frames [m]."""
    push_prob: float = 0.1
    """Per policy step, probability that a push on the object starts while a Move clip is tracked (× curriculum
    scale; the paper randomises pushes on Move without numbers)."""
    push_force: float = 2.0
    """Largest push [N] (× curriculum scale): about 40% of the 0.48 kg bottle's weight."""
    push_skills: tuple[str, ...] = tuple(n for n, s in SKILL_TABLE.items() if s.pushes)
    """Skills whose clips get pushes (default: the records with ``Skill.pushes``, Move)."""
    amp_wrist_pos: float = 0.02
    """Wrist start position noise on ``wrist_skills``, U(±amp) per axis [m] (the official release's value)."""
    amp_wrist_rot: float = math.pi / 12
    """Wrist start rotation noise on ``wrist_skills``: angle U(±amp) about a random wrist-frame axis, π/12 [rad]."""
    wrist_skills: tuple[str, ...] = tuple(n for n, s in SKILL_TABLE.items() if s.wrist_perturb)
    """Skills whose perturbed resets also offset the wrist and its PD target (paper: large wrist reconfiguration;
    default: the records with ``Skill.wrist_perturb``, Regrasp)."""


@dataclasses.dataclass
class SkillOverride:
    """One skill's training terms in place of its record's (``hot_warp.hop.skills.Skill``); None keeps the record's."""

    lam_p: float | None = None
    """λ of the hand-keypoint reward term."""
    lam_r: float | None = None
    """λ of the finger-angle reward term."""
    perturb_prob: float | None = None
    """Probability that a reset is perturbed."""


@dataclasses.dataclass
class EnvConfig:
    hand: str = "mano"
    obj: str = "bottle"
    """The object of a one-object env (with ``objects`` set, the env uses those instead)."""
    objects: tuple[str, ...] = ()
    """The objects of a multi-object env, each world tracking one of them (empty: ``(obj,)``; see
    :meth:`object_set`)."""
    object_split: tuple[int, ...] = ()
    """Worlds of each object in one group of the repeating world pattern, in ``objects`` order (empty: one each, i.e.
    round-robin): (3, 1) gives worlds 0-2 the first object, world 3 the second, world 4 the first again, ..."""
    num_envs: int = 16
    device: str = "cpu"
    episode_length: int = 60
    """Policy steps per episode (paper: 60); a clip that ends first ends it."""
    first_frame_prob: float = 0.0
    """Share of the resets at a drawn frame (training's reference state initialisation) that start at the clip's
    first frame instead; the others draw the start frame uniformly from the clip (0: every start drawn). Evaluation
    starts every episode at its clip's first frame."""
    fps: int = 60
    substeps: int = 2
    seed: int = 0
    contact_force_threshold: float = 0.05
    """A contact row counts when its force exceeds this [N]."""
    use_cuda_graph: bool = True
    solver: SolverConfig = dataclasses.field(default_factory=SolverConfig)
    action: ActionConfig = dataclasses.field(default_factory=ActionConfig)
    reward: RewardConfig = dataclasses.field(default_factory=RewardConfig)
    termination: TerminationConfig = dataclasses.field(default_factory=TerminationConfig)
    perturb: PerturbConfig = dataclasses.field(default_factory=PerturbConfig)
    scale_prob: float = 0.0
    """Share of worlds whose object is scaled by U(scale_range) (paper: 0.2; ``hot_warp.train`` uses 0.2). The
    scale is drawn once per world when the env is built: MuJoCo-Warp fixes mesh geometry at solver construction,
    so it is not redrawn at each reset as in the paper, and does not wait for curriculum stage 2."""
    scale_range: tuple[float, float] = (0.75, 1.5)
    """Object scale range [-]."""
    perturb_scale: float = 1.0
    """Curriculum multiplier on perturbation probability and amplitude (0 disables)."""
    skill_overrides: dict[str, SkillOverride] = dataclasses.field(default_factory=dict)
    """Skill name -> training terms in place of its record's (``hot_warp.hop.skills.SKILL_TABLE``; empty: the
    records', e.g. Regrasp's λ_p = λ_r = 200 and perturbation probability 0.5)."""
    obs_mode: str = "hot"
    """The policy's observation set (``hot_warp.kernels.observations.OBS_MODES``): "hot" (wrist-local, the paper's),
    "world" (the same terms in the world frame: no localisation), "skillmimic" (no object keypoints), "dexgen" (no
    object state: finger PD errors instead), "hot_no_wrist_target" (HOT's without the wrist PD target terms);
    docs/design.md, "Observation modes"."""

    def object_set(self) -> tuple[str, ...]:
        """The env's objects: ``objects``, or ``(obj,)`` when that is empty (every one-object config)."""
        return tuple(self.objects) if self.objects else (self.obj,)

    def world_pattern(self) -> tuple[int, ...]:
        """Object index (into :meth:`object_set`) of each world in one group of the repeating world pattern: world
        ``w`` tracks object ``pattern[w % len(pattern)]``."""
        objects = self.object_set()
        split = tuple(self.object_split) if self.object_split else (1,) * len(objects)
        if len(split) != len(objects) or any(int(k) <= 0 for k in split):
            raise ValueError(f"EnvConfig.object_split must give a positive world count per object {objects}, got {self.object_split}")
        return tuple(i for i, k in enumerate(split) for _ in range(int(k)))


@dataclasses.dataclass(frozen=True)
class SkillTerms:
    """What the clips of one skill get in the env: their reward weights and reset / push perturbations."""

    lam_p: float
    """λ of the hand-keypoint term (0 with the term off)."""
    lam_r: float
    """λ of the finger-angle term (0 with the term off)."""
    perturb_prob: float
    """Probability that a reset is perturbed (× curriculum scale)."""
    amp_wrist_pos: float
    """Wrist start position noise of a perturbed reset, U(±amp) per axis [m] (0: none)."""
    amp_wrist_rot: float
    """Wrist start rotation noise of a perturbed reset [rad] (0: none)."""
    push_force: float
    """Largest push on the object while tracking [N] (0: no pushes)."""


def skill_terms(cfg: EnvConfig, skill: str) -> SkillTerms:
    """The reward weights and perturbations of ``skill``'s clips under ``cfg``: its record's
    (``hot_warp.hop.skills.SKILL_TABLE``; a name without one, e.g. a composition, gets the config's), with
    ``EnvConfig.skill_overrides`` in place of the record's values, ``PerturbConfig.wrist_skills`` the wrist noise and
    ``push_skills`` the pushes (their defaults are the records')."""
    rc, pc = cfg.reward, cfg.perturb
    rec = SKILL_TABLE.get(skill) or Skill(skill, None, holds_in=False, holds_out=False)  # no record: the config's
    over = cfg.skill_overrides.get(skill, SkillOverride())

    def pick(name: str, default: float) -> float:
        return next(v for v in (getattr(over, name), getattr(rec, name), default) if v is not None)

    wrist = skill in tuple(pc.wrist_skills)
    return SkillTerms(
        lam_p=0.0 if "p" in tuple(rc.off) else pick("lam_p", rc.lam_p),
        lam_r=0.0 if "r" in tuple(rc.off) else pick("lam_r", rc.lam_r),
        perturb_prob=pick("perturb_prob", pc.prob),
        amp_wrist_pos=pc.amp_wrist_pos if wrist else 0.0,
        amp_wrist_rot=pc.amp_wrist_rot if wrist else 0.0,
        push_force=pc.push_force if skill in tuple(pc.push_skills) else 0.0,
    )


def to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


LEGACY_DEFAULTS = {"RewardConfig": {"error_form": "squared"}, "PerturbConfig": {"wrist_skills": ()}}
"""Fields whose default changed, with the value a saved config without the field was written under, so a resumed or
re-evaluated run keeps the reward and perturbations it trained with."""


def _legacy_skill_overrides(d: dict) -> dict:
    """An ``EnvConfig`` dict written before ``skill_overrides``, with its one skill's fields (``regrasp_skill``,
    ``reward.lam_p_regrasp`` / ``lam_r_regrasp``, ``perturb.prob_regrasp``) as that skill's entry."""
    reward, perturb = d.get("reward", {}), d.get("perturb", {})
    entry = {"lam_p": reward.get("lam_p_regrasp"), "lam_r": reward.get("lam_r_regrasp"), "perturb_prob": perturb.get("prob_regrasp")}
    if "skill_overrides" in d or all(v is None for v in entry.values()):
        return d
    return dict(d, skill_overrides={d.get("regrasp_skill", "regrasp"): entry})


def from_dict(cls, d: dict):
    """Rebuild a (nested) config dataclass from :func:`to_dict` output (fields missing from ``d`` get their default,
    or, where the default changed since, the old one: :data:`LEGACY_DEFAULTS`; an old config's Regrasp fields become
    its ``skill_overrides``)."""
    if cls is EnvConfig:
        d = _legacy_skill_overrides(d)
    kwargs = dict(LEGACY_DEFAULTS.get(cls.__name__, {}))
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name not in d:
            continue
        v = d[f.name]
        value_type = typing.get_args(hints[f.name])[-1] if typing.get_origin(hints[f.name]) is dict else None
        if dataclasses.is_dataclass(value_type):
            v = {k: from_dict(value_type, x) for k, x in v.items()}
        elif dataclasses.is_dataclass(f.default_factory if f.default_factory is not dataclasses.MISSING else None):
            v = from_dict(f.default_factory, v)
        elif f.default_factory is not dataclasses.MISSING and isinstance(v, dict):
            v = from_dict(f.default_factory, v)
        elif isinstance(f.default, tuple) and isinstance(v, list):
            v = tuple(v)
        kwargs[f.name] = v
    return cls(**kwargs)
