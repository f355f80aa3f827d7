"""Warm start with overridden warm_start_actor keywords (argv: key=value ...) on the Move clips of /tmp/synth90 (see
oracle_label_check.py), one frozen PPO iteration, run folder /tmp/wsruns/kw_<args>; then:
python -m hot_warp.eval --checkpoint /tmp/wsruns/kw_<args>/model_0.pt --data /tmp/synth90/train --skills move --seeds 1
--num-envs 30 --device cpu"""
import sys

import hot_warp.warmstart as W

kw = {k: float(v) if "." in v else int(v) for k, v in (a.split("=") for a in sys.argv[1:])}
orig = W.warm_start_actor


def patched(*a, **k):
    k.update({n: v for n, v in kw.items() if n != "rollouts"})
    if "rollouts" in kw:
        k["iterations"] = kw["rollouts"]
    return orig(*a, **k)


W.warm_start_actor = patched
import hot_warp.train as T  # noqa: E402

T.main(["--data", "/tmp/synth90", "--skills", "move", "--preset", "cpu", "--device", "cpu", "--max-iterations", "1", "--freeze-iterations", "1",
        "--runs", "/tmp/wsruns", "--run-name", "kw_" + "_".join(sys.argv[1:]), "--no-eval", "--save-interval", "1"])
