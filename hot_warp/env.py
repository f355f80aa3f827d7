"""HOT's tracking environment: N replicated hand + object worlds in Newton, the MDP as Warp kernels.

One policy step (60 Hz) is a short list of named stages, all on the device and, on CUDA, one CUDA graph::

    apply_actions ► draw_pushes ► 2 × (apply_pushes, SolverMuJoCo.step) (120 Hz) ► advance_frame ► fingertip_contacts
    ► compute_reward ► advance_and_terminate ► reset_worlds(done) ► compute_observations

Torch sees the observation, reward, done and action buffers zero-copy (``wp.to_torch``), so PPO reads and
writes them without a copy or a host sync inside the step.
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco_warp
import newton
import numpy as np
import warp as wp
from newton.solvers import SolverMuJoCo

from .assets.library import hand_usd_path, load_hand_spec, object_meta, object_usd_path, set_wrist_armature
from .config import EnvConfig, skill_terms
from .kernels.action import apply_actions, open_loop_actions, wrist_mode
from .kernels.push import apply_pushes, draw_pushes
from .kernels.contacts import OVERFLOW_BITS, count_overflow, fingertip_contacts
from .kernels.observations import compute_observations, obs_layout
from .kernels.reset import SOLVER_ROWS, advance_and_terminate, advance_frame, clear_solver_rows, reset_worlds
from .kernels.reward import (CONTACT_FORMS, ERROR_FORMS, METRIC_NAMES, NUM_TERMS, TERM_NAMES, compute_reward, object_keypoint_moment_rows,
                             object_keypoint_moments, term_weights)
from .kernels.types import MdpData, MdpModel, Reference


@functools.cache
def overflow_bit_names() -> dict[int, str]:
    """Bit index -> lower-case name of SolverMuJoCo's overflow mask: MuJoCo-Warp's ``OverflowType`` in bits 0-15
    (``nefc`` = njmax, ``iterations``/``ls_iterations`` = the solver stopped at its iteration limit, ...) and
    Newton's ``SolverMuJoCo.OverflowBits`` above (``solver_nconmax``, ``contact_pipeline``)."""
    names = {}
    for flags in (getattr(mujoco_warp, "OverflowType", ()), getattr(SolverMuJoCo, "OverflowBits", ())):
        names.update({int(f.value).bit_length() - 1: f.name.lower() for f in flags})
    return names


def _world_means(values: np.ndarray, world: np.ndarray, n: int) -> np.ndarray:
    """[N] float32 mean of ``values`` per world (``world`` the world index of each value)."""
    return (np.bincount(world, weights=values, minlength=n) / np.maximum(np.bincount(world, minlength=n), 1)).astype(np.float32)


def _match_object_colliders(worlds: list, obj_body: int, objects) -> list:
    """Make the objects' collision shapes line up across worlds, in place: SolverMuJoCo lets worlds differ in their
    mesh colliders (per-world mesh assets, absent ones padded) but needs every other collider type in equal counts on
    a body. Where the objects' box counts differ, each box becomes the convex mesh of its 8 corners (the same
    geometry and mass). Returns ``(object, shape index)`` of the converted boxes.

    Raises:
        ValueError: another primitive type (sphere, capsule, ...) appears in different counts.
    """

    def colliders(b):
        return [i for i, body in enumerate(b.shape_body) if body == obj_body and b.shape_flags[i] & int(newton.ShapeFlags.COLLIDE_SHAPES)]

    meshes = (int(newton.GeoType.MESH), int(newton.GeoType.CONVEX_MESH))
    counts = [{} for _ in worlds]
    for c, b in zip(counts, worlds):
        for i in colliders(b):
            t = int(b.shape_type[i])
            if t not in meshes:
                c[t] = c.get(t, 0) + 1
    kinds = set().union(*counts)
    converted = []
    for t in sorted(kinds):
        if len({c.get(t, 0) for c in counts}) == 1:
            continue
        if t != int(newton.GeoType.BOX):
            raise ValueError(f"objects {tuple(objects)} have different numbers of {newton.GeoType(t).name} colliders "
                             f"{[c.get(t, 0) for c in counts]}: SolverMuJoCo pads only mesh colliders across worlds")
        corners = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)], dtype=np.float32)
        faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], dtype=np.int32)
        for o, b in zip(objects, worlds):
            for i in colliders(b):
                if int(b.shape_type[i]) == t:
                    # the box's half-extents stay its scale, so per-world object scaling scales it as before
                    b.shape_type[i] = newton.GeoType.CONVEX_MESH
                    b.shape_source[i] = newton.Mesh(corners, faces.ravel(), compute_inertia=False)
                    converted.append((o, i))
    return converted


REF_FRAME_ARRAYS = (("wrist_pos", "wrist_pos"), ("wrist_quat", "wrist_quat"), ("finger_q", "finger_q"),
                    ("finger_target", "finger_target"), ("keypoints", "hand_keypoints"), ("obj_pos", "obj_pos"),
                    ("obj_quat", "obj_quat"), ("contact", "contact"))
"""The reference bank's per-frame device arrays and the clip key each holds."""


@dataclasses.dataclass
class ReferenceBank(Reference):
    """Reference clips on the device (clip schema ``hot_warp.clips/1``, frames of all clips concatenated): the
    kernels' :class:`~hot_warp.kernels.types.Reference` plus the host-side clip table."""

    skill_id: np.ndarray
    skills: list
    num_clips: int
    num_frames: int
    host: dict
    clip_meta: list = dataclasses.field(default_factory=list)
    """[C] each clip's metadata (the manifest's ``clips`` entries, e.g. Rotate's ``keyframe_frames``; {} where the
    dataset has none)."""

    @classmethod
    def from_dataset(cls, ds, device) -> ReferenceBank:
        """Upload a clip dataset (an object or dict with the clip-schema arrays and a ``skills`` list; a dict's
        ``clips``, a dataset's ``manifest["clips"]``: the per-clip metadata)."""

        def get(key):
            return np.asarray(ds[key] if isinstance(ds, dict) else getattr(ds, key))

        skills = list(ds["skills"] if isinstance(ds, dict) else ds.manifest["skills"])
        metas = (ds.get("clips") if isinstance(ds, dict) else ds.manifest.get("clips")) or [{}] * len(get("clip_start"))
        host = {k: get(k) for k in ("wrist_pos", "wrist_quat", "finger_q", "hand_keypoints", "obj_pos", "obj_quat", "contact", "clip_start", "clip_len", "skill_id")}
        # a clip dict may lack the targets (they default to the pose, as for a file written before they existed)
        host["finger_target"] = host["finger_q"] if isinstance(ds, dict) and "finger_target" not in ds else get("finger_target")
        f32 = np.float32
        return cls(
            wrist_pos=wp.array(host["wrist_pos"].astype(f32), dtype=wp.vec3, device=device),
            wrist_quat=wp.array(host["wrist_quat"].astype(f32), dtype=wp.quat, device=device),
            finger_q=wp.array(host["finger_q"].astype(f32), dtype=float, device=device),
            finger_target=wp.array(host["finger_target"].astype(f32), dtype=float, device=device),
            keypoints=wp.array(host["hand_keypoints"].astype(f32), dtype=wp.vec3, device=device),
            obj_pos=wp.array(host["obj_pos"].astype(f32), dtype=wp.vec3, device=device),
            obj_quat=wp.array(host["obj_quat"].astype(f32), dtype=wp.quat, device=device),
            contact=wp.array(host["contact"].astype(np.int32), dtype=int, device=device),
            clip_start=wp.array(host["clip_start"].astype(np.int32), dtype=int, device=device),
            clip_len=wp.array(host["clip_len"].astype(np.int32), dtype=int, device=device),
            skill_id=host["skill_id"].astype(np.int32),
            skills=skills,
            num_clips=len(host["clip_start"]),
            num_frames=len(host["wrist_pos"]),
            host=host,
            clip_meta=list(metas),
        )

    @classmethod
    def from_datasets(cls, datasets, objects, device) -> ReferenceBank:
        """Merge clip datasets of several objects into one bank (frames and clips concatenated in the given order,
        skills the union in first-seen order) with the object of each clip in ``host["clip_object"]`` [C] (an index
        into ``objects``). A dataset names its object in its manifest (``object``; a clip dict: an ``object`` key);
        one that names none takes the object at its position in ``objects``."""
        objects = list(objects)
        skills: list = []
        parts = []
        metas = []
        for i, ds in enumerate(datasets):
            bank = cls.from_dataset(ds, "cpu")
            part = bank.host
            metas += bank.clip_meta
            name = ds.get("object") if isinstance(ds, dict) else ds.manifest.get("object")
            if name is None:
                if i >= len(objects):
                    raise ValueError(f"clip dataset {i} names no object and there are only {len(objects)} objects {objects}")
                name = objects[i]
            if name not in objects:
                raise ValueError(f"clip dataset {i} is for object '{name}', not one of the env's objects {objects}")
            own = list(ds["skills"] if isinstance(ds, dict) else ds.manifest["skills"])
            for sk in own:
                if sk not in skills:
                    skills.append(sk)
            part["skill_id"] = np.array([skills.index(own[k]) for k in part["skill_id"]], dtype=np.int32)
            part["clip_object"] = np.full(len(part["clip_start"]), objects.index(name), dtype=np.int32)
            parts.append(part)
        missing = [o for k, o in enumerate(objects) if not any(np.any(p["clip_object"] == k) for p in parts)]
        if missing:
            raise ValueError(f"no clips for object(s) {missing} of the env's objects {objects}")
        for key in ("finger_q", "hand_keypoints", "contact"):
            shapes = {p[key].shape[1:] for p in parts}
            if len(shapes) > 1:
                raise ValueError(f"clip datasets disagree on the shape of '{key}': {sorted(shapes)}")
        offsets = np.cumsum([0] + [len(p["wrist_pos"]) for p in parts[:-1]])
        merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k not in ("clip_start",)}
        merged["clip_start"] = np.concatenate([p["clip_start"] + off for p, off in zip(parts, offsets)])
        merged["skills"] = skills
        merged["clips"] = metas
        bank = cls.from_dataset(merged, device)
        bank.host["clip_object"] = merged["clip_object"]
        return bank


class TrackingEnv:
    """Vectorised hand-object tracking environment.

    With several objects (``cfg.objects``) each world tracks one of them: world ``w`` holds object
    ``world_object[w]`` (``cfg.world_pattern()`` repeated over the worlds), its own geometry in the one Newton model
    (SolverMuJoCo compiles per-world mesh assets), and resets draw only that object's clips. The object-dependent
    kernel inputs then have one row per slot of the pattern (``obj_kp`` [P, M], ``obj_support`` [P, K], ``clip_cdf``
    [P, C]: world ``w`` reads row ``w % P``) and the ``*_multi_object_kernel`` twins run; a one-object env is the env
    as before, the same kernels and arrays.

    Args:
        cfg: environment configuration.
        clips: a clip dataset (see :class:`ReferenceBank.from_dataset`), or a list of them, one or more per object
            (see :class:`ReferenceBank.from_datasets`).
    """

    def __init__(self, cfg: EnvConfig, clips):
        self.cfg = cfg
        self.device = wp.get_device(cfg.device)
        self.num_envs = cfg.num_envs
        self.fps = cfg.fps
        self.seed = int(cfg.seed)
        self.spec = load_hand_spec(cfg.hand)
        self.objects = objects = cfg.object_set()
        if len(set(objects)) != len(objects):
            raise ValueError(f"EnvConfig.objects must not repeat an object: {objects}")
        self.multi_object = len(objects) > 1
        """Whether worlds track different objects (the multi-object arrays and kernels)."""
        self.world_pattern = np.asarray(cfg.world_pattern(), dtype=np.int32)
        """[P] object index of each slot of the repeating world pattern (world w: slot w % P)."""
        n = self.num_envs
        self.world_object = self.world_pattern[np.arange(n) % len(self.world_pattern)]
        """[N] object index (into ``objects``) of each world."""
        self.obj_metas = [object_meta(o) for o in objects]
        self.obj_meta = self.obj_metas[0] if not self.multi_object else None
        """The object's metadata (one-object env; ``obj_metas`` has each object's)."""

        worlds = [self._world_builder(cfg.hand, o) for o in objects]
        world = worlds[0]
        hand_bodies = world.body_count - 1
        builder = newton.ModelBuilder()
        SolverMuJoCo.register_custom_attributes(builder)
        self.converted_colliders = _match_object_colliders(worlds, hand_bodies, objects) if self.multi_object else []
        """``(object, shape)`` of the box colliders turned into convex meshes so that every world's shapes line up."""
        if not self.multi_object:
            builder.replicate(world, n)
        else:
            for w in range(n):
                builder.add_world(worlds[self.world_object[w]])
        builder.add_ground_plane()
        scales = self._scale_objects(builder, n, world.body_count, hand_bodies)
        if not self.multi_object:
            obj_support = self._object_support(world, hand_bodies) if np.any(scales != 1.0) else np.zeros((0, 4), dtype=np.float32)
        else:
            supports = [self._object_support(worlds[o], hand_bodies) for o in self.world_pattern]
            k = max(len(x) for x in supports)
            # pad each row by repeating its last point: the lowest point over a row is unchanged
            obj_support = np.stack([np.concatenate([x, np.repeat(x[-1:], k - len(x), axis=0)]) for x in supports])
        self.model = model = builder.finalize(device=self.device)

        self.bodies_per_world = world.body_count
        self.coords_per_world = world.joint_coord_count
        self.dofs_per_world = world.joint_dof_count
        self.obj_body = hand_bodies
        self.num_fingers = self.spec.num_finger_dofs
        if self.dofs_per_world != 6 + self.num_fingers + 6:
            raise ValueError(f"unexpected DoF layout: {self.dofs_per_world} DoF per world for hand '{cfg.hand}'")
        names = [b.name for b in self.spec.bodies]
        labels = [str(lbl).rsplit("/", 1)[-1] for lbl in world.body_label[:hand_bodies]]
        if labels != names:
            raise ValueError(f"body order of {cfg.hand} in Newton {labels} differs from its spec {names}")
        for o, other in zip(objects[1:], worlds[1:]):
            if (other.body_count, other.joint_coord_count, other.joint_dof_count) != (world.body_count, self.coords_per_world, self.dofs_per_world):
                raise ValueError(f"object '{o}' gives a world layout different from '{objects[0]}'s")

        sc = cfg.solver
        if sc.condim not in (1, 3, 4, 6):
            raise ValueError(f"SolverConfig.condim must be 1, 3, 4 or 6 (got {sc.condim})")
        if sc.condim != 3:
            model.mujoco.condim.fill_(int(sc.condim))
        if not sc.contact_gap >= 0.0:
            raise ValueError(f"SolverConfig.contact_gap must be >= 0 (got {sc.contact_gap})")
        model.shape_gap.fill_(float(sc.contact_gap))
        try:
            set_wrist_armature(model, self.dofs_per_world, sc.wrist_armature)
        except ValueError as e:
            raise ValueError(f"SolverConfig.{e}") from None
        if cfg.action.wrist_velocity_target:
            # the wrist's damping gets its own (velocity) actuator reading joint_target_qd (kernels/action.py)
            mode = model.joint_target_mode.numpy().reshape(n, self.dofs_per_world)
            mode[:, :6] = int(newton.JointTargetMode.POSITION_VELOCITY)
            model.joint_target_mode.assign(mode.reshape(-1))
        if not self.multi_object:
            self.shape_pairs_per_world = int(model.shape_contact_pair_count) // max(n, 1)
        else:  # the world with the most pairs (the ground plane is global, world -1)
            pairs = model.shape_contact_pairs.numpy().reshape(-1, 2)
            pair_world = model.shape_world.numpy()[pairs].max(axis=1)
            self.shape_pairs_per_world = int(np.bincount(pair_world[pair_world >= 0], minlength=n).max())
        self.nconmax = nconmax = sc.nconmax if sc.nconmax is not None else max(200, 3 * self.shape_pairs_per_world)
        self.solver = SolverMuJoCo(
            model,
            solver=sc.solver,
            integrator=sc.integrator,
            cone=sc.cone,
            impratio=sc.impratio,
            iterations=sc.iterations,
            ls_iterations=sc.ls_iterations,
            jacobian=sc.jacobian,
            njmax=sc.njmax,
            nconmax=nconmax,
            use_mujoco_cpu=sc.use_mujoco_cpu,
        )
        if getattr(self.solver, "mjw_model", None) is not None:
            # the env counts overflows per world itself (counters(), /sim/overflow_world_steps); no console spam
            self.solver.mjw_model.opt.warn_overflow = 0
            # not a SolverMuJoCo argument: MuJoCo-Warp reads it at each step (and allocates the noslip buffers then)
            self.solver.mjw_model.opt.noslip_iterations = int(sc.noslip_iterations)
        elif sc.noslip_iterations:
            self.solver.mj_model.opt.noslip_iterations = int(sc.noslip_iterations)
        self.state_0 = model.state()
        self.state_1 = model.state()
        self.control = model.control()
        self.collision_pipeline = newton.CollisionPipeline(model, rigid_contact_max=self.solver.get_max_contact_count(), soft_contact_max=0)
        self.contacts = self.collision_pipeline.contacts()
        kinds = {SolverMuJoCo.ObservableKind.CONTACT_F}
        if not sc.use_mujoco_cpu:
            kinds.add(SolverMuJoCo.ObservableKind.OVERFLOW)
        self.observables = self.solver.observables(contacts=self.contacts, kinds=kinds)
        self.contact_force = self.observables.contact_f
        self.overflow = getattr(self.observables, "overflow", None)

        dev = self.device
        self.finger_lower = wp.array([d.lower for d in self.spec.finger_dofs], dtype=float, device=dev)
        self.finger_upper = wp.array([d.upper for d in self.spec.finger_dofs], dtype=float, device=dev)
        body_index = {b: i for i, b in enumerate(names)}
        self.kp_body = wp.array([body_index[k.body] for k in self.spec.keypoints], dtype=int, device=dev)
        self.kp_offset = wp.array([k.offset for k in self.spec.keypoints], dtype=wp.vec3, device=dev)
        self.num_keypoints = len(self.spec.keypoints)
        self.num_tips = len(self.spec.fingertips)
        if not self.multi_object:
            self.obj_kp_host = np.asarray(self.obj_meta["keypoints"], dtype=np.float32)
            """[M, 3] the object keypoints at nominal scale, body frame [m] (multi-object env: [P, M, 3], per slot)."""
            self.obj_kp = wp.array(self.obj_kp_host, dtype=wp.vec3, device=dev)
            self.obj_kp_moments = object_keypoint_moments(self.obj_kp_host)
        else:
            kps = [np.asarray(m["keypoints"], dtype=np.float32).reshape(-1, 3) for m in self.obj_metas]
            if len({len(k) for k in kps}) > 1:
                raise ValueError(f"objects {objects} have different keypoint counts {[len(k) for k in kps]}: the observation needs one")
            self.obj_kp_host = np.stack([kps[o] for o in self.world_pattern])
            self.obj_kp = wp.array(self.obj_kp_host, dtype=wp.vec3, device=dev)
            self.obj_kp_moments = object_keypoint_moment_rows(self.obj_kp_host, dev)

        shape_body = model.shape_body.numpy()
        role = np.zeros(len(shape_body), dtype=np.int32)
        tip = np.full(len(shape_body), -1, dtype=np.int32)
        tip_of_body = {body_index[t]: i for i, t in enumerate(self.spec.fingertips)}
        for s, b in enumerate(shape_body):
            if b < 0:
                continue
            local = b % self.bodies_per_world
            role[s] = 2 if local == self.obj_body else 1
            tip[s] = tip_of_body.get(local, -1)
        self.shape_role = wp.array(role, dtype=int, device=dev)
        self.shape_tip = wp.array(tip, dtype=int, device=dev)

        body_mass = model.body_mass.numpy().reshape(n, -1)
        self.obj_mass = wp.array(body_mass[:, self.obj_body].astype(np.float32), dtype=float, device=dev)
        mu = model.shape_material_mu.numpy()
        obj_shapes = np.where(role == 2)[0]
        if not self.multi_object:
            self.obj_friction = wp.array(np.full(n, float(mu[obj_shapes].mean()), dtype=np.float32), dtype=float, device=dev)
        else:
            self.obj_friction = wp.array(_world_means(mu[obj_shapes], model.shape_world.numpy()[obj_shapes], n), dtype=float, device=dev)
        self.obj_scale = wp.array(scales.astype(np.float32), dtype=float, device=dev)
        rest = np.array([float(m.get("rest_height", 0.0)) for m in self.obj_metas])
        self.obj_rest_height = float(rest[0]) if not self.multi_object else rest[self.world_object]
        """Height of the object's COM above the ground in its rest pose at nominal scale [m] (multi-object env: [N])."""
        self.obj_support = wp.array(obj_support, dtype=wp.vec4, device=dev)
        """[K] the object's collision geometry at nominal scale, body frame: points (x, y, z) [m] with a radius [m]
        (multi-object env: [P, K], per slot of the world pattern)."""
        self._base_mu = mu.copy()
        self._base_mass = body_mass[:, self.obj_body].copy()
        """[N] each world's object mass as built (scaled by s³) [kg]: stage-2 multipliers apply to it."""
        self._base_inertia = model.body_inertia.numpy().reshape(n, -1, 3, 3)[:, self.obj_body].copy()
        """[N, 3, 3] each world's object inertia as built (scaled by s⁵) [kg·m²]."""

        datasets = list(clips) if isinstance(clips, (list, tuple)) else [clips]
        if not self.multi_object and len(datasets) == 1:
            self.ref = ReferenceBank.from_dataset(datasets[0], dev)
        else:
            self.ref = ReferenceBank.from_datasets(datasets, objects, dev)
        self.clip_object = self.ref.host.get("clip_object", np.zeros(self.ref.num_clips, dtype=np.int32))
        """[C] object index (into ``objects``) of each clip."""
        if self.ref.finger_q.shape[1] != self.num_fingers:
            raise ValueError(f"clips have {self.ref.finger_q.shape[1]} finger DoF, hand '{cfg.hand}' has {self.num_fingers}")
        if self.ref.contact.shape[1] != self.num_tips:
            raise ValueError(f"clips have {self.ref.contact.shape[1]} contact labels, hand '{cfg.hand}' has {self.num_tips} fingertips")
        if self.ref.keypoints.shape[1] != self.num_keypoints:
            raise ValueError(f"clips have {self.ref.keypoints.shape[1]} keypoints, hand '{cfg.hand}' has {self.num_keypoints}")
        self.skill_terms = {sk: skill_terms(cfg, sk) for sk in self.ref.skills}
        """Skill name -> its reward weights and perturbations (:class:`~hot_warp.config.SkillTerms`)."""
        clip_terms = [self.skill_terms[self.ref.skills[s]] for s in self.ref.skill_id]

        def per_clip(field: str) -> wp.array:
            return wp.array(np.array([getattr(t, field) for t in clip_terms], dtype=np.float64).astype(np.float32), dtype=float, device=dev)

        self.clip_lam_p = per_clip("lam_p")
        self.clip_lam_r = per_clip("lam_r")
        self.clip_perturb_prob = per_clip("perturb_prob")
        self.clip_wrist_amp_pos = per_clip("amp_wrist_pos")
        self.clip_wrist_amp_rot = per_clip("amp_wrist_rot")
        self.clip_push_force = per_clip("push_force")
        self.push_force = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.push_off = wp.zeros(n, dtype=int, device=dev)
        self.reward_lambda = wp.array(term_weights(cfg.reward), dtype=float, device=dev)
        self.clip_weights = np.full(self.ref.num_clips, 1.0 / self.ref.num_clips)
        if not self.multi_object:
            self.clip_cdf = wp.array(np.cumsum(self.clip_weights).astype(np.float32), dtype=float, device=dev)
        else:
            self.clip_cdf = wp.array(self._object_cdf_rows(self.clip_weights), dtype=float, device=dev)
        self.clip_reward_sum = wp.zeros(self.ref.num_clips, dtype=float, device=dev)
        self.clip_reward_count = wp.zeros(self.ref.num_clips, dtype=float, device=dev)
        self.perturb_scale = wp.array([cfg.perturb_scale], dtype=float, device=dev)

        policy_layout, critic_extra = obs_layout(self.num_fingers, self.num_keypoints, self.obj_body - 1, self.num_tips, self.obj_kp_host.shape[-2],
                                               cfg.obs_mode)
        self.obs_layout = policy_layout
        self.critic_layout = policy_layout + critic_extra
        self.num_obs = sum(s for _, s in policy_layout)
        self.num_privileged = sum(s for _, s in critic_extra)
        self.num_critic_obs = self.num_obs + self.num_privileged
        """The critic's input: the policy observation followed by the privileged terms."""
        self.num_actions = 6 + self.num_fingers

        zi = lambda *shape: wp.zeros(shape, dtype=int, device=dev)  # noqa: E731
        zf = lambda *shape: wp.zeros(shape, dtype=float, device=dev)  # noqa: E731
        self.actions = zf(n, self.num_actions)
        # feature-major [O, N] / [P, N]: the observation kernel's stores coalesce (kernels/observations.py); torch
        # sees [N, O] / [N, P] (``self.torch``, transposed views)
        self.obs = zf(self.num_obs, n)
        self.privileged = zf(self.num_privileged, n)
        self.reward = zf(n)
        self.reward_terms = zf(n, NUM_TERMS)
        self.metrics = zf(n, len(METRIC_NAMES))
        nk = self.kp_body.shape[0]  # the reward's per-(world, keypoint) rows (kernels/reward.py)
        self.reward_scratch = (wp.zeros((n, nk), dtype=wp.vec3, device=dev), zf(n, nk))
        self.frame_success = zi(n)
        self.failed = zi(n)
        self.done = zi(n)
        self.time_out = zi(n)
        self.nonfinite = zi(n)
        self.nonfinite_count = zi(1)
        self.overflow_count = zi(1)
        self.overflow_bits = zi(OVERFLOW_BITS)
        self.step_counter = zi(1)
        self.all_mask = wp.ones(n, dtype=int, device=dev)
        self.force_clip = wp.full(n, -1, dtype=int, device=dev)
        self.force_frame = wp.full(n, -1, dtype=int, device=dev)
        self.articulation_mask = wp.zeros(model.articulation_count, dtype=bool, device=dev)
        self.tip_force = wp.zeros((n, self.num_tips), dtype=wp.vec3, device=dev)
        self.tip_contact = zi(n, self.num_tips)
        self.hand_contact = zi(n)
        self.wrist_target_pos = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.wrist_target_quat = wp.array(np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)).astype(np.float32), dtype=wp.quat, device=dev)
        self.env_clip = zi(n)
        self.env_frame = zi(n)
        self.env_first = zi(n)
        self.env_last = zi(n)
        self.env_step = zi(n)
        self.env_phase = zf(n)
        self.lam_p = zf(n)
        self.lam_r = zf(n)
        self.open_loop = False
        self.mdp_model = self._mdp_model()
        """The kernels' static structures (:class:`~hot_warp.kernels.types.MdpModel`)."""
        self.mdp_data = self._mdp_data()
        """The kernels' per-world buffers (:class:`~hot_warp.kernels.types.MdpData`, the same arrays as the env's)."""
        self._graph = None
        self._graph_open_loop = None
        self._torch = None

    def _mdp_model(self) -> MdpModel:
        """The static arrays and settings the stages read, from the config and the built model."""
        cfg, rc, tc, pc, ac = self.cfg, self.cfg.reward, self.cfg.termination, self.cfg.perturb, self.cfg.action
        if rc.error_form not in ERROR_FORMS:
            raise ValueError(f"RewardConfig.error_form must be one of {ERROR_FORMS}, got {rc.error_form!r}")
        if rc.contact_form not in CONTACT_FORMS:
            raise ValueError(f"RewardConfig.contact_form must be one of {CONTACT_FORMS}, got {rc.contact_form!r}")
        return MdpModel(
            num_envs=self.num_envs, bodies_per_world=self.bodies_per_world, coords_per_world=self.coords_per_world,
            dofs_per_world=self.dofs_per_world, num_fingers=self.num_fingers, num_tips=self.num_tips, obj_body=self.obj_body,
            fps=float(self.fps), substeps=int(cfg.substeps), seed=self.seed, episode_length=cfg.episode_length,
            first_frame_prob=float(cfg.first_frame_prob),
            finger_lower=self.finger_lower, finger_upper=self.finger_upper, kp_body=self.kp_body, kp_offset=self.kp_offset,
            obj_kp=self.obj_kp, obj_kp_sum=self.obj_kp_moments[0], obj_kp_m2=self.obj_kp_moments[1], obj_support=self.obj_support,
            obj_scale=self.obj_scale, obj_mass=self.obj_mass, obj_friction=self.obj_friction, shape_tip=self.shape_tip,
            shape_role=self.shape_role, shape_world=self.model.shape_world, articulation_world=self.model.articulation_world,
            wrist_pos_scale=ac.wrist_pos_scale, wrist_rot_scale=ac.wrist_rot_scale, wrist_mode=wrist_mode(ac),
            finger_residual=float(ac.finger_residual), wrist_velocity_target=bool(ac.wrist_velocity_target),
            wrist_velocity_max_accel=float(ac.wrist_velocity_max_accel), wrist_velocity_max_ang_accel=float(ac.wrist_velocity_max_ang_accel),
            open_loop_fingers=ac.open_loop_fingers,
            contact_force_threshold=cfg.contact_force_threshold,
            reward_lambda=self.reward_lambda, interact_boost=rc.interact_boost, interact_d0=rc.interact_d0,
            error_form=ERROR_FORMS.index(rc.error_form), contact_form=CONTACT_FORMS.index(rc.contact_form),
            success_op=tc.success_obj_pos, success_h=tc.success_hand, success_or=tc.success_obj_rot, fail_op=tc.fail_obj_pos,
            fail_h=tc.fail_hand, fail_or=tc.fail_obj_rot, min_steps_before_fail=tc.min_steps_before_fail, max_body_speed=tc.max_body_speed,
            push_prob=pc.push_prob, amp_dof=pc.amp_dof, amp_dof_vel=pc.amp_dof_vel, amp_obj_vel=pc.amp_obj_vel,
            amp_obj_rot=pc.amp_obj_rot, amp_obj_pos_free=pc.amp_obj_pos_free, amp_obj_pos_contact=pc.amp_obj_pos_contact,
            clip_lam_p=self.clip_lam_p, clip_lam_r=self.clip_lam_r, clip_perturb_prob=self.clip_perturb_prob,
            clip_wrist_amp_pos=self.clip_wrist_amp_pos, clip_wrist_amp_rot=self.clip_wrist_amp_rot, clip_push_force=self.clip_push_force,
            obs_mode=cfg.obs_mode,
        )

    def _mdp_data(self) -> MdpData:
        """The per-world buffers as one structure (the env's own arrays, not copies)."""
        names = [f.name for f in dataclasses.fields(MdpData) if f.name not in ("kp_err", "kp_dmin2")]
        return MdpData(kp_err=self.reward_scratch[0], kp_dmin2=self.reward_scratch[1], **{k: getattr(self, k) for k in names})

    @property
    def seed(self) -> int:
        """Seed of the reset and push RNG streams (may be set between rollouts)."""
        return self._seed

    @seed.setter
    def seed(self, value: int) -> None:
        self._seed = int(value)
        if getattr(self, "mdp_model", None) is not None:
            self.mdp_model.seed = self._seed

    @staticmethod
    def _world_builder(hand: str, obj: str):
        """One world: the hand (no self-collisions) and the object, which must be one rigid body."""
        world = newton.ModelBuilder()
        SolverMuJoCo.register_custom_attributes(world)
        world.add_usd(hand_usd_path(hand), enable_self_collisions=False)
        hand_bodies = world.body_count
        world.add_usd(object_usd_path(obj))
        if world.body_count != hand_bodies + 1:
            raise ValueError(f"object '{obj}' must be exactly one rigid body (got {world.body_count - hand_bodies})")
        return world

    def _object_cdf_rows(self, weights: np.ndarray) -> np.ndarray:
        """[P, C] the clip CDF of each slot of the world pattern: the weights of its object's clips only, normalised;
        -1 before its first clip and 1 after its last, so the reset kernel's search (first clip with CDF >= u, u in
        [0, 1)) draws only its object's clips."""
        rows = []
        for o in range(len(self.objects)):
            mine = self.clip_object == o
            w = np.where(mine, weights, 0.0)
            if not w.sum() > 0:
                raise ValueError(f"clip weights of object '{self.objects[o]}' sum to zero")
            cdf = np.cumsum(w) / w.sum()
            idx = np.nonzero(mine)[0]
            cdf[: idx[0]] = -1.0
            cdf[idx[-1]:] = 1.0
            rows.append(cdf)
        return np.stack([rows[o] for o in self.world_pattern]).astype(np.float32)

    def _object_scales(self, n: int) -> np.ndarray:
        """[N] object scale per world: U(scale_range) in a ``cfg.scale_prob`` share of the worlds, else 1."""
        cfg = self.cfg
        rng = np.random.default_rng(cfg.seed + 7)
        return np.where(rng.random(n) < cfg.scale_prob, rng.uniform(*cfg.scale_range, size=n), 1.0)

    @staticmethod
    def _object_support(world, obj_body: int) -> np.ndarray:
        """[K, 4] the object's collision geometry in its body frame as points with radii (x, y, z, r) [m]: the
        vertices of meshes and boxes (r = 0), sphere centres and capsule end centres (r = radius). Its lowest point in
        an orientation is the minimum of (rotated z - r)."""
        out = []
        for si, body in enumerate(world.shape_body):
            if body != obj_body or not world.shape_flags[si] & int(newton.ShapeFlags.COLLIDE_SHAPES):
                continue
            kind, sc, x = int(world.shape_type[si]), np.asarray(world.shape_scale[si], dtype=np.float64), world.shape_transform[si]
            radius = 0.0
            if kind in (int(newton.GeoType.MESH), int(newton.GeoType.CONVEX_MESH)):
                pts = np.asarray(world.shape_source[si].vertices, dtype=np.float64) * sc
            elif kind == int(newton.GeoType.BOX):
                pts = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64) * sc
            elif kind == int(newton.GeoType.SPHERE):
                pts, radius = np.zeros((1, 3)), sc[0]
            elif kind == int(newton.GeoType.CAPSULE):
                pts, radius = np.array([[0.0, 0.0, -sc[1]], [0.0, 0.0, sc[1]]]), sc[0]
            else:
                raise ValueError(f"object collision shape of type {newton.GeoType(kind).name} is not supported (mesh, box, sphere, capsule)")
            u, qw = np.asarray(x.q[:3], dtype=np.float64), float(x.q[3])  # xyzw: v' = v + 2w (u x v) + 2 u x (u x v)
            t = 2.0 * np.cross(u, pts)
            pts = pts + qw * t + np.cross(u, t) + np.asarray(x.p, dtype=np.float64)
            out.append(np.concatenate([pts, np.full((len(pts), 1), radius)], axis=1))
        return np.concatenate(out).astype(np.float32) if out else np.zeros((0, 4), dtype=np.float32)

    def _scale_objects(self, builder, n: int, bodies_per_world: int, obj_body: int) -> np.ndarray:
        """Scale the object of a ``cfg.scale_prob`` share of worlds by U(scale_range) (geometry, mass ∝ s³,
        inertia ∝ s⁵, COM ∝ s) before the model is finalised; return the per-world scales."""
        scales = self._object_scales(n)
        if np.all(scales == 1.0):
            return scales
        for s_i, body in enumerate(builder.shape_body):
            if body >= 0 and body % bodies_per_world == obj_body:
                k = scales[body // bodies_per_world]
                builder.shape_scale[s_i] = tuple(float(x) * k for x in builder.shape_scale[s_i])
                x = builder.shape_transform[s_i]
                builder.shape_transform[s_i] = wp.transform(wp.vec3(*(float(v) * k for v in x.p)), x.q)
        for w in range(n):
            b = w * bodies_per_world + obj_body
            k = float(scales[w])
            builder.body_mass[b] *= k**3
            builder.body_inv_mass[b] /= k**3
            builder.body_inertia[b] = builder.body_inertia[b] * (k**5)
            builder.body_inv_inertia[b] = builder.body_inv_inertia[b] * (k**-5)
            builder.body_com[b] = wp.vec3(*(float(v) * k for v in builder.body_com[b]))
        return scales

    # ---- stages: each one launch wrapper of kernels/ on the env's model, data and reference -------------
    def apply_actions(self, open_loop: bool = False) -> None:
        apply_actions(self.mdp_model, self.mdp_data, self.ref, self.state_0, self.control, open_loop=open_loop)

    def open_loop_actions(self, out: wp.array) -> None:
        """Write into ``out`` [N, 6 + D] the action that reproduces the Open-Loop targets of the next step (the
        behaviour-cloning label of the warm start and the anchor)."""
        open_loop_actions(self.mdp_model, self.mdp_data, self.ref, out)

    def draw_pushes(self) -> None:
        draw_pushes(self.mdp_model, self.mdp_data, self.ref)

    def apply_pushes(self, state) -> None:
        apply_pushes(self.mdp_model, self.mdp_data, state)

    def count_overflow(self) -> None:
        count_overflow(self.mdp_data, self.overflow)

    def advance_frame(self) -> None:
        advance_frame(self.mdp_model, self.mdp_data)

    def fingertip_contacts(self) -> None:
        fingertip_contacts(self.mdp_model, self.mdp_data, self.contacts, self.contact_force)

    def compute_reward(self) -> None:
        compute_reward(self.mdp_model, self.mdp_data, self.ref, self.state_0)

    def advance_and_terminate(self) -> None:
        advance_and_terminate(self.mdp_model, self.mdp_data, self.state_0)

    def reset_worlds(self, mask: wp.array) -> None:
        """Re-initialise the worlds where ``mask`` is nonzero, recompute their body poses and clear their rows of the
        solver's step-to-step arrays."""
        reset_worlds(self.mdp_model, self.mdp_data, self.ref, self.state_0, mask)
        newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self.mdp_data.articulation_mask)
        data = getattr(self.solver, "mjw_data", None)
        clear_solver_rows([getattr(data, name, None) for name in SOLVER_ROWS], mask)

    def compute_observations(self) -> None:
        compute_observations(self.mdp_model, self.mdp_data, self.ref, self.state_0, self.control)

    def _simulate(self, open_loop: bool) -> None:
        self.apply_actions(open_loop)
        self.draw_pushes()
        dt = 1.0 / (self.fps * self.cfg.substeps)
        for sub in range(self.cfg.substeps):
            self.state_0.clear_forces()
            self.apply_pushes(self.state_0)
            last = sub == self.cfg.substeps - 1
            self.solver.step(self.state_0, self.state_1, self.control, self.contacts, dt, observables=self.observables if last else None)
            self.state_0, self.state_1 = self.state_1, self.state_0
            if self.overflow is not None and last:
                self.count_overflow()
        self.advance_frame()
        self.fingertip_contacts()
        self.compute_reward()
        self.advance_and_terminate()
        self.reset_worlds(self.done)
        self.compute_observations()

    def _uses_graph(self) -> bool:
        """Whether a step replays a CUDA graph (an even substep count leaves ``state_0`` / ``state_1`` in place)."""
        return self.cfg.use_cuda_graph and self.device.is_cuda and self.cfg.substeps % 2 == 0

    def _run(self, open_loop: bool) -> None:
        """One step: plainly, or by replaying its CUDA graph; a step without a graph yet runs plainly (compiling every
        module) and then captures the graph without running it, so every call advances the worlds by one step."""
        if not self._uses_graph():
            self._simulate(open_loop)
            return
        attr = "_graph_open_loop" if open_loop else "_graph"
        graph = getattr(self, attr)
        if graph is not None:
            wp.capture_launch(graph)
            return
        self._simulate(open_loop)
        with wp.ScopedCapture(device=self.device) as capture:
            self._simulate(open_loop)  # recorded, not run: the call above was this step
        setattr(self, attr, capture.graph)

    # ---- clips made at run time (closed-loop recovery, hot_warp/recovery.py) ----------------------------
    def reserve_frames(self, count: int) -> int:
        """Append ``count`` spare frames to the reference bank (copies of its last frame) and return the index of the
        first: a clip made at run time is written there (:meth:`write_frames`) and a world switched onto it
        (:meth:`switch_reference`). The bank's clips, its host table and the step's kernels are unchanged; the step's
        CUDA graphs are captured again at the next step (the reference arrays are new)."""
        ref = self.ref
        first = int(ref.wrist_pos.shape[0])
        for name, _ in REF_FRAME_ARRAYS:
            old = getattr(ref, name)
            a = old.numpy()
            a = np.concatenate([a, np.repeat(a[-1:], int(count), axis=0)])
            setattr(ref, name, wp.array(a, dtype=old.dtype, device=self.device))
        self._graph = None
        self._graph_open_loop = None
        return first

    def write_frames(self, start: int, clip: dict) -> int:
        """Write a clip (the per-frame arrays of ``hot_warp.hop.clips.FRAME_KEYS``) into the reference bank's frames
        from ``start`` on (spare frames of :meth:`reserve_frames`); return its last frame's index."""
        n = len(clip["wrist_pos"])
        if start < self.ref.num_frames or start + n > self.ref.wrist_pos.shape[0]:
            raise ValueError(f"write_frames: frames [{start}, {start + n}) are outside the spare frames "
                             f"[{self.ref.num_frames}, {self.ref.wrist_pos.shape[0]})")
        for name, key in REF_FRAME_ARRAYS:
            arr = getattr(self.ref, name)
            arr[start : start + n].assign(np.asarray(clip[key]).astype(np.int32 if name == "contact" else np.float32))
        return start + n - 1

    def switch_reference(self, worlds, first, last) -> None:
        """Let ``worlds`` track reference frames ``first`` .. ``last`` (per world, or one value) from their current
        physical state, without a reset: the frame pointer moves to ``first`` and the episode ends at ``last``; the
        world's clip index (its skill's reward weights and pushes) and step count stay."""
        worlds = np.atleast_1d(np.asarray(worlds, dtype=np.int64))
        for arr, value in ((self.env_frame, first), (self.env_first, first), (self.env_last, last)):
            a = arr.numpy()
            a[worlds] = value
            arr.assign(a)

    # ---- public API -------------------------------------------------------------------------------------
    def reset(self, clips=None, frames=None):
        """Reset every world and return (obs, privileged) torch views.

        Args:
            clips: clip index per world ([N] ints or one int); None samples from the sampling distribution.
            frames: start frame within the clip per world ([N] or one int); None draws a random frame
                (reference state initialisation).
        """
        n = self.num_envs
        if self.multi_object and clips is not None:
            forced = np.broadcast_to(np.asarray(clips, dtype=np.int64), (n,))
            wrong = np.nonzero((forced >= 0) & (self.clip_object[np.clip(forced, 0, self.ref.num_clips - 1)] != self.world_object))[0]
            if len(wrong):
                w = int(wrong[0])
                raise ValueError(f"reset: clip {int(forced[w])} is of object '{self.objects[self.clip_object[forced[w]]]}', "
                                 f"world {w} holds '{self.objects[self.world_object[w]]}' (see TrackingEnv.world_object)")
        self.force_clip.assign(np.broadcast_to(np.asarray(-1 if clips is None else clips, dtype=np.int32), (n,)).copy())
        self.force_frame.assign(np.broadcast_to(np.asarray(-1 if frames is None else frames, dtype=np.int32), (n,)).copy())
        self.reset_worlds(self.all_mask)
        self.force_clip.fill_(-1)
        self.force_frame.fill_(-1)
        self.tip_force.zero_()
        self.tip_contact.zero_()
        self.compute_observations()
        return self.torch["obs"], self.torch["privileged"]

    def step(self, actions=None, open_loop: bool | None = None):
        """Advance one policy step.

        Args:
            actions: torch tensor or wp array [N, 6 + D] in [-1, 1]; ignored in open-loop mode.
            open_loop: drive the PD targets with the reference's next frame (the Open-Loop baseline).

        Returns:
            (obs, reward, done, info) as torch views of the device buffers; ``info`` holds ``privileged``,
            ``time_outs``, ``reward_terms``, ``metrics``, ``frame_success``.
        """
        open_loop = self.open_loop if open_loop is None else open_loop
        if actions is not None and not open_loop:
            if isinstance(actions, wp.array):
                wp.copy(self.actions, actions)
            else:
                self.torch["actions"].copy_(actions)
        self._run(open_loop)
        t = self.torch
        info = {
            "privileged": t["privileged"],
            "time_outs": t["time_out"],
            "reward_terms": t["reward_terms"],
            "metrics": t["metrics"],
            "frame_success": t["frame_success"],
            "nonfinite": t["nonfinite"],
        }
        return t["obs"], t["reward"], t["done"], info

    @property
    def torch(self) -> dict:
        """Zero-copy torch views of the env buffers."""
        if self._torch is None:
            names = ("actions", "obs", "privileged", "reward", "reward_terms", "metrics", "frame_success", "done", "time_out",
                     "nonfinite", "env_clip", "env_frame", "env_step", "tip_contact", "hand_contact", "clip_reward_sum",
                     "clip_reward_count", "failed")
            self._torch = {k: wp.to_torch(getattr(self, k)) for k in names}
            for k in ("obs", "privileged"):  # feature-major buffers, world-major views
                self._torch[k] = self._torch[k].T
        return self._torch

    def set_clip_weights(self, weights: np.ndarray) -> None:
        """Set the clip sampling distribution (normalised here); takes effect at the next resets."""
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (self.ref.num_clips,) or not np.all(np.isfinite(w)) or w.min() < 0 or w.sum() <= 0:
            raise ValueError("clip weights must be finite, non-negative, one per clip, with a positive sum")
        self.clip_weights = w / w.sum()
        if self.multi_object:  # each object's clips keep their object's worlds
            self.clip_cdf.assign(self._object_cdf_rows(self.clip_weights))
            return
        cdf = np.cumsum(self.clip_weights).astype(np.float32)
        cdf[-1] = 1.0
        self.clip_cdf.assign(cdf)

    def randomize_object(self, rng: np.random.Generator, friction_range=(1.0, 1.0), mass_range=(1.0, 1.0)) -> None:
        """Per-world object friction and mass (density) multipliers, drawn uniformly (between iterations) and applied
        to each world's object as built, so a scaled object keeps its s³ mass and s⁵ inertia."""
        n = self.num_envs
        fr = rng.uniform(*friction_range, size=n).astype(np.float32)
        mr = rng.uniform(*mass_range, size=n).astype(np.float32)
        role = self.shape_role.numpy()
        shape_world = self.model.shape_world.numpy()
        mu = self.model.shape_material_mu.numpy()
        obj_shapes = np.where(role == 2)[0]
        mu[obj_shapes] = self._base_mu[obj_shapes] * fr[shape_world[obj_shapes]]
        self.model.shape_material_mu.assign(mu)
        bodies = np.arange(n) * self.bodies_per_world + self.obj_body
        mass = self.model.body_mass.numpy()
        inertia = self.model.body_inertia.numpy()
        mass[bodies] = self._base_mass * mr
        inertia[bodies] = self._base_inertia * mr[:, None, None]
        self.model.body_mass.assign(mass)
        self.model.body_inv_mass.assign(np.where(mass > 0, 1.0 / np.maximum(mass, 1e-12), 0.0).astype(np.float32))
        self.model.body_inertia.assign(inertia)
        inv = self.model.body_inv_inertia.numpy()
        inv[bodies] = np.linalg.inv(inertia[bodies])
        self.model.body_inv_inertia.assign(inv)
        self.obj_mass.assign(mass[bodies].astype(np.float32))
        if self.multi_object:  # the worlds' objects have different shape counts
            self.obj_friction.assign(_world_means(mu[obj_shapes], shape_world[obj_shapes], n))
        else:
            self.obj_friction.assign(mu[obj_shapes].reshape(n, -1).mean(axis=1).astype(np.float32))
        self.solver.notify_model_changed(newton.ModelFlags.SHAPE_PROPERTIES | newton.ModelFlags.BODY_INERTIAL_PROPERTIES)

    def set_open_loop_fingers(self, source: str) -> None:
        """Open-Loop's finger targets from now on (``ActionConfig.open_loop_fingers``: "target" or "kinematic"); the
        open-loop step's CUDA graph is captured again."""
        self.cfg.action.open_loop_fingers = source
        self.mdp_model.open_loop_fingers = source
        self._graph_open_loop = None

    def set_perturb_scale(self, scale: float) -> None:
        self.perturb_scale.assign(np.array([scale], dtype=np.float32))

    def counters(self) -> dict:
        """Host-side counters (a sync; call between iterations, not inside the step)."""
        names = overflow_bit_names()
        by_kind = {names.get(b, f"bit{b}"): int(c) for b, c in enumerate(self.overflow_bits.numpy()) if c}
        return {"nonfinite_resets": int(self.nonfinite_count.numpy()[0]), "overflow_worlds": int(self.overflow_count.numpy()[0]),
                "overflow_by_kind": by_kind}

    @property
    def term_names(self):
        return TERM_NAMES

    @property
    def metric_names(self):
        return METRIC_NAMES

