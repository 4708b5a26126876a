#!/usr/bin/python3
"""rostest: the triangulation nodelet alone, fed the bag's ground-truth joints projected (with
distortion) into every camera as Keypoints2D, plus the bag's CameraInfo. It must give back the
ground truth (undistortion from camera_info, extrinsics from rig_tf_publisher's TF), with all
views, and the body TF at the hip midpoint. One camera going silent leaves three views."""
import math
import os
import sys
import time
import unittest

import numpy as np
import rospy
import rostest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import (has_root, keypoints_message, triangulation_test_inputs)  # noqa: E402


FRAMES = 15
SILENT = "cam4"


class TriangulationAccuracy(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rig, cls.rec, truth, kp_pubs = triangulation_test_inputs()
        cls.truth = {}   # stamp ns -> (17, 3)
        cls.sent = {}    # stamp ns -> wall time published
        cls.silent = set()
        rate = rospy.Rate(5)
        for i in range(2 * FRAMES):
            X = truth[i % len(truth)]
            stamp = rospy.Time.now()
            cls.truth[stamp.to_nsec()] = X
            cls.sent[stamp.to_nsec()] = time.time()
            for c in cls.rig.cameras:
                if c.name == SILENT and i >= FRAMES:
                    cls.silent.add(stamp.to_nsec())
                    continue
                kp_pubs[c.name].publish(keypoints_message(c, X, stamp))
            rate.sleep()
        time.sleep(2.5)

    def skeletons(self, silent):
        return [m for _, m in self.rec.skeletons
                if (m.header.stamp.to_nsec() in self.silent) == silent]

    def test_recovers_the_ground_truth_with_all_views(self):
        full = self.skeletons(False)
        self.assertGreaterEqual(len(full), FRAMES - 2)
        for msg in full:
            X = self.truth[msg.header.stamp.to_nsec()]
            err = [1000 * math.dist([p.x, p.y, p.z], x) for p, x in zip(msg.positions, X)]
            self.assertLess(max(err), 1.0, f"mm {err}")
            self.assertEqual(list(msg.num_views), [4] * 17)
            self.assertLess(max(msg.reprojection_error), 0.05)
            self.assertAlmostEqual(msg.confidence[0], 0.9, places=5)

    def test_silent_camera_leaves_three_views(self):
        partial = self.skeletons(True)
        self.assertGreaterEqual(len(partial), FRAMES - 8)  # the first ones wait for cam4
        for msg in partial:
            X = self.truth[msg.header.stamp.to_nsec()]
            err = [1000 * math.dist([p.x, p.y, p.z], x) for p, x in zip(msg.positions, X)]
            self.assertLess(max(err), 1.0)
            self.assertEqual(list(msg.num_views), [3] * 17)
        latencies = [wall - self.sent[m.header.stamp.to_nsec()]
                     for wall, m in self.rec.skeletons if m.header.stamp.to_nsec() in self.silent]
        tail = latencies[len(latencies) // 2:]
        self.assertTrue(tail)
        self.assertLess(max(tail), 0.5, f"no waiting for {SILENT} once it is silent: {tail}")

    def test_body_frame_at_the_hip_midpoint(self):
        msg = next(m for m in self.skeletons(False) if has_root(m))
        t = self.rec.tf_buffer.lookup_transform(self.rec.world_frame, f"body_{msg.body_id}",
                                                msg.header.stamp, rospy.Duration(1.0))
        X = self.truth[msg.header.stamp.to_nsec()]
        mid = (X[1] + X[4]) / 2
        origin = [t.transform.translation.x, t.transform.translation.y,
                  t.transform.translation.z]
        self.assertLess(math.dist(origin, mid), 1e-3)
        # z axis (up) of the body frame: from the hips towards the neck
        q = t.transform.rotation
        z = [2 * (q.x * q.z + q.w * q.y), 2 * (q.y * q.z - q.w * q.x),
             1 - 2 * (q.x * q.x + q.y * q.y)]
        up = (X[8] - mid) / np.linalg.norm(X[8] - mid)
        self.assertGreater(float(np.dot(z, up)), 0.999)


if __name__ == "__main__":
    rospy.init_node("test_triangulation_accuracy")
    rostest.rosrun("transfusion_pose", "triangulation_accuracy", TriangulationAccuracy)
