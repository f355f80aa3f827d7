"""hot_warp: hand-object tracking from synthetic demonstrations (HOP planner + HOT tracker) on Warp and Newton.

``hot_warp.TrackingEnv`` and ``hot_warp.EnvConfig`` are imported lazily so that ``import hot_warp`` (and the
asset tools) do not start Warp.
"""

__version__ = "0.1.0"
__all__ = ["EnvConfig", "TrackingEnv"]


def __getattr__(name):
    if name == "TrackingEnv":
        from .env import TrackingEnv  # noqa: PLC0415  (import hot_warp stays free of Warp and Newton)

        return TrackingEnv
    if name == "EnvConfig":
        from .config import EnvConfig  # noqa: PLC0415  (import hot_warp stays free of Warp and Newton)

        return EnvConfig
    raise AttributeError(f"module 'hot_warp' has no attribute {name!r}")
