#!/usr/bin/python3
"""rostest: an uncalibrated CameraInfo (K = 0) on cam1, then an image with an unknown encoding on
cam3, stop pair cam1-cam3 with throttled errors naming the topic (and ERROR diagnostics), while
pair cam2-cam4 keeps publishing. The images come from main.bag, republished with current stamps."""
import os
import sys
import time
import unittest

import rosbag
import rospy
import rostest
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import CameraInfo, Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import GraphRecorder, wait_for_connections  # noqa: E402

FRAMES = 20


class BadInputs(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.errors = []
        rospy.Subscriber("/rosout", Log, lambda m: cls.errors.append(m.msg)
                         if m.level >= Log.ERROR else None, queue_size=100)
        cls.rec = GraphRecorder(rospy.get_param("~rig"))
        topics = {c["name"]: (c["image_topic"], c["camera_info_topic"]) for c in cls.rec.cameras}
        frames = {}
        with rosbag.Bag(rospy.get_param("~bag")) as bag:
            wanted = [t for pair in topics.values() for t in pair]
            for topic, msg, _ in bag.read_messages(topics=wanted):
                frames.setdefault(msg.header.stamp.to_nsec(), {})[topic] = msg
        cls.frames = [frames[k] for k in sorted(frames)][:FRAMES]
        pubs = {t: rospy.Publisher(t, Image if t in [i for i, _ in topics.values()] else CameraInfo,
                                   queue_size=5) for pair in topics.values() for t in pair}
        cls.rec.wait_for_graph()
        wait_for_connections(list(pubs.values()))
        cam1_info, cam3_image = topics["cam1"][1], topics["cam3"][0]
        rate = rospy.Rate(5)
        for i, frame in enumerate(cls.frames):
            stamp = rospy.Time.now()
            for topic, msg in frame.items():
                msg.header.stamp = stamp
                if topic == cam1_info and i < FRAMES // 2:
                    msg.K = [0.0] * 9  # what an uncalibrated driver publishes
                if topic == cam3_image and i >= FRAMES // 2:
                    msg.encoding = "no_such_encoding"
                pubs[topic].publish(msg)
            rate.sleep()
        time.sleep(2.5)  # last sets processed, diagnostics refreshed

    def test_good_pair_keeps_publishing(self):
        for name in ("cam2", "cam4"):
            self.assertGreaterEqual(len(self.rec.keypoints[name]), FRAMES // 2, name)
        for name in ("cam1", "cam3"):
            self.assertEqual(len(self.rec.keypoints[name]), 0, name)
        # two views (one pair) still triangulate
        self.assertGreaterEqual(len(self.rec.skeletons), FRAMES // 2)

    def test_errors_name_the_topic(self):
        self.assertTrue([e for e in self.errors if "/cam1/camera_info" in e and "K" in e],
                        f"{self.errors}")
        self.assertTrue([e for e in self.errors if "/cam3/image_raw" in e], f"{self.errors}")
        # throttled: not one error per frame
        self.assertLess(len(self.errors), FRAMES // 2, f"{self.errors}")

    def test_rig_tf_publisher(self):
        # no bag here: the camera frames come from rig_tf_publisher.py alone
        for cam in self.rec.cameras:
            t = self.rec.tf_buffer.lookup_transform(self.rec.world_frame, cam["frame_id"],
                                                    rospy.Time(0), rospy.Duration(2.0))
            r = t.transform.rotation
            q_got, q_want = [r.x, r.y, r.z, r.w], list(cam["pose"]["rotation"])
            sign = 1.0 if sum(a * b for a, b in zip(q_got, q_want)) >= 0 else -1.0  # q ~ -q
            got = [t.transform.translation.x, t.transform.translation.y,
                   t.transform.translation.z] + [sign * q for q in q_got]
            want = list(cam["pose"]["translation"]) + q_want
            for g, w in zip(got, want):
                self.assertAlmostEqual(g, w, places=6, msg=cam["name"])

    def test_diagnostics(self):
        pairs = self.rec.pair_diagnostics()
        bad = next(v for k, v in pairs.items() if k.endswith("cam1-cam3"))
        good = next(v for k, v in pairs.items() if k.endswith("cam2-cam4"))
        self.assertGreater(int(bad["failed"]), 0, f"{bad}")
        self.assertEqual(int(bad["processed"]), 0)
        self.assertEqual(bad["_level"], 2, f"{bad}")  # ERROR
        self.assertGreater(int(good["processed"]), 0, f"{good}")
        self.assertEqual(int(good["failed"]), 0)


if __name__ == "__main__":
    rospy.init_node("test_bad_inputs")
    rostest.rosrun("transfusion_pose", "bad_inputs", BadInputs)
