"""Kernels of the replayed physics-only baseline of ``bench/env_throughput.py`` (bench only, not part of the env)."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def replay_targets_kernel(
    # Data in:
    recorded_in: wp.array2d[float],
    counter_in: wp.array[int],
    # Data out:
    target_out: wp.array[float],
):
    """Row ``counter`` of the recorded PD targets into the control (one thread per coordinate)."""
    i = wp.tid()
    target_out[i] = recorded_in[counter_in[0], i]


@wp.kernel
def advance_counter_kernel(
    # Model:
    count: int,
    # Data in/out:
    counter: wp.array[int],
):
    """Next recorded row, wrapping after ``count``."""
    counter[0] = (counter[0] + 1) % count
