"""scripts/make_test_bag.py writes what the rostests replay: per camera image + camera_info with
one stamp per frame, the rig as static TF, the ground truth, and with --roi each camera's person
box, which must be the reference root box of the true root (clipped to the image)."""
import os
import subprocess
import sys

import numpy as np
import pytest

rosbag = pytest.importorskip("rosbag")

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "src"))
from transfusion_pose.crop import Crop  # noqa: E402
from transfusion_pose.rig import load_rig  # noqa: E402

SCRIPT = os.path.join(REPO, "scripts", "make_test_bag.py")
RIG = os.path.join(REPO, "config", "rigs", "h36m_s9.yaml")
WIDTH = 160
FRAMES = 2


@pytest.fixture(scope="module")
def bag_path(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("bag") / "roi.bag")
    subprocess.run([sys.executable, SCRIPT, "--rig", RIG, "--out", out, "--frames", str(FRAMES),
                    "--rate", "5", "--seed", "4", "--width", str(WIDTH), "--roi"],
                   check=True, capture_output=True, text=True)
    return out


@pytest.fixture(scope="module")
def topics(bag_path):
    """topic -> [(bag time, message)] of the bag, read once."""
    out = {}
    with rosbag.Bag(bag_path) as bag:
        for topic, msg, t in bag.read_messages():
            out.setdefault(topic, []).append((t, msg))
    return out


def test_topics_and_stamps(topics):
    rig = load_rig(RIG)
    assert len(topics["/tf_static"]) == 1
    assert len(topics["/tf_static"][0][1].transforms) == len(rig.cameras)
    truth_stamps = [m.header.stamp for _, m in topics["/ground_truth/skeleton"]]
    assert len(truth_stamps) == FRAMES
    for cam in rig.cameras:
        images = topics[cam.image_topic]
        infos = topics[cam.camera_info_topic]
        assert [m.header.stamp for _, m in images] == truth_stamps
        assert [m.header.stamp for _, m in infos] == truth_stamps
        assert images[0][1].width == WIDTH and images[0][1].encoding == "bgr8"
        assert len(topics[f"/{cam.name}/roi"]) == FRAMES


def test_roi_is_the_reference_root_box(topics):
    rig = load_rig(RIG)
    roots = [m.positions[0] for _, m in topics["/ground_truth/skeleton"]]
    checked = 0
    for cam in rig.cameras:
        model = cam.model.scaled(WIDTH / cam.model.width)
        for (_, roi), root in zip(topics[f"/{cam.name}/roi"], roots):
            crop = Crop.from_root(model, [root.x, root.y, root.z], 64)
            lo = np.clip(crop.center - crop.side / 2, 0, [model.width, model.height])
            hi = np.clip(crop.center + crop.side / 2, 0, [model.width, model.height])
            assert roi.width > 0 and roi.height > 0
            assert abs(roi.x_offset - lo[0]) <= 0.5 and abs(roi.y_offset - lo[1]) <= 0.5
            assert abs(roi.x_offset + roi.width - hi[0]) <= 1.0
            assert abs(roi.y_offset + roi.height - hi[1]) <= 1.0
            assert roi.x_offset + roi.width <= model.width
            assert roi.y_offset + roi.height <= model.height
            checked += 1
    assert checked == FRAMES * len(rig.cameras)
