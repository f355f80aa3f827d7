"""The typed structures the launch wrappers take (mujoco_warp's ``Model`` / ``Data`` split).

* :class:`MdpModel`: what stays fixed over a run: sizes, joint limits, keypoints, shape tables, the per-clip tables
  of the skills' reward weights and perturbations, and the scalar settings of action, reward, termination and
  perturbation. Per-world randomised values (``obj_scale``, ``obj_mass``, ``obj_friction``) have leading dim
  world_count or 1 (batched-or-shared) and are rewritten in place between iterations, never replaced.
* :class:`MdpData`: the per-world buffers the stages read and write (episode bookkeeping, contacts, reward, done,
  observations) and the sampling state (clip CDF, per-clip reward sums, curriculum scale).
* :class:`Reference`: the clip bank on the device (all clips' frames concatenated).

Each structure carries its kernel side, ``.struct``: a ``@wp.struct`` (:data:`ModelStruct`, :data:`DataStruct`,
:data:`ReferenceStruct`) of the fields whose annotation is a Warp scalar or typed array, passed to a kernel as one
argument. The fields whose type depends on the object count (``obj_kp``, its moments, ``obj_support``, ``clip_cdf``:
[M] or [P, M]) and the host-side settings stay out of it and are passed apart. Assigning a field after construction
(a replaced reference array, a new seed) assigns it in ``.struct`` too; a struct is captured by value at launch, so a
CUDA graph captured before such an assignment is captured again (``TrackingEnv`` drops its graphs there).

The physics state (Newton's ``State`` / ``Control`` / contacts) is passed to the wrappers as it is, since the env
swaps its two states every substep; a kernel gets its arrays as one :data:`PhysicsStruct` (:func:`physics`), built at
each launch. ``TrackingEnv`` builds the three structures once; the wrappers read only their
arguments, so a test or benchmark can build them (or only their structs, :func:`make_struct`) without an env.
"""

import dataclasses

import numpy as np
import warp as wp


def _kernel_fields(cls) -> dict:
    """The fields of dataclass ``cls`` a kernel can take: Warp scalars (int, float) and arrays of a given dtype."""
    return {f.name: f.type for f in dataclasses.fields(cls) if f.type in (int, float) or wp.types.is_array(f.type)}


def _with_struct(cls):
    """Give dataclass ``cls`` its ``@wp.struct`` of :func:`_kernel_fields` as ``cls.Struct``."""
    ann = _kernel_fields(cls)
    doc = f"The kernel side of :class:`{cls.__name__}` (one kernel argument)."
    cls.Struct = wp.struct(type(cls.__name__ + "Struct", (), {"__annotations__": ann, "__module__": cls.__module__, "__doc__": doc}))
    return cls


class _StructMirror:
    """Keeps ``self.struct`` (an instance of ``type(self).Struct``) equal to the fields it holds."""

    def __post_init__(self):
        st = self.Struct()
        for name in self.Struct.vars:
            setattr(st, name, getattr(self, name))
        object.__setattr__(self, "struct", st)

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)
        st = self.__dict__.get("struct")
        if st is not None and name in self.Struct.vars:
            setattr(st, name, value)


def make_struct(struct_type, device=None, **values):
    """A ``struct_type`` instance (e.g. :data:`ModelStruct`) holding ``values``: Warp arrays and scalars as they are,
    other arrays (NumPy, lists) uploaded to ``device`` with the field's dtype; fields not given (or None) stay null (0)."""
    st = struct_type()
    for name, v in values.items():
        t = struct_type.vars[name].type
        if v is None:
            continue
        if wp.types.is_array(t) and not isinstance(v, wp.array):
            v = wp.array(np.asarray(v), dtype=t.dtype, device=device)
        setattr(st, name, v)
    return st


@_with_struct
@dataclasses.dataclass
class MdpModel(_StructMirror):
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
    first_frame_prob: float
    """Share of the drawn start frames that are the clip's first (:attr:`hot_warp.config.EnvConfig.first_frame_prob`)."""
    finger_lower: wp.array[float]
    """[D] finger joint lower limits [rad]."""
    finger_upper: wp.array[float]
    """[D] finger joint upper limits [rad]."""
    kp_body: wp.array[int]
    """[K] body of each hand keypoint."""
    kp_offset: wp.array[wp.vec3]
    """[K] vec3 keypoint offset in its body frame [m]."""
    obj_kp: wp.array
    """[M] vec3 object keypoints at nominal scale, body frame [m] ([P, M]: one row per slot of the world pattern)."""
    obj_kp_sum: object
    """Σ p_m of ``obj_kp`` (wp.vec3, or [P] vec3 array)."""
    obj_kp_m2: object
    """Σ p_m p_mᵀ of ``obj_kp`` (wp.mat33, or [P] mat33 array)."""
    obj_support: wp.array
    """[K] vec4 collision points with radii at nominal scale, body frame [m] ([P, K] per slot)."""
    obj_scale: wp.array[float]
    """[N] object scale per world."""
    obj_mass: wp.array[float]
    """[N] object mass per world [kg]."""
    obj_friction: wp.array[float]
    """[N] mean friction of each world's object shapes."""
    shape_tip: wp.array[int]
    """[S] fingertip index of each shape (-1: none)."""
    shape_role: wp.array[int]
    """[S] 1 hand, 2 object, 0 other (ground)."""
    shape_world: wp.array[int]
    """[S] world of each shape (-1 global)."""
    articulation_world: wp.array[int]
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
    reward_lambda: wp.array[float]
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
    fail_or: float
    """[rad]"""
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
    clip_lam_p: wp.array[float]
    """[C] λ_p of each clip."""
    clip_lam_r: wp.array[float]
    """[C] λ_r of each clip."""
    clip_perturb_prob: wp.array[float]
    """[C] reset perturbation probability."""
    clip_wrist_amp_pos: wp.array[float]
    """[C] wrist start position noise [m] (0: none)."""
    clip_wrist_amp_rot: wp.array[float]
    """[C] wrist start rotation noise [rad]."""
    clip_push_force: wp.array[float]
    """[C] largest push on the object [N] (0: no pushes)."""
    # observations
    obs_mode: str = "hot"
    """The observation mode (``kernels.observations.OBS_MODES``)."""
    push_held_only: int = 0
    """1: pushes only while the reference holds the object (two or more fingertip contact labels at the world's
    frame; the recovery measurement's env, so that a dropped object is not pushed on the table); 0: on every frame."""
    substeps: int = 1
    """Physics steps per policy step (:attr:`hot_warp.config.EnvConfig.substeps`): the reset's start velocity of a
    flying object is corrected for the integrator by its step 1 / (fps · substeps)."""


@_with_struct
@dataclasses.dataclass
class MdpData(_StructMirror):
    """Per-world buffers of the MDP (N worlds, K hand keypoints, F fingertips, C clips)."""

    actions: wp.array2d[float]
    """[N, 6 + D] policy actions in [-1, 1]."""
    obs: wp.array2d[float]
    """[O, N] policy observation (feature-major)."""
    privileged: wp.array2d[float]
    """[P, N] the critic's extra terms (feature-major)."""
    reward: wp.array[float]
    """[N] this step's reward, the product of the terms."""
    reward_terms: wp.array2d[float]
    """[N, NUM_TERMS]"""
    metrics: wp.array2d[float]
    """[N, len(METRIC_NAMES)]"""
    kp_err: wp.array2d[wp.vec3]
    """[N, K] vec3 reward scratch: hand keypoint errors."""
    kp_dmin2: wp.array2d[float]
    """[N, K] reward scratch: squared distance to the closest reference object keypoint."""
    frame_success: wp.array[int]
    """[N] 1 where this frame meets the success thresholds."""
    failed: wp.array[int]
    """[N] 1 where the tracking error passed a failure threshold."""
    done: wp.array[int]
    """[N] 1 where the episode ends this step (failure, end of the window, non-finite state)."""
    time_out: wp.array[int]
    """[N] 1 where the episode reached its last frame."""
    nonfinite: wp.array[int]
    """[N] 1 non-finite state, 2 a body faster than ``MdpModel.max_body_speed``, 0 fine."""
    nonfinite_count: wp.array[int]
    """[1] worlds reset for a non-finite or too fast state so far."""
    overflow_count: wp.array[int]
    """[1] world-substeps that overflowed a solver capacity so far."""
    overflow_bits: wp.array[int]
    """[32] those counts per bit of the solver's overflow mask."""
    step_counter: wp.array[int]
    """[1] resets so far: the RNG counter of the reset and push streams."""
    force_clip: wp.array[int]
    """[N] clip a reset takes (-1: sampled)."""
    force_frame: wp.array[int]
    """[N] start frame a reset takes (-1: sampled)."""
    articulation_mask: wp.array[bool]
    """[A] articulations of the worlds reset this step (forward kinematics mask)."""
    tip_force: wp.array2d[wp.vec3]
    """[N, F] vec3 [N]"""
    tip_contact: wp.array2d[int]
    """[N, F] 1 where a fingertip touches the object."""
    hand_contact: wp.array[int]
    """[N] 1 where any hand shape touches the object."""
    push_force: wp.array[wp.vec3]
    """[N] vec3 this step's push on the object [N]."""
    push_off: wp.array[int]
    """[N] 1: no more pushes on this world (the recovery measurement stops them at a world's first drop)."""
    wrist_target_pos: wp.array[wp.vec3]
    """[N] the accumulated wrist PD target position [m]."""
    wrist_target_quat: wp.array[wp.quat]
    """[N] the accumulated wrist PD target rotation (xyzw)."""
    env_clip: wp.array[int]
    """[N] the clip each world tracks."""
    env_frame: wp.array[int]
    """[N] its current reference frame (an index into the bank's frames)."""
    env_first: wp.array[int]
    """[N] the episode's first frame."""
    env_last: wp.array[int]
    """[N] the episode's last frame."""
    env_step: wp.array[int]
    """[N] policy steps since the reset."""
    env_phase: wp.array[float]
    """[N] progress through the episode window, 0 to 1."""
    lam_p: wp.array[float]
    """[N] λ_p of each world's clip."""
    lam_r: wp.array[float]
    """[N] λ_r of each world's clip."""
    clip_cdf: wp.array
    """[C] clip sampling CDF ([P, C]: one row per slot of the world pattern)."""
    clip_reward_sum: wp.array[float]
    """[C] reward summed per clip since the sampler last read it (adaptive sampling)."""
    clip_reward_count: wp.array[float]
    """[C] steps summed per clip."""
    perturb_scale: wp.array[float]
    """[1] curriculum multiplier on perturbations."""


@_with_struct
@dataclasses.dataclass
class Reference(_StructMirror):
    """Reference clips on the device (T frames of all clips concatenated, C clips)."""

    wrist_pos: wp.array[wp.vec3]
    """[T] vec3 [m]"""
    wrist_quat: wp.array[wp.quat]
    """[T] quat (xyzw)"""
    finger_q: wp.array2d[float]
    """[T, D] where the reference fingers are (reset state, finger reward term) [rad]."""
    finger_target: wp.array2d[float]
    """[T, D] the finger PD targets that produce them (Open-Loop's command, the policy's finger goal) [rad]."""
    keypoints: wp.array2d[wp.vec3]
    """[T, K] vec3 hand keypoints [m]."""
    obj_pos: wp.array[wp.vec3]
    """[T] vec3 [m]"""
    obj_quat: wp.array[wp.quat]
    """[T] quat (xyzw)"""
    contact: wp.array2d[int]
    """[T, F] fingertip contact labels."""
    clip_start: wp.array[int]
    """[C] first frame of each clip."""
    clip_len: wp.array[int]
    """[C] frames of each clip."""


@wp.struct
class PhysicsStruct:
    """The arrays of Newton's ``State`` and ``Control`` the kernels read and write, flat over the worlds."""

    body_q: wp.array[wp.transform]
    body_qd: wp.array[wp.spatial_vector]
    body_f: wp.array[wp.spatial_vector]
    joint_q: wp.array[float]
    joint_qd: wp.array[float]
    joint_target_q: wp.array[float]
    joint_target_qd: wp.array[float]


def physics(state, control=None) -> PhysicsStruct:
    """``state``'s (a Newton ``State``) and ``control``'s (a ``Control``) arrays as one kernel argument, built at each
    launch: the env swaps its two states every substep."""
    sim = PhysicsStruct()
    for name in ("body_q", "body_qd", "body_f", "joint_q", "joint_qd"):
        setattr(sim, name, getattr(state, name))
    if control is not None:
        sim.joint_target_q = control.joint_target_q
        sim.joint_target_qd = control.joint_target_qd
    return sim


ModelStruct = MdpModel.Struct
DataStruct = MdpData.Struct
ReferenceStruct = Reference.Struct
