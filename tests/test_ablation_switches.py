"""The ablation switches of ``hot_warp.train`` (issue 43): each changes what it should and nothing else (CPU, small envs).

``--reward-off TERM`` (``RewardConfig.off``), ``--no-augmentation`` (``sampling.NO_AUGMENTATION`` + ``scale_prob`` 0) and
``--max-clips N`` (``sampling.clip_budget``; the validation clips it holds out, ``sampling.held_out_clips``)."""

import dataclasses
import glob
import json
import os

import numpy as np
import pytest
import torch

from hot_warp.assets.library import load_hand_spec
from hot_warp.config import EnvConfig, RewardConfig, from_dict, skill_terms, to_dict
from hot_warp.env import TrackingEnv
from hot_warp.hop.skills import SKILL_TABLE
from hot_warp.kernels.reward import TERM, TERM_NAMES, term_weights
from hot_warp.sampling import NO_AUGMENTATION, CurriculumConfig, clip_budget, held_out_clips
from hot_warp.vecenv import HotVecEnv

from .envutil import clip_list, hover_clips, mano_dataset

STEPS = 6


def _clips(skill="freemove", num_clips=2):
    """Hover clips whose first two fingertips are labelled in contact on every other frame: the hand never touches,
    so r_contact < 1 on those frames and removing it changes the reward."""
    d = hover_clips(num_clips=num_clips, skill=skill)
    d["contact"][::2, :2] = True
    return d


def _rollout(cfg: EnvConfig, clips) -> dict:
    """Every env buffer (and the physics state) after a reset and :data:`STEPS` steps of fixed random actions."""
    env = TrackingEnv(cfg, clips)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(STEPS):
        env.step(0.3 * torch.randn(env.num_envs, env.num_actions, generator=gen))
    out = {k: v.clone() for k, v in env.torch.items()}
    out.update(joint_q=torch.tensor(env.state_0.joint_q.numpy()), joint_qd=torch.tensor(env.state_0.joint_qd.numpy()),
               body_q=torch.tensor(env.state_0.body_q.numpy()))
    return out


@pytest.fixture(scope="module")
def default_rollout():
    return _rollout(EnvConfig(num_envs=4), _clips())


@pytest.mark.parametrize("term", ["contact", "interact", "p"])
def test_reward_off_removes_that_term_from_the_product_and_changes_nothing_else(default_rollout, term):
    cfg = EnvConfig(num_envs=4)
    cfg.reward.off = (term,)
    off, ref = _rollout(cfg, _clips()), default_rollout
    t = TERM[term]
    assert (ref["reward_terms"][:, t] < 1.0).any(), "the default's term must matter for the test to say anything"
    assert torch.equal(off["reward_terms"][:, t], torch.ones_like(off["reward_terms"][:, t]))
    others = [i for i in range(len(TERM_NAMES)) if i != t]
    assert torch.equal(off["reward_terms"][:, others], ref["reward_terms"][:, others])
    product = torch.ones_like(off["reward"])
    for i in range(len(TERM_NAMES)):  # the kernel's order, float32
        product = product * off["reward_terms"][:, i]
    torch.testing.assert_close(off["reward"], product, rtol=1e-6, atol=0.0)
    assert not torch.equal(off["reward"], ref["reward"])
    # the reward feeds the adaptive sampler's per-clip sums; every other buffer and the physics are bit-identical
    for key in set(ref) - {"reward", "reward_terms", "clip_reward_sum"}:
        assert torch.equal(off[key], ref[key]), key


def test_reward_off_weights_and_config():
    rc = RewardConfig(off=("p", "contact"))
    w = term_weights(rc)
    assert w[TERM["p"]] == 0.0 and w[TERM["contact"]] == 0.0
    assert w[TERM["op"]] == RewardConfig.lam_op and w[TERM["interact"]] == RewardConfig.lam_interact
    cfg = EnvConfig(reward=rc)
    st = skill_terms(cfg, "regrasp")  # regrasp's own λ_p goes too
    assert st.lam_p == 0.0 and st.lam_r == SKILL_TABLE["regrasp"].lam_r
    assert from_dict(EnvConfig, json.loads(json.dumps(to_dict(cfg)))).reward.off == ("p", "contact")
    with pytest.raises(ValueError, match="RewardConfig.off: q not a reward term"):
        term_weights(RewardConfig(off=("q",)))


def test_reward_off_flag_expands_the_paper_groups():
    from hot_warp.train import reward_off

    assert reward_off(["contact"]) == ("contact",)
    assert reward_off(["object", "wrist"]) == ("wp", "wr", "op", "or")
    assert reward_off(["hand", "p"]) == ("p", "r")
    with pytest.raises(SystemExit, match="--reward-off finger: not a reward term"):
        reward_off(["finger"])


def _state(env):
    return np.concatenate([env.state_0.joint_q.numpy(), env.state_0.joint_qd.numpy()])


def test_no_augmentation_resets_at_the_reference_state_without_pushes_or_randomisation():
    clips = _clips(skill="move")
    aug_cfg = EnvConfig(num_envs=4, scale_prob=0.5, seed=1)
    aug_cfg.perturb.prob = 1.0  # every reset perturbed, a push every step: the switch has something to remove
    aug_cfg.perturb.push_prob = 1.0
    plain_cfg = dataclasses.replace(aug_cfg, scale_prob=0.0, perturb=dataclasses.replace(aug_cfg.perturb))
    aug = HotVecEnv(TrackingEnv(aug_cfg, clips), 2, curriculum=CurriculumConfig(stage1_perturb_scale=1.0))
    off = HotVecEnv(TrackingEnv(plain_cfg, clips), 2, curriculum=CurriculumConfig(**NO_AUGMENTATION))
    exact_cfg = dataclasses.replace(plain_cfg, perturb_scale=0.0)
    exact = TrackingEnv(exact_cfg, clips)  # the env's own unperturbed reset, no curriculum
    exact.reset()
    assert np.array_equal(_state(off.env), _state(exact))
    assert not np.array_equal(_state(aug.env), _state(exact))
    # the reference state itself: finger angles and the object's pose are the clip's at the world's frame
    env, ref = off.env, off.env.ref.host
    q = env.state_0.joint_q.numpy().reshape(env.num_envs, -1)
    frame = env.torch["env_frame"].cpu().numpy()
    nf = load_hand_spec("mano").num_finger_dofs
    assert np.array_equal(q[:, 6:6 + nf], ref["finger_q"][frame].astype(np.float32))
    assert np.array_equal(q[:, 6 + nf:9 + nf], ref["obj_pos"][frame].astype(np.float32))
    assert np.array_equal(env.obj_scale.numpy(), np.ones_like(env.obj_scale.numpy()))
    assert (aug.env.obj_scale.numpy() != 1.0).any()
    # no pushes, in stage 2 too, and no stage-2 friction / mass draws
    friction = env.obj_friction.numpy().copy()
    for vec in (aug, off):
        vec.curriculum.stage = 2
        vec.env.set_perturb_scale(vec.curriculum.perturb_scale)
        for _ in range(4):
            vec.step(torch.zeros(vec.num_envs, vec.num_actions))
    assert np.abs(aug.env.push_force.numpy()).max() > 0.0
    assert np.array_equal(env.push_force.numpy(), np.zeros_like(env.push_force.numpy()))
    assert off.curriculum.perturb_scale == 0.0 and env.perturb_scale.numpy()[0] == 0.0
    assert np.array_equal(env.obj_friction.numpy(), friction)
    assert not np.array_equal(aug.env.obj_friction.numpy(), friction)


def _dataset(tmp, split, clips_per_skill=(5, 4)):
    per = []
    for skill, n in zip(("grasp", "move"), clips_per_skill):
        for clip in clip_list(hover_clips(num_clips=n, skill=skill), skill):
            clip["wrist_pos"][:, 2] += 0.01 * len(per)  # every clip told apart by its height
            per.append(clip)
    ds = mano_dataset(per, split)
    ds.save(os.path.join(tmp, split))
    return ds


def test_clip_budget_keeps_n_clips_per_skill_deterministic_by_seed_and_nested(tmp_path):
    ds = _dataset(str(tmp_path), "train")
    names = ds.manifest["skills"]
    two = clip_budget(ds, ["grasp", "move"], 2, seed=0)
    assert sorted(names[ds.skill_id[i]] for i in two) == ["grasp", "grasp", "move", "move"]
    assert two == clip_budget(ds, ["grasp", "move"], 2, seed=0)
    assert set(two) <= set(clip_budget(ds, ["grasp", "move"], 3, seed=0))
    assert any(clip_budget(ds, ["grasp"], 2, seed=s) != clip_budget(ds, ["grasp"], 2, seed=0) for s in range(1, 6))
    assert all(names[ds.skill_id[i]] == "move" for i in clip_budget(ds, ["move"], 4, seed=3))
    with pytest.raises(ValueError, match="--max-clips 5: the dataset has 4 training clips of move"):
        clip_budget(ds, ["grasp", "move"], 5, seed=0)


def test_held_out_clips_are_never_in_a_clip_budget(tmp_path):
    """The validation clips (``held_out_clips``) are the last of each skill's permutation: a budget that holds them out
    never draws them, and without ``max_clips`` it is every other clip of the skills."""
    ds = _dataset(str(tmp_path), "train")
    names = ds.manifest["skills"]
    val = held_out_clips(ds, ["grasp", "move"], 1, seed=0)
    assert sorted(names[ds.skill_id[i]] for i in val) == ["grasp", "move"]
    assert val == held_out_clips(ds, ["grasp", "move"], 1, seed=0)
    rest = clip_budget(ds, ["grasp", "move"], None, seed=0, held_out=1)
    assert sorted(rest + val) == list(range(9))
    assert set(clip_budget(ds, ["grasp", "move"], 3, seed=0, held_out=1)) <= set(rest)
    with pytest.raises(ValueError, match="--max-clips 4: the dataset has 3 training clips of move besides 1 validation clips"):
        clip_budget(ds, ["grasp", "move"], 4, seed=0, held_out=1)
    with pytest.raises(ValueError, match="4 validation clips: the dataset has 4 training clips of move"):
        held_out_clips(ds, ["move"], 4, seed=0)


def test_train_flags_are_recorded_and_a_resume_keeps_them(tmp_path, monkeypatch):
    import hot_warp.train as train_cli

    data = str(tmp_path / "data")
    full = _dataset(data, "train")
    runs = str(tmp_path / "runs")
    seen = []

    class Recording(TrackingEnv):
        def __init__(self, cfg, clips):
            seen.append((sorted(np.round(clips.wrist_pos[clips.clip_start, 2], 4).tolist()), cfg.scale_prob, cfg.reward.off))
            super().__init__(cfg, clips)

    monkeypatch.setattr(train_cli, "TrackingEnv", Recording)
    args = ["--data", data, "--skills", "grasp,move", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1",
            "--runs", runs, "--no-eval", "--save-interval", "1"]
    assert train_cli.main(args + ["--max-clips", "2", "--no-augmentation", "--reward-off", "object", "--run-name", "abl"]) == 0
    run = os.path.join(runs, "abl")
    with open(os.path.join(run, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["augmentation"] is False and cfg["max_clips"] == 2 and cfg["env"]["scale_prob"] == 0.0
    assert cfg["env"]["reward"]["off"] == ["op", "or"]
    assert {k: cfg["curriculum"][k] for k in NO_AUGMENTATION} == NO_AUGMENTATION
    (kept,) = cfg["train_clips"]
    assert kept == clip_budget(full, ["grasp", "move"], 2, seed=0)
    heights = sorted(np.round(full.wrist_pos[full.clip_start[kept], 2], 4).tolist())
    assert seen[-1] == (heights, 0.0, ("op", "or"))
    # a resume trains on the same clips with the same switches, and refuses others
    assert train_cli.main(["--resume", run, "--max-iterations", "1", "--no-eval"]) == 0
    assert seen[-1] == seen[-2]
    assert glob.glob(os.path.join(run, "model_1.pt"))
    for extra, match in ((["--max-clips", "3"], "--max-clips 3: .*has max_clips 2"),
                         (["--reward-off", "contact"], r"--reward-off contact: .*has env.reward.off \['op', 'or'\]")):
        with pytest.raises(SystemExit, match=match):
            train_cli.main(["--resume", run, "--max-iterations", "1", "--no-eval"] + extra)
    # the default run: every clip, augmentation on, the default curriculum, nothing else of config.json changed
    assert train_cli.main(args + ["--run-name", "full"]) == 0
    with open(os.path.join(runs, "full", "config.json")) as f:
        plain = json.load(f)
    assert plain["augmentation"] is True and plain["max_clips"] is None and plain["train_clips"] is None
    assert plain["curriculum"] == json.loads(json.dumps(dataclasses.asdict(CurriculumConfig())))
    assert len(seen[-1][0]) == len(full.clip_start) and seen[-1][1] == 0.2
    diff = {k for k in cfg if cfg[k] != plain[k]}
    assert diff == {"env", "augmentation", "max_clips", "train_clips", "curriculum"}
    env_diff = {k for k in cfg["env"] if cfg["env"][k] != plain["env"][k]}
    assert env_diff == {"scale_prob", "reward"}
    assert {k for k in cfg["env"]["reward"] if cfg["env"]["reward"][k] != plain["env"]["reward"][k]} == {"off"}
    with pytest.raises(SystemExit, match="--max-clips 9: the dataset has 5 training clips of grasp"):
        train_cli.main(args + ["--max-clips", "9", "--run-name", "big"])
    assert not os.path.exists(os.path.join(runs, "big"))
