"""Version of the Hand-Object Planner (HOP); written into every clip dataset's manifest.

History (what a dataset's ``hop_version`` says about its clips):
    0.1.0: the first generators (within it, Place began to release its squeeze before opening and Throw clips got a
        wind-up and their own flights, all under this one number: docs/experiments/place-release.md, throw.md).
    0.2.0: the same generators as the end of 0.1.0; the number moved once the rest-pose cache got its own version
        (``hop.rest_poses.REST_POSES_VERSION``), so that it can follow clip changes from now on.
    0.3.0: a stand-alone Grasp lifts the object (0.15-0.25 m over 30 frames, then 90 frames held; a Place lowers it
        from there), a Catch is caught higher (0.38-0.5 m, its flight starting at 0.3-0.6 m) and holds the object 40
        frames after the catch: the clips the paper's per-skill success rules were written for (docs/metrics.md).
    0.3.1: Regrasp's grasp chains stop at 2 cm between grasps (``SkillConfig.regrasp_max_distance``, was 8 cm), and a
        grasp set with no two grasps that close is refused (docs/experiments/regrasp-density.md); other skills as 0.3.0.
    0.3.2: Catch and Throw flights spin free of torque with the object's inertia (``hop.skills.free_rotation``; was a
        constant angular velocity, which a non-spherical body does not keep: docs/experiments/flight-start.md).
    0.3.3: the squeeze comes after the closing: a Catch's fingers close without it up to the catch frame and take it on
        over the 6 frames after (``SkillConfig.catch_squeeze_ramp_frames``; was the squeeze from the start of the close,
        which met the arriving object), and a Grasp's over the 6 frames after its fingers close
        (``squeeze_ramp_frames``, was 0: the squeeze grew with the closing); a Place as before (docs/experiments/
        catch-squeeze.md). Grasp segments of compositions change with the Grasp; other skills as 0.3.2.
"""

HOP_VERSION = "0.3.3"
