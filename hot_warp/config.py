"""Typed configuration of the tracking environment (defaults follow the paper's hyperparameter table)."""

from __future__ import annotations

import dataclasses
import math

from .constants import WRIST_ARMATURE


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
    ls_iterations: int = 20
    """Line-search iterations."""
    njmax: int = 400
    """Constraint rows per world (overflow is detected and reported)."""
    nconmax: int | None = None
    """Contacts per world (overflow is detected and reported). ``None``: max(200, 3 × the world's collision shape
    pairs) — MANO/bottle 89 pairs → 267 (~124 contacts measured; grasps of the 4-piece bottle overflowed 120);
    Allegro 109 → 327 and Shadow 159 → 477, whose mesh links make ~231 / ~238 narrowphase contacts per world on
    Grasp clips and overflowed the former fixed 200 in every world-step (session 7)."""
    use_mujoco_cpu: bool = False
    """MuJoCo C instead of MuJoCo-Warp (one world, debugging only)."""
    condim: int = 3
    """MuJoCo contact dimensionality of every shape: 3 = sliding friction only (MuJoCo's default), 4 adds torsional
    friction (Newton's ``mu_torsional``, 5 mm by default), 6 adds rolling friction too."""
    contact_gap: float = 0.01
    """Band beyond touching in which MuJoCo still reports (inactive, force-free) contacts [m] (every shape's Newton
    ``gap``, which becomes MuJoCo's geom gap). Newton's default 0.1 m made ~80 contacts per world on Move clips
    against ~20 that carry force; 0.01 m gives the same physics (same constraint rows and trajectories) with a
    quarter of the contacts (session 12, CPU)."""
    noslip_iterations: int = 0
    """MuJoCo's noslip post-solver iterations (0 = off): re-solves the friction forces without the soft-constraint
    regularisation that lets a squeezed object creep under a sustained tangential load."""
    wrist_armature: float | None = WRIST_ARMATURE
    """Armature of the wrist's three rotational DoFs [kg·m²] (:data:`hot_warp.constants.WRIST_ARMATURE`; ``None``: the
    hand asset's, 0 for every built-in hand). The wrist is a virtual 6-DoF drive with a light hand on it; without
    armature its rotational PD servo and a held object form a mode that a 120 Hz step integrates unstably, which spins
    a squeezed object out of the grip as soon as the wrist turns (docs/design.md, "Wrist armature")."""


@dataclasses.dataclass
class ActionConfig:
    wrist_pos_scale: float = 0.02
    """Wrist translation per step at action 1 [m] (``hot_warp.train``'s gpu and cpu presets use 0.005: see
    ``hot_warp.train._WRIST_SCALES``)."""
    wrist_rot_scale: float = 0.1
    """Wrist rotation per step at action 1 [rad] (the gpu and cpu presets use 0.025)."""
    wrist_around_reference: bool = False
    """The wrist target is the reference's next pose plus this step's action offset, not accumulated (overrides
    ``wrist_feedforward``; not in the paper): the fixed exploration noise then jitters the target without drifting it.
    Off: it does not help, the jitter is what drops the object (Open-Loop plus the noise on the wrist, Move, session 11:
    117 of 120 rollouts fail around the reference against 112 with the incremental target and 42 without noise,
    `bench/diag/squeeze_probe.py --noise 0.055 --noise-on wrist [--wrist-around-reference]`). A trained Place teacher
    with it (session 17, two seeds, CPU) keeps its wrist on the reference: E_h 0.91–1.05 → 0.41–0.44 cm, SR 93.1–95.9% →
    88.4–92.4%; the accumulated target drifts ahead of the motion instead (`bench/diag/wrist_target_offset.py`,
    docs/status.md)."""
    wrist_velocity_target: bool = False
    """The wrist drive's velocity target is the reference wrist's velocity over the step (not in the paper; off = the
    paper's position-only PD, whose damping pulls towards rest: a steady lag of kd/ke = 40 ms for the MANO wrist, 12 cm
    at 3 m/s). Applies to the policy and the Open-Loop baseline alike (kernels/action.py). At a steady 1.5 m/s the
    Open-Loop wrist then leads by 1.8 cm (about the half frame that the step's target, the next frame's pose, leads
    by) instead of lagging by 4.2 cm (`python bench/diag/wrist_lag_probe.py`, CPU). Off because it costs the learned
    policy: a CPU Place teacher drops from 93.1% to 82.9% SR with it (training seed 1: 95.9% to 90.5%; Open-Loop
    81.0% / 79.3%, same clips; `[SEED=1] bash bench/diag/velocity_target_ab.sh place`, docs/status.md session 16)."""
    wrist_velocity_max_accel: float = 20.0
    """With ``wrist_velocity_target``: a reference step whose velocity differs from a neighbouring step's by more than
    this [m/s^2] is a jump between keyframes and gets no velocity target (the drive damps towards rest there). The
    smooth skills stay under 12 m/s^2, Regrasp's keyframe jumps reach 17-330 (`python bench/diag/ref_wrist_accel.py
    DATA_SPLIT`)."""
    wrist_velocity_max_ang_accel: float = 50.0
    """The same limit for the angular velocity [rad/s^2]: smooth skills stay under 21, Regrasp's jumps start at 235."""
    wrist_feedforward: bool = False
    """Add the reference's frame-to-frame wrist motion to the accumulated target (not in the paper; off = paper)."""
    finger_residual: float = 0.0
    """> 0: finger actions are residuals of this scale [rad at action 1] around the reference's next PD target
    instead of absolute targets over the joint range (not in the paper; 0 = paper). With ``wrist_feedforward`` the
    zero action is the Open-Loop controller, so a zero-initialised actor starts from it (``hot_warp.train
    --residual-to-reference``)."""


@dataclasses.dataclass
class RewardConfig:
    """λ of each sub-reward ``exp(-λ e)`` (paper Table: p 20, r 20, wp 20, wr 20, op 50, or 50, interact 20, contact 5)."""

    lam_p: float = 20.0
    lam_r: float = 20.0
    lam_p_regrasp: float = 200.0
    lam_r_regrasp: float = 200.0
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
    """How the errors are measured (kernels/reward.py): "hand" (RMS distances in metres, quaternion-component MSE for
    rotations: every term sensitive at hand scale) or "squared" (squared SI units, as in SkillMimic's public code, the
    default before session 10). The paper gives the λ but not the units. On Move, from the Open-Loop start, 284 CPU
    PPO iterations took SR to 61.6% with "squared" and 81.2% with "hand" (Open-Loop 80.2%;
    ``bash bench/diag/reward_form_ab.sh``, docs/status.md session 10)."""
    contact_form: str = "tips"
    """What r_contact compares (kernels/reward.py): "tips" (the share of fingertips whose contact differs from its
    label) or "hand" (frame-wise: does the hand touch the object where any tip is labelled in contact)."""


@dataclasses.dataclass
class TerminationConfig:
    success_obj_pos: float = 0.05
    """A frame succeeds when the object position error is below this [m] ..."""
    success_hand: float = 0.05
    """... and the hand MPJPE is below this [m] ..."""
    success_obj_rot: float = math.radians(30.0)
    """... and the object rotation error is below this (30°) [rad]. Added in session 14: without it Open-Loop Rotate
    scored 100% SR while the bottle, never turned, was 64° off. The paper does not give its thresholds, but its
    Open-Loop Rotate row (SR 0.0% with E_op 1.31 cm and E_h 0.99 cm, E_or 72.6°) is only possible with one on the
    orientation; 30° is our choice."""
    fail_obj_pos: float = 0.10
    """Episode ends (tracking failure) when the object position error exceeds this [m] ..."""
    fail_hand: float = 0.10
    """... or the hand MPJPE exceeds this [m]."""
    min_steps_before_fail: int = 2
    """Failure is not checked in the first steps after a reset."""
    max_body_speed: float = 50.0
    """A body faster than this [m/s] counts as a blown-up (non-finite) world and is reset."""


@dataclasses.dataclass
class PerturbConfig:
    """Initial-state perturbations (paper Table): probability 0.3 (0.5 for Regrasp), amplitudes below."""

    prob: float = 0.3
    prob_regrasp: float = 0.5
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
    push_skills: tuple[str, ...] = ("move",)
    """Skills whose clips get pushes."""
    amp_wrist_pos: float = 0.02
    """Wrist start position noise on ``wrist_skills``, U(±amp) per axis [m] (the official release's value)."""
    amp_wrist_rot: float = math.pi / 12
    """Wrist start rotation noise on ``wrist_skills``: angle U(±amp) about a random wrist-frame axis, π/12 [rad]."""
    wrist_skills: tuple[str, ...] = ("regrasp",)
    """Skills whose perturbed resets also offset the wrist and its PD target (paper: large wrist reconfiguration)."""


@dataclasses.dataclass
class EnvConfig:
    hand: str = "mano"
    obj: str = "bottle"
    num_envs: int = 16
    device: str = "cpu"
    episode_length: int = 60
    """Policy steps per episode (paper: 60)."""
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
    regrasp_skill: str = "regrasp"


def to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


LEGACY_DEFAULTS = {"RewardConfig": {"error_form": "squared"}, "PerturbConfig": {"wrist_skills": ()}}
"""Fields whose default changed: a saved config without the field was written under the old default (session 10
moved the reward to hand-scale errors; a config without ``wrist_skills`` was trained without wrist noise at reset), so a
resumed or re-evaluated run keeps the reward and perturbations it trained with."""


def from_dict(cls, d: dict):
    """Rebuild a (nested) config dataclass from :func:`to_dict` output (fields missing from ``d`` get their default,
    or, where the default changed since, the old one: :data:`LEGACY_DEFAULTS`)."""
    kwargs = dict(LEGACY_DEFAULTS.get(cls.__name__, {}))
    for f in dataclasses.fields(cls):
        if f.name not in d:
            continue
        v = d[f.name]
        if dataclasses.is_dataclass(f.default_factory if f.default_factory is not dataclasses.MISSING else None):
            v = from_dict(f.default_factory, v)
        elif f.default_factory is not dataclasses.MISSING and isinstance(v, dict):
            v = from_dict(f.default_factory, v)
        elif isinstance(f.default, tuple) and isinstance(v, list):
            v = tuple(v)
        kwargs[f.name] = v
    return cls(**kwargs)
