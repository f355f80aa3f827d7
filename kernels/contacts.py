"""Per-world fingertip/object contact flags and forces from Newton's contact rows.

One thread per contact row. A row whose shape pair is (fingertip shape of world w, object shape of world w)
adds its force to ``tip_force[w, f]`` (world frame, the force the object exerts on the fingertip) and marks
``tip_contact[w, f]``; any hand-shape/object row marks ``hand_contact[w]``. Rows with a non-finite force (a
world blowing up in this substep; its state is caught and reset by ``advance_and_terminate``) are skipped, so no
NaN reaches the observations.
"""

import warp as wp

from .types import DataStruct, MdpData, MdpModel, ModelStruct

wp.set_module_options({"enable_backward": False})


@wp.kernel
def fingertip_contacts_kernel(
    m: ModelStruct,
    # Newton's contact rows:
    contact_count: wp.array[int],
    contact_shape0: wp.array[int],
    contact_shape1: wp.array[int],
    contact_force: wp.array[wp.spatial_vector],
    # Data out (tip_force, tip_contact, hand_contact):
    d: DataStruct,
):
    cid = wp.tid()
    if cid >= contact_count[0]:
        return
    s0 = contact_shape0[cid]
    s1 = contact_shape1[cid]
    if s0 < 0 or s1 < 0:
        return
    # role: 1 hand, 2 object, 0 other (ground)
    r0 = m.shape_role[s0]
    r1 = m.shape_role[s1]
    sign = 1.0
    hand_shape = s0
    if r0 == 2 and r1 == 1:
        hand_shape = s1
        sign = -1.0
    elif not (r0 == 1 and r1 == 2):
        return
    worldid = m.shape_world[hand_shape]
    f = wp.spatial_top(contact_force[cid]) * sign
    if not (wp.isfinite(f[0]) and wp.isfinite(f[1]) and wp.isfinite(f[2])):
        return
    if wp.length(f) < m.contact_force_threshold:
        return
    d.hand_contact[worldid] = 1
    tip = m.shape_tip[hand_shape]
    if tip >= 0:
        wp.atomic_add(d.tip_force, worldid, tip, f)
        d.tip_contact[worldid, tip] = 1


def fingertip_contacts(m: MdpModel, d: MdpData, contacts, contact_force: wp.array) -> None:
    """Zero and refill ``d.tip_force``, ``d.tip_contact``, ``d.hand_contact`` from the last substep's contacts
    (Newton ``Contacts``, rows ``rigid_contact_*``) and their forces ``contact_force`` [rows] (spatial vectors)."""
    d.tip_force.zero_()
    d.tip_contact.zero_()
    d.hand_contact.zero_()
    rows = [contacts.rigid_contact_count, contacts.rigid_contact_shape0, contacts.rigid_contact_shape1, contact_force]
    wp.launch(fingertip_contacts_kernel, dim=contacts.rigid_contact_max, inputs=[m.struct, *rows, d.struct], device=d.tip_force.device)


OVERFLOW_BITS = 32
"""Bits of SolverMuJoCo's per-world overflow mask counted apart (``hot_warp.env.overflow_bit_names``)."""


@wp.kernel
def count_overflow_kernel(overflow: wp.array[wp.int32], overflow_count: wp.array[int], overflow_bits: wp.array[int]):
    w = wp.tid()
    ov = overflow[w]
    if ov != 0:
        wp.atomic_add(overflow_count, 0, 1)
        for b in range(OVERFLOW_BITS):
            if (ov >> b) & 1 != 0:
                wp.atomic_add(overflow_bits, b, 1)


def count_overflow(d: MdpData, overflow: wp.array) -> None:
    """Count worlds whose last substep overflowed a solver capacity or limit (``overflow`` [N], SolverMuJoCo's
    per-world mask): ``d.overflow_count[0]`` in all, ``d.overflow_bits[b]`` per bit of the mask (names:
    ``hot_warp.env.overflow_bit_names``)."""
    wp.launch(count_overflow_kernel, dim=overflow.shape[0], inputs=[overflow], outputs=[d.overflow_count, d.overflow_bits], device=overflow.device)
