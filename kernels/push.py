"""Random pushes on the object while Move clips are tracked (domain randomisation, paper §"Domain randomization").

Once per policy step, every world tracking a clip whose skill is pushed (``clip_push_force[c] > 0``: Move) starts
a push with probability ``prob · s`` (``s`` the curriculum's perturbation scale, ``perturb_scale[0]``): a force of
magnitude ``U(0, 1) · clip_push_force[c] · s`` [N] in a uniformly random direction, at the object's centre of mass,
held for that policy step (both substeps); with ``push_held_only`` only while the reference holds the object (two
or more fingertip contact labels at the world's frame; the draws are the same either way). Other worlds, and those
whose ``push_off`` is set, get zero. ``apply_pushes`` writes the force into
``State.body_f`` after each substep's ``clear_forces`` (SolverMuJoCo passes it on as ``xfrc_applied``).
"""

import warp as wp

from .math import PER_WORLD_BLOCK_DIM
from .types import DataStruct, MdpData, MdpModel, ModelStruct, PhysicsStruct, Reference, ReferenceStruct, physics

wp.set_module_options({"enable_backward": False})

PUSH_STREAM = 7919
"""Offset of the push RNG stream from the reset stream (same seed and counter)."""


@wp.kernel
def draw_pushes_kernel(m: ModelStruct, ref: ReferenceStruct, d: DataStruct):
    # reads the perturbation scale, the RNG counter, each world's clip (and frame's contact labels); writes d.push_force
    w = wp.tid()
    n = d.push_force.shape[0]
    state = wp.rand_init(m.seed + PUSH_STREAM, w + d.step_counter[0] * n)
    s = d.perturb_scale[0]
    fmax = m.clip_push_force[d.env_clip[w]] * s
    f = wp.vec3(0.0, 0.0, 0.0)
    u = wp.randf(state)
    if fmax > 0.0 and u < m.push_prob * s:
        dirn = wp.vec3(wp.randn(state), wp.randn(state), wp.randn(state))
        mag = wp.randf(state) * fmax
        length = wp.length(dirn)
        if length > 1.0e-6:
            f = dirn * (mag / length)
    if d.push_off[w] != 0:
        f = wp.vec3(0.0, 0.0, 0.0)
    if m.push_held_only != 0:
        frame = d.env_frame[w]
        tips = int(0)
        for i in range(ref.contact.shape[1]):
            tips += wp.where(ref.contact[frame, i] != 0, 1, 0)
        if tips < 2:
            f = wp.vec3(0.0, 0.0, 0.0)
    d.push_force[w] = f


@wp.kernel
def apply_pushes_kernel(m: ModelStruct, d: DataStruct, sim: PhysicsStruct):
    w = wp.tid()
    sim.body_f[w * m.bodies_per_world + m.obj_body] = wp.spatial_vector(d.push_force[w], wp.vec3(0.0, 0.0, 0.0))


def draw_pushes(m: MdpModel, d: MdpData, ref: Reference) -> None:
    """Draw this policy step's push per world into ``d.push_force``."""
    wp.launch(draw_pushes_kernel, dim=m.num_envs, block_dim=PER_WORLD_BLOCK_DIM, inputs=[m.struct, ref.struct, d.struct],
              device=d.push_force.device)


def apply_pushes(m: MdpModel, d: MdpData, state) -> None:
    """Write ``d.push_force`` as the object's external force in ``state.body_f`` (a Newton ``State``; call after
    clear_forces)."""
    wp.launch(apply_pushes_kernel, dim=m.num_envs, block_dim=PER_WORLD_BLOCK_DIM, inputs=[m.struct, d.struct, physics(state)],
              device=d.push_force.device)
