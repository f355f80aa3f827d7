"""The MANO-topology hand: topology, DoF, anthropometrics of the zero pose, mass, and PD hold in simulation."""

import numpy as np
import pytest

from hot_warp.assets.hand_spec import body_mass_properties
from hot_warp.assets.library import hand_usd_path, load_hand_spec
from hot_warp.assets.mano_hand import anthropometrics, build_mano_spec
from hot_warp.constants import MANO_KEYPOINT_NAMES

# (low, high) in metres: ANSUR II 5th female – 95th male percentiles and Buryanov & Kotiuk 2010 (docs/assets.md)
RANGES = {
    "hand_length": (0.165, 0.207),
    "palm_length": (0.080, 0.105),
    "palm_width_mcp": (0.055, 0.075),
    "hand_breadth": (0.070, 0.097),
    "index_length": (0.070, 0.090),
    "middle_length": (0.078, 0.099),
    "ring_length": (0.073, 0.094),
    "pinky_length": (0.058, 0.077),
    "thumb_length": (0.050, 0.068),
}


def test_topology_and_dofs():
    spec = build_mano_spec()
    assert len(spec.bodies) == 16 and spec.num_finger_dofs == 45 and len(spec.dof_names) == 51
    assert [k.name for k in spec.keypoints] == list(MANO_KEYPOINT_NAMES)
    assert sorted(spec.fingertips) == sorted(spec.leaf_bodies()) and len(spec.fingertips) == 5
    assert all(len(b.dofs) == 3 for b in spec.bodies[1:])
    # the committed asset is this spec
    assert load_hand_spec("mano").dof_names == spec.dof_names


@pytest.mark.parametrize("name", sorted(RANGES))
def test_zero_pose_anthropometrics(name):
    lo, hi = RANGES[name]
    assert lo <= anthropometrics()[name] <= hi


def test_zero_pose_finger_order_and_flexion_direction():
    from hot_warp.assets.hand_spec import keypoint_positions

    spec = build_mano_spec()
    z = np.zeros(spec.num_finger_dofs)
    kp0 = keypoint_positions(spec, np.zeros(3), [0, 0, 0, 1.0], z)
    idx = {n: i for i, n in enumerate(MANO_KEYPOINT_NAMES)}
    # fingers point along +x, the thumb is on +y, index → pinky run from +y to -y
    assert all(kp0[idx[f + "_tip"], 0] > 0.12 for f in ("index", "middle", "ring", "pinky"))
    assert kp0[idx["index1"], 1] > kp0[idx["middle1"], 1] > kp0[idx["ring1"], 1] > kp0[idx["pinky1"], 1]
    assert kp0[idx["thumb_tip"], 1] > 0.05
    # positive flexion curls the fingers towards the palm (-z)
    flex = np.array([d.upper if d.name.endswith("_flex") else 0.0 for d in spec.finger_dofs]) * 0.5
    kp1 = keypoint_positions(spec, np.zeros(3), [0, 0, 0, 1.0], flex)
    assert kp1[idx["index_tip"], 2] < kp0[idx["index_tip"], 2] - 0.03


def test_mass_and_inertia_sane():
    spec = build_mano_spec()
    total = 0.0
    for b in spec.bodies:
        m, com, inertia = body_mass_properties(b, spec.density)
        ev = np.linalg.eigvalsh(inertia)
        assert m > 0 and ev.min() > 0
        assert ev[0] + ev[1] >= ev[2] * (1 - 1e-6)  # triangle inequality of principal moments
        total += m
    assert 0.25 < total < 0.6  # an adult hand (without forearm) weighs about 0.4 kg


def test_pd_holds_pose_in_simulation():
    import newton
    from newton.solvers import SolverMuJoCo

    spec = load_hand_spec("mano")
    b = newton.ModelBuilder()
    SolverMuJoCo.register_custom_attributes(b)
    b.add_usd(hand_usd_path("mano"), enable_self_collisions=False)
    model = b.finalize(device="cpu")
    lo = np.array([d.lower for d in spec.finger_dofs])
    hi = np.array([d.upper for d in spec.finger_dofs])
    rng = np.random.default_rng(0)
    pose = np.concatenate([[0.1, -0.05, 0.3, 0.3, -0.2, 0.5], lo + rng.uniform(0.2, 0.8, lo.shape) * (hi - lo)]).astype(np.float32)
    state0, state1, control = model.state(), model.state(), model.control()
    state0.joint_q.assign(pose)
    newton.eval_fk(model, state0.joint_q, state0.joint_qd, state0)
    control.joint_target_q.assign(pose)
    solver = SolverMuJoCo(model, solver="newton", integrator="implicitfast", cone="elliptic", impratio=10, iterations=50)
    for _ in range(120):
        solver.step(state0, state1, control, None, 1.0 / 120.0)
        state0, state1 = state1, state0
    q = state0.joint_q.numpy()
    assert np.abs(q - pose).max() < 0.02
    # a new target makes it move: the hold is the PD's doing, not a frozen system
    target = pose.copy()
    target[6:] = lo + 0.5 * (hi - lo)
    control.joint_target_q.assign(target)
    for _ in range(120):
        solver.step(state0, state1, control, None, 1.0 / 120.0)
        state0, state1 = state1, state0
    q2 = state0.joint_q.numpy()
    assert np.abs(q2[6:] - target[6:]).max() < 0.05 and np.abs(q2[6:] - pose[6:]).max() > 0.2
