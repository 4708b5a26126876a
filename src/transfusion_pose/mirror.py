"""Mirrored pairs: both views of a pair mirrored left-right are the views of a mirrored world.

The C++ flip test (include/transfusion_pose/flip_test.h) runs a pair also mirrored at inference;
training on mirrored pairs (train.py --mirror) shows the network each pose with left and right
exchanged, so it learns the sides from the body and not from which way a pose usually faces.
A view mirrored by cv::flip is the view of the mirrored camera: camera x negated (S), cx ->
width-1-cx, the tangential p2 negated; the world reflected by M (any reflection: the pair frame
and the epipolar field do not depend on which). In the pair frame each view's token columns
reverse and y is negated (mirror_token_rays, the C++ mirrorTokenRays).
"""
import numpy as np

from transfusion_pose.skeleton import FLIP_PAIRS, JOINTS, UNION_JOINTS, UNION_TO_H36M

# Mirror image (left <-> right) of each H36M joint, and of each union heatmap channel (the C++
# unionMirror()): the H36M flip pairs through UNION_TO_H36M; the other union channels are on the
# body's midline.
H36M_MIRROR = list(range(len(JOINTS)))
UNION_MIRROR = list(range(len(UNION_JOINTS)))
for _a, _b in FLIP_PAIRS:
    H36M_MIRROR[_a], H36M_MIRROR[_b] = _b, _a
    _ua, _ub = UNION_TO_H36M[_a], UNION_TO_H36M[_b]
    UNION_MIRROR[_ua], UNION_MIRROR[_ub] = _ub, _ua


def _mirror_of(joints, what):
    """The mirror table for an array of union or H36M joints."""
    n = len(joints)
    if n == len(UNION_JOINTS):
        return UNION_MIRROR
    if n == len(JOINTS):
        return H36M_MIRROR
    raise ValueError(f"{what}: expected {len(UNION_JOINTS)} or {len(JOINTS)} joints, got {n}")

# The world reflection of mirrored samples (any reflection gives the same network inputs).
WORLD_MIRROR = np.diag([-1.0, 1.0, 1.0])
_CAMERA_X = np.diag([-1.0, 1.0, 1.0])


def mirror_camera(camera, M=WORLD_MIRROR):
    """The camera that sees the world reflected by M as `camera` sees it, mirrored left-right."""
    from transfusion_pose.camera_model import CameraModel
    K = np.array(camera.K, dtype=np.float64)
    K[0, 2] = camera.width - 1 - K[0, 2]
    D = np.array(camera.D, dtype=np.float64)
    if D.size >= 4:
        D[3] = -D[3]  # p2 multiplies x once
    R = _CAMERA_X @ np.asarray(camera.R, np.float64) @ M
    C = M @ np.asarray(camera.C, np.float64).reshape(3)
    return CameraModel(camera.width, camera.height, K, D, camera.distortion_model, R, C,
                       camera.name)


def mirror_crop_centre(centre, side, size, width):
    """Centre of the crop of the mirrored image whose pixels are the plain crop's under a
    left-right flip: crop pixel u maps to centre + (u - size/2) * side/size, so besides the
    mirror the centre moves by one crop pixel."""
    return np.array([width - 1 - centre[0] + side / size, centre[1]], dtype=np.float64)


def mirror_view(view):
    """A PairSampler view (image = the crop, camera, center, side, joints_2d [C,2] union joints in
    image pixels, visible [C]) -> the same view of the mirrored world."""
    cam = view["camera"]
    image = np.ascontiguousarray(view["image"][:, ::-1])
    joints = np.asarray(view["joints_2d"], np.float64)
    mirror = _mirror_of(joints, "joints_2d")
    joints = joints[mirror].copy()
    joints[:, 0] = cam.width - 1 - joints[:, 0]
    out = dict(view, image=image, camera=mirror_camera(cam), joints_2d=joints,
               visible=np.asarray(view["visible"])[mirror].copy(),
               center=mirror_crop_centre(view["center"], view["side"], image.shape[1], cam.width))
    if "joint_weight" in view and view["joint_weight"] is not None:
        out["joint_weight"] = np.asarray(view["joint_weight"])[mirror].copy()
    return out


def mirror_sample(sample):
    """Both views of a sample (and its 3D joints) in the mirrored world."""
    out = dict(sample, views=[mirror_view(v) for v in sample["views"]])
    if "joints_3d" in sample and sample["joints_3d"] is not None:
        j = np.asarray(sample["joints_3d"], np.float64)
        out["joints_3d"] = j[_mirror_of(j, "joints_3d")] @ WORLD_MIRROR.T
    return out


def mirror_token_rays(rays, tokens_per_side):
    """Pair-frame token rays [L,3] of a crop -> those of the crop mirrored left-right."""
    n = int(tokens_per_side)
    r = np.asarray(rays).reshape(n, n, 3)[:, ::-1].reshape(n * n, 3).copy()
    r[:, 1] = -r[:, 1]
    return r
