"""Grasp pose candidates by differentiable force-closure optimisation (DexGraspNet-style, batched, torch).

This is HOP's "Synthesizing Grasp Pose Candidates" step: given a hand and a rigid object, produce many
static grasps ``g = {T^h, R^h, θ, P^h}`` in the object's frame, following DexGraspNet (Wang et al. 2023),
which optimises Liu et al.'s (2021) differentiable force-closure energy by annealed, Metropolis-corrected
gradient steps over the hand pose and a discrete choice of contact points.

Why torch and not Warp: the optimisation is a few hundred small dense tensor ops per step (forward
kinematics over a 16-body tree, point/plane distances, a 6×3C grasp matrix) that need reverse-mode gradients
through data-dependent gathers (the MCMC-chosen contacts, the nearest face of the nearest convex piece) and
``max``/``min`` selections. torch's autograd gives those gradients for free on CPU and CUDA with one code
path and no hand-written adjoints (one exception, the object distance: :class:`ConvexSDF` applies its
gradient, the selected face normal, directly). The per-op launch overhead is not negligible on a GPU, so on CUDA
:func:`optimize` captures the whole step, backward pass included, as one CUDA graph and replays it.
Two terms are Warp kernels inside that torch graph (``SynthesisConfig.energy_backend``): the object distance
(:func:`convex_sdf_kernel`; torch's route wrote all P·F plane distances of every point to memory and read them back)
and the sphere pairs of E_spen (:func:`sphere_overlap_kernel` and its adjoint; torch gathered both centres of every
pair, forward and backward). They launch on torch's current stream, so a captured graph includes them. Timings of
both backends: docs/experiments/grasp-synthesis-rate.md. torch, numpy and trimesh are imported lazily inside the
functions that need them.

Model (everything in the object frame, object at the origin with identity orientation):

* **Parameters** per grasp: wrist translation ``t`` [m] (3), wrist rotation as the 6D representation of
  Zhou et al. 2019 (two matrix columns, Gram–Schmidt), finger joints normalised to their limits,
  ``u = (q - lower) / (upper - lower)`` (in [0, 1] inside the limits).
* **Hand**: :class:`TorchHand` evaluates the same forward kinematics as
  :func:`hot_warp.assets.hand_spec.forward_kinematics`, batched, level by level of the body tree.
  Colliders are approximated by spheres: 3–6 per capsule (spacing ≤ radius, so the uncovered depth between
  spheres is < 0.14 r) and a grid in the mid-plane of each box with radius = its smallest half extent.
* **Contact candidates**: points on the palmar (−z, towards the palm) side of every finger capsule (three
  stations along the bone × three angles of 0, ±25° around the palmar direction), two on each fingertip cap
  and a 3×3 grid on the palmar face of each box. Each grasp holds C = 4 candidate indices that are
  re-sampled by MCMC switching (each index switches with probability ``switch_prob`` per step; a switch
  that would pick a candidate twice is dropped). Optionally (``spread_contacts``) slot k switches only
  within its own pool (:meth:`TorchHand.contact_pools`: thumb, index, middle, rest of the hand incl. the
  palm). E_fc = ||Gc||² is also zero for a two-fingertip pinch whose contacts lie on one line, which cannot
  resist a torque about that line; spreading removes those optima but did not raise the hold rate, so it is off
  by default (docs/experiments/grasp-yield.md).
* **Object**: a signed distance from the convex collider pieces (:class:`ConvexSDF`): per piece the max
  over its face planes (exact inside a piece, a lower bound outside), union = min over pieces; the surface
  normal is that of the arg-max face.

Energy per grasp (weights in :class:`SynthesisConfig`)::

    E = E_fc + w_dis E_dis + w_pen E_pen + w_spen E_spen + w_joint E_joint (+ w_ground E_ground) (+ w_eps E_eps)
    E_fc    = || G c ||²  with c = stacked inward normals, G = [I; [p_i]×] (DexGraspNet's relaxed residual:
              unit normal forces must produce a zero net force and torque)
    E_dis   = Σ_i |sdf(p_i)|                                  contacts on the surface [m]
    E_pen   = Σ_s relu(r_s − sdf(c_s))                         hand spheres inside the object [m]
    E_spen  = Σ_{s<s'} relu(r_s + r_s' − |c_s − c_s'|)          hand self-penetration [m] between capsule
              spheres, plus relu(r_s − box_sdf(c_s)) against the palm box (non-adjacent bodies only; pairs
              that already touch in the zero pose are exempt)
    E_joint = Σ_j (relu(q_j − upper_j) + relu(lower_j − q_j))   joint-limit violation [rad]
    E_ground= Σ_s relu(ground_z + r_s − n · c_s)                optional, off by default: hand spheres under the
              table plane n · p = ground_z (n = ``ground_normal``; a rest pose's: RestPoses.ground_plane), so that
              a Grasp can reach the grasp with the object resting on the table
    E_eps   = relu(eps_target − ε̂)                              optional, off by default: ε̂ the contacts'
              Ferrari–Canny ε (friction cones, :func:`ferrari_canny_estimate`). E_fc is blind to how much
              wrench the contacts can resist; w_eps = 5 did not raise the verified yield measurably
              (docs/experiments/grasp-yield.md)

Schedule (DexGraspNet's annealing, compressed to ``steps``): each step proposes
``x' = x − s_k · g / (sqrt(v) + 1e-6) + σ_k ξ`` (``v`` a per-grasp RMS of the gradient, ξ ~ N(0, 1),
σ_k = ``langevin_noise · s_k · sqrt(T_k / T_0)``), re-samples contacts, evaluates E(x') and its gradient in
one forward/backward pass and accepts per grasp with probability ``min(1, exp((E − E') / T_k))``. Step size
``s_k = step_size · stepsize_decay^⌊k / P_s⌋`` and temperature ``T_k = T_0 · cooling^⌊k / P_T⌋`` with
periods chosen so that the run sees ``stepsize_events`` and ``cooling_events`` decays (DexGraspNet: 6000
steps, s 0.005 decaying 0.95 every 50, T_0 = 18 cooling 0.95 every 30).

Initialisation (DexGraspNet): a point on the object's convex hull inflated by a random 1–4 cm is picked
(area-weighted), the palm centre is put there with the palm normal (−z of the wrist) pointing at the hull
along its inward normal, jittered by up to 30° with a uniform roll; fingers start near a relaxed pose
(flexion DoF at 30 % of their range, others at 0, plus noise; flexion DoF as in
:func:`hot_warp.assets.hand_spec.flexion_mask`: ``*_flex`` names, else the hand's dominant joint axis).

Quality terms reported per grasp (:func:`evaluate_grasps`, on the exact colliders rather than the sphere
model): ``fc_residual`` = E_fc at the final contacts; ``contact_distance`` = mean |sdf| of the C
contacts [m]; ``max_penetration`` [m] = the deepest of (a) dense object-surface samples inside the exact
capsule/box colliders and (b) dense hand-collider surface samples inside the object (exact for convex
pieces). :func:`quality_thresholds` gives the acceptance thresholds.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import numpy as np
import trimesh
import warp as wp

from hot_warp.assets.errors import AssetError
from hot_warp.assets.hand_spec import HandSpec, flexion_mask, keypoint_positions
from hot_warp.assets.library import load_hand_spec, load_object_geometry
from hot_warp.assets.objects import OBJECT_NAMES, build_object
from hot_warp.progress import progress as progress_bar
from hot_warp.rotations import quat_from_matrix, quat_to_matrix

from .grasp_set import GraspSet

MAX_FC_RESIDUAL = 0.3
"""Acceptance threshold on ``fc_residual`` (unit normal forces; 0.3 ≈ a net force of 0.55 N for 4 N of
total normal force)."""
MAX_PENETRATION = 0.005
"""Acceptance threshold on ``max_penetration`` [m]."""
MAX_CONTACT_DISTANCE = 0.005
"""Acceptance threshold on ``contact_distance`` [m]."""


def quality_thresholds() -> dict[str, float]:
    """The acceptance thresholds for synthesised grasps.

    A grasp is a candidate for the hold test when ``fc_residual < 0.3`` (unit normal forces),
    ``max_penetration < 5 mm`` and ``contact_distance < 5 mm``. Chosen from the distributions measured on
    CPU (seed 0, MANO hand, 16 grasps per object, 1000–3000 steps): ``fc_residual`` is bimodal — converged
    contact sets sit below 0.15 (cube: all below 0.012), unconverged ones (normals that cannot balance,
    typically a contact left on the wrong side) at 0.45–3.3, so 0.3 splits the modes; ``contact_distance``
    has a median of 1–1.5 mm and a tail to 6–9 mm from contacts that never reached the surface, and 5 mm
    (about half a fingertip radius) cuts that tail; ``max_penetration`` has a median below 0.5 mm and a
    maximum of 3–4 mm, so its 5 mm bound only rejects gross failures (a palm sunk into the object). Pass
    rates measured: cube 14/16 (1000 steps), bottle 4/16 (1000 steps) and 10/16 (1500 steps).

    Returns:
        ``{"fc_residual": τ_fc, "max_penetration": m, "contact_distance": m}``.
    """
    return {"fc_residual": MAX_FC_RESIDUAL, "max_penetration": MAX_PENETRATION, "contact_distance": MAX_CONTACT_DISTANCE}


GEOMETRY_TERMS = ("max_penetration", "contact_distance")
"""The quality terms that say the pose is plausible (no deep penetration, contacts on the surface), as against
``fc_residual``, which scores the contact normals; for five-contact bottle grasps the hold test decides better than
``fc_residual`` (docs/experiments/grasp-yield.md)."""


def passes_thresholds(grasps: GraspSet, thresholds: dict[str, float] | None = None, terms=None) -> np.ndarray:
    """[G] bool: the grasps that meet :func:`quality_thresholds` (or the given thresholds) in every term of
    ``terms`` (default: all three; :data:`GEOMETRY_TERMS` for the pose-plausibility terms alone)."""
    t = thresholds or quality_thresholds()
    terms = tuple(t) if terms is None else tuple(terms)
    unknown = [k for k in terms if k not in t]
    if unknown:
        raise ValueError(f"passes_thresholds: unknown terms {unknown} (known: {', '.join(t)})")
    ok = np.ones(len(grasps), dtype=bool)
    for k in terms:
        ok &= np.asarray(getattr(grasps, k)) < t[k]
    return ok


GATES = ("none", "geometry", "all")
"""Gates that choose a grasp set's candidates for the hold test: every grasp, :data:`GEOMETRY_TERMS`, or all three
quality terms."""


def gate_thresholds(gate: str, overrides=()) -> tuple[dict[str, float], tuple[str, ...]]:
    """The hold test's gate as (thresholds, terms): ``gate`` (one of :data:`GATES`) with each ``"TERM=VALUE"`` of
    ``overrides`` replacing that term's threshold and adding the term if the gate did not have it.

    Raises:
        ValueError: an unknown gate or a bad override, named.
    """
    if gate not in GATES:
        raise ValueError(f"gate {gate!r}: expected one of {', '.join(GATES)}")
    t = dict(quality_thresholds())
    terms = list({"none": (), "geometry": GEOMETRY_TERMS, "all": tuple(t)}[gate])
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or key not in t:
            raise ValueError(f"--gate-threshold {item!r}: expected TERM=VALUE with TERM one of {', '.join(t)}")
        try:
            t[key] = float(value)
        except ValueError:
            raise ValueError(f"--gate-threshold {item!r}: {value!r} is not a number") from None
        if not t[key] > 0:
            raise ValueError(f"--gate-threshold {item!r}: the threshold must be > 0")
        if key not in terms:
            terms.append(key)
    return t, tuple(terms)


@dataclasses.dataclass
class SynthesisConfig:
    """Energy weights, annealing schedule and initialisation of :func:`synthesize_grasps`."""

    num_contacts: int = 4
    """Contacts per grasp C."""
    w_dis: float = 100.0
    """Weight of E_dis [1/m]."""
    w_pen: float = 100.0
    """Weight of E_pen [1/m]."""
    w_spen: float = 10.0
    """Weight of E_spen [1/m]."""
    w_joint: float = 100.0
    """Weight of E_joint [1/rad]."""
    w_ground: float = 0.0
    """Weight of E_ground [1/m]; 0 disables it."""
    ground_z: float = -1.0
    """Height of the ground plane along ``ground_normal`` in the object frame [m] for E_ground."""
    ground_normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Up direction of the ground plane in the object frame (unit) for E_ground."""
    w_eps: float = 0.0
    """Weight of E_eps = relu(eps_target − ε̂), ε̂ the contacts' Ferrari–Canny ε (:func:`ferrari_canny_estimate`);
    0 disables it."""
    eps_target: float = 0.2
    """Margin E_eps asks for, in Ferrari–Canny units (N per unit total normal force, torques over the largest contact
    distance from the COM)."""
    eps_mu: float = 0.8
    """Friction coefficient of E_eps's cones (the bottle's)."""
    eps_iterations: int = 30
    """Subgradient steps of E_eps's search for the weakest wrench direction (:func:`ferrari_canny_estimate`)."""
    step_size: float = 0.005
    """Initial step s_0 (metres for the translation, 6D units for rotation, radians for joints)."""
    stepsize_decay: float = 0.95
    """Step-size decay factor per step-size period."""
    stepsize_events: int = 120
    """Number of step-size decays over the run."""
    init_temperature: float = 18.0
    """Initial Metropolis temperature T_0 (energy units)."""
    cooling: float = 0.95
    """Temperature decay factor per cooling period."""
    cooling_events: int = 200
    """Number of temperature decays over the run."""
    rms_decay: float = 0.9
    """Per-grasp RMS decay of the squared gradient (the step normaliser)."""
    langevin_noise: float = 0.1
    """Langevin noise as a fraction of the step, scaled by sqrt(T/T_0)."""
    switch_prob: float = 0.25
    """Per-contact probability of switching to a random candidate in a step."""
    spread_contacts: bool = False
    """Draw each contact slot from its own finger's pool (:meth:`TorchHand.contact_pools`)."""
    init_distance: tuple[float, float] = (0.01, 0.04)
    """Range of the hull inflation for the initial palm position [m]."""
    init_jitter: float = math.pi / 6
    """Maximum tilt of the initial palm normal away from the hull normal [rad]."""
    relaxed_flex: float = 0.3
    """Relaxed pose: flexion DoF at this fraction of their range."""
    init_joint_noise: float = 0.05
    """Std of the initial normalised joint noise."""
    object_samples: int = 4096
    """Object surface samples for the final penetration measurement."""
    energy_backend: str = "auto"
    """How the optimisation computes its two heaviest terms, the object distance (:class:`ConvexSDF`) and the sphere
    pairs of E_spen (:meth:`TorchHand.self_penetration`): ``"auto"`` / ``"warp"``, Warp kernels (float32), or
    ``"torch"``, plain torch ops."""


# ---------------------------------------------------------------------------------------------------------
# torch hand model
# ---------------------------------------------------------------------------------------------------------
class TorchHand:
    """Batched torch forward kinematics and collider/contact geometry of a :class:`HandSpec`.

    Args:
        spec: the hand.
        device: torch device string.
        dtype: torch float dtype.
    """

    def __init__(self, spec: HandSpec, device: str = "cpu", dtype=None):
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        self.spec = spec
        self.device = torch.device(device)
        self.dtype = dtype or torch.float32
        t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=self.dtype, device=self.device)  # noqa: E731
        bodies = spec.bodies
        index = {b.name: i for i, b in enumerate(bodies)}
        nb = len(bodies)
        depth = [0] * nb
        for i, b in enumerate(bodies):
            if b.parent is not None:
                depth[i] = depth[index[b.parent]] + 1
        # joint DoF slots: 3 per non-root body, padded with angle 0 (index D into [q, 0])
        dofs = spec.finger_dofs
        self.num_dofs = len(dofs)
        self.lower = t([d.lower for d in dofs])
        self.upper = t([d.upper for d in dofs])
        self.dof_names = [d.name for d in dofs]
        slot_axis, slot_idx, k = [], [], 0
        self.nonroot = [i for i, b in enumerate(bodies) if b.parent is not None]
        for i in self.nonroot:
            b = bodies[i]
            if len(b.dofs) > 3:
                raise ValueError(f"hand '{spec.name}': body '{b.name}' has more than 3 DoF")
            for s in range(3):
                if s < len(b.dofs):
                    ax = np.asarray(b.dofs[s].axis, dtype=np.float64)
                    slot_axis.append(ax / np.linalg.norm(ax))
                    slot_idx.append(k)
                    k += 1
                else:
                    slot_axis.append(np.array([1.0, 0.0, 0.0]))
                    slot_idx.append(self.num_dofs)
        ax = np.stack(slot_axis)
        kmat = np.zeros((len(ax), 3, 3))
        kmat[:, 0, 1], kmat[:, 0, 2], kmat[:, 1, 2] = -ax[:, 2], ax[:, 1], -ax[:, 0]
        kmat[:, 1, 0], kmat[:, 2, 0], kmat[:, 2, 1] = ax[:, 2], -ax[:, 1], ax[:, 0]
        self._K = t(kmat)
        self._K2 = t(kmat @ kmat)
        self._slot_idx = torch.as_tensor(slot_idx, device=self.device)
        self._origin_pos = t([bodies[i].origin_pos for i in self.nonroot])
        self._origin_rot = t(quat_to_matrix(np.asarray([bodies[i].origin_quat for i in self.nonroot])))
        # levels of the tree: computed in level order, then permuted back to spec order
        order = [0]
        self._levels = []
        for lev in range(1, max(depth) + 1):
            members = [i for i in range(nb) if depth[i] == lev]
            pos_in_order = {b: j for j, b in enumerate(order)}
            parents = [pos_in_order[index[bodies[i].parent]] for i in members]
            nr = [self.nonroot.index(i) for i in members]
            self._levels.append((torch.as_tensor(nr, device=self.device), torch.as_tensor(parents, device=self.device)))
            order += members
        self._inv_order = torch.as_tensor(np.argsort(order), device=self.device)
        self._build_geometry(index, t)

    def _finger_of(self, index, name: str) -> str:
        """The finger (child of the root on the chain to ``name``) a body belongs to; the root's own name for the root."""
        b = self.spec.body(name)
        while b.parent is not None and self.spec.body(b.parent).parent is not None:
            b = self.spec.body(b.parent)
        return b.name

    def contact_pools(self, num_contacts: int, spread: bool = False):
        """Per-slot candidate pools: (pool [C, P] candidate indices, pool_size [C]) (torch).

        Without ``spread`` every slot may take any candidate (DexGraspNet). With ``spread``, slot 0 takes the thumb's candidates (a finger whose name contains ``thumb``, if any), the next slots
        one other finger each in spec order, and the last slot everything left (the remaining fingers and
        the palm), so a grasp's contacts are spread over distinct fingers and cannot all collapse onto one
        line between two fingertips. With fewer fingers than slots the pools repeat.
        """
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        if not spread:
            pool = torch.arange(self.num_candidates, device=self.device).repeat(num_contacts, 1)
            return pool, torch.full((num_contacts,), self.num_candidates, device=self.device)
        groups = list(dict.fromkeys(self.cand_group.tolist()))
        root = self.spec.bodies[0].name
        thumb = [g for g in groups if "thumb" in g]
        others = [g for g in groups if g not in thumb and g != root]
        ordered = thumb + others + ([root] if root in groups else [])
        slots = [[g] for g in ordered[: num_contacts - 1]] + [ordered[num_contacts - 1 :]]
        slots = [sl for sl in slots if sl]
        while len(slots) < num_contacts:
            slots.append(slots[len(slots) % max(len(ordered), 1)])
        members = [np.nonzero(np.isin(self.cand_group, sl))[0] for sl in slots[:num_contacts]]
        width = max(len(m) for m in members)
        pool = np.stack([np.resize(m, width) for m in members])
        return torch.as_tensor(pool, device=self.device), torch.as_tensor([len(m) for m in members], device=self.device)

    # ---- kinematics ------------------------------------------------------------------------------------
    def forward_kinematics(self, wrist_pos, wrist_rot, finger_q):
        """Body poses.

        Args:
            wrist_pos: [B, 3] root position [m].
            wrist_rot: [B, 3, 3] root rotation matrix.
            finger_q: [B, D] finger joint angles [rad] in ``spec.finger_dofs`` order.

        Returns:
            (body_pos [B, NB, 3], body_rot [B, NB, 3, 3]) in ``spec.bodies`` order.
        """
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        bsz = finger_q.shape[0]
        qf = torch.cat([finger_q, finger_q.new_zeros(bsz, 1)], dim=1).index_select(1, self._slot_idx)  # [B, S]
        s, c = torch.sin(qf)[..., None, None], torch.cos(qf)[..., None, None]
        eye = torch.eye(3, dtype=self.dtype, device=self.device)
        r = eye + s * self._K + (1.0 - c) * self._K2  # [B, S, 3, 3] Rodrigues
        r = r.view(bsz, -1, 3, 3, 3)
        rj = r[:, :, 0] @ r[:, :, 1] @ r[:, :, 2]  # [B, NR, 3, 3] intrinsic composition
        rl = self._origin_rot @ rj
        pos, rot = wrist_pos[:, None], wrist_rot[:, None]
        # index_select (not advanced indexing): its backward is a fast index_add on CPU
        for nr, par in self._levels:
            rp, pp = rot.index_select(1, par), pos.index_select(1, par)
            pos = torch.cat([pos, pp + (rp @ self._origin_pos[nr][..., None])[..., 0]], dim=1)
            rot = torch.cat([rot, rp @ rl.index_select(1, nr)], dim=1)
        return pos.index_select(1, self._inv_order), rot.index_select(1, self._inv_order)

    @staticmethod
    def points_on_bodies(body_pos, body_rot, body_idx, local):
        """World positions [B, N, 3] of points given by body indices [N] (or [B, N]) and offsets [N, 3] (or [B, N, 3])."""
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        if body_idx.dim() == 1:
            p, r = body_pos.index_select(1, body_idx), body_rot.index_select(1, body_idx)
            return p + (r @ local[None, ..., None])[..., 0]
        p = torch.gather(body_pos, 1, body_idx[..., None].expand(-1, -1, 3))
        r = torch.gather(body_rot, 1, body_idx[..., None, None].expand(-1, -1, 3, 3))
        return p + (r @ local[..., None])[..., 0]

    # ---- colliders as spheres, contact candidates -------------------------------------------------------
    def _build_geometry(self, index, t) -> None:
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        spec = self.spec
        sph_body, sph_c, sph_r, sph_kind = [], [], [], []
        cand_body, cand_p, cand_n = [], [], []
        caps_body, caps_p0, caps_p1, caps_r = [], [], [], []
        box_body, box_c, box_h, box_q = [], [], [], []
        tips = set(spec.fingertips)
        for i, b in enumerate(spec.bodies):
            for cap in b.capsules:
                p0, p1, r = np.asarray(cap.p0, dtype=np.float64), np.asarray(cap.p1, dtype=np.float64), cap.radius
                caps_body.append(i)
                caps_p0.append(p0)
                caps_p1.append(p1)
                caps_r.append(r)
                length = float(np.linalg.norm(p1 - p0))
                n = max(2, int(math.ceil(length / r)) + 1)
                for s in np.linspace(0.0, 1.0, n):
                    sph_body.append(i)
                    sph_c.append(p0 + s * (p1 - p0))
                    sph_r.append(r)
                    sph_kind.append(0)
                if b.parent is None:
                    continue  # root capsules (wrist crease) are not contact candidates
                axis = (p1 - p0) / length if length > 1e-9 else np.array([1.0, 0.0, 0.0])
                palmar = np.array([0.0, 0.0, -1.0]) - axis * (-axis[2])
                palmar /= np.linalg.norm(palmar)
                lateral = np.cross(axis, palmar)
                for s in (0.2, 0.5, 0.8):
                    for a in (-math.radians(25.0), 0.0, math.radians(25.0)):
                        d = math.cos(a) * palmar + math.sin(a) * lateral
                        cand_body.append(i)
                        cand_p.append(p0 + s * (p1 - p0) + r * d)
                        cand_n.append(d)
                if b.name in tips:
                    for a in (math.radians(30.0), math.radians(60.0)):
                        d = math.cos(a) * axis + math.sin(a) * palmar
                        cand_body.append(i)
                        cand_p.append(p1 + r * d)
                        cand_n.append(d)
            for bx in b.boxes:
                c, h = np.asarray(bx.center, dtype=np.float64), np.asarray(bx.half_extents, dtype=np.float64)
                rb = quat_to_matrix(np.asarray(bx.quat, dtype=np.float64))
                box_body.append(i)
                box_c.append(c)
                box_h.append(h)
                box_q.append(rb)
                # sphere grid in the mid-plane normal to the thinnest axis
                thin = int(np.argmin(h))
                rad = float(h[thin])
                others = [a for a in range(3) if a != thin]
                spacing = 0.7 * rad
                grids = [np.linspace(-max(h[a] - rad, 0.0), max(h[a] - rad, 0.0), max(2, int(math.ceil(2 * max(h[a] - rad, 0.0) / spacing)) + 1)) for a in others]
                for u in grids[0]:
                    for v in grids[1]:
                        loc = np.zeros(3)
                        loc[others[0]], loc[others[1]] = u, v
                        sph_body.append(i)
                        sph_c.append(c + rb @ loc)
                        sph_r.append(rad)
                        sph_kind.append(1)
                # contact candidates on the palmar face (the face whose normal is closest to body -z)
                face_normals = np.concatenate([rb.T, -rb.T])  # rows: ±box axes in the body frame
                fi = int(np.argmax(face_normals @ np.array([0.0, 0.0, -1.0])))
                ax_i = fi % 3
                sign = 1.0 if fi < 3 else -1.0
                oth = [a for a in range(3) if a != ax_i]
                for u in (-0.6, 0.0, 0.6):
                    for v in (-0.6, 0.0, 0.6):
                        loc = np.zeros(3)
                        loc[ax_i] = sign * h[ax_i]
                        loc[oth[0]], loc[oth[1]] = u * h[oth[0]], v * h[oth[1]]
                        cand_body.append(i)
                        cand_p.append(c + rb @ loc)
                        cand_n.append(face_normals[fi])
        if not cand_body:
            raise ValueError(f"hand '{spec.name}': no contact candidates (no finger capsules or boxes)")
        self.sphere_body = torch.as_tensor(sph_body, device=self.device)
        self.sphere_local = t(sph_c)
        self.sphere_radius = t(sph_r)
        self.cand_body = torch.as_tensor(cand_body, device=self.device)
        self.cand_local = t(cand_p)
        self.num_candidates = len(cand_body)
        self.cand_group = np.asarray([self._finger_of(index, spec.bodies[i].name) for i in cand_body])
        self.capsule_body = torch.as_tensor(caps_body, device=self.device)
        self.capsule_p0, self.capsule_p1, self.capsule_radius = t(caps_p0), t(caps_p1), t(caps_r)
        self.box_body = torch.as_tensor(box_body, device=self.device, dtype=torch.long)
        self.box_center = t(box_c).reshape(-1, 3)
        self.box_half = t(box_h).reshape(-1, 3)
        self.box_rot = t(box_q).reshape(-1, 3, 3)
        # self-penetration: pairs of spheres of different, non-adjacent bodies that do not overlap in the zero
        # pose (box-grid spheres excluded: finger spheres are tested against the boxes analytically instead)
        sb = np.asarray(sph_body)
        parent = [index[b.parent] if b.parent else -1 for b in spec.bodies]
        adjacent = np.zeros((len(spec.bodies),) * 2, dtype=bool)
        for i, p in enumerate(parent):
            adjacent[i, i] = True
            if p >= 0:
                adjacent[i, p] = adjacent[p, i] = True
        zero = torch.zeros(1, self.num_dofs, dtype=self.dtype, device=self.device)
        bp, br = self.forward_kinematics(zero.new_zeros(1, 3), torch.eye(3, dtype=self.dtype, device=self.device)[None], zero)
        c0 = self.points_on_bodies(bp, br, self.sphere_body, self.sphere_local)[0].cpu().double().numpy()
        rr = np.asarray(sph_r)
        capsule_sphere = np.asarray(sph_kind) == 0
        dist0 = np.linalg.norm(c0[:, None] - c0[None], axis=-1)
        mask = ~adjacent[sb[:, None], sb[None]] & (dist0 > rr[:, None] + rr[None] + 1e-3)
        mask &= capsule_sphere[:, None] & capsule_sphere[None]
        pi, pj = np.nonzero(np.triu(mask, 1))
        self.spen_i = torch.as_tensor(pi, device=self.device)
        self.spen_j = torch.as_tensor(pj, device=self.device)
        self.spen_reach = t(rr[pi] + rr[pj])
        # the sphere pairs for the Warp kernels (float32: one thread per grasp sums its pairs, forward and backward)
        self.spen_backend = "warp" if self.dtype == torch.float32 and len(pi) else "torch"
        if self.spen_backend == "warp":
            wp.init()  # no-op once Warp is up
            self._spen_pairs_t = torch.as_tensor(np.stack([pi, pj], axis=1), dtype=torch.int32, device=self.device).contiguous()
            self._spen_pairs_wp = wp.from_torch(self._spen_pairs_t, dtype=wp.vec2i, requires_grad=False)
            self._spen_reach_wp = wp.from_torch(self.spen_reach, requires_grad=False)
            self._wp_device = _warp_device(self.device)
            self._streams: dict = {}
        # capsule spheres vs boxes of other, non-adjacent bodies
        bi, bj = [], []
        if box_body:
            bc0 = bp[0, self.box_body] + (br[0, self.box_body] @ self.box_center[..., None])[..., 0]
            brot0 = br[0, self.box_body] @ self.box_rot
            d0 = _box_sdf_t(torch.as_tensor(c0, dtype=self.dtype, device=self.device)[None], bc0[None], brot0[None], self.box_half)[0]
            for si in np.nonzero(capsule_sphere)[0]:
                for k, b in enumerate(box_body):
                    if not adjacent[sb[si], b] and float(d0[si, k]) > rr[si] + 1e-3:
                        bi.append(si)
                        bj.append(k)
        self.sbox_sphere = torch.as_tensor(bi, device=self.device, dtype=torch.long)
        self.sbox_box = torch.as_tensor(bj, device=self.device, dtype=torch.long)

    def self_penetration(self, body_pos, body_rot, centres):
        """E_spen [B] [m]: sphere–sphere overlaps plus sphere–box overlaps of non-adjacent bodies.

        Args:
            body_pos: [B, NB, 3] body positions.
            body_rot: [B, NB, 3, 3] body rotations.
            centres: [B, S, 3] world sphere centres [m].
        """
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        if self.spen_backend == "warp":
            e = _sphere_overlap_function().apply(centres, self)
        else:
            dij = (centres.index_select(1, self.spen_i) - centres.index_select(1, self.spen_j)).norm(dim=-1)
            e = torch.relu(self.spen_reach - dij).sum(-1)
        if self.sbox_sphere.numel():
            bb = self.box_body.index_select(0, self.sbox_box)
            rot = body_rot.index_select(1, bb)
            ctr = body_pos.index_select(1, bb) + (rot @ self.box_center.index_select(0, self.sbox_box)[..., None])[..., 0]
            brot = rot @ self.box_rot.index_select(0, self.sbox_box)
            c = centres.index_select(1, self.sbox_sphere)
            d = _box_sdf_pairs_t(c, ctr, brot, self.box_half.index_select(0, self.sbox_box))
            e = e + torch.relu(self.sphere_radius.index_select(0, self.sbox_sphere) - d).sum(-1)
        return e


    def _sphere_overlap(self, centres):
        """Σ over the sphere pairs of relu(reach − |c_i − c_j|) [B] of float32 centres [B, S, 3] (:func:`sphere_overlap_kernel`)."""
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        c = centres.detach().contiguous()
        e = torch.empty(c.shape[0], dtype=self.dtype, device=self.device)
        if c.shape[0]:
            wp.launch(sphere_overlap_kernel, dim=c.shape[0], device=self._wp_device, stream=_warp_stream(self.device, self._streams),
                      inputs=[wp.from_torch(c, dtype=wp.vec3, requires_grad=False), self._spen_pairs_wp, self._spen_reach_wp],
                      outputs=[wp.from_torch(e, requires_grad=False)])
        return e

    def _sphere_overlap_grad(self, centres, grad_e):
        """d(Σ_b grad_e[b] · E_b) / d centres [B, S, 3] (:func:`sphere_overlap_grad_kernel`)."""
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        c = centres.detach().contiguous()
        g = torch.zeros_like(c)
        if c.shape[0]:
            wp.launch(sphere_overlap_grad_kernel, dim=c.shape[0], device=self._wp_device, stream=_warp_stream(self.device, self._streams),
                      inputs=[wp.from_torch(c, dtype=wp.vec3, requires_grad=False), self._spen_pairs_wp, self._spen_reach_wp,
                              wp.from_torch(grad_e.detach().to(self.dtype).contiguous(), requires_grad=False)],
                      outputs=[wp.from_torch(g, dtype=wp.vec3, requires_grad=False)])
        return g


def _warp_device(device):
    """The Warp device of a torch device; a bare ``cuda`` (index None) means torch's current CUDA device."""
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    device = torch.device(device)
    if device.type == "cuda" and device.index is None:
        device = torch.device("cuda", torch.cuda.current_device())
    return wp.device_from_torch(device)


def _warp_stream(device, cache: dict):
    """The Warp stream of torch's current CUDA stream on ``device`` (None on CPU), cached in ``cache`` by its handle:
    Warp launches on it run in torch's order and join a torch CUDA graph being captured."""
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    if device.type != "cuda":
        return None
    ts = torch.cuda.current_stream(device)
    stream = cache.get(ts.cuda_stream)
    if stream is None:
        stream = cache[ts.cuda_stream] = wp.stream_from_torch(ts)
    return stream


@wp.kernel
def sphere_overlap_kernel(
    centres: wp.array2d(dtype=wp.vec3),
    pairs: wp.array(dtype=wp.vec2i),
    reach: wp.array(dtype=float),
    energy: wp.array(dtype=float),
):
    """Per grasp b: Σ_k relu(reach_k − |c_b,i_k − c_b,j_k|), the pairs summed in order by one thread (deterministic)."""
    b = wp.tid()
    total = float(0.0)
    for k in range(pairs.shape[0]):
        pk = pairs[k]
        total += wp.max(reach[k] - wp.length(centres[b, pk[0]] - centres[b, pk[1]]), 0.0)
    energy[b] = total


@wp.kernel
def sphere_overlap_grad_kernel(
    centres: wp.array2d(dtype=wp.vec3),
    pairs: wp.array(dtype=wp.vec2i),
    reach: wp.array(dtype=float),
    grad_energy: wp.array(dtype=float),
    grad_centres: wp.array2d(dtype=wp.vec3),
):
    """The adjoint of :func:`sphere_overlap_kernel` into a zeroed ``grad_centres``: an overlapping pair pushes its two
    centres apart along their unit difference (relu's gradient is 0 at 0, as torch's; coincident centres get none)."""
    b = wp.tid()
    g = grad_energy[b]
    for k in range(pairs.shape[0]):
        pk = pairs[k]
        diff = centres[b, pk[0]] - centres[b, pk[1]]
        d = wp.length(diff)
        if reach[k] - d > 0.0 and d > 0.0:
            u = diff * (g / d)
            grad_centres[b, pk[0]] = grad_centres[b, pk[0]] - u
            grad_centres[b, pk[1]] = grad_centres[b, pk[1]] + u


@functools.cache
def _sphere_overlap_function():
    """The torch.autograd.Function of the Warp sphere-pair overlap (built on first use: torch is imported lazily)."""
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    class SphereOverlapFunction(torch.autograd.Function):
        """E [B] of centres [B, S, 3]; backward by :func:`sphere_overlap_grad_kernel`."""

        @staticmethod
        def forward(ctx, centres, hand):
            ctx.save_for_backward(centres)
            ctx.hand = hand
            return hand._sphere_overlap(centres)

        @staticmethod
        def backward(ctx, grad_e):
            (centres,) = ctx.saved_tensors
            return ctx.hand._sphere_overlap_grad(centres, grad_e), None

    return SphereOverlapFunction


def _box_sdf_t(points, center, rot, half):
    """Signed distance [B, N, M] of points [B, N, 3] to boxes (centres [B, M, 3], rotations [B, M, 3, 3], half extents [M, 3]) (torch)."""
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    local = torch.einsum("bmji,bnmj->bnmi", rot, points[:, :, None, :] - center[:, None])
    q = local.abs() - half
    return q.clamp_min(0.0).norm(dim=-1) + q.amax(-1).clamp_max(0.0)


def _box_sdf_pairs_t(points, center, rot, half):
    """Signed distance [B, N] of points [B, N, 3] to paired boxes (centres [B, N, 3], rotations [B, N, 3, 3], half extents [N, 3])."""
    local = ((points - center)[..., None, :] @ rot)[..., 0, :]
    q = local.abs() - half
    return q.clamp_min(0.0).norm(dim=-1) + q.amax(-1).clamp_max(0.0)


# ---------------------------------------------------------------------------------------------------------
# object signed distance from convex pieces
# ---------------------------------------------------------------------------------------------------------
class ConvexSDF:
    """Batched signed distance to a union of convex polytopes (the object's collider pieces).

    For one piece the signed distance is approximated by the max over its face planes ``n·x − d`` (exact
    inside, and outside wherever the nearest feature is a face; a lower bound near edges and corners); the
    union takes the min over pieces.

    Two implementations with one result: a Warp kernel (float32; one thread per point keeps the running max and
    min in registers) and torch (any dtype; one GEMM writes all [N, P·F] plane distances, then reductions read
    them back). The GEMM route moves 4 · P · F bytes per point (800 for the bottle's 4 × 50 planes) through
    memory several times per step and took about 70% of the synthesis energy's forward and backward time on
    CPU. ``backend="auto"`` takes Warp for float32 and torch otherwise.

    Args:
        pieces: convex meshes (``trimesh.Trimesh``) in the object frame [m].
        device: torch device string.
        dtype: torch float dtype.
        backend: ``"auto"``, ``"warp"`` (float32 only) or ``"torch"``.
    """

    def __init__(self, pieces, device: str = "cpu", dtype=None, backend: str = "auto"):
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        planes = [_face_planes(p) for p in pieces]
        fmax = max(len(n) for n, _ in planes)
        normals = np.zeros((len(planes), fmax, 3))
        offsets = np.zeros((len(planes), fmax))
        for k, (n, d) in enumerate(planes):
            normals[k, : len(n)], offsets[k, : len(n)] = n, d
            normals[k, len(n):], offsets[k, len(n):] = n[0], d[0]  # pad with a duplicate plane
        self.device = torch.device(device)
        self.dtype = dtype or torch.float32
        self.normals = torch.as_tensor(normals, dtype=self.dtype, device=self.device)  # [P, F, 3]
        self.offsets = torch.as_tensor(offsets, dtype=self.dtype, device=self.device)  # [P, F]
        self.num_pieces, self.num_faces = normals.shape[:2]
        # the planes as one GEMM's operands: s = flat @ normals_t + neg_offsets, [N, P·F]
        self.normals_t = self.normals.reshape(-1, 3).T.contiguous()  # [3, P·F]
        self.neg_offsets = -self.offsets.reshape(-1)  # [P·F]
        if backend not in ("auto", "warp", "torch"):
            raise ValueError(f"ConvexSDF: backend must be 'auto', 'warp' or 'torch', got {backend!r}")
        if backend == "warp" and self.dtype != torch.float32:
            raise ValueError(f"ConvexSDF: the Warp backend is float32 only, got {self.dtype}")
        self.backend = "warp" if backend == "warp" or (backend == "auto" and self.dtype == torch.float32) else "torch"
        self._planes_wp = None
        if self.backend == "warp":
            wp.init()  # no-op once Warp is up
            # (n, -d) per plane: n·x − d = dot(plane.xyz, x) + plane.w; the torch tensor owns the memory
            self._planes_t = torch.cat([self.normals, -self.offsets[..., None]], dim=-1).contiguous()  # [P, F, 4]
            self._planes_wp = wp.from_torch(self._planes_t, dtype=wp.vec4, requires_grad=False)
            self._wp_device = _warp_device(self.device)
            self._streams: dict = {}

    def __call__(self, x, with_normal: bool = False):
        """Signed distance [...] [m] (negative inside) of points x [..., 3]; optionally the outward normal [..., 3].

        Differentiable in x: the gradient of the distance is the selected face's normal, applied directly
        (:func:`_convex_sdf_function`) instead of autograd's route back through the [N, P, F] plane distances
        (which allocates and zero-fills two tensors of that size and multiplies one of them by the normals).
        The result is the same bit for bit: that route adds exact zeros to the one selected normal.
        """
        flat = x.reshape(-1, 3)
        if self.backend == "warp":
            dist, n = _convex_sdf_function().apply(flat, self.normals, self.normals_t, self.neg_offsets, self)
        else:
            dist, n = _convex_sdf_function().apply(flat, self.normals, self.normals_t, self.neg_offsets)
        dist = dist.reshape(x.shape[:-1])
        if not with_normal:
            return dist
        return dist, n.reshape(x.shape)


    def _launch(self, flat):
        """(distance [N], normal [N, 3]) of float32 points [N, 3] by :func:`convex_sdf_kernel`, on torch's current stream
        (so that the launch joins a torch CUDA graph being captured)."""
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        flat = flat.detach().to(self.dtype).contiguous()
        count = flat.shape[0]
        dist = torch.empty(count, dtype=self.dtype, device=self.device)
        normal = torch.empty((count, 3), dtype=self.dtype, device=self.device)
        if count == 0:
            return dist, normal
        wp.launch(convex_sdf_kernel, dim=count, device=self._wp_device, stream=_warp_stream(self.device, self._streams),
                  inputs=[wp.from_torch(flat, dtype=wp.vec3, requires_grad=False), self._planes_wp],
                  outputs=[wp.from_torch(dist, requires_grad=False), wp.from_torch(normal, dtype=wp.vec3, requires_grad=False)])
        return dist, normal


@wp.kernel
def convex_sdf_kernel(
    points: wp.array(dtype=wp.vec3),
    planes: wp.array2d(dtype=wp.vec4),
    dist: wp.array(dtype=float),
    normal: wp.array(dtype=wp.vec3),
):
    """Per point: max over a piece's planes (n, −d) of n·x − d, min over the pieces, and the selected plane's n.

    Ties pick the first plane and the first piece, as torch's ``argmax`` / ``min(dim)`` do; a non-finite point gives
    NaN and a zero normal (torch propagates the NaN the same way).
    """
    i = wp.tid()
    x = points[i]
    best = float(wp.inf)
    best_n = wp.vec3(0.0, 0.0, 0.0)
    for p in range(planes.shape[0]):
        top = float(-wp.inf)
        top_n = wp.vec3(0.0, 0.0, 0.0)
        for f in range(planes.shape[1]):
            pl = planes[p, f]
            n = wp.vec3(pl[0], pl[1], pl[2])
            s = wp.dot(n, x) + pl[3]
            if s > top:
                top = s
                top_n = n
        if top < best:
            best = top
            best_n = top_n
    if not wp.isfinite(x):
        best = float(wp.nan)
        best_n = wp.vec3(0.0, 0.0, 0.0)
    dist[i] = best
    normal[i] = best_n


@functools.cache
def _convex_sdf_function():
    """The torch.autograd.Function of :meth:`ConvexSDF.__call__` (built on first use: torch is imported lazily)."""
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    class ConvexSDFFunction(torch.autograd.Function):
        """(distance [N], outward normal [N, 3]) of points [N, 3]; backward: d dist / d x = the normal."""

        @staticmethod
        def forward(ctx, flat, normals, normals_t, neg_offsets, warp_sdf=None):
            if warp_sdf is not None:
                dist, n = warp_sdf._launch(flat)
            else:
                # n·x − d in one GEMM (the same values as einsum then subtract, a third faster)
                s = torch.addmm(neg_offsets, flat, normals_t).view(-1, normals.shape[0], normals.shape[1])  # [N, P, F]
                dist, piece = s.amax(dim=-1).min(dim=-1)  # [N]
                face = s[torch.arange(s.shape[0], device=s.device), piece].argmax(dim=-1)  # [N]
                n = normals[piece, face]  # [N, 3]
            ctx.save_for_backward(n)
            ctx.mark_non_differentiable(n)
            return dist, n

        @staticmethod
        def backward(ctx, grad_dist, grad_normal):
            (n,) = ctx.saved_tensors
            return grad_dist[:, None] * n, None, None, None, None

    return ConvexSDFFunction


def _face_planes(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Unique outward face planes (normals [F, 3], offsets [F]) of a convex mesh's hull."""
    hull = mesh.convex_hull
    n = np.asarray(hull.face_normals, dtype=np.float64)
    d = np.einsum("fk,fk->f", n, np.asarray(hull.triangles_center, dtype=np.float64))
    key = np.round(np.concatenate([n, d[:, None] * 10.0], axis=1), 4)
    _, keep = np.unique(key, axis=0, return_index=True)
    keep = np.sort(keep)
    return n[keep], d[keep]


# ---------------------------------------------------------------------------------------------------------
# object geometry
# ---------------------------------------------------------------------------------------------------------
def object_geometry(obj: str):
    """(visual mesh, convex collider meshes) of an object in its frame (origin at the COM).

    Reads the installed asset (:func:`hot_warp.assets.library.load_object_geometry`); an object that is not
    installed but is one of the procedural library's (:func:`hot_warp.assets.objects.build_object`) is built
    in memory with a warning.
    """
    try:
        return load_object_geometry(obj)
    except AssetError as err:
        if obj not in OBJECT_NAMES:
            raise
        warnings.warn(f"{err}; building '{obj}' in memory", stacklevel=2)
        asset = build_object(obj)
        return asset.visual, tuple(asset.colliders)


# ---------------------------------------------------------------------------------------------------------
# rotations (torch)
# ---------------------------------------------------------------------------------------------------------
def rot6d_to_matrix(x):
    """Rotation matrices [B, 3, 3] from 6D vectors [B, 6] (the first two columns, Gram–Schmidt)."""
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    a1, a2 = x[:, :3], x[:, 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    a2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2 / a2.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


# ---------------------------------------------------------------------------------------------------------
# energy
# ---------------------------------------------------------------------------------------------------------
class GraspEnergy:
    """The synthesis energy of a batch of hand poses (see the module docstring for the terms).

    Args:
        hand: the torch hand.
        sdf: the object's signed distance.
        cfg: weights.
    """

    def __init__(self, hand: TorchHand, sdf: ConvexSDF, cfg: SynthesisConfig):
        self.hand, self.sdf, self.cfg = hand, sdf, cfg

    def unpack(self, x):
        """(wrist_pos [B, 3], wrist_rot [B, 3, 3], finger_q [B, D]) from parameters [B, 9 + D]."""
        h = self.hand
        return x[:, :3], rot6d_to_matrix(x[:, 3:9]), h.lower + (h.upper - h.lower) * x[:, 9:]

    def contact_points(self, body_pos, body_rot, contacts):
        """World contact points [B, C, 3] of the chosen candidate indices [B, C]."""
        h = self.hand
        return h.points_on_bodies(body_pos, body_rot, h.cand_body[contacts], h.cand_local[contacts])

    def __call__(self, x, contacts):
        """Total energy [B] and the terms (dict of [B] tensors) of parameters x [B, 9 + D] and contacts [B, C]."""
        import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

        h, cfg = self.hand, self.cfg
        wp_, wr, q = self.unpack(x)
        bp, br = h.forward_kinematics(wp_, wr, q)
        cp = self.contact_points(bp, br, contacts)
        d, n_out = self.sdf(cp, with_normal=True)
        e_dis = d.abs().sum(-1)
        e_fc = force_closure_residual(cp, -n_out.detach())
        sc = h.points_on_bodies(bp, br, h.sphere_body, h.sphere_local)  # [B, S, 3]
        e_pen = torch.relu(h.sphere_radius - self.sdf(sc)).sum(-1)
        e_spen = h.self_penetration(bp, br, sc)
        e_joint = (torch.relu(q - h.upper) + torch.relu(h.lower - q)).sum(-1)
        energy = e_fc + cfg.w_dis * e_dis + cfg.w_pen * e_pen + cfg.w_spen * e_spen + cfg.w_joint * e_joint
        terms = {"fc": e_fc, "dis": e_dis, "pen": e_pen, "spen": e_spen, "joint": e_joint}
        if cfg.w_ground > 0:
            up = torch.as_tensor(cfg.ground_normal, dtype=sc.dtype, device=sc.device)
            e_ground = torch.relu(cfg.ground_z + h.sphere_radius - sc @ up).sum(-1)
            energy = energy + cfg.w_ground * e_ground
            terms["ground"] = e_ground
        if cfg.w_eps > 0:
            e_eps = torch.relu(cfg.eps_target - ferrari_canny_estimate(cp, -n_out.detach(), cfg.eps_mu, iterations=cfg.eps_iterations))
            energy = energy + cfg.w_eps * e_eps
            terms["eps"] = e_eps
        return energy, terms


def force_closure_residual(points, normals):
    """DexGraspNet's relaxed force-closure residual ``||G c||²`` [B] (torch).

    Args:
        points: contact points [B, C, 3] [m], object frame (torque about the origin = the COM).
        normals: inward unit normals [B, C, 3].

    Returns:
        [B] squared norm of the net wrench of unit normal forces (force² + torque²).
    """
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    force = normals.sum(1)
    torque = torch.cross(points, normals, dim=-1).sum(1)
    return (force * force).sum(-1) + (torque * torque).sum(-1)


def cone_wrenches(points, normals, mu: float = 0.8, edges: int = 8):
    """Primitive wrenches [B, C * edges, 6] of linearised friction cones for unit normal force (torch).

    The same wrenches as :func:`hot_warp.hop.force_closure.friction_cone_wrenches` (torques about the origin divided by
    the grasp's largest contact distance from it, which is detached), batched.

    Args:
        points: contact points [B, C, 3] [m], object frame.
        normals: inward unit normals [B, C, 3].
        mu: friction coefficient.
        edges: pyramid edges per cone.
    """
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    use_x = (normals[..., :1].abs() < 0.9).to(normals.dtype)
    helper = torch.cat([use_x, 1.0 - use_x, torch.zeros_like(use_x)], dim=-1)
    t1 = torch.cross(normals, helper, dim=-1)
    t1 = t1 / t1.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    t2 = torch.cross(normals, t1, dim=-1)
    ang = torch.arange(edges, device=points.device, dtype=points.dtype) * (2.0 * math.pi / edges)
    f = normals[:, :, None] + mu * (torch.cos(ang)[:, None] * t1[:, :, None] + torch.sin(ang)[:, None] * t2[:, :, None])
    length = points.norm(dim=-1).amax(-1).clamp_min(1e-6).detach()  # [B]
    tau = torch.cross(points[:, :, None].expand_as(f), f, dim=-1) / length[:, None, None, None]
    return torch.cat([f, tau], dim=-1).flatten(1, 2)


def ferrari_canny_estimate(points, normals, mu: float = 0.8, edges: int = 8, iterations: int = 30, step: float = 0.2):
    """Differentiable estimate [B] of the Ferrari–Canny ε of :func:`hot_warp.hop.force_closure.ferrari_canny` (torch).

    ε = min over unit wrench directions u of the support h(u) = max_j u · w_j of the primitive wrenches
    (:func:`cone_wrenches`) when the origin is inside their hull; where it is outside the minimum is negative. The
    minimising direction is searched without gradients by a subgradient descent on the unit sphere from the 12 ±axes
    (u ← normalise(u − s_t w*(u)), w* the supporting wrench, s_t decaying linearly from ``step`` to 0, keeping each
    start's best direction), then h is evaluated with gradients at the directions found (envelope theorem: the
    gradient of ε with respect to the wrenches is that of h at the minimiser). On the 200 first grasps of
    hop/data/grasps_mano_bottle_verified5 the estimate (float32) correlates 0.97 with the exact ε (mean error 0.016
    where ε > 0); the 12 starts × 30 steps take ~56 ms for 200 grasps on one (shared) CPU core.

    Args:
        points: contact points [B, C, 3] [m], object frame (torque reference = the origin = the COM).
        normals: inward unit normals [B, C, 3].
        mu: friction coefficient.
        edges: pyramid edges per cone.
        iterations: subgradient steps of the direction search.
        step: initial step of the direction search.

    Returns:
        [B] the estimate (an upper bound of ε where ε > 0, ≤ 0 where the origin is outside the hull).
    """
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    w = cone_wrenches(points, normals, mu, edges)  # [B, J, 6]
    with torch.no_grad():
        wd = w.detach()
        eye = torch.eye(6, dtype=w.dtype, device=w.device)
        u = torch.cat([eye, -eye])[None].repeat(w.shape[0], 1, 1)  # [B, 12, 6]
        best_u, best_h = u, torch.full(u.shape[:2], math.inf, dtype=w.dtype, device=w.device)
        for it in range(iterations + 1):
            h, j = torch.einsum("bjd,bkd->bkj", wd, u).max(-1)
            better = h < best_h
            best_h, best_u = torch.where(better, h, best_h), torch.where(better[..., None], u, best_u)
            if it == iterations:
                break
            u = u - step * (1.0 - it / iterations) * torch.gather(wd, 1, j[..., None].expand(-1, -1, 6))
            u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.einsum("bjd,bkd->bkj", w, best_u).amax(-1).amin(-1)


# ---------------------------------------------------------------------------------------------------------
# initialisation and optimisation
# ---------------------------------------------------------------------------------------------------------
def _palm_reference(spec: HandSpec) -> np.ndarray:
    """Palm centre in the root frame [m]: the centre of the root's palmar box face, or a point below the root."""
    root = spec.bodies[0]
    if root.boxes:
        bx = root.boxes[0]
        rb = quat_to_matrix(np.asarray(bx.quat, dtype=np.float64))
        h = np.asarray(bx.half_extents)
        down = rb.T @ np.array([0.0, 0.0, -1.0])  # -z in box coordinates
        a = int(np.argmax(np.abs(down)))
        loc = np.zeros(3)
        loc[a] = math.copysign(h[a], down[a])
        return np.asarray(bx.center) + rb @ loc
    return np.array([0.05, 0.0, -0.015])


def initial_poses(spec: HandSpec, hull, count: int, rng: np.random.Generator, cfg: SynthesisConfig) -> np.ndarray:
    """DexGraspNet-style initial parameters [count, 9 + D] (translation, 6D rotation, normalised joints).

    Args:
        spec: the hand.
        hull: the object's convex hull (trimesh) [m].
        count: number of poses.
        rng: numpy random generator.
        cfg: initialisation settings.
    """
    pts, faces = trimesh.sample.sample_surface(hull, count, seed=rng)
    n_out = np.asarray(hull.face_normals)[faces]
    dist = rng.uniform(*cfg.init_distance, size=count)
    palm_target = pts + dist[:, None] * n_out
    # palm normal (-z of the wrist) points along -n_out, tilted by up to init_jitter, random roll
    z = n_out.copy()
    tilt = rng.uniform(0.0, cfg.init_jitter, size=count)
    perp = np.cross(z, rng.normal(size=(count, 3)))
    perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
    z = np.cos(tilt)[:, None] * z + np.sin(tilt)[:, None] * perp
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    helper = rng.normal(size=(count, 3))
    x = helper - np.einsum("ij,ij->i", helper, z)[:, None] * z
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    rot = np.stack([x, y, z], axis=-1)
    palm = _palm_reference(spec)
    trans = palm_target - np.einsum("bij,j->bi", rot, palm)
    dofs = spec.finger_dofs
    lo = np.array([d.lower for d in dofs])
    hi = np.array([d.upper for d in dofs])
    q0 = np.clip(np.zeros(len(dofs)), lo, hi)
    flex = flexion_mask(spec)
    q0[flex] = lo[flex] + cfg.relaxed_flex * (hi[flex] - lo[flex])
    u = (q0 - lo) / (hi - lo) + cfg.init_joint_noise * rng.normal(size=(count, len(dofs)))
    u = np.clip(u, 0.0, 1.0)
    return np.concatenate([trans, rot[:, :, 0], rot[:, :, 1], u], axis=1)


def initial_contacts(pool: np.ndarray, pool_size: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """[count, C] random distinct contact candidates, slot k drawn from ``pool[k, :pool_size[k]]``."""
    out = np.zeros((count, len(pool_size)), dtype=np.int64)
    for g in range(count):
        while True:
            row = np.array([pool[k, rng.integers(pool_size[k])] for k in range(len(pool_size))])
            if len(set(row.tolist())) == len(row):
                break
        out[g] = row
    return out


def optimize(energy: GraspEnergy, x0, contacts0, steps: int, generator, cfg: SynthesisConfig, progress: bool = False, cuda_graph: bool | None = None, info: dict | None = None):
    """Annealed Metropolis-adjusted gradient descent over poses and contacts.

    On CUDA the step (proposal, energy and gradient, Metropolis test) is captured once as a CUDA graph and
    replayed (``cuda_graph``, default on for CUDA tensors): a step is a few hundred small kernels, so eager
    stepping is launch-bound. The first steps run eagerly (they warm up the allocator and autograd, as capture
    requires) and count as steps. If the capture fails the run warns and goes on eagerly from where it is. The
    graph draws from the same generator; its draws need not match eager ones, so on CUDA a seed reproduces
    runs of one mode.

    Args:
        energy: the energy.
        x0: initial parameters [B, 9 + D] (torch).
        contacts0: initial contact indices [B, C] (torch long).
        steps: number of steps.
        generator: torch random generator on the energy's device.
        cfg: the schedule.
        progress: show a progress bar with the energy on a terminal (:mod:`hot_warp.progress`).
        cuda_graph: capture the step as a CUDA graph (None: when the tensors are on CUDA).
        info: if given, ``info["cuda_graph"]`` is set to whether the steps after the warm-up replayed a graph.

    Returns:
        (x [B, 9 + D], contacts [B, C], energy [B], acceptance rate).
    """
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    hand = energy.hand
    dev, dt = x0.device, x0.dtype
    scale = torch.ones(x0.shape[1], dtype=dt, device=dev)
    scale[9:] = 1.0 / (hand.upper - hand.lower)  # joint steps in radians
    pool, pool_size = hand.contact_pools(contacts0.shape[1], cfg.spread_contacts)
    x = x0.clone().requires_grad_(True)
    e, _ = energy(x, contacts0)
    (grad,) = torch.autograd.grad(e.sum(), x)
    # the chain's state, updated in place so that a captured graph always reads and writes the same memory
    st = {"x": x.detach().clone(), "grad": grad.clone(), "v": grad * grad, "contacts": contacts0.clone(), "e": e.detach().clone(),
          "accepted": torch.zeros((), dtype=torch.long, device=dev)}
    # the schedule's values of the current step, as device scalars the graph reads
    sched = {name: torch.zeros((), dtype=dt, device=dev) for name in ("s", "temp", "sigma")}

    def step():
        x, grad, contacts, e = st["x"], st["grad"], st["contacts"], st["e"]
        v = st["v"].mul_(cfg.rms_decay).add_((1.0 - cfg.rms_decay) * grad * grad)
        noise = torch.randn(x.shape, generator=generator, device=dev, dtype=dt)
        x_new = x - scale * (sched["s"] * grad / (v.sqrt() + 1e-6) + sched["sigma"] * noise)
        switch = torch.rand(contacts.shape, generator=generator, device=dev) < cfg.switch_prob
        pick = (torch.rand(contacts.shape, generator=generator, device=dev) * pool_size).long()
        rand_idx = pool.gather(1, pick.T).T
        c_new = torch.where(switch, rand_idx, contacts)
        srt = c_new.sort(dim=1).values
        dup = (srt[:, 1:] == srt[:, :-1]).any(dim=1, keepdim=True)
        c_new = torch.where(dup, contacts, c_new)  # no contact candidate is chosen twice
        x_new.requires_grad_(True)
        e_new, _ = energy(x_new, c_new)
        (g_new,) = torch.autograd.grad(e_new.sum(), x_new)
        e_new = e_new.detach()
        u = torch.rand(e.shape, generator=generator, device=dev, dtype=dt)
        accept = u < torch.exp(((e - e_new) / sched["temp"]).clamp(max=0.0))
        a = accept[:, None]
        x.copy_(torch.where(a, x_new.detach(), x))
        grad.copy_(torch.where(a, g_new, grad))
        contacts.copy_(torch.where(a, c_new, contacts))
        e.copy_(torch.where(accept, e_new, e))
        st["accepted"].add_(accept.sum())

    graph = None
    use_graph = (dev.type == "cuda") if cuda_graph is None else bool(cuda_graph and dev.type == "cuda")
    warmup = 3  # eager steps before the capture
    # one side stream for the warm-up and the capture: the Warp kernels' stream wrapper for it (_warp_stream) is then
    # made during the eager warm-up, not inside the capture
    side = torch.cuda.Stream(device=dev) if use_graph else None
    p_step = max(1, steps // max(cfg.stepsize_events, 1))
    p_temp = max(1, steps // max(cfg.cooling_events, 1))
    bar = progress_bar(total=steps, desc="grasp synthesis", unit="step", disable=not progress)
    for k in range(steps):
        s = cfg.step_size * cfg.stepsize_decay ** (k // p_step)
        temp = cfg.init_temperature * cfg.cooling ** (k // p_temp)
        sched["s"].fill_(s)
        sched["temp"].fill_(temp)
        sched["sigma"].fill_(cfg.langevin_noise * s * math.sqrt(temp / cfg.init_temperature))
        if graph is not None:
            graph.replay()
        elif use_graph and k >= warmup:
            graph = _capture(step, generator, side)
            if graph is None:
                use_graph = False
                step()
            else:
                graph.replay()
        elif use_graph:
            side.wait_stream(torch.cuda.current_stream(dev))  # capture's warm-up runs on the side stream
            with torch.cuda.stream(side):
                step()
            torch.cuda.current_stream(dev).wait_stream(side)
        else:
            step()
        if not bar.disable and (k % max(1, steps // 50) == 0 or k == steps - 1):  # the energy is a host sync
            bar.set_postfix_str(f"T={temp:.3g} E mean={float(st['e'].mean()):.4f} min={float(st['e'].min()):.4f}"
                                f"{' (CUDA graph)' if graph is not None else ''}", refresh=False)
        bar.update(1)
    bar.close()
    rate = float(st["accepted"]) / (steps * x0.shape[0]) if steps else float("nan")
    if info is not None:
        info["cuda_graph"] = graph is not None
    return st["x"], st["contacts"], st["e"], rate


def _capture(step, generator, stream=None):
    """``step`` captured on ``stream`` (None: torch's own side stream) as a torch.cuda.CUDAGraph (drawing from
    ``generator``), or None with a warning if it fails."""
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    try:
        graph = torch.cuda.CUDAGraph()
        if generator is not None and generator is not torch.cuda.default_generators[generator.device.index or 0]:
            graph.register_generator_state(generator)
        with torch.cuda.graph(graph, stream=stream):
            step()
        return graph
    except (RuntimeError, AttributeError) as err:
        warnings.warn(f"grasp synthesis: CUDA graph capture failed ({err}); stepping eagerly", stacklevel=3)
        return None


# ---------------------------------------------------------------------------------------------------------
# final evaluation
# ---------------------------------------------------------------------------------------------------------
def _capsule_sdf_t(points, p0, p1, radius):
    """Signed distance [B, N, M] of points [N, 3] to capsules with world end points [B, M, 3] (torch)."""
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    ab = p1 - p0  # [B, M, 3]
    ap = points[None, :, None, :] - p0[:, None]  # [B, N, M, 3]
    t = (torch.einsum("bnmk,bmk->bnm", ap, ab) / torch.einsum("bmk,bmk->bm", ab, ab).clamp_min(1e-12)[:, None]).clamp(0.0, 1.0)
    closest = p0[:, None] + t[..., None] * ab[:, None]
    return (points[None, :, None, :] - closest).norm(dim=-1) - radius[None, None]


def _hand_surface_samples(hand: TorchHand, per_capsule: int = 96, per_box: int = 384, seed: int = 0):
    """Points on the hand collider surfaces: (body index [N], local offset [N, 3]) (numpy)."""
    rng = np.random.default_rng(seed)
    bodies, pts = [], []
    for i, b in enumerate(hand.spec.bodies):
        for cap in b.capsules:
            p0, p1 = np.asarray(cap.p0), np.asarray(cap.p1)
            d = rng.normal(size=(per_capsule, 3))
            d /= np.linalg.norm(d, axis=-1, keepdims=True)
            s = rng.uniform(0, 1, size=(per_capsule, 1))
            pts.append(p0 + s * (p1 - p0) + cap.radius * d)
            bodies += [i] * per_capsule
        for bx in b.boxes:
            h = np.asarray(bx.half_extents)
            u = rng.uniform(-1, 1, size=(per_box, 3)) * h
            ax = rng.integers(0, 3, size=per_box)
            sign = rng.choice([-1.0, 1.0], size=per_box)
            u[np.arange(per_box), ax] = sign * h[ax]
            pts.append(np.asarray(bx.center) + u @ quat_to_matrix(np.asarray(bx.quat)).T)
            bodies += [i] * per_box
    return np.asarray(bodies), np.concatenate(pts)


def evaluate_grasps(hand: TorchHand, sdf: ConvexSDF, visual, x, contacts, chunk: int = 64, seed: int = 0, object_samples: int = 4096) -> dict[str, np.ndarray]:
    """Final quality terms and outputs of optimised parameters.

    Args:
        hand: the torch hand.
        sdf: object signed distance.
        visual: object visual mesh (trimesh) for dense surface samples.
        x: parameters [G, 9 + D] (torch), joints clamped to the limits here.
        contacts: contact indices [G, C] (torch).
        chunk: grasps per evaluation chunk (bounds memory).
        seed: sampling seed.
        object_samples: object surface samples for the penetration measurement.

    Returns:
        Dict with ``wrist_pos [G, 3]``, ``wrist_rot [G, 3, 3]``, ``finger_q [G, D]``, ``contact_points``
        (projected onto the surface), ``contact_normals`` (inward) ``[G, C, 3]``, ``fc_residual``,
        ``contact_distance``, ``max_penetration`` ``[G]`` (numpy float64).
    """
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    obj_pts = np.asarray(trimesh.sample.sample_surface(visual, object_samples, seed=seed)[0], dtype=np.float64)
    sb, sl = _hand_surface_samples(hand, seed=seed)
    sb_t = torch.as_tensor(sb, device=hand.device)
    obj_pts_t = torch.as_tensor(obj_pts, dtype=torch.float64, device=hand.device)
    sl_t = torch.as_tensor(sl, dtype=hand.dtype, device=hand.device)
    out: dict[str, list] = {k: [] for k in ("wrist_pos", "wrist_rot", "finger_q", "contact_points", "contact_normals", "fc_residual", "contact_distance", "max_penetration")}
    with torch.no_grad():
        x = x.clone()
        x[:, 9:] = x[:, 9:].clamp(0.0, 1.0)
        energy = GraspEnergy(hand, sdf, SynthesisConfig())
        for lo in range(0, x.shape[0], chunk):
            xb, cb = x[lo : lo + chunk], contacts[lo : lo + chunk]
            wpos, wrot, q = energy.unpack(xb)
            bp, br = hand.forward_kinematics(wpos, wrot, q)
            cp = energy.contact_points(bp, br, cb)
            d, n_out = sdf(cp, with_normal=True)
            fc = force_closure_residual(cp, -n_out)
            # (b) hand surface samples inside the object
            hs = hand.points_on_bodies(bp, br, sb_t, sl_t)
            pen_b = torch.relu(-sdf(hs)).amax(-1)
            # (a) object surface samples inside the hand colliders (float64 on the hand's device)
            bpd, brd = bp.double(), br.double()
            cb_i = hand.capsule_body
            p0 = bpd[:, cb_i] + torch.einsum("bmij,mj->bmi", brd[:, cb_i], hand.capsule_p0.double())
            p1 = bpd[:, cb_i] + torch.einsum("bmij,mj->bmi", brd[:, cb_i], hand.capsule_p1.double())
            depth = -_capsule_sdf_t(obj_pts_t, p0, p1, hand.capsule_radius.double()).amin(dim=(1, 2))
            if hand.box_body.numel():
                bb = hand.box_body
                bc = bpd[:, bb] + torch.einsum("bmij,mj->bmi", brd[:, bb], hand.box_center.double())
                brot = brd[:, bb] @ hand.box_rot.double()
                depth = torch.maximum(depth, -_box_sdf_t(obj_pts_t[None].expand(bc.shape[0], -1, -1), bc, brot, hand.box_half.double()).amin(dim=(1, 2)))
            depth = depth.cpu().numpy()
            pen = np.maximum(np.maximum(depth, 0.0), pen_b.cpu().double().numpy())
            out["wrist_pos"].append(wpos.cpu().double().numpy())
            out["wrist_rot"].append(wrot.cpu().double().numpy())
            out["finger_q"].append(q.cpu().double().numpy())
            out["contact_points"].append((cp - d[..., None] * n_out).cpu().double().numpy())
            out["contact_normals"].append((-n_out).cpu().double().numpy())
            out["fc_residual"].append(fc.cpu().double().numpy())
            out["contact_distance"].append(d.abs().mean(-1).cpu().double().numpy())
            out["max_penetration"].append(pen)
    return {k: np.concatenate(v) for k, v in out.items()}


# ---------------------------------------------------------------------------------------------------------
# public entry point
# ---------------------------------------------------------------------------------------------------------
def synthesize_grasps(
    hand: str | HandSpec,
    obj: str,
    count: int,
    seed: int = 0,
    device: str = "cpu",
    steps: int = 3000,
    batch: int | None = None,
    progress: bool = False,
    config: SynthesisConfig | None = None,
    cuda_graph: bool | None = None,
) -> GraspSet:
    """Synthesise grasp candidates of a hand on an object by annealed force-closure optimisation.

    Args:
        hand: hand asset name (e.g. ``"mano"``) or a :class:`HandSpec`.
        obj: object asset name (e.g. ``"bottle"``).
        count: number of grasps G.
        seed: random seed (results are deterministic for a seed on CPU).
        device: torch device (``"cpu"``, ``"cuda"``, ``"cuda:0"``).
        steps: optimisation steps (the schedule is compressed to fit).
        batch: grasps optimised together (default: all of them).
        progress: show the optimisation's progress bar on a terminal (:mod:`hot_warp.progress`).
        config: energy weights and schedule (default :class:`SynthesisConfig`).
        cuda_graph: replay the optimisation step as a CUDA graph (None: on CUDA devices; see :func:`optimize`).

    Returns:
        A :class:`GraspSet` in the object frame with quality terms filled and ``held`` all False.
    """
    import torch  # noqa: PLC0415  (torch: the Warp layer stays light, rule 5)

    cfg = config or SynthesisConfig()
    spec = load_hand_spec(hand) if isinstance(hand, str) else hand
    visual, pieces = object_geometry(obj)
    if cfg.energy_backend not in ("auto", "warp", "torch"):
        raise ValueError(f"SynthesisConfig.energy_backend must be 'auto', 'warp' or 'torch', got {cfg.energy_backend!r}")
    th = TorchHand(spec, device)
    if cfg.energy_backend == "torch":
        th.spen_backend = "torch"
    sdf = ConvexSDF(pieces, device, backend=cfg.energy_backend)
    energy = GraspEnergy(th, sdf, cfg)
    rng = np.random.default_rng(seed)
    hull = visual.convex_hull
    x0_all = initial_poses(spec, hull, count, rng, cfg)
    pool, pool_size = (a.cpu().numpy() for a in th.contact_pools(cfg.num_contacts, cfg.spread_contacts))
    c0_all = initial_contacts(pool, pool_size, count, rng)
    batch = batch or count
    xs, cs = [], []
    info: dict = {}
    for b, lo in enumerate(range(0, count, batch)):
        gen = torch.Generator(device=th.device)
        gen.manual_seed(int(seed) * 1_000_003 + b)
        x0 = torch.as_tensor(x0_all[lo : lo + batch], dtype=th.dtype, device=th.device)
        c0 = torch.as_tensor(c0_all[lo : lo + batch], device=th.device)
        x, c, _, _ = optimize(energy, x0, c0, steps, gen, cfg, progress, cuda_graph=cuda_graph, info=info)
        xs.append(x)
        cs.append(c)
    x, c = torch.cat(xs), torch.cat(cs)
    res = evaluate_grasps(th, sdf, visual, x, c, seed=seed, object_samples=cfg.object_samples)
    quat = quat_from_matrix(res["wrist_rot"])
    kp = keypoint_positions(spec, res["wrist_pos"], quat, res["finger_q"])
    name = spec.name if not isinstance(hand, str) else hand
    return GraspSet(
        hand=name,
        object=obj,
        dof_names=th.dof_names,
        wrist_pos=res["wrist_pos"],
        wrist_quat=quat,
        finger_q=res["finger_q"],
        hand_keypoints=kp,
        contact_points=res["contact_points"],
        contact_normals=res["contact_normals"],
        fc_residual=res["fc_residual"],
        max_penetration=res["max_penetration"],
        contact_distance=res["contact_distance"],
        held=np.zeros(count, dtype=bool),
        extra={"seed": int(seed), "steps": int(steps), "device": str(device), "cuda_graph": bool(info.get("cuda_graph", False)), "energy_backend": sdf.backend, "generator": "hot_warp.hop.grasp_synthesis", "thresholds": quality_thresholds(), "config": dataclasses.asdict(cfg)},
    )
