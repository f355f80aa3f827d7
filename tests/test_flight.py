"""A flying object stays on its reference parabola in the env (kernels/reset.py's start velocity; CPU)."""

import os
import sys

import numpy as np
import pytest

from hot_warp.config import EnvConfig
from hot_warp.hop.clips import ClipDataset

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)


@pytest.fixture(scope="module")
def catch_clips(tmp_path_factory):
    """Catch clips of the embedded bottle grasps: the object flies into the open hand."""
    from hot_warp.hop.__main__ import main as hop_main

    tmp = str(tmp_path_factory.mktemp("flight"))
    assert hop_main(["synth", "--skills", "catch", "--clips", "3", "--grasps", "hop/data/grasps_mano_bottle",
                     "--out", tmp, "--device", "cpu", "--test-fraction", "0"]) == 0
    return tmp


def test_a_catch_flight_stays_on_the_reference_parabola(catch_clips):
    """Before the hand touches it, the object a Catch episode starts in flight follows the reference: under 1 mm of
    E_op and 1° of E_or over the first 20 frames. With the start velocity a forward difference the object fell behind
    by ~2 mm a frame (g·Δt/2 from the difference, g·h/2 from the integrator)."""
    from hot_warp.playback import play, playback_env

    ds = ClipDataset.load(os.path.join(catch_clips, "train"))
    clips = np.arange(len(ds.clip_start))
    first_contact = [int(np.argmax(ds.contact[s : s + n].any(axis=1))) for s, n in zip(ds.clip_start, ds.clip_len)]
    frames = min(20, min(first_contact) - 1)
    assert frames >= 15, first_contact
    env = playback_env(EnvConfig(hand="mano", obj="bottle", device="cpu"), ds, clips, same_length=True)
    e_op, e_or = [], []
    for t, e in play(env, clips, None):
        if e is not None:
            e_op.append(e[:, 0])
            e_or.append(e[:, 1])
        if t == frames:
            break
    e_op, e_or = np.array(e_op), np.degrees(np.array(e_or))
    assert e_op.max() < 1e-3, e_op.max(axis=1)
    # and it turns as HOP's torque-free spin with the sidecar's inertia says (a constant ω: ~6° by frame 20)
    assert e_or.max() < 1.0, e_or.max(axis=1)


def test_flight_drift_prints_the_errors_up_to_the_first_contact(catch_clips, capsys):
    from bench.diag import flight_drift

    assert flight_drift.main(["--data", catch_clips, "--clips", "2", "--every", "4"]) == 0
    out = capsys.readouterr().out
    rows = [r.split("|")[1:4] for r in out.splitlines() if r.startswith("| ") and r[2].isdigit()]
    assert rows and rows[0][0].strip() == "0" and all(float(e_op) < 0.1 for _, e_op, _ in rows), out
    frames = int(out.split("first reference contact: ")[1].split(";")[0])
    assert int(rows[-1][0]) == frames - 1
    from hot_warp.cli import UserError

    with pytest.raises(UserError, match="--clips"):
        flight_drift.main(["--data", catch_clips, "--clips", "0"])
