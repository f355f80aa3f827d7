"""Version of the Hand-Object Planner (HOP); written into every clip dataset's manifest.

History (what a dataset's ``hop_version`` says about its clips):
    0.1.0: the first generators (within it, Place began to release its squeeze before opening and Throw clips got a
        wind-up and their own flights, all under this one number: docs/experiments/place-release.md, throw.md).
    0.2.0: the same generators as the end of 0.1.0; the number moved once the rest-pose cache got its own version
        (``hop.rest_poses.REST_POSES_VERSION``), so that it can follow clip changes from now on.
"""

HOP_VERSION = "0.2.0"
