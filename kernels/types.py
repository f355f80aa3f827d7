"""The typed structures the launch wrappers take (mujoco_warp's ``Model`` / ``Data`` split).

* :class:`MdpModel`: what stays fixed over a run: sizes, joint limits, keypoints, shape tables, the per-clip tables
  of the skills' reward weights and perturbations, and the scalar settings of action, reward, termination and
  perturbation. Per-world randomised values (``obj_scale``, ``obj_mass``, ``obj_friction``) have leading dim
  world_count or 1 (batched-or-shared) and are rewritten in place between iterations, never replaced.
* :class:`MdpData`: the per-world buffers the stages read and write (episode bookkeeping, contacts, reward, done,
  observations) and the sampling state (clip CDF, per-clip reward sums, curriculum scale).
* :class:`Reference`: the clip bank on the device (all clips' frames concatenated).

The physics state (Newton's ``State`` / ``Control`` / contacts) is passed to the wrappers as it is, since the env
swaps its two states every substep. ``TrackingEnv`` builds the three structures once; the wrappers read only their
arguments, so a test or benchmark can build them without an env.
"""

import dataclasses

import warp as wp


@dataclasses.dataclass
class MdpModel:
    """Static per-run arrays and scalars of the MDP."""

    num_envs: int
    bodies_per_world: int
    coords_per_world: int
    """``joint_q`` entries per world: wrist 6 + fingers D + object 7."""
    dofs_per_world: int
    """``joint_qd`` entries per world: wrist 6 + fingers D + object 6."""
    num_fingers: int
    num_tips: int
    obj_body: int
    """The object's body index within a world (the hand's bodies come first)."""
    fps: float
    """Policy steps per second [Hz]."""
    seed: int
    episode_length: int
    """Policy steps per episode."""
    finger_lower: wp.array
    """[D] finger joint lower limits [rad]."""
    finger_upper: wp.array
    """[D] finger joint upper limits [rad]."""
    kp_body: wp.array
    """[K] body of each hand keypoint."""
    kp_offset: wp.array
    """[K] vec3 keypoint offset in its body frame [m]."""
    obj_kp: wp.array
    """[M] vec3 object keypoints at nominal scale, body frame [m] ([P, M]: one row per slot of the world pattern)."""
    obj_kp_sum: object
    """Σ p_m of ``obj_kp`` (wp.vec3, or [P] vec3 array)."""
    obj_kp_m2: object
    """Σ p_m p_mᵀ of ``obj_kp`` (wp.mat33, or [P] mat33 array)."""
    obj_support: wp.array
    """[K] vec4 collision points with radii at nominal scale, body frame [m] ([P, K] per slot)."""
    obj_scale: wp.array
    """[N] object scale per world."""
    obj_mass: wp.array
    """[N] object mass per world [kg]."""
    obj_friction: wp.array
    """[N] mean friction of each world's object shapes."""
    shape_tip: wp.array
    """[S] fingertip index of each shape (-1: none)."""
    shape_role: wp.array
    """[S] 1 hand, 2 object, 0 other (ground)."""
    shape_world: wp.array
    """[S] world of each shape (-1 global)."""
    articulation_world: wp.array
    """[A] world of each articulation."""
    # action
    wrist_pos_scale: float
    """Wrist translation per step at action 1 [m]."""
    wrist_rot_scale: float
    """Wrist rotation per step at action 1 [rad]."""
    wrist_mode: int
    """0 incremental, 1 incremental plus the reference's step, 2 around the reference (kernels/action.py)."""
    finger_residual: float
    """> 0: finger actions are residuals of this scale around the reference's next target [rad]."""
    wrist_velocity_target: bool
    wrist_velocity_max_accel: float
    """[m/s²]"""
    wrist_velocity_max_ang_accel: float
    """[rad/s²]"""
    open_loop_fingers: str
    """Open-Loop's finger targets: "target" (``Reference.finger_target``) or "kinematic" (``Reference.finger_q``)."""
    # contacts
    contact_force_threshold: float
    """A contact row counts above this force [N]."""
    # reward and termination
    reward_lambda: wp.array
    """[NUM_TERMS] λ of each reward term, in ``kernels.reward.TERM_NAMES`` order."""
    interact_boost: float
    interact_d0: float
    """[m]"""
    error_form: int
    contact_form: int
    success_op: float
    """[m]"""
    success_h: float
    """[m]"""
    success_or: float
    """[rad]"""
    fail_op: float
    """[m]"""
    fail_h: float
    """[m]"""
    min_steps_before_fail: int
    max_body_speed: float
    """[m/s]"""
    # perturbations
    push_prob: float
    amp_dof: float
    """[rad]"""
    amp_dof_vel: float
    """[rad/s]"""
    amp_obj_vel: float
    """[m/s]"""
    amp_obj_rot: float
    """[rad]"""
    amp_obj_pos_free: float
    """[m]"""
    amp_obj_pos_contact: float
    """[m]"""
    # per-clip tables (from each clip's skill)
    clip_lam_p: wp.array
    """[C] λ_p of each clip."""
    clip_lam_r: wp.array
    """[C] λ_r of each clip."""
    clip_perturb_prob: wp.array
    """[C] reset perturbation probability."""
    clip_wrist_amp_pos: wp.array
    """[C] wrist start position noise [m] (0: none)."""
    clip_wrist_amp_rot: wp.array
    """[C] wrist start rotation noise [rad]."""
    clip_push_force: wp.array
    """[C] largest push on the object [N] (0: no pushes)."""
    # observations
    obs_mode: str = "hot"
    """The observation mode (``kernels.observations.OBS_MODES``)."""


@dataclasses.dataclass
class MdpData:
    """Per-world buffers of the MDP (N worlds, K hand keypoints, F fingertips, C clips)."""

    actions: wp.array
    """[N, 6 + D] policy actions in [-1, 1]."""
    obs: wp.array
    """[O, N] policy observation (feature-major)."""
    privileged: wp.array
    """[P, N] the critic's extra terms (feature-major)."""
    reward: wp.array
    reward_terms: wp.array
    """[N, NUM_TERMS]"""
    metrics: wp.array
    """[N, len(METRIC_NAMES)]"""
    kp_err: wp.array
    """[N, K] vec3 reward scratch: hand keypoint errors."""
    kp_dmin2: wp.array
    """[N, K] reward scratch: squared distance to the closest reference object keypoint."""
    frame_success: wp.array
    failed: wp.array
    done: wp.array
    time_out: wp.array
    nonfinite: wp.array
    nonfinite_count: wp.array
    overflow_count: wp.array
    overflow_bits: wp.array
    step_counter: wp.array
    """[1] resets so far: the RNG counter of the reset and push streams."""
    force_clip: wp.array
    """[N] clip a reset takes (-1: sampled)."""
    force_frame: wp.array
    """[N] start frame a reset takes (-1: sampled)."""
    articulation_mask: wp.array
    tip_force: wp.array
    """[N, F] vec3 [N]"""
    tip_contact: wp.array
    hand_contact: wp.array
    push_force: wp.array
    """[N] vec3 this step's push on the object [N]."""
    wrist_target_pos: wp.array
    wrist_target_quat: wp.array
    env_clip: wp.array
    env_frame: wp.array
    env_first: wp.array
    env_last: wp.array
    env_step: wp.array
    env_phase: wp.array
    lam_p: wp.array
    """[N] λ_p of each world's clip."""
    lam_r: wp.array
    clip_cdf: wp.array
    """[C] clip sampling CDF ([P, C]: one row per slot of the world pattern)."""
    clip_reward_sum: wp.array
    clip_reward_count: wp.array
    perturb_scale: wp.array
    """[1] curriculum multiplier on perturbations."""


@dataclasses.dataclass
class Reference:
    """Reference clips on the device (T frames of all clips concatenated, C clips)."""

    wrist_pos: wp.array
    """[T] vec3 [m]"""
    wrist_quat: wp.array
    """[T] quat (xyzw)"""
    finger_q: wp.array
    """[T, D] where the reference fingers are (reset state, finger reward term) [rad]."""
    finger_target: wp.array
    """[T, D] the finger PD targets that produce them (Open-Loop's command, the policy's finger goal) [rad]."""
    keypoints: wp.array
    """[T, K] vec3 hand keypoints [m]."""
    obj_pos: wp.array
    obj_quat: wp.array
    contact: wp.array
    """[T, F] fingertip contact labels."""
    clip_start: wp.array
    """[C] first frame of each clip."""
    clip_len: wp.array
    """[C] frames of each clip."""
