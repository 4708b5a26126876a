#!/usr/bin/python3
"""rostest: the bag's images published raw and as JPEG on <image_topic>/compressed (quality 95),
with the bag's person ROIs for both pair nodelets. The compressed nodelet (the image_transport
plugin where installed, else the built-in OpenCV decoder) must give the raw nodelet's keypoints
within JPEG noise; the nodelet asking for a transport that does not exist must say so once
(FATAL, naming it) and report ERROR in the diagnostics, and the manager must keep serving."""
import os
import subprocess
import sys
import time
import unittest

import cv2
import numpy as np
import rosbag
import rospy
import rostest
from cv_bridge import CvBridge
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import CompressedImage, RegionOfInterest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import camera_publishers, load_rig_cameras, wait_for_connections  # noqa: E402

from transfusion_pose.msg import Keypoints2D  # noqa: E402

FRAMES = 12
JPEG_QUALITY = 95


class CompressedInput(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.logs, cls.diagnostics = [], {}
        rospy.Subscriber("/rosout", Log, lambda m: cls.logs.append(m), queue_size=200)
        rospy.Subscriber("/diagnostics", DiagnosticArray, cls._on_diagnostics, queue_size=20)
        _, cameras = load_rig_cameras(rospy.get_param("~rig"))
        # Loaded from here, once /rosout is heard: its FATAL line comes at once.
        time.sleep(1.0)
        cls.missing = subprocess.Popen(
            ["rosrun", "nodelet", "nodelet", "load", "transfusion_pose/PairFusionNodelet",
             "/transfusion_pose_manager", "--no-bond", "__name:=missing_pair_fusion",
             "_rig:=" + rospy.get_param("~rig"), "_model:=" + rospy.get_param("~model"),
             "_image_transport:=no_such_transport"])
        cls.keypoints = {}  # (namespace, camera) -> {stamp_ns: Keypoints2D}
        subs = []
        for ns in ("", "/raw"):
            for c in cameras:
                store = cls.keypoints.setdefault((ns, c["name"]), {})
                subs.append(rospy.Subscriber(
                    f"{ns}/{c['name']}/keypoints", Keypoints2D,
                    lambda m, s=store: s.setdefault(m.header.stamp.to_nsec(), m), queue_size=50))
        frames = {}
        topics = {}
        for c in cameras:
            topics[c["image_topic"]] = ("image", c["name"])
            topics[c["camera_info_topic"]] = ("info", c["name"])
            topics[f"/{c['name']}/roi"] = ("roi", c["name"])
        with rosbag.Bag(rospy.get_param("~bag")) as bag:
            for topic, msg, t in bag.read_messages(topics=list(topics)):
                kind, name = topics[topic]
                stamp = msg.header.stamp.to_nsec() if hasattr(msg, "header") else t.to_nsec()
                frames.setdefault(stamp, {})[(kind, name)] = msg
        ordered = [frames[k] for k in sorted(frames) if len(frames[k]) == 3 * len(cameras)]
        bridge = CvBridge()
        pubs = camera_publishers(cameras)
        for c in cameras:
            n = c["name"]
            pubs[("roi", n)] = rospy.Publisher(f"/{n}/roi", RegionOfInterest, queue_size=1)
            pubs[("raw_roi", n)] = rospy.Publisher(f"/raw/{n}/roi", RegionOfInterest, queue_size=1)
        deadline = time.time() + 90
        while not all(p.get_num_connections() > 0 for k, p in pubs.items()
                      if k[0] in ("image", "jpeg", "info")):
            if time.time() > deadline:
                raise AssertionError("the pair nodelets never subscribed to the inputs")
            time.sleep(0.2)
        wait_for_connections(list(pubs.values()))
        cls.sent = []
        # Both nodelets keep up, each processing a frame within ~roi_timeout of its ROI.
        rate = rospy.Rate(1)
        for frame in ordered[:FRAMES]:
            stamp = rospy.Time.now()
            cls.sent.append(stamp.to_nsec())
            for c in cameras:
                n = c["name"]
                pubs[("roi", n)].publish(frame[("roi", n)])
                pubs[("raw_roi", n)].publish(frame[("roi", n)])
            for c in cameras:
                n = c["name"]
                image, info = frame[("image", n)], frame[("info", n)]
                image.header.stamp = info.header.stamp = stamp
                bgr = bridge.imgmsg_to_cv2(image, "bgr8")
                ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                assert ok
                compressed = CompressedImage(header=image.header, format="bgr8; jpeg compressed bgr8",
                                             data=jpeg.tobytes())
                pubs[("image", n)].publish(image)
                pubs[("jpeg", n)].publish(compressed)
                pubs[("info", n)].publish(info)
            rate.sleep()
        time.sleep(3.0)  # last sets processed, diagnostics refreshed

    @classmethod
    def tearDownClass(cls):
        cls.missing.terminate()
        cls.missing.wait(timeout=10)

    @classmethod
    def _on_diagnostics(cls, msg):
        for status in msg.status:
            cls.diagnostics[status.name] = status

    def test_compressed_keypoints_match_raw(self):
        errors, compared = [], 0
        for (ns, name), by_stamp in self.keypoints.items():
            if ns:
                continue
            raw = self.keypoints[("/raw", name)]
            self.assertGreaterEqual(len(by_stamp), FRAMES // 2, f"{name}: compressed keypoints")
            for stamp, msg in by_stamp.items():
                other = raw.get(stamp)
                if other is None:
                    continue
                if (msg.crop.x_offset, msg.crop.width) != (other.crop.x_offset, other.crop.width):
                    continue  # one of them ran after the ROI went stale: another crop
                compared += 1
                for j in range(len(msg.x)):
                    if msg.valid[j] and other.valid[j]:
                        errors.append(np.hypot(msg.x[j] - other.x[j], msg.y[j] - other.y[j]))
        self.assertGreaterEqual(compared, 3 * FRAMES, "views compared with the same crop")
        errors = np.array(errors)
        # The 320-px images' crops map one heatmap cell (4 px at 128 px) to about 1-3 image px.
        rospy.loginfo("compressed vs raw keypoints: %d views, %d joints, median %.2f px, "
                      "mean %.2f px, 95th %.2f px, identical %.1f %%", compared, len(errors),
                      np.median(errors), errors.mean(), np.percentile(errors, 95),
                      100.0 * np.mean(errors < 1e-3))
        self.assertLess(np.median(errors), 1.0)
        self.assertLess(np.percentile(errors, 95), 6.0)

    def test_missing_transport_is_one_clear_error(self):
        fatal = [m.msg for m in self.logs if m.level >= Log.FATAL and "no_such_transport" in m.msg]
        self.assertEqual(len(fatal), 1, f"{[m.msg for m in self.logs if m.level >= Log.ERROR]}")
        self.assertIn("not installed", fatal[0])
        start = [s for k, s in self.diagnostics.items() if "missing_pair_fusion" in k]
        self.assertTrue(start, f"{list(self.diagnostics)}")
        self.assertEqual(start[0].level, 2)
        self.assertIn("not started", start[0].message)


if __name__ == "__main__":
    rospy.init_node("test_compressed_input")
    rostest.rosrun("transfusion_pose", "compressed_input", CompressedInput)
