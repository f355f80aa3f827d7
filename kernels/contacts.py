"""Per-world fingertip/object contact flags and forces from Newton's contact rows.

One thread per contact row. A row whose shape pair is (fingertip shape of world w, object shape of world w)
adds its force to ``tip_force[w, f]`` (world frame, the force the object exerts on the fingertip) and marks
``tip_contact[w, f]``; any hand-shape/object row marks ``hand_contact[w]``. Rows with a non-finite force (a
world blowing up in this substep; its state is caught and reset by ``advance_and_terminate``) are skipped, so no
NaN reaches the observations.
"""

import functools

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def fingertip_contacts_kernel(
    # Model:
    shape_tip: wp.array[int],
    shape_role: wp.array[int],
    shape_world: wp.array[int],
    force_threshold: float,
    # Data in:
    contact_count: wp.array[int],
    contact_shape0: wp.array[int],
    contact_shape1: wp.array[int],
    contact_force: wp.array[wp.spatial_vector],
    # Data out:
    tip_force: wp.array2d[wp.vec3],
    tip_contact: wp.array2d[int],
    hand_contact: wp.array[int],
):
    cid = wp.tid()
    if cid >= contact_count[0]:
        return
    s0 = contact_shape0[cid]
    s1 = contact_shape1[cid]
    if s0 < 0 or s1 < 0:
        return
    # role: 1 hand, 2 object, 0 other (ground)
    r0 = shape_role[s0]
    r1 = shape_role[s1]
    sign = 1.0
    hand_shape = s0
    if r0 == 2 and r1 == 1:
        hand_shape = s1
        sign = -1.0
    elif not (r0 == 1 and r1 == 2):
        return
    worldid = shape_world[hand_shape]
    f = wp.spatial_top(contact_force[cid]) * sign
    if not (wp.isfinite(f[0]) and wp.isfinite(f[1]) and wp.isfinite(f[2])):
        return
    if wp.length(f) < force_threshold:
        return
    hand_contact[worldid] = 1
    tip = shape_tip[hand_shape]
    if tip >= 0:
        wp.atomic_add(tip_force, worldid, tip, f)
        tip_contact[worldid, tip] = 1


def fingertip_contacts(env) -> None:
    """Zero and refill ``env.tip_force``, ``env.tip_contact``, ``env.hand_contact`` from the last substep's contacts."""
    env.tip_force.zero_()
    env.tip_contact.zero_()
    env.hand_contact.zero_()
    wp.launch(
        fingertip_contacts_kernel,
        dim=env.contacts.rigid_contact_max,
        inputs=[
            env.shape_tip,
            env.shape_role,
            env.model.shape_world,
            env.cfg.contact_force_threshold,
            env.contacts.rigid_contact_count,
            env.contacts.rigid_contact_shape0,
            env.contacts.rigid_contact_shape1,
            env.contact_force,
        ],
        outputs=[env.tip_force, env.tip_contact, env.hand_contact],
        device=env.device,
    )


OVERFLOW_BITS = 32
"""Bits of SolverMuJoCo's per-world overflow mask counted apart (:func:`overflow_bit_names`)."""


@wp.kernel
def count_overflow_kernel(overflow: wp.array[wp.int32], count: wp.array[int], bits: wp.array[int]):
    w = wp.tid()
    ov = overflow[w]
    if ov != 0:
        wp.atomic_add(count, 0, 1)
        for b in range(OVERFLOW_BITS):
            if (ov >> b) & 1 != 0:
                wp.atomic_add(bits, b, 1)


def count_overflow(env) -> None:
    """Count worlds whose last substep overflowed a solver capacity or limit: ``env.overflow_count[0]`` in all,
    ``env.overflow_bits[b]`` per bit of the mask (names: :func:`overflow_bit_names`)."""
    wp.launch(count_overflow_kernel, dim=env.overflow.shape[0], inputs=[env.overflow], outputs=[env.overflow_count, env.overflow_bits], device=env.device)


@functools.cache
def overflow_bit_names() -> dict[int, str]:
    """Bit index -> lower-case name of SolverMuJoCo's overflow mask: MuJoCo-Warp's ``OverflowType`` in bits 0-15
    (``nefc`` = njmax, ``iterations``/``ls_iterations`` = the solver stopped at its iteration limit, ...) and
    Newton's ``SolverMuJoCo.OverflowBits`` above (``solver_nconmax``, ``contact_pipeline``)."""
    names = {}
    try:
        import mujoco_warp  # noqa: PLC0415

        names.update({int(f.value).bit_length() - 1: f.name.lower() for f in mujoco_warp.OverflowType})
    except (ImportError, AttributeError):
        pass
    try:
        from newton.solvers import SolverMuJoCo  # noqa: PLC0415

        names.update({int(f.value).bit_length() - 1: f.name.lower() for f in SolverMuJoCo.OverflowBits})
    except (ImportError, AttributeError):
        pass
    return names
