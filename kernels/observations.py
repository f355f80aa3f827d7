"""Wrist-local observations (policy and privileged critic groups), one thread per world, feature-major buffers.

Everything positional except the global wrist position is expressed in the current wrist frame, as the paper's
HOT does: rotating or translating the whole world leaves every entry but ``wrist_pos``/``wrist_rot`` unchanged.
The last policy terms, ``wrist_target_pos``/``wrist_target_rot`` (the accumulated wrist PD target relative to the
current wrist), are not in the paper's list: the residual wrist action adds to that target, so without it the
action that reaches a given pose is not a function of the observation; mode "hot_no_wrist_target" leaves them out
(the paper's list, the issue-43 ablation).
Rotations are encoded as the first two columns of their matrix (6D). The layout is :func:`obs_layout`.
The critic's input is the policy observation followed by the privileged terms; the kernel writes the two groups
into separate buffers (``obs`` [N, O], ``privileged`` [N, P]) and rsl-rl concatenates them (``obs_groups``), so the
policy part is written once.

The env's buffers are feature-major, ``obs`` [O, N] and ``privileged`` [P, N], so that the 32 threads of a warp
(32 worlds) store each entry to 32 consecutive addresses; torch sees them as [N, O] / [N, P] (transposed views,
``TrackingEnv.torch``); the transpose moves into the first torch copy (the rsl-rl adapter's snapshot). A row-major
one-thread-per-(world, item) variant lives in ``bench/obs_rows.py`` (``bench/run.py`` times both,
docs/experiments/kernel-microbenchmarks.md).
``goal_finger_q`` is the reference's ``finger_target`` (the PD targets that produce its finger pose; beyond the pose
where a held grasp squeezes), the same command Open-Loop sends: the finger action is an absolute PD target.
"""

import warp as wp

from .math import frame_and_next, make_slot_readers, quat_to_6d
from .types import DataStruct, MdpData, MdpModel, ModelStruct, PhysicsStruct, Reference, ReferenceStruct, physics

wp.set_module_options({"enable_backward": False})

FORCE_SCALE = 0.1
"""Fingertip forces enter the observation in units of 10 N."""


OBS_MODES = ("hot", "world", "skillmimic", "dexgen", "hot_no_wrist_target")
"""Observation modes (``EnvConfig.obs_mode``): "hot" (the paper's HOT, wrist-local; the default), "world" (the same
terms in the world frame: HOT without localisation, the ablation), "skillmimic" (HOT's without the object keypoints:
the object's 6D pose and velocity, no shape), "dexgen" (no object state and no fingertip forces; the finger PD errors
``finger_pd_error`` = target - q instead), "hot_no_wrist_target" (HOT's without :data:`WRIST_TARGET`: the paper's
list, the ablation of that choice). The critic's privileged terms are the same in every mode."""

DEXGEN_DROPPED = ("tip_force", "obj_pos", "obj_rot", "obj_linvel", "obj_angvel", "obj_keypoints", "goal_obj_pos", "goal_obj_rot")
"""The "dexgen" mode's policy terms removed from HOT's (everything that reads the object or its contacts)."""

WRIST_TARGET = ("wrist_target_pos", "wrist_target_rot")
"""HOT's last policy terms (the accumulated wrist PD target in the wrist frame), removed by "hot_no_wrist_target"."""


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
    elif mode == "hot_no_wrist_target":
        policy = [e for e in policy if e[0] not in WRIST_TARGET]
    return policy, critic_extra


def make_writers(feature_major: bool):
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


def _make_terms(multi_object: bool, mode: str):
    """The writers of the observation of ``mode`` (:data:`OBS_MODES`) in :func:`obs_layout`'s order, feature-major:
    ``put_hand_joints`` (the wrist pose and the finger joints, from entry 0) and ``put_scene`` (every later term, then
    the critic's privileged terms); "dexgen"'s ``finger_pd_error`` goes between the two. ``put_scene`` expresses
    positions and directions in the frame ``fp``, ``fq_inv`` (its origin and inverse rotation: the wrist's, or the
    world's in mode "world"). ``multi_object`` as in :func:`_make_observations_kernel`."""
    put1, put3, put6 = make_writers(True)
    slot_row, row_len, row_item = make_slot_readers(multi_object)
    ObjKp = wp.array2d[wp.vec3] if multi_object else wp.array[wp.vec3]
    see_object = mode != "dexgen"
    see_obj_kp = mode in ("hot", "world", "hot_no_wrist_target")
    see_wrist_target = mode != "hot_no_wrist_target"

    @wp.func
    def put_hand_joints(obs: wp.array2d[float], w: int, wrist_p: wp.vec3, wrist_q: wp.quat, m: ModelStruct, sim: PhysicsStruct) -> int:
        """Write wrist_pos, wrist_rot (world frame), finger_q, finger_qd of world ``w``; returns the next entry."""
        qo = w * m.coords_per_world
        do = w * m.dofs_per_world
        i = put3(obs, w, 0, wrist_p)
        i = put6(obs, w, i, wrist_q)
        for k in range(m.num_fingers):
            i = put1(obs, w, i, sim.joint_q[qo + 6 + k])
        for k in range(m.num_fingers):
            i = put1(obs, w, i, sim.joint_qd[do + 6 + k])
        return i

    @wp.func
    def put_scene(fp: wp.vec3, fq_inv: wp.quat, w: int, i: int, m: ModelStruct, obj_kp: ObjKp, ref: ReferenceStruct, sim: PhysicsStruct,
                  d: DataStruct):
        """Write the terms after the finger joints from entry ``i`` of world ``w`` into ``d.obs`` (frame ``fp``,
        ``fq_inv``), then the privileged terms into ``d.privileged``."""
        obs = d.obs
        privileged = d.privileged
        body_q = sim.body_q
        body_qd = sim.body_qd
        b0 = w * m.bodies_per_world
        for k in range(m.kp_body.shape[0]):
            x = wp.transform_point(body_q[b0 + m.kp_body[k]], m.kp_offset[k])
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, x - fp))
        for b in range(1, m.obj_body):
            v = wp.spatial_top(body_qd[b0 + b])
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, v))
        s = m.obj_scale[w % m.obj_scale.shape[0]]
        if wp.static(see_object):
            for f in range(m.num_tips):
                i = put3(obs, w, i, wp.quat_rotate(fq_inv, d.tip_force[w, f]) * FORCE_SCALE)
            obj = body_q[b0 + m.obj_body]
            op = wp.transform_get_translation(obj)
            oq = wp.transform_get_rotation(obj)
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, op - fp))
            i = put6(obs, w, i, fq_inv * oq)
            ov = body_qd[b0 + m.obj_body]
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, wp.spatial_top(ov)))
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, wp.spatial_bottom(ov)))
            if wp.static(see_obj_kp):
                row = slot_row(obj_kp, w)
                for k in range(row_len(obj_kp)):
                    x = wp.transform_point(obj, row_item(obj_kp, row, k) * s)
                    i = put3(obs, w, i, wp.quat_rotate(fq_inv, x - fp))
        # goal: the reference's next frame
        t, n = frame_and_next(d, w)
        i = put6(obs, w, i, fq_inv * ref.wrist_quat[n])
        i = put3(obs, w, i, wp.quat_rotate(fq_inv, ref.wrist_pos[n] - fp))
        i = put3(obs, w, i, wp.quat_rotate(fq_inv, (ref.wrist_pos[n] - ref.wrist_pos[t]) * m.fps))
        for k in range(m.num_fingers):
            i = put1(obs, w, i, ref.finger_target[n, k])
        if wp.static(see_object):
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, ref.obj_pos[n] - fp))
            i = put6(obs, w, i, fq_inv * ref.obj_quat[n])
        # the wrist's accumulated PD target (the residual action's own state, so the policy sees what it adds to)
        if wp.static(see_wrist_target):
            i = put3(obs, w, i, wp.quat_rotate(fq_inv, d.wrist_target_pos[w] - fp))
            i = put6(obs, w, i, fq_inv * d.wrist_target_quat[w])
        # the critic's privileged terms (its input is the policy observation followed by these), as in every mode
        j = int(0)
        for f in range(m.num_tips):
            j = put1(privileged, w, j, float(ref.contact[n, f]))
        for f in range(m.num_tips):
            j = put1(privileged, w, j, float(d.tip_contact[w, f]))
        j = put1(privileged, w, j, s)
        j = put1(privileged, w, j, m.obj_mass[w % m.obj_mass.shape[0]])
        j = put1(privileged, w, j, m.obj_friction[w % m.obj_friction.shape[0]])
        put1(privileged, w, j, d.env_phase[w])

    return put_hand_joints, put_scene


def _make_observations_kernel(mode: str, multi_object: bool):
    """The env's observation kernel of ``mode`` (:data:`OBS_MODES`), one thread per world, feature-major ``d.obs``
    [O, N] and ``d.privileged`` [P, N]: :func:`_make_terms`' terms in the frame of the mode (the wrist's; "world": the
    world's) and of its :func:`obs_layout` only. ``sim.joint_target_q`` (the finger PD targets) is read by "dexgen"'s
    ``finger_pd_error`` only. With ``multi_object`` the object keypoints are ``obj_kp`` [P, M], one
    object per slot of the world pattern (world ``w`` reads row ``w % P``), instead of [M] shared by every world."""
    put1, _, _ = make_writers(True)
    put_hand_joints, put_scene = _make_terms(multi_object, mode)
    ObjKp = wp.array2d[wp.vec3] if multi_object else wp.array[wp.vec3]
    world = mode == "world"
    pd_error = mode == "dexgen"

    @wp.kernel(module="unique")
    def kernel(m: ModelStruct, obj_kp: ObjKp, ref: ReferenceStruct, sim: PhysicsStruct, d: DataStruct):
        # reads d's episode, contacts and wrist target; writes d.obs, d.privileged
        w = wp.tid()
        wrist = sim.body_q[w * m.bodies_per_world]
        wp_ = wp.transform_get_translation(wrist)
        wq = wp.transform_get_rotation(wrist)
        # the frame the terms are expressed in: the wrist's (localised) or the world's
        fp = wp_
        fq_inv = wp.quat_inverse(wq)
        if wp.static(world):
            fp = wp.vec3(0.0)
            fq_inv = wp.quat_identity()
        i = put_hand_joints(d.obs, w, wp_, wq, m, sim)
        if wp.static(pd_error):
            qo = w * m.coords_per_world
            for k in range(m.num_fingers):
                i = put1(d.obs, w, i, sim.joint_target_q[qo + 6 + k] - sim.joint_q[qo + 6 + k])
        put_scene(fp, fq_inv, w, i, m, obj_kp, ref, sim, d)

    return kernel


OBS_KERNELS = {(mode, multi): _make_observations_kernel(mode, multi) for mode in OBS_MODES for multi in (False, True)}
"""The env's observation kernels, by (mode, multi-object)."""
compute_observations_kernel = OBS_KERNELS[("hot", False)]
"""HOT's kernel (the default mode), one object shared by every world."""


def compute_observations(m: MdpModel, d: MdpData, ref: Reference, state, control=None) -> None:
    """Fill ``d.obs`` [O, N] and ``d.privileged`` [P, N] (the critic's extra terms; torch sees both transposed,
    [N, O] and [N, P]) from ``state`` (a Newton ``State``) in the observation mode ``m.obs_mode``; the modes other than
    "hot" also read ``control.joint_target_q`` (a Newton ``Control``: the PD targets of the last action)."""
    kernel = OBS_KERNELS[(m.obs_mode, m.obj_kp.ndim == 2)]
    wp.launch(kernel, dim=m.num_envs, inputs=[m.struct, m.obj_kp, ref.struct, physics(state, control), d.struct], device=d.obs.device)
