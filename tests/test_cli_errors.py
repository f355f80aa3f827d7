"""Bad files, arguments and mismatches through the real command lines (hot_warp/cli.py): each exits with code 2 and one
``error:`` line on stderr naming the file and the field or argument, prints no traceback, and leaves no output behind.

Most cases call a CLI's ``main`` in this process through :func:`hot_warp.cli.run_cli` (what ``python -m`` runs); a few
run ``python -m`` in a subprocess to show that no traceback reaches the terminal. Every case fails before an env is
built, so the file runs in seconds.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from hot_warp.cli import run_cli

from .test_train import _dataset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRASPS = os.path.join(ROOT, "hop", "data", "grasps_mano_bottle")


def _truncate(path: str, keep: float = 0.5) -> None:
    with open(path, "rb") as f:
        data = f.read()
    with open(path, "wb") as f:
        f.write(data[: int(len(data) * keep)])


def _edit_manifests(root: str, **changes) -> None:
    for split in ("train", "test"):
        path = os.path.join(root, split, "manifest.json")
        with open(path) as f:
            m = json.load(f)
        m.update(changes)
        with open(path, "w") as f:
            json.dump(m, f)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A tiny mano/bottle dataset (train + test) and broken copies of it."""
    root = tmp_path_factory.mktemp("cli_data")
    good = str(root / "good")
    _dataset(good, "train")
    _dataset(good, "test", clips=2)
    sets = {"good": good}
    for name in ("truncated", "nan", "cube", "allegro"):
        sets[name] = str(root / name)
        shutil.copytree(good, sets[name])
    for split in ("train", "test"):
        _truncate(os.path.join(sets["truncated"], split, "clips.npz"))
        path = os.path.join(sets["nan"], split, "clips.npz")
        arrays = dict(np.load(path))
        arrays["obj_pos"][5, 2] = np.nan
        np.savez_compressed(path, **arrays)
    _edit_manifests(sets["cube"], object="cube")  # clips of another object
    _edit_manifests(sets["allegro"], hand="allegro")  # 45 finger DoF named, the hand has 16
    grasps = str(root / "grasps_truncated")
    shutil.copytree(GRASPS, grasps)
    _truncate(os.path.join(grasps, "grasps.npz"))
    sets["grasps_truncated"] = grasps
    return sets


@pytest.fixture(scope="module")
def run_dir(data, tmp_path_factory):
    """A run folder as hot_warp.train writes it (config.json of the tiny preset) with broken checkpoints beside a
    loadable one; nothing in it is ever trained."""
    import torch

    from hot_warp.config import EnvConfig, to_dict
    from hot_warp.policy import PRESETS

    d = tmp_path_factory.mktemp("cli_run")
    cfg = {"env": to_dict(EnvConfig(hand="mano", obj="bottle", num_envs=8, device="cpu")), "preset": dict(PRESETS["tiny"], name="tiny"),
           "data": data["good"], "skills": ["freemove"], "seed": 0, "save_interval": 1, "eval_seeds": 1}
    (d / "config.json").write_text(json.dumps(cfg, indent=1))
    torch.save({"actor_state_dict": {"w": torch.zeros(4096)}, "iter": 0}, str(d / "plain.pt"))
    shutil.copy(d / "plain.pt", d / "truncated.pt")
    _truncate(str(d / "truncated.pt"))
    (d / "empty.pt").write_bytes(b"")
    (d / "garbage.pt").write_text("not a checkpoint\n")
    torch.save({"actor_state_dict": {}, "iter": 0, "rng": np.zeros(3)}, str(d / "unsafe.pt"))  # a numpy array: code on load
    return str(d)


def _err_lines(text: str) -> list[str]:
    # Warp's native CUDA probe writes one line to stderr on a machine without a driver; it is not the command's
    return [s for s in text.splitlines() if s.strip() and not s.startswith("Warp CUDA warning")]


def _fails(capsys, main, argv, *words):
    """``main(argv)`` through run_cli exits 2 with one ``error:`` line on stderr that contains every word."""
    capsys.readouterr()
    assert run_cli(main, argv) == 2
    err = _err_lines(capsys.readouterr().err)
    assert len(err) == 1 and err[0].startswith("error: "), err
    for w in words:
        assert str(w) in err[0], (w, err[0])
    return err[0]


def _hop():
    from hot_warp.hop.__main__ import _run

    return _run


def test_hop_commands_name_the_broken_file_and_leave_nothing(data, tmp_path, capsys):
    hop = _hop()
    trunc = os.path.join(data["truncated"], "test", "clips.npz")
    _fails(capsys, hop, ["stats", os.path.join(data["truncated"], "test")], trunc, "truncated or corrupt")
    _fails(capsys, hop, ["stats", os.path.join(data["nan"], "test")], "clips.npz", "'obj_pos'", "non-finite")
    _fails(capsys, hop, ["stats", str(tmp_path)], os.path.join(str(tmp_path), "manifest.json"))  # a folder without a dataset
    bad_grasps = os.path.join(data["grasps_truncated"], "grasps.npz")
    out = tmp_path / "out" / "ds"  # its parent does not exist either: neither may be left
    _fails(capsys, hop, ["synth", "--grasps", data["grasps_truncated"], "--skills", "grasp", "--clips", "2", "--workers", "1",
                         "--out", str(out)], bad_grasps)
    _fails(capsys, hop, ["synth", "--grasps", GRASPS, "--object", "mug", "--skills", "grasp", "--clips", "2", "--workers", "1",
                         "--out", str(out)], "--grasps", "'bottle'", "'mug'", "--object")
    _fails(capsys, hop, ["filter", data["grasps_truncated"], "--out", str(out)], bad_grasps)
    _fails(capsys, hop, ["merge", GRASPS, data["grasps_truncated"], "--out", str(out)], bad_grasps)
    plan = tmp_path / "plan.json"
    _fails(capsys, hop, ["keyframes", str(plan), "--grasps", GRASPS, "--out", str(out)], str(plan))
    plan.write_text("{not json")
    _fails(capsys, hop, ["keyframes", str(plan), "--grasps", GRASPS, "--out", str(out)], str(plan))
    from .test_keyframes import PLAN

    plan.write_text(json.dumps(PLAN))
    _fails(capsys, hop, ["keyframes", str(plan), "--grasps", data["grasps_truncated"], "--out", str(out)], bad_grasps)
    _fails(capsys, hop, ["export-usd", os.path.join(data["truncated"], "test"), "--out", str(tmp_path / "c.usda")], trunc)
    assert not os.path.exists(tmp_path / "out")
    assert sorted(os.listdir(tmp_path)) == ["plan.json"]


def test_argument_errors_are_one_line(data, capsys):
    from hot_warp.eval import main as eval_main

    hop = _hop()
    with pytest.raises(SystemExit) as e:  # argparse's errors: one line, no usage block, code 2
        run_cli(hop, ["synth", "--clips", "many", "--out", "x"])
    assert e.value.code == 2
    err = _err_lines(capsys.readouterr().err)
    assert len(err) == 1 and "argument --clips: invalid int value: 'many'" in err[0]
    with pytest.raises(SystemExit):
        run_cli(eval_main, ["--data", data["good"], "--seeds", "x"])
    err = _err_lines(capsys.readouterr().err)
    assert len(err) == 1 and "argument --seeds" in err[0]
    _fails(capsys, eval_main, ["--data", data["good"], "--open-loop-only", "--seeds", "0"], "--seeds")


def test_eval_recover_errors_are_one_line(data, tmp_path, capsys):
    """--recover: clips in which nothing is held, a missing grasp set, its flags without it."""
    from hot_warp.eval import main

    ol = ["--open-loop-only", "--device", "cpu", "--seeds", "1", "--json", str(tmp_path / "e.json")]
    _fails(capsys, main, ["--data", data["good"], "--recover", *ol], "--recover", "freemove")
    held = str(tmp_path / "held")
    shutil.copytree(data["good"], held)
    _edit_manifests(held, skills=["move"])
    _fails(capsys, main, ["--data", held, "--recover", *ol], "--recover", "--grasps", "grasp_source")
    _fails(capsys, main, ["--data", held, "--recover", "--grasps", str(tmp_path / "nosuch"), *ol], "--grasps", "nosuch")
    _fails(capsys, main, ["--data", held, "--push-scale", "2", *ol], "--push-scale", "--recover")
    _fails(capsys, main, ["--data", held, "--recover", "--max-recoveries", "-1", "--grasps", GRASPS, *ol], "--max-recoveries")
    assert not os.path.exists(tmp_path / "e.json")


def test_eval_names_bad_data_and_mismatches(data, run_dir, tmp_path, capsys):
    from hot_warp.eval import main

    ol = ["--open-loop-only", "--device", "cpu", "--seeds", "1", "--json", str(tmp_path / "e.json")]
    _fails(capsys, main, ["--data", data["truncated"], *ol], os.path.join(data["truncated"], "test", "clips.npz"), "truncated")
    _fails(capsys, main, ["--data", data["nan"], *ol], "clips.npz", "'obj_pos'", "non-finite")
    _fails(capsys, main, ["--data", str(tmp_path / "missing"), *ol], "--data", "missing")
    # hand and object come from the manifest; one given that differs is refused, naming the flag and the manifest
    _fails(capsys, main, ["--data", data["good"], "--object", "nosuch", *ol], "--object", "manifest.json", "'bottle'", "'nosuch'")
    _fails(capsys, main, ["--data", data["good"], "--hand", "allegro", *ol], "--hand", "manifest.json", "'mano'")
    _fails(capsys, main, ["--data", data["allegro"], *ol], "manifest.json", "dof_names", "'allegro'")
    from hot_warp.runs import dataset_assets, load_split

    # without --hand/--object the Open-Loop env is the manifest's (before: the default bottle against a cube's clips)
    assert dataset_assets(load_split(data["cube"], "test"), data["cube"]) == ("mano", "cube")
    ck = ["--device", "cpu", "--seeds", "1", "--json", str(tmp_path / "e.json")]
    plain = os.path.join(run_dir, "plain.pt")
    # a checkpoint's run (config.json) fixes hand and object: clips of another object are refused, not simulated
    _fails(capsys, main, ["--checkpoint", plain, "--data", data["cube"], *ck], "manifest.json", "'cube'", "'bottle'", "config.json")
    _fails(capsys, main, ["--checkpoint", plain, "--data", data["good"], "--object", "cube", *ck], "--object", "config.json")
    for name, word in (("missing.pt", "no such checkpoint"), ("empty.pt", "empty"), ("truncated.pt", "truncated or corrupt"),
                       ("garbage.pt", "truncated or corrupt"), ("unsafe.pt", "weights_only")):
        _fails(capsys, main, ["--checkpoint", os.path.join(run_dir, name), "--data", data["good"], *ck], os.path.join(run_dir, name), word)
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(plain, lone / "model_0.pt")
    _fails(capsys, main, ["--checkpoint", str(lone / "model_0.pt"), "--data", data["good"], *ck], str(lone), "config.json")
    (lone / "config.json").write_text('{"env": {}}')
    _fails(capsys, main, ["--checkpoint", str(lone / "model_0.pt"), "--data", data["good"], *ck], "config.json", "'preset'")
    assert sorted(os.listdir(tmp_path)) == ["lone"]  # no eval.json / eval.md


def test_train_refuses_bad_data_and_leaves_no_run_folder(data, run_dir, tmp_path, capsys):
    from hot_warp.train import main

    runs = tmp_path / "runs"
    base = ["--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--runs", str(runs), "--max-iterations", "1"]
    _fails(capsys, main, ["--data", data["truncated"], *base], os.path.join(data["truncated"], "train", "clips.npz"))
    _fails(capsys, main, ["--data", data["nan"], *base], "'obj_pos'", "non-finite")
    _fails(capsys, main, ["--data", data["good"], "--object", "cube", *base], "--object", "'bottle'")
    _fails(capsys, main, ["--data", data["allegro"], *base], "dof_names")
    _fails(capsys, main, ["--data", str(tmp_path / "nowhere"), *base], "--data", "nowhere")
    _fails(capsys, main, ["--data", data["good"], *base, "--save-interval", "0"], "--save-interval")
    _fails(capsys, main, ["--data", data["good"], *base, "--skills", "juggle"], "--skills", "juggle", "freemove")
    assert not runs.exists()
    _fails(capsys, main, ["--resume", str(tmp_path / "norun")], "norun", "no such run folder")
    # a resume keeps the run's options: given again, they must be the run's
    _fails(capsys, main, ["--resume", run_dir, "--save-interval", "5"], "--save-interval", "config.json", "save_interval 1")
    _fails(capsys, main, ["--resume", run_dir, "--object", "mug"], "--object", "config.json", "'bottle'")
    # and its EnvConfig: a flag that would change it is refused, not silently ignored
    _fails(capsys, main, ["--resume", run_dir, "--reward-off", "contact"], "--reward-off contact", "config.json")
    _fails(capsys, main, ["--resume", run_dir, "--obs-mode", "world"], "--obs-mode world", "env.obs_mode hot")
    _fails(capsys, main, ["--resume", run_dir, "--reward-errors", "squared"], "--reward-errors squared", "env.reward.error_form hand", "config.json")
    _fails(capsys, main, ["--resume", run_dir, "--skill-override", "regrasp.lam_p=100"], "skill_overrides.regrasp.lam_p", "100")
    _fails(capsys, main, ["--resume", run_dir, "--learning-rate", "0.1"], "--learning-rate 0.1", "config.json", "preset.learning_rate")


def test_export_distill_refine_assets_name_the_problem(data, run_dir, tmp_path, capsys):
    from hot_warp.assets.__main__ import _run as assets_main
    from hot_warp.distill import main as distill_main
    from hot_warp.export import main as export_main
    from hot_warp.refine import main as refine_main

    usd = str(tmp_path / "r.usda")
    _fails(capsys, export_main, ["--checkpoint", os.path.join(run_dir, "truncated.pt"), "--data", data["good"], "--out", usd], "truncated.pt")
    _fails(capsys, export_main, ["--open-loop", "--data", data["cube"], "--hand", "shadow", "--out", usd], "--hand", "'mano'")
    _fails(capsys, export_main, ["--open-loop", "--data", data["good"], "--clip", "7", "--out", usd], "--clip 7")
    _fails(capsys, export_main, ["--open-loop", "--data", data["good"], "--out", str(tmp_path / "r.usdc")], "--out", "r.usdc")
    _fails(capsys, distill_main, ["--teachers", str(tmp_path / "noteacher"), "--data", data["good"]], "noteacher")
    _fails(capsys, distill_main, ["--teachers", run_dir, "--data", data["truncated"]], os.path.join(data["truncated"], "train", "clips.npz"))
    _fails(capsys, distill_main, ["--teachers", run_dir, "--data", data["cube"]], "manifest.json", "'cube'", "config.json")
    _fails(capsys, distill_main, ["--resume", run_dir], "not a distillation run")
    out = tmp_path / "refined"
    _fails(capsys, refine_main, [data["nan"], "--out", str(out)], "'obj_pos'")
    _fails(capsys, refine_main, [data["truncated"], "--out", str(out)], "clips.npz")
    _fails(capsys, assets_main, ["import-object", str(tmp_path / "none.obj"), "--name", "x", "--out", str(tmp_path / "objects")], "none.obj")
    assert sorted(os.listdir(tmp_path)) == []


def test_debug_shows_the_traceback(data, capsys):
    hop = _hop()
    assert run_cli(hop, ["stats", os.path.join(data["truncated"], "test"), "--debug"]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and err.strip().splitlines()[-1].startswith("error: ")


def test_resume_passes_over_a_corrupt_newest_checkpoint(run_dir, tmp_path, capsys):
    """resume_checkpoint: the newest checkpoint that loads is used; the ones after it are reported in one warning line
    each and moved aside; with none loading, nothing is moved and the error names the newest."""
    from hot_warp.checkpoint import load_checkpoint
    from hot_warp.runs import resume_checkpoint

    class Runner:
        def load(self, path):
            self.loaded = load_checkpoint(path)

    d = tmp_path / "run"
    d.mkdir()
    for it, src in ((0, "plain.pt"), (2, "plain.pt"), (4, "truncated.pt"), (6, "empty.pt")):
        shutil.copy(os.path.join(run_dir, src), d / f"model_{it}.pt")
    (d / "model_8.pt.tmp").write_bytes(b"cut short")
    r = Runner()
    assert resume_checkpoint(r, str(d), "DATA") == str(d / "model_2.pt")
    err = _err_lines(capsys.readouterr().err)
    assert len(err) == 2 and all(s.startswith("warning: ") and "resuming from model_2.pt" in s for s in err)
    assert "model_6.pt: empty" in err[0] and "model_4.pt: truncated or corrupt" in err[1]
    assert sorted(os.listdir(d)) == ["model_0.pt", "model_2.pt", "model_4.pt.corrupt", "model_6.pt.corrupt"]
    for name in ("model_0.pt", "model_2.pt"):
        os.remove(d / name)
    shutil.copy(os.path.join(run_dir, "garbage.pt"), d / "model_9.pt")
    with pytest.raises(SystemExit) as e:
        resume_checkpoint(r, str(d), "DATA")
    assert "model_9.pt" in str(e.value) and "none of its 1 checkpoints loads" in str(e.value)
    assert os.path.exists(d / "model_9.pt")


@pytest.mark.parametrize("cmd, words", [
    (["hot_warp.hop", "stats", "{truncated}/test"], ["clips.npz", "truncated or corrupt"]),
    (["hot_warp.eval", "--checkpoint", "{run}/truncated.pt", "--data", "{good}"], ["truncated.pt"]),
    (["hot_warp.train", "--data", "{nan}", "--preset", "tiny", "--device", "cpu", "--runs", "{tmp}/runs"], ["'obj_pos'"]),
])
def test_python_m_prints_one_line_and_no_traceback(data, run_dir, tmp_path, cmd, words):
    fill = {"truncated": data["truncated"], "good": data["good"], "nan": data["nan"], "run": run_dir, "tmp": str(tmp_path)}
    argv = [a.format(**fill) for a in cmd]
    p = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2, p.stderr
    err = _err_lines(p.stderr)
    assert len(err) == 1 and err[0].startswith("error: ") and "Traceback" not in p.stderr + p.stdout, p.stderr
    for w in words:
        assert w in err[0]
    assert not os.path.exists(tmp_path / "runs")
