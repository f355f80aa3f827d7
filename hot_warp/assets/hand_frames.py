"""Derive hot_warp's hand frame convention for an imported hand from its kinematics and geometry.

Grasp synthesis, the hold test and the meta-skills read a hand through the convention of
:mod:`hot_warp.assets.hand_spec`: the root's -z is the palm normal and its +x points to the fingers; every
finger body has x along its bone (distal), its flexion axis along +y with positive angles flexing, and z
dorsal (its -z side is where contact candidates go); a capsule's ``p1`` is its distal end. A file's link
frames follow no such rule, so :func:`derive_hand_frames` computes, in the tree's zero pose (q = 0 clipped
to the limits, the open pose the skills start from):

* **fingers**: the chains below the root; each one's tip is its farthest leaf's collider point farthest
  along the leaf's bone. With three or more fingers the **thumb** is the chain whose base-to-tip direction
  agrees least with the others'.
* **root +x**: the mean base-to-tip direction of the non-thumb fingers.
* **palm normal** (root -z): the direction, perpendicular to +x, in which the non-thumb fingertips move
  from the open pose to the mid-range pose (fingers flex into the palm, and flexion ranges are the long
  side of every finger joint's range); or ``palm_normal`` given by the user, checked to be at least 45°
  from +x. No clear curl and no ``palm_normal``: an error asks for it.
* **finger body frames**: x the bone (origin to the mean child origin, or to the tip for a fingertip);
  the flexion DoF is the joint axis within 30° of perpendicular to the bone and within 45° of the
  finger's lateral direction (palm normal × bone; not for the thumb, nor where the bone is along the palm
  normal) closest to it; y = that axis (signed so that positive angles flex, by
  the range's long side; a DoF whose long side is negative has its sign flipped: axis and limits negated),
  x re-orthogonalised to it, z = x × y. A body without such a DoF (a base rotating about its bone) keeps
  x = bone and takes y from the flexion axis of the next flexing body down its finger (at the open pose),
  else z from the palm's dorsal direction.

The result is a rotation per link (columns: the new axes in the file's link frame) that
:func:`hot_warp.assets.import_hand.reframe_links` applies, the DoF to flip, and one report line per
derived item.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..rotations import quat_from_axis_angle, quat_to_matrix
from .errors import AssetError
from .hand_spec import Box, Capsule

CURL_MIN_FRACTION = 0.2
"""Smallest share of the fingertips' open -> mid-range motion that must lie off the finger direction for
the palm normal to count as derived (below: ambiguous, ``palm_normal`` required)."""
FLEX_MIN_SIN = math.sin(math.radians(60.0))
"""A joint axis is a flexion candidate when it is within 30° of perpendicular to its bone."""
FLEX_MIN_LATERAL = math.cos(math.radians(45.0))
"""... and within 45° of the finger's lateral direction (palm normal × bone), where that is defined."""
PALM_NORMAL_MIN_ANGLE = math.radians(45.0)
"""A user's palm normal must be at least this far from the derived finger direction [rad]."""


@dataclasses.dataclass
class HandFrames:
    """What :func:`derive_hand_frames` derived for a tree of links."""

    frames: dict[str, np.ndarray]
    """Link name -> rotation [3, 3]: the new body axes (columns) in the file's link frame."""
    flipped: list[str]
    """Names of the DoF whose sign is flipped (axis and limits negated) so that positive angles flex."""
    flexion: list[str]
    """Names of the DoF that become +y flexion axes."""
    palm_normal: np.ndarray
    """Palm normal (out of the palm, the new root -z) in the file's root frame."""
    finger_dir: np.ndarray
    """Finger direction (the new root +x) in the file's root frame."""
    thumb: str | None
    """First link of the thumb chain, if one was identified."""
    report: list[str]
    """One line per derived item."""


def _rot(axis, angle: float) -> np.ndarray:
    return quat_to_matrix(quat_from_axis_angle(np.asarray(axis, dtype=np.float64), float(angle)))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _fk(links, q) -> tuple[dict, dict]:
    """Link origins and rotations in the root frame for DoF values ``q[(link, k)]`` [rad]."""
    pos, rot = {}, {}
    for lk in links:
        if lk.parent is None:
            pos[lk.name], rot[lk.name] = np.zeros(3), np.eye(3)
            continue
        rp = rot[lk.parent]
        r = rp @ quat_to_matrix(np.asarray(lk.quat, dtype=np.float64))
        for k, d in enumerate(lk.dofs):
            r = r @ _rot(d.axis, q[(lk.name, k)])
        pos[lk.name] = pos[lk.parent] + rp @ np.asarray(lk.pos, dtype=np.float64)
        rot[lk.name] = r
    return pos, rot


def _collider_points(lk) -> list[np.ndarray]:
    """Collider centres of a link in its frame [m]."""
    return [0.5 * (np.asarray(c.p0) + np.asarray(c.p1)) for c in lk.capsules] + [np.asarray(b.center) for b in lk.boxes]


def support_point(capsules: list[Capsule], boxes: list[Box], direction) -> np.ndarray:
    """The collider point farthest along ``direction`` (body frame) [m]."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    best, best_s = None, -np.inf
    for c in capsules:
        for e in (np.asarray(c.p0), np.asarray(c.p1)):
            pt = e + c.radius * d
            if pt @ d > best_s:
                best, best_s = pt, pt @ d
    for b in boxes:
        r = quat_to_matrix(np.asarray(b.quat, dtype=np.float64))
        pt = np.asarray(b.center) + r @ (np.sign(r.T @ d) * np.asarray(b.half_extents))
        if pt @ d > best_s:
            best, best_s = pt, pt @ d
    return best


def _support(lk, d) -> np.ndarray:
    """The link's collider point farthest along ``d`` (link frame) [m]."""
    return support_point(lk.capsules, lk.boxes, d)


def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(x):+.3f}" for x in v) + ")"


def derive_hand_frames(links, palm_normal=None, path: str = "<hand>") -> HandFrames:
    """Body frames in hot_warp's convention for a tree of links (module doc for the rules).

    Args:
        links: the tree in the file's frames, parents before children, no fixed links, every link with a
            collider (:class:`~hot_warp.assets.import_hand.LinkDesc`).
        palm_normal: optional direction out of the palm [3] in the file's root frame (overrides the curl).
        path: the file, for error messages.

    Returns:
        The frames, the DoF to flip and the report.

    Raises:
        AssetError: no finger, or no palm normal derivable and none given (or one too close to the fingers).
    """
    by_name = {lk.name: lk for lk in links}
    root = links[0].name
    children: dict[str, list[str]] = {lk.name: [] for lk in links}
    for lk in links[1:]:
        children[lk.parent].append(lk.name)
    q_open, q_mid, clipped = {}, {}, []
    for lk in links[1:]:
        for k, d in enumerate(lk.dofs):
            q_open[(lk.name, k)] = min(max(0.0, d.lower), d.upper)
            q_mid[(lk.name, k)] = 0.5 * (d.lower + d.upper)
            if q_open[(lk.name, k)] != 0.0:
                clipped.append(d.name)
    pos, rot = _fk(links, q_open)
    pos_mid, rot_mid = _fk(links, q_mid)

    def bone_local(name: str) -> np.ndarray:
        """Bone vector of a link in its own frame (origin -> children, or -> its colliders for a leaf) [m]."""
        lk = by_name[name]
        kids = [np.asarray(by_name[c].pos, dtype=np.float64) for c in children[name]]  # in the moving body frame
        if kids:
            v = np.mean(kids, axis=0)
            return v if np.linalg.norm(v) >= 1e-3 else max(kids, key=np.linalg.norm)
        pts = _collider_points(lk)
        v = np.mean(pts, axis=0) if pts else np.zeros(3)
        if np.linalg.norm(v) > 1e-3:
            return _support(lk, v)
        return np.zeros(3)

    # ---- fingers, tips, thumb -------------------------------------------------------------------------
    def leaves(name: str) -> list[str]:
        return [name] if not children[name] else [x for c in children[name] for x in leaves(c)]

    def tip_world(leaf: str, p, r) -> np.ndarray:
        lk = by_name[leaf]
        b = bone_local(leaf)
        if np.linalg.norm(b) < 1e-3:  # a tip with colliders at its origin: along the parent's bone
            b = r[leaf].T @ (p[leaf] - p[lk.parent]) if lk.parent != root else r[leaf].T @ p[leaf]
        return p[leaf] + r[leaf] @ _support(lk, b)

    fingers = [c for c in children[root]]
    if not fingers:
        raise AssetError(f"{path}: the hand has no fingers")
    tips, bases = {}, {}
    for f in fingers:
        cand = leaves(f)
        far = max(cand, key=lambda lf: float(np.linalg.norm(tip_world(lf, pos, rot) - pos[f])))
        tips[f] = far
        bases[f] = pos[f]
    tip_open = {f: tip_world(tips[f], pos, rot) for f in fingers}
    tip_mid = {f: tip_world(tips[f], pos_mid, rot_mid) for f in fingers}
    thumb = None
    if len(fingers) >= 3:
        dirs = {f: _unit(tip_open[f] - bases[f]) for f in fingers}
        agree = {f: np.mean([dirs[f] @ dirs[g] for g in fingers if g != f]) for f in fingers}
        thumb = min(fingers, key=lambda f: agree[f])
    others = [f for f in fingers if f != thumb]
    root_pts = _collider_points(by_name[root])
    palm_c = np.mean(root_pts, axis=0) if root_pts else np.zeros(3)
    x = _unit(np.mean([_unit(tip_open[f] - bases[f]) for f in others], axis=0))
    report = [f"finger direction (root +x): {_fmt(x)} in the file's root frame, the mean base-to-tip direction of "
              f"the {'non-thumb ' if thumb else ''}fingers"]

    # ---- palm normal ----------------------------------------------------------------------------------
    if palm_normal is not None:
        n = _unit(palm_normal)
        if math.acos(min(1.0, abs(float(n @ x)))) < PALM_NORMAL_MIN_ANGLE:
            raise AssetError(f"{path}: --palm-normal {_fmt(n)} is within 45 deg of the finger direction {_fmt(x)}")
        n = _unit(n - (n @ x) * x)
        report.append(f"palm normal (root -z): {_fmt(n)} in the file's root frame, as given (made perpendicular to +x)")
    else:
        moves = [tip_mid[f] - tip_open[f] for f in others]
        curl = np.mean(moves, axis=0)
        curl_perp = curl - (curl @ x) * x
        scale = float(np.mean([np.linalg.norm(m) for m in moves]))
        if scale < 1e-3 or np.linalg.norm(curl_perp) < CURL_MIN_FRACTION * scale:
            raise AssetError(f"{path}: cannot derive the palm normal (the fingers do not curl to one side between "
                             "their open and mid-range poses): give --palm-normal X,Y,Z (out of the palm, file's root frame)")
        n = -_unit(curl_perp)
        report.append(f"palm normal (root -z): {_fmt(n)} in the file's root frame, opposite to the fingers' curl "
                      f"(open -> mid-range pose, {1000 * np.linalg.norm(curl_perp):.0f} mm off the finger direction)")
    palmar = -n
    z0 = -palmar  # dorsal
    y0 = np.cross(z0, x)
    frames = {root: np.stack([x, y0, z0], axis=1)}
    frames_world = {root: frames[root]}
    if thumb is not None:
        side = float((tip_open[thumb] - palm_c) @ y0)
        hand = "right hand: thumb on +y" if side > 0 else "left hand: thumb on -y"
        report.append(f"thumb: the chain from '{thumb}' (its direction agrees least with the other fingers'; {hand})")
    report.append(f"fingertips: {', '.join(tips[f] for f in fingers)} (tip keypoint: the collider point farthest along the bone)")

    # ---- finger body frames --------------------------------------------------------------------------
    flipped, flexion, turned = [], [], []
    bones: dict[str, np.ndarray] = {}
    finger_of = {root: None}
    for lk in links[1:]:
        finger_of[lk.name] = lk.name if lk.parent == root else finger_of[lk.parent]
    flex_y: dict[str, np.ndarray] = {}
    for lk in links[1:]:
        r = rot[lk.name]
        bone = r @ bone_local(lk.name)
        if np.linalg.norm(bone) < 1e-3:
            bone = bones.get(lk.parent, x)
        b = bones[lk.name] = _unit(bone)
        lateral = np.cross(palmar, b)
        best, score = None, -1.0
        for k, d in enumerate(lk.dofs):
            a = _unit(r @ np.asarray(d.axis, dtype=np.float64))
            if np.linalg.norm(a - (a @ b) * b) < FLEX_MIN_SIN:
                continue
            if finger_of[lk.name] != thumb and np.linalg.norm(lateral) > 0.3:
                s = abs(float(a @ _unit(lateral)))
                if s < FLEX_MIN_LATERAL:
                    continue  # about the palm normal: abduction
            else:
                s = float(np.linalg.norm(a - (a @ b) * b))
            if s > score:
                best, score = k, s
        if best is not None:
            d = lk.dofs[best]
            sign = -1.0 if d.lower + d.upper < -1e-6 else 1.0
            if sign < 0:
                flipped.append(d.name)
            flexion.append(d.name)
            flex_y[lk.name] = sign * _unit(r @ np.asarray(d.axis, dtype=np.float64))

    def downstream_flex(name: str) -> np.ndarray | None:
        """The flexion axis of the nearest descendant on the way to the farthest tip (root frame)."""
        while children[name]:
            name = max(children[name], key=lambda c: max(np.linalg.norm(pos[lf] - pos[c]) for lf in leaves(c)))
            if name in flex_y:
                return flex_y[name]
        return None

    inherited = []
    for lk in links[1:]:
        b = bones[lk.name]
        if lk.name in flex_y:
            yv = flex_y[lk.name]
            xv = _unit(b - (b @ yv) * yv)
            zv = np.cross(xv, yv)
        else:
            xv = b
            yd = downstream_flex(lk.name)
            if yd is not None and np.linalg.norm(yd - (yd @ b) * b) > 0.3:
                yv = _unit(yd - (yd @ b) * b)
                zv = np.cross(xv, yv)
                inherited.append(lk.name)
            else:
                zv = z0 - (z0 @ b) * b
                if np.linalg.norm(zv) < 0.1:
                    zv = frames_world[lk.parent][:, 2] - (frames_world[lk.parent][:, 2] @ b) * b
                zv = _unit(zv)
                yv = np.cross(zv, xv)
        world = np.stack([xv, yv, zv], axis=1)
        frames_world[lk.name] = world
        frames[lk.name] = rot[lk.name].T @ world
        turned.append((math.degrees(math.acos(np.clip((np.trace(frames[lk.name]) - 1.0) / 2.0, -1.0, 1.0))), lk.name))
    n_dofs = sum(len(lk.dofs) for lk in links[1:])
    report.append(f"flexion DoF (+y of their bodies, positive flexes): {len(flexion)} of {n_dofs}: {', '.join(flexion)}")
    if flipped:
        report.append(f"sign flipped so that positive flexes (axis and limits negated): {', '.join(flipped)}")
    worst = max(turned) if turned else (0.0, root)
    report.append(f"body frames: x along the bone, y the flexion axis, z dorsal ({len(inherited)} bodies without a flexion "
                  f"DoF take y from the next flexion axis down their finger); the largest turn from the file's link "
                  f"frame is {worst[0]:.0f} deg ('{worst[1]}')")
    report.append("contact candidates: on the -z (palmar) side of every finger collider, fingertip caps at the "
                  "distal end of each capsule")
    report.append("open pose: q = 0 clipped to the limits" + (f" ({len(clipped)} DoF clipped: {', '.join(clipped)})" if clipped else ""))
    return HandFrames(frames, flipped, flexion, n, x, thumb, report)
