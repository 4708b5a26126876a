"""Per-joint, per-view visibility by casting the ray from the camera centre to each joint.

A joint lies inside one or more body solids (its owners: e.g. the knee is inside thigh and shin).
It is visible in a view when it projects into the image, lies in front of the camera, nothing of
the scene (occluder, furniture, room) is hit before the ray enters an owner, and no other body
solid is hit more than ``tolerance`` before that. Then the pixel of the joint shows the body.
"""
from dataclasses import dataclass

import numpy as np

from .body import joint_owners


@dataclass
class JointVisibility:
    uv: np.ndarray          # (J, 2) distorted pixels
    in_front: np.ndarray    # (J,) camera depth > 0.05 m
    in_image: np.ndarray    # (J,)
    unoccluded: np.ndarray  # (J,) nothing in front of the joint's own solid
    occluder: np.ndarray    # (J,) int: -1 none, else index into scene.objects of the first hit
                            #      object, or -2 for another body part

    @property
    def visible(self):
        return self.in_front & self.in_image & self.unoccluded


def joint_visibility(scene, body, camera, joints=None, tolerance=0.02, owners=None):
    """JointVisibility of ``joints`` (default: body.joints, the union 20) in ``camera``."""
    joints = body.joints if joints is None else np.asarray(joints, dtype=np.float64)
    owners = joint_owners(body) if owners is None else owners
    if len(owners) != joints.shape[0]:
        raise ValueError("joint_visibility: owners must list one entry per joint")
    offset = joints - camera.C
    dist = np.linalg.norm(offset, axis=1)
    dirs = offset / np.maximum(dist, 1e-12)[:, None]
    n = joints.shape[0]
    part_t = np.stack([p.solid.intersect(camera.C, dirs) for p in body.parts])  # (parts, J)
    t_own = np.full(n, np.inf)
    t_other = np.full(n, np.inf)
    for j in range(n):
        mine = np.zeros(len(body.parts), bool)
        mine[owners[j]] = True
        if mine.any():
            t_own[j] = part_t[mine, j].min()
        if (~mine).any():
            t_other[j] = part_t[~mine, j].min()
    # a joint owned by nothing (should not happen) counts as a surface point at its distance
    t_own = np.minimum(t_own, dist)
    t_room, _ = scene.room.intersect(camera.C, dirs)
    obj_t = (np.stack([o.solid.intersect(camera.C, dirs) for o in scene.objects])
             if scene.objects else np.full((0, n), np.inf))
    t_scene = np.minimum(t_room, obj_t.min(axis=0) if len(obj_t) else np.inf)
    blocked_by_scene = t_scene < t_own
    blocked_by_body = t_other < t_own - tolerance
    occluder = np.full(n, -1)
    if len(obj_t):
        first = obj_t.argmin(axis=0)
        hit = blocked_by_scene & (obj_t[first, np.arange(n)] < t_own)
        occluder[hit] = first[hit]
    occluder[~blocked_by_scene & blocked_by_body] = -2
    uv = camera.project(joints)
    return JointVisibility(uv, camera.depth(joints) > 0.05, camera.in_image(uv),
                           ~(blocked_by_scene | blocked_by_body), occluder)
