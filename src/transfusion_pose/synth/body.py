"""The synthetic human: proportions, forward kinematics to the 20 union joints, and solids.

Joint semantics follow Human3.6M as used by TransFusion (official lib/dataset/joints_dataset.py union joints, multiview_h36m.py actual joints): root = pelvis centre
(midpoint of the hips), belly = spine joint, neck = thorax / base of the neck between the
shoulders, nose = centre of the face, head = head-top joint (a little below the skull top). The
three union-only joints get positions too: thorax (upper chest, between belly and neck),
upper_neck (top of the neck) and head_top (just inside the skull top).

Proportions are drawn around a 1.75 m reference built from average H36M bone lengths and scaled
to a stature of 1.50-2.00 m, with per-bone jitter; girth has its own factor. The body frame is
x = the person's right, y = forwards, z = up; the world is z up with the floor at z = 0.
"""
from dataclasses import dataclass

import numpy as np

from ..skeleton import UNION_JOINTS, UNION_TO_H36M
from .pose import Pose
from .primitives import Ellipsoid, RoundCone

REFERENCE_STATURE = 1.75
# reference lengths (metres) for a 1.75 m person
REFERENCE_LENGTHS = {
    "hip_width": 0.13, "thigh": 0.44, "shin": 0.45, "ankle_height": 0.08, "foot": 0.25,
    "spine": 0.23, "chest": 0.26, "neck": 0.085,
    "shoulder_width": 0.16, "upper_arm": 0.28, "forearm": 0.25, "hand": 0.18,
}
# reference radii (metres)
REFERENCE_RADII = {
    "thigh_top": 0.075, "thigh_bottom": 0.055, "shin_top": 0.052, "shin_bottom": 0.038,
    "upper_arm_top": 0.05, "upper_arm_bottom": 0.039, "forearm_top": 0.037,
    "forearm_bottom": 0.027, "neck": 0.052, "shoulder": 0.055,
    "chest": (0.16, 0.11), "abdomen": (0.145, 0.105), "pelvis": (0.17, 0.115, 0.12),
    "head": (0.077, 0.097, 0.115), "hand": (0.022, 0.045, 0.085), "foot": (0.045, 0.125, 0.04),
}
STATURE_RANGE = (1.50, 2.00)
# head solid placement, in units of the head radii (x lateral, y front, z up): the head centre sits
# above the upper neck, the skull top HEAD_TOP_ABOVE_UPPER_NECK vertical radii above it
HEAD_CENTRE = (0.0, 0.15, 0.75)
HEAD_TOP_ABOVE_UPPER_NECK = 1.75
NOSE = (0.0, 0.72, -0.18)        # centre of the face, inside the head solid
HEAD_JOINT = (0.0, 0.0, 0.72)    # H36M "head" = head-top joint, a little below the skull top
HEAD_TOP = (0.0, -0.05, 0.9)
REGIONS = ("top", "bottom", "shoes", "skin", "head")


@dataclass
class BodyShape:
    lengths: dict
    radii: dict
    stature: float
    long_sleeves: bool
    long_pants: bool


def sample_shape(rng, stature=None):
    """Random proportions; ``stature`` (metres) fixes the overall size."""
    if stature is None:
        stature = rng.uniform(*STATURE_RANGE)
    if not (1.0 <= stature <= 2.5):
        raise ValueError(f"sample_shape: stature must be within 1.0-2.5 m, got {stature}")
    s = stature / REFERENCE_STATURE
    leg = rng.normal(1.0, 0.03)  # leg-to-trunk ratio varies between people
    lengths = {}
    for k, v in REFERENCE_LENGTHS.items():
        f = leg if k in ("thigh", "shin") else 1.0
        lengths[k] = v * s * f * float(np.clip(rng.normal(1.0, 0.04), 0.9, 1.1))
    # keep the stature exact: scale the vertical chain to the requested height
    girth = rng.uniform(0.85, 1.3) * s
    radii = {}
    for k, v in REFERENCE_RADII.items():
        g = girth if k not in ("head", "hand", "foot") else s * rng.uniform(0.93, 1.07)
        radii[k] = tuple(float(x) for x in np.asarray(v) * g) if isinstance(v, tuple) else v * g
    # keep the stature: scale the vertical chain (floor .. skull top) to the requested height
    skull = HEAD_TOP_ABOVE_UPPER_NECK * radii["head"][2]
    vertical = ("ankle_height", "shin", "thigh", "spine", "chest", "neck")
    chain = sum(lengths[k] for k in vertical)
    for k in vertical:
        lengths[k] *= (stature - skull) / chain
    return BodyShape(lengths, radii, float(stature), bool(rng.random() < 0.55),
                     bool(rng.random() < 0.7))


@dataclass
class Part:
    name: str
    solid: object      # a primitives.* solid
    region: str        # one of REGIONS: which clothing/skin material covers it
    side: str = ""     # "r", "l" or "" (for texture phase only; materials are symmetric)


@dataclass
class PosedBody:
    joints: np.ndarray   # (20, 3) union joints, world metres
    parts: list          # [Part]
    frame: np.ndarray    # (3, 3) heading frame (columns right, forward, up)

    @property
    def joints_h36m(self):
        return self.joints[UNION_TO_H36M]

    @property
    def root(self):
        return self.joints[0]


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _cone(name, a, b, ra, rb, region, ref, side=""):
    # a round cone needs |ra - rb| < length; joints come very close only in extreme poses
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    length = np.linalg.norm(b - a)
    if length < 1e-4:
        b = a + 1e-3 * np.asarray(ref)
    if length <= abs(ra - rb) + 1e-4:
        rb = ra
    return Part(name, RoundCone(a, b, ra, rb, ref), region, side)


def pose_body(shape, pose):
    """Joints (union 20) and solids of ``shape`` in ``pose``, standing on the floor z = 0."""
    if not isinstance(pose, Pose):
        raise ValueError(f"pose_body: pose must be a Pose, got {type(pose).__name__}")
    L, Rd = shape.lengths, shape.radii
    ang = pose.angle
    J = {}
    heading = _rz(pose.heading)
    # hips carry the lateral lean; the trunk also bends forwards at the hips
    pelvis = heading @ _ry(ang("lean_roll"))
    trunk0 = pelvis @ _rx(-ang("lean_pitch"))
    J["root"] = np.zeros(3)
    J["rhip"] = pelvis @ [L["hip_width"], 0, 0]
    J["lhip"] = pelvis @ [-L["hip_width"], 0, 0]
    lower = trunk0 @ _rx(-ang("spine_flex")) @ _ry(ang("spine_lat")) @ _rz(ang("spine_twist"))
    J["belly"] = lower @ [0, 0, L["spine"]]
    upper = lower @ _rx(-ang("chest_flex")) @ _ry(ang("chest_lat")) @ _rz(ang("chest_twist"))
    J["neck"] = J["belly"] + upper @ [0, 0, L["chest"]]
    J["thorax"] = J["belly"] + upper @ [0, 0.01, 0.6 * L["chest"]]
    neck_r = upper @ _rx(-0.4 * ang("neck_flex")) @ _ry(0.4 * ang("neck_lat")) @ \
        _rz(0.3 * ang("neck_twist"))
    head_r = upper @ _rx(-ang("neck_flex")) @ _ry(ang("neck_lat")) @ _rz(ang("neck_twist"))
    J["upper_neck"] = J["neck"] + neck_r @ [0, 0.012, L["neck"]]
    hr = np.asarray(Rd["head"])
    head_c = J["upper_neck"] + head_r @ (hr * HEAD_CENTRE)
    J["nose"] = head_c + head_r @ (hr * NOSE)
    J["head"] = head_c + head_r @ (hr * HEAD_JOINT)
    J["head_top"] = head_c + head_r @ (hr * HEAD_TOP)
    # arms hang from the shoulders, which sit on the upper trunk
    frames = {}
    for s, x in (("r", 1.0), ("l", -1.0)):
        J[f"{s}sho"] = J["neck"] + upper @ [x * L["shoulder_width"], -0.01, -0.025]
        uarm = upper @ _rx(ang(f"{s}_sh_flex")) @ _ry(-x * ang(f"{s}_sh_abd")) @ \
            _rz(x * ang(f"{s}_sh_rot"))
        J[f"{s}elb"] = J[f"{s}sho"] + uarm @ [0, 0, -L["upper_arm"]]
        farm = uarm @ _rx(ang(f"{s}_elbow"))
        J[f"{s}wri"] = J[f"{s}elb"] + farm @ [0, 0, -L["forearm"]]
        hand = farm @ _ry(-x * ang(f"{s}_wrist"))
        # legs hang from the hips in the heading frame (the trunk lean does not move them)
        thigh = heading @ _rx(ang(f"{s}_hip_flex")) @ _ry(-x * ang(f"{s}_hip_abd")) @ \
            _rz(x * ang(f"{s}_hip_rot"))
        J[f"{s}kne"] = J[f"{s}hip"] + thigh @ [0, 0, -L["thigh"]]
        shin = thigh @ _rx(-ang(f"{s}_knee"))
        J[f"{s}ank"] = J[f"{s}kne"] + shin @ [0, 0, -L["shin"]]
        foot = shin @ _rx(ang(f"{s}_ankle"))
        frames[s] = (uarm, farm, hand, thigh, shin, foot)

    parts = []
    parts.append(Part("pelvis", Ellipsoid(pelvis @ [0, -0.01, -0.01], pelvis, Rd["pelvis"]),
                      "bottom"))
    parts.append(Part("abdomen", Ellipsoid(lower @ [0, -0.005, 0.6 * L["spine"]], lower,
                                           (*Rd["abdomen"], 0.75 * L["spine"])), "top"))
    parts.append(Part("chest", Ellipsoid(J["belly"] + upper @ [0, -0.005, 0.5 * L["chest"]],
                                         upper, (*Rd["chest"], 0.6 * L["chest"])), "top"))
    parts.append(_cone("shoulders", J["rsho"], J["lsho"], Rd["shoulder"], Rd["shoulder"], "top",
                       upper[:, 1]))
    parts.append(_cone("neck", J["neck"] - upper @ [0, 0, 0.02], J["upper_neck"], Rd["neck"],
                       0.9 * Rd["neck"], "skin", upper[:, 1]))
    parts.append(Part("head", Ellipsoid(head_c, head_r, hr), "head"))
    parts.append(Part("nose", Ellipsoid(head_c + head_r @ [0, 0.97 * hr[1], -0.12 * hr[2]],
                                        head_r, (0.15 * hr[0], 0.22 * hr[1], 0.22 * hr[2])),
                      "skin"))
    for s, x in (("r", 1.0), ("l", -1.0)):
        uarm, farm, hand, thigh, shin, foot = frames[s]
        parts.append(_cone(f"{s}_upper_arm", J[f"{s}sho"], J[f"{s}elb"], Rd["upper_arm_top"],
                           Rd["upper_arm_bottom"], "top", uarm[:, 1], s))
        parts.append(_cone(f"{s}_forearm", J[f"{s}elb"], J[f"{s}wri"], Rd["forearm_top"],
                           Rd["forearm_bottom"], "top" if shape.long_sleeves else "skin",
                           farm[:, 1], s))
        parts.append(Part(f"{s}_hand", Ellipsoid(J[f"{s}wri"] + hand @ [0, 0, -0.42 * L["hand"]],
                                                 hand, Rd["hand"]), "skin", s))
        parts.append(_cone(f"{s}_thigh", J[f"{s}hip"], J[f"{s}kne"], Rd["thigh_top"],
                           Rd["thigh_bottom"], "bottom", thigh[:, 1], s))
        parts.append(_cone(f"{s}_shin", J[f"{s}kne"], J[f"{s}ank"], Rd["shin_top"],
                           Rd["shin_bottom"], "bottom" if shape.long_pants else "skin",
                           shin[:, 1], s))
        fr = Rd["foot"]
        centre = J[f"{s}ank"] + foot @ [0, 0.28 * L["foot"], -0.5 * L["ankle_height"]]
        parts.append(Part(f"{s}_foot", Ellipsoid(centre, foot, fr), "shoes", s))

    joints = np.array([J[n] for n in UNION_JOINTS])
    # stand on the floor: the lowest solid point at z = lift, root at the requested x, y
    lowest = min(p.solid.lowest_z() for p in parts)
    shift = np.array([pose.root_xy[0], pose.root_xy[1], pose.lift - lowest])
    joints = joints + shift
    for p in parts:
        _translate(p.solid, shift)
    return PosedBody(joints, parts, heading)


def _translate(solid, shift):
    if isinstance(solid, RoundCone):
        solid.a = solid.a + shift
        solid.b = solid.b + shift
    else:
        solid.centre = solid.centre + shift


def joint_owners(body, margin=0.003):
    """For each union joint, the indices of the parts that contain it (ray-visibility owners)."""
    inside = np.stack([p.solid.inside(body.joints, margin) for p in body.parts])  # (parts, J)
    return [np.flatnonzero(inside[:, j]).tolist() for j in range(body.joints.shape[0])]
