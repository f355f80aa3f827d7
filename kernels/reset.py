"""Termination and reset, with fixed launch sizes and per-world masks.

* :func:`advance_and_terminate` moves every world to the next reference frame's bookkeeping, decides ``done``
  (tracking failure, end of the window, non-finite state) and accumulates per-clip reward for adaptive sampling.
* :func:`reset_worlds` re-initialises the masked worlds from a reference frame (reference state
  initialisation): a clip drawn from the sampling distribution, a random start frame, and the paper's initial
  state perturbations (finger angles ±π/8, finger velocities ±0.1 rad/s, object velocity ±0.02, object
  rotation ±0.02 rad, object position offsets larger on non-contact frames, and on the clips with wrist noise the
  wrist pose and its PD target ±2 cm per axis and ±π/12 rad), each applied with a probability. A scaled object
  whose reference rests on the ground starts with its lowest point where the reference's is.
"""

import warp as wp

from .math import PER_WORLD_BLOCK_DIM, euler_xyz_from_quat, euler_xyz_rates, make_slot_readers, quat_from_rotvec, quat_to_rotvec
from .types import MdpData, MdpModel, Reference

wp.set_module_options({"enable_backward": False})

REST_CLEARANCE = 0.005
"""A reference frame whose object's lowest point is less than this above the ground rests on it [m]: a scaled object
starts there with its lowest point at the reference's height."""


@wp.func
def _finite3(v: wp.vec3) -> bool:
    return wp.isfinite(v[0]) and wp.isfinite(v[1]) and wp.isfinite(v[2])


@wp.kernel
def advance_frame_kernel(env_frame: wp.array[int], env_step: wp.array[int], env_last: wp.array[int], env_first: wp.array[int], env_phase: wp.array[float]):
    w = wp.tid()
    env_frame[w] = wp.min(env_frame[w] + 1, env_last[w])
    env_step[w] = env_step[w] + 1
    span = wp.max(env_last[w] - env_first[w], 1)
    env_phase[w] = float(env_frame[w] - env_first[w]) / float(span)


@wp.kernel
def advance_and_terminate_kernel(
    # Model:
    bodies_per_world: int,
    coords_per_world: int,
    obj_body: int,
    min_steps_before_fail: int,
    max_speed: float,
    # Data in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    dofs_per_world: int,
    failed: wp.array[int],
    reward: wp.array[float],
    env_frame: wp.array[int],
    env_last: wp.array[int],
    env_step: wp.array[int],
    env_clip: wp.array[int],
    # Data out:
    done: wp.array[int],
    time_out: wp.array[int],
    nonfinite: wp.array[int],
    nonfinite_count: wp.array[int],
    clip_reward_sum: wp.array[float],
    clip_reward_count: wp.array[float],
):
    w = wp.tid()
    bad = int(0)  # 1: a non-finite state, 2: finite but a body faster than max_speed (1 wins over 2)
    fast = int(0)
    for b in range(bodies_per_world):
        x = body_q[w * bodies_per_world + b]
        v = body_qd[w * bodies_per_world + b]
        if not (_finite3(wp.transform_get_translation(x)) and _finite3(wp.spatial_top(v)) and _finite3(wp.spatial_bottom(v))):
            bad = 1
        elif wp.length(wp.spatial_top(v)) > max_speed:
            fast = 1
    for i in range(coords_per_world):
        if not wp.isfinite(joint_q[w * coords_per_world + i]):
            bad = 1
    for i in range(dofs_per_world):
        if not wp.isfinite(joint_qd[w * dofs_per_world + i]):
            bad = 1
    if bad == 0 and fast != 0:
        bad = 2
    nonfinite[w] = bad
    if bad != 0:
        wp.atomic_add(nonfinite_count, 0, 1)
        reward[w] = 0.0  # a blown-up world earns nothing (and never hands NaN to the learner)
    to = int(0)
    if env_frame[w] >= env_last[w]:
        to = 1
    fail = int(0)
    if failed[w] != 0 and env_step[w] >= min_steps_before_fail:
        fail = 1
    d = int(0)
    if to != 0 or fail != 0 or bad != 0:
        d = 1
    done[w] = d
    time_out[w] = to
    if bad == 0:
        c = env_clip[w]
        wp.atomic_add(clip_reward_sum, c, reward[w])
        wp.atomic_add(clip_reward_count, c, 1.0)


def _make_reset_worlds_kernel(multi_object: bool):
    """:data:`reset_worlds_kernel` (one object: ``clip_cdf`` [C] over every clip, ``obj_support`` [K]) or its
    multi-object twin: ``clip_cdf`` [P, C] and ``obj_support`` [P, K], one row per slot of the world pattern (world
    ``w`` reads row ``w % P``; a row's CDF is -1 before its object's clips and 1 after them, so the search lands in
    them only)."""
    ClipCdf = wp.array2d[float] if multi_object else wp.array[float]
    Support = wp.array2d[wp.vec4] if multi_object else wp.array[wp.vec4]
    slot_row, row_len, row_item = make_slot_readers(multi_object)

    @wp.kernel(module="unique")
    def reset_worlds_kernel(
        # Model:
        coords_per_world: int,
        dofs_per_world: int,
        num_fingers: int,
        num_tips: int,
        finger_lower: wp.array[float],
        finger_upper: wp.array[float],
        episode_len: int,
        fps: float,
        seed: int,
        clip_cdf: ClipCdf,
        clip_start: wp.array[int],
        clip_len: wp.array[int],
        clip_lam_p: wp.array[float],
        clip_lam_r: wp.array[float],
        clip_perturb_prob: wp.array[float],
        clip_wrist_amp_pos: wp.array[float],
        clip_wrist_amp_rot: wp.array[float],
        perturb_scale_arr: wp.array[float],
        amp_dof: float,
        amp_dof_vel: float,
        amp_obj_vel: float,
        amp_obj_rot: float,
        amp_obj_pos_free: float,
        amp_obj_pos_contact: float,
        force_clip: wp.array[int],
        force_frame: wp.array[int],
        obj_support: Support,
        rest_clearance: float,
        obj_scale: wp.array[float],
        # Data in:
        mask: wp.array[int],
        step_counter: wp.array[int],
        ref_wrist_pos: wp.array[wp.vec3],
        ref_wrist_quat: wp.array[wp.quat],
        ref_finger_q: wp.array2d[float],
        ref_obj_pos: wp.array[wp.vec3],
        ref_obj_quat: wp.array[wp.quat],
        ref_contact: wp.array2d[int],
        # Data out:
        joint_q: wp.array[float],
        joint_qd: wp.array[float],
        wrist_target_pos: wp.array[wp.vec3],
        wrist_target_quat: wp.array[wp.quat],
        env_clip: wp.array[int],
        env_frame: wp.array[int],
        env_first: wp.array[int],
        env_last: wp.array[int],
        env_step: wp.array[int],
        env_phase: wp.array[float],
        lam_p: wp.array[float],
        lam_r: wp.array[float],
    ):
        # one thread per world: the clip search and the draws are one sequential stream per world
        w = wp.tid()
        if mask[w] == 0:
            return
        # draws stay inline: a wp.func would get a copy of the RNG state and repeat the same number
        state = wp.rand_init(seed, w + step_counter[0] * mask.shape[0])
        row = slot_row(clip_cdf, w)
        c = force_clip[w]
        if c < 0:
            u = wp.randf(state)
            lo = int(0)
            hi = row_len(clip_cdf) - 1
            while lo < hi:
                mid = (lo + hi) // 2
                if row_item(clip_cdf, row, mid) < u:
                    lo = mid + 1
                else:
                    hi = mid
            c = lo
        start = clip_start[c]
        length = clip_len[c]
        f0 = force_frame[w]
        if f0 < 0:
            f0 = int(wp.randf(state) * float(wp.max(length - 1, 1)))
        f0 = wp.clamp(f0, 0, wp.max(length - 2, 0))
        frame = start + f0
        last = wp.min(frame + episode_len, start + length - 1)
        env_clip[w] = c
        env_frame[w] = frame
        env_first[w] = frame
        env_last[w] = last
        env_step[w] = 0
        env_phase[w] = 0.0
        lam_p[w] = clip_lam_p[c]
        lam_r[w] = clip_lam_r[c]

        nxt = wp.min(frame + 1, start + length - 1)
        perturb_scale = perturb_scale_arr[0]
        perturb = wp.randf(state) < clip_perturb_prob[c] * perturb_scale  # reset_fingers_kernel replays the draws to here
        in_contact = int(0)
        for f in range(num_tips):
            in_contact += ref_contact[frame, f]

        qo = w * coords_per_world
        do = w * dofs_per_world
        p = ref_wrist_pos[frame]
        r = ref_wrist_quat[frame]
        r_next = ref_wrist_quat[nxt]
        v = (ref_wrist_pos[nxt] - p) * fps
        if perturb:
            # noisy fingers need the stream's next 2 draws per finger, in order: here; the others are a plain copy,
            # reset_fingers_kernel's (world x finger)
            for i in range(num_fingers):
                q = ref_finger_q[frame, i]
                q += (2.0 * wp.randf(state) - 1.0) * amp_dof * perturb_scale
                qd = (2.0 * wp.randf(state) - 1.0) * amp_dof_vel * perturb_scale
                joint_q[qo + 6 + i] = wp.clamp(q, finger_lower[i], finger_upper[i])
                joint_qd[do + 6 + i] = qd

        op = ref_obj_pos[frame]
        oq = ref_obj_quat[frame]
        ov = (ref_obj_pos[nxt] - op) * fps
        s = obj_scale[w % obj_scale.shape[0]]
        if s != 1.0:
            # h: height of the origin above the object's lowest point in the reference orientation, nominal size; the
            # geometry scales about the origin, so a reference resting on the ground (z = 0) is scaled about its
            # contact point instead: the lowest point keeps its height
            h = float(-1.0e30)
            srow = slot_row(obj_support, w)
            for i in range(row_len(obj_support)):
                c4 = row_item(obj_support, srow, i)
                x = wp.quat_rotate(oq, wp.vec3(c4[0], c4[1], c4[2]))
                h = wp.max(h, c4[3] - x[2])
            if op[2] - h < rest_clearance:
                op = op + wp.vec3(0.0, 0.0, (s - 1.0) * h)
        ow = quat_to_rotvec(ref_obj_quat[nxt] * wp.quat_inverse(oq)) * fps  # world-frame angular velocity
        if perturb:
            amp = amp_obj_pos_free
            if in_contact > 0:
                amp = amp_obj_pos_contact
            op = op + wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), 0.0) * amp * perturb_scale
            axis = wp.vec3(0.0, 0.0, 1.0)  # in-plane only on contact frames, so the grasp survives
            if in_contact == 0:
                axis = wp.normalize(wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0)) + wp.vec3(1.0e-6, 0.0, 0.0))
            angle = (2.0 * wp.randf(state) - 1.0) * amp_obj_rot * perturb_scale
            oq = wp.normalize(quat_from_rotvec(axis * angle) * oq)
            ov = ov + wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0)) * amp_obj_vel * perturb_scale
        amp_wp = clip_wrist_amp_pos[c] * perturb_scale
        amp_wr = clip_wrist_amp_rot[c] * perturb_scale
        if perturb and (amp_wp > 0.0 or amp_wr > 0.0):
            # the stream's last draws, so the other skills' noise is the same with or without wrist noise
            p = p + wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0)) * amp_wp
            axis = wp.normalize(wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0)) + wp.vec3(1.0e-6, 0.0, 0.0))
            dq = quat_from_rotvec(axis * ((2.0 * wp.randf(state) - 1.0) * amp_wr))
            # in the wrist frame, on this frame and the next alike: the reference's angular velocity carries over
            r = wp.normalize(r * dq)
            r_next = wp.normalize(r_next * dq)
        e = euler_xyz_from_quat(r)
        joint_q[qo + 0] = p[0]
        joint_q[qo + 1] = p[1]
        joint_q[qo + 2] = p[2]
        joint_q[qo + 3] = e[0]
        joint_q[qo + 4] = e[1]
        joint_q[qo + 5] = e[2]
        er = euler_xyz_rates(r, r_next, fps)
        for k in range(3):
            joint_qd[do + k] = v[k]
            joint_qd[do + 3 + k] = er[k]
        # the accumulated wrist target starts where the wrist is (the release adds wrist actions to the current pose)
        wrist_target_pos[w] = p
        wrist_target_quat[w] = r
        oc = qo + 6 + num_fingers
        od = do + 6 + num_fingers
        joint_q[oc + 0] = op[0]
        joint_q[oc + 1] = op[1]
        joint_q[oc + 2] = op[2]
        joint_q[oc + 3] = oq[0]
        joint_q[oc + 4] = oq[1]
        joint_q[oc + 5] = oq[2]
        joint_q[oc + 6] = oq[3]
        joint_qd[od + 0] = ov[0]
        joint_qd[od + 1] = ov[1]
        joint_qd[od + 2] = ov[2]
        joint_qd[od + 3] = ow[0]
        joint_qd[od + 4] = ow[1]
        joint_qd[od + 5] = ow[2]

    return reset_worlds_kernel


reset_worlds_kernel = _make_reset_worlds_kernel(False)
"""Reference state initialisation of the masked worlds, one object shared by every world."""
reset_worlds_multi_object_kernel = _make_reset_worlds_kernel(True)
"""The same with one object per slot of the world pattern (``clip_cdf`` [P, C], ``obj_support`` [P, K])."""


@wp.kernel
def reset_fingers_kernel(
    # Model:
    coords_per_world: int,
    dofs_per_world: int,
    finger_lower: wp.array[float],
    finger_upper: wp.array[float],
    seed: int,
    clip_perturb_prob: wp.array[float],
    perturb_scale_arr: wp.array[float],
    force_clip: wp.array[int],
    force_frame: wp.array[int],
    # Data in:
    mask: wp.array[int],
    step_counter: wp.array[int],
    ref_finger_q: wp.array2d[float],
    env_clip: wp.array[int],
    env_frame: wp.array[int],
    # Data out:
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
):
    # (world, finger), after reset_worlds_kernel has written the masked worlds' clip and frame: the finger coordinates
    # of the worlds it does not perturb, consecutive threads on consecutive coordinates of a row (coalesced)
    worldid, fingerid = wp.tid()
    if mask[worldid] == 0:
        return
    # the perturbation decision, replayed from the world's stream: the clip and frame draws where they were sampled
    state = wp.rand_init(seed, worldid + step_counter[0] * mask.shape[0])
    if force_clip[worldid] < 0:
        wp.randf(state)
    if force_frame[worldid] < 0:
        wp.randf(state)
    if wp.randf(state) < clip_perturb_prob[env_clip[worldid]] * perturb_scale_arr[0]:
        return  # perturbed: reset_worlds_kernel wrote this world's fingers
    q = ref_finger_q[env_frame[worldid], fingerid]
    joint_q[worldid * coords_per_world + 6 + fingerid] = wp.clamp(q, finger_lower[fingerid], finger_upper[fingerid])
    joint_qd[worldid * dofs_per_world + 6 + fingerid] = 0.0


@wp.kernel
def articulation_mask_kernel(world_mask: wp.array[int], articulation_world: wp.array[int], out: wp.array[bool]):
    a = wp.tid()
    w = articulation_world[a]
    out[a] = w >= 0 and world_mask[w] != 0


@wp.kernel
def bump_counter_kernel(counter: wp.array[int]):
    counter[0] = counter[0] + 1


def advance_frame(m: MdpModel, d: MdpData) -> None:
    wp.launch(advance_frame_kernel, dim=m.num_envs, inputs=[d.env_frame, d.env_step, d.env_last, d.env_first, d.env_phase], device=d.env_frame.device)


def advance_and_terminate(m: MdpModel, d: MdpData, state) -> None:
    """Set ``d.done``, ``d.time_out``, ``d.nonfinite`` (1 non-finite state, 2 finite but a body over
    ``max_body_speed``; both reset the world) and accumulate per-clip rewards, from ``state`` (a Newton ``State``)."""
    wp.launch(
        advance_and_terminate_kernel,
        dim=m.num_envs,
        block_dim=PER_WORLD_BLOCK_DIM,
        inputs=[
            m.bodies_per_world,
            m.coords_per_world,
            m.obj_body,
            m.min_steps_before_fail,
            m.max_body_speed,
            state.body_q,
            state.body_qd,
            state.joint_q,
            state.joint_qd,
            m.dofs_per_world,
            d.failed,
            d.reward,
            d.env_frame,
            d.env_last,
            d.env_step,
            d.env_clip,
        ],
        outputs=[d.done, d.time_out, d.nonfinite, d.nonfinite_count, d.clip_reward_sum, d.clip_reward_count],
        device=d.done.device,
    )


def reset_worlds(m: MdpModel, d: MdpData, ref: Reference, state, mask: wp.array) -> None:
    """Re-initialise ``state``'s joint coordinates and velocities (a Newton ``State``) and the episode bookkeeping of
    the worlds where ``mask`` is nonzero (clip/frame from ``d.force_clip``/``d.force_frame`` where those are >= 0,
    else sampled), and set ``d.articulation_mask`` to their articulations. The caller then recomputes their body
    poses (forward kinematics under that mask) and clears their solver rows (:func:`clear_solver_rows`)."""
    dev = d.env_clip.device
    wp.launch(bump_counter_kernel, dim=1, inputs=[d.step_counter], device=dev)
    wp.launch(
        reset_worlds_multi_object_kernel if d.clip_cdf.ndim == 2 else reset_worlds_kernel,
        dim=m.num_envs,
        block_dim=PER_WORLD_BLOCK_DIM,
        inputs=[
            m.coords_per_world,
            m.dofs_per_world,
            m.num_fingers,
            m.num_tips,
            m.finger_lower,
            m.finger_upper,
            m.episode_length,
            m.fps,
            m.seed,
            d.clip_cdf,
            ref.clip_start,
            ref.clip_len,
            m.clip_lam_p,
            m.clip_lam_r,
            m.clip_perturb_prob,
            m.clip_wrist_amp_pos,
            m.clip_wrist_amp_rot,
            d.perturb_scale,
            m.amp_dof,
            m.amp_dof_vel,
            m.amp_obj_vel,
            m.amp_obj_rot,
            m.amp_obj_pos_free,
            m.amp_obj_pos_contact,
            d.force_clip,
            d.force_frame,
            m.obj_support,
            REST_CLEARANCE,
            m.obj_scale,
            mask,
            d.step_counter,
            ref.wrist_pos,
            ref.wrist_quat,
            ref.finger_q,
            ref.obj_pos,
            ref.obj_quat,
            ref.contact,
        ],
        outputs=[
            state.joint_q,
            state.joint_qd,
            d.wrist_target_pos,
            d.wrist_target_quat,
            d.env_clip,
            d.env_frame,
            d.env_first,
            d.env_last,
            d.env_step,
            d.env_phase,
            d.lam_p,
            d.lam_r,
        ],
        device=dev,
    )
    wp.launch(
        reset_fingers_kernel,
        dim=(m.num_envs, m.num_fingers),
        inputs=[
            m.coords_per_world,
            m.dofs_per_world,
            m.finger_lower,
            m.finger_upper,
            m.seed,
            m.clip_perturb_prob,
            d.perturb_scale,
            d.force_clip,
            d.force_frame,
            mask,
            d.step_counter,
            ref.finger_q,
            d.env_clip,
            d.env_frame,
        ],
        outputs=[state.joint_q, state.joint_qd],
        device=dev,
    )
    wp.launch(articulation_mask_kernel, dim=m.articulation_world.shape[0], inputs=[mask, m.articulation_world, d.articulation_mask], device=dev)


@wp.kernel
def clear_rows_kernel(mask_in: wp.array[int], rows_out: wp.array2d[float]):
    w, j = wp.tid()
    if mask_in[w] != 0:
        rows_out[w, j] = 0.0


SOLVER_ROWS = ("qacc_warmstart", "cqacc_warmstart")
"""Per-world MuJoCo-Warp arrays carried from one step to the next (each solve starts from the previous step's
accelerations) that a reset must clear: after a blow-up they hold NaN, and a reset that rewrote only the Newton
state left the world non-finite on every step after it (measured: one world reset 15 times in a row, each
first step NaN)."""


def clear_solver_rows(rows: list, mask: wp.array) -> None:
    """Zero the rows of ``mask``'s worlds in each [N, X] array of ``rows`` (the solver's step-to-step arrays,
    :data:`SOLVER_ROWS`; entries that are None or not [N, X > 0] are skipped)."""
    for r in rows:
        if r is not None and r.ndim == 2 and r.shape[0] == mask.shape[0] and r.shape[1] > 0:
            wp.launch(clear_rows_kernel, dim=r.shape, inputs=[mask, r], device=mask.device)
