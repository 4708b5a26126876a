"""Mirrored pairs (train.py --mirror): the example made from both views mirrored is the plain
example mirrored, as the C++ flip test assumes (test/core/test_flip_test.cpp pins the same rays)."""
import numpy as np

from transfusion_pose import mirror
from transfusion_pose.camera_model import CameraModel
from transfusion_pose.skeleton import FLIP_PAIRS, UNION_JOINTS, UNION_TO_H36M
from transfusion_pose.targets import supervised_channels
from transfusion_pose.train_data import make_example, sample_views

SIZE = 128


def camera(centre, target, name, cx):
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    K = [[1150.0, 0, cx], [0, 1148.0, 495.0], [0, 0, 1]]
    return CameraModel(1000, 1002, K, [0.1, -0.05, 0.001, 0.002, 0.0], "plumb_bob", R, centre, name)


def sample():
    rng = np.random.default_rng(3)
    target = np.array([0.1, 0.2, 0.9])
    cams = [camera(np.array([-1.8, -4.5, 1.6]), target, "a", 510.0),
            camera(np.array([1.6, -4.9, 1.5]), target, "b", 497.5)]
    joints_3d = target + rng.uniform(-0.4, 0.4, (len(UNION_JOINTS), 3))
    views = []
    for cam in cams:
        uv = cam.project(joints_3d)
        centre = uv.mean(axis=0) + rng.uniform(-10, 10, 2)
        views.append({"image": rng.integers(0, 255, (SIZE, SIZE, 3), dtype=np.uint8),
                      "camera": cam, "center": centre, "side": 420.0, "joints_2d": uv,
                      "visible": rng.random(len(UNION_JOINTS)) > 0.3})
    return {"views": views, "joints_3d": joints_3d}


def test_union_mirror_is_the_h36m_flip_pairs_on_the_union_channels():
    m = mirror.UNION_MIRROR
    assert all(m[m[c]] == c for c in range(len(m)))
    for a, b in FLIP_PAIRS:
        assert m[UNION_TO_H36M[a]] == UNION_TO_H36M[b]
    # The C++ unionMirror() (src/core/flip_test.cpp) has the same table: the shared parity
    # fixture's "union_mirror" pins both (test_parity.py, test/core/test_parity.cpp).
    assert m != list(range(len(m)))


def test_the_mirrored_sample_is_the_plain_example_mirrored():
    s = sample()
    sup = supervised_channels(len(UNION_JOINTS))
    plain = make_example(sample_views(s), SIZE, "pair", sup)
    mirrored = make_example(sample_views(mirror.mirror_sample(s)), SIZE, "pair", sup)
    m = mirror.UNION_MIRROR
    for v in range(2):
        np.testing.assert_allclose(mirrored.rays[v], mirror.mirror_token_rays(plain.rays[v], 16),
                                   atol=1e-5)
        # crop pixel u of the plain crop is size-1-u of the mirrored one
        expected = plain.joints_crop[v][m].copy()
        expected[:, 0] = SIZE - 1 - expected[:, 0]
        np.testing.assert_allclose(mirrored.joints_crop[v], expected, atol=1e-3)
        np.testing.assert_array_equal(mirrored.occluded[v], plain.occluded[v][m])
        np.testing.assert_array_equal(mirrored.weight[v], plain.weight[v][m])
        # the images are the plain crops flipped (same normalisation)
        np.testing.assert_allclose(mirrored.images[v], plain.images[v][:, :, ::-1], atol=1e-6)
    # The epipolar geometry is a mirror's: world rays and centres reflected by WORLD_MIRROR.
    np.testing.assert_allclose(mirrored.centres, plain.centres @ mirror.WORLD_MIRROR.T, atol=1e-5)
    n = 16
    for v in range(2):
        flipped_tokens = plain.rays_world[v].reshape(n, n, 3)[:, ::-1].reshape(-1, 3)
        np.testing.assert_allclose(mirrored.rays_world[v], flipped_tokens @ mirror.WORLD_MIRROR.T,
                                   atol=1e-5)


def test_mirroring_twice_gives_the_sample_back():
    s = sample()
    twice = mirror.mirror_sample(mirror.mirror_sample(s))
    for a, b in zip(s["views"], twice["views"]):
        np.testing.assert_array_equal(a["image"], b["image"])
        np.testing.assert_allclose(a["joints_2d"], b["joints_2d"], atol=1e-9)
        np.testing.assert_allclose(a["center"], b["center"], atol=1e-9)
        np.testing.assert_allclose(a["camera"].R, b["camera"].R, atol=1e-12)
        np.testing.assert_allclose(a["camera"].K, b["camera"].K, atol=1e-12)
    np.testing.assert_allclose(s["joints_3d"], twice["joints_3d"], atol=1e-12)


def test_the_stream_mirrors_every_other_sample_and_pass():
    from transfusion_pose import train_data

    class Cache:
        def get(self, index):
            return sample()

    assert [train_data.is_mirrored(7, p) for p in range(4)] == [True, False, True, False]
    assert [train_data.is_mirrored(8, p) for p in range(4)] == [False, True, False, True]
    plain = train_data.reused_sample(Cache(), 0, 0)
    flipped = train_data.reused_sample(Cache(), 0, 0, mirrored=True)
    for a, b in zip(plain["views"], flipped["views"]):
        np.testing.assert_array_equal(b["image"], a["image"][:, ::-1])
