"""Random pushes on the object while Move clips are tracked (domain randomisation, paper §"Domain randomization").

Once per policy step, every world tracking a clip whose skill is pushed (``clip_push_force[c] > 0``: Move) starts
a push with probability ``prob · s`` (``s`` the curriculum's perturbation scale, ``perturb_scale[0]``): a force of
magnitude ``U(0, 1) · clip_push_force[c] · s`` [N] in a uniformly random direction, at the object's centre of mass,
held for that policy step (both substeps). Other worlds get zero. ``apply_pushes`` writes the force into
``State.body_f`` after each substep's ``clear_forces`` (SolverMuJoCo passes it on as ``xfrc_applied``).
"""

import warp as wp

from .math import PER_WORLD_BLOCK_DIM
from .types import MdpData, MdpModel

wp.set_module_options({"enable_backward": False})

PUSH_STREAM = 7919
"""Offset of the push RNG stream from the reset stream (same seed and counter)."""


@wp.kernel
def draw_pushes_kernel(
    # Model:
    seed: int,
    prob: float,
    clip_push_force_in: wp.array[float],
    # Data in:
    perturb_scale_in: wp.array[float],
    step_counter_in: wp.array[int],
    env_clip_in: wp.array[int],
    # Data out:
    push_force_out: wp.array[wp.vec3],
):
    w = wp.tid()
    n = push_force_out.shape[0]
    state = wp.rand_init(seed + PUSH_STREAM, w + step_counter_in[0] * n)
    s = perturb_scale_in[0]
    fmax = clip_push_force_in[env_clip_in[w]] * s
    f = wp.vec3(0.0, 0.0, 0.0)
    u = wp.randf(state)
    if fmax > 0.0 and u < prob * s:
        d = wp.vec3(wp.randn(state), wp.randn(state), wp.randn(state))
        m = wp.randf(state) * fmax
        length = wp.length(d)
        if length > 1.0e-6:
            f = d * (m / length)
    push_force_out[w] = f


@wp.kernel
def apply_pushes_kernel(
    # Model:
    bodies_per_world: int,
    obj_body: int,
    # Data in:
    push_force_in: wp.array[wp.vec3],
    # Data out:
    body_f_out: wp.array[wp.spatial_vector],
):
    w = wp.tid()
    body_f_out[w * bodies_per_world + obj_body] = wp.spatial_vector(push_force_in[w], wp.vec3(0.0, 0.0, 0.0))


def draw_pushes(m: MdpModel, d: MdpData) -> None:
    """Draw this policy step's push per world into ``d.push_force``."""
    wp.launch(
        draw_pushes_kernel,
        dim=m.num_envs,
        block_dim=PER_WORLD_BLOCK_DIM,
        inputs=[m.seed, m.push_prob, m.clip_push_force, d.perturb_scale, d.step_counter, d.env_clip],
        outputs=[d.push_force],
        device=d.push_force.device,
    )


def apply_pushes(m: MdpModel, d: MdpData, state) -> None:
    """Write ``d.push_force`` as the object's external force in ``state.body_f`` (a Newton ``State``; call after
    clear_forces)."""
    wp.launch(
        apply_pushes_kernel,
        dim=m.num_envs,
        block_dim=PER_WORLD_BLOCK_DIM,
        inputs=[m.bodies_per_world, m.obj_body, d.push_force],
        outputs=[state.body_f],
        device=d.push_force.device,
    )
