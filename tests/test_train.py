"""Training, resume, evaluation, export and distillation smoke tests on the CPU (tiny preset)."""

import glob
import json
import os

import numpy as np
import pytest

from hot_warp.hop.clips import ClipDataset

from .envutil import save_hover_dataset, tiny_residual_run


def _dataset(tmp, split, skill="freemove", clips=3):
    save_hover_dataset(tmp, split, clips=clips, skill=skill)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("data"))
    _dataset(tmp, "train")
    _dataset(tmp, "test", clips=2)
    return tmp


@pytest.fixture(scope="module")
def run(data, tmp_path_factory):
    from hot_warp.train import main

    runs = str(tmp_path_factory.mktemp("runs"))
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "2",
                 "--runs", runs, "--no-eval", "--save-interval", "1"]) == 0
    (run_dir,) = glob.glob(os.path.join(runs, "freemove__mano__bottle__0__*"))
    return run_dir


def test_two_iteration_training_writes_checkpoint_and_logs(run):
    assert os.path.exists(os.path.join(run, "model_1.pt"))
    assert glob.glob(os.path.join(run, "events.out.tfevents.*"))
    with open(os.path.join(run, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["env"]["hand"] == "mano" and cfg["preset"]["name"] == "tiny"


def test_resume_continues_from_saved_iteration(run):
    import torch

    from hot_warp.train import main

    # a flag given again with the run's own value is accepted (another value is refused: test_cli_errors)
    assert main(["--resume", run, "--max-iterations", "1", "--no-eval", "--obs-mode", "hot"]) == 0
    assert os.path.exists(os.path.join(run, "model_2.pt"))
    state = torch.load(os.path.join(run, "model_2.pt"), weights_only=True)
    assert state["iter"] == 2
    assert "env_state" in state["infos"] and state["infos"]["env_state"]["sampler"]["iteration"] == 3


def test_resume_takes_the_runtime_flags_and_keeps_the_rest(run):
    from hot_warp.train import parse_args, resumed_setup

    kept = resumed_setup(parse_args(["--resume", run])).preset
    given = resumed_setup(parse_args(["--resume", run, "--cuda-graph-update", "--loop", "rsl_rl",
                                      "--learning-rate", str(kept["learning_rate"])])).preset
    assert given["cuda_graph_update"] is True and given["loop"] == "rsl_rl"
    assert {k: v for k, v in given.items() if k not in ("cuda_graph_update", "loop")} == \
        {k: v for k, v in kept.items() if k not in ("cuda_graph_update", "loop")}


def test_eval_json_schema(run, data, tmp_path):
    from hot_warp.eval import main

    out = str(tmp_path / "eval.json")
    assert main(["--checkpoint", os.path.join(run, "model_1.pt"), "--data", data, "--seeds", "2", "--device", "cpu", "--json", out]) == 0
    with open(out) as f:
        rep = json.load(f)
    assert {"device", "clips", "seeds", "methods"} <= rep.keys() and rep["clips"] == 2 and rep["seeds"] == 2
    for method in ("hot", "open_loop_squeezed", "open_loop_paper"):
        row = rep["methods"][method]["per_skill"]["freemove"]
        assert {"sr", "e_op_cm", "e_or_deg", "e_h_cm"} <= row.keys()
        assert 0.0 <= row["sr"] <= 1.0 and row["rollouts"] == 4
        assert 0.0 <= row["contact_acc"] <= 1.0
        paper = rep["methods"][method]["paper"]["per_skill"]["freemove"]
        assert 0.0 <= paper["sr"] <= 1.0 and paper["episodes"] == 4 and paper["rule"] == "move"
    assert rep["protocols"] == ["frame", "paper"] and len(rep["records"]) == 6
    # the open-loop baseline tracks a contact-free hover clip almost perfectly, touching nothing as labelled
    assert rep["methods"]["open_loop_squeezed"]["per_skill"]["freemove"]["sr"] > 0.95
    assert rep["methods"]["open_loop_squeezed"]["per_skill"]["freemove"]["contact_acc"] > 0.99
    assert rep["methods"]["open_loop_squeezed"]["paper"]["per_skill"]["freemove"]["sr"] == 1.0
    assert os.path.exists(out.replace(".json", ".md"))


def test_open_loop_baseline_reproducible(data, tmp_path):
    from hot_warp.eval import main

    outs = []
    for k in range(2):
        out = str(tmp_path / f"ol{k}.json")
        assert main(["--open-loop-only", "--data", data, "--seeds", "2", "--device", "cpu", "--perturb-scale", "1.0", "--json", out]) == 0
        with open(out) as f:
            outs.append(json.load(f)["methods"]["open_loop_squeezed"]["per_skill"])
    assert outs[0] == outs[1]


def test_export_rollout_usd(run, data, tmp_path):
    from pxr import Usd

    from hot_warp.export import main

    out = str(tmp_path / "rollout.usda")
    assert main(["--checkpoint", os.path.join(run, "model_1.pt"), "--data", data, "--clip", "1", "--out", out]) == 0
    stage = Usd.Stage.Open(out)
    n = int(np.load(os.path.join(data, "test", "clips.npz"))["clip_len"][1])
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() + 1 == n
    moving = [p for p in stage.Traverse() if any(a.GetNumTimeSamples() >= n for a in p.GetAttributes())]
    assert moving, "no prim carries one time sample per frame"


def test_distillation_end_to_end(run, data, tmp_path):
    from hot_warp.distill import main

    runs = str(tmp_path / "druns")
    assert main(["--teachers", run, "--data", data, "--max-iterations", "3", "--stage1-iters", "1", "--stage2-iters", "2",
                 "--runs", runs, "--eval-seeds", "1", "--device", "cpu"]) == 0
    (d,) = glob.glob(os.path.join(runs, "distill-*"))
    with open(os.path.join(d, "eval.json")) as f:
        rep = json.load(f)
    assert {"student", "teachers", "open_loop_squeezed"} <= rep["methods"].keys()


def test_distillation_time_budget_stops_saves_and_evaluates(run, data, tmp_path):
    """distill --max-minutes: the run stops at an iteration boundary, saves that iteration, records it and still
    evaluates the student (the GPU call's guard, bench/gpu/distill.sh)."""
    import torch

    from hot_warp.distill import main

    runs = str(tmp_path / "druns")
    assert main(["--teachers", run, "--data", data, "--max-iterations", "1000", "--stage1-iters", "1", "--stage2-iters", "2",
                 "--runs", runs, "--eval-seeds", "1", "--device", "cpu", "--max-minutes", "0.05"]) == 0
    (d,) = glob.glob(os.path.join(runs, "distill-*"))
    with open(os.path.join(d, "train_summary.json")) as f:
        s = json.load(f)
    assert 0 < s["iterations"] < 1000 and s["env_steps"] > 0
    assert torch.load(os.path.join(d, f"model_{s['iterations'] - 1}.pt"), weights_only=True)["iter"] == s["iterations"] - 1
    with open(os.path.join(d, "eval.json")) as f:
        assert {"student", "teachers", "open_loop_squeezed"} <= json.load(f)["methods"].keys()
    with pytest.raises(SystemExit, match="max-minutes"):
        main(["--teachers", run, "--data", data, "--max-minutes", "0"])


def test_summary_records_how_far_the_actor_moved(run, data, tmp_path, monkeypatch, capsys):
    """train_summary.json's actor_max_change is > 0 after a run that trains, and a run whose updates leave the actor
    as it was (here: the optimizer's step skipped for the actor) says so (session 35's GPU teachers, whose stale graphed
    update never moved the actor, would have shown 0)."""
    from hot_warp.ppo import HotPPO
    from hot_warp.train import main

    with open(os.path.join(run, "train_summary.json")) as f:
        assert json.loads(f.readline())["actor_max_change"] > 0.0

    def critic_only(self, loss):
        loss.backward()
        for p in self.actor.parameters():
            p.grad = None  # Adam skips parameters without a gradient
        self.optimizer.step()

    monkeypatch.setattr(HotPPO, "_step", critic_only)
    runs = str(tmp_path / "runs")
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "3",
                 "--runs", runs, "--run-name", "still", "--no-eval", "--save-interval", "10"]) == 0
    with open(os.path.join(runs, "still", "train_summary.json")) as f:
        assert json.loads(f.readline())["actor_max_change"] == 0.0
    assert "left every actor parameter as it was" in capsys.readouterr().out


def test_time_budget_stops_cleanly_and_checkpoints(data, tmp_path):
    import torch

    from hot_warp.train import main

    runs = str(tmp_path / "runs")
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1000",
                 "--max-minutes", "0.05", "--runs", runs, "--run-name", "budget", "--no-eval", "--save-interval", "1000"]) == 0
    run = os.path.join(runs, "budget")
    with open(os.path.join(run, "train_summary.json")) as f:
        s = json.loads(f.readline())
    assert 0 < s["iterations_this_run"] < 1000
    last = s["iterations_this_run"] - 1
    assert torch.load(os.path.join(run, f"model_{last}.pt"), weights_only=True)["iter"] == last
    assert len(glob.glob(os.path.join(run, "events.out.tfevents.*"))) == 1  # one TensorBoard file per run


def test_sigterm_stops_at_an_iteration_boundary_and_checkpoints(data, tmp_path, monkeypatch, capsys):
    import signal

    import torch

    import hot_warp.policy as policy
    import hot_warp.train as train
    from hot_warp.runs import stop_on_sigterm

    def install_and_signal(vec, who):
        # SIGTERM arrives during the third rollout's boundary, as `timeout` would send it mid-run
        state = stop_on_sigterm(vec, who)
        vec.iteration_hooks.append(lambda n: os.kill(os.getpid(), signal.SIGTERM) if n == 3 else None)
        return state

    monkeypatch.setattr(policy, "stop_on_sigterm", install_and_signal)
    before = signal.getsignal(signal.SIGTERM)
    runs = str(tmp_path / "runs")
    assert train.main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations",
                       "1000", "--runs", runs, "--run-name", "term", "--save-interval", "1000"]) == 0
    assert signal.getsignal(signal.SIGTERM) is before  # the previous handler is back
    run = os.path.join(runs, "term")
    with open(os.path.join(run, "train_summary.json")) as f:
        s = json.loads(f.readline())
    assert s["iterations_this_run"] == 2  # the third rollout's update is dropped
    assert torch.load(os.path.join(run, "model_1.pt"), weights_only=True)["iter"] == 1
    assert not os.path.exists(os.path.join(run, "eval.json"))  # a signalled run skips the evaluation
    assert "SIGTERM after 2 iterations" in capsys.readouterr().out


def test_warm_start_fits_the_actor_to_the_open_loop_action(data):
    """DAgger towards the Open-Loop controller: the actor's action error on labelled states drops."""
    import torch
    import warp as wp
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict

    from hot_warp.config import EnvConfig
    from hot_warp.env import TrackingEnv
    from hot_warp.policy import rsl_rl_config
    from hot_warp.runs import load_split
    from hot_warp.warmstart import warm_start_actor

    torch.manual_seed(0)
    env = TrackingEnv(EnvConfig(num_envs=8, device="cpu", perturb_scale=0.0), load_split(data, "train"))
    t = env.torch
    cfg = rsl_rl_config({"num_steps_per_env": 4, "num_mini_batches": 1, "num_learning_epochs": 1, "learning_rate": 1e-3,
                         "hidden_dims": [64, 64], "value_loss_coef": 1.0}, 0)["actor"]
    cfg.pop("class_name")
    actor = MLPModel(TensorDict({"policy": t["obs"]}, batch_size=[8]), {"actor": ["policy"]}, "actor", env.num_actions, **cfg)
    label = wp.zeros((8, env.num_actions), dtype=float, device="cpu")

    def action_error():
        env.reset()
        env.open_loop_actions(label)
        with torch.no_grad():
            actor.eval()
            return float(torch.mean((actor(TensorDict({"policy": t["obs"]}, batch_size=[8])) - wp.to_torch(label)) ** 2))

    before = action_error()
    summary = warm_start_actor(env, actor, iterations=3, steps=8, epochs=30, minibatch=64, lr=3e-3, log=lambda _: None)
    after = action_error()
    assert summary["samples"] == 3 * 8 * 8 and len(summary["history"]) == 3
    assert [h["beta"] for h in summary["history"]] == [1.0, 0.5, 0.0]
    assert after < 0.25 * before, (before, after)
    assert summary["final_mse"] < 0.25 * before
    # the adapter-facing state is clean: reward sums cleared, every world restarted
    assert float(t["clip_reward_count"].sum()) == 0.0


def test_train_with_warm_start_keeps_the_actor_fixed_while_frozen(data, tmp_path):
    import torch

    from hot_warp.train import main

    runs = str(tmp_path)
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "3",
                 "--runs", runs, "--no-eval", "--save-interval", "1", "--warm-start", "2", "--freeze-iterations", "2",
                 "--run-name", "ws"]) == 0
    run_dir = os.path.join(runs, "ws")
    with open(os.path.join(run_dir, "warm_start.json")) as f:
        ws = json.load(f)
    assert ws["iterations"] == 2 and ws["freeze_iterations"] == 2 and np.isfinite(ws["final_mse"])
    ck = [torch.load(os.path.join(run_dir, f"model_{i}.pt"), weights_only=True) for i in range(3)]

    def same(a, b, key):
        return all(torch.equal(a[key][k], b[key][k]) for k in a[key] if not k.startswith("obs_normalizer"))

    assert same(ck[0], ck[1], "actor_state_dict")  # two critic-only updates
    assert not same(ck[0], ck[1], "critic_state_dict")
    assert not same(ck[1], ck[2], "actor_state_dict")  # the third update trains the actor again


def test_run_moved_by_its_parts_resumes_on_another_dataset_path(run, data, tmp_path):
    """bench/gpu/run_parts.sh carries a run between machines: pack → unpack rebuilds config, newest checkpoint (with its
    optimizer state) and events byte for byte, and ``--resume RUN --data NEW`` continues it where the saved data path
    is gone."""
    import shutil
    import subprocess

    import torch

    from hot_warp.runs import latest_checkpoint
    from hot_warp.train import main

    script = os.path.join(os.path.dirname(__file__), "..", "bench", "gpu", "run_parts.sh")
    ckpt = latest_checkpoint(run)
    subprocess.run(["bash", script, "pack", run, str(tmp_path / "out")], check=True, capture_output=True)
    assert glob.glob(str(tmp_path / "out" / "run.tar.part*"))
    moved = str(tmp_path / "moved")
    subprocess.run(["bash", script, "unpack", str(tmp_path / "out" / "run.tar"), moved], check=True, capture_output=True)
    name = os.path.basename(ckpt)
    assert sorted(os.listdir(moved)) == sorted(["config.json", name] + [os.path.basename(e) for e in glob.glob(os.path.join(run, "events.*"))])
    with open(ckpt, "rb") as a, open(os.path.join(moved, name), "rb") as b:
        assert a.read() == b.read()
    assert "optimizer_state_dict" in torch.load(os.path.join(moved, name), weights_only=True)
    bad = subprocess.run(["bash", script, "unpack", str(tmp_path / "none" / "run.tar"), str(tmp_path / "x")], capture_output=True, text=True)
    assert bad.returncode != 0 and "no parts" in bad.stderr

    new_data = str(tmp_path / "data_elsewhere")
    shutil.copytree(data, new_data)
    with open(os.path.join(moved, "config.json")) as f:
        cfg = json.load(f)
    cfg["data"] = str(tmp_path / "gone")  # the machine the run came from
    with open(os.path.join(moved, "config.json"), "w") as f:
        json.dump(cfg, f)
    it = int(name[len("model_") : -len(".pt")])
    other = str(tmp_path / "other_data")  # another dataset (4 clips, not 3) is refused, not silently resumed on
    _dataset(other, "train", clips=4)
    _dataset(other, "test", clips=2)
    with pytest.raises(SystemExit, match="training clips"):
        main(["--resume", moved, "--data", other, "--max-iterations", "1", "--no-eval"])
    assert main(["--resume", moved, "--data", new_data, "--max-iterations", "1", "--no-eval"]) == 0
    assert torch.load(os.path.join(moved, f"model_{it + 1}.pt"), weights_only=True)["iter"] == it + 1


def test_anchor_schedule_skips_frozen_updates_and_resumes(data, tmp_path):
    """The Open-Loop anchor (hot_warp/anchor.py): no pass while the actor is frozen, then its weight decays per
    update, is saved in each checkpoint and continues from there on resume; its label MSE is finite."""
    import torch

    from hot_warp.train import main

    runs = str(tmp_path)
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "3",
                 "--runs", runs, "--no-eval", "--save-interval", "1", "--warm-start", "1", "--freeze-iterations", "1",
                 "--anchor-weight", "1.0", "--anchor-decay", "0.5", "--run-name", "anc"]) == 0
    run_dir = os.path.join(runs, "anc")
    weights = [torch.load(os.path.join(run_dir, f"model_{i}.pt"), weights_only=True)["anchor_state"]["weight"] for i in range(3)]
    assert weights == [1.0, 0.5, 0.25]
    assert main(["--resume", run_dir, "--max-iterations", "1", "--no-eval"]) == 0
    assert torch.load(os.path.join(run_dir, "model_3.pt"), weights_only=True)["anchor_state"]["weight"] == 0.125
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    by_step = {}
    for path in glob.glob(os.path.join(run_dir, "events.out.tfevents.*")):  # the resume writes a second file
        ea = EventAccumulator(path)
        ea.Reload()
        for tag in ea.Tags()["scalars"]:
            if tag.endswith("anchor_mse"):
                by_step.update({e.step: e.value for e in ea.Scalars(tag)})
    vals = [by_step[k] for k in sorted(by_step)]
    assert len(vals) == 4 and vals[0] == 0.0 and all(np.isfinite(v) and v > 0 for v in vals[1:])


def test_vecenv_zeroes_and_counts_nonfinite_observations(data):
    import torch

    from hot_warp.config import EnvConfig
    from hot_warp.env import TrackingEnv
    from hot_warp.runs import load_split
    from hot_warp.vecenv import HotVecEnv

    env = TrackingEnv(EnvConfig(num_envs=4, device="cpu", perturb_scale=0.0), load_split(data, "train"))
    vec = HotVecEnv(env, 4)
    env.torch["obs"][1, 3] = float("nan")
    env.torch["obs"][2, 0] = float("inf")
    env.torch["privileged"][0, 5] = float("-inf")
    td = vec._snapshot()
    assert torch.isfinite(td["policy"]).all() and torch.isfinite(td["privileged"]).all()
    assert int(vec._nonfinite_obs) == 2
    assert float(td["policy"][1, 3]) == 0.0
    _, _, _, extras = vec.step(torch.zeros(4, env.num_actions))
    assert "/sim/nonfinite_obs" in extras["log"]


@pytest.mark.parametrize("n", [1, 3])
def test_vecenv_snapshots_are_world_major_copies(data, n):
    """The env's observation buffers are feature-major ([O, N]); the adapter hands rsl-rl contiguous [N, O] copies,
    never the env's memory (with N = 1 a transposed view counts as contiguous, so a plain .contiguous() would alias)."""
    import torch

    from hot_warp.config import EnvConfig
    from hot_warp.env import TrackingEnv
    from hot_warp.runs import load_split
    from hot_warp.vecenv import HotVecEnv

    env = TrackingEnv(EnvConfig(num_envs=n, device="cpu", perturb_scale=0.0), load_split(data, "train"))
    vec = HotVecEnv(env, n)
    env_ptrs = {env.obs.ptr, env.privileged.ptr}
    assert env.obs.shape == (env.num_obs, n) and env.torch["obs"].shape == (n, env.num_obs)
    seen = set()
    for td in vec._pingpong:
        for key, width in (("policy", env.num_obs), ("privileged", env.num_privileged)):
            x = td[key]
            assert x.shape == (n, width) and x.is_contiguous() and x.data_ptr() not in env_ptrs | seen
            seen.add(x.data_ptr())
    obs, _, _, _ = vec.step(torch.zeros(n, env.num_actions))
    assert torch.equal(obs["policy"], env.torch["obs"]) and torch.equal(obs["privileged"], env.torch["privileged"])
    assert torch.isfinite(obs["policy"]).all() and obs["policy"].abs().sum() > 0


def test_logged_reward_terms_skip_blown_up_worlds(data):
    """A world whose state goes non-finite must not turn the logged per-term reward means into NaN (in the
    session-6 GPU run every /reward/<term> but two read NaN for the whole run)."""
    import torch

    from hot_warp.config import EnvConfig
    from hot_warp.env import TrackingEnv
    from hot_warp.runs import load_split
    from hot_warp.vecenv import HotVecEnv

    env = TrackingEnv(EnvConfig(num_envs=3, device="cpu", perturb_scale=0.0), load_split(data, "train"))
    vec = HotVecEnv(env, 4)
    q = env.state_0.joint_q.numpy()
    q[env.coords_per_world + 1] = np.nan  # world 1's wrist y
    env.state_0.joint_q.assign(q)
    _, _, _, extras = vec.step(torch.zeros(3, env.num_actions))
    assert float(extras["log"]["/metrics/nonfinite_resets"]) == 1.0
    terms = {k: float(v) for k, v in extras["log"].items() if k.startswith("/reward/")}
    assert len(terms) == len(env.term_names) + 1
    assert all(np.isfinite(v) and 0.0 <= v <= 1.0 for v in terms.values()), terms


def test_logged_errors_skip_blown_up_worlds():
    """The per-step error means leave out non-finite entries and worlds flagged as blown up (a world that is only
    too fast has huge but finite errors)."""
    import torch

    from hot_warp.vecenv import _finite_mean

    x = torch.tensor([1.0, 3.0, float("nan"), 500.0])
    assert _finite_mean(x).item() == pytest.approx(504.0 / 3.0)
    assert _finite_mean(x, torch.tensor([True, True, True, False])).item() == pytest.approx(2.0)
    assert _finite_mean(x, torch.zeros(4, dtype=torch.bool)).item() == 0.0


def test_train_record_from_tensorboard_scalars(run, tmp_path):
    import importlib.util

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = importlib.util.spec_from_file_location("train_record", os.path.join(root, "bench", "train_record.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "rec.json"
    assert mod.main([run, "--device", "cpu", "--label", "mano_bottle_freemove", "--config", os.path.join(run, "config.json"),
                     "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    with open(os.path.join(run, "config.json")) as f:
        cfg = json.load(f)
    # the module's run has 2 iterations, or 3 once the resume test has continued it
    its = rec["iterations_logged"]
    assert its in (2, 3) and rec["first_iteration"] == 0 and rec["last_iteration"] == its - 1
    assert rec["env_steps"] == its * cfg["env"]["num_envs"] * cfg["preset"]["num_steps_per_env"]
    assert rec["env_steps_per_s_incl_learning_median"] > 0 and rec["ppo_wall_s"] >= 0 and rec["processes"] >= 1
    assert 0.0 <= rec["frame_success_last"] <= 1.0
    assert out.with_suffix(".md").read_text().startswith("# Training record")


def test_rollout_from_mid_clip_starts_runs_each_start_to_its_horizon(data):
    """``rollout(starts=..., horizon=...)`` (as the deleted rsi_open_loop probe used it, docs/experiments/clip-refinement.md) starts worlds at the given frames in the
    reference state, runs each for min(horizon, frames left), skips starts past a clip's last frame, and with the
    defaults is the eval's frame-0 rollout."""
    from hot_warp.config import EnvConfig
    from hot_warp.evaluation import make_eval_env, rollout
    from hot_warp.runs import load_split

    ds = load_split(data, "test")
    env = make_eval_env(EnvConfig(device="cpu"), ds, 8, 0.3)
    T = int(ds.clip_len[0])  # 40-frame hover clips: every frame is tracked
    out = rollout(env, [0, 1], 1, None, starts=(0, T - 5, T - 1), horizon=10)
    for c in (0, 1):
        assert [(r["start"], r["frames"], r["tracked"]) for r in out[c]] == [(0, 10, 10), (T - 5, 4, 4)]
        assert all(r["success_frames"] == r["frames"] for r in out[c])
    full = rollout(env, [0, 1], 1)
    assert [(r["start"], r["frames"]) for c in (0, 1) for r in full[c]] == [(0, T - 1)] * 2


def test_full_reset_forgets_the_previous_rollout(data):
    """With the same seed and step counter, an Open-Loop rollout after ``env.reset`` does not depend on what the env
    ran before (eval runs HOT, then Open-Loop, in one env: before the solver's warm start was cleared on reset,
    Open-Loop's numbers moved with the checkpoint, 72.4% vs 72.6% SR in two session-6 evals)."""
    import torch

    from hot_warp.config import EnvConfig
    from hot_warp.env import TrackingEnv
    from hot_warp.runs import load_split

    ds = load_split(data, "train")
    env = TrackingEnv(EnvConfig(num_envs=4, device="cpu", perturb_scale=0.3), ds)
    clips = np.arange(4) % len(ds.clip_start)

    def open_loop(before: int, actions_seed: int = 0):
        env.reset(clips=clips, frames=0)
        g = torch.Generator().manual_seed(actions_seed)
        for _ in range(before):
            env.step(torch.rand((4, env.num_actions), generator=g) * 2.0 - 1.0)
        env.seed = 5
        env.step_counter.fill_(1000)  # the perturbation draws key on (seed, step counter): hold both fixed
        env.reset(clips=clips, frames=0)
        out = []
        for _ in range(6):
            env.step(open_loop=True)
            out.append(env.state_0.body_q.numpy().copy())
        return np.array(out)

    ref = open_loop(0)
    np.testing.assert_array_equal(ref, open_loop(20, 20))  # random actions before (these touch the object)
    np.testing.assert_array_equal(ref, open_loop(20, 1))


def test_residual_to_reference_starts_as_the_open_loop_controller(data, tmp_path):
    """--residual-to-reference: the zeroed actor (model_0, critic-only update) tracks exactly like Open-Loop (same
    eval run, no perturbation); the next update moves the actor off zero."""
    import torch

    from hot_warp.evaluation import evaluate_checkpoint
    from hot_warp.train import main

    runs = str(tmp_path)
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "2",
                 "--runs", runs, "--no-eval", "--save-interval", "1", "--residual-to-reference", "--freeze-iterations", "1",
                 "--run-name", "res"]) == 0
    run_dir = os.path.join(runs, "res")
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["env"]["action"]["wrist_feedforward"] and cfg["env"]["action"]["finger_residual"] == 0.5
    assert cfg["preset"]["warm_start"] == 0 and cfg["preset"]["actor_init"] == "zero_output"
    assert not os.path.exists(os.path.join(run_dir, "warm_start.json"))
    ck = [torch.load(os.path.join(run_dir, f"model_{i}.pt"), weights_only=True)["actor_state_dict"] for i in range(2)]
    last = [k for k in ck[0] if k.startswith("mlp.") and k.endswith(".weight")][-1]
    assert torch.count_nonzero(ck[0][last]) == 0 and torch.count_nonzero(ck[0][last.replace("weight", "bias")]) == 0
    assert torch.count_nonzero(ck[1][last]) > 0
    rep = evaluate_checkpoint(os.path.join(run_dir, "model_0.pt"), ClipDataset.load(os.path.join(data, "test")), seeds=1,
                              device="cpu", num_envs=2, perturb_scale=0.0)["methods"]
    hot, ol = rep["hot"]["per_skill"]["freemove"], rep["open_loop_squeezed"]["per_skill"]["freemove"]
    assert hot["sr"] == ol["sr"] and hot["frames"] == ol["frames"]
    for k in ("e_op_cm", "e_or_deg", "e_h_cm"):
        assert abs(hot[k] - ol[k]) <= 1e-3 * max(1.0, abs(ol[k])), (k, hot[k], ol[k])
    hot, ol = rep["hot"]["paper"]["per_skill"]["freemove"], rep["open_loop_squeezed"]["paper"]["per_skill"]["freemove"]
    assert hot["sr"] == ol["sr"] and abs(hot["e_op_cm"] - ol["e_op_cm"]) <= 1e-3 * max(1.0, ol["e_op_cm"])


def test_saved_config_without_error_form_keeps_the_squared_reward():
    """A run saved before session 10 (no error_form in its config.json) resumes with the reward it trained with."""
    from hot_warp.config import EnvConfig, from_dict, to_dict

    d = to_dict(EnvConfig())
    assert d["reward"]["error_form"] == "hand"
    assert from_dict(EnvConfig, d).reward.error_form == "hand"
    del d["reward"]["error_form"]
    assert from_dict(EnvConfig, d).reward.error_form == "squared"


def test_cpu_preset_starts_as_open_loop_unless_told_otherwise(data, tmp_path):
    """The gpu/cpu presets default to the residual start (no warm start); --no-residual-to-reference restores the
    absolute finger targets and the preset's warm start."""
    from hot_warp.policy import PRESETS
    from hot_warp.train import main

    assert PRESETS["gpu"]["residual_to_reference"] and PRESETS["cpu"]["residual_to_reference"]
    assert not PRESETS["paper"].get("residual_to_reference", False)
    runs = str(tmp_path)
    common = ["--data", data, "--skills", "freemove", "--preset", "cpu", "--num-envs", "4", "--device", "cpu",
              "--max-iterations", "1", "--runs", runs, "--no-eval", "--validation-clips", "0"]
    assert main(common + ["--run-name", "default"]) == 0
    assert main(common + ["--run-name", "absolute", "--no-residual-to-reference", "--warm-start", "1", "--warm-start-updates", "2"]) == 0
    cfgs = {}
    for name in ("default", "absolute"):
        with open(os.path.join(runs, name, "config.json")) as f:
            cfgs[name] = json.load(f)
    d, a = cfgs["default"], cfgs["absolute"]
    assert d["preset"]["residual_to_reference"] and d["preset"]["warm_start"] == 0 and d["env"]["action"]["finger_residual"] > 0
    assert not os.path.exists(os.path.join(runs, "default", "warm_start.json"))
    assert not a["preset"]["residual_to_reference"] and a["env"]["action"]["finger_residual"] == 0.0
    assert not a["env"]["action"]["wrist_feedforward"] and os.path.exists(os.path.join(runs, "absolute", "warm_start.json"))


def test_validation_keeps_the_final_policy_only_if_better_than_its_start(data, tmp_path, monkeypatch):
    """--validation-clips N holds N training clips out, writes start.pt (the policy before any update) and evaluates on
    the test split the final policy where it beats start.pt on the held-out clips beyond the noise, else start.pt."""
    import hot_warp.train as train_cli

    runs = str(tmp_path)
    common = ["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1",
              "--runs", runs, "--eval-seeds", "1", "--validation-clips", "1"]
    assert train_cli.main(common + ["--run-name", "real"]) == 0
    run = os.path.join(runs, "real")
    with open(os.path.join(run, "config.json")) as f:
        cfg = json.load(f)
    (val,), (kept_clips,) = cfg["validation_clips"], cfg["train_clips"]
    assert len(val) == 1 and len(kept_clips) == 2 and not set(val) & set(kept_clips)
    with open(os.path.join(run, "validation.json")) as f:
        v = json.load(f)
    ck = v["checkpoints"]
    assert v["clips"] == 1 and v["rollouts"] == 1 and ck["start"] == os.path.join(run, "start.pt") and os.path.exists(ck["start"])
    assert v["gain_se"] == float("inf") and v["kept"] == ck["start"]  # one rollout is no evidence
    with open(os.path.join(run, "eval.json")) as f:
        assert json.load(f)["checkpoint"] == ck["start"]
    with open(ck["start"], "rb") as f:
        start_bytes = f.read()
    # a resume keeps the run's held-out clips and validates against the start it saved first (not a new one)
    assert train_cli.main(["--resume", run, "--data", data, "--device", "cpu", "--max-iterations", "1", "--eval-seeds", "1"]) == 0
    with open(os.path.join(run, "config.json")) as f:
        resumed = json.load(f)
    assert resumed["validation_clips"] == [val] and resumed["train_clips"] == [kept_clips]
    with open(os.path.join(run, "validation.json")) as f:
        v = json.load(f)
    assert v["checkpoints"]["start"] == ck["start"] and v["checkpoints"]["final"].endswith("model_1.pt")
    with open(ck["start"], "rb") as f:
        assert f.read() == start_bytes

    for name, final_frames, kept in (("better", [60, 58, 61, 55], "model_0.pt"), ("noise", [60, 40, 60, 45], "start.pt"),
                                     ("worse", [40, 42, 39, 45], "start.pt")):
        monkeypatch.setattr(train_cli, "Validator", fake_validator({"model_0.pt": final_frames}))
        assert train_cli.main(common + ["--run-name", name]) == 0
        with open(os.path.join(runs, name, "eval.json")) as f:
            assert json.load(f)["checkpoint"] == os.path.join(runs, name, kept), name


def fake_validator(frames_of: dict, paper_of: dict | None = None):
    """A stand-in for :class:`hot_warp.evaluation.Validator`: 4 paired rollouts of 100 frames, the start succeeding
    on 50 of each and passing no episode; a checkpoint named in ``frames_of`` (by file name) succeeds on those frames
    and passes the episodes of ``paper_of`` (default: none); any other is the start."""
    start = {"success_frames": [50] * 4, "frames": [100] * 4, "paper_success": [False] * 4}

    class Fake:
        def __init__(self, *args, **kwargs):
            pass

        def rollouts(self, checkpoint, name="checkpoint"):
            base = os.path.basename(checkpoint)
            if base not in frames_of:
                return dict(start)
            return dict(start, success_frames=list(frames_of[base]), paper_success=list((paper_of or {}).get(base, [False] * 4)))

    return Fake


def test_periodic_validation_records_a_curve_and_keeps_the_best_check(data, tmp_path, monkeypatch):
    """--validate-every N checks the policy every N iterations on the held-out clips (validation_curve.jsonl, one line
    a check, the final checkpoint not twice) and the run's result is the passing check with the highest paper SR
    (best.pt, best.json), evaluated on the test split; a check within the noise never replaces the start."""
    import hot_warp.train as train_cli

    runs = str(tmp_path)
    common = ["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "4",
              "--runs", runs, "--eval-seeds", "1", "--validation-clips", "1", "--validate-every", "1"]
    # the real checks: iterations 1, 2, 3 (the final), each beside the start on the one held-out clip
    assert train_cli.main(common + ["--run-name", "real"]) == 0
    run = os.path.join(runs, "real")
    with open(os.path.join(run, "validation_curve.jsonl")) as f:
        curve = [json.loads(line) for line in f]
    assert [e["iteration"] for e in curve] == [1, 2, 3]
    assert all(e["rollouts"] == 1 and not e["passes"] for e in curve)  # one rollout is no evidence
    assert all(e["start_frame_sr"] == curve[0]["start_frame_sr"] for e in curve)  # the same start rollouts every time
    with open(os.path.join(run, "best.json")) as f:
        assert json.load(f)["checkpoint"] == os.path.join(run, "start.pt")
    with open(os.path.join(run, "best.pt"), "rb") as f, open(os.path.join(run, "start.pt"), "rb") as g:
        assert f.read() == g.read()
    with open(os.path.join(run, "eval.json")) as f:
        assert json.load(f)["checkpoint"] == os.path.join(run, "start.pt")

    # iteration 1 passes, iteration 2 passes with more episodes, the final one is better by frames but not by episodes
    frames = {"model_1.pt": [60, 58, 61, 55], "model_2.pt": [56, 57, 55, 58], "model_3.pt": [70, 72, 69, 71]}
    paper = {"model_1.pt": [True, False, False, False], "model_2.pt": [True, True, False, False]}
    monkeypatch.setattr(train_cli, "Validator", fake_validator(frames, paper))
    assert train_cli.main(common + ["--run-name", "fake"]) == 0
    run = os.path.join(runs, "fake")
    with open(os.path.join(run, "validation_curve.jsonl")) as f:
        curve = [json.loads(line) for line in f]
    assert [(e["iteration"], e["passes"]) for e in curve] == [(1, True), (2, True), (3, True)]
    with open(os.path.join(run, "best.json")) as f:
        best = json.load(f)
    assert best["iteration"] == 2 and best["paper_sr"] == 0.5
    with open(os.path.join(run, "best.pt"), "rb") as f, open(os.path.join(run, "model_2.pt"), "rb") as g:
        assert f.read() == g.read()
    with open(os.path.join(run, "eval.json")) as f:
        assert json.load(f)["checkpoint"] == os.path.join(run, "model_2.pt")
    with open(os.path.join(run, "validation.json")) as f:
        v = json.load(f)
    assert v["kept_iteration"] == 2 and v["checkpoints"]["final"].endswith("model_3.pt")

    # an eval of best.pt (bench/gpu/teachers.sh's) says which check it is
    from hot_warp.eval import main as eval_main

    out = os.path.join(run, "eval_best.json")
    assert eval_main(["--checkpoint", os.path.join(run, "best.pt"), "--data", os.path.join(data, "test"), "--seeds", "1",
                      "--json", out]) == 0
    with open(out) as f:
        assert json.load(f)["best"] == {"iteration": 2, "frame_sr": 0.565, "paper_sr": 0.5, "start_frame_sr": 0.5,
                                        "start_paper_sr": 0.0, "rollouts": 4}
    with open(os.path.splitext(out)[0] + ".md") as f:
        assert "best.pt is iteration 2: on the run's held-out training clips 56.5% frame SR / 50.0% paper SR" in f.read()


@pytest.mark.parametrize(("field", "value"), [("finger_residual", 0.5), ("wrist_around_reference", True)])
def test_distillation_refuses_teachers_with_different_action_maps(run, data, tmp_path, field, value):
    """A residual teacher's actions are not an absolute teacher's, nor an around-reference wrist's an accumulated one's:
    one student cannot imitate both."""
    import shutil

    from hot_warp.distill import main

    other = str(tmp_path / "residual_teacher")
    shutil.copytree(run, other)
    with open(os.path.join(other, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["env"]["action"][field] != value
    cfg["env"]["action"][field] = value
    with open(os.path.join(other, "config.json"), "w") as f:
        json.dump(cfg, f)
    with pytest.raises(SystemExit, match="another action map"):
        main(["--teachers", run, other, "--data", data, "--max-iterations", "1", "--runs", str(tmp_path / "d"), "--device", "cpu"])


def test_reward_weight_overrides_are_checked():
    """--reward-weight KEY=VALUE sets numeric RewardConfig fields and names the field or value it cannot use."""
    from hot_warp.train import _reward_weights

    assert _reward_weights(["lam_p=40", "lam-wp=35.5"]) == {"lam_p": 40.0, "lam_wp": 35.5}
    assert _reward_weights([]) == {}
    with pytest.raises(SystemExit, match="lam_q=1.*lam_contact"):
        _reward_weights(["lam_q=1"])
    with pytest.raises(SystemExit, match="error_form"):  # a string field is not a weight
        _reward_weights(["error_form=1"])
    with pytest.raises(SystemExit, match="lam_p: 'x'"):
        _reward_weights(["lam_p=x"])
    with pytest.raises(SystemExit, match="lam_p must be >= 0"):
        _reward_weights(["lam_p=-1"])
    with pytest.raises(SystemExit, match="not KEY=VALUE"):
        _reward_weights(["lam_p"])


def test_termination_flags_reach_the_env_and_are_checked():
    """--termination KEY=VALUE sets a failure threshold of TerminationConfig; a bad key or value is named."""
    from hot_warp.config import EnvConfig
    from hot_warp.policy import apply_overrides
    from hot_warp.train import env_overrides, parse_args

    out = env_overrides(parse_args(["--termination", "fail_obj_pos=0.05", "--termination", "fail-obj-rot=0.5236"]))
    assert out["termination"] == {"fail_obj_pos": 0.05, "fail_obj_rot": 0.5236}
    cfg = apply_overrides(EnvConfig(), out)
    assert (cfg.termination.fail_obj_pos, cfg.termination.fail_hand, cfg.termination.fail_obj_rot) == (0.05, 0.10, 0.5236)
    assert "termination" not in env_overrides(parse_args([]))
    with pytest.raises(SystemExit, match="success_obj_pos=1.*fail_hand, fail_obj_pos, fail_obj_rot"):
        env_overrides(parse_args(["--termination", "success_obj_pos=1"]))
    with pytest.raises(SystemExit, match="fail_hand must be > 0"):
        env_overrides(parse_args(["--termination", "fail_hand=0"]))


def test_action_std_sets_the_fixed_exploration_noise(tmp_path):
    """--action-std replaces the paper's fixed std 0.055 in the preset, the actor's distribution and its checkpoint;
    --wrist-action-std the std of the 6 wrist components alone."""
    import torch

    from hot_warp.policy import ACTION_STD, rsl_rl_config
    from hot_warp.train import parse_args, training_preset

    preset = training_preset(parse_args(["--action-std", "0.02"]), "cpu")
    assert preset["action_std"] == 0.02 and rsl_rl_config(preset, 0)["actor"]["distribution_cfg"]["init_std"] == 0.02
    assert rsl_rl_config(training_preset(parse_args([]), "cpu"), 0)["actor"]["distribution_cfg"]["init_std"] == ACTION_STD
    with pytest.raises(SystemExit, match="--action-std must be > 0"):
        training_preset(parse_args(["--action-std", "0"]), "cpu")
    with pytest.raises(SystemExit, match="--wrist-action-std must be > 0"):
        training_preset(parse_args(["--wrist-action-std", "-1"]), "cpu")
    _, run = tiny_residual_run(tmp_path, "--action-std", "0.02", "--wrist-action-std", "0.005")
    for name in ("start.pt", "model_0.pt"):
        std = torch.load(os.path.join(run, name), map_location="cpu", weights_only=False)["actor_state_dict"]["distribution.std_param"]
        assert torch.allclose(std[:6], torch.full_like(std[:6], 0.005)) and torch.allclose(std[6:], torch.full_like(std[6:], 0.02))


def test_episode_flags_reach_the_env_and_are_checked():
    """--episode-length and --first-frame-prob set their EnvConfig fields; a value out of range is named."""
    from hot_warp.train import env_overrides, parse_args

    out = env_overrides(parse_args(["--episode-length", "100", "--first-frame-prob", "0.5"]))
    assert out["episode_length"] == 100 and out["first_frame_prob"] == 0.5
    assert "episode_length" not in env_overrides(parse_args([]))
    with pytest.raises(SystemExit, match="--episode-length must be >= 2"):
        env_overrides(parse_args(["--episode-length", "1"]))
    with pytest.raises(SystemExit, match=r"--first-frame-prob must be in \[0, 1\]"):
        env_overrides(parse_args(["--first-frame-prob", "1.5"]))


def test_skill_overrides_are_checked_and_reach_the_skill_terms():
    """--skill-override SKILL.FIELD=VALUE fills EnvConfig.skill_overrides, which skill_terms reads before the record;
    a bad skill, field or value is named."""
    from hot_warp.config import EnvConfig, SkillOverride, skill_terms
    from hot_warp.policy import apply_overrides
    from hot_warp.train import _skill_overrides

    over = _skill_overrides(["regrasp.lam_p=100", "regrasp.perturb_prob=0.25", "rotate.lam_r=7"])
    assert over == {"regrasp": SkillOverride(lam_p=100.0, perturb_prob=0.25), "rotate": SkillOverride(lam_r=7.0)}
    cfg = apply_overrides(EnvConfig(), {"skill_overrides": over})
    base = skill_terms(EnvConfig(), "regrasp")
    terms = skill_terms(cfg, "regrasp")
    assert (terms.lam_p, terms.lam_r, terms.perturb_prob) == (100.0, base.lam_r, 0.25)
    assert skill_terms(cfg, "rotate").lam_r == 7.0 and skill_terms(cfg, "move") == skill_terms(EnvConfig(), "move")
    for bad, message in (("juggle.lam_p=1", "SKILL one of .*regrasp"), ("regrasp.lam_q=1", "lam_p, lam_r, perturb_prob"),
                         ("regrasp.lam_p=x", "'x' is not a number"), ("regrasp.perturb_prob=2", "out of range")):
        with pytest.raises(SystemExit, match=message):
            _skill_overrides([bad])


def test_correlated_exploration_keeps_the_marginal_and_correlates_only_the_fingers():
    """AR(1) noise (hot_warp.exploration): each sample's unit noise is N(0, 1), lag-1 correlation exp(-1/K) on the
    dimensions from ``correlated_from`` on, none before; log_prob is the plain Gaussian's; a new batch size restarts."""
    import math

    import torch
    from torch.distributions import Normal

    from hot_warp.exploration import CorrelatedGaussianDistribution

    torch.manual_seed(0)
    K, n, dim, std = 10.0, 4096, 8, 0.055
    d = CorrelatedGaussianDistribution(dim, correlation_frames=K, correlated_from=6, init_std=std, learn_std=False)
    mean = torch.linspace(-0.5, 0.5, dim).expand(n, dim).contiguous()
    d.update(mean)
    eps = torch.stack([(d.sample() - mean) / std for _ in range(40)])  # (T, n, dim)
    assert abs(float(eps.std()) - 1.0) < 0.02
    assert float(eps.mean().abs()) < 0.02
    lag1 = (eps[1:] * eps[:-1]).mean(dim=(0, 1))
    a = math.exp(-1.0 / K)
    assert torch.all((lag1[6:] - a).abs() < 0.03), lag1
    assert torch.all(lag1[:6].abs() < 0.03), lag1
    x = d.sample()
    assert torch.allclose(d.log_prob(x), Normal(mean, std).log_prob(x).sum(-1))
    d.update(mean[:3])
    assert d.sample().shape == (3, dim)
    with pytest.raises(ValueError, match="correlation_frames"):
        CorrelatedGaussianDistribution(dim, correlation_frames=0.0)
    with pytest.raises(ValueError, match="correlated_from"):
        CorrelatedGaussianDistribution(dim, correlated_from=dim + 1)


def test_noise_resets_for_the_worlds_that_reset():
    """NoiseResettingMLPModel.reset(dones) (PPO calls it after each env step) redraws the correlated noise of the done
    worlds only: their next sample is uncorrelated with the last one, the others' keep lag-1 correlation exp(-1/K)."""
    import math

    import torch
    from tensordict import TensorDict

    from hot_warp.exploration import NoiseResettingMLPModel

    torch.manual_seed(1)
    K, n, dim, std = 10.0, 8192, 8, 0.055
    obs = TensorDict({"policy": torch.zeros(n, 3)}, batch_size=[n])
    actor = NoiseResettingMLPModel(obs, {"actor": ["policy"]}, "actor", dim, hidden_dims=[4], distribution_cfg={
        "class_name": "hot_warp.exploration:CorrelatedGaussianDistribution", "init_std": std, "learn_std": False,
        "correlation_frames": K, "correlated_from": 6})
    with torch.no_grad():
        a0 = actor(obs, stochastic_output=True)
        mu = actor.distribution.mean
        done = torch.zeros(n, dtype=torch.long)
        done[: n // 2] = 1
        actor.reset(done)
        a1 = actor(obs, stochastic_output=True)
    e0, e1 = (a0 - mu) / std, (a1 - mu) / std
    lag_done = (e0[: n // 2, 6:] * e1[: n // 2, 6:]).mean()
    lag_kept = (e0[n // 2:, 6:] * e1[n // 2:, 6:]).mean()
    assert abs(float(lag_done)) < 0.04
    assert abs(float(lag_kept) - math.exp(-1.0 / K)) < 0.04
    assert abs(float(e1.std()) - 1.0) < 0.03
    actor.reset(None)  # rsl-rl's other call form: nothing to do
    with pytest.raises(ValueError, match="worlds"):
        actor.distribution.reset_noise(torch.ones(3))


def test_train_with_correlated_exploration_saves_and_resumes_it(data, tmp_path):
    """--exploration-frames K: the run's preset records K, its actor config names the correlated distribution, the run
    resumes with it, and its checkpoint loads through load_actor."""
    from hot_warp.config import EnvConfig, from_dict
    from hot_warp.env import TrackingEnv
    from hot_warp.exploration import CorrelatedGaussianDistribution
    from hot_warp.policy import load_actor, rsl_rl_config
    from hot_warp.train import main

    runs = str(tmp_path)
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1",
                 "--runs", runs, "--no-eval", "--save-interval", "1", "--exploration-frames", "8", "--run-name", "ar"]) == 0
    run_dir = os.path.join(runs, "ar")
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["preset"]["exploration_frames"] == 8.0
    assert rsl_rl_config(cfg["preset"], 0)["actor"]["class_name"].endswith(":NoiseResettingMLPModel")
    dist = rsl_rl_config(cfg["preset"], 0)["actor"]["distribution_cfg"]
    assert dist["class_name"].endswith(":CorrelatedGaussianDistribution") and dist["correlation_frames"] == 8.0
    assert main(["--resume", run_dir, "--max-iterations", "1", "--no-eval"]) == 0
    assert os.path.exists(os.path.join(run_dir, "model_1.pt"))
    env_cfg = from_dict(EnvConfig, cfg["env"])
    env_cfg.num_envs = 2
    env = TrackingEnv(env_cfg, ClipDataset.load(os.path.join(data, "train")))
    actor = load_actor(os.path.join(run_dir, "model_1.pt"), env, cfg["preset"])
    assert isinstance(actor.distribution, CorrelatedGaussianDistribution)
    with pytest.raises(SystemExit, match="exploration-frames"):
        main(["--data", data, "--preset", "tiny", "--device", "cpu", "--runs", runs, "--exploration-frames", "-1"])


def test_resume_loads_a_cuda_checkpoint_onto_the_cpu(data, tmp_path, monkeypatch):
    """A run saved on CUDA resumes on a CPU-only machine: the runner maps the checkpoint onto its own device. The
    checkpoint is re-saved with CUDA location tags (what torch.save writes on a GPU), which torch.load refuses here
    without a map_location."""
    import torch
    import torch.serialization as ts

    from hot_warp.train import main

    runs = str(tmp_path)
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1",
                 "--runs", runs, "--no-eval", "--save-interval", "1", "--run-name", "gpu_run"]) == 0
    run_dir = os.path.join(runs, "gpu_run")
    ckpt = os.path.join(run_dir, "model_0.pt")
    state = torch.load(ckpt, weights_only=True)
    with monkeypatch.context() as m:
        m.setattr(ts, "location_tag", lambda storage: "cuda:0")
        torch.save(state, ckpt)
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="CUDA"):
            torch.load(ckpt, weights_only=True)
    assert main(["--resume", run_dir, "--max-iterations", "1", "--no-eval"]) == 0
    assert torch.load(os.path.join(run_dir, "model_1.pt"), weights_only=True)["iter"] == 1


def test_distillation_ppo_pass_sees_the_policy_that_acted(run, data, tmp_path, monkeypatch):
    """Once RL is on, PPO's update must run before the behaviour-cloning steps: its ratios divide by the log-probs
    stored when the student acted, so at its entry the actor must still give those log-probs (ratio 1). With the BC
    steps first, every ratio was stale (session 25's GPU student lost 1.3 points of frame success at RL onset)."""
    import torch

    from hot_warp.distill import main
    from hot_warp.ppo import HotPPO as PPO  # the PPO pass the student's algorithm inherits

    original, ratio_err = PPO.update, []

    def spy(self):
        st = self.storage
        with torch.no_grad():
            self.actor(st.observations.flatten(0, 1), stochastic_output=True)
            lp = self.actor.get_output_log_prob(st.actions.flatten(0, 1)).flatten()
        ratio_err.append(float((lp - st.actions_log_prob.flatten()).abs().max()))
        return original(self)

    monkeypatch.setattr(PPO, "update", spy)
    runs = str(tmp_path / "druns")
    # the threshold below any explained variance turns RL on as soon as stage II ends (iteration 2, after 3 updates)
    assert main(["--teachers", run, "--data", data, "--max-iterations", "5", "--stage1-iters", "1", "--stage2-iters", "2",
                 "--ev-threshold=-1e9", "--runs", runs, "--eval-seeds", "1", "--device", "cpu"]) == 0
    assert len(ratio_err) == 3, ratio_err  # PPO ran in iterations 2, 3 and 4
    assert max(ratio_err) < 1e-4, ratio_err


def test_distillation_resume_continues_schedule_and_curves(run, data, tmp_path):
    """distill --resume RUN: the student, optimizer and schedule continue from the newest checkpoint in the same folder
    (the GPU's 10-minute calls), with the run's own teachers and data."""
    import torch

    from hot_warp.distill import main

    runs = str(tmp_path / "druns")
    args = ["--max-iterations", "3", "--stage1-iters", "1", "--stage2-iters", "4", "--runs", runs, "--eval-seeds", "1"]
    assert main(["--teachers", run, "--data", data, "--device", "cpu", *args]) == 0
    (d,) = glob.glob(os.path.join(runs, "distill-*"))
    first = torch.load(os.path.join(d, "model_2.pt"), weights_only=True)
    assert first["iter"] == 2 and first["distill_state"]["iteration"] == 3
    assert main(["--resume", d, "--max-iterations", "2", "--eval-seeds", "1"]) == 0
    assert glob.glob(os.path.join(runs, "distill-*")) == [d]  # no new run folder
    state = torch.load(os.path.join(d, "model_4.pt"), weights_only=True)
    assert state["iter"] == 4 and state["distill_state"]["iteration"] == 5
    assert state["infos"]["env_state"]["sampler"]["iteration"] > first["infos"]["env_state"]["sampler"]["iteration"]
    with open(os.path.join(d, "train_summary.json")) as f:
        s = json.load(f)
    assert s["iterations"] == 5 and s["iterations_this_run"] == 2 and s["resumed_from"].endswith("model_2.pt")
    with open(os.path.join(d, "eval.json")) as f:
        assert {"student", "teachers", "open_loop_squeezed"} <= json.load(f)["methods"].keys()


def test_distillation_resume_with_ev_threshold_turns_rl_on_and_records_it(run, data, tmp_path):
    """A DAgger-only run (--ev-threshold above any explained variance) resumed with --ev-threshold -1e9 turns RL on
    after stage II; the run's config keeps the new threshold and names the checkpoint it holds from, so a plain
    --resume goes on with it."""
    import torch

    from hot_warp.distill import main

    runs = str(tmp_path / "druns")
    assert main(["--teachers", run, "--data", data, "--device", "cpu", "--max-iterations", "3", "--stage1-iters", "1",
                 "--stage2-iters", "2", "--ev-threshold=2", "--runs", runs, "--eval-seeds", "1"]) == 0
    (d,) = glob.glob(os.path.join(runs, "distill-*"))
    assert torch.load(os.path.join(d, "model_2.pt"), weights_only=True)["distill_state"]["rl_enabled"] is False
    assert main(["--resume", d, "--max-iterations", "4", "--ev-threshold=-1e9", "--eval-seeds", "1"]) == 0
    state = torch.load(os.path.join(d, "model_6.pt"), weights_only=True)["distill_state"]
    assert state["rl_enabled"] is True and state["iteration"] == 7
    with open(os.path.join(d, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["ev_threshold"] == -1e9
    assert cfg["ev_threshold_changes"] == [{"from": 2.0, "to": -1e9, "checkpoint": "model_2.pt"}]


def test_distillation_resume_rejects_a_teacher_run(run):
    from hot_warp.distill import main

    with pytest.raises(SystemExit, match="not a distillation run"):
        main(["--resume", run])
