"""Kernels of the replayed physics-only baseline of ``bench/env_throughput.py`` (bench only, not part of the env)."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def replay_targets_kernel(recorded: wp.array2d[float], counter: wp.array[int], target: wp.array[float]):
    """Row ``counter`` of the recorded PD targets into the control's ``target`` (one thread per coordinate)."""
    i = wp.tid()
    target[i] = recorded[counter[0], i]


@wp.kernel
def advance_counter_kernel(count: int, counter: wp.array[int]):
    """Next recorded row, wrapping after ``count``."""
    counter[0] = (counter[0] + 1) % count
