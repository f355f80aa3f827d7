"""Allegro and Shadow hand assets (and the MANO hand's USD joint frames) loaded in Newton.

Checks per hand: the spec validates; the written USD loads with the documented DoF count and Newton's DoF
order is the spec's; limits equal the spec's; masses, inertias and colliders are sane; numpy forward
kinematics agrees with ``newton.eval_fk`` for a random in-limit pose (this checks every USD joint frame);
the robot hands hold a non-trivial pose under PD for 1 s in the air and move to a new target.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

wp = pytest.importorskip("warp")
newton = pytest.importorskip("newton")

from hot_warp.assets.allegro_hand import build_allegro_spec  # noqa: E402
from hot_warp.assets.hand_spec import body_mass_properties, forward_kinematics  # noqa: E402
from hot_warp.rotations import quat_from_euler_xyz  # noqa: E402
from hot_warp.assets.hand_usd import write_hand_usd  # noqa: E402
from hot_warp.assets.mano_hand import build_mano_spec  # noqa: E402
from hot_warp.assets.shadow_hand import build_shadow_spec  # noqa: E402
from hot_warp.constants import ASSETS_DIR, MANO_KEYPOINT_NAMES, PHYSICS_HZ  # noqa: E402

wp.config.quiet = True

HANDS = {
    # name: (builder, finger DoF, total mass range [kg])
    "allegro": (build_allegro_spec, 16, (1.0, 1.2)),
    "shadow": (build_shadow_spec, 22, (0.6, 0.8)),
    "mano": (build_mano_spec, 45, (0.2, 0.8)),
}
ROBOT_HANDS = ("allegro", "shadow")


def _load(usd_path: str):
    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.add_usd(usd_path, enable_self_collisions=False)
    return b, b.finalize(device="cpu")


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    """name -> (spec, builder, model), the USD written to a temporary directory."""
    out = str(tmp_path_factory.mktemp("hands"))
    cache = {}

    def get(name: str):
        if name not in cache:
            spec = HANDS[name][0]()
            b, model = _load(write_hand_usd(spec, out))
            cache[name] = (spec, b, model)
        return cache[name]

    return get


def _limits(spec):
    fd = spec.finger_dofs
    return np.array([d.lower for d in fd]), np.array([d.upper for d in fd])


@pytest.mark.parametrize("name", list(HANDS))
def test_spec_validates_and_dof_count(name, loaded):
    builder_fn, n_finger, _ = HANDS[name]
    spec = builder_fn()
    spec.validate()
    assert spec.num_finger_dofs == n_finger
    assert len(spec.dof_names) == 6 + n_finger
    assert sorted(spec.fingertips) == sorted(spec.leaf_bodies())
    _, b, model = loaded(name)
    assert b.joint_dof_count == 6 + n_finger
    assert model.joint_dof_count == 6 + n_finger
    # Newton's joint (and so DoF) order is the spec's body order
    labels = [lbl.rsplit("/", 1)[-1].split("_", 1)[1] for lbl in model.joint_label]  # joints/jNN_<body>
    assert labels == [bd.name for bd in spec.bodies]
    dims = model.joint_dof_dim.numpy()
    assert [int(d[1]) for d in dims[1:]] == [len(bd.dofs) for bd in spec.bodies[1:]]


@pytest.mark.parametrize("name", list(HANDS))
def test_limits_masses_colliders(name, loaded):
    spec, _, model = loaded(name)
    lo, hi = _limits(spec)
    np.testing.assert_allclose(model.joint_limit_lower.numpy()[6:], lo, atol=1e-5)
    np.testing.assert_allclose(model.joint_limit_upper.numpy()[6:], hi, atol=1e-5)
    masses = model.body_mass.numpy()
    assert np.all(masses > 0)
    mlo, mhi = HANDS[name][2]
    assert mlo <= masses.sum() <= mhi
    np.testing.assert_allclose(masses.sum(), sum(body_mass_properties(bd, spec.density)[0] for bd in spec.bodies), rtol=1e-4)
    for inertia in model.body_inertia.numpy():
        assert np.all(np.linalg.eigvalsh(0.5 * (inertia + inertia.T)) > 0)
    assert model.shape_count >= model.body_count
    assert set(model.shape_body.numpy().tolist()) >= set(range(model.body_count))


@pytest.mark.parametrize("name", list(HANDS))
def test_numpy_fk_matches_newton(name, loaded):
    spec, _, model = loaded(name)
    lo, hi = _limits(spec)
    rng = np.random.default_rng(7)
    for _ in range(3):
        qf = rng.uniform(lo, hi)
        wpos = rng.uniform(-0.3, 0.3, 3)
        wang = rng.uniform(-1.0, 1.0, 3)
        state = model.state()
        state.joint_q.assign(np.concatenate([wpos, wang, qf]).astype(np.float32))
        newton.eval_fk(model, state.joint_q, state.joint_qd, state)
        body_q = state.body_q.numpy()
        pos, quat = forward_kinematics(spec, wpos, quat_from_euler_xyz(wang), qf)
        assert np.abs(body_q[:, :3] - pos).max() < 1e-4
        assert np.all(np.abs(np.sum(body_q[:, 3:] * quat, axis=1)) > 1.0 - 1e-5)


@pytest.mark.parametrize("name", ROBOT_HANDS)
def test_pd_holds_pose_and_tracks_new_target(name, loaded):
    spec, _, model = loaded(name)
    lo, hi = _limits(spec)
    solver = newton.solvers.SolverMuJoCo(
        model, solver="newton", integrator="implicitfast", cone="elliptic", impratio=10, iterations=50, njmax=200, nconmax=100
    )
    s0, s1, control = model.state(), model.state(), model.control()
    wrist = np.array([0.05, -0.02, 0.5, 0.2, -0.1, 0.3])
    hold = np.concatenate([wrist, lo + 0.35 * (hi - lo)])
    assert np.abs(hold[6:]).max() > 0.2 and np.count_nonzero(np.abs(hold[6:]) > 1e-3) > len(lo) // 2
    s0.joint_q.assign(hold.astype(np.float32))
    newton.eval_fk(model, s0.joint_q, s0.joint_qd, s0)
    control.joint_target_q.assign(hold.astype(np.float32))
    dt = 1.0 / PHYSICS_HZ

    def run(seconds: float):
        nonlocal s0, s1
        for _ in range(int(round(seconds * PHYSICS_HZ))):
            s0.clear_forces()
            solver.step(s0, s1, control, None, dt)
            s0, s1 = s1, s0
        return s0.joint_q.numpy().astype(np.float64)

    q = run(1.0)
    assert np.all(np.isfinite(q))
    assert np.abs(q - hold).max() < 0.02, f"{name} drifted {np.abs(q - hold).max():.4f} rad holding its pose"
    target = hold.copy()
    target[6:] = lo + 0.65 * (hi - lo)
    control.joint_target_q.assign(target.astype(np.float32))
    q2 = run(1.0)
    commanded = target[6:] - hold[6:]
    moved = q2[6:] - hold[6:]
    assert np.all(moved / commanded > 0.8), f"{name} did not follow the new target"
    assert np.abs(q2 - target).max() < 0.05


def test_mano_keypoint_maps():
    for build, has_pinky in ((build_allegro_spec, False), (build_shadow_spec, True)):
        spec = build()
        names = {k.name for k in spec.keypoints}
        assert set(spec.mano_keypoint_map) <= set(MANO_KEYPOINT_NAMES)
        assert set(spec.mano_keypoint_map.values()) <= names
        expected = {n for n in MANO_KEYPOINT_NAMES if has_pinky or not n.startswith("pinky")}
        assert set(spec.mano_keypoint_map) == expected
        tips = {k.body for k in spec.keypoints if k.name.endswith("tip")}
        assert tips == set(spec.fingertips)


@pytest.mark.parametrize("name", ROBOT_HANDS)
def test_committed_assets_are_current(name, tmp_path):
    committed = os.path.join(ASSETS_DIR, "hands", f"{name}.usda")
    if not os.path.exists(committed):
        pytest.skip(f"{committed} not generated")
    spec = HANDS[name][0]()
    fresh = write_hand_usd(spec, str(tmp_path))
    with open(committed) as a, open(fresh) as b:
        assert a.read() == b.read(), f"assets_usd/hands/{name}.usda is stale: regenerate with write_hand_usd"
    # the JSON twin holds full-precision floats (axes from sin/cos), whose last digit differs between numpy builds:
    # the same structure and strings, the numbers equal to 1e-12
    with open(os.path.splitext(committed)[0] + ".json") as a, open(os.path.splitext(fresh)[0] + ".json") as b:
        _assert_same_json(json.load(a), json.load(b), f"assets_usd/hands/{name}.json")


def _assert_same_json(a, b, where):
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), f"{where} is stale: regenerate with write_hand_usd"
        for k in a:
            _assert_same_json(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{where} is stale: regenerate with write_hand_usd"
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same_json(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert abs(a - b) <= 1e-12 * max(1.0, abs(a)), f"{where} is stale ({a} vs {b}): regenerate with write_hand_usd"
    else:
        assert a == b, f"{where} is stale ({a!r} vs {b!r}): regenerate with write_hand_usd"
