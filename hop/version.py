"""Version of the Hand-Object Planner (HOP); written into every clip dataset's manifest."""

HOP_VERSION = "0.1.0"
