"""A kinematic description of a dexterous hand that every hand asset is built from.

A :class:`HandSpec` is a tree of rigid bodies. The root body (the wrist/palm) hangs from the world by a
6-DoF D6 joint (3 prismatic + 3 revolute axes, in that order). Every other body hangs from its parent by a
joint with 1–3 rotational axes (a revolute joint for one axis, a D6 joint with locked translation for more).
Colliders are capsules and boxes in the body frame. Keypoints are named points on bodies.

The same spec is written to USD (:mod:`hot_warp.assets.hand_usd`), evaluated by forward kinematics here in
NumPy (used by HOP and by the tests), and described by the sidecar JSON metadata.

Body frame convention for fingers: x along the bone (distal), y lateral (towards the thumb for a right hand),
z dorsal; positive rotation about y flexes the finger towards the palm. Each DoF names its axis in the child
body frame; the USD writer turns the ordered axes into the joint frame (rotX, rotY, rotZ of a D6 joint).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..rotations import quat_from_axis_angle, quat_from_matrix, quat_mul, quat_to_matrix

WRIST_DOF_NAMES = ("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx", "wrist_ry", "wrist_rz")
"""The wrist's six DoF, in order: translation x/y/z [m] then rotation about x/y/z [rad] (intrinsic XYZ)."""



@dataclasses.dataclass
class DofSpec:
    """One rotational degree of freedom of a finger joint."""

    name: str
    """Unique DoF name, e.g. ``index1_flex``."""
    axis: tuple[float, float, float]
    """Unit rotation axis in the child body frame (at zero angle). A joint's axes must be orthonormal and
    right-handed in the order listed; rotations compose intrinsically in that order."""
    lower: float
    """Lower limit [rad]."""
    upper: float
    """Upper limit [rad]."""
    ke: float
    """PD stiffness [N·m/rad]."""
    kd: float
    """PD damping [N·m·s/rad]."""
    effort: float
    """Effort (torque) limit [N·m]."""


@dataclasses.dataclass
class Capsule:
    """A capsule collider between two points of the body frame."""

    p0: tuple[float, float, float]
    """First end point (sphere centre) [m]."""
    p1: tuple[float, float, float]
    """Second end point (sphere centre) [m]."""
    radius: float
    """Radius [m]."""


@dataclasses.dataclass
class Box:
    """A box collider in the body frame."""

    center: tuple[float, float, float]
    """Centre [m]."""
    half_extents: tuple[float, float, float]
    """Half sizes along the body axes [m]."""
    quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    """Orientation in the body frame, xyzw."""


@dataclasses.dataclass
class BodySpec:
    """A rigid body and the joint that connects it to its parent."""

    name: str
    parent: str | None
    """Parent body name; ``None`` for the root (connected to the world by the 6-DoF wrist joint)."""
    origin_pos: tuple[float, float, float]
    """Joint frame origin in the parent body frame (at zero joint angles) [m]."""
    origin_quat: tuple[float, float, float, float]
    """Joint frame orientation in the parent body frame, xyzw. The child body frame equals the joint frame."""
    dofs: list[DofSpec]
    """The joint's rotational DoF, applied in order (intrinsic)."""
    capsules: list[Capsule] = dataclasses.field(default_factory=list)
    boxes: list[Box] = dataclasses.field(default_factory=list)
    armature: float = 0.0
    """Joint armature [kg·m²] added to every DoF of this body's joint."""


@dataclasses.dataclass
class Keypoint:
    name: str
    body: str
    offset: tuple[float, float, float]
    """Offset in the body frame [m]."""


@dataclasses.dataclass
class HandSpec:
    """A complete hand description (kinematics, colliders, gains, keypoints, metadata)."""

    name: str
    bodies: list[BodySpec]
    keypoints: list[Keypoint]
    fingertips: list[str]
    """Fingertip body names (force sensing, contact labels), one per finger."""
    density: float = 1000.0
    """Collider density for mass and inertia [kg/m³]."""
    wrist_ke: tuple[float, float] = (2000.0, 50.0)
    """Wrist PD stiffness (translation [N/m], rotation [N·m/rad])."""
    wrist_kd: tuple[float, float] = (80.0, 2.0)
    """Wrist PD damping (translation [N·s/m], rotation [N·m·s/rad])."""
    wrist_effort: tuple[float, float] = (200.0, 20.0)
    """Wrist effort limits (force [N], torque [N·m])."""
    wrist_limits: tuple[float, float] = (2.0, 4.0 * math.pi)
    """Symmetric wrist limits (translation [m], rotation [rad]) — effectively free within the workspace."""
    gravity_compensation: bool = True
    """Hand bodies are gravity-compensated (the arm that carries a real hand is not simulated)."""
    mano_keypoint_map: dict[str, str] | None = None
    """Map from each of MANO's 21 keypoint names to this hand's keypoint name, where one exists."""
    source: str = "procedural"
    notes: str = ""

    # ---- derived views -------------------------------------------------------------------------------
    def body(self, name: str) -> BodySpec:
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(f"hand '{self.name}' has no body '{name}'")

    @property
    def finger_dofs(self) -> list[DofSpec]:
        """Finger DoF in the hand's DoF order (body order, then axis order)."""
        return [d for b in self.bodies if b.parent is not None for d in b.dofs]

    @property
    def dof_names(self) -> list[str]:
        """All DoF names: the six wrist DoF followed by the finger DoF."""
        return list(WRIST_DOF_NAMES) + [d.name for d in self.finger_dofs]

    @property
    def num_finger_dofs(self) -> int:
        return len(self.finger_dofs)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the problem if the spec is inconsistent."""
        names = [b.name for b in self.bodies]
        if len(set(names)) != len(names):
            raise ValueError(f"hand '{self.name}': duplicate body names")
        roots = [b for b in self.bodies if b.parent is None]
        if len(roots) != 1 or self.bodies[0].parent is not None:
            raise ValueError(f"hand '{self.name}': exactly one root body, listed first, is required")
        seen = set()
        for b in self.bodies:
            if b.parent is not None and b.parent not in seen:
                raise ValueError(f"hand '{self.name}': body '{b.name}' listed before its parent '{b.parent}'")
            seen.add(b.name)
            for d in b.dofs:
                if not d.lower < d.upper:
                    raise ValueError(f"hand '{self.name}': DoF '{d.name}' has lower >= upper")
            if b.parent is not None and not b.dofs:
                raise ValueError(f"hand '{self.name}': body '{b.name}' has a joint with no DoF")
        dn = self.dof_names
        if len(set(dn)) != len(dn):
            raise ValueError(f"hand '{self.name}': duplicate DoF names")
        for t in self.fingertips:
            if t not in seen:
                raise ValueError(f"hand '{self.name}': fingertip '{t}' is not a body")
        for k in self.keypoints:
            if k.body not in seen:
                raise ValueError(f"hand '{self.name}': keypoint '{k.name}' on unknown body '{k.body}'")

    def leaf_bodies(self) -> list[str]:
        parents = {b.parent for b in self.bodies}
        return [b.name for b in self.bodies if b.name not in parents]


def frame_from_x(x_dir, up_hint=(0.0, 0.0, 1.0)) -> np.ndarray:
    """xyzw quaternion of a frame whose x axis points along ``x_dir`` and whose z axis is closest to ``up_hint``."""
    x = np.asarray(x_dir, dtype=np.float64)
    x = x / np.linalg.norm(x)
    up = np.asarray(up_hint, dtype=np.float64)
    y = np.cross(up, x)
    if np.linalg.norm(y) < 1e-9:
        y = np.cross((0.0, 1.0, 0.0), x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    return quat_from_matrix(np.stack([x, y, z], axis=1))


# ---- forward kinematics --------------------------------------------------------------------------------
def forward_kinematics(spec: HandSpec, wrist_pos, wrist_quat, finger_q):
    """Body poses of a hand.

    Args:
        spec: the hand.
        wrist_pos: root body position(s) [..., 3] [m].
        wrist_quat: root body orientation(s) [..., 4] xyzw.
        finger_q: finger joint angles [..., D] [rad] in ``spec.finger_dofs`` order.

    Returns:
        (body_pos [..., B, 3], body_quat [..., B, 4]) in world, bodies in ``spec.bodies`` order.
    """
    wrist_pos = np.asarray(wrist_pos, dtype=np.float64)
    wrist_quat = np.asarray(wrist_quat, dtype=np.float64)
    finger_q = np.asarray(finger_q, dtype=np.float64)
    batch = finger_q.shape[:-1]
    index = {b.name: i for i, b in enumerate(spec.bodies)}
    pos = [None] * len(spec.bodies)
    quat = [None] * len(spec.bodies)
    pos[0] = np.broadcast_to(wrist_pos, batch + (3,))
    quat[0] = np.broadcast_to(wrist_quat, batch + (4,))
    k = 0
    for i, b in enumerate(spec.bodies):
        if b.parent is None:
            continue
        p = index[b.parent]
        rp = quat_to_matrix(quat[p])
        pos[i] = pos[p] + np.einsum("...ij,j->...i", rp, np.asarray(b.origin_pos))
        q = quat_mul(quat[p], np.broadcast_to(np.asarray(b.origin_quat, dtype=np.float64), batch + (4,)))
        for d in b.dofs:
            q = quat_mul(q, quat_from_axis_angle(d.axis, finger_q[..., k]))
            k += 1
        quat[i] = q
    return np.stack(pos, axis=-2), np.stack(quat, axis=-2)


def keypoint_positions(spec: HandSpec, wrist_pos, wrist_quat, finger_q) -> np.ndarray:
    """World positions of the spec's keypoints [..., K, 3] [m]."""
    bp, bq = forward_kinematics(spec, wrist_pos, wrist_quat, finger_q)
    index = {b.name: i for i, b in enumerate(spec.bodies)}
    out = []
    for kp in spec.keypoints:
        i = index[kp.body]
        out.append(bp[..., i, :] + np.einsum("...ij,j->...i", quat_to_matrix(bq[..., i, :]), np.asarray(kp.offset)))
    return np.stack(out, axis=-2)


# ---- mass properties --------------------------------------------------------------------------------------
def capsule_mass_properties(c: Capsule, density: float):
    """(mass [kg], centre [3], inertia about centre [3, 3]) of a solid capsule."""
    p0 = np.asarray(c.p0, dtype=np.float64)
    p1 = np.asarray(c.p1, dtype=np.float64)
    r = c.radius
    h = float(np.linalg.norm(p1 - p0))
    m_cyl = density * math.pi * r * r * h
    m_hem = density * 2.0 / 3.0 * math.pi * r**3  # each hemisphere
    mass = m_cyl + 2 * m_hem
    # inertia about the capsule centre, axis along local z
    i_axial = m_cyl * r * r / 2 + 2 * m_hem * 2 * r * r / 5
    i_perp = (
        m_cyl * (r * r / 4 + h * h / 12)
        + 2 * m_hem * (2 * r * r / 5 + h * h / 4 + 3 * h * r / 8)
    )
    local = np.diag([i_perp, i_perp, i_axial])
    if h > 1e-12:
        axis = (p1 - p0) / h
        rot = quat_to_matrix(frame_from_x(axis))  # x along axis
        rot = rot[:, [1, 2, 0]]  # local z along axis
    else:
        rot = np.eye(3)
    return mass, 0.5 * (p0 + p1), rot @ local @ rot.T


def box_mass_properties(b: Box, density: float):
    hx, hy, hz = b.half_extents
    mass = density * 8 * hx * hy * hz
    local = np.diag([(hy * hy + hz * hz), (hx * hx + hz * hz), (hx * hx + hy * hy)]) * mass / 3.0
    rot = quat_to_matrix(b.quat)
    return mass, np.asarray(b.center, dtype=np.float64), rot @ local @ rot.T


def body_mass_properties(body: BodySpec, density: float):
    """(mass, com [3], inertia about com [3, 3]) of a body from its colliders (overlaps counted twice)."""
    parts = [capsule_mass_properties(c, density) for c in body.capsules]
    parts += [box_mass_properties(b, density) for b in body.boxes]
    if not parts:
        raise ValueError(f"body '{body.name}' has no colliders to take its mass from")
    mass = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in parts:
        d = c - com
        inertia += i + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def flexion_mask(spec: HandSpec) -> np.ndarray:
    """[D] bool: the finger DoF a squeeze closes (positive angle = flexion).

    Hands whose DoF names mark flexion (MANO topology: ``*_flex``) use the names. Otherwise the flexion DoF are
    those about the hand's most common joint axis (child frame): every finger of a robot hand has two or three
    flexion joints about one axis and at most one abduction/rotation joint (Allegro and Shadow: +y).
    """
    dofs = spec.finger_dofs
    named = np.array([d.name.endswith("_flex") for d in dofs], dtype=bool)
    if named.any():
        return named
    axes = [tuple(round(float(a), 3) for a in d.axis) for d in dofs]
    common = max(set(axes), key=axes.count)
    return np.array([a == common for a in axes], dtype=bool)
