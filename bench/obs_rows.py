"""The row-major observation kernel (bench only; ``bench/run.py`` times it beside the env's feature-major one).

One thread per (world, item), row-major ``d.obs`` [N, O] / ``d.privileged`` [N, P]: an item is a finger, a hand
keypoint, a finger body, a fingertip, an object keypoint, then :data:`HEAD_ITEMS` per-world groups; consecutive
threads write neighbouring entries of one row instead of entries a row apart. Each thread writes its entries at
their ``obs_layout`` offsets, computed as the env's one-thread-per-world kernel computes them (same values, bit for
bit). HOT's observation, one object shared by every world; the arguments are the env kernel's
(``hot_warp.kernels.observations.compute_observations_kernel``), so one input list launches both.
"""

import warp as wp

from hot_warp.kernels.math import frame_and_next
from hot_warp.kernels.observations import FORCE_SCALE, make_writers
from hot_warp.kernels.types import DataStruct, ModelStruct, PhysicsStruct, ReferenceStruct

wp.set_module_options({"enable_backward": False})

HEAD_ITEMS = 4
"""Per-world thread groups of :data:`compute_observations_rows_kernel` beside the per-element ones: wrist pose, object
pose and velocity, goal, wrist target with the critic's per-world scalars."""


def obs_items(num_fingers: int, num_keypoints: int, num_finger_bodies: int, num_tips: int, num_obj_kp: int) -> int:
    """Threads per world of :data:`compute_observations_rows_kernel` (its launch is ``(N, obs_items(...))``; the arguments
    are ``obs_layout``'s)."""
    return num_fingers + num_keypoints + num_finger_bodies + num_tips + num_obj_kp + HEAD_ITEMS


_put1, _put3, _put6 = make_writers(False)


@wp.kernel
def compute_observations_rows_kernel(m: ModelStruct, obj_kp: wp.array[wp.vec3], ref: ReferenceStruct, sim: PhysicsStruct, d: DataStruct):
    w, item = wp.tid()
    body_q = sim.body_q
    body_qd = sim.body_qd
    obs = d.obs
    privileged = d.privileged
    num_fingers = m.num_fingers
    tip_count = m.num_tips
    nk = m.kp_body.shape[0]
    nb = m.obj_body - 1
    nm = obj_kp.shape[0]
    b0 = w * m.bodies_per_world
    wrist = body_q[b0]
    wp_ = wp.transform_get_translation(wrist)
    wq = wp.transform_get_rotation(wrist)
    wq_inv = wp.quat_inverse(wq)
    t, n = frame_and_next(d, w)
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
        _put1(obs, w, 9 + j, sim.joint_q[w * m.coords_per_world + 6 + j])
        _put1(obs, w, 9 + num_fingers + j, sim.joint_qd[w * m.dofs_per_world + 6 + j])
        _put1(obs, w, o_goal_fq + j, ref.finger_target[n, j])
        return
    j -= num_fingers
    if j < nk:
        x = wp.transform_point(body_q[b0 + m.kp_body[j]], m.kp_offset[j])
        _put3(obs, w, o_kp + 3 * j, wp.quat_rotate(wq_inv, x - wp_))
        return
    j -= nk
    if j < nb:
        v = wp.spatial_top(body_qd[b0 + 1 + j])
        _put3(obs, w, o_body + 3 * j, wp.quat_rotate(wq_inv, v))
        return
    j -= nb
    if j < tip_count:
        _put3(obs, w, o_tip + 3 * j, wp.quat_rotate(wq_inv, d.tip_force[w, j]) * FORCE_SCALE)
        _put1(privileged, w, j, float(ref.contact[n, j]))
        _put1(privileged, w, tip_count + j, float(d.tip_contact[w, j]))
        return
    j -= tip_count
    obj = body_q[b0 + m.obj_body]
    s = m.obj_scale[w % m.obj_scale.shape[0]]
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
        ov = body_qd[b0 + m.obj_body]
        i = _put3(obs, w, o_obj, wp.quat_rotate(wq_inv, op - wp_))
        i = _put6(obs, w, i, wq_inv * oq)
        i = _put3(obs, w, i, wp.quat_rotate(wq_inv, wp.spatial_top(ov)))
        _put3(obs, w, i, wp.quat_rotate(wq_inv, wp.spatial_bottom(ov)))
    elif j == 2:
        # goal: the reference's next frame
        i = _put6(obs, w, o_goal, wq_inv * ref.wrist_quat[n])
        i = _put3(obs, w, i, wp.quat_rotate(wq_inv, ref.wrist_pos[n] - wp_))
        _put3(obs, w, i, wp.quat_rotate(wq_inv, (ref.wrist_pos[n] - ref.wrist_pos[t]) * m.fps))
        i = _put3(obs, w, o_goal_obj, wp.quat_rotate(wq_inv, ref.obj_pos[n] - wp_))
        _put6(obs, w, i, wq_inv * ref.obj_quat[n])
    elif j == 3:
        # the wrist's accumulated PD target (the residual action's own state, so the policy sees what it adds to)
        i = _put3(obs, w, o_target, wp.quat_rotate(wq_inv, d.wrist_target_pos[w] - wp_))
        _put6(obs, w, i, wq_inv * d.wrist_target_quat[w])
        # the critic's privileged per-world scalars after the contact flags
        c = 2 * tip_count
        _put1(privileged, w, c, s)
        _put1(privileged, w, c + 1, m.obj_mass[w % m.obj_mass.shape[0]])
        _put1(privileged, w, c + 2, m.obj_friction[w % m.obj_friction.shape[0]])
        _put1(privileged, w, c + 3, d.env_phase[w])
