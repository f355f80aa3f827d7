"""In-simulation hold test for grasp candidates (HOP's "Filtering and Refining Grasp Poses", filter part).

Each candidate gets its own Newton world (hand + object, no ground, worlds do not interact), simulated with
:class:`newton.solvers.SolverMuJoCo` (MuJoCo-Warp; on ``device="cpu"`` it runs on the Warp CPU device).

The hold test, per grasp (physics step ``HoldTestConfig.dt``, 1/120 s by default):

1. **Placement.** The object sits at the world origin with identity orientation (the grasp set's frame);
   the hand's joint coordinates are the grasp (wrist D6 = translation, then intrinsic XYZ Euler angles of
   the wrist rotation; finger DoF in spec order), all velocities zero. Gravity is off for the whole run:
   the hand is gravity-compensated anyway, and every load on the object is an explicit force
   (``state.body_f``) so that its direction can change per phase.
2. **Targets.** The wrist PD targets are the grasp's wrist pose (the wrist is held in place by its drive). The
   finger PD targets are the grasp's ``finger_q`` plus ``squeeze`` (default 0.3 rad) on the flexion DoF
   (:func:`flexion_mask`: names ending in ``_flex``, else the most common joint axis) of every body that touches
   the object (collider within ``touch_tol`` = 5 mm, :func:`touching_bodies`) and of its ancestors, clipped to the
   limits: the touching fingers keep pushing into the object (a PD torque of about ``ke · squeeze`` per joint),
   the others keep their pose. ``squeeze_mode="balanced"`` instead offsets every joint of a finger's chain by the
   torque that would press its contacts with normal forces that cancel (:func:`balanced_squeeze`, ``grip_force`` N
   in total); it verified no more grasps, so it is off (docs/experiments/grasp-yield.md).
3. **Settle** (``settle_s`` = 0.5 s, no external force). The object's pose relative to the wrist at the end
   is the *settled* pose. It must lie within ``max_settle_shift`` (5 cm) and ``max_settle_rotation`` (45°)
   of the grasp's pose: squeezing fingers legitimately pull the object 0.5–2 cm towards the palm, but a
   grasp that only holds after the object jumped somewhere else is not the candidate any more.
4. **Hold** (``phase_s`` = 0.5 s per phase): the object's weight ``m·g`` (g = 9.81 m/s²) is applied along
   +x, −x, +y, −y, +z, −z in turn, plus a random perturbation force of magnitude ``perturb`` × m·g
   (default 0.3) in a uniformly random direction, re-drawn every 0.1 s.
5. **Carry** (``carry_moves``, off by default; ``hop filter --carry-moves N``): the wrist's PD targets, updated at the
   env's 60 Hz, turn the grasp by ``carry_angle`` (120°) about a random axis through the object's centre and move it
   ``carry_distance`` (0.3 m), minimum-jerk over ``carry_s`` (1 s), N times in a row, while the object's weight pulls
   along a fixed random direction: a Move clip's motion (:func:`carry_targets`). The static loads of step 4 do not
   see what this does; it is what showed that the wrist needs armature (``wrist_armature``,
   docs/experiments/move-drops.md).
6. **Verdict.** A grasp passes iff, at every check (every ``check_every`` steps) of every hold phase, the object's
   pose relative to the wrist stays within ``max_shift`` and ``max_rotation`` of the settled pose (in the carry
   phase, checked every control step: ``carry_max_shift`` and ``carry_max_rotation``), the simulation stays finite,
   and MuJoCo-Warp reported no capacity overflow in that world.
7. **Verification** (``verify``, off by default; ``hop filter --verify-only`` for a filtered set): each passing
   grasp is tested again (steps 3–6) from the configuration that will be stored — the settled wrist pose, the
   fingers starting at their settled angles and driven to the squeezed targets, no further squeeze — which is
   how the tracking env resets a clip.
   ``held`` is True only if it passes again in each of ``verify_draws`` (3) perturbation draws: the first verdict
   alone is fragile (docs/experiments/grasp-yield.md).
8. **Force closure** (``force_closure``, on by default): the hand–object contacts that carry force at the end of the
   settle phase (of the verification re-test with ``verify``, which starts from the stored configuration) are stored
   with the grasp (``hold_contact_*``: point, inward normal, normal force, hand body; palm and link contacts
   included, :func:`hand_object_contacts`), and the grasp is held only if they are in force closure: Ferrari–Canny
   ε > ``min_epsilon`` (0) with the object's friction (:mod:`.force_closure`). The loads of step 4 are forces through
   the object's centre, so a grasp that cannot resist some torque passes them; the synthesis' fingertip contacts
   (``contact_points``) are not where a held grasp holds (docs/experiments/grasp-force-closure.md).

For held grasps the returned set carries the *settled* configuration: the wrist pose re-expressed in the
object frame (object at identity), as ``finger_q`` the angles the fingers reached after the settle phase (where
they physically are: fingertips on the surface), with the keypoints recomputed from them, and as
``finger_target`` the squeezed PD targets that held the object (a PD hand commanded to the settled angles would
exert no grip). Clips take keypoints, contact labels and the reset state from ``finger_q`` and the Open-Loop
command from ``finger_target``. Contact points, normals and the quality terms still describe the synthesised
pose; ``hold_contact_*`` the settled one. Grasps that are not held keep their synthesised pose (``finger_target`` = ``finger_q``). Sets written before
``finger_target`` existed stored the squeezed targets as ``finger_q``; ``hop filter --verify-only`` re-tests them
and stores the settled pose of those that hold (:func:`verify_grasps`).

Seam for a coach policy (the paper's RL refinement): the paper trains a policy, in this same kind of scene,
that starts from each candidate and is rewarded for holding the object under random force perturbations
while staying near the candidate, then keeps the successful rollouts' poses. That policy replaces step 2's
fixed "target = grasp + squeeze" controller: it would read the per-world observations of the HOT env and
write finger/wrist PD targets each control step, while steps 1, 3–6 (placement, perturbation schedule,
verdict, re-expression in the object frame) stay as they are. :func:`build_hold_scene` and
:func:`run_hold_test`'s ``targets`` argument are the parts a coach would reuse.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings

import numpy as np
import warp as wp

from hot_warp.assets.hand_spec import HandSpec, flexion_mask, keypoint_positions
from hot_warp.assets.library import hand_usd_path, load_hand_spec, object_usd_path, set_wrist_armature
from hot_warp.constants import MUJOCO_JACOBIAN, WRIST_ARMATURE
from hot_warp.progress import progress
from hot_warp.rotations import euler_xyz_from_quat, quat_angle, quat_conj, quat_from_euler_xyz, quat_from_rotvec, quat_mul, quat_to_matrix

from .force_closure import ferrari_canny, in_force_closure, object_friction
from .grasp_set import HOLD_CONTACT_KEYS, GraspSet, pad_hold_contacts
from .grasp_synthesis import ConvexSDF, TorchHand, object_geometry
from .skills import min_jerk

@wp.kernel(enable_backward=False)
def _or_flags_kernel(flags: wp.array[wp.int32], acc: wp.array[wp.int32]):
    w = wp.tid()
    if flags[w] != 0:
        acc[w] = 1


DT = 1.0 / 120.0
"""Physics step [s]."""
GRAVITY = 9.81
"""Magnitude of the applied weight [m/s²]."""


@dataclasses.dataclass
class HoldTestConfig:
    """Parameters of the hold test (see the module docstring)."""

    squeeze: float = 0.3
    """Extra flexion added to the finger targets [rad]. On the 34 threshold-passing bottle grasps of
    hop/data/grasps_mano_bottle: 0.15 → 3 held, 0.3 → 6 held, 0.45 → 4 held."""
    touch_tol: float = 0.005
    """A hand body closer than this to the object [m] counts as touching (its chain is squeezed)."""
    settle_s: float = 0.5
    """Settle phase duration [s]."""
    phase_s: float = 0.5
    """Duration of each load direction [s]."""
    perturb: float = 0.3
    """Random perturbation force as a fraction of the object's weight."""
    perturb_period_s: float = 0.1
    """How often the perturbation direction is re-drawn [s]."""
    max_shift: float = 0.02
    """Allowed object displacement relative to the wrist [m]."""
    max_rotation: float = math.radians(15.0)
    """Allowed object rotation relative to the wrist [rad]."""
    max_settle_shift: float = 0.05
    """Allowed object displacement relative to the wrist during the settle phase [m]."""
    max_settle_rotation: float = math.radians(45.0)
    """Allowed object rotation relative to the wrist during the settle phase [rad]."""
    check_every: int = 6
    """Steps between pose checks."""
    njmax: int = 300
    """MuJoCo constraint rows per world."""
    nconmax: int = 150
    """MuJoCo contacts per world, at least: a scene takes 3 per hand-object shape pair where that is more, as
    ``TrackingEnv`` does (with 421, MuJoCo-Warp's broadphase overflowed on the 25-piece bowl's 425 pairs, and every
    world was marked not held)."""
    iterations: int = 50
    """MuJoCo solver iterations."""
    jacobian: str = MUJOCO_JACOBIAN
    """MuJoCo constraint-Jacobian layout, as in the tracking env (:data:`hot_warp.constants.MUJOCO_JACOBIAN`)."""
    diagonals: bool = False
    """Also load along the 8 cube diagonals (±1, ±1, ±1)/√3 after the 6 axes (14 phases): the set of loads a grasp
    resists is convex, so holding ±m·g along the axes only guarantees m·g/√3 along a diagonal, and a Move clip turns
    gravity through every direction of the object frame. Off: the Move drops it was meant to catch come from the
    motion (docs/experiments/move-drops.md)."""
    verify: bool = False
    """Re-test every held grasp from the configuration that is stored (settled wrist and finger angles, the squeezed
    finger targets, no further squeeze: how the tracking env starts a clip) and keep only those that hold
    again, in each of ``verify_draws`` perturbation draws. Off by default (the CLI's ``--verify`` turns it on): it
    keeps about 40% of the held grasps, so it needs many candidates, but verified grasps make better Move data
    (docs/experiments/training-data.md)."""
    verify_draws: int = 3
    """Perturbation draws of the re-test (one world each): a grasp must hold in every one."""
    squeeze_mode: str = "uniform"
    """How the finger targets close on the object: ``"uniform"`` adds ``squeeze`` to the flexion DoF of the touching
    chains; ``"balanced"`` adds the joint offsets whose PD torques would press the grasp's contacts with normal forces
    that cancel (net force and torque on the object ≈ 0, :func:`balanced_squeeze`), ``grip_force`` in total."""
    grip_force: float = 30.0
    """Total contact normal force [N] of the ``"balanced"`` squeeze (the uniform 0.3 rad gives ~33–47 N on the bottle)."""
    max_squeeze: float = 0.6
    """Largest joint offset [rad] of the ``"balanced"`` squeeze (per DoF, either sign)."""
    dt: float = DT
    """Physics step [s]: the tracking env's control period over its substeps (1/120 s = 60 Hz × 2 substeps, the
    paper's and every preset's; ``hot_warp.train --substeps 4`` is 1/240 s). Every duration above is in seconds and
    ``check_every`` in steps of this."""
    carry_moves: int = 0
    """Carry phase (step 5 of the module docstring; 0 = off): after the loads, the wrist's PD targets carry the hand
    and the object through this many motions while the object's weight pulls along a fixed world direction (drawn
    per grasp). Each motion turns the grasp about a uniform axis through the object's centre by ``carry_angle``
    and moves it ``carry_distance`` along a uniform direction, both with minimum-jerk timing over ``carry_s``: a
    Move clip's motion at its fastest (120° in 1 s)."""
    carry_s: float = 1.0
    """Duration of one carry motion [s]."""
    carry_ramp_s: float = 0.25
    """Before the carry motions, the load turns linearly from the last hold phase's to the carry's weight over this
    time [s], the wrist held still."""
    carry_angle: float = math.radians(120.0)
    """Turn of one carry motion [rad] (``SkillConfig.move_max_angle``)."""
    carry_distance: float = 0.3
    """Translation of one carry motion [m] (about the operational-space box's half diagonal)."""
    carry_max_shift: float = 0.03
    """Allowed object displacement relative to the wrist during the carry phase [m]."""
    carry_max_rotation: float = math.radians(30.0)
    """Allowed object rotation relative to the wrist during the carry phase [rad]."""
    wrist_armature: float | None = WRIST_ARMATURE
    """Armature of the wrist's rotational DoFs [kg·m²], as in the tracking env (:data:`hot_warp.constants.WRIST_ARMATURE`;
    ``None``: the asset's, 0). Without it a turning wrist spins squeezed objects out (step 5)."""
    control_hz: float = 60.0
    """Rate at which the carry phase updates the wrist targets [Hz] (the tracking env's control rate)."""
    max_contacts: int = 16
    """Hand–object contacts recorded per world at the end of the settle phase and of the last load (the largest normal
    forces first, :func:`hand_object_contacts`)."""
    force_closure: bool = True
    """Force-closure gate (step 8): a grasp is held only if the contacts that carry its grip in the simulation are in
    force closure, Ferrari–Canny ε > ``min_epsilon`` at friction ``fc_mu``. The hold test's loads are forces through
    the object's centre, so without the gate a grasp that cannot resist some torque (a pinch the object can spin in)
    passes."""
    min_epsilon: float = 0.0
    """Smallest Ferrari–Canny ε the gate accepts (exclusive; :func:`hot_warp.hop.force_closure.ferrari_canny`'s units)."""
    fc_mu: float | None = None
    """Friction coefficient of the gate's cones (None: the object's, its asset's ``friction``; the simulation itself
    uses MuJoCo's larger of the hand's and the object's, 1.0 for the built-in hands)."""


def _relative_pose(wrist_pos, wrist_quat, obj_pos, obj_quat):
    """Object pose in the wrist frame: (position [..., 3], quaternion [..., 4])."""
    inv = quat_conj(wrist_quat)
    rel_p = np.einsum("...ij,...j->...i", quat_to_matrix(inv), obj_pos - wrist_pos)
    return rel_p, quat_mul(inv, obj_quat)


def build_hold_scene(hand: str, obj: str, count: int, device: str = "cpu", cfg: HoldTestConfig | None = None):
    """A Newton model with ``count`` worlds of hand + object, and a SolverMuJoCo for it.

    Args:
        hand: hand asset name.
        obj: object asset name.
        count: number of worlds.
        device: Warp device (``"cpu"`` or ``"cuda:0"``).
        cfg: solver capacities and iterations.

    Returns:
        ``(model, solver, layout)`` where ``layout`` holds the index maps: ``hand_coords`` [51] (joint
        coordinates of the hand's DoF in ``spec.dof_names`` order, per world offset 0), ``obj_coord``
        (first of the object's 7 free-joint coordinates: position, xyzw quaternion), ``wrist_body``,
        ``obj_body`` (body indices in world 0), ``coords_per_world``, ``bodies_per_world``,
        ``obj_mass`` [kg].
    """
    import newton  # noqa: PLC0415  (Newton: 2 s to import, only the hold test simulates)

    cfg = cfg or HoldTestConfig()
    spec = load_hand_spec(hand)
    wb = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(wb)
    wb.add_usd(hand_usd_path(hand), enable_self_collisions=False)
    n_hand_joints = wb.joint_count
    wb.add_usd(object_usd_path(obj))
    layout = _layout(wb, spec, n_hand_joints)
    top = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(top)
    top.replicate(wb, count)
    model = top.finalize(device=device)
    model.set_gravity((0.0, 0.0, 0.0))
    set_wrist_armature(model, wb.joint_dof_count, cfg.wrist_armature)  # as the tracking env does
    solver = newton.solvers.SolverMuJoCo(
        model,
        solver="newton",
        integrator="implicitfast",
        cone="elliptic",
        impratio=10.0,
        iterations=cfg.iterations,
        jacobian=cfg.jacobian,
        njmax=cfg.njmax,
        nconmax=scene_nconmax(model, count, cfg),
    )
    return model, solver, layout


def scene_nconmax(model, count: int, cfg: HoldTestConfig) -> int:
    """Contacts per world of a hold scene of ``count`` worlds: ``cfg.nconmax``, or 3 per shape pair of a world if more."""
    return max(int(cfg.nconmax), 3 * (int(model.shape_contact_pair_count) // max(int(count), 1)))


_SCENE_CACHE: dict = {}
"""The two most recent hold scenes, ``{key: (model, solver, layout)}`` (two: the first test's and the verification
re-test's sizes alternate in a synthesis loop), oldest first: building one costs seconds (Newton's
finalize and SolverMuJoCo's setup, ~20 s for 6,177 worlds on this repo's 2-core CPU), so consecutive tests of the
same size (a synthesis loop's batches, the verification re-test, a bench's rounds) reuse it. Each test resets the
solver's warm-start and applied-force buffers and starts from fresh states, so a reused scene gives the verdicts of
a new one (``tests/test_grasp_synthesis.py``). :func:`clear_scene_cache` releases it."""


_SCENE_CACHE_SIZE = 2
_SCENE_GRANULE = 256  # CUDA scenes above this many worlds are built in multiples of it (_hold_in_batches)


def clear_scene_cache() -> None:
    """Drop the cached hold scenes (and the device memory they hold)."""
    _SCENE_CACHE.clear()


def hold_scene(hand: str, obj: str, count: int, device: str, cfg: HoldTestConfig) -> tuple[tuple, bool]:
    """``((model, solver, layout), reused)``: the cached scene when its hand, object, world count, device and solver
    settings match, else a new one from :func:`build_hold_scene` (cached in place of the least recently used one)."""
    # the builder is part of the key, so a replaced build_hold_scene (tests) never serves or receives a real scene
    key = (build_hold_scene, hand, obj, int(count), str(wp.get_device(device)), cfg.njmax, cfg.nconmax, cfg.iterations,
           cfg.jacobian, cfg.wrist_armature)
    if key in _SCENE_CACHE:
        _SCENE_CACHE[key] = _SCENE_CACHE.pop(key)  # now the most recent
        return _SCENE_CACHE[key], True
    while len(_SCENE_CACHE) >= _SCENE_CACHE_SIZE:  # free the oldest scene's device memory before the new one is allocated
        _SCENE_CACHE.pop(next(iter(_SCENE_CACHE)))
    scene = build_hold_scene(hand, obj, count, device, cfg)
    _SCENE_CACHE[key] = scene
    return scene, False


def _hold_in_batches(hand: str, obj: str, q0: np.ndarray, targets: np.ndarray, device: str, cfg: HoldTestConfig, batch: int,
                     seed: int, fixed: bool = False, settle_only: bool = False) -> tuple[dict[str, np.ndarray], dict]:
    """Run :func:`run_hold_test` over ``q0``/``targets`` [G, 6 + D] in scenes of ``min(batch, G)`` worlds (``fixed``:
    always ``batch``; on CUDA rounded up to a multiple of 256 above 256), chunk ``b`` with seed ``seed + b``. A short
    chunk is padded with copies of its last row, whose results are dropped, so every chunk runs in one scene, and
    with ``fixed`` every call of one batch size too; ``settle_only`` is :func:`run_hold_test`'s.
    Returns the concatenated results and ``{"build_s", "simulate_s", "scenes_built", "scenes_reused"}``."""
    total = len(q0)
    size = batch if fixed else min(batch, total)
    if not fixed and size > _SCENE_GRANULE and wp.get_device(device).is_cuda:
        # on CUDA extra worlds are nearly free: round up, so that tests of similar sizes (the verification re-test of
        # each round's held grasps) share a scene
        size = -(-size // _SCENE_GRANULE) * _SCENE_GRANULE
    res, timing = [], {"build_s": 0.0, "simulate_s": 0.0, "scenes_built": 0, "scenes_reused": 0}
    for b, lo in enumerate(range(0, total, size)):
        n = min(size, total - lo)
        pad = np.r_[np.arange(lo, lo + n), np.full(size - n, lo + n - 1)]
        t = time.perf_counter()
        (model, solver, layout), reused = hold_scene(hand, obj, size, device, cfg)
        timing["build_s"] += time.perf_counter() - t
        timing["scenes_reused" if reused else "scenes_built"] += 1
        t = time.perf_counter()
        r = run_hold_test(model, solver, layout, q0[pad], targets[pad], cfg, seed=seed + b, settle_only=settle_only)
        timing["simulate_s"] += time.perf_counter() - t
        res.append({k: v[:n] for k, v in r.items()})
    return {k: np.concatenate([r[k] for r in res]) for k in res[0]}, timing


def _layout(wb, spec: HandSpec, n_hand_joints: int) -> dict:
    """Map the spec's DoF names to the builder's joint coordinates (via each joint's child body prim name)."""
    coords = {}
    for j in range(n_hand_joints):
        body = wb.body_label[wb.joint_child[j]].rsplit("/", 1)[-1]
        start = wb.joint_q_start[j]
        b = spec.body(body)
        names = [f"wrist_{a}" for a in ("tx", "ty", "tz", "rx", "ry", "rz")] if b.parent is None else [d.name for d in b.dofs]
        for k, n in enumerate(names):
            coords[n] = start + k
    hand_coords = np.asarray([coords[n] for n in spec.dof_names])
    body_index = {lab.rsplit("/", 1)[-1]: i for i, lab in enumerate(wb.body_label)}
    obj_joint = wb.joint_count - 1
    import newton  # noqa: PLC0415  (Newton: 2 s to import, only the hold test simulates)

    if wb.joint_type[obj_joint] != newton.JointType.FREE:
        raise ValueError(f"the object is expected to hang from the world by a free joint, got {wb.joint_type[obj_joint]}")
    return {
        "hand_coords": hand_coords,
        "obj_coord": int(wb.joint_q_start[obj_joint]),
        "wrist_body": body_index[spec.bodies[0].name],
        "obj_body": wb.body_count - 1,
        "coords_per_world": wb.joint_coord_count,
        "bodies_per_world": wb.body_count,
        "obj_mass": float(wb.body_mass[wb.body_count - 1]),
    }


def touching_bodies(spec: HandSpec, grasps: GraspSet, tol: float = 0.005) -> np.ndarray:
    """[G, NB] bool: hand bodies whose colliders come within ``tol`` [m] of the object surface.

    Uses the synthesis' sphere model of the hand and the convex-piece signed distance of the object.
    """
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    th = TorchHand(spec, "cpu", torch.float64)
    sdf = ConvexSDF(object_geometry(grasps.object)[1], "cpu", torch.float64)
    with torch.no_grad():
        rot = torch.as_tensor(quat_to_matrix(grasps.wrist_quat.astype(np.float64)))
        bp, br = th.forward_kinematics(torch.as_tensor(grasps.wrist_pos, dtype=torch.float64), rot, torch.as_tensor(grasps.finger_q, dtype=torch.float64))
        c = th.points_on_bodies(bp, br, th.sphere_body, th.sphere_local)
        gap = (sdf(c) - th.sphere_radius).numpy()  # [G, S]
    body = th.sphere_body.numpy()
    out = np.zeros((len(grasps), len(spec.bodies)), dtype=bool)
    for i in range(len(spec.bodies)):
        m = body == i
        if m.any():
            out[:, i] = gap[:, m].min(axis=1) < tol
    return out


def grasp_joint_targets(spec: HandSpec, grasps: GraspSet, squeeze: float, touching: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Initial joint coordinates and PD targets [G, 6 + D] of the hand in ``spec.dof_names`` order.

    Args:
        spec: the hand.
        grasps: the grasps (object frame = world frame of each world).
        squeeze: extra flexion [rad] for the targets on the flexion DoF (:func:`flexion_mask`).
        touching: optional [G, NB] bool from :func:`touching_bodies`; when given, only the flexion DoF of
            bodies that touch the object or have a touching descendant are squeezed (a finger that is
            not in contact keeps its pose instead of swinging into the object and pushing it away).

    Returns:
        (q0, target): the grasp's coordinates (``finger_q``) and its ``finger_target`` plus the squeeze (clipped
        to the limits). For a candidate both start from the synthesised angles; for a held grasp q0 is the
        settled pose and the targets are the ones that held it.
    """
    wrist = np.concatenate([grasps.wrist_pos.astype(np.float64), euler_xyz_from_quat(grasps.wrist_quat)], axis=1)
    q0 = np.concatenate([wrist, grasps.finger_q.astype(np.float64)], axis=1)
    dofs = spec.finger_dofs
    flex = flexion_mask(spec).astype(np.float64)
    mask = np.broadcast_to(flex, grasps.finger_q.shape).copy()
    if touching is not None:
        index = {b.name: i for i, b in enumerate(spec.bodies)}
        chain = touching.copy()
        for i in reversed(range(len(spec.bodies))):  # children come after parents: propagate upwards
            p = spec.bodies[i].parent
            if p is not None:
                chain[:, index[p]] |= chain[:, i]
        dof_body = np.array([index[b.name] for b in spec.bodies if b.parent is not None for _ in b.dofs])
        mask *= chain[:, dof_body]
    lo = np.array([d.lower for d in dofs])
    hi = np.array([d.upper for d in dofs])
    fq = np.clip(grasps.finger_target + squeeze * mask, lo, hi)
    return q0, np.concatenate([wrist, fq], axis=1)


def contact_jacobians(spec: HandSpec, grasps: GraspSet, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """The body each contact point lies on and the point's Jacobian with respect to the finger DoF.

    The body is that of the hand's collider sphere (the synthesis' sphere model) whose surface is nearest to the
    point; the point moves rigidly with it. The Jacobian is a central difference of the forward kinematics.

    Returns:
        (body [G, C] int, jacobian [G, C, 3, D]) with D the finger DoF in spec order.
    """
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    th = TorchHand(spec, "cpu", torch.float64)
    rot = torch.as_tensor(quat_to_matrix(grasps.wrist_quat.astype(np.float64)))
    pos = torch.as_tensor(grasps.wrist_pos, dtype=torch.float64)
    q = torch.as_tensor(grasps.finger_q, dtype=torch.float64)
    p = torch.as_tensor(grasps.contact_points, dtype=torch.float64)  # [G, C, 3]
    with torch.no_grad():
        bp, br = th.forward_kinematics(pos, rot, q)
        centres = th.points_on_bodies(bp, br, th.sphere_body, th.sphere_local)  # [G, S, 3]
        gap = (p[:, :, None] - centres[:, None]).norm(dim=-1) - th.sphere_radius  # [G, C, S]
        body = th.sphere_body[gap.argmin(dim=-1)]  # [G, C]
        rb = torch.gather(br, 1, body[..., None, None].expand(-1, -1, 3, 3))
        xb = torch.gather(bp, 1, body[..., None].expand(-1, -1, 3))
        local = torch.einsum("gcji,gcj->gci", rb, p - xb)  # the point in its body's frame
        jac = torch.zeros(*p.shape, q.shape[1], dtype=torch.float64)
        for d in range(q.shape[1]):
            pts = []
            for sign in (1.0, -1.0):
                qd = q.clone()
                qd[:, d] += sign * eps
                bpd, brd = th.forward_kinematics(pos, rot, qd)
                pts.append(th.points_on_bodies(bpd, brd, body, local))
            jac[..., d] = (pts[0] - pts[1]) / (2.0 * eps)
    return body.numpy(), jac.numpy()


def balanced_normal_forces(points: np.ndarray, normals: np.ndarray, total: float, min_share: float = 0.2) -> np.ndarray:
    """Contact normal force magnitudes [C] ≥ ``min_share`` · total / C that sum to ``total`` and best cancel.

    Least squares with a sign constraint (scipy's NNLS) on the net wrench of the forces ``λ_c n_c`` at ``p_c``
    (torques about the origin, the object's COM, divided by the largest contact distance so both rows are in N),
    with the sum as one more, heavily weighted, row.

    Args:
        points: contact points [C, 3] [m], object frame.
        normals: inward unit normals [C, 3].
        total: the sum of the forces [N].
        min_share: each force is at least this share of the uniform ``total / C``.
    """
    from scipy.optimize import nnls  # noqa: PLC0415  (scipy: optional, the dev extra)

    c = len(points)
    length = max(float(np.linalg.norm(points, axis=1).max()), 1e-6)
    g = np.concatenate([normals.T, np.cross(points, normals).T / length])  # [6, C]
    floor = min_share * total / c
    w = 10.0
    a = np.concatenate([g, w * np.ones((1, c))])
    b = np.concatenate([-g @ np.full(c, floor), [w * (total - c * floor)]])
    mu, _ = nnls(a, b)
    return floor + mu


def balanced_squeeze(spec: HandSpec, grasps: GraspSet, total: float = 30.0, max_offset: float = 0.6) -> np.ndarray:
    """Finger target offsets [G, D] [rad] whose PD torques press the contacts with balanced normal forces.

    Per grasp: normal forces from :func:`balanced_normal_forces` on the stored contact points and normals; the joint
    torques that press a finger's contacts with them, ``τ = Σ_c J_cᵀ λ_c n_c`` (:func:`contact_jacobians`; palm
    contacts take their force from the wrist's drive and add no joint torque); the offset ``τ / ke`` that a
    PD drive with stiffness ke turns into that torque once the finger is stopped by the object, clipped to
    ± ``max_offset``. DoF off the contact chains get 0.
    """
    body, jac = contact_jacobians(spec, grasps)
    ke = np.array([d.ke for d in spec.finger_dofs])
    out = np.zeros(grasps.finger_q.shape)
    for i in range(len(grasps)):
        lam = balanced_normal_forces(grasps.contact_points[i].astype(np.float64), grasps.contact_normals[i].astype(np.float64), total)
        finger = body[i] != 0  # body 0 is the root (wrist / palm)
        force = lam[finger, None] * grasps.contact_normals[i][finger].astype(np.float64)  # [Cf, 3]
        tau = np.einsum("cjd,cj->d", jac[i][finger], force)
        out[i] = np.clip(tau / ke, -max_offset, max_offset)
    return out


def load_directions(diagonals: bool = False) -> np.ndarray:
    """The hold test's load directions [P, 3] (unit vectors, object frame): +x, -x, +y, -y, +z, -z, then with
    ``diagonals`` the 8 (±1, ±1, ±1)/√3."""
    dirs = [np.eye(3)[a] * s for a in range(3) for s in (1.0, -1.0)]
    if diagonals:
        dirs += [np.array([sx, sy, sz]) / math.sqrt(3.0) for sx in (1.0, -1.0) for sy in (1.0, -1.0) for sz in (1.0, -1.0)]
    return np.asarray(dirs)


def carry_targets(wrist0: np.ndarray, cfg: HoldTestConfig, period: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The carry phase's wrist PD targets and weight directions.

    The object's reference frame starts at the world origin (where the hold test places the object); motion ``m``
    turns it by ``cfg.carry_angle`` about a uniform axis and moves it ``cfg.carry_distance`` along a uniform
    direction, each eased by the minimum-jerk profile over ``cfg.carry_s``; the wrist target is the reference
    frame composed with the wrist's starting pose, as a Move clip composes the object path with the grasp. The
    Euler angles are unwrapped like the env's action kernel does (x and z within π of the previous target).

    Args:
        wrist0: [G, 6] starting wrist targets (translation [m], intrinsic XYZ Euler angles [rad]).
        cfg: ``carry_moves``, ``carry_s``, ``carry_angle``, ``carry_distance``.
        period: control period [s] (targets are returned at its multiples).
        rng: draws the axes, directions and weight directions.

    Returns:
        ``(targets [K, G, 6], weight_dir [G, 3])``: K = carry_moves · carry_s / period targets, one per control
        period (the first one period after the start), and per grasp the unit direction (world frame) of the
        object's weight during the whole phase.
    """
    g = wrist0.shape[0]
    unit = lambda x: x / np.linalg.norm(x, axis=-1, keepdims=True)  # noqa: E731
    weight_dir = unit(rng.normal(size=(g, 3)))
    axes = unit(rng.normal(size=(cfg.carry_moves, g, 3)))
    dirs = unit(rng.normal(size=(cfg.carry_moves, g, 3)))
    per_move = int(round(cfg.carry_s / period))
    e = min_jerk(np.arange(1, per_move + 1) / per_move)
    w_pos = wrist0[:, :3].astype(np.float64)
    w_quat = quat_from_euler_xyz(wrist0[:, 3:])
    ref_p, ref_q = np.zeros((g, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (g, 1))
    prev = wrist0.astype(np.float64).copy()
    out = np.empty((cfg.carry_moves * per_move, g, 6))
    k = 0
    for m in range(cfg.carry_moves):
        for s in e:
            r = quat_mul(quat_from_rotvec(axes[m] * (cfg.carry_angle * s)), ref_q)
            p = ref_p + dirs[m] * (cfg.carry_distance * s)
            pos = p + np.einsum("gij,gj->gi", quat_to_matrix(r), w_pos)
            ang = euler_xyz_from_quat(quat_mul(r, w_quat))
            for a in (0, 2):
                ang[:, a] += 2 * np.pi * np.round((prev[:, 3 + a] - ang[:, a]) / (2 * np.pi))
            prev = np.concatenate([pos, ang], axis=1)
            out[k] = prev
            k += 1
        ref_q = quat_mul(quat_from_rotvec(axes[m] * cfg.carry_angle), ref_q)
        ref_p = ref_p + dirs[m] * cfg.carry_distance
    return out, weight_dir


def hand_object_contacts(model, solver, layout, worlds: int, max_contacts: int = 16) -> dict[str, np.ndarray]:
    """The hand–object contacts of MuJoCo-Warp's last step, per world, in the object's frame.

    Each contact is MuJoCo's (midpoint, normal) of one colliding geom pair with its normal force from the constraint
    solver; hand–hand contacts are left out. Per world the ``max_contacts`` contacts with the largest normal force are
    kept (then the deepest), padded with ``body`` = -1 and zeros.

    Args:
        model: the hold scene's Newton model (:func:`build_hold_scene`).
        solver: its SolverMuJoCo, after at least one step.
        layout: its index maps.
        worlds: number of worlds.
        max_contacts: contacts kept per world (M).

    Returns:
        Dict of ``points`` [G, M, 3] [m] and ``normals`` [G, M, 3] (inward unit normals: the direction the hand pushes
        the object) in the object frame, ``force`` [G, M] (normal force [N]), ``dist`` [G, M] (signed distance [m],
        negative = penetrating), ``body`` [G, M] int (the hand body, index into the hand's bodies; -1 = padding) and
        ``friction`` [G, M] (the contact's sliding friction coefficient, MuJoCo's max of the two geoms').
    """
    d = solver.mjw_data
    bpw, ob = layout["bodies_per_world"], layout["obj_body"]
    out = {"points": np.zeros((worlds, max_contacts, 3)), "normals": np.zeros((worlds, max_contacts, 3)),
           "force": np.zeros((worlds, max_contacts)), "dist": np.zeros((worlds, max_contacts)),
           "body": np.full((worlds, max_contacts), -1, dtype=np.int32), "friction": np.zeros((worlds, max_contacts))}
    n = int(d.nacon.numpy()[0])
    if n == 0:
        return out
    world = d.contact.worldid.numpy()[:n]
    geom = d.contact.geom.numpy()[:n]
    body = model.shape_body.numpy()[solver.mjc_geom_to_newton_shape.numpy()[world[:, None], geom]]  # [n, 2] global, -1 static
    local = np.where(body >= 0, body - world[:, None] * bpw, -1)
    obj_side = (local == ob).astype(int)  # [n, 2]
    keep = (obj_side.sum(axis=1) == 1) & (local >= 0).all(axis=1) & (world < worlds)
    first_is_obj = obj_side[:, 0] == 1
    hand_body = np.where(first_is_obj, local[:, 1], local[:, 0])
    frame = d.contact.frame.numpy()[:n].astype(np.float64)
    normal = frame[:, 0] * np.where(first_is_obj, -1.0, 1.0)[:, None]  # MuJoCo's points from geom 0 to geom 1
    addr = d.contact.efc_address.numpy()[:n, 0]
    efc_force = d.efc.force.numpy()
    fn = np.where(addr >= 0, efc_force[world, np.clip(addr, 0, efc_force.shape[1] - 1)], 0.0)
    dist = d.contact.dist.numpy()[:n].astype(np.float64)
    mu = d.contact.friction.numpy()[:n, 0].astype(np.float64)
    # the object's pose at the contacts' time (the step's start: MuJoCo's xpos/xquat, quaternions wxyz)
    obj_mj = solver.mjw_model.geom_bodyid.numpy()[np.where(first_is_obj, geom[:, 0], geom[:, 1])]
    xpos, xquat = d.xpos.numpy(), d.xquat.numpy()
    o_pos = xpos[world, obj_mj].astype(np.float64)
    o_rot = quat_to_matrix(xquat[world, obj_mj][:, [1, 2, 3, 0]].astype(np.float64))  # [n, 3, 3] object -> world
    pos = d.contact.pos.numpy()[:n].astype(np.float64)
    p_obj = np.einsum("nji,nj->ni", o_rot, pos - o_pos)
    n_obj = np.einsum("nji,nj->ni", o_rot, normal)
    for w in range(worlds):
        idx = np.flatnonzero(keep & (world == w))
        if idx.size == 0:
            continue
        idx = idx[np.lexsort((dist[idx], -fn[idx]))][:max_contacts]
        k = idx.size
        out["points"][w, :k], out["normals"][w, :k] = p_obj[idx], n_obj[idx]
        out["force"][w, :k], out["dist"][w, :k] = fn[idx], dist[idx]
        out["body"][w, :k], out["friction"][w, :k] = hand_body[idx], mu[idx]
    return out


def run_hold_test(model, solver, layout, q0, targets, cfg: HoldTestConfig, seed: int = 0,
                  settle_only: bool = False) -> dict[str, np.ndarray]:
    """Simulate the hold test for every world (a progress bar counts its steps on a terminal).

    Args:
        model: the Newton model from :func:`build_hold_scene`.
        solver: its SolverMuJoCo.
        layout: its index maps.
        q0: [G, 6 + D] initial hand coordinates (``spec.dof_names`` order).
        targets: [G, 6 + D] hand PD targets.
        cfg: the test parameters.
        seed: seed of the perturbation directions.
        settle_only: stop after the settle phase (no loads, no carry: ``held`` is then "settled"), for the contacts of
            grasps as stored (:func:`record_hold_contacts`).

    Returns:
        Dict with ``held`` [G] bool, ``settled_rel_pos`` [G, 3] / ``settled_rel_quat`` [G, 4] (object in the
        wrist frame after the settle phase), ``settled_finger_q`` [G, D], ``max_shift`` [G] [m],
        ``max_rotation`` [G] [rad], ``overflow`` [G] bool, ``first_failed_phase`` [G] int (0 the settle phase,
        1..P the loads of :func:`load_directions`, P+1.. the carry motions, -1 none), ``carry_shift`` [G] [m] /
        ``carry_rotation`` [G] [rad] (largest object motion relative to the wrist in the carry phase, 0 without one),
        ``carry_travel`` [G] [m] (how far the wrist body moved from the carry phase's start to its end), and the
        hand–object contacts (:func:`hand_object_contacts`, keys prefixed) at the end of the settle phase
        (``settled_contact_points``, ``..._normals``, ``..._force``, ``..._dist``, ``..._body``, ``..._friction``) and of
        the last load (``loaded_contact_...``).
    """
    import newton  # noqa: PLC0415  (Newton: 2 s to import, only the hold test simulates)

    dt = float(cfg.dt)
    period = max(1, int(round(cfg.perturb_period_s / dt)))
    chunk = math.gcd(period, cfg.check_every)
    for name in ("settle_s", "phase_s"):
        steps = int(round(getattr(cfg, name) / dt))
        if steps % chunk:
            raise ValueError(f"hold test: {name} = {getattr(cfg, name)} s is {steps} steps of {dt:.6g} s, not a multiple of "
                             f"{chunk} (the gcd of the perturbation period, {period} steps, and check_every, {cfg.check_every})")
    ctrl = max(1, int(round(1.0 / (cfg.control_hz * dt))))
    if cfg.carry_moves > 0 and int(round(cfg.carry_s / dt)) % ctrl:
        raise ValueError(f"hold test: carry_s = {cfg.carry_s} s is not a whole number of control periods (1/{cfg.control_hz:g} s)")
    g = q0.shape[0]
    cpw, bpw = layout["coords_per_world"], layout["bodies_per_world"]
    hc, oc = layout["hand_coords"], layout["obj_coord"]
    joint_q = model.joint_q.numpy().reshape(g, cpw)
    joint_q[:, hc] = q0
    joint_q[:, oc : oc + 7] = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    state0, state1 = model.state(), model.state()
    control = model.control()
    # a reused scene (hold_scene) must not warm-start from the previous test's last step or keep its forces
    solver.reset(state0)
    state0.joint_q.assign(joint_q.reshape(-1).astype(np.float32))
    state0.joint_qd.zero_()
    newton.eval_fk(model, state0.joint_q, state0.joint_qd, state0)
    tgt = control.joint_target_q.numpy().reshape(g, cpw)
    tgt[:, hc] = targets
    control.joint_target_q.assign(tgt.reshape(-1).astype(np.float32))
    observables = solver.observables({solver.ObservableKind.OVERFLOW})
    overflow = np.zeros(g, dtype=bool)
    finite = np.ones(g, dtype=bool)
    weight = layout["obj_mass"] * GRAVITY
    rng = np.random.default_rng(seed)
    wb, ob = layout["wrist_body"], layout["obj_body"]

    def rel_pose():
        bq = state0.body_q.numpy().reshape(g, bpw, 7).astype(np.float64)
        w, o = bq[:, wb], bq[:, ob]
        ok = np.all(np.isfinite(w), -1) & np.all(np.isfinite(o), -1)
        return _relative_pose(w[:, :3], w[:, 3:], o[:, :3], o[:, 3:]), ok

    # Steps run in chunks of `chunk` (the gcd of the force-redraw and check periods): a chunk reads no host data,
    # so on CUDA it is captured once as a graph (MuJoCo-Warp launches hundreds of kernels per step; uncaptured,
    # their launch overhead dominates the hold test). Overflow flags accumulate on the device.
    overflow_acc = wp.zeros(g, dtype=wp.int32, device=model.device)
    graphs = {}  # steps -> captured graph (one for the hold phases' chunk, one for the carry phase's control period)
    use_graph = model.device.is_cuda

    carry_steps = 0
    if cfg.carry_moves > 0:
        carry_steps = (max(1, int(round(cfg.carry_ramp_s / (ctrl * dt)))) + cfg.carry_moves * (int(round(cfg.carry_s / dt)) // ctrl)) * ctrl
    bar = progress(total=int(round(cfg.settle_s / dt)) + len(load_directions(cfg.diagonals)) * int(round(cfg.phase_s / dt)) + carry_steps,
                   desc=f"hold test ({g} worlds)", unit="step")

    def run_chunk(n):
        nonlocal state0, state1
        for _ in range(n):
            solver.step(state0, state1, control, None, dt, observables=observables)
            state0, state1 = state1, state0
            wp.launch(_or_flags_kernel, dim=g, inputs=[observables.overflow], outputs=[overflow_acc], device=model.device)

    def advance(n=chunk):
        nonlocal use_graph, state0, state1
        bar.update(n)
        if not use_graph or n % 2:  # a graph needs an even chunk, which leaves state0/state1 where they were
            run_chunk(n)
        elif n not in graphs:
            run_chunk(n)  # the first chunk of each size runs plainly: it compiles every module before the capture
            states = (state0, state1)
            try:
                with wp.ScopedCapture(device=model.device) as capture:
                    run_chunk(n)  # recorded, not run: the chunk above already advanced this call's n steps
            except Exception as e:  # noqa: BLE001 - any capture failure: go on without a graph
                warnings.warn(f"hold test: CUDA graph capture failed ({e}); stepping without a graph", stacklevel=2)
                use_graph = False
                state0, state1 = states
                return
            graphs[n] = capture.graph
        else:
            wp.capture_launch(graphs[n])

    def simulate(seconds: float, direction, check_ref=None):
        steps = int(round(seconds / dt))
        shift = np.zeros(g)
        rot = np.zeros(g)
        force = np.zeros((g, bpw, 6), dtype=np.float32)
        for k in range(0, steps, chunk):
            if k == 0 or (direction is not None and k % period == 0):
                if direction is not None:
                    d = rng.normal(size=(g, 3))
                    d /= np.linalg.norm(d, axis=-1, keepdims=True)
                    force[:, ob, :3] = weight * (np.asarray(direction)[None] + cfg.perturb * d)
                # both states: the solver reads the input state's body_f and the states swap every step
                state0.body_f.assign(force.reshape(-1, 6))
                state1.body_f.assign(force.reshape(-1, 6))
            advance()
            if check_ref is not None and ((k + chunk) % cfg.check_every == 0 or k + chunk == steps):
                (p, q), ok = rel_pose()
                finite[:] &= ok
                shift[:] = np.maximum(shift, np.nan_to_num(np.linalg.norm(p - check_ref[0], axis=-1), nan=np.inf))
                rot[:] = np.maximum(rot, np.nan_to_num(quat_angle(q, check_ref[1]), nan=np.inf))
        return shift, rot

    (p_start, q_start), _ = rel_pose()
    simulate(cfg.settle_s, None)
    settled_contacts = hand_object_contacts(model, solver, layout, g, cfg.max_contacts)
    (p_set, q_set), ok = rel_pose()
    finite &= ok
    settle_shift = np.nan_to_num(np.linalg.norm(p_set - p_start, axis=-1), nan=np.inf)
    settle_rot = np.nan_to_num(quat_angle(q_set, q_start), nan=np.inf)
    settled_q = state0.joint_q.numpy().reshape(g, cpw)[:, hc[6:]].astype(np.float64)
    max_shift, max_rot = np.zeros(g), np.zeros(g)
    settled = (settle_shift < cfg.max_settle_shift) & (settle_rot < cfg.max_settle_rotation)
    # 0: the settle phase; 1..6: the load along +x, -x, +y, -y, +z, -z (object frame); 7..14 (with ``diagonals``): along
    # (±1, ±1, ±1)/√3, x sign slowest; -1: none
    first_failed = np.where(settled, -1, 0)
    phase = 0
    for d in load_directions(cfg.diagonals) if not settle_only else ():
        s, r = simulate(cfg.phase_s, d, (p_set, q_set))
        max_shift, max_rot = np.maximum(max_shift, s), np.maximum(max_rot, r)
        phase += 1
        first_failed = np.where((first_failed < 0) & ((s >= cfg.max_shift) | (r >= cfg.max_rotation)), phase, first_failed)
    loaded_contacts = hand_object_contacts(model, solver, layout, g, cfg.max_contacts)
    carry_shift, carry_rot, carry_travel = np.zeros(g), np.zeros(g), np.zeros(g)
    if cfg.carry_moves > 0 and not settle_only:
        wrist_start = state0.body_q.numpy().reshape(g, bpw, 7)[:, wb, :3].astype(np.float64)
        tgt_traj, weight_dir = carry_targets(targets[:, :6], cfg, ctrl * dt, rng)
        # the load turns from the last phase's to the carry's weight over carry_ramp_s with the wrist still (a step change
        # of up to 2·m·g jolts the grasp, which the env's constant gravity never does), then the motions start
        last = state0.body_f.numpy().reshape(g, bpw, 6).copy()
        carry_force = np.zeros((g, bpw, 6), dtype=np.float32)
        carry_force[:, ob, :3] = weight * weight_dir
        ramp = max(1, int(round(cfg.carry_ramp_s / (ctrl * dt))))
        for k in range(ramp):
            a = (k + 1) / ramp
            f = ((1.0 - a) * last + a * carry_force).astype(np.float32).reshape(-1, 6)
            state0.body_f.assign(f)
            state1.body_f.assign(f)
            advance(ctrl)
        per_move = int(round(cfg.carry_s / dt)) // ctrl
        for k, wrist in enumerate(tgt_traj):
            tgt[:, hc[:6]] = wrist
            control.joint_target_q.assign(tgt.reshape(-1).astype(np.float32))
            advance(ctrl)
            (p, q), ok = rel_pose()
            finite &= ok
            carry_shift = np.maximum(carry_shift, np.nan_to_num(np.linalg.norm(p - p_set, axis=-1), nan=np.inf))
            carry_rot = np.maximum(carry_rot, np.nan_to_num(quat_angle(q, q_set), nan=np.inf))
            if (k + 1) % per_move == 0:
                phase += 1
                lost = (carry_shift >= cfg.carry_max_shift) | (carry_rot >= cfg.carry_max_rotation)
                first_failed = np.where((first_failed < 0) & lost, phase, first_failed)
        carry_travel = np.linalg.norm(state0.body_q.numpy().reshape(g, bpw, 7)[:, wb, :3] - wrist_start, axis=-1)
    bar.close()
    carried = (carry_shift < cfg.carry_max_shift) & (carry_rot < cfg.carry_max_rotation)
    overflow[:] = overflow_acc.numpy() != 0
    if overflow.any():
        warnings.warn(f"hold test: MuJoCo-Warp capacity overflow in {int(overflow.sum())} of {g} worlds (marked not held); raise njmax/nconmax", stacklevel=2)
    held = finite & ~overflow & settled & (max_shift < cfg.max_shift) & (max_rot < cfg.max_rotation) & carried
    return {
        "held": held,
        "settled_rel_pos": p_set,
        "settled_rel_quat": q_set,
        "settled_finger_q": settled_q,
        "max_shift": max_shift,
        "max_rotation": max_rot,
        "settle_shift": settle_shift,
        "settle_rotation": settle_rot,
        "overflow": overflow,
        "first_failed_phase": first_failed,
        "carry_shift": carry_shift,
        "carry_rotation": carry_rot,
        "carry_travel": carry_travel,
        **{f"settled_contact_{k}": v for k, v in settled_contacts.items()},
        **{f"loaded_contact_{k}": v for k, v in loaded_contacts.items()},
    }


def _finite_or_none(x: np.ndarray) -> list:
    """JSON-ready floats, None where not finite (grasps that were not re-tested)."""
    return [float(v) if np.isfinite(v) else None for v in x]


def record_hold_contacts(grasps: GraspSet, device: str = "cpu", config: HoldTestConfig | None = None, batch: int | None = None) -> dict[str, np.ndarray]:
    """The settle phase alone (no loads, no perturbation: deterministic) from the configuration each grasp stores, as
    the verification re-test starts it, and the hand–object contacts at its end: what the re-test's settle phase would
    record, at an eighth of its simulated time.

    Returns:
        :func:`run_hold_test`'s dict for ``settle_only`` (``held``: the grasp settled; ``settled_contact_*``).
    """
    cfg = config or HoldTestConfig()
    q0, targets = grasp_joint_targets(load_hand_spec(grasps.hand), grasps, 0.0)
    res, _ = _hold_in_batches(grasps.hand, grasps.object, q0, targets, device, cfg, batch or len(grasps), 0, settle_only=True)
    return res


def store_hold_contacts(grasps: GraspSet, idx, res: dict, max_contacts: int) -> None:
    """Store, in place, the force-carrying contacts (normal force > 0) at the end of the settle phase of a hold-test
    result ``res`` (rows aligned with ``idx``) as grasps ``idx``'s ``hold_contact_*``; the set's contact axis grows to
    ``max_contacts`` if it is shorter."""
    m = max(max_contacts, grasps.hold_contact_force.shape[1])
    for key in HOLD_CONTACT_KEYS:
        setattr(grasps, key, pad_hold_contacts(getattr(grasps, key), m, key))
    idx = np.asarray(idx)
    if idx.size == 0:
        return
    force = res["settled_contact_force"][:, :m]
    on = (res["settled_contact_body"][:, :m] >= 0) & (force > 0.0)
    k = force.shape[1]
    grasps.hold_contact_points[idx] = 0.0
    grasps.hold_contact_normals[idx] = 0.0
    grasps.hold_contact_force[idx] = 0.0
    grasps.hold_contact_body[idx] = -1
    grasps.hold_contact_points[idx, :k] = np.where(on[..., None], res["settled_contact_points"][:, :m], 0.0)
    grasps.hold_contact_normals[idx, :k] = np.where(on[..., None], res["settled_contact_normals"][:, :m], 0.0)
    grasps.hold_contact_force[idx, :k] = np.where(on, force, 0.0)
    grasps.hold_contact_body[idx, :k] = np.where(on, res["settled_contact_body"][:, :m], -1)


def clear_hold_contacts(grasps: GraspSet, idx) -> None:
    """Remove, in place, the recorded hold contacts of grasps ``idx`` (a grasp that is not held has none)."""
    grasps.hold_contact_points[idx] = 0.0
    grasps.hold_contact_normals[idx] = 0.0
    grasps.hold_contact_force[idx] = 0.0
    grasps.hold_contact_body[idx] = -1


def force_closure_gate(grasps: GraspSet, idx, cfg: HoldTestConfig) -> tuple[np.ndarray, np.ndarray]:
    """Step 8 for grasps ``idx`` (their hold contacts stored): ``(closed [len(idx)], passed [len(idx)])`` bool, whether
    each grasp's hold contacts are in force closure at friction ``cfg.fc_mu`` (None: the object's) and whether it
    passes the gate (ε > ``cfg.min_epsilon``; with ``cfg.force_closure`` off every grasp passes). A grasp without hold
    contacts is not in force closure. The sign alone is an LP (:func:`~hot_warp.hop.force_closure.in_force_closure`,
    ~3 ms a grasp); ε itself (the hull, ~40 ms) is computed only for a positive ``min_epsilon``."""
    idx = np.asarray(idx, dtype=int)
    mu = object_friction(grasps.object) if cfg.fc_mu is None else float(cfg.fc_mu)
    closed, passed = np.zeros(idx.size, dtype=bool), np.zeros(idx.size, dtype=bool)
    for k, i in enumerate(idx):
        on = (grasps.hold_contact_body[i] >= 0) & (grasps.hold_contact_force[i] > 0.0)
        if not on.any():
            continue
        p, n = grasps.hold_contact_points[i][on], grasps.hold_contact_normals[i][on]
        closed[k] = in_force_closure(p, n, mu)
        passed[k] = closed[k] and (cfg.min_epsilon <= 0.0 or ferrari_canny(p, n, mu) > cfg.min_epsilon)
    return closed, passed if cfg.force_closure else np.ones(idx.size, dtype=bool)


def gate_force_closure(grasps: GraspSet, device: str = "cpu", config: HoldTestConfig | None = None, batch: int | None = None) -> GraspSet:
    """Step 8 alone for a filtered set (``hop filter --contacts-only``): record the hold contacts of its held grasps as
    stored (:func:`record_hold_contacts`) and apply the force-closure gate; a held grasp that does not settle or is not
    in force closure loses ``held`` (its stored pose stays). ``extra["hold_test"]["force_closure"]`` records the gate
    and the per-grasp ε (None: not held before)."""
    cfg = config or HoldTestConfig()
    out = grasps.subset(np.arange(len(grasps)))
    idx = np.flatnonzero(grasps.held)
    closed = np.full(len(grasps), np.nan)
    passed = np.ones(len(grasps), dtype=bool)
    clear_hold_contacts(out, np.flatnonzero(~grasps.held))
    settled = np.ones(0, dtype=bool)
    if len(idx):
        res = record_hold_contacts(grasps.subset(idx), device, cfg, batch)
        store_hold_contacts(out, idx, res, cfg.max_contacts)
        closed[idx], passed[idx] = force_closure_gate(out, idx, cfg)
        settled = res["held"]
        lost = idx[~(passed[idx] & settled)]
        out.held[lost] = False
        clear_hold_contacts(out, lost)
    out.extra = dict(grasps.extra)
    out.extra["hold_test"] = {**dict(grasps.extra.get("hold_test", {})), "force_closure": _gate_record(cfg, grasps, closed, passed, object_friction),
                              "force_closure_unsettled": int((~settled).sum())}
    return out


def _gate_record(cfg: HoldTestConfig, grasps: GraspSet, closed: np.ndarray, passed: np.ndarray, object_friction) -> dict:
    """The manifest's record of the force-closure gate: settings, counts (of the grasps tested: ``closed`` is NaN for
    the others) and per grasp whether its hold contacts are in force closure (None: not tested)."""
    tested = np.isfinite(closed)
    return {"on": bool(cfg.force_closure), "min_epsilon": float(cfg.min_epsilon),
            "mu": float(cfg.fc_mu if cfg.fc_mu is not None else object_friction(grasps.object)),
            "tested": int(tested.sum()), "closed": int((closed[tested] > 0).sum()), "passed": int(passed[tested].sum()),
            "in_force_closure": [None if not t else bool(c) for t, c in zip(tested, closed, strict=True)]}


def retest_stored(grasps: GraspSet, device: str, cfg: HoldTestConfig, batch: int | None = None, seed: int = 0) -> dict[str, np.ndarray]:
    """Hold test of grasps exactly as stored (no squeeze added: the hand starts at ``finger_q`` and is driven to
    ``finger_target``, as when the env resets a clip), ``cfg.verify_draws`` worlds per grasp with their own
    perturbation draws.

    Returns:
        Dict with ``held`` [G] (held in every draw), ``max_shift`` [G], ``carry_shift`` [G] [m] and ``carry_rotation``
        [G] [rad] (largest over the draws), and the
        settle phase's end of the first draw (no perturbation acts before it, so every draw settles alike):
        ``settled_rel_pos`` [G, 3], ``settled_rel_quat`` [G, 4] (object in the wrist frame), ``settled_finger_q``
        [G, D].
    """
    spec = load_hand_spec(grasps.hand)
    draws = max(1, int(cfg.verify_draws))
    q0, targets = grasp_joint_targets(spec, grasps, 0.0)
    q0, targets = np.repeat(q0, draws, axis=0), np.repeat(targets, draws, axis=0)
    cat, _ = _hold_in_batches(grasps.hand, grasps.object, q0, targets, device, cfg, (batch or len(grasps)) * draws, seed)
    out = {k: v.reshape(len(grasps), draws, *v.shape[1:])[:, 0] for k, v in cat.items()}
    out["held"] = cat["held"].reshape(len(grasps), draws).all(axis=1)
    for k in ("max_shift", "carry_shift", "carry_rotation"):
        out[k] = cat[k].reshape(len(grasps), draws).max(axis=1)
    return out


def _settled_in_object_frame(rel_pos, rel_quat):
    """Wrist pose in the object frame (object at identity) from the object's pose in the wrist frame."""
    inv_q = quat_conj(rel_quat)
    wrist_pos = -np.einsum("gij,gj->gi", quat_to_matrix(inv_q), rel_pos)
    wrist_quat = inv_q / np.linalg.norm(inv_q, axis=-1, keepdims=True)
    return wrist_pos, np.where(wrist_quat[:, 3:] < 0, -wrist_quat, wrist_quat)


def adopt_settled(grasps: GraspSet, idx, res: dict) -> None:
    """Store, in place, the settled configuration of grasps ``idx`` (wrist pose, ``finger_q``, keypoints) from a
    hold-test result ``res`` (rows aligned with ``idx``); their ``finger_target`` is left as it is."""
    idx = np.asarray(idx)
    if idx.size == 0:
        return
    wrist_pos, wrist_quat = _settled_in_object_frame(res["settled_rel_pos"], res["settled_rel_quat"])
    grasps.wrist_pos[idx] = wrist_pos
    grasps.wrist_quat[idx] = wrist_quat
    grasps.finger_q[idx] = res["settled_finger_q"]
    grasps.hand_keypoints[idx] = keypoint_positions(load_hand_spec(grasps.hand), wrist_pos, wrist_quat, res["settled_finger_q"])


def verify_grasps(grasps: GraspSet, device: str = "cpu", seed: int = 0, config: HoldTestConfig | None = None, batch: int | None = None) -> GraspSet:
    """Step 6 alone, for a set filtered before it existed: re-test its held grasps as stored; those that drop the
    object lose ``held`` (their stored pose stays). ``extra["hold_test"]["verify_max_shift"]`` records the shifts.

    A held grasp written before ``finger_target`` existed stores its squeezed targets as ``finger_q`` (the fingers
    sit inside the object; ``finger_target`` loads equal to it). For those the re-test's settled configuration
    becomes the stored pose (wrist, ``finger_q``, keypoints) and the targets stay ``finger_target``, which is
    what a set filtered now stores; ``extra["hold_test"]["adopted_settled"]`` counts them.

    The re-test's settle phase gives the held grasps' hold contacts, and the force-closure gate (step 8) applies."""
    cfg = config or HoldTestConfig()
    out = grasps.subset(np.arange(len(grasps)))
    shift = np.full(len(grasps), np.nan)
    closed = np.full(len(grasps), np.nan)
    passed = np.ones(len(grasps), dtype=bool)
    idx = np.flatnonzero(grasps.held)
    adopted = 0
    if len(idx):
        res = retest_stored(grasps.subset(idx), device, cfg, batch, seed + 1000)
        again, shift[idx] = res["held"], res["max_shift"]
        out.held[idx[~again]] = False
        legacy = np.all(grasps.finger_target[idx] == grasps.finger_q[idx], axis=1) & again
        adopt_settled(out, idx[legacy], {k: v[legacy] for k, v in res.items()})
        adopted = int(legacy.sum())
        store_hold_contacts(out, idx, res, cfg.max_contacts)
        closed[idx], passed[idx] = force_closure_gate(out, idx, cfg)
        out.held[idx[~passed[idx]]] = False
    clear_hold_contacts(out, np.flatnonzero(~out.held))
    out.extra = dict(grasps.extra)
    out.extra["hold_test"] = {**dict(grasps.extra.get("hold_test", {})), "verify": True,
                              "verify_max_shift": _finite_or_none(shift), "adopted_settled": adopted,
                              "force_closure": _gate_record(cfg, grasps, closed, passed, object_friction)}
    return out


def filter_grasps(grasps: GraspSet, device: str = "cpu", seed: int = 0, config: HoldTestConfig | None = None, batch: int | None = None) -> GraspSet:
    """Run the hold test on every grasp; return the set with ``held`` set and held grasps settled.

    Args:
        grasps: the candidates (object frame).
        device: Warp device for Newton/MuJoCo-Warp (``"cpu"``, ``"cuda"``, ``"cuda:0"``).
        seed: seed of the random perturbations.
        config: test parameters (default :class:`HoldTestConfig`).
        batch: worlds simulated together (default: all grasps in one scene). Given, every scene has exactly this many
            worlds (the last chunk is padded), so calls with varying candidate counts reuse one scene (:func:`hold_scene`).

    Returns:
        A new :class:`GraspSet`: ``held`` from the test; for held grasps the settled wrist pose and finger
        angles (object frame) and recomputed keypoints; extra["hold_test"] records the parameters and
        per-grasp ``max_shift`` [m] / ``max_rotation`` [rad]; held grasps carry their hold contacts
        (``hold_contact_*``) and passed the force-closure gate (step 8), whose record is ``extra["hold_test"]["force_closure"]``.
    """
    cfg = config or HoldTestConfig()
    out = grasps.subset(np.arange(len(grasps)))
    if len(grasps) == 0:
        return out
    spec = load_hand_spec(grasps.hand)
    if [d.name for d in spec.finger_dofs] != list(grasps.dof_names):
        raise ValueError(f"grasp set DoF names do not match hand '{grasps.hand}'")
    if cfg.squeeze_mode == "uniform":
        q0, targets = grasp_joint_targets(spec, grasps, cfg.squeeze, touching_bodies(spec, grasps, cfg.touch_tol))
    elif cfg.squeeze_mode == "balanced":
        q0, targets = grasp_joint_targets(spec, grasps, 0.0)
        lower, upper = (np.array([getattr(d, k) for d in spec.finger_dofs]) for k in ("lower", "upper"))
        targets[:, 6:] = np.clip(targets[:, 6:] + balanced_squeeze(spec, grasps, cfg.grip_force, cfg.max_squeeze), lower, upper)
    else:
        raise ValueError(f"HoldTestConfig.squeeze_mode must be 'uniform' or 'balanced', got {cfg.squeeze_mode!r}")
    res, timing = _hold_in_batches(grasps.hand, grasps.object, q0, targets, device, cfg, batch or len(grasps), seed, fixed=batch is not None)
    held = res["held"]
    out.held = held.copy()
    # a held grasp stores the configuration it settled at (wrist pose in the object frame, finger angles, their
    # keypoints: where the hand physically is, fingertips on the surface) and, as finger_target, the squeezed PD
    # targets that held it (a PD hand commanded to the settled angles would exert no grip)
    adopt_settled(out, np.flatnonzero(held), {k: v[held] for k, v in res.items()})
    out.finger_target[held] = targets[held, 6:]
    verify_shift = np.full(len(grasps), np.nan)
    idx = np.flatnonzero(held)
    contacts = {k: v[held] for k, v in res.items()}  # the hold contacts: the settle phase's end, where the grasp is stored
    if cfg.verify and held.any():
        again = retest_stored(out.subset(idx), device, cfg, batch, seed + 1000)
        contacts = again  # the re-test starts from the stored configuration
        again, verify_shift[idx] = again["held"], again["max_shift"]
        out.held[idx[~again]] = False
    # step 8: the force-closure gate on the contacts that carry the grip
    store_hold_contacts(out, idx, contacts, cfg.max_contacts)
    closed, passed = np.full(len(grasps), np.nan), np.ones(len(grasps), dtype=bool)
    closed[idx], passed[idx] = force_closure_gate(out, idx, cfg)
    out.held[idx[~passed[idx]]] = False
    # a grasp that fails the re-test or the gate is not held: it goes back to its synthesised pose
    lost = idx[~out.held[idx]]
    for name in ("wrist_pos", "wrist_quat", "finger_q", "finger_target", "hand_keypoints"):
        getattr(out, name)[lost] = getattr(grasps, name)[lost]
    clear_hold_contacts(out, np.flatnonzero(~out.held))
    out.extra = dict(grasps.extra)
    out.extra["hold_test"] = {
        **dataclasses.asdict(cfg),
        "seed": int(seed),
        "device": str(device),
        "max_shift": [float(x) for x in res["max_shift"]],
        "max_rotation": [float(x) for x in res["max_rotation"]],
        "settle_shift": [float(x) for x in res["settle_shift"]],
        "settle_rotation": [float(x) for x in res["settle_rotation"]],
        "overflow_worlds": int(res["overflow"].sum()),
        "settled_finger_q": [[float(x) for x in row] for row in res["settled_finger_q"]],
        "held_first_test": [bool(x) for x in held],
        "first_failed_phase": [int(x) for x in res["first_failed_phase"]],
        "verify_max_shift": _finite_or_none(verify_shift),
        "force_closure": _gate_record(cfg, grasps, closed, passed, object_friction),
        # wall times of the first test [s]: scene setup (0 when reused) and simulation
        "build_s": round(timing["build_s"], 3),
        "simulate_s": round(timing["simulate_s"], 3),
        "scenes_built": timing["scenes_built"],
        "scenes_reused": timing["scenes_reused"],
    }
    return out
