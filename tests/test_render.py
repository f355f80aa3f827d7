"""Rollout videos (hot_warp.render, hot_warp.rendering, hot_warp.playback) on the CPU: MuJoCo's offscreen renderer through
EGL (Mesa's software EGL here), 10-frame clips, small pictures."""

import glob
import os

import numpy as np
import pytest

from .envutil import save_hover_dataset

W, H = 160, 120


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("render_data"))
    save_hover_dataset(tmp, "train", frames=12, clips=1)
    save_hover_dataset(tmp, "test", frames=12, clips=1)
    return tmp


def _read(path):
    import imageio.v2 as imageio

    return [np.asarray(f)[..., :3] for f in imageio.mimread(path, memtest=False)]


def _not_blank(frame):
    """Not one colour: the floor, the hand and the bottle make several distinct regions."""
    flat = frame.reshape(-1, 3).astype(np.int32)
    return flat.std(axis=0).max() > 10 and len(np.unique(flat // 16, axis=0)) > 20


def test_open_loop_mp4_has_one_frame_per_clip_frame(data, tmp_path):
    from hot_warp.render import main

    out = str(tmp_path / "ol.mp4")
    assert main(["--open-loop", "--data", data, "--frames", "10", "--width", str(W), "--height", str(H), "--out", out]) == 0
    frames = _read(out)
    assert len(frames) == 10
    assert all(f.shape == (H, W, 3) for f in frames)
    assert all(_not_blank(f) for f in frames)
    assert not glob.glob(str(tmp_path / "*.tmp*")), "a partial file is left"


def test_kinematic_playback_of_clips_as_gif(data, tmp_path):
    from hot_warp.render import main

    out = str(tmp_path / "clip.gif")
    assert main(["--clips", data, "--frames", "10", "--stride", "2", "--width", str(W), "--height", str(H), "--out", out]) == 0
    frames = _read(out)
    assert len(frames) == 5 and frames[0].shape == (H, W, 3)
    assert all(_not_blank(f) for f in frames)


def test_side_by_side_of_a_checkpoint_and_open_loop(data, tmp_path):
    from hot_warp.render import main
    from hot_warp.train import main as train

    runs = str(tmp_path / "runs")
    assert train(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1",
                  "--runs", runs, "--no-eval", "--save-interval", "1"]) == 0
    (ck,) = glob.glob(os.path.join(runs, "*", "model_0.pt"))
    out = str(tmp_path / "sbs.mp4")
    assert main(["--checkpoint", ck, "--data", data, "--side-by-side", "--frames", "10", "--width", str(W), "--height", str(H),
                 "--out", out]) == 0
    frames = _read(out)
    assert len(frames) == 10 and frames[0].shape == (H, 2 * W, 3)
    assert all(_not_blank(f[:, :W]) and _not_blank(f[:, W:]) for f in frames)


def test_bad_arguments_are_one_line_errors(data, tmp_path, capsys):
    from hot_warp.cli import run_cli
    from hot_warp.render import main

    assert run_cli(main, ["--open-loop", "--data", data, "--side-by-side", "--out", str(tmp_path / "x.mp4")]) == 2
    assert run_cli(main, ["--open-loop", "--data", data, "--out", str(tmp_path / "x.avi")]) == 2
    assert run_cli(main, ["--open-loop", "--data", data, "--clip", "7", "--out", str(tmp_path / "x.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("error: ") for line in err)
    assert "--side-by-side" in err[0] and "--out" in err[1] and "--clip 7" in err[2]


def _mask(scene, body_q, ghost_q, group):
    """Pixels where ``group`` (the simulation or the ghost) is drawn, against an empty picture (no floor either)."""
    empty = scene.render(body_q, ghost_q, groups=())
    pic = scene.render(body_q, ghost_q, groups=(group,))
    return np.abs(pic.astype(np.int32) - empty.astype(np.int32)).max(axis=2) > 8


def test_ghost_and_simulation_differ_where_the_rollout_deviates(data):
    """A constant action drives the wrist away from the reference: at frame 0 the simulated hand covers the ghost,
    by frame 9 they part, and the video frame shows both. Open-Loop on the same clip stays on its ghost."""
    import torch

    from hot_warp.rendering import GHOST_GROUP, SIM_GROUP, SceneRenderer, frame_text
    from hot_warp.playback import first_frames, playback_env, playback_setup, record

    cfg, ds = playback_setup(data)
    ds = first_frames(ds.subset([0]), 10)
    env = playback_env(cfg, ds, [0])
    push = record(env, 0, lambda obs: torch.full((1, env.num_actions), 0.5))
    ol = record(env, 0, None)
    assert push.num_frames == ol.num_frames == 10
    with SceneRenderer(env.model, env.bodies_per_world, W, H) as scene:
        scene.frame(push.ref_body_q)

        def iou(traj, t):
            a = _mask(scene, traj.body_q[t], traj.ref_body_q[t], SIM_GROUP)
            b = _mask(scene, traj.body_q[t], traj.ref_body_q[t], GHOST_GROUP)
            assert a.sum() > 100 and b.sum() > 100, "the hand and the bottle should cover part of the picture"
            return (a & b).sum() / (a | b).sum()

        same, parted, tracked = iou(push, 0), iou(push, 9), iou(ol, 9)
        assert same > 0.85 and tracked > 0.8 and parted < 0.6, (same, parted, tracked)
        full = [scene.render(tr.body_q[9], tr.ref_body_q[9], frame_text(tr, 9)) for tr in (push, ol)]
    assert np.abs(full[0].astype(np.int32) - full[1].astype(np.int32)).max(axis=2).mean() > 1.0
    assert push.failed_at is not None and not push.success[-1]
    assert ol.failed_at is None and ol.success.all()
