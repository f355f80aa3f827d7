"""Plain-torch twins of the MDP kernels (``hot_warp.kernels``), batched over worlds, for the kernel benchmark.

Each twin computes what its Warp kernel computes, vectorised over the world axis (no Python loop over worlds,
no host synchronisation: masks are applied with ``torch.where`` and scatters go to a spare slot instead of
boolean indexing), and is written the way a reasonable torch implementation would be (rotations as batched 3x3
matrices, one batched matmul for all wrist-local vectors, the interaction error in closed form). Twins are
functional: they return new tensors instead of writing the env buffers in place; in/out state (wrist targets,
the joint state of reset worlds, the clip reward sums) comes back as new tensors.

Layouts follow the kernels: quaternions xyzw, transforms (p, q) as 7 floats, spatial vectors linear first, per-world
flat joint arrays viewed as [N, coords] / [N, dofs], reference arrays indexed by global frame. Integer arrays are
int32 (Warp ``int``). ``bench/run.py`` checks every twin against its kernel before timing both.

The reset twin replaces Warp's per-world RNG (``wp.rand_init(seed, w + step * N)``, then ``wp.randf``) with a
precomputed noise tensor ``noise[N, K]``: column j is the j-th draw of world w's stream, consumed in the kernel's
order (clip draw, frame draw, perturbation draw, 2 per finger, object position 2, axis 3 on non-contact frames,
angle 1, velocity 3, then on clips with wrist noise wrist position 3, axis 3, angle 1). :func:`warp_rand_stream`
reproduces Warp's PCG stream, so the twin can be compared with the kernel even with noise on; for timing,
``torch.rand`` fills it.
"""

from __future__ import annotations

import math

import torch

from hot_warp.rotations import euler_xyz_from_quat, quat_angle, quat_conj, quat_from_rotvec, quat_mul, quat_normalize, quat_rotate, quat_to_matrix, quat_to_rotvec

TWO_PI = 2.0 * math.pi
FORCE_SCALE = 0.1  # hot_warp.kernels.observations.FORCE_SCALE


# ---------------------------------------------------------------------------------------------------------------
# angle and frame helpers (the rotations are hot_warp.rotations')
# ---------------------------------------------------------------------------------------------------------------
def wp_round(x: torch.Tensor) -> torch.Tensor:
    """C roundf (half away from zero), as wp.round; torch.round rounds half to even."""
    return torch.sign(x) * torch.floor(x.abs() + 0.5)


def wrap_near(angle: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    return angle + TWO_PI * wp_round((ref - angle) / TWO_PI)


def transform_point(tf: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """tf [..., 7] (p, q) applied to points p [..., 3]."""
    return quat_rotate(tf[..., 3:], p) + tf[..., :3]


def bmv_t(r: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """R^T v for R [N, 3, 3] and vectors v [N, K, 3] (rotation into the frame R)."""
    return torch.bmm(v, r)


# ---------------------------------------------------------------------------------------------------------------
# Warp's RNG (for comparing the reset twin with noise on)
# ---------------------------------------------------------------------------------------------------------------
_M32 = 0xFFFFFFFF


def _pcg(state: torch.Tensor) -> torch.Tensor:
    """warp/native/rand.h rand_pcg on uint32 values held in int64."""
    b = (state * 747796405 + 2891336453) & _M32
    c = (((b >> ((b >> 28) + 4)) ^ b) * 277803737) & _M32
    return ((c >> 22) ^ c) & _M32


def warp_rand_stream(seed: int, offsets: torch.Tensor, k: int) -> torch.Tensor:
    """float32 [len(offsets), k]: the first k ``wp.randf`` draws of ``wp.rand_init(seed, offset)`` per row."""
    off = offsets.to(torch.int64) & _M32
    state = ((seed & _M32) + _pcg(off)) & _M32
    state = _pcg(state)
    cols = []
    for _ in range(k):  # draws of one stream are sequential; vectorised over worlds
        state = _pcg(state)
        cols.append((state >> 8).to(torch.float32) * (1.0 / 16777216.0))
    return torch.stack(cols, 1)


def reset_noise_columns(num_fingers: int) -> int:
    """Upper bound of draws per world in reset_worlds_kernel: clip, frame, perturb, 2/finger, 2 + 3 + 1 + 3 object,
    3 + 3 + 1 wrist."""
    return 19 + 2 * num_fingers


# ---------------------------------------------------------------------------------------------------------------
# 1. apply_actions_kernel
# ---------------------------------------------------------------------------------------------------------------
def apply_actions(
    finger_lower, finger_upper, coords_per_world: int, pos_scale: float, rot_scale: float, open_loop: int, feedforward: int,
    actions, joint_q, env_frame, env_last, ref_wrist_pos, ref_wrist_quat, ref_finger_q, wrist_target_pos, wrist_target_quat,
):
    """Returns (wrist_target_pos [N,3], wrist_target_quat [N,4], targets [N, 6 + D]): the first 6 + D entries of each
    world's joint_target_q row (the object's coordinates are not targets and are left untouched by the kernel)."""
    n = actions.shape[0]
    d = finger_lower.shape[0]
    jq = joint_q.view(n, coords_per_world)
    if open_loop:
        nxt = torch.minimum(env_frame + 1, env_last).long()
        p = ref_wrist_pos[nxt]
        r = ref_wrist_quat[nxt]
        t = ref_finger_q[nxt]
    else:
        a = actions.clamp(-1.0, 1.0)
        p = wrist_target_pos + a[:, 0:3] * pos_scale
        r = quat_normalize(quat_mul(quat_from_rotvec(a[:, 3:6] * rot_scale), wrist_target_quat))
        if feedforward:
            cur = env_frame.long()
            nxt = torch.minimum(env_frame + 1, env_last).long()
            p = p + (ref_wrist_pos[nxt] - ref_wrist_pos[cur])
            r = quat_normalize(quat_mul(quat_mul(ref_wrist_quat[nxt], quat_conj(ref_wrist_quat[cur])), r))
        t = finger_lower + 0.5 * (a[:, 6 : 6 + d] + 1.0) * (finger_upper - finger_lower)
    e = euler_xyz_from_quat(r)
    wrist = torch.stack((p[:, 0], p[:, 1], p[:, 2], wrap_near(e[:, 0], jq[:, 3]), e[:, 1], wrap_near(e[:, 2], jq[:, 5])), 1)
    fingers = torch.minimum(torch.maximum(t, finger_lower), finger_upper)
    return p, r, torch.cat((wrist, fingers), 1)


# ---------------------------------------------------------------------------------------------------------------
# 2. compute_observations_kernel
# ---------------------------------------------------------------------------------------------------------------
def compute_observations(
    bodies_per_world: int, coords_per_world: int, dofs_per_world: int, num_fingers: int, kp_body, kp_offset, tip_count: int,
    obj_body: int, obj_kp, fps: float, body_q, body_qd, joint_q, joint_qd, tip_force, tip_contact, env_frame, env_last,
    env_phase, obj_scale, obj_mass, obj_friction, ref_wrist_pos, ref_wrist_quat, ref_finger_q, ref_obj_pos, ref_obj_quat,
    ref_contact, wrist_target_pos, wrist_target_quat,
):
    """Returns (obs [N, O], privileged [N, 2 tips + 4]) in obs_layout order."""
    n = env_frame.shape[0]
    d = num_fingers
    bq = body_q.view(n, bodies_per_world, 7)
    bqd = body_qd.view(n, bodies_per_world, 6)
    jq = joint_q.view(n, coords_per_world)
    jqd = joint_qd.view(n, dofs_per_world)
    widx = torch.arange(n, device=env_frame.device)
    wpos = bq[:, 0, :3]
    rw = quat_to_matrix(bq[:, 0, 3:])  # [N,3,3]
    obj = bq[:, obj_body]
    s = obj_scale[widx % obj_scale.shape[0]]
    t = env_frame.long()
    nx = torch.minimum(env_frame + 1, env_last).long()
    ro = quat_to_matrix(obj[:, 3:])
    rgw = quat_to_matrix(ref_wrist_quat[nx])
    rgo = quat_to_matrix(ref_obj_quat[nx])
    rwt = quat_to_matrix(wrist_target_quat)
    hand_kp = transform_point(bq[:, kp_body.long()], kp_offset) - wpos[:, None]
    obj_kp_w = transform_point(obj[:, None], obj_kp[None] * s[:, None, None]) - wpos[:, None]
    # every wrist-local vector of the layout, in order, rotated by one batched matmul
    vecs = torch.cat(
        (
            hand_kp,  # hand_keypoints
            bqd[:, 1:obj_body, :3],  # finger_body_vel
            tip_force * FORCE_SCALE,  # tip_force
            (obj[:, :3] - wpos)[:, None],  # obj_pos
            ro[:, :, 0][:, None], ro[:, :, 1][:, None],  # obj_rot (6D)
            bqd[:, obj_body, None, :3], bqd[:, obj_body, None, 3:],  # obj_linvel, obj_angvel
            obj_kp_w,  # obj_keypoints
            rgw[:, :, 0][:, None], rgw[:, :, 1][:, None],  # goal_wrist_rot
            (ref_wrist_pos[nx] - wpos)[:, None],  # goal_wrist_pos
            ((ref_wrist_pos[nx] - ref_wrist_pos[t]) * fps)[:, None],  # goal_wrist_vel
            (ref_obj_pos[nx] - wpos)[:, None],  # goal_obj_pos
            rgo[:, :, 0][:, None], rgo[:, :, 1][:, None],  # goal_obj_rot
            (wrist_target_pos - wpos)[:, None],  # wrist_target_pos
            rwt[:, :, 0][:, None], rwt[:, :, 1][:, None],  # wrist_target_rot
        ),
        1,
    )
    loc = bmv_t(rw, vecs)
    na = vecs.shape[1] - 10  # vectors before goal_wrist_rot
    obs = torch.cat(
        (
            wpos, rw[:, :, 0], rw[:, :, 1],
            jq[:, 6 : 6 + d], jqd[:, 6 : 6 + d],
            loc[:, :na].reshape(n, -1),
            loc[:, na : na + 4].reshape(n, -1),
            ref_finger_q[nx],
            loc[:, na + 4 :].reshape(n, -1),
        ),
        1,
    )
    extra = torch.cat(
        (
            ref_contact[nx].float(), tip_contact.float(), s[:, None],
            obj_mass[widx % obj_mass.shape[0]][:, None], obj_friction[widx % obj_friction.shape[0]][:, None], env_phase[:, None],
        ),
        1,
    )
    return obs, extra


# ---------------------------------------------------------------------------------------------------------------
# 3. compute_reward_kernel
# ---------------------------------------------------------------------------------------------------------------
def compute_reward(
    bodies_per_world: int, coords_per_world: int, num_fingers: int, kp_body, kp_offset, tip_count: int, obj_body: int, obj_kp,
    lam, lam_p, lam_r, interact_boost: float, interact_d0: float, success_op: float, success_h: float, success_or: float,
    fail_op: float, fail_h: float, fail_or: float, body_q, joint_q, tip_contact, env_frame, obj_scale, ref_wrist_pos, ref_wrist_quat, ref_finger_q,
    ref_keypoints, ref_obj_pos, ref_obj_quat, ref_contact,
):
    """Returns (reward [N], terms [N, 8], metrics [N, 4], frame_success [N] int32, failed [N] int32, e_h, e_op_m)."""
    n = env_frame.shape[0]
    d = num_fingers
    bq = body_q.view(n, bodies_per_world, 7)
    jq = joint_q.view(n, coords_per_world)
    widx = torch.arange(n, device=env_frame.device)
    t = env_frame.long()
    s = obj_scale[widx % obj_scale.shape[0]]
    wrist = bq[:, 0]
    obj = bq[:, obj_body]
    ref_obj = torch.cat((ref_obj_pos[t], ref_obj_quat[t]), 1)
    h = transform_point(bq[:, kp_body.long()], kp_offset)  # [N,K,3]
    hr = ref_keypoints[t]
    dh = h - hr
    e_p = (dh * dh).sum(-1).mean(-1)
    e_h = torch.linalg.vector_norm(dh, dim=-1).mean(-1)
    okp = obj_kp[None] * s[:, None, None]
    o = transform_point(obj[:, None], okp)  # [N,M,3]
    orf = transform_point(ref_obj[:, None], okp)
    # mean over (k, m) of |(o_m - orf_m) - (h_k - hr_k)|^2 = mean|a|^2 + mean|b|^2 - 2 mean(a).mean(b)
    a = o - orf
    e_int = ((a * a).sum(-1).mean(-1) + (dh * dh).sum(-1).mean(-1) - 2.0 * (a.mean(1) * dh.mean(1)).sum(-1)).clamp_min(0.0)
    pair = orf[:, None, :, :] - hr[:, :, None, :]  # [N,K,M,3]
    d_min = (pair * pair).sum(-1).amin(dim=(1, 2)).sqrt()
    e_r = ((jq[:, 6 : 6 + d] - ref_finger_q[t]) ** 2).mean(-1)
    dwp = wrist[:, :3] - ref_wrist_pos[t]
    e_wp = (dwp * dwp).sum(-1)
    a_w = quat_angle(quat_mul(quat_conj(ref_wrist_quat[t]), wrist[:, 3:]))
    dop = obj[:, :3] - ref_obj_pos[t]
    e_op = (dop * dop).sum(-1)
    a_o = quat_angle(quat_mul(quat_conj(ref_obj_quat[t]), obj[:, 3:]))
    e_c = (tip_contact != ref_contact[t]).float().sum(-1) / float(max(tip_count, 1))
    contact_acc = 1.0 - e_c
    li = lam[6] * (1.0 + interact_boost * (1.0 - d_min / interact_d0).clamp(0.0, 1.0))
    err = torch.stack((lam_p * e_p, lam_r * e_r, lam[2] * e_wp, lam[3] * a_w * a_w, lam[4] * e_op, lam[5] * a_o * a_o, li * e_int, lam[7] * e_c), 1)
    terms = torch.exp(-err)
    reward = terms.prod(1)
    e_op_m = e_op.sqrt()
    metrics = torch.stack((e_op_m, a_o, e_h, e_wp.sqrt(), contact_acc), 1)
    ok = ((e_op_m < success_op) & (e_h < success_h) & (a_o < success_or)).int()
    bad = ((e_op_m > fail_op) | (e_h > fail_h) | (a_o > fail_or)).int()
    return reward, terms, metrics, ok, bad


# ---------------------------------------------------------------------------------------------------------------
# 4. fingertip_contacts_kernel (with the env stage's zero-fill)
# ---------------------------------------------------------------------------------------------------------------
def fingertip_contacts(
    shape_tip, shape_role, shape_world, force_threshold: float, contact_count, contact_shape0, contact_shape1, contact_force,
    num_worlds: int, num_tips: int,
):
    """Returns (tip_force [N, tips, 3], tip_contact [N, tips] int32, hand_contact [N] int32) from zero, as the env
    stage (zero_ then the kernel) does. Rows that do not count are scattered into a spare slot (no boolean indexing)."""
    rows = contact_shape0.shape[0]
    dev = contact_shape0.device
    cid = torch.arange(rows, device=dev)
    s0 = contact_shape0.long()
    s1 = contact_shape1.long()
    valid = (cid < contact_count[0]) & (s0 >= 0) & (s1 >= 0)
    r0 = shape_role[s0.clamp_min(0)]
    r1 = shape_role[s1.clamp_min(0)]
    flip = (r0 == 2) & (r1 == 1)
    ho = flip | ((r0 == 1) & (r1 == 2))
    hand = torch.where(flip, s1, s0).clamp_min(0)
    f = contact_force[:, :3] * torch.where(flip, -1.0, 1.0)[:, None]
    keep = valid & ho & torch.isfinite(f).all(dim=-1) & (torch.linalg.vector_norm(f, dim=-1) >= force_threshold)
    world = shape_world[hand].long()
    tip = shape_tip[hand].long()
    spare_w = num_worlds
    hw = torch.where(keep, world, spare_w)
    hand_contact = torch.zeros(num_worlds + 1, dtype=torch.int32, device=dev).index_fill_(0, hw, 1)[:num_worlds]
    keep_tip = keep & (tip >= 0)
    slot = torch.where(keep_tip, world * num_tips + tip, num_worlds * num_tips)
    tip_force = torch.zeros(num_worlds * num_tips + 1, 3, dtype=contact_force.dtype, device=dev).index_add_(0, slot, f)
    tip_contact = torch.zeros(num_worlds * num_tips + 1, dtype=torch.int32, device=dev).index_fill_(0, slot, 1)
    return (
        tip_force[:-1].view(num_worlds, num_tips, 3),
        tip_contact[:-1].view(num_worlds, num_tips),
        hand_contact,
    )


# ---------------------------------------------------------------------------------------------------------------
# 5. reset_worlds_kernel
# ---------------------------------------------------------------------------------------------------------------
RESET_OUT = ("joint_q", "joint_qd", "wrist_target_pos", "wrist_target_quat", "env_clip", "env_frame", "env_first",
             "env_last", "env_step", "env_phase", "lam_p", "lam_r")


def reset_worlds(
    coords_per_world: int, dofs_per_world: int, num_fingers: int, num_tips: int, finger_lower, finger_upper, episode_len: int,
    fps: float, clip_cdf, clip_start, clip_len, clip_lam_p, clip_lam_r, clip_perturb_prob, clip_wrist_amp_pos, clip_wrist_amp_rot,
    perturb_scale_arr, amp_dof: float, amp_dof_vel: float, amp_obj_vel: float, amp_obj_rot: float, amp_obj_pos_free: float,
    amp_obj_pos_contact: float, force_clip, force_frame, obj_support, rest_clearance: float, obj_scale, mask, noise, ref_wrist_pos, ref_wrist_quat, ref_finger_q, ref_obj_pos, ref_obj_quat, ref_contact,
    state: dict, substeps: int = 1,
):
    """Masked write of reference states. ``state`` holds the current RESET_OUT arrays (joint_q / joint_qd flat);
    returns a dict of new arrays, equal to ``state`` in unmasked worlds. ``noise`` [N, reset_noise_columns(D)]."""
    n = mask.shape[0]
    d = num_fingers
    dev = mask.device
    m = mask != 0
    num_clips = clip_cdf.shape[0]
    scale = perturb_scale_arr[0]
    fc = force_clip.long()
    ff = force_frame.long()

    def draw(j, width=1):
        idx = j[:, None] + torch.arange(width, device=dev)[None]
        return noise.gather(1, idx)

    j = torch.zeros(n, dtype=torch.long, device=dev)
    draw_c = fc < 0
    u = draw(j)[:, 0]
    j = j + draw_c.long()
    c = torch.where(draw_c, torch.searchsorted(clip_cdf, u.contiguous(), side="left").clamp_max(num_clips - 1), fc)
    start = clip_start[c].long()
    length = clip_len[c].long()
    draw_f = ff < 0
    u = draw(j)[:, 0]
    j = j + draw_f.long()
    f0 = torch.where(draw_f, (u * torch.clamp_min(length - 1, 1).float()).long(), ff)
    f0 = torch.minimum(torch.clamp_min(f0, 0), torch.clamp_min(length - 2, 0))
    frame = start + f0
    last = torch.minimum(frame + episode_len, start + length - 1)
    nxt = torch.minimum(frame + 1, start + length - 1)
    u = draw(j)[:, 0]
    j = j + 1
    perturb = u < clip_perturb_prob[c] * scale
    pm = perturb[:, None]
    in_contact = ref_contact[frame].sum(-1)

    p = ref_wrist_pos[frame]
    r = ref_wrist_quat[frame]
    r_next = ref_wrist_quat[nxt]
    v = (ref_wrist_pos[nxt] - p) * fps

    uf = draw(j, 2 * d)
    q = ref_finger_q[frame]
    q = torch.where(pm, q + ((2.0 * uf[:, 0::2] - 1.0) * amp_dof) * scale, q)
    qd = torch.where(pm, ((2.0 * uf[:, 1::2] - 1.0) * amp_dof_vel) * scale, torch.zeros_like(q))
    q = torch.minimum(torch.maximum(q, finger_lower), finger_upper)
    j = j + torch.where(perturb, 2 * d, 0)

    op = ref_obj_pos[frame]
    oq = ref_obj_quat[frame]
    # the reference's velocity to second order, less a·h/2 on a flight frame (kernels/reset.py)
    end = start + length - 1
    p1, pm1, p2 = ref_obj_pos[nxt], ref_obj_pos[torch.clamp_min(frame - 1, 0)], ref_obj_pos[torch.minimum(frame + 2, end)]
    has_prev, has_two = (frame > start)[:, None], (frame + 2 <= end)[:, None]
    ov = torch.where(has_prev, (p1 - pm1) * (0.5 * fps), torch.where(has_two, (4.0 * p1 - 3.0 * op - p2) * (0.5 * fps), (p1 - op) * fps))
    acc = torch.where(has_prev, (p1 - 2.0 * op + pm1) * (fps * fps),
                      torch.where(has_two, (op - 2.0 * p1 + p2) * (fps * fps), torch.zeros_like(op)))
    flight = ((in_contact == 0) & (torch.linalg.vector_norm(acc, dim=-1) < 20.0))[:, None]
    coef = torch.tensor(0.5, dtype=op.dtype, device=dev) / (torch.tensor(fps, dtype=op.dtype, device=dev) * float(max(substeps, 1)))
    ov = torch.where(flight, ov - acc * coef, ov)
    s_obj = obj_scale[torch.arange(n, device=dev) % obj_scale.shape[0]]
    # height of the origin above the lowest support point (points with radii) in the reference orientation
    h = torch.full_like(s_obj, -1.0e30)
    if obj_support.shape[0] > 0:
        k = obj_support.shape[0]
        z = quat_rotate(oq[:, None].expand(n, k, 4), obj_support[None, :, :3].expand(n, k, 3))[..., 2]
        h = (obj_support[None, :, 3] - z).amax(1)
    resting = (s_obj != 1.0) & (op[:, 2] - h < rest_clearance)
    lift = torch.where(resting, (s_obj - 1.0) * h, torch.zeros_like(s_obj))
    op = op + torch.stack((torch.zeros_like(lift), torch.zeros_like(lift), lift), 1)
    ow = quat_to_rotvec(quat_mul(ref_obj_quat[nxt], quat_conj(oq))) * fps
    amp = torch.where(in_contact > 0, amp_obj_pos_contact, amp_obj_pos_free)[:, None]
    up = draw(j, 2)
    j = j + 2
    dxy = torch.cat((2.0 * up - 1.0, torch.zeros_like(up[:, :1])), 1)
    op_p = op + dxy * amp * scale
    no_contact = (in_contact == 0)[:, None]
    ua = draw(j, 3)
    j = j + torch.where(in_contact == 0, 3, 0)
    zaxis = torch.zeros_like(ua)
    zaxis[:, 2] = 1.0
    rnd = 2.0 * ua - 1.0
    rnd = torch.stack((rnd[:, 0] + 1.0e-6, rnd[:, 1], rnd[:, 2]), 1)
    axis = torch.where(no_contact, rnd / torch.linalg.vector_norm(rnd, dim=-1, keepdim=True), zaxis)
    ug = draw(j)
    j = j + 1
    angle = ((2.0 * ug - 1.0) * amp_obj_rot) * scale
    oq_p = quat_normalize(quat_mul(quat_from_rotvec(axis * angle), oq))
    uv = draw(j, 3)
    j = j + 3
    ov_p = ov + ((2.0 * uv - 1.0) * amp_obj_vel) * scale
    op = torch.where(pm, op_p, op)
    oq = torch.where(pm, oq_p, oq)
    ov = torch.where(pm, ov_p, ov)

    # wrist noise (its clips only): position, then a rotation in the wrist frame of this frame and the next
    amp_wp = clip_wrist_amp_pos[c] * scale
    amp_wr = clip_wrist_amp_rot[c] * scale
    wm = (perturb & ((amp_wp > 0.0) | (amp_wr > 0.0)))[:, None]
    uw = draw(j, 7)
    rw = 2.0 * uw[:, 3:6] - 1.0
    rw = torch.stack((rw[:, 0] + 1.0e-6, rw[:, 1], rw[:, 2]), 1)
    dq = quat_from_rotvec(rw / torch.linalg.vector_norm(rw, dim=-1, keepdim=True) * ((2.0 * uw[:, 6:7] - 1.0) * amp_wr[:, None]))
    p = torch.where(wm, p + (2.0 * uw[:, :3] - 1.0) * amp_wp[:, None], p)
    r = torch.where(wm, quat_normalize(quat_mul(r, dq)), r)
    r_next = torch.where(wm, quat_normalize(quat_mul(r_next, dq)), r_next)
    e = euler_xyz_from_quat(r)
    e1 = euler_xyz_from_quat(r_next)
    wrist_rate = torch.stack(((wrap_near(e1[:, 0], e[:, 0]) - e[:, 0]) * fps, (e1[:, 1] - e[:, 1]) * fps, (wrap_near(e1[:, 2], e[:, 2]) - e[:, 2]) * fps), 1)

    jq_new = torch.cat((p, e, q, op, oq), 1)
    jqd_new = torch.cat((v, wrist_rate, qd, ov, ow), 1)
    i32 = torch.int32
    new = {
        "joint_q": jq_new,
        "joint_qd": jqd_new,
        "wrist_target_pos": p,
        "wrist_target_quat": r,
        "env_clip": c.to(i32),
        "env_frame": frame.to(i32),
        "env_first": frame.to(i32),
        "env_last": last.to(i32),
        "env_step": torch.zeros(n, dtype=i32, device=dev),
        "env_phase": torch.zeros(n, dtype=state["env_phase"].dtype, device=dev),
        "lam_p": clip_lam_p[c],
        "lam_r": clip_lam_r[c],
    }
    out = {}
    for k in RESET_OUT:
        old = state[k]
        nv = new[k]
        if k == "joint_q":
            old = old.view(n, coords_per_world)
        elif k == "joint_qd":
            old = old.view(n, dofs_per_world)
        mk = m.view((n,) + (1,) * (nv.dim() - 1))
        out[k] = torch.where(mk, nv, old).reshape(state[k].shape)
    return out


# ---------------------------------------------------------------------------------------------------------------
# 6. advance_and_terminate_kernel, advance_frame_kernel
# ---------------------------------------------------------------------------------------------------------------
def advance_and_terminate(
    bodies_per_world: int, coords_per_world: int, min_steps_before_fail: int, max_speed: float, body_q, body_qd, joint_q,
    joint_qd, dofs_per_world: int, failed, reward, env_frame, env_last, env_step, env_clip, nonfinite_count, clip_reward_sum,
    clip_reward_count,
):
    """Returns (done, time_out, nonfinite, nonfinite_count, clip_reward_sum, clip_reward_count); the last three
    accumulate on the given tensors' values (new tensors)."""
    n = env_frame.shape[0]
    bq = body_q.view(n, bodies_per_world, 7)
    bqd = body_qd.view(n, bodies_per_world, 6)
    fin_b = torch.isfinite(bq[:, :, :3]).all(-1) & torch.isfinite(bqd).all(-1)
    fast = (fin_b & (torch.linalg.vector_norm(bqd[:, :, :3], dim=-1) > max_speed)).any(1)
    nonfin = (~fin_b).any(1) | ~torch.isfinite(joint_q.view(n, coords_per_world)).all(1) | ~torch.isfinite(joint_qd.view(n, dofs_per_world)).all(1)
    bad = nonfin | fast
    to = env_frame >= env_last
    fail = (failed != 0) & (env_step >= min_steps_before_fail)
    done = to | fail | bad
    good = ~bad
    c = env_clip.long()
    rsum = clip_reward_sum.index_add(0, c, torch.where(good, reward, torch.zeros_like(reward)))
    rcnt = clip_reward_count.index_add(0, c, good.to(clip_reward_count.dtype))
    cnt = nonfinite_count + bad.sum().to(nonfinite_count.dtype)
    i32 = torch.int32
    code = torch.where(nonfin, 1, torch.where(fast, 2, 0))  # 1 non-finite, 2 finite but too fast
    return done.to(i32), to.to(i32), code.to(i32), cnt, rsum, rcnt


def advance_frame(env_frame, env_step, env_last, env_first):
    """Returns (env_frame, env_step, env_phase)."""
    frame = torch.minimum(env_frame + 1, env_last)
    span = torch.clamp_min(env_last - env_first, 1)
    return frame, env_step + 1, (frame - env_first).float() / span.float()
