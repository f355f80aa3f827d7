"""The unified hand-object imitation reward, tracking errors, frame success and failure, one thread per world.

``r = r_p · r_r · r_wp · r_wr · r_op · r_or · r_interact · r_contact`` with ``r_α = exp(-λ_α e_α)`` and, as in
SkillMimic (the same authors' public code), squared errors in SI units:

* ``e_p``: mean over the hand keypoints of the squared position error [m²] (world frame);
* ``e_r``: mean over the finger DoF of the squared angle error [rad²];
* ``e_wp``, ``e_op``: squared wrist / object position error [m²];
* ``e_wr``, ``e_or``: squared wrist / object rotation angle [rad²];
* ``e_interact``: mean over (hand keypoint, object keypoint) pairs of the squared difference between the
  simulated and the reference hand→object vectors [m²];
* ``e_contact``: fraction of fingertips whose simulated contact flag differs from the reference label.

``λ_interact`` is raised as the reference hand-object distance ``d`` shrinks:
``λ = λ_interact · (1 + boost · clamp(1 - d / d0, 0, 1))`` (d = the closest reference keypoint pair).
"""

import warp as wp

from .math import PER_WORLD_BLOCK_DIM, quat_angle

wp.set_module_options({"enable_backward": False})

NUM_TERMS = 8
TERM_NAMES = ("p", "r", "wp", "wr", "op", "or", "interact", "contact")
METRIC_NAMES = ("e_op", "e_or", "e_h", "e_wp")
"""Per-frame metrics: object position error [m], object rotation error [rad], hand MPJPE [m], wrist error [m]."""


@wp.kernel
def compute_reward_kernel(
    # Model:
    bodies_per_world: int,
    coords_per_world: int,
    num_fingers: int,
    kp_body: wp.array[int],
    kp_offset: wp.array[wp.vec3],
    tip_count: int,
    obj_body: int,
    obj_kp: wp.array[wp.vec3],
    lam: wp.array[float],
    lam_p: wp.array[float],
    lam_r: wp.array[float],
    interact_boost: float,
    interact_d0: float,
    success_op: float,
    success_h: float,
    fail_op: float,
    fail_h: float,
    # Data in:
    body_q: wp.array[wp.transform],
    joint_q: wp.array[float],
    tip_contact: wp.array2d[int],
    env_frame: wp.array[int],
    obj_scale: wp.array[float],
    ref_wrist_pos: wp.array[wp.vec3],
    ref_wrist_quat: wp.array[wp.quat],
    ref_finger_q: wp.array2d[float],
    ref_keypoints: wp.array2d[wp.vec3],
    ref_obj_pos: wp.array[wp.vec3],
    ref_obj_quat: wp.array[wp.quat],
    ref_contact: wp.array2d[int],
    # Data out:
    reward: wp.array[float],
    terms: wp.array2d[float],
    metrics: wp.array2d[float],
    frame_success: wp.array[int],
    failed: wp.array[int],
):
    w = wp.tid()
    b0 = w * bodies_per_world
    qo = w * coords_per_world
    t = env_frame[w]
    s = obj_scale[w % obj_scale.shape[0]]
    nk = kp_body.shape[0]
    nm = obj_kp.shape[0]

    wrist = body_q[b0]
    obj = body_q[b0 + obj_body]
    ref_obj = wp.transform(ref_obj_pos[t], ref_obj_quat[t])

    # e_interact = mean_{k,m} |a_m - b_k|^2 with a_m = o_m - ô_m, b_k = h_k - ĥ_k
    #            = mean|a|^2 + mean|b|^2 - 2 mean(a)·mean(b): O(K + M) instead of O(K·M)
    e_p = float(0.0)
    e_h = float(0.0)
    sum_b = wp.vec3(0.0)
    for k in range(nk):
        h = wp.transform_point(body_q[b0 + kp_body[k]], kp_offset[k])
        d = h - ref_keypoints[t, k]
        e_p += wp.dot(d, d)
        e_h += wp.length(d)
        sum_b += d
    sum_a = wp.vec3(0.0)
    sum_aa = float(0.0)
    d_min = float(1.0e6)
    for m in range(nm):
        orf = wp.transform_point(ref_obj, obj_kp[m] * s)
        a = wp.transform_point(obj, obj_kp[m] * s) - orf
        sum_a += a
        sum_aa += wp.dot(a, a)
        for k in range(nk):
            d_min = wp.min(d_min, wp.length(orf - ref_keypoints[t, k]))
    mean_a = sum_a / float(nm)
    mean_b = sum_b / float(nk)
    e_int = wp.max(sum_aa / float(nm) + e_p / float(nk) - 2.0 * wp.dot(mean_a, mean_b), 0.0)
    e_p /= float(nk)
    e_h /= float(nk)

    e_r = float(0.0)
    for i in range(num_fingers):
        dq = joint_q[qo + 6 + i] - ref_finger_q[t, i]
        e_r += dq * dq
    e_r /= float(num_fingers)

    dwp = wp.transform_get_translation(wrist) - ref_wrist_pos[t]
    e_wp = wp.dot(dwp, dwp)
    a_w = quat_angle(wp.quat_inverse(ref_wrist_quat[t]) * wp.transform_get_rotation(wrist))
    dop = wp.transform_get_translation(obj) - ref_obj_pos[t]
    e_op = wp.dot(dop, dop)
    a_o = quat_angle(wp.quat_inverse(ref_obj_quat[t]) * wp.transform_get_rotation(obj))

    mismatch = float(0.0)
    for f in range(tip_count):
        if tip_contact[w, f] != ref_contact[t, f]:
            mismatch += 1.0
    e_c = mismatch / float(wp.max(tip_count, 1))

    li = lam[6] * (1.0 + interact_boost * wp.clamp(1.0 - d_min / interact_d0, 0.0, 1.0))
    r_p = wp.exp(-lam_p[w] * e_p)
    r_r = wp.exp(-lam_r[w] * e_r)
    r_wp = wp.exp(-lam[2] * e_wp)
    r_wr = wp.exp(-lam[3] * a_w * a_w)
    r_op = wp.exp(-lam[4] * e_op)
    r_or = wp.exp(-lam[5] * a_o * a_o)
    r_int = wp.exp(-li * e_int)
    r_c = wp.exp(-lam[7] * e_c)
    terms[w, 0] = r_p
    terms[w, 1] = r_r
    terms[w, 2] = r_wp
    terms[w, 3] = r_wr
    terms[w, 4] = r_op
    terms[w, 5] = r_or
    terms[w, 6] = r_int
    terms[w, 7] = r_c
    reward[w] = r_p * r_r * r_wp * r_wr * r_op * r_or * r_int * r_c

    e_op_m = wp.sqrt(e_op)
    metrics[w, 0] = e_op_m
    metrics[w, 1] = a_o
    metrics[w, 2] = e_h
    metrics[w, 3] = wp.sqrt(e_wp)
    ok = int(0)
    if e_op_m < success_op and e_h < success_h:
        ok = 1
    frame_success[w] = ok
    bad = int(0)
    if e_op_m > fail_op or e_h > fail_h:
        bad = 1
    failed[w] = bad


def compute_reward(env) -> None:
    """Fill ``env.reward``, ``env.reward_terms``, ``env.metrics``, ``env.frame_success``, ``env.failed``."""
    rc = env.cfg.reward
    tc = env.cfg.termination
    wp.launch(
        compute_reward_kernel,
        dim=env.num_envs,
        block_dim=PER_WORLD_BLOCK_DIM,
        inputs=[
            env.bodies_per_world,
            env.coords_per_world,
            env.num_fingers,
            env.kp_body,
            env.kp_offset,
            env.num_tips,
            env.obj_body,
            env.obj_kp,
            env.reward_lambda,
            env.lam_p,
            env.lam_r,
            rc.interact_boost,
            rc.interact_d0,
            tc.success_obj_pos,
            tc.success_hand,
            tc.fail_obj_pos,
            tc.fail_hand,
            env.state_0.body_q,
            env.state_0.joint_q,
            env.tip_contact,
            env.env_frame,
            env.obj_scale,
            env.ref.wrist_pos,
            env.ref.wrist_quat,
            env.ref.finger_q,
            env.ref.keypoints,
            env.ref.obj_pos,
            env.ref.obj_quat,
            env.ref.contact,
        ],
        outputs=[env.reward, env.reward_terms, env.metrics, env.frame_success, env.failed],
        device=env.device,
    )
