"""Termination and reset, with fixed launch sizes and per-world masks.

* :func:`advance_and_terminate` moves every world to the next reference frame's bookkeeping, decides ``done``
  (tracking failure, end of the window, non-finite state) and accumulates per-clip reward for adaptive sampling.
* :func:`reset_worlds` re-initialises the masked worlds from a reference frame (reference state
  initialisation): a clip drawn from the sampling distribution, a random start frame, and the paper's initial
  state perturbations (finger angles ±π/8, finger velocities ±0.1 rad/s, object velocity ±0.02, object
  rotation ±0.02 rad, object position offsets larger on non-contact frames, and on the clips with wrist noise the
  wrist pose and its PD target ±2 cm per axis and ±π/12 rad), each applied with a probability. A scaled object
  whose reference rests on the ground starts with its lowest point where the reference's is. The object starts with
  the reference's velocity to second order (central difference; one-sided at a clip's first frame), so a flight
  starts on the reference's parabola; on a frame without reference contact whose reference acceleration is below
  :data:`FREE_FLIGHT_MAX_ACCEL` it is shifted by -a·h/2 (h the physics step), which the semi-implicit integrator's
  position update (x += h·v after v += h·a) adds back: a free flight then stays on the parabola instead of falling
  behind it by a·h·t/2.
"""

import warp as wp

from .math import PER_WORLD_BLOCK_DIM, euler_xyz_from_quat, euler_xyz_rates, make_slot_readers, quat_from_rotvec, quat_to_rotvec
from .types import DataStruct, MdpData, MdpModel, ModelStruct, PhysicsStruct, Reference, ReferenceStruct, physics

wp.set_module_options({"enable_backward": False})

FREE_FLIGHT_MAX_ACCEL = wp.constant(20.0)
"""A reference acceleration of the object below this [m/s²] on a frame without reference contact is a flight (gravity
and the spin's centripetal part); above it (an impact between frames) the start velocity is not corrected for the
integrator."""

REST_CLEARANCE = 0.005
"""A reference frame whose object's lowest point is less than this above the ground rests on it [m]: a scaled object
starts there with its lowest point at the reference's height."""


@wp.func
def _finite3(v: wp.vec3) -> bool:
    return wp.isfinite(v[0]) and wp.isfinite(v[1]) and wp.isfinite(v[2])


@wp.kernel
def advance_frame_kernel(d: DataStruct):
    w = wp.tid()
    d.env_frame[w] = wp.min(d.env_frame[w] + 1, d.env_last[w])
    d.env_step[w] = d.env_step[w] + 1
    span = wp.max(d.env_last[w] - d.env_first[w], 1)
    d.env_phase[w] = float(d.env_frame[w] - d.env_first[w]) / float(span)


@wp.kernel
def advance_and_terminate_kernel(m: ModelStruct, sim: PhysicsStruct, d: DataStruct):
    # reads d's failure flags, episode and reward (zeroed where the state blew up); writes done, time_out, nonfinite
    # and the per-clip reward sums
    w = wp.tid()
    nb = m.bodies_per_world
    nq = m.coords_per_world
    nv = m.dofs_per_world
    bad = int(0)  # 1: a non-finite state, 2: finite but a body faster than max_body_speed (1 wins over 2)
    fast = int(0)
    for b in range(nb):
        x = sim.body_q[w * nb + b]
        v = sim.body_qd[w * nb + b]
        if not (_finite3(wp.transform_get_translation(x)) and _finite3(wp.spatial_top(v)) and _finite3(wp.spatial_bottom(v))):
            bad = 1
        elif wp.length(wp.spatial_top(v)) > m.max_body_speed:
            fast = 1
    for i in range(nq):
        if not wp.isfinite(sim.joint_q[w * nq + i]):
            bad = 1
    for i in range(nv):
        if not wp.isfinite(sim.joint_qd[w * nv + i]):
            bad = 1
    if bad == 0 and fast != 0:
        bad = 2
    d.nonfinite[w] = bad
    if bad != 0:
        wp.atomic_add(d.nonfinite_count, 0, 1)
        d.reward[w] = 0.0  # a blown-up world earns nothing (and never hands NaN to the learner)
    to = int(0)
    if d.env_frame[w] >= d.env_last[w]:
        to = 1
    fail = int(0)
    if d.failed[w] != 0 and d.env_step[w] >= m.min_steps_before_fail:
        fail = 1
    done = int(0)
    if to != 0 or fail != 0 or bad != 0:
        done = 1
    d.done[w] = done
    d.time_out[w] = to
    if bad == 0:
        c = d.env_clip[w]
        wp.atomic_add(d.clip_reward_sum, c, d.reward[w])
        wp.atomic_add(d.clip_reward_count, c, 1.0)


def _make_reset_worlds_kernel(multi_object: bool):
    """:data:`reset_worlds_kernel` (one object: ``clip_cdf`` [C] over every clip, ``obj_support`` [K]) or its
    multi-object twin: ``clip_cdf`` [P, C] and ``obj_support`` [P, K], one row per slot of the world pattern (world
    ``w`` reads row ``w % P``; a row's CDF is -1 before its object's clips and 1 after them, so the search lands in
    them only)."""
    ClipCdf = wp.array2d[float] if multi_object else wp.array[float]
    Support = wp.array2d[wp.vec4] if multi_object else wp.array[wp.vec4]
    slot_row, row_len, row_item = make_slot_readers(multi_object)

    @wp.kernel(module="unique")
    def reset_worlds_kernel(m: ModelStruct, clip_cdf: ClipCdf, obj_support: Support, ref: ReferenceStruct, mask: wp.array[int], sim: PhysicsStruct,
                            d: DataStruct):
        # one thread per world: the clip search and the draws are one sequential stream per world. Reads d's forced
        # clips and frames, step counter and perturbation scale; writes the masked worlds' joints in sim and their
        # episode, wrist target and λ in d
        w = wp.tid()
        if mask[w] == 0:
            return
        # draws stay inline: a wp.func would get a copy of the RNG state and repeat the same number
        state = wp.rand_init(m.seed, w + d.step_counter[0] * mask.shape[0])
        row = slot_row(clip_cdf, w)
        c = d.force_clip[w]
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
        start = ref.clip_start[c]
        length = ref.clip_len[c]
        f0 = d.force_frame[w]
        if f0 < 0:
            # one draw either way (reset_fingers_kernel replays the count): below first_frame_prob the clip's first
            # frame, else the rest of the draw spread over the clip (p = 0: the draw itself)
            u = wp.randf(state)
            p0 = m.first_frame_prob
            f0 = int(0)
            if u >= p0:
                f0 = int((u - p0) / (1.0 - p0) * float(wp.max(length - 1, 1)))
        f0 = wp.clamp(f0, 0, wp.max(length - 2, 0))
        frame = start + f0
        last = wp.min(frame + m.episode_length, start + length - 1)
        d.env_clip[w] = c
        d.env_frame[w] = frame
        d.env_first[w] = frame
        d.env_last[w] = last
        d.env_step[w] = 0
        d.env_phase[w] = 0.0
        d.lam_p[w] = m.clip_lam_p[c]
        d.lam_r[w] = m.clip_lam_r[c]

        nxt = wp.min(frame + 1, start + length - 1)
        perturb_scale = d.perturb_scale[0]
        perturb = wp.randf(state) < m.clip_perturb_prob[c] * perturb_scale  # reset_fingers_kernel replays the draws to here
        in_contact = int(0)
        for f in range(m.num_tips):
            in_contact += ref.contact[frame, f]

        qo = w * m.coords_per_world
        do = w * m.dofs_per_world
        p = ref.wrist_pos[frame]
        r = ref.wrist_quat[frame]
        r_next = ref.wrist_quat[nxt]
        v = (ref.wrist_pos[nxt] - p) * m.fps
        if perturb:
            # noisy fingers need the stream's next 2 draws per finger, in order: here; the others are a plain copy,
            # reset_fingers_kernel's (world x finger)
            for i in range(m.num_fingers):
                q = ref.finger_q[frame, i]
                q += (2.0 * wp.randf(state) - 1.0) * m.amp_dof * perturb_scale
                qd = (2.0 * wp.randf(state) - 1.0) * m.amp_dof_vel * perturb_scale
                sim.joint_q[qo + 6 + i] = wp.clamp(q, m.finger_lower[i], m.finger_upper[i])
                sim.joint_qd[do + 6 + i] = qd

        op = ref.obj_pos[frame]
        oq = ref.obj_quat[frame]
        acc = wp.vec3(0.0, 0.0, 0.0)
        if frame > start:  # central differences: exact on a parabola
            pm = ref.obj_pos[frame - 1]
            ov = (ref.obj_pos[nxt] - pm) * (0.5 * m.fps)
            acc = (ref.obj_pos[nxt] - 2.0 * op + pm) * (m.fps * m.fps)
        elif frame + 2 <= start + length - 1:  # the clip's first frame: one-sided, second order
            p1 = ref.obj_pos[frame + 1]
            p2 = ref.obj_pos[frame + 2]
            ov = (4.0 * p1 - 3.0 * op - p2) * (0.5 * m.fps)
            acc = (op - 2.0 * p1 + p2) * (m.fps * m.fps)
        else:
            ov = (ref.obj_pos[nxt] - op) * m.fps
        if in_contact == 0 and wp.length(acc) < FREE_FLIGHT_MAX_ACCEL:
            ov = ov - acc * (0.5 / (m.fps * float(wp.max(m.substeps, 1))))
        s = m.obj_scale[w % m.obj_scale.shape[0]]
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
            if op[2] - h < REST_CLEARANCE:
                op = op + wp.vec3(0.0, 0.0, (s - 1.0) * h)
        ow = quat_to_rotvec(ref.obj_quat[nxt] * wp.quat_inverse(oq)) * m.fps  # world-frame angular velocity
        if perturb:
            amp = m.amp_obj_pos_free
            if in_contact > 0:
                amp = m.amp_obj_pos_contact
            op = op + wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), 0.0) * amp * perturb_scale
            axis = wp.vec3(0.0, 0.0, 1.0)  # in-plane only on contact frames, so the grasp survives
            if in_contact == 0:
                axis = wp.normalize(wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0)) + wp.vec3(1.0e-6, 0.0, 0.0))
            angle = (2.0 * wp.randf(state) - 1.0) * m.amp_obj_rot * perturb_scale
            oq = wp.normalize(quat_from_rotvec(axis * angle) * oq)
            ov = ov + wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0)) * m.amp_obj_vel * perturb_scale
        amp_wp = m.clip_wrist_amp_pos[c] * perturb_scale
        amp_wr = m.clip_wrist_amp_rot[c] * perturb_scale
        if perturb and (amp_wp > 0.0 or amp_wr > 0.0):
            # the stream's last draws, so the other skills' noise is the same with or without wrist noise
            p = p + wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0)) * amp_wp
            axis = wp.normalize(wp.vec3((2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0), (2.0 * wp.randf(state) - 1.0)) + wp.vec3(1.0e-6, 0.0, 0.0))
            dq = quat_from_rotvec(axis * ((2.0 * wp.randf(state) - 1.0) * amp_wr))
            # in the wrist frame, on this frame and the next alike: the reference's angular velocity carries over
            r = wp.normalize(r * dq)
            r_next = wp.normalize(r_next * dq)
        e = euler_xyz_from_quat(r)
        sim.joint_q[qo + 0] = p[0]
        sim.joint_q[qo + 1] = p[1]
        sim.joint_q[qo + 2] = p[2]
        sim.joint_q[qo + 3] = e[0]
        sim.joint_q[qo + 4] = e[1]
        sim.joint_q[qo + 5] = e[2]
        er = euler_xyz_rates(r, r_next, m.fps)
        for k in range(3):
            sim.joint_qd[do + k] = v[k]
            sim.joint_qd[do + 3 + k] = er[k]
        # the accumulated wrist target starts where the wrist is (the release adds wrist actions to the current pose)
        d.wrist_target_pos[w] = p
        d.wrist_target_quat[w] = r
        oc = qo + 6 + m.num_fingers
        od = do + 6 + m.num_fingers
        sim.joint_q[oc + 0] = op[0]
        sim.joint_q[oc + 1] = op[1]
        sim.joint_q[oc + 2] = op[2]
        sim.joint_q[oc + 3] = oq[0]
        sim.joint_q[oc + 4] = oq[1]
        sim.joint_q[oc + 5] = oq[2]
        sim.joint_q[oc + 6] = oq[3]
        sim.joint_qd[od + 0] = ov[0]
        sim.joint_qd[od + 1] = ov[1]
        sim.joint_qd[od + 2] = ov[2]
        sim.joint_qd[od + 3] = ow[0]
        sim.joint_qd[od + 4] = ow[1]
        sim.joint_qd[od + 5] = ow[2]

    return reset_worlds_kernel


reset_worlds_kernel = _make_reset_worlds_kernel(False)
"""Reference state initialisation of the masked worlds, one object shared by every world."""
reset_worlds_multi_object_kernel = _make_reset_worlds_kernel(True)
"""The same with one object per slot of the world pattern (``clip_cdf`` [P, C], ``obj_support`` [P, K])."""


@wp.kernel
def reset_fingers_kernel(m: ModelStruct, ref: ReferenceStruct, mask: wp.array[int], sim: PhysicsStruct, d: DataStruct):
    # (world, finger), after reset_worlds_kernel has written the masked worlds' clip and frame: the finger coordinates
    # of the worlds it does not perturb, consecutive threads on consecutive coordinates of a row (coalesced)
    worldid, fingerid = wp.tid()
    if mask[worldid] == 0:
        return
    # the perturbation decision, replayed from the world's stream: the clip and frame draws where they were sampled
    state = wp.rand_init(m.seed, worldid + d.step_counter[0] * mask.shape[0])
    if d.force_clip[worldid] < 0:
        wp.randf(state)
    if d.force_frame[worldid] < 0:
        wp.randf(state)
    if wp.randf(state) < m.clip_perturb_prob[d.env_clip[worldid]] * d.perturb_scale[0]:
        return  # perturbed: reset_worlds_kernel wrote this world's fingers
    q = ref.finger_q[d.env_frame[worldid], fingerid]
    sim.joint_q[worldid * m.coords_per_world + 6 + fingerid] = wp.clamp(q, m.finger_lower[fingerid], m.finger_upper[fingerid])
    sim.joint_qd[worldid * m.dofs_per_world + 6 + fingerid] = 0.0


@wp.kernel
def articulation_mask_kernel(world_mask: wp.array[int], articulation_world: wp.array[int], articulation_mask: wp.array[bool]):
    a = wp.tid()
    w = articulation_world[a]
    articulation_mask[a] = w >= 0 and world_mask[w] != 0


@wp.kernel
def bump_counter_kernel(counter: wp.array[int]):
    counter[0] = counter[0] + 1


def advance_frame(m: MdpModel, d: MdpData) -> None:
    wp.launch(advance_frame_kernel, dim=m.num_envs, inputs=[d.struct], device=d.env_frame.device)


def advance_and_terminate(m: MdpModel, d: MdpData, state) -> None:
    """Set ``d.done``, ``d.time_out``, ``d.nonfinite`` (1 non-finite state, 2 finite but a body over
    ``max_body_speed``; both reset the world) and accumulate per-clip rewards, from ``state`` (a Newton ``State``)."""
    wp.launch(advance_and_terminate_kernel, dim=m.num_envs, block_dim=PER_WORLD_BLOCK_DIM, inputs=[m.struct, physics(state), d.struct],
              device=d.done.device)


def reset_worlds(m: MdpModel, d: MdpData, ref: Reference, state, mask: wp.array) -> None:
    """Re-initialise ``state``'s joint coordinates and velocities (a Newton ``State``) and the episode bookkeeping of
    the worlds where ``mask`` is nonzero (clip/frame from ``d.force_clip``/``d.force_frame`` where those are >= 0,
    else sampled), and set ``d.articulation_mask`` to their articulations. The caller then recomputes their body
    poses (forward kinematics under that mask) and clears their solver rows (:func:`clear_solver_rows`)."""
    dev = d.env_clip.device
    sim = physics(state)
    wp.launch(bump_counter_kernel, dim=1, inputs=[d.step_counter], device=dev)
    wp.launch(
        reset_worlds_multi_object_kernel if d.clip_cdf.ndim == 2 else reset_worlds_kernel,
        dim=m.num_envs,
        block_dim=PER_WORLD_BLOCK_DIM,
        inputs=[m.struct, d.clip_cdf, m.obj_support, ref.struct, mask, sim, d.struct],
        device=dev,
    )
    wp.launch(reset_fingers_kernel, dim=(m.num_envs, m.num_fingers), inputs=[m.struct, ref.struct, mask, sim, d.struct], device=dev)
    wp.launch(articulation_mask_kernel, dim=m.articulation_world.shape[0], inputs=[mask, m.articulation_world, d.articulation_mask], device=dev)


@wp.kernel
def clear_rows_kernel(mask: wp.array[int], rows: wp.array2d[float]):
    w, j = wp.tid()
    if mask[w] != 0:
        rows[w, j] = 0.0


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
