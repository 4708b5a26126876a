"""The synthetic data engine: geometry of the solids, ground truth that matches the pixels,
occlusion that is consistent across views, determinism, formats and parameter checks."""
import numpy as np
import pytest

from transfusion_pose.camera_model import CameraModel
from transfusion_pose.rig import load_rig, rig_from_models, save_rig
from transfusion_pose.skeleton import JOINTS, LIMBS, UNION_JOINTS, UNION_TO_H36M
from transfusion_pose.synth import body as body_mod
from transfusion_pose.synth.appearance import Material, no_jitter
from transfusion_pose.synth.dataset import DatasetWriter, read_dataset
from transfusion_pose.synth.pose import (GESTURES, MOTIONS, Motion, apply_gesture, neutral_pose,
                                        sample_pose)
from transfusion_pose.synth.primitives import Box, Cylinder, Ellipsoid, RoundCone
from transfusion_pose.synth.render import (LABEL_BODY, LABEL_OBJECT, LABEL_OUTSIDE, crop_grid,
                                           image_grid, render)
from transfusion_pose.synth.rig_sampler import look_at, neighbour_pairs, sample_rig
from transfusion_pose.synth.runtime import tune_for_rendering
from transfusion_pose.synth.sample import (FrameRenderer, PairSampler, crop_from_root,
                                           motion_poses, sample_world, to_crop)
from transfusion_pose.synth.scene import SceneObject, sample_scene
from transfusion_pose.synth.visibility import joint_visibility

tune_for_rendering()


def small_rig(rng, n=4, width=200):
    """A random rig with small images so that rendering tests stay fast."""
    rig = sample_rig(rng, n)
    models = [c.model.scaled(width / c.model.width) for c in rig.cameras]
    return rig_from_models(models, rig.pairs)


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --- solids ------------------------------------------------------------------------------------
@pytest.mark.parametrize("solid", [
    RoundCone([0, 0, 0], [0.4, 0.1, 0.2], 0.1, 0.04),
    RoundCone([0, 0, 0], [0, 0.3, 0], 0.03, 0.09),
    Ellipsoid([0.1, 0, 0.2], look_at([0, 0, 0], [1, 2, 0.5]).T, [0.2, 0.1, 0.05]),
    Box([0, 0.1, 0], [0.2, 0.3, 0.1], look_at([0, 0, 0], [1, -1, 0.3]).T),
    Cylinder([0, 0, -0.2], 0.15, 0.5),
])
def test_ray_hits_lie_on_the_surface(solid):
    rng = np.random.default_rng(0)
    origin = np.array([1.5, -1.0, 0.8])
    centre, radius = solid.bound()
    dirs = unit(centre + rng.normal(size=(2000, 3)) * radius * 0.6 - origin)
    t = solid.intersect(origin, dirs)
    hit = np.isfinite(t)
    assert 0.1 < hit.mean() < 1.0
    p = origin + t[hit, None] * dirs[hit]
    # just outside along the normal is outside, just inside is inside
    n = solid.normal(p)
    assert np.allclose(np.linalg.norm(n, axis=1), 1)
    assert not solid.inside(p + 1e-4 * n).any()
    assert solid.inside(p - 1e-4 * n).mean() > 0.99
    # the hit is the first one: points a little before it along the ray are outside
    before = origin + (t[hit, None] - 1e-4) * dirs[hit]
    assert not solid.inside(before).any()
    # rays that miss stay outside along their whole length
    miss = dirs[~hit]
    samples = origin + np.linspace(0.0, 4.0, 200)[:, None, None] * miss[None]
    assert not solid.inside(samples.reshape(-1, 3)).any()


def test_round_cone_rejects_nested_spheres():
    with pytest.raises(ValueError, match="contain"):
        RoundCone([0, 0, 0], [0.01, 0, 0], 0.2, 0.05)


# --- body ----------------------------------------------------------------------------------------
def test_body_joints_and_proportions():
    assert [UNION_JOINTS[u] for u in UNION_TO_H36M] == list(JOINTS)
    assert len(LIMBS) == 16
    rng = np.random.default_rng(1)
    for stature in (1.5, 1.75, 2.0):
        shape = body_mod.sample_shape(rng, stature)
        body = body_mod.pose_body(shape, neutral_pose((0.5, -0.3), heading=1.0))
        j = dict(zip(UNION_JOINTS, body.joints))
        skull_top = max(p.solid.centre[2] + p.solid.radii[2] for p in body.parts
                        if p.name == "head")
        assert abs(skull_top - stature) < 0.05 * stature
        assert min(p.solid.lowest_z() for p in body.parts) == pytest.approx(0.0, abs=1e-9)
        assert np.allclose(j["root"], 0.5 * (j["rhip"] + j["lhip"]))   # H36M root = hip centre
        assert np.allclose(j["root"][:2], [0.5, -0.3])
        assert j["head"][2] > j["nose"][2] > j["neck"][2] > j["belly"][2] > j["root"][2]
        # heading 1.0 rad: facing (-sin, cos); the right hip is on the right of that
        facing = np.array([-np.sin(1.0), np.cos(1.0), 0])
        right = np.cross(facing, [0, 0, 1])
        assert (j["rhip"] - j["root"]) @ right > 0.1 * stature / 1.75
        assert (j["nose"] - j["neck"]) @ facing > 0.05
    # every union joint lies inside some solid, in any pose
    for _ in range(30):
        body = body_mod.pose_body(body_mod.sample_shape(rng), sample_pose(rng))
        assert all(body_mod.joint_owners(body))
        assert np.all(np.isfinite(body.joints))


def test_motions_are_smooth_and_walk_moves():
    rng = np.random.default_rng(2)
    shape = body_mod.sample_shape(rng)
    for kind in MOTIONS:
        motion = Motion(kind, rng, centre=(1.0, 2.0), area_radius=1.5)
        joints = np.array([body_mod.pose_body(shape, motion.pose(i / 30)).joints
                           for i in range(60)])
        step = np.linalg.norm(np.diff(joints, axis=0), axis=2).max()
        assert step < 0.2, kind                      # < 6 m/s for any joint at 30 Hz
        assert np.abs(joints[:, :, 2]).max() < 2.1
        if kind == "walk":
            assert np.linalg.norm(joints[-1, 0, :2] - joints[0, 0, :2]) > 0.5
    with pytest.raises(ValueError, match="kind"):
        Motion("dance", rng)


def _wrists_in_body_frame(shape, pose):
    """Each wrist relative to the root: (towards its own side, forwards, up), metres."""
    j = body_mod.pose_body(shape, pose.clipped()).joints
    U = {n: i for i, n in enumerate(UNION_JOINTS)}
    c, s = np.cos(pose.heading), np.sin(pose.heading)
    right, forward = np.array([c, s, 0.0]), np.array([-s, c, 0.0])  # heading 0 faces +y
    out = {}
    for side, x in (("r", 1.0), ("l", -1.0)):
        w = j[U[f"{side}wri"]] - j[U["root"]]
        out[side] = np.array([x * w @ right, w @ forward, w[2]])
    return out


def test_gestures_put_the_wrists_where_they_are_named():
    rng = np.random.default_rng(4)
    got = {k: [] for k in GESTURES}
    for kind in GESTURES:
        for _ in range(40):
            pose = neutral_pose(heading=rng.uniform(-np.pi, np.pi))
            apply_gesture(pose, kind, rng)
            moved = [s for s in "rl" if f"{s}_elbow" in pose.angles
                     and pose.angles[f"{s}_elbow"] != neutral_pose().angles[f"{s}_elbow"]]
            assert moved and (len(moved) == 2 or GESTURES[kind][0] != "both"), kind
            w = _wrists_in_body_frame(body_mod.sample_shape(rng), pose)
            got[kind] += [w[s] for s in moved]
    med = {k: np.median(np.array(v), axis=0) for k, v in got.items()}
    assert abs(med["crossed"][0]) < 0.08 and med["crossed"][2] > 0.25   # at the midline, chest
    assert med["clasped"][0] < 0.05 and med["clasped"][1] > 0.1         # in front of the belly
    assert med["behind_back"][1] < -0.05                                # behind the pelvis
    assert med["phone"][2] > 0.45                                       # up by the head
    assert med["hips"][0] > 0.12 and abs(med["hips"][2]) < 0.25         # at the side, hip high
    with pytest.raises(ValueError, match="kind"):
        apply_gesture(neutral_pose(), "wave", rng)


def test_gesture_rate_zero_is_the_stream_without_gestures():
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    for _ in range(20):
        p, q = sample_pose(a), sample_pose(b, gesture_rate=0.0)
        assert p.angles == q.angles and p.root_xy == q.root_xy
    assert a.random() == b.random()  # the same draws: benchmark sets stay byte-identical
    rng = np.random.default_rng(9)

    def posture(p):  # the gesture whose ranges hold every angle of some arm, or None
        for kind, (_, ranges) in GESTURES.items():
            for side in "rl":
                if all(lo <= p.angle(f"{side}_{n}") <= hi for n, (lo, hi) in ranges.items()):
                    return kind
        return None
    assert all(posture(sample_pose(rng, gesture_rate=1.0)) for _ in range(30))
    assert sum(posture(sample_pose(rng)) is not None for _ in range(200)) < 10  # rare without
    with pytest.raises(ValueError, match="gesture_rate"):
        sample_pose(rng, gesture_rate=1.5)


# --- rendering ground truth ---------------------------------------------------------------
def test_visible_joints_project_onto_the_body():
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(3):
        world = sample_world(rng, small_rig(rng, 3), occluders=(1, 3))
        pose = sample_pose(rng, world.centre, world.area_radius)
        frame = FrameRenderer(world).render(pose, rng)
        for cam in world.rig.models():
            view = frame["views"][cam.name]
            uv, vis = view["joints_2d"], view["visible"]
            # the 3-D joints reproject to the stored 2-D joints
            assert np.allclose(cam.project(frame["joints_3d"]), uv, atol=1e-9)
            # rendering exactly at the joint pixels: visible joints show the body
            labels = render(world.scene, cam, uv[None], frame["body"], world.look).label[0]
            assert np.all(labels[vis] >= LABEL_BODY)
            # the full frame agrees at the nearest pixel for nearly all visible joints
            px = np.round(uv[vis]).astype(int)
            if len(px):
                on_body = view["label"][px[:, 1], px[:, 0]] >= LABEL_BODY
                assert on_body.mean() >= 0.8
            checked += int(vis.sum())
    assert checked > 40


def test_occlusion_is_consistent_across_views():
    rng = np.random.default_rng(4)
    K = np.array([[300.0, 0, 159.5], [0, 300, 119.5], [0, 0, 1]])
    target = np.array([0, 0, 1.0])
    front_c, side_c = np.array([0, 4.0, 1.2]), np.array([4.0, 0, 1.2])
    front = CameraModel(320, 240, K, np.zeros(5), "plumb_bob", look_at(front_c, target),
                        front_c, "front")
    side = CameraModel(320, 240, K, [-0.1, 0.01, 0, 0, 0], "plumb_bob",
                       look_at(side_c, target), side_c, "side")
    rig = rig_from_models([front, side], [("front", "side")])
    world = sample_world(rng, rig, occluders=0)
    # facing the front camera (+y), right side towards the side camera (+x)
    body = body_mod.pose_body(world.shape, neutral_pose((0.0, 0.0), heading=0.0))
    knee = body.joints[UNION_JOINTS.index("rkne")]
    # a box standing on the floor halfway between the front camera and the right knee
    mid = 0.5 * (front_c + knee)
    half_z = 0.5 * (mid[2] + 0.2)
    world.scene.objects.append(SceneObject(Box([mid[0], mid[1], half_z], [0.3, 0.1, half_z]),
                                           Material(np.full((4, 4, 3), 0.5, np.float32), 1.0),
                                           True))
    j = UNION_JOINTS.index("rkne")
    vf = joint_visibility(world.scene, body, front)
    vs = joint_visibility(world.scene, body, side)
    assert not vf.visible[j] and vf.occluder[j] == 0
    assert vs.visible[j]
    lab_f = render(world.scene, front, vf.uv[None, [j]], body, world.look).label[0, 0]
    lab_s = render(world.scene, side, vs.uv[None, [j]], body, world.look).label[0, 0]
    assert lab_f == LABEL_OBJECT + 0 and lab_s >= LABEL_BODY
    # both views' 2-D joints are images of the same 3-D point: their rays meet at the knee
    rays = [front.pixel_to_ray(vf.uv[[j]])[0], side.pixel_to_ray(vs.uv[[j]])[0]]
    A = np.stack([rays[0], -rays[1]], axis=1)
    s, t = np.linalg.lstsq(A, side_c - front_c, rcond=None)[0]
    p, q = front_c + s * rays[0], side_c + t * rays[1]
    assert np.linalg.norm(p - q) < 1e-8 and np.linalg.norm(p - knee) < 1e-8
    # random scenes: an object-occluded joint's pixel shows that object in that view
    found = 0
    for _ in range(6):
        world = sample_world(rng, small_rig(rng, 4), occluders=4)
        pose = sample_pose(rng, world.centre, world.area_radius)
        bod = body_mod.pose_body(world.shape, pose)
        for cam in world.rig.models():
            v = joint_visibility(world.scene, bod, cam)
            hid = v.in_front & v.in_image & (v.occluder >= 0)
            if hid.any():
                labels = render(world.scene, cam, v.uv[None, hid], bod, world.look).label[0]
                assert np.all(labels == LABEL_OBJECT + v.occluder[hid])
                found += int(hid.sum())
    assert found > 0


def test_crop_render_equals_full_frame_pixels():
    rng = np.random.default_rng(5)
    world = sample_world(rng, small_rig(rng, 2, width=160), occluders=2)
    cam = world.rig.models()[0]
    pose = sample_pose(rng, world.centre, world.area_radius)
    body = body_mod.pose_body(world.shape, pose)
    full = render(world.scene, cam, image_grid(cam.width, cam.height), body, world.look)
    # a crop whose pixels fall exactly on every second image pixel, partly outside the image
    size = 64
    center = np.array([40.0, 50.0])
    crop = render(world.scene, cam, crop_grid(center, 2 * size, size), body, world.look)
    u = (center[0] + 2 * (np.arange(size) - size / 2)).astype(int)
    v = (center[1] + 2 * (np.arange(size) - size / 2)).astype(int)
    inside_u, inside_v = (u >= 0) & (u < cam.width), (v >= 0) & (v < cam.height)
    sub = np.ix_(np.flatnonzero(inside_v), np.flatnonzero(inside_u))
    assert np.array_equal(crop.image[sub], full.image[np.ix_(v[inside_v], u[inside_u])])
    assert np.array_equal(crop.label[sub], full.label[np.ix_(v[inside_v], u[inside_u])])
    # outside the original image the crop is black, like warpAffine's border
    assert np.all(crop.label[~inside_v] == LABEL_OUTSIDE)
    assert np.all(crop.image[:, ~inside_u] == 0)
    assert (full.label >= LABEL_BODY).any()


# --- training pairs -----------------------------------------------------------------------
def test_pair_sampler_outputs_and_determinism():
    sampler = PairSampler(seed=7, image_size=64, n_cameras=3)
    a = sampler.sample(2)
    assert len(a["views"]) == 2 and a["pair"][0] != a["pair"][1]
    assert a["joints_3d"].shape == (20, 3) and a["joints_3d_h36m"].shape == (17, 3)
    assert np.array_equal(a["joints_3d_h36m"], a["joints_3d"][UNION_TO_H36M])
    for v in a["views"]:
        assert v["image"].shape == (64, 64, 3) and v["image"].dtype == np.uint8
        assert v["joints_2d"].shape == (20, 2) and v["visible"].shape == (20,)
        assert np.allclose(v["camera"].project(a["joints_3d"]), v["joints_2d"])
        assert np.allclose(to_crop(v["joints_2d"], v["center"], v["side"], 64), v["joints_crop"])
        # the crop is the official box around the root, up to the +-10 % / 5 % jitter
        c0, side0 = crop_from_root(v["camera"], a["joints_3d"][0])
        assert 0.89 < v["side"] / side0 < 1.11
        assert np.all(np.abs(v["center"] - c0) <= 0.051 * v["side"])
        assert not (v["visible"] & ~v["unoccluded"]).any()
    # same seed and index -> same sample, whatever was drawn before; other seed -> different
    sampler.sample(0)
    b = PairSampler(seed=7, image_size=64, n_cameras=3).sample(2)
    for va, vb in zip(a["views"], b["views"]):
        assert np.array_equal(va["image"], vb["image"])
        assert np.array_equal(va["joints_2d"], vb["joints_2d"])
    c = PairSampler(seed=8, image_size=64, n_cameras=3).sample(2)
    assert not np.array_equal(a["views"][0]["image"], c["views"][0]["image"])
    assert not np.allclose(a["joints_3d"], c["joints_3d"])


def test_crop_box_matches_the_crop_contract():
    crop_mod = pytest.importorskip("transfusion_pose.crop")
    rng = np.random.default_rng(6)
    rig = sample_rig(rng, 3)
    for cam in rig.models():
        root = np.array([rng.normal(0, 0.5), rng.normal(0, 0.5), 0.95])
        center, side = crop_from_root(cam, root)
        crop = crop_mod.Crop.from_root(cam, root, 256)
        assert np.allclose(crop.center, center) and crop.side == pytest.approx(side)
        # side = 2 m at the root depth, pinhole
        assert side == pytest.approx(2.0 * cam.K[0, 0] / cam.depth(root[None])[0])
        # our crop grid is the contract's inverse affine (float32 getAffineTransform: 1e-3 px)
        grid = crop_grid(center, side, 256)
        inv = crop.inverse_affine()
        xy = np.array([[0.0, 0.0], [255.0, 17.0], [128.0, 128.0]])
        ref = xy @ inv[:, :2].T + inv[:, 2]
        assert np.allclose(grid[xy[:, 1].astype(int), xy[:, 0].astype(int)], ref, atol=2e-3)


# --- rigs -------------------------------------------------------------------------------------
def test_random_rig_properties_and_round_trip(tmp_path):
    rng = np.random.default_rng(9)
    for n in (2, 5, 8):
        rig = sample_rig(rng, n)
        assert rig.names() == [f"cam{i + 1}" for i in range(n)]
        assert rig.pairs == neighbour_pairs(rig.names())
        for m in rig.models():
            r = np.hypot(*m.C[:2])
            assert 2.5 <= r <= 6.0 and 0.5 <= m.C[2] <= 3.0
            fov = 2 * np.degrees(np.arctan(0.5 * m.width / m.K[0, 0]))
            assert 39.9 < fov < 90.1
            # aimed near the capture area: the area centre is in front and in the image
            target = np.array([[0.0, 0.0, 1.0]])
            assert m.depth(target)[0] > 0 and m.in_image(m.project(target), margin=m.width)[0]
        path = tmp_path / f"rig{n}.yaml"
        save_rig(rig, path)
        again = load_rig(path)
        assert again.pairs == rig.pairs
        for a, b in zip(rig.models(), again.models()):
            for key in ("K", "D", "R", "C"):
                assert np.allclose(getattr(a, key), getattr(b, key), atol=1e-12)
    assert neighbour_pairs(["a", "b", "c"]) == [("a", "b"), ("c", "a")]


@pytest.mark.parametrize("call, word", [
    (lambda r: sample_rig(r, 0), "n_cameras"),
    (lambda r: sample_rig(r, 3, radius=(-1.0, 2.0)), "radius"),
    (lambda r: sample_rig(r, 3, height=(2.0, 1.0)), "height"),
    (lambda r: sample_rig(r, 3, fov=(40.0, 175.0)), "fov"),
    (lambda r: PairSampler(0, n_cameras=1), "n_cameras"),
    (lambda r: PairSampler(0, image_size=4), "image_size"),
    (lambda r: PairSampler(0, scale_jitter=1.5), "scale_jitter"),
    (lambda r: PairSampler(0, gesture_rate=-0.1), "gesture_rate"),
    (lambda r: sample_scene(r, [[0, 0, 1]], n_occluders=-1), "n_occluders"),
    (lambda r: sample_scene(r, [[0, 0, 1]], area_radius=-2), "area_radius"),
    (lambda r: body_mod.sample_shape(r, stature=3.0), "stature"),
    (lambda r: crop_grid((0, 0), 0.0, 64), "side"),
    (lambda r: image_grid(0, 10), "size"),
    (lambda r: motion_poses(r, None, "walk", 0, 10), "n_frames"),
])
def test_bad_parameters_raise(call, word):
    with pytest.raises(ValueError, match=word):
        call(np.random.default_rng(0))


# --- dataset folders ------------------------------------------------------------------------
def test_dataset_round_trip(tmp_path):
    rng = np.random.default_rng(10)
    rig = small_rig(rng, 2, width=96)
    world = sample_world(rng, rig, occluders=1)
    renderer = FrameRenderer(world)
    with DatasetWriter(tmp_path, rig) as writer:
        for i, pose in enumerate(motion_poses(rng, world, "walk", 3, 10.0)):
            writer.add(i, 1000.0 + i / 10, renderer.render(pose, rng))
    ds = read_dataset(tmp_path)
    assert ds.joint_names == list(JOINTS) and ds.world_frame == "world"
    assert [f["id"] for f in ds.frames] == ["000000", "000001", "000002"]
    assert [f["stamp"] for f in ds.frames] == pytest.approx([1000.0, 1000.1, 1000.2])
    for fr in ds.frames:
        assert fr["joints_3d"].shape == (17, 3)
        for cam in ds.rig.cameras:
            view = fr["views"][cam.name]
            assert view["visible"].dtype == bool and view["visible"].shape == (17,)
            assert np.abs(cam.model.project(fr["joints_3d"]) - view["joints_2d"]).max() < 1e-3
            img = ds.image(cam.name, fr["id"])
            assert img.shape == (cam.model.height, cam.model.width, 3)
    with pytest.raises(ValueError, match="no image"):
        ds.image("cam1", "999999")


def test_no_jitter_render_is_clean():
    rng = np.random.default_rng(11)
    world = sample_world(rng, small_rig(rng, 2, width=64), occluders=0)
    cam = world.rig.models()[0]
    a = render(world.scene, cam, image_grid(cam.width, cam.height), jitter=no_jitter())
    b = render(world.scene, cam, image_grid(cam.width, cam.height), jitter=no_jitter())
    assert np.array_equal(a.image, b.image) and a.image.std() > 1
    assert not (a.label >= LABEL_BODY).any()
