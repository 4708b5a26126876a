"""Samples with ground truth: whole multi-view frames and TransFusion training pairs of crops.

A World is everything that stays fixed while a person moves: rig, room, occluders, light, the
person's proportions and clothes, and each camera's image character. FrameRenderer renders a
World in a Pose through every camera (caching rays and the static scene per camera), with 2-D
joints and visibility per view. PairSampler draws a fresh World per sample and renders two crops
of a rig pair around the root, the way the official pipeline crops real images (H36M-Toolbox generate_labels.py _infer_box).
"""
from dataclasses import dataclass

import numpy as np

from ..skeleton import UNION_TO_H36M
from .appearance import sample_body_appearance, sample_view_jitter
from .body import joint_owners, pose_body, sample_shape
from .pose import Motion, sample_pose
from .render import crop_grid, finish, image_grid, ray_grid, render_layers, render_static
from .rig_sampler import sample_rig
from .scene import sample_scene, scene_bank
from .visibility import joint_visibility

# H36M-Toolbox generate_labels.py _infer_box: a box 2 m wide and high around the root at the root's depth, in camera x/y
BOX_TOP_LEFT = (-1.0, -0.9)
BOX_BOTTOM_RIGHT = (1.0, 1.1)


def crop_from_root(camera, root):
    """(center (2,), side) of the official square crop: the box corners root + (-1.0, -0.9) and
    root + (+1.0, +1.1) metres in camera coordinates at the root's depth, pinhole-projected."""
    Xc = camera.world_to_camera(np.asarray(root, dtype=np.float64).reshape(1, 3))[0]
    if Xc[2] <= 1e-6:
        raise ValueError(f"crop_from_root: the root is behind camera {camera.name}")
    tl = np.array([Xc[0] + BOX_TOP_LEFT[0], Xc[1] + BOX_TOP_LEFT[1]]) / Xc[2]
    br = np.array([Xc[0] + BOX_BOTTOM_RIGHT[0], Xc[1] + BOX_BOTTOM_RIGHT[1]]) / Xc[2]
    f = np.array([camera.K[0, 0], camera.K[1, 1]])
    c = np.array([camera.K[0, 2], camera.K[1, 2]])
    tl, br = tl * f + c, br * f + c
    return 0.5 * (tl + br), float(br[0] - tl[0])


def to_crop(uv, center, side, size):
    """Original-image pixels -> crop pixels (the official affine, closed form)."""
    return (np.asarray(uv) - center) * (size / side) + size / 2


def capture_area(rig):
    """(centre xy, radius) of the floor area the cameras look at: the point nearest to all
    optical axes (least squares), and a radius that keeps a person in most views."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for m in rig.models():
        d = m.R[2]
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ m.C
    target = np.linalg.lstsq(A, b, rcond=None)[0]
    dists = [np.linalg.norm(m.C[:2] - target[:2]) for m in rig.models()]
    return target[:2], float(np.clip(0.3 * min(dists), 0.2, 2.0))


@dataclass
class World:
    rig: object
    scene: object
    shape: object
    look: object
    jitters: dict       # camera name -> ViewJitter
    centre: np.ndarray  # capture area centre (xy)
    area_radius: float


def sample_world(rng, rig=None, n_cameras=None, occluders=(0, 4), area_radius=None,
                 person_xy=None, keep_radius=0.8, bank=None):
    """A random World; a random rig unless ``rig`` is given. occluders: int or (low, high).
    Occluders keep ``keep_radius`` metres away from person_xy (default: the area centre).
    bank: a scene.scene_bank to draw textures from (fast), else textures are made afresh."""
    if rig is None:
        rig = sample_rig(rng, n_cameras)
    elif not rig.cameras:
        raise ValueError("sample_world: the rig has no cameras")
    centre, radius = capture_area(rig)
    if area_radius is not None:
        if area_radius < 0:
            raise ValueError(f"sample_world: area_radius must be >= 0, got {area_radius}")
        radius = float(area_radius)
    keep = [(centre if person_xy is None else person_xy, keep_radius)]
    cams = np.array([m.C for m in rig.models()])
    scene = sample_scene(rng, cams, centre, radius, occluders, keep_out=keep, bank=bank)
    jitters = {m.name: sample_view_jitter(rng) for m in rig.models()}
    return World(rig, scene, sample_shape(rng), sample_body_appearance(rng, bank), jitters,
                 centre, radius)


def views_truth(world, body, owners=None):
    """Per camera: JointVisibility of the union-20 joints."""
    owners = joint_owners(body) if owners is None else owners
    return {m.name: joint_visibility(world.scene, body, m, owners=owners)
            for m in world.rig.models()}


class FrameRenderer:
    """Renders a World's full frames for a sequence of poses (rays and static scene cached)."""

    def __init__(self, world, cameras=None):
        self.world = world
        self.models = [world.rig.camera(n).model for n in cameras] if cameras else \
            world.rig.models()
        self._cache = {}

    def _static(self, cam):
        if cam.name not in self._cache:
            rg = ray_grid(cam, image_grid(cam.width, cam.height))
            self._cache[cam.name] = (rg, render_static(self.world.scene, rg))
        return self._cache[cam.name]

    def render(self, pose, rng, with_images=True):
        """dict: joints_3d (20,3), joints_3d_h36m (17,3), views {name: {image, joints_2d (20,2),
        visible (20,), label (H,W)}}."""
        body = pose_body(self.world.shape, pose)
        owners = joint_owners(body)
        views = {}
        for cam in self.models:
            vis = joint_visibility(self.world.scene, body, cam, owners=owners)
            view = {"joints_2d": vis.uv, "visible": vis.visible, "visibility": vis}
            if with_images:
                rg, static = self._static(cam)
                layers = render_layers(self.world.scene, rg, body, self.world.look, static)
                res = finish(layers, rg, self.world.jitters[cam.name], rng)
                view["image"], view["label"] = res.image, res.label
            views[cam.name] = view
        return {"joints_3d": body.joints, "joints_3d_h36m": body.joints[UNION_TO_H36M],
                "body": body, "views": views}


def render_crop(world, body, camera, center, side, size, rng, owners=None):
    """One view of a training sample: the crop image rendered through the crop grid, and the
    joints in original (distorted) and crop pixels with their visibility."""
    rg = ray_grid(camera, crop_grid(center, side, size))
    layers = render_layers(world.scene, rg, body, world.look)
    res = finish(layers, rg, world.jitters[camera.name], rng)
    vis = joint_visibility(world.scene, body, camera, owners=owners)
    crop_uv = to_crop(vis.uv, center, side, size)
    in_crop = np.all((crop_uv >= -0.5) & (crop_uv < size - 0.5), axis=1)
    return {"name": camera.name, "image": res.image, "label": res.label, "camera": camera,
            "center": np.asarray(center, dtype=np.float64), "side": float(side),
            "joints_2d": vis.uv, "joints_crop": crop_uv, "visible": vis.visible,
            "in_crop": in_crop, "unoccluded": vis.unoccluded}


class PairSampler:
    """Training pairs for TransFusion: two crops of a camera pair seeing the same person.

    Sample i is a pure function of (seed, i): use ``sample(i)`` for random access (e.g. from
    DataLoader workers) or iterate. Each sample dict holds:
      views: [view_a, view_b], each with image (S,S,3) uint8 BGR, camera (CameraModel), name,
             center (2,), side (crop box in original pixels), joints_2d (20,2) distorted original
             pixels, joints_crop (20,2), visible (20,) bool (in the image and not occluded),
             in_crop (20,), unoccluded (20,), label (S,S) (render labels, for debugging);
      joints_3d (20,3) union and joints_3d_h36m (17,3) world metres; pair (name_a, name_b).

    rig: a fixed Rig (e.g. rig.load_rig(...)) or None for a random rig per sample;
    n_cameras: camera count of random rigs (None = 2..8); occluders: int or (low, high);
    scale_jitter / shift_jitter: crop side x U(1 - s, 1 + s), centre + U(-t, t) * side;
    gesture_rate: share of poses whose arms take a held posture (pose.GESTURES);
    bank_entries: textures kept per kind (walls, floors, cloth), each a function of the seed.
    For speed call runtime.tune_for_rendering() in the process that samples.
    """

    def __init__(self, seed, image_size=128, rig=None, n_cameras=None, occluders=(0, 4),
                 scale_jitter=0.1, shift_jitter=0.05, length=None, bank_entries=48,
                 gesture_rate=0.0):
        if image_size < 16:
            raise ValueError(f"PairSampler: image_size must be >= 16, got {image_size}")
        if rig is not None and not rig.pairs:
            raise ValueError("PairSampler: the rig has no camera pairs")
        if not (0 <= scale_jitter < 1) or shift_jitter < 0:
            raise ValueError(f"PairSampler: scale_jitter must be in [0, 1) and shift_jitter "
                             f">= 0, got {scale_jitter}, {shift_jitter}")
        if not 0.0 <= gesture_rate <= 1.0:
            raise ValueError(f"PairSampler: gesture_rate must be in [0, 1], got {gesture_rate}")
        if n_cameras is not None and n_cameras < 2:
            raise ValueError(f"PairSampler: n_cameras must be >= 2 for pairs, got {n_cameras}")
        self.seed, self.size, self.rig = int(seed), int(image_size), rig
        self.n_cameras, self.occluders = n_cameras, occluders
        self.scale_jitter, self.shift_jitter = scale_jitter, shift_jitter
        self.length, self.gesture_rate = length, float(gesture_rate)
        self.bank = scene_bank(self.seed, bank_entries)

    def __len__(self):
        if self.length is None:
            raise TypeError("PairSampler: infinite (pass length=...)")
        return self.length

    def __getitem__(self, index):
        if self.length is not None and not 0 <= index < self.length:
            raise IndexError(f"PairSampler: index {index} out of range (length {self.length})")
        return self.sample(index)

    def __iter__(self):
        i = 0
        while self.length is None or i < self.length:
            yield self.sample(i)
            i += 1

    def sample(self, index):
        rng = np.random.default_rng([self.seed, int(index)])
        # Draw rig, pair and pose until both cameras see the root in front of them; a rig whose
        # pair cannot see the capture area is redrawn rather than accepted (a root behind a
        # camera has no crop).
        for _ in range(100):
            rig = self.rig if self.rig is not None else sample_rig(rng, self.n_cameras)
            centre, radius = capture_area(rig)
            a, b = rig.pairs[rng.integers(len(rig.pairs))]
            if rng.random() < 0.5:
                a, b = b, a
            cams = [rig.camera(a).model, rig.camera(b).model]
            for _ in range(20):
                pose = sample_pose(rng, centre, radius, self.gesture_rate)
                root = np.array([pose.root_xy[0], pose.root_xy[1], 0.9])
                if all(c.depth(root[None])[0] > 0.8 and c.in_image(c.project(root[None]), 0)[0]
                       for c in cams):
                    break
            world = sample_world(rng, rig, occluders=self.occluders, person_xy=pose.root_xy,
                                 bank=self.bank)
            body = pose_body(world.shape, pose)
            if all(c.depth(body.root[None])[0] > 0.5 for c in cams):
                break
        else:
            raise ValueError(f"PairSampler: no pose seen by both cameras of a pair after 100 "
                             f"draws (seed {self.seed}, index {index})")
        owners = joint_owners(body)
        views = []
        for cam in cams:
            center, side = crop_from_root(cam, body.root)
            side *= rng.uniform(1 - self.scale_jitter, 1 + self.scale_jitter)
            center = center + rng.uniform(-self.shift_jitter, self.shift_jitter, 2) * side
            views.append(render_crop(world, body, cam, center, side, self.size, rng, owners))
        return {"views": views, "joints_3d": body.joints,
                "joints_3d_h36m": body.joints[UNION_TO_H36M], "pair": (a, b)}


def motion_poses(rng, world, kind, n_frames, rate):
    """Poses of one Motion at ``rate`` Hz, inside the world's capture area."""
    if n_frames < 1 or rate <= 0:
        raise ValueError(f"motion_poses: need n_frames >= 1 and rate > 0, got {n_frames}, {rate}")
    motion = Motion(kind, rng, centre=world.centre, area_radius=world.area_radius)
    return [motion.pose(i / rate) for i in range(n_frames)]


def random_poses(rng, world, n_frames, gesture_rate=0.0):
    return [sample_pose(rng, world.centre, world.area_radius, gesture_rate)
            for _ in range(n_frames)]
