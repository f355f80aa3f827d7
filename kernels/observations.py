"""Wrist-local observations (policy and privileged critic groups), one thread per world.

Everything positional except the global wrist position is expressed in the current wrist frame, as the paper's
HOT does: rotating or translating the whole world leaves every entry but ``wrist_pos``/``wrist_rot`` unchanged.
The last policy terms, ``wrist_target_pos``/``wrist_target_rot`` (the accumulated wrist PD target relative to the
current wrist), are not in the paper's list: the residual wrist action adds to that target, so without it the
action that reaches a given pose is not a function of the observation.
Rotations are encoded as the first two columns of their matrix (6D). The layout is :func:`obs_layout`.
"""

import warp as wp

from .math import PER_WORLD_BLOCK_DIM, quat_to_6d

wp.set_module_options({"enable_backward": False})

FORCE_SCALE = 0.1
"""Fingertip forces enter the observation in units of 10 N."""


def obs_layout(num_fingers: int, num_keypoints: int, num_finger_bodies: int, num_tips: int, num_obj_kp: int):
    """Ordered (name, size) pairs of the policy observation, then of the critic's extra terms."""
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
    return policy, critic_extra


def _make_observations_kernel(feature_major: bool):
    """The observation kernel writing rows ``obs[w, i]`` (``feature_major=False``, the env's layout) or columns
    ``obs[i, w]`` (``True``: consecutive threads write consecutive addresses, for the coalescing benchmark)."""

    @wp.func
    def put1(out: wp.array2d[float], out2: wp.array2d[float], w: int, i: int, v: float) -> int:
        """Write ``v`` at entry ``i`` of world ``w`` in both the policy and the critic buffers (the critic starts
        with the policy obs)."""
        if wp.static(feature_major):
            out[i, w] = v
            out2[i, w] = v
        else:
            out[w, i] = v
            out2[w, i] = v
        return i + 1

    @wp.func
    def put_critic(out2: wp.array2d[float], w: int, i: int, v: float):
        if wp.static(feature_major):
            out2[i, w] = v
        else:
            out2[w, i] = v

    @wp.func
    def put3(out: wp.array2d[float], out2: wp.array2d[float], w: int, i: int, v: wp.vec3) -> int:
        i = put1(out, out2, w, i, v[0])
        i = put1(out, out2, w, i, v[1])
        return put1(out, out2, w, i, v[2])

    @wp.func
    def put6(out: wp.array2d[float], out2: wp.array2d[float], w: int, i: int, q: wp.quat) -> int:
        c0, c1 = quat_to_6d(q)
        i = put3(out, out2, w, i, c0)
        return put3(out, out2, w, i, c1)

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
        critic: wp.array2d[float],
    ):
        w = wp.tid()
        b0 = w * bodies_per_world
        qo = w * coords_per_world
        do = w * dofs_per_world
        wrist = body_q[b0]
        wp_ = wp.transform_get_translation(wrist)
        wq = wp.transform_get_rotation(wrist)
        wq_inv = wp.quat_inverse(wq)
        i = int(0)
        i = put3(obs, critic, w, i, wp_)
        i = put6(obs, critic, w, i, wq)
        for k in range(num_fingers):
            i = put1(obs, critic, w, i, joint_q[qo + 6 + k])
        for k in range(num_fingers):
            i = put1(obs, critic, w, i, joint_qd[do + 6 + k])
        for k in range(kp_body.shape[0]):
            x = wp.transform_point(body_q[b0 + kp_body[k]], kp_offset[k])
            i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, x - wp_))
        for b in range(1, obj_body):
            v = wp.spatial_top(body_qd[b0 + b])
            i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, v))
        for f in range(tip_count):
            i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, tip_force[w, f]) * FORCE_SCALE)
        obj = body_q[b0 + obj_body]
        op = wp.transform_get_translation(obj)
        oq = wp.transform_get_rotation(obj)
        i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, op - wp_))
        i = put6(obs, critic, w, i, wq_inv * oq)
        ov = body_qd[b0 + obj_body]
        i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, wp.spatial_top(ov)))
        i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, wp.spatial_bottom(ov)))
        s = obj_scale[w % obj_scale.shape[0]]
        for k in range(obj_kp.shape[0]):
            x = wp.transform_point(obj, obj_kp[k] * s)
            i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, x - wp_))
        # goal: the reference's next frame
        t = env_frame[w]
        n = wp.min(t + 1, env_last[w])
        i = put6(obs, critic, w, i, wq_inv * ref_wrist_quat[n])
        i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, ref_wrist_pos[n] - wp_))
        i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, (ref_wrist_pos[n] - ref_wrist_pos[t]) * fps))
        for k in range(num_fingers):
            i = put1(obs, critic, w, i, ref_finger_q[n, k])
        i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, ref_obj_pos[n] - wp_))
        i = put6(obs, critic, w, i, wq_inv * ref_obj_quat[n])
        # the wrist's accumulated PD target (the residual action's own state, so the policy sees what it adds to)
        i = put3(obs, critic, w, i, wp.quat_rotate(wq_inv, wrist_target_pos[w] - wp_))
        i = put6(obs, critic, w, i, wq_inv * wrist_target_quat[w])
        # critic: the policy observation (written above from registers, not read back) plus privileged terms
        j = i
        for f in range(tip_count):
            put_critic(critic, w, j, float(ref_contact[n, f]))
            j += 1
        for f in range(tip_count):
            put_critic(critic, w, j, float(tip_contact[w, f]))
            j += 1
        put_critic(critic, w, j, s)
        put_critic(critic, w, j + 1, obj_mass[w % obj_mass.shape[0]])
        put_critic(critic, w, j + 2, obj_friction[w % obj_friction.shape[0]])
        put_critic(critic, w, j + 3, env_phase[w])

    return kernel


compute_observations_kernel = _make_observations_kernel(False)
"""One thread per world; ``obs`` [N, O] and ``critic`` [N, C] row-major (the env's buffers)."""
compute_observations_fm_kernel = _make_observations_kernel(True)
"""The same with ``obs`` [O, N] and ``critic`` [C, N] (feature-major); ``bench/run.py`` times it beside the row
layout to measure what coalesced stores would buy before the env's layout changes."""


def compute_observations(env) -> None:
    """Fill ``env.obs`` [N, O] and ``env.critic_obs`` [N, O + extra] from the current state."""
    wp.launch(
        compute_observations_kernel,
        dim=env.num_envs,
        block_dim=PER_WORLD_BLOCK_DIM,
        inputs=[
            env.bodies_per_world,
            env.coords_per_world,
            env.dofs_per_world,
            env.num_fingers,
            env.kp_body,
            env.kp_offset,
            env.num_tips,
            env.obj_body,
            env.obj_kp,
            float(env.fps),
            env.state_0.body_q,
            env.state_0.body_qd,
            env.state_0.joint_q,
            env.state_0.joint_qd,
            env.tip_force,
            env.tip_contact,
            env.env_frame,
            env.env_last,
            env.env_phase,
            env.obj_scale,
            env.obj_mass,
            env.obj_friction,
            env.ref.wrist_pos,
            env.ref.wrist_quat,
            env.ref.finger_q,
            env.ref.obj_pos,
            env.ref.obj_quat,
            env.ref.contact,
            env.wrist_target_pos,
            env.wrist_target_quat,
        ],
        outputs=[env.obs, env.critic_obs],
        device=env.device,
    )
