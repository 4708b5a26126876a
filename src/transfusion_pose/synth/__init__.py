"""Synthetic multi-view humans with exact 3-D/2-D ground truth (numpy + OpenCV, seeded).

Modules, one concept each: primitives (ray-solid intersection), body (proportions, kinematics,
solids), pose (joint angles, motions), appearance (textures, clothes, camera effects), scene
(room, occluders, light), render (ray casting), visibility (per-joint occlusion), rig_sampler
(random rigs), sample (frames and training pairs), dataset (dataset folders), runtime (process settings for fast rendering).

Typical use::

    from transfusion_pose.synth.sample import PairSampler
    pairs = PairSampler(seed=0, image_size=256)
    s = pairs.sample(0)          # s["views"][0]["image"], s["joints_3d"], ...
"""
