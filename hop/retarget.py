"""Retargeting a MANO-topology hand's motion to another hand by fingertip and keypoint matching.

Per frame, a damped Gauss-Newton (Levenberg-Marquardt) search over the target hand's wrist pose and finger joint
angles minimises

    Σ_k w_k |kp_k(x) − target_k|²  +  λ_p |Δp|²  +  λ_r |Δθ|²  +  λ_s |x − x_prev|²

where kp_k are the hand's keypoints that the MANO keypoint map pairs with MANO keypoints (fingertips weighted
:attr:`RetargetConfig.tip_weight`, joints :attr:`RetargetConfig.joint_weight`, the wrist left out: hands put their
root at different places, e.g. Allegro's at its mounting flange), Δp / Δθ the wrist's offset from its prior (the
MANO wrist pose composed with the rest-pose alignment of the two hands) and x_prev the previous frame's solution,
which also starts the search (warm start). Finger angles stay within their limits (projected steps); the Jacobian
is a forward difference evaluated for all variables in one batched forward-kinematics call.

Both hands follow hot_warp's wrist frame (x towards the fingers, y towards the thumb, z dorsal), so the rest-pose
alignment is a translation only: the weighted mean offset of the paired keypoints with all fingers at zero.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hot_warp.rotations import quat_from_rotvec, quat_mul, quat_rotate

from .skills import hand_geometry


@dataclasses.dataclass
class RetargetConfig:
    """Weights and iteration limits of the per-frame keypoint matching (lengths [m], angles [rad])."""

    tip_weight: float = 1.0
    """Weight of a fingertip keypoint's squared distance [1/m² · m²]."""
    joint_weight: float = 0.1
    """Weight of a finger joint keypoint's squared distance (keeps the finger's shape human-like)."""
    wrist_pos_weight: float = 0.05
    """λ_p: weight of the wrist's squared offset from its prior [m²/m²]: a 1 cm shift costs like 2.2 mm of tip error."""
    wrist_rot_weight: float = 5e-4
    """λ_r: weight of the wrist's squared rotation from its prior [m²/rad²]: 10° costs like 3.9 mm of tip error."""
    smooth_weight: float = 1e-4
    """λ_s: weight of the squared change from the previous frame's solution (0.1 rad costs like 1 mm)."""
    iterations_first: int = 100
    """Iteration limit of the first frame (started from the prior with the fingers at zero, clipped to limits)."""
    iterations: int = 25
    """Iteration limit of every later frame (warm-started from the previous one)."""
    tolerance: float = 1e-4
    """Stop when an accepted step lowers the cost by less than this share of it."""
    eps: float = 1e-6
    """Forward-difference step of the Jacobian [m or rad]."""


def keypoint_pairs(spec, mano_spec, keypoint_map: dict | None = None) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The keypoints of ``spec`` matched to keypoints of the MANO-topology ``mano_spec``.

    Args:
        spec: the target hand.
        mano_spec: the MANO-topology source hand (keypoints named as MANO's 21).
        keypoint_map: MANO keypoint name -> ``spec`` keypoint name; default ``spec.mano_keypoint_map``.

    Returns:
        (hand keypoint indices [M], MANO keypoint indices [M], MANO names [M]), the wrist left out.

    Raises:
        ValueError: no map, a name that is not a keypoint, or no fingertip in the map.
    """
    mapping = keypoint_map if keypoint_map is not None else spec.mano_keypoint_map
    if not mapping:
        raise ValueError(f"hand '{spec.name}' has no MANO keypoint map (its metadata's mano_keypoint_map): pass --keypoint-map FILE.json "
                         "mapping MANO keypoint names (index_tip, thumb3, ...) to the hand's keypoint names")
    names = [k.name for k in spec.keypoints]
    mano_names = [k.name for k in mano_spec.keypoints]
    hand_idx, mano_idx, used = [], [], []
    for mano_name, name in mapping.items():
        if mano_name not in mano_names:
            raise ValueError(f"keypoint map: '{mano_name}' is not a MANO keypoint ({', '.join(mano_names)})")
        if name not in names:
            raise ValueError(f"keypoint map: '{name}' (for '{mano_name}') is not a keypoint of hand '{spec.name}' ({', '.join(names)})")
        if mano_name == "wrist":
            continue
        hand_idx.append(names.index(name))
        mano_idx.append(mano_names.index(mano_name))
        used.append(mano_name)
    if not any(n.endswith("_tip") for n in used):
        raise ValueError(f"keypoint map of hand '{spec.name}' pairs no fingertip (MANO names *_tip): nothing to retarget to")
    return np.array(hand_idx, dtype=np.int64), np.array(mano_idx, dtype=np.int64), used


def rest_alignment(spec, mano_spec, hand_idx, mano_idx, weights) -> np.ndarray:
    """[3] the target hand's wrist position in the MANO hand's wrist frame that best overlays the paired keypoints
    with every finger at zero (weighted mean offset [m])."""
    eye = np.array([0.0, 0.0, 0.0, 1.0])
    kp = hand_geometry(spec).keypoints_of(np.zeros(3), eye, np.zeros(spec.num_finger_dofs))[hand_idx]
    mk = hand_geometry(mano_spec).keypoints_of(np.zeros(3), eye, np.zeros(mano_spec.num_finger_dofs))[mano_idx]
    w = np.asarray(weights, dtype=np.float64)[:, None]
    return np.sum(w * (mk - kp), axis=0) / np.sum(w)


def retarget(spec, targets, hand_idx, weights, prior_pos, prior_quat, cfg: RetargetConfig | None = None) -> dict:
    """Match the keypoints ``hand_idx`` of ``spec`` to ``targets``, frame by frame, warm-started.

    Args:
        spec: the target hand.
        targets: [T, M, 3] world positions [m] the keypoints should reach.
        hand_idx: [M] keypoint indices of ``spec``.
        weights: [M] weights of the keypoints' squared distances.
        prior_pos: [T, 3] prior wrist positions [m].
        prior_quat: [T, 4] prior wrist orientations (xyzw).
        cfg: weights and iteration limits.

    Returns:
        ``wrist_pos`` [T, 3], ``wrist_quat`` [T, 4], ``finger_q`` [T, D] [rad], ``residual`` [T, M] (distance of
        each keypoint to its target [m]), ``wrist_offset`` [T] (distance from the prior wrist position [m]) and
        ``iterations`` [T].
    """
    cfg = cfg or RetargetConfig()
    hg = hand_geometry(spec)
    targets = np.asarray(targets, dtype=np.float64)
    prior_pos = np.asarray(prior_pos, dtype=np.float64)
    prior_quat = np.asarray(prior_quat, dtype=np.float64)
    n, d = len(targets), spec.num_finger_dofs
    nx = 6 + d
    lo = np.concatenate([np.full(6, -np.inf), hg.q_lower])
    hi = np.concatenate([np.full(6, np.inf), hg.q_upper])
    sw = np.sqrt(np.asarray(weights, dtype=np.float64))[:, None]
    reg = np.sqrt(np.concatenate([np.full(3, cfg.wrist_pos_weight), np.full(3, cfg.wrist_rot_weight), np.zeros(d)]))
    smooth = np.sqrt(cfg.smooth_weight)
    out_q = np.zeros((n, d))
    out_p = np.zeros((n, 3))
    out_r = np.zeros((n, 4))
    resid = np.zeros((n, len(hand_idx)))
    iters = np.zeros(n, dtype=np.int64)
    x = np.clip(np.zeros(nx), lo, hi)
    eye = np.eye(nx)

    def keypoints(xs, t):
        xs = np.atleast_2d(xs)
        wp = prior_pos[t] + xs[:, :3]
        wq = quat_mul(quat_from_rotvec(xs[:, 3:6]), prior_quat[t])
        return hg.keypoints_of(wp, wq, xs[:, 6:])[:, hand_idx]

    def residuals(kp, xs, t, x_prev):
        r = [(sw * (kp - targets[t])).reshape(len(xs), -1), xs * reg]
        if x_prev is not None:
            r.append(smooth * (xs - x_prev))
        return np.concatenate(r, axis=1)

    for t in range(n):
        x_prev = x.copy() if t > 0 else None
        mu = 1e-3
        r = residuals(keypoints(x, t), x[None], t, x_prev)[0]
        cost = float(r @ r)
        k = 0
        for k in range(1, (cfg.iterations_first if t == 0 else cfg.iterations) + 1):
            xs = np.concatenate([x[None], x[None] + cfg.eps * eye])
            rs = residuals(keypoints(xs, t), xs, t, x_prev)
            jac = (rs[1:] - rs[0]).T / cfg.eps  # [R, nx]
            jtj, jtr = jac.T @ jac, jac.T @ rs[0]
            improved = False
            for _ in range(8):
                step = np.linalg.solve(jtj + mu * np.diag(np.diag(jtj) + 1e-9), -jtr)
                x_new = np.clip(x + step, lo, hi)
                r_new = residuals(keypoints(x_new, t), x_new[None], t, x_prev)[0]
                c_new = float(r_new @ r_new)
                if c_new < cost:
                    improved = True
                    mu = max(mu / 3.0, 1e-9)
                    break
                mu *= 4.0
            if not improved:
                break
            gain = cost - c_new
            x, cost = x_new, c_new
            if gain < cfg.tolerance * cost:
                break
        iters[t] = k
        out_p[t] = prior_pos[t] + x[:3]
        out_r[t] = quat_mul(quat_from_rotvec(x[3:6]), prior_quat[t])
        out_q[t] = x[6:]
        resid[t] = np.linalg.norm(keypoints(x, t)[0] - targets[t], axis=-1)
    return {"wrist_pos": out_p, "wrist_quat": out_r, "finger_q": out_q, "residual": resid,
            "wrist_offset": np.linalg.norm(out_p - prior_pos, axis=-1), "iterations": iters}


def retarget_from_mano(spec, mano_spec, mano_wrist_pos, mano_wrist_quat, mano_finger_q, keypoint_map: dict | None = None,
                       cfg: RetargetConfig | None = None) -> dict:
    """Retarget a MANO-topology hand's motion to ``spec`` (see the module docstring).

    Args:
        spec: the target hand.
        mano_spec: the MANO-topology source hand.
        mano_wrist_pos: [T, 3] source wrist positions [m].
        mano_wrist_quat: [T, 4] source wrist orientations (xyzw).
        mano_finger_q: [T, 45] source finger angles [rad].
        keypoint_map: MANO keypoint name -> ``spec`` keypoint name (default ``spec.mano_keypoint_map``).
        cfg: weights and iteration limits.

    Returns:
        :func:`retarget`'s dict plus ``names`` (the paired MANO keypoints) and ``alignment`` [3] (the rest-pose
        wrist offset in the MANO wrist frame [m]).
    """
    cfg = cfg or RetargetConfig()
    hand_idx, mano_idx, names = keypoint_pairs(spec, mano_spec, keypoint_map)
    weights = np.array([cfg.tip_weight if nm.endswith("_tip") else cfg.joint_weight for nm in names])
    offset = rest_alignment(spec, mano_spec, hand_idx, mano_idx, weights)
    mano_wrist_pos = np.asarray(mano_wrist_pos, dtype=np.float64)
    mano_wrist_quat = np.asarray(mano_wrist_quat, dtype=np.float64)
    targets = hand_geometry(mano_spec).keypoints_of(mano_wrist_pos, mano_wrist_quat, mano_finger_q)[:, mano_idx]
    prior_pos = mano_wrist_pos + quat_rotate(mano_wrist_quat, offset)
    out = retarget(spec, targets, hand_idx, weights, prior_pos, mano_wrist_quat, cfg)
    out.update(names=names, alignment=offset)
    return out
