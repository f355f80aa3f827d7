"""Version of the Hand-Object Planner (HOP); written into every clip dataset's manifest.

History (what a dataset's ``hop_version`` says about its clips):
    0.1.0: sessions 1-16 (Place released its squeeze before opening from session 14, Throw clips got a wind-up and
        their own flights in session 15, all under this one number).
    0.2.0: the same generators as the end of 0.1.0; the number moved once the rest-pose cache got its own version
        (``hop.rest_poses.REST_POSES_VERSION``), so that it can follow clip changes from now on.
"""

HOP_VERSION = "0.2.0"
