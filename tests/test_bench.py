"""bench/run.py (kernel microbenchmarks): a CPU --quick run gives well-formed, twin-checked records for every
kernel, and a twin that disagrees with its kernel makes the run fail. No timing assertions."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import run as bench_run  # noqa: E402


def test_quick_cpu_run_records(tmp_path):
    out = tmp_path / "kernels.json"
    proc = subprocess.run(
        [sys.executable, os.path.join(REPO, "bench", "run.py"), "--device", "cpu", "--quick", "--json", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + "\n" + proc.stderr[-4000:]
    records = json.loads(out.read_text())
    assert {r["kernel"] for r in records} == set(bench_run.KERNELS)
    assert {r["worlds"] for r in records} == {64, 256}
    assert len(records) == len(bench_run.KERNELS) * 2
    for r in records:
        tag = f"{r['kernel']}/{r['worlds']}"
        for k in ("kernel", "worlds", "device", "time_us", "compile_s", "bytes", "bandwidth_gbs", "bandwidth_fraction", "peak_copy_gbs",
                  "torch_eager_us", "torch_compile_us", "speedup", "launch_bound", "date", "versions"):
            assert k in r, f"{tag}: missing {k}"
        assert r["checked"] is True, tag
        assert r["checked_outputs"], tag
        assert r["device"].startswith("cpu"), tag
        assert r["time_us"] > 0 and math.isfinite(r["time_us"]), tag
        assert r["torch_eager_us"] > 0 and math.isfinite(r["torch_eager_us"]), tag
        assert r["compile_s"] >= 0, tag
        assert isinstance(r["bytes"], int) and r["bytes"] > 0, tag
        assert r["peak_copy_gbs"] > 0, tag
        assert 0 < r["bandwidth_fraction"] < math.inf, tag
        assert r["bandwidth_gbs"] == pytest.approx(r["bytes"] / (r["time_us"] * 1e-6) / 1e9, rel=1e-9), tag
        assert r["speedup"] > 0 and r["speedup"] == pytest.approx(r["torch_eager_us"] / r["time_us"], rel=1e-9), tag
        assert r["launch_bound"] == (r["time_us"] <= bench_run.LAUNCH_BOUND_US), tag
        assert r["torch_compile_us"] is None  # --quick skips torch.compile
        assert set(r["versions"]) == {"warp", "torch", "newton"} and r["versions"]["warp"], tag
        assert r["bytes_formula"], tag
    # bytes grow with the world count
    by = {(r["kernel"], r["worlds"]): r["bytes"] for r in records}
    for k in bench_run.KERNELS:
        assert by[(k, 256)] > by[(k, 64)], k
    md = out.with_suffix(".md").read_text()
    for k in bench_run.KERNELS:
        assert f"| {k} | 64 |" in md and f"| {k} | 256 |" in md, k
    png = out.with_suffix(".png")
    assert png.exists() and png.stat().st_size > 1000


def test_merge_replaces_same_key(tmp_path):
    path = str(tmp_path / "k.json")
    base = dict(device="dev", time_us=1.0, compile_s=0.1, bytes=10, bandwidth_gbs=1.0, bandwidth_fraction=0.5, peak_copy_gbs=2.0,
                torch_eager_us=2.0, torch_compile_us=None, speedup=2.0, launch_bound=True, date="d", checked=True,
                versions={"warp": "x", "torch": "y", "newton": "z"})
    bench_run.write_outputs([dict(base, kernel="compute_reward", worlds=64), dict(base, kernel="compute_reward", worlds=256)], path, "cmd")
    bench_run.write_outputs([dict(base, kernel="compute_reward", worlds=64, time_us=3.0)], path, "cmd")
    merged = json.load(open(path))
    assert len(merged) == 2
    assert {(r["worlds"], r["time_us"]) for r in merged} == {(64, 3.0), (256, 1.0)}


def test_twin_mismatch_fails_loudly(tmp_path, monkeypatch):
    """A twin that is off by one frame must stop the run before any timing is recorded."""
    from bench import kernel_twins as kt

    good = kt.advance_frame

    def wrong(env_frame, env_step, env_last, env_first):
        frame, step, phase = good(env_frame, env_step, env_last, env_first)
        return frame + 1, step, phase

    monkeypatch.setattr(kt, "advance_frame", wrong)
    out = tmp_path / "k.json"
    with pytest.raises(bench_run.CheckError, match="advance_frame"):
        bench_run.main(["--device", "cpu", "--quick", "--no-cold-cache", "--kernels", "advance_frame", "--json", str(out)])
    assert not out.exists()


def test_env_throughput_cpu_record(tmp_path):
    """bench/env_throughput.py on a 4-clip Grasp dataset from the embedded MANO grasp set, 4 worlds, 2 steps: the
    record keeps its old keys, adds the stage breakdown, no-graph time and memory keys, and its times are sane."""
    from bench import env_throughput
    from hot_warp.hop.__main__ import main as hop_main

    data = tmp_path / "clips"
    assert hop_main(["synth", "--hand", "mano", "--object", "bottle", "--skills", "grasp", "--clips", "4", "--workers", "1",
                     "--grasps", os.path.join(REPO, "hop", "data", "grasps_mano_bottle"), "--out", str(data)]) == 0
    out = tmp_path / "et.json"
    assert env_throughput.main(["--data", str(data), "--skill", "grasp", "--worlds", "4", "--steps", "2", "--device", "cpu",
                                "--substeps", "4", "--contact-gap", "0.02", "--json", str(out)]) == 0
    (r,) = json.loads(out.read_text())
    for k in ("hand", "object", "skill", "worlds", "env_steps_per_s", "physics_only_steps_per_s", "mdp_fraction", "step_ms", "compile_s",
              "build_s", "device", "date", "cuda_graph", "step_ms_no_graph", "graph_speedup", "stage_ms", "stage_sum_ms", "stage_timing",
              "steps", "gpu_mem_peak_mb", "gpu_mem_warp_mb", "physics_replay_steps_per_s", "mdp_fraction_replay"):
        assert k in r, k
    assert (r["hand"], r["skill"], r["worlds"], r["steps"]) == ("mano", "grasp", 4, 2)
    assert (r["substeps"], r["contact_gap"]) == (4, 0.02)  # the flags reach the env
    assert r["device"].startswith("cpu")
    assert r["cuda_graph"] is False and r["graph_speedup"] is None
    assert r["gpu_mem_peak_mb"] is None and r["gpu_mem_warp_mb"] is None
    assert list(r["stage_ms"]) == list(env_throughput.STAGES)
    for k in ("env_steps_per_s", "physics_only_steps_per_s", "physics_replay_steps_per_s", "step_ms", "step_ms_no_graph", "compile_s", "stage_sum_ms",
              "obs_snapshot_ms"):
        assert r[k] > 0 and math.isfinite(r[k]), k
    for k, v in r["stage_ms"].items():
        assert v > 0 and math.isfinite(v), k
    assert 0.0 <= r["mdp_fraction"] < 1.0 and 0.0 <= r["mdp_fraction_replay"] < 1.0
    assert r["stage_sum_ms"] == pytest.approx(sum(r["stage_ms"].values()))
    assert r["mdp_fraction_stages"] == pytest.approx(1.0 - r["stage_ms"]["physics"] / r["stage_sum_ms"])
    assert r["env_steps_per_s"] == pytest.approx(4 / (r["step_ms"] * 1e-3))
    md = out.with_suffix(".md").read_text()
    assert "| mano | grasp | 4 |" in md and "| apply_actions | physics |" in md and "MDP share (replay)" in md


def test_physics_replay_kernels_play_the_rows_in_order():
    """The replayed baseline's kernels copy recorded row k into the control on step k and wrap after the last row."""
    import warp as wp

    from bench.physics_replay import advance_counter_kernel, replay_targets_kernel

    rows = np.arange(12, dtype=np.float32).reshape(3, 4)
    recorded = wp.array(rows, dtype=float, device="cpu")
    counter = wp.zeros(1, dtype=int, device="cpu")
    target = wp.zeros(4, dtype=float, device="cpu")
    seen = []
    for _ in range(4):
        wp.launch(replay_targets_kernel, dim=4, inputs=[recorded, counter], outputs=[target], device="cpu")
        wp.launch(advance_counter_kernel, dim=1, inputs=[3, counter], device="cpu")
        seen.append(target.numpy().copy())
    np.testing.assert_array_equal(np.stack(seen), rows[[0, 1, 2, 0]])


def test_grasp_bench_gate_selects_the_hold_test_candidates(tmp_path):
    """bench/grasp_bench.py: the default gate (penetration + contact distance) lets through every grasp that meets all
    three thresholds and the residual-only misses too; the record and its markdown twin say which gate was used."""
    from bench import grasp_bench

    out = tmp_path / "grasp.json"
    base = ["--device", "cpu", "--count", "8", "--steps", "400", "--contacts", "5", "--skip-filter", "--json", str(out)]
    assert grasp_bench.main(base) == 0
    assert grasp_bench.main(base + ["--gate", "all"]) == 0
    geo, full = json.loads(out.read_text())
    assert geo["gate"] == "geometry" and full["gate"] == "all"
    assert geo["candidates"] == full["candidates"] == 8 and geo["valid_thresholds"] == full["valid_thresholds"]  # same seed
    assert full["gate_passed"] == full["valid_thresholds"] <= geo["gate_passed"] and geo["gate_passed"] > 0
    assert geo["valid_fc"] is None and geo["valid"] == 0  # no hold test run
    md = (tmp_path / "grasp.md").read_text()
    assert "| geometry |" in md and "| all |" in md


def test_grasp_bench_gate_threshold_tightens_the_gate_and_rejects_bad_terms(tmp_path, capsys):
    """bench/grasp_bench.py --gate-threshold: a tighter contact distance and an added residual term gate a subset of the
    default gate's candidates (same seed), the record names the thresholds used, and a bad item is refused by name."""
    import pytest

    from bench import grasp_bench

    out = tmp_path / "grasp.json"
    base = ["--device", "cpu", "--count", "8", "--steps", "400", "--contacts", "5", "--skip-filter", "--json", str(out)]
    assert grasp_bench.main(base) == 0
    assert grasp_bench.main(base + ["--gate-threshold", "contact_distance=0.002", "--gate-threshold", "fc_residual=3"]) == 0
    wide, tight = json.loads(out.read_text())
    assert wide["gate_thresholds"] == {"max_penetration": 0.005, "contact_distance": 0.005}
    assert tight["gate_thresholds"] == {"max_penetration": 0.005, "contact_distance": 0.002, "fc_residual": 3.0}
    assert tight["valid_thresholds"] == wide["valid_thresholds"]  # same candidates
    assert tight["gate_passed"] <= wide["gate_passed"]
    t, terms = grasp_bench.gate_thresholds("geometry", ["contact_distance=0.002", "fc_residual=3"])
    assert terms == ("max_penetration", "contact_distance", "fc_residual") and t["contact_distance"] == 0.002
    for bad, word in (("contact=0.1", "contact"), ("fc_residual", "fc_residual"), ("fc_residual=x", "'x'"), ("fc_residual=0", "> 0")):
        with pytest.raises(SystemExit):
            grasp_bench.main(base + ["--gate-threshold", bad])
        assert word in capsys.readouterr().err


def test_grasp_bench_records_the_energy_backend_and_both_backends_run(tmp_path):
    """bench/grasp_bench.py --energy-backend: the Warp kernels (default) and the torch ops both synthesise, and
    the record names the one used (the A/B of the synthesis rate on the GPU)."""
    from bench import grasp_bench

    out = tmp_path / "grasp.json"
    base = ["--device", "cpu", "--count", "4", "--steps", "60", "--contacts", "5", "--skip-filter", "--json", str(out)]
    assert grasp_bench.main(base) == 0
    assert grasp_bench.main(base + ["--energy-backend", "torch"]) == 0
    fast, ref = json.loads(out.read_text())
    assert (fast["energy_backend"], ref["energy_backend"]) == ("warp", "torch")
    assert fast["candidates"] == ref["candidates"] == 4 and fast["synthesis_s"] > 0 and ref["synthesis_s"] > 0
    assert "| warp |" in (tmp_path / "grasp.md").read_text()


def test_objects_script_cpu_end_to_end_and_resume(tmp_path):
    """bench/gpu/objects.sh on the CPU (the GPU call's path at toy sizes): synthesis, gate, hold test, held grasps, rest
    poses and Grasp/Move/Place clips for one object, the results in OUT; a second call keeps what exists."""
    import tarfile

    out, data = tmp_path / "out", tmp_path / "data"
    # the script calls `python` as the GPU machine's environment provides it: here, this interpreter (the venv's)
    path = os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")
    env = dict(os.environ, PATH=path, OUT=str(out), DATA=str(data), DEVICE="cpu", OBJECTS="cube", COUNTS="12", STEPS="500",
               CLIPS="6", WORKERS="1", EMBEDDED="0")
    proc = subprocess.run(["bash", os.path.join(REPO, "bench", "gpu", "objects.sh")], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-4000:] + "\n" + proc.stderr[-4000:]
    summary = json.loads((out / "objects" / "summary.json").read_text())
    (rec,) = summary["objects"]
    assert rec["object"] == "cube" and rec["split"] == "train" and rec["candidates"] == 12
    assert 0 < rec["held"] <= rec["gated"] <= 12 and rec["kept"] == rec["held"], rec  # at most --keep-grasps 32 kept
    assert rec["clips"] == "made" and rec["clips_per_skill"] == {"grasp": 1, "move": 1, "place": 1} and rec["clips_test"] == 3
    with tarfile.open(out / "objects" / "grasps.tar") as tar:
        names = tar.getnames()
    assert "grasps/grasps_mano_cube/grasps.npz" in names and any(n.startswith("rest_poses/rest_poses_cube_") for n in names)
    assert (data / "cube" / "test" / "manifest.json").exists()
    again = subprocess.run(["bash", os.path.join(REPO, "bench", "gpu", "objects.sh")], cwd=REPO, env=env, capture_output=True,
                           text=True, timeout=300)
    assert again.returncode == 0 and "cube: grasps kept" in again.stdout and "cube: clips kept" in again.stdout, again.stdout[-2000:]
