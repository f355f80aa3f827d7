"""Wrist-local observations (policy and privileged critic groups), one thread per world, feature-major buffers.

Everything positional except the global wrist position is expressed in the current wrist frame, as the paper's
HOT does: rotating or translating the whole world leaves every entry but ``wrist_pos``/``wrist_rot`` unchanged.
The last policy terms, ``wrist_target_pos``/``wrist_target_rot`` (the accumulated wrist PD target relative to the
current wrist), are not in the paper's list: the residual wrist action adds to that target, so without it the
action that reaches a given pose is not a function of the observation.
Rotations are encoded as the first two columns of their matrix (6D). The layout is :func:`obs_layout`.
The critic's input is the policy observation followed by the privileged terms; the kernel writes the two groups
into separate buffers (``obs`` [N, O], ``privileged`` [N, P]) and rsl-rl concatenates them (``obs_groups``), so the
policy part is written once.

The env's buffers are feature-major, ``obs`` [O, N] and ``privileged`` [P, N], so that the 32 threads of a warp
(32 worlds) store each entry to 32 consecutive addresses; torch sees them as [N, O] / [N, P] (transposed views,
``TrackingEnv.torch``); the transpose moves into the first torch copy (the rsl-rl adapter's snapshot). The row-major
one-thread-per-(world, item) variant :data:`compute_observations_rows_kernel` is kept for ``bench/run.py``, which
times both (docs/experiments/kernel-microbenchmarks.md).
``goal_finger_q`` is the reference's ``finger_target`` (the PD targets that produce its finger pose; beyond the pose
where a held grasp squeezes), the same command Open-Loop sends: the finger action is an absolute PD target.
"""

import warp as wp

from .math import make_slot_readers, quat_to_6d
from .types import MdpData, MdpModel, Reference

wp.set_module_options({"enable_backward": False})

FORCE_SCALE = 0.1
"""Fingertip forces enter the observation in units of 10 N."""


OBS_MODES = ("hot", "world", "skillmimic", "dexgen")
"""Observation modes (``EnvConfig.obs_mode``): "hot" (the paper's HOT, wrist-local; the default), "world" (the same
terms in the world frame: HOT without localisation, the ablation), "skillmimic" (HOT's without the object keypoints:
the object's 6D pose and velocity, no shape), "dexgen" (no object state and no fingertip forces; the finger PD errors
``finger_pd_error`` = target - q instead). The critic's privileged terms are the same in every mode."""

DEXGEN_DROPPED = ("tip_force", "obj_pos", "obj_rot", "obj_linvel", "obj_angvel", "obj_keypoints", "goal_obj_pos", "goal_obj_rot")
"""The "dexgen" mode's policy terms removed from HOT's (everything that reads the object or its contacts)."""


def obs_layout(num_fingers: int, num_keypoints: int, num_finger_bodies: int, num_tips: int, num_obj_kp: int, mode: str = "hot"):
    """Ordered (name, size) pairs of the policy observation of ``mode`` (:data:`OBS_MODES`), then of the critic's
    extra terms."""
    if mode not in OBS_MODES:
        raise ValueError(f"observation mode must be one of {OBS_MODES}, got {mode!r}")
    policy = [
        ("wrist_pos", 3),
        ("wrist_rot", 6),
        ("finger_q", num_fingers),
        ("finger_qd", num_fingers),
        ("hand_keypoints", 3 * num_keypoints),
        ("finger_body_vel", 3 * num_finger_bodies),
        ("tip_force", 3 * num_tips),
        ("obj_pos", 3),
        ("obj_rot", 6),
        ("obj_linvel", 3),
        ("obj_angvel", 3),
        ("obj_keypoints", 3 * num_obj_kp),
        ("goal_wrist_rot", 6),
        ("goal_wrist_pos", 3),
        ("goal_wrist_vel", 3),
        ("goal_finger_q", num_fingers),
        ("goal_obj_pos", 3),
        ("goal_obj_rot", 6),
        ("wrist_target_pos", 3),
        ("wrist_target_rot", 6),
    ]
    critic_extra = [
        ("ref_contact", num_tips),
        ("sim_contact", num_tips),
        ("obj_scale", 1),
        ("obj_mass", 1),
        ("obj_friction", 1),
        ("phase", 1),
    ]
    if mode == "skillmimic":
        policy = [e for e in policy if e[0] != "obj_keypoints"]
    elif mode == "dexgen":
        policy = [e for e in policy if e[0] not in DEXGEN_DROPPED]
        k = [name for name, _ in policy].index("finger_qd") + 1
        policy.insert(k, ("finger_pd_error", num_fingers))
    return policy, critic_extra


def _make_writers(feature_major: bool):
    """Writers of entry ``i`` of world ``w``: rows ``obs[w, i]`` (``feature_major=False``) or columns ``obs[i, w]``
    (the env's layout)."""

    @wp.func
    def put1(out: wp.array2d[float], w: int, i: int, v: float) -> int:
        """Write ``v`` at entry ``i`` of world ``w``; returns the next entry."""
        if wp.static(feature_major):
            out[i, w] = v
        else:
            out[w, i] = v
        return i + 1

    @wp.func
    def put3(out: wp.array2d[float], w: int, i: int, v: wp.vec3) -> int:
        i = put1(out, w, i, v[0])
        i = put1(out, w, i, v[1])
        return put1(out, w, i, v[2])

    @wp.func
    def put6(out: wp.array2d[float], w: int, i: int, q: wp.quat) -> int:
        c0, c1 = quat_to_6d(q)
        i = put3(out, w, i, c0)
        return put3(out, w, i, c1)

    return put1, put3, put6


def _make_terms(feature_major: bool, multi_object: bool, mode: str):
    """The writers of the observation of ``mode`` (:data:`OBS_MODES`) in :func:`obs_layout`'s order, shared by HOT's
    kernel and the other modes': ``put_hand_joints`` (the wrist pose and the finger joints, from entry 0) and
    ``put_scene`` (every later term, then the critic's privileged terms); "dexgen"'s ``finger_pd_error`` goes between
    the two. ``put_scene`` expresses positions and directions in the frame ``fp``, ``fq_inv`` (its origin and inverse
    rotation: the wrist's, or the world's in mode "world"). ``feature_major`` and ``multi_object`` as in
    :func:`_make_observations_kernel`."""
    put1, put3, put6 = _make_writers(feature_major)
    slot_row, row_len, row_item = make_slot_readers(multi_object)
    ObjKp = wp.array2d[wp.vec3] if multi_object else wp.array[wp.vec3]
    see_object = mode != "dexgen"
    see_obj_kp = mode in ("hot", "world")

    @wp.func
    def put_hand_joints(
        obs: wp.array2d[float], w: int, wrist_p: wp.vec3, wrist_q: wp.quat, num_fingers: int, qo: int, do: int,
        joint_q: wp.array[float], joint_qd: wp.array[float],
    ) -> int:
        """Write wrist_pos, wrist_rot (world frame), finger_q, finger_qd of world ``w`` (its coordinates from ``qo``, its
        dofs from ``do``); returns the next entry."""
        i = put3(obs, w, 0, wrist_p)
        i = put6(obs, w, i, wrist_q)
        for k in range(num_fingers):
            i = put1(obs, w, i, joint_q[qo + 6 + k])
        for k in range(num_fingers):
            i = put1(obs, w, i, joint_qd[do + 6 + k])
        return i

    @wp.func
    def put_scene(
        # Frame, world, first entry:
        fp: wp.vec3, fq_inv: wp.quat, w: int, i: int,
        # Model:
        b0: int, num_fingers: int, kp_body: wp.array[int], kp_offset: wp.array[wp.vec3], tip_count: int, obj_body: int,
        obj_kp: ObjKp, fps: float,
        # Data in:
        body_q: wp.array[wp.transform], body_qd: wp.array[wp.spatial_vector], tip_force: wp.array2d[wp.vec3],
        tip_contact: wp.array2d[int], env_frame: wp.array[int], env_last: wp.array[int], env_phase: wp.array[float],
        obj_scale: wp.array[float], obj_mass: wp.array[float], obj_friction: wp.array[float],
        ref_wrist_pos: wp.array[wp.vec3], ref_wrist_quat: wp.array[wp.quat], ref_finger_q: wp.array2d[float],
        ref_obj_pos: wp.array[wp.vec3], ref_obj_quat: wp.array[wp.quat], ref_contact: wp.array2d[int],
        wrist_target_pos: wp.array[wp.vec3], wrist_target_quat: wp.array[wp.quat],
        # Data out:
        obs: wp.array2d[float], privileged: wp.array2d[float],
    ):
        """Write the terms after the finger joints from entry ``i`` of world ``w`` (its bodies from ``b0``), then the
        privileged terms."""
        for k in range(kp_body.shape[0]):
            x = wp.transform_point(body_q[b0 + kp_body[k]], kp_offset[k])
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, x - fp))
        for b in range(1, obj_body):
            v = wp.spatial_top(body_qd[b0 + b])
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, v))
        s = obj_scale[w % obj_scale.shape[0]]
        if wp.static(see_object):
            for f in range(tip_count):
                i = put3(obs, w, i, wp.quat_rotate(fq_inv, tip_force[w, f]) * FORCE_SCALE)
            obj = body_q[b0 + obj_body]
            op = wp.transform_get_translation(obj)
            oq = wp.transform_get_rotation(obj)
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, op - fp))
            i = put6(obs, w, i, fq_inv * oq)
            ov = body_qd[b0 + obj_body]
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, wp.spatial_top(ov)))
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, wp.spatial_bottom(ov)))
            if wp.static(see_obj_kp):
                row = slot_row(obj_kp, w)
                for k in range(row_len(obj_kp)):
                    x = wp.transform_point(obj, row_item(obj_kp, row, k) * s)
                    i = put3(obs, w, i, wp.quat_rotate(fq_inv, x - fp))
        # goal: the reference's next frame
        t = env_frame[w]
        n = wp.min(t + 1, env_last[w])
        i = put6(obs, w, i, fq_inv * ref_wrist_quat[n])
        i = put3(obs, w, i, wp.quat_rotate(fq_inv, ref_wrist_pos[n] - fp))
        i = put3(obs, w, i, wp.quat_rotate(fq_inv, (ref_wrist_pos[n] - ref_wrist_pos[t]) * fps))
        for k in range(num_fingers):
            i = put1(obs, w, i, ref_finger_q[n, k])
        if wp.static(see_object):
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, ref_obj_pos[n] - fp))
            i = put6(obs, w, i, fq_inv * ref_obj_quat[n])
        # the wrist's accumulated PD target (the residual action's own state, so the policy sees what it adds to)
        i = put3(obs, w, i, wp.quat_rotate(fq_inv, wrist_target_pos[w] - fp))
        i = put6(obs, w, i, fq_inv * wrist_target_quat[w])
        # the critic's privileged terms (its input is the policy observation followed by these), as in every mode
        j = int(0)
        for f in range(tip_count):
            j = put1(privileged, w, j, float(ref_contact[n, f]))
        for f in range(tip_count):
            j = put1(privileged, w, j, float(tip_contact[w, f]))
        j = put1(privileged, w, j, s)
        j = put1(privileged, w, j, obj_mass[w % obj_mass.shape[0]])
        j = put1(privileged, w, j, obj_friction[w % obj_friction.shape[0]])
        put1(privileged, w, j, env_phase[w])

    return put_hand_joints, put_scene


def _make_observations_kernel(feature_major: bool, multi_object: bool = False):
    """The observation kernel, one thread per world, writing rows ``obs[w, i]`` (``feature_major=False``) or columns
    ``obs[i, w]`` (``True``: consecutive threads write consecutive addresses, for the coalescing benchmark). With
    ``multi_object`` the object keypoints are ``obj_kp`` [P, M], one object per slot of the world pattern (world ``w``
    reads row ``w % P``), instead of [M] shared by every world."""
    put_hand_joints, put_scene = _make_terms(feature_major, multi_object, "hot")
    ObjKp = wp.array2d[wp.vec3] if multi_object else wp.array[wp.vec3]

    @wp.kernel(module="unique")
    def kernel(
        # Model:
        bodies_per_world: int,
        coords_per_world: int,
        dofs_per_world: int,
        num_fingers: int,
        kp_body: wp.array[int],
        kp_offset: wp.array[wp.vec3],
        tip_count: int,
        obj_body: int,
        obj_kp: ObjKp,
        fps: float,
        # Data in:
        body_q: wp.array[wp.transform],
        body_qd: wp.array[wp.spatial_vector],
        joint_q: wp.array[float],
        joint_qd: wp.array[float],
        tip_force: wp.array2d[wp.vec3],
        tip_contact: wp.array2d[int],
        env_frame: wp.array[int],
        env_last: wp.array[int],
        env_phase: wp.array[float],
        obj_scale: wp.array[float],
        obj_mass: wp.array[float],
        obj_friction: wp.array[float],
        ref_wrist_pos: wp.array[wp.vec3],
        ref_wrist_quat: wp.array[wp.quat],
        ref_finger_q: wp.array2d[float],
        ref_obj_pos: wp.array[wp.vec3],
        ref_obj_quat: wp.array[wp.quat],
        ref_contact: wp.array2d[int],
        wrist_target_pos: wp.array[wp.vec3],
        wrist_target_quat: wp.array[wp.quat],
        # Data out:
        obs: wp.array2d[float],
        privileged: wp.array2d[float],
    ):
        w = wp.tid()
        b0 = w * bodies_per_world
        wrist = body_q[b0]
        wp_ = wp.transform_get_translation(wrist)
        wq = wp.transform_get_rotation(wrist)
        i = put_hand_joints(obs, w, wp_, wq, num_fingers, w * coords_per_world, w * dofs_per_world, joint_q, joint_qd)
        put_scene(wp_, wp.quat_inverse(wq), w, i, b0, num_fingers, kp_body, kp_offset, tip_count, obj_body, obj_kp, fps,
                  body_q, body_qd, tip_force, tip_contact, env_frame, env_last, env_phase, obj_scale, obj_mass, obj_friction,
                  ref_wrist_pos, ref_wrist_quat, ref_finger_q, ref_obj_pos, ref_obj_quat, ref_contact,
                  wrist_target_pos, wrist_target_quat, obs, privileged)

    return kernel


def _make_mode_observations_kernel(mode: str, multi_object: bool = False):
    """The env's kernel for an observation mode other than "hot" (:data:`OBS_MODES`; feature-major ``obs`` [O, N]):
    HOT's terms (:func:`_make_terms`) in the frame of the mode (``world``: the world's, i.e. the identity, instead of
    the wrist's) and of its :func:`obs_layout` only; it also reads ``joint_target_q`` (the finger PD targets of
    "dexgen"'s ``finger_pd_error``), which HOT's own kernel, :data:`compute_observations_kernel`, does not take."""
    put1, _, _ = _make_writers(True)
    put_hand_joints, put_scene = _make_terms(True, multi_object, mode)
    ObjKp = wp.array2d[wp.vec3] if multi_object else wp.array[wp.vec3]
    world = mode == "world"
    pd_error = mode == "dexgen"

    @wp.kernel(module="unique")
    def kernel(
        # Model:
        bodies_per_world: int,
        coords_per_world: int,
        dofs_per_world: int,
        num_fingers: int,
        kp_body: wp.array[int],
        kp_offset: wp.array[wp.vec3],
        tip_count: int,
        obj_body: int,
        obj_kp: ObjKp,
        fps: float,
        # Data in:
        body_q: wp.array[wp.transform],
        body_qd: wp.array[wp.spatial_vector],
        joint_q: wp.array[float],
        joint_qd: wp.array[float],
        joint_target_q: wp.array[float],
        tip_force: wp.array2d[wp.vec3],
        tip_contact: wp.array2d[int],
        env_frame: wp.array[int],
        env_last: wp.array[int],
        env_phase: wp.array[float],
        obj_scale: wp.array[float],
        obj_mass: wp.array[float],
        obj_friction: wp.array[float],
        ref_wrist_pos: wp.array[wp.vec3],
        ref_wrist_quat: wp.array[wp.quat],
        ref_finger_q: wp.array2d[float],
        ref_obj_pos: wp.array[wp.vec3],
        ref_obj_quat: wp.array[wp.quat],
        ref_contact: wp.array2d[int],
        wrist_target_pos: wp.array[wp.vec3],
        wrist_target_quat: wp.array[wp.quat],
        # Data out:
        obs: wp.array2d[float],
        privileged: wp.array2d[float],
    ):
        w = wp.tid()
        b0 = w * bodies_per_world
        qo = w * coords_per_world
        wrist = body_q[b0]
        wp_ = wp.transform_get_translation(wrist)
        wq = wp.transform_get_rotation(wrist)
        # the frame the terms are expressed in: the wrist's (localised) or the world's
        fp = wp_
        fq_inv = wp.quat_inverse(wq)
        if wp.static(world):
            fp = wp.vec3(0.0)
            fq_inv = wp.quat_identity()
        i = put_hand_joints(obs, w, wp_, wq, num_fingers, qo, w * dofs_per_world, joint_q, joint_qd)
        if wp.static(pd_error):
            for k in range(num_fingers):
                i = put1(obs, w, i, joint_target_q[qo + 6 + k] - joint_q[qo + 6 + k])
        put_scene(fp, fq_inv, w, i, b0, num_fingers, kp_body, kp_offset, tip_count, obj_body, obj_kp, fps,
                  body_q, body_qd, tip_force, tip_contact, env_frame, env_last, env_phase, obj_scale, obj_mass, obj_friction,
                  ref_wrist_pos, ref_wrist_quat, ref_finger_q, ref_obj_pos, ref_obj_quat, ref_contact,
                  wrist_target_pos, wrist_target_quat, obs, privileged)

    return kernel


HEAD_ITEMS = 4
"""Per-world thread groups of :data:`compute_observations_rows_kernel` beside the per-element ones: wrist pose, object
pose and velocity, goal, wrist target with the critic's per-world scalars."""


def obs_items(num_fingers: int, num_keypoints: int, num_finger_bodies: int, num_tips: int, num_obj_kp: int) -> int:
    """Threads per world of :data:`compute_observations_rows_kernel` (its launch is ``(N, obs_items(...))``; the arguments
    are :func:`obs_layout`'s)."""
    return num_fingers + num_keypoints + num_finger_bodies + num_tips + num_obj_kp + HEAD_ITEMS


_put1, _put3, _put6 = _make_writers(False)


@wp.kernel
def compute_observations_rows_kernel(
    # Model:
    bodies_per_world: int,
    coords_per_world: int,
    dofs_per_world: int,
    num_fingers: int,
    kp_body: wp.array[int],
    kp_offset: wp.array[wp.vec3],
    tip_count: int,
    obj_body: int,
    obj_kp: wp.array[wp.vec3],
    fps: float,
    # Data in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    tip_force: wp.array2d[wp.vec3],
    tip_contact: wp.array2d[int],
    env_frame: wp.array[int],
    env_last: wp.array[int],
    env_phase: wp.array[float],
    obj_scale: wp.array[float],
    obj_mass: wp.array[float],
    obj_friction: wp.array[float],
    ref_wrist_pos: wp.array[wp.vec3],
    ref_wrist_quat: wp.array[wp.quat],
    ref_finger_q: wp.array2d[float],
    ref_obj_pos: wp.array[wp.vec3],
    ref_obj_quat: wp.array[wp.quat],
    ref_contact: wp.array2d[int],
    wrist_target_pos: wp.array[wp.vec3],
    wrist_target_quat: wp.array[wp.quat],
    # Data out:
    obs: wp.array2d[float],
    privileged: wp.array2d[float],
):
    # bench only (bench/run.py: compute_observations_rows); the env runs compute_observations_kernel.
    # (world, item), row-major [N, O] / [N, P] buffers: item = a finger, a hand keypoint, a finger body, a fingertip,
    # an object keypoint, then HEAD_ITEMS per-world groups; consecutive threads write neighbouring entries of one row
    # instead of entries a row apart. Each thread writes its entries at their obs_layout offsets, computed as the
    # one-thread-per-world kernel computes them (same values, bit for bit)
    w, item = wp.tid()
    nk = kp_body.shape[0]
    nb = obj_body - 1
    nm = obj_kp.shape[0]
    b0 = w * bodies_per_world
    wrist = body_q[b0]
    wp_ = wp.transform_get_translation(wrist)
    wq = wp.transform_get_rotation(wrist)
    wq_inv = wp.quat_inverse(wq)
    t = env_frame[w]
    n = wp.min(t + 1, env_last[w])
    # obs_layout's offsets
    o_kp = 9 + 2 * num_fingers
    o_body = o_kp + 3 * nk
    o_tip = o_body + 3 * nb
    o_obj = o_tip + 3 * tip_count
    o_okp = o_obj + 15
    o_goal = o_okp + 3 * nm
    o_goal_fq = o_goal + 12
    o_goal_obj = o_goal_fq + num_fingers
    o_target = o_goal_obj + 9
    j = item
    if j < num_fingers:
        _put1(obs, w, 9 + j, joint_q[w * coords_per_world + 6 + j])
        _put1(obs, w, 9 + num_fingers + j, joint_qd[w * dofs_per_world + 6 + j])
        _put1(obs, w, o_goal_fq + j, ref_finger_q[n, j])
        return
    j -= num_fingers
    if j < nk:
        x = wp.transform_point(body_q[b0 + kp_body[j]], kp_offset[j])
        _put3(obs, w, o_kp + 3 * j, wp.quat_rotate(wq_inv, x - wp_))
        return
    j -= nk
    if j < nb:
        v = wp.spatial_top(body_qd[b0 + 1 + j])
        _put3(obs, w, o_body + 3 * j, wp.quat_rotate(wq_inv, v))
        return
    j -= nb
    if j < tip_count:
        _put3(obs, w, o_tip + 3 * j, wp.quat_rotate(wq_inv, tip_force[w, j]) * FORCE_SCALE)
        _put1(privileged, w, j, float(ref_contact[n, j]))
        _put1(privileged, w, tip_count + j, float(tip_contact[w, j]))
        return
    j -= tip_count
    obj = body_q[b0 + obj_body]
    s = obj_scale[w % obj_scale.shape[0]]
    if j < nm:
        x = wp.transform_point(obj, obj_kp[j] * s)
        _put3(obs, w, o_okp + 3 * j, wp.quat_rotate(wq_inv, x - wp_))
        return
    j -= nm
    if j == 0:
        i = _put3(obs, w, 0, wp_)
        _put6(obs, w, i, wq)
    elif j == 1:
        op = wp.transform_get_translation(obj)
        oq = wp.transform_get_rotation(obj)
        ov = body_qd[b0 + obj_body]
        i = _put3(obs, w, o_obj, wp.quat_rotate(wq_inv, op - wp_))
        i = _put6(obs, w, i, wq_inv * oq)
        i = _put3(obs, w, i, wp.quat_rotate(wq_inv, wp.spatial_top(ov)))
        _put3(obs, w, i, wp.quat_rotate(wq_inv, wp.spatial_bottom(ov)))
    elif j == 2:
        # goal: the reference's next frame
        i = _put6(obs, w, o_goal, wq_inv * ref_wrist_quat[n])
        i = _put3(obs, w, i, wp.quat_rotate(wq_inv, ref_wrist_pos[n] - wp_))
        _put3(obs, w, i, wp.quat_rotate(wq_inv, (ref_wrist_pos[n] - ref_wrist_pos[t]) * fps))
        i = _put3(obs, w, o_goal_obj, wp.quat_rotate(wq_inv, ref_obj_pos[n] - wp_))
        _put6(obs, w, i, wq_inv * ref_obj_quat[n])
    elif j == 3:
        # the wrist's accumulated PD target (the residual action's own state, so the policy sees what it adds to)
        i = _put3(obs, w, o_target, wp.quat_rotate(wq_inv, wrist_target_pos[w] - wp_))
        _put6(obs, w, i, wq_inv * wrist_target_quat[w])
        # the critic's privileged per-world scalars after the contact flags
        c = 2 * tip_count
        _put1(privileged, w, c, s)
        _put1(privileged, w, c + 1, obj_mass[w % obj_mass.shape[0]])
        _put1(privileged, w, c + 2, obj_friction[w % obj_friction.shape[0]])
        _put1(privileged, w, c + 3, env_phase[w])


compute_observations_kernel = _make_observations_kernel(True)
"""The env's kernel: one thread per world, ``obs`` [O, N] and ``privileged`` [P, N] (feature-major)."""
compute_observations_multi_object_kernel = _make_observations_kernel(True, multi_object=True)
"""The same with one object per slot of the world pattern (``obj_kp`` [P, M]; world ``w`` reads row ``w % P``)."""


MODE_KERNELS = {(mode, multi): _make_mode_observations_kernel(mode, multi) for mode in OBS_MODES[1:] for multi in (False, True)}
"""The env's kernels of the other observation modes, by (mode, multi-object)."""


def compute_observations(m: MdpModel, d: MdpData, ref: Reference, state, control=None) -> None:
    """Fill ``d.obs`` [O, N] and ``d.privileged`` [P, N] (the critic's extra terms; torch sees both transposed,
    [N, O] and [N, P]) from ``state`` (a Newton ``State``) in the observation mode ``m.obs_mode``; the modes other than
    "hot" also read ``control.joint_target_q`` (a Newton ``Control``: the PD targets of the last action)."""
    multi_object = m.obj_kp.ndim == 2
    if m.obs_mode == "hot":
        kernel = compute_observations_multi_object_kernel if multi_object else compute_observations_kernel
        targets = []
    else:
        # the other modes' kernels (MODE_KERNELS) take joint_target_q after joint_qd
        kernel = MODE_KERNELS[(m.obs_mode, multi_object)]
        targets = [control.joint_target_q]
    wp.launch(
        kernel,
        dim=m.num_envs,
        inputs=[
            m.bodies_per_world,
            m.coords_per_world,
            m.dofs_per_world,
            m.num_fingers,
            m.kp_body,
            m.kp_offset,
            m.num_tips,
            m.obj_body,
            m.obj_kp,
            m.fps,
            state.body_q,
            state.body_qd,
            state.joint_q,
            state.joint_qd,
            *targets,
            d.tip_force,
            d.tip_contact,
            d.env_frame,
            d.env_last,
            d.env_phase,
            m.obj_scale,
            m.obj_mass,
            m.obj_friction,
            ref.wrist_pos,
            ref.wrist_quat,
            ref.finger_target,  # the finger goal is what Open-Loop commands (the action is an absolute PD target)
            ref.obj_pos,
            ref.obj_quat,
            ref.contact,
            d.wrist_target_pos,
            d.wrist_target_quat,
        ],
        outputs=[d.obs, d.privileged],
        device=d.obs.device,
    )
