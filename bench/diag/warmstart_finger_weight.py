"""Warm start with a finger loss weight (argv[1]) on the Move clips of /tmp/synth90 (see oracle_label_check.py), one
frozen PPO iteration; then: python -m hot_warp.eval --checkpoint /tmp/wsruns/fw<W>/model_0.pt --data /tmp/synth90/train
--skills move --seeds 1 --num-envs 30 --device cpu"""
import sys
import hot_warp.warmstart as W
orig = W.warm_start_actor
def patched(*a, **k):
    k["finger_weight"] = float(sys.argv[1]); return orig(*a, **k)
W.warm_start_actor = patched
import hot_warp.train as T
T.main(["--data", "/tmp/synth90", "--skills", "move", "--preset", "cpu", "--device", "cpu", "--max-iterations", "1", "--freeze-iterations", "1",
        "--runs", "/tmp/wsruns", "--run-name", "fw" + sys.argv[1], "--no-eval", "--save-interval", "1"])
