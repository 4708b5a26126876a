"""Body poses: joint angles within anatomical limits, random sampling, and smooth motions.

A Pose is a set of named joint angles (radians) plus where the person stands (root x, y in the
world, heading about world z, 0 = facing +y). Angle conventions, for a person standing with arms
hanging: *_flex moves a limb forwards (hips, shoulders), bends the knee backwards and the elbow
forwards; *_abd moves it sideways away from the body; *_rot twists it about its own axis; spine
and neck flexion bend forwards. body.pose_body turns a Pose into joint positions and solids.
"""
from dataclasses import dataclass, field

import numpy as np

SIDES = ("r", "l")

# name: (low, high, neutral) in radians
ANGLE_LIMITS = {
    "lean_pitch": (-0.2, 1.0, 0.0),    # whole trunk bending forwards at the hips
    "lean_roll": (-0.2, 0.2, 0.0),
    "spine_flex": (-0.3, 0.6, 0.0),
    "spine_lat": (-0.3, 0.3, 0.0),
    "spine_twist": (-0.5, 0.5, 0.0),
    "chest_flex": (-0.2, 0.4, 0.0),
    "chest_lat": (-0.2, 0.2, 0.0),
    "chest_twist": (-0.3, 0.3, 0.0),
    "neck_flex": (-0.6, 0.8, 0.0),
    "neck_lat": (-0.5, 0.5, 0.0),
    "neck_twist": (-1.1, 1.1, 0.0),
}
for _s in SIDES:
    ANGLE_LIMITS.update({
        f"{_s}_sh_flex": (-0.9, 3.0, 0.05),
        f"{_s}_sh_abd": (-0.3, 2.8, 0.2),
        f"{_s}_sh_rot": (-1.2, 1.2, 0.0),
        f"{_s}_elbow": (0.0, 2.5, 0.25),
        f"{_s}_wrist": (-0.9, 0.9, 0.0),
        f"{_s}_hip_flex": (-0.5, 2.1, 0.05),
        f"{_s}_hip_abd": (-0.3, 0.8, 0.05),
        f"{_s}_hip_rot": (-0.6, 0.6, 0.0),
        f"{_s}_knee": (0.0, 2.4, 0.05),
        f"{_s}_ankle": (-0.6, 0.4, 0.0),
    })
ANGLE_NAMES = tuple(ANGLE_LIMITS)
MOTIONS = ("walk", "reach", "squat", "turn", "sit")

# Arm postures that people hold while doing something else, as ranges (low, high) of each arm's
# angles, and which arms take them. Independent angles reach them too rarely: on the h36m_s9
# selection split the session-22 model put 42-46 % of the wrists that were across the body or
# near the belly more than 150 mm off (12 % of all wrists). sh_rot > 0 turns the forearm towards
# the body's midline (both sides), elbow > 0 bends it forwards.
GESTURES = {
    "crossed": ("both", {"sh_flex": (0.2, 0.7), "sh_abd": (-0.3, 0.1), "sh_rot": (0.9, 1.2),
                         "elbow": (1.8, 2.4)}),
    "behind_back": ("both", {"sh_flex": (-0.9, -0.6), "sh_abd": (0.1, 0.5),
                             "sh_rot": (0.5, 1.2), "elbow": (1.0, 1.9)}),
    "phone": ("one", {"sh_flex": (0.9, 1.5), "sh_abd": (0.3, 0.9), "sh_rot": (0.3, 1.0),
                      "elbow": (2.3, 2.5)}),
    "hips": ("either", {"sh_flex": (-0.3, 0.1), "sh_abd": (0.5, 1.0), "sh_rot": (0.4, 1.1),
                        "elbow": (1.3, 2.0)}),
    "clasped": ("both", {"sh_flex": (0.1, 0.6), "sh_abd": (-0.1, 0.2), "sh_rot": (0.7, 1.2),
                         "elbow": (1.0, 1.7)}),
}


@dataclass
class Pose:
    angles: dict = field(default_factory=dict)
    root_xy: tuple = (0.0, 0.0)
    heading: float = 0.0
    lift: float = 0.0  # gap between the lowest body point and the floor (metres)

    def angle(self, name):
        return self.angles.get(name, ANGLE_LIMITS[name][2])

    def clipped(self):
        """A copy with every angle clamped to its anatomical range."""
        a = {k: float(np.clip(v, ANGLE_LIMITS[k][0], ANGLE_LIMITS[k][1]))
             for k, v in self.angles.items()}
        return Pose(a, tuple(self.root_xy), float(self.heading), float(self.lift))


def neutral_pose(root_xy=(0.0, 0.0), heading=0.0):
    return Pose({k: v[2] for k, v in ANGLE_LIMITS.items()}, tuple(root_xy), heading)


def _truncated_normal(rng, mean, sigma, low, high):
    for _ in range(8):
        v = rng.normal(mean, sigma)
        if low <= v <= high:
            return v
    return float(np.clip(mean, low, high))


def random_angles(rng, wildness=0.5):
    """Independent angles around neutral; wildness 0 = close to standing, 1 = uniform in range."""
    angles = {}
    for name, (low, high, neutral) in ANGLE_LIMITS.items():
        if rng.random() < wildness * 0.5:
            angles[name] = rng.uniform(low, high)
        else:
            angles[name] = _truncated_normal(rng, neutral, 0.12 + 0.3 * wildness * (high - low),
                                             low, high)
    return angles


def sample_position(rng, centre=(0.0, 0.0), area_radius=1.5):
    """Uniform point in the disc of the capture area."""
    if area_radius < 0:
        raise ValueError(f"sample_position: area_radius must be >= 0, got {area_radius}")
    r = area_radius * np.sqrt(rng.random())
    a = rng.uniform(0, 2 * np.pi)
    return (centre[0] + r * np.cos(a), centre[1] + r * np.sin(a))


def apply_gesture(pose, kind, rng):
    """Put the arms of `pose` (in place) into the GESTURES posture `kind`: "one" is one random
    arm, "either" one or both, with a random wrist angle each."""
    if kind not in GESTURES:
        raise ValueError(f"apply_gesture: kind must be one of {tuple(GESTURES)}, got {kind!r}")
    arms, ranges = GESTURES[kind]
    sides = list(SIDES)
    if arms == "one" or (arms == "either" and rng.random() < 0.5):
        sides = [SIDES[rng.integers(2)]]
    for side in sides:
        for name, (low, high) in ranges.items():
            pose.angles[f"{side}_{name}"] = rng.uniform(low, high)
        pose.angles[f"{side}_wrist"] = rng.uniform(*ANGLE_LIMITS[f"{side}_wrist"][:2])
    return pose


def sample_pose(rng, centre=(0.0, 0.0), area_radius=1.5, gesture_rate=0.0):
    """One random pose anywhere in the capture area: half the time a frame of a random motion
    (natural, coordinated), half the time independent angles (covers rarer configurations).
    With probability gesture_rate the arms then take a random GESTURES posture; at 0 the random
    stream is the one without gestures (the benchmark sets stay as they were)."""
    if not 0.0 <= gesture_rate <= 1.0:
        raise ValueError(f"sample_pose: gesture_rate must be in [0, 1], got {gesture_rate}")
    root = sample_position(rng, centre, area_radius)
    heading = rng.uniform(-np.pi, np.pi)
    if rng.random() < 0.5:
        motion = Motion(MOTIONS[rng.integers(len(MOTIONS))], rng, centre=root, area_radius=0.0)
        pose = motion.pose(rng.uniform(0, 10.0))
        for k in pose.angles:  # jitter the motion so frames are not from a small family
            pose.angles[k] += rng.normal(0, 0.12)
        pose.root_xy, pose.heading = root, heading
    else:
        pose = Pose(random_angles(rng, wildness=rng.uniform(0.2, 1.0)), root, heading)
    pose.lift = rng.uniform(0.0, 0.01) if rng.random() < 0.9 else rng.uniform(0.0, 0.15)
    if gesture_rate > 0 and rng.random() < gesture_rate:
        apply_gesture(pose, tuple(GESTURES)[rng.integers(len(GESTURES))], rng)
    return pose.clipped()


class Motion:
    """A smooth motion of one kind (walk, reach, squat, turn, sit), evaluated at time t seconds.

    Each instance draws its own tempo, amplitudes and a slow personal wobble so that two walks
    differ; the root follows a circle (walk) or stays put (the others)."""

    def __init__(self, kind, rng, centre=(0.0, 0.0), area_radius=1.5):
        if kind not in MOTIONS:
            raise ValueError(f"Motion: kind must be one of {MOTIONS}, got {kind!r}")
        self.kind = kind
        self.centre = np.asarray(centre, dtype=np.float64)
        self.rng = rng
        self.period = {"walk": rng.uniform(0.9, 1.3), "reach": rng.uniform(2.0, 4.0),
                       "squat": rng.uniform(2.0, 4.0), "turn": rng.uniform(3.0, 6.0),
                       "sit": rng.uniform(4.0, 8.0)}[kind]
        self.amp = rng.uniform(0.7, 1.2)
        self.phase0 = rng.uniform(0, 2 * np.pi)
        self.heading0 = rng.uniform(-np.pi, np.pi)
        self.path_radius = min(area_radius, rng.uniform(0.8, 2.0)) if kind == "walk" else 0.0
        self.direction = rng.choice([-1.0, 1.0])
        # m/s when walking; slower on tight circles (at most ~1.2 rad/s of turning)
        self.speed = min(rng.uniform(0.8, 1.4), 1.2 * max(self.path_radius, 0.3))
        # reach targets: (flexion, abduction) of each arm per key frame
        self.keys = rng.uniform([-0.2, 0.0], [2.6, 1.8], size=(6, 2, 2))
        # slow wobble: a few low-frequency sinusoids per angle
        self.wobble_f = rng.uniform(0.05, 0.4, size=(len(ANGLE_NAMES), 3))
        self.wobble_p = rng.uniform(0, 2 * np.pi, size=(len(ANGLE_NAMES), 3))
        self.wobble_a = rng.uniform(0.0, 0.06, size=(len(ANGLE_NAMES), 1))
        self.base = {k: v + rng.normal(0, 0.05) for k, v in
                     ((k, lim[2]) for k, lim in ANGLE_LIMITS.items())}

    def _wobble(self, t):
        w = (self.wobble_a * np.sin(2 * np.pi * self.wobble_f * t + self.wobble_p)).sum(axis=1)
        return dict(zip(ANGLE_NAMES, w))

    def pose(self, t):
        a = dict(self.base)
        for k, v in self._wobble(t).items():
            a[k] += v
        root = self.centre.copy()
        heading = self.heading0
        ph = 2 * np.pi * t / self.period + self.phase0
        k = self.kind
        if k in ("walk", "turn"):
            swing = self.amp * (0.45 if k == "walk" else 0.2)
            for s, sign in (("r", 1.0), ("l", -1.0)):
                p = ph + (0 if s == "r" else np.pi)
                a[f"{s}_hip_flex"] += swing * np.sin(p)
                a[f"{s}_knee"] += self.amp * (0.15 + 0.55 * max(0.0, np.sin(p + 1.9)))
                a[f"{s}_ankle"] += 0.15 * np.sin(p - 0.5)
                a[f"{s}_sh_flex"] -= 0.6 * swing * np.sin(p)
                a[f"{s}_elbow"] += 0.2 + 0.15 * max(0.0, -np.sin(p))
            a["spine_twist"] += 0.08 * np.sin(ph)
            if k == "walk" and self.path_radius > 0:
                ang = self.direction * self.speed * t / self.path_radius + self.phase0
                root = self.centre + self.path_radius * np.array([np.cos(ang), np.sin(ang)])
                # face along the tangent: heading h faces (-sin h, cos h)
                heading = ang + (0.0 if self.direction > 0 else np.pi)
            elif k == "turn":
                heading = self.heading0 + 2 * np.pi * t / (2 * self.period) * self.direction
        elif k == "reach":
            n = len(self.keys)
            x = (t / self.period) % n
            i0, frac = int(x), x - int(x)
            w = frac * frac * (3 - 2 * frac)  # smoothstep between key frames
            key = (1 - w) * self.keys[i0] + w * self.keys[(i0 + 1) % n]
            for j, s in enumerate(SIDES):
                a[f"{s}_sh_flex"] += key[j, 0]
                a[f"{s}_sh_abd"] += key[j, 1]
                a[f"{s}_elbow"] += 0.3 + 0.4 * np.sin(ph + j)
            a["spine_twist"] += 0.3 * np.sin(0.5 * ph)
            a["lean_pitch"] += 0.25 * max(0.0, np.sin(ph * 0.7))
            a["neck_flex"] += 0.2 * np.sin(ph * 0.9)
        elif k in ("squat", "sit"):
            depth = 0.5 * (1 - np.cos(ph)) * self.amp
            if k == "sit":  # hold the low position for a while
                depth = min(1.0, 1.6 * depth)
            for s in SIDES:
                a[f"{s}_hip_flex"] += 1.55 * depth
                a[f"{s}_knee"] += (2.0 if k == "squat" else 1.6) * depth
                a[f"{s}_ankle"] += (0.35 if k == "squat" else 0.1) * depth
                a[f"{s}_hip_abd"] += 0.15 * depth
                a[f"{s}_sh_flex"] += (1.3 if k == "squat" else 0.3) * depth
                a[f"{s}_elbow"] += (0.2 if k == "squat" else 1.0) * depth
            a["lean_pitch"] += (0.5 if k == "squat" else 0.1) * depth
        return Pose(a, (float(root[0]), float(root[1])), float(heading)).clipped()
