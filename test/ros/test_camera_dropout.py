#!/usr/bin/python3
"""rostest: cam2's topics stop for frames 10..24 of dropout.bag. Skeletons keep coming from the
other pair during the gap without stalling; once cam2 is silent for the pair nodelet's
camera_timeout, its partner cam4 runs with a stand-in partner and keeps its view (3-view
skeletons); cam2's keypoints and skeletons at its stamps come back after it."""
import os
import sys
import unittest

import rospy
import rostest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import GraphRecorder  # noqa: E402

START_NS = 1000 * 10**9
RATE = 5.0
DROP = ("cam2", 10, 24)


def frame_of(stamp_ns):
    return int(round((stamp_ns - START_NS) * RATE / 1e9))


class CameraDropout(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rec = GraphRecorder(rospy.get_param("~rig"))
        cls.rec.wait_for_graph()
        cls.rec.wait_for_end_of_bag()
        cls.camera, cls.first, cls.last = DROP

    def frames(self, msgs):
        return sorted(frame_of(m.header.stamp.to_nsec()) for _, m in msgs)

    def test_dropped_camera_is_absent_then_back(self):
        inputs = sorted(frame_of(s) for s in self.rec.input_stamps()[self.camera])
        self.assertFalse([f for f in inputs if self.first <= f <= self.last], "bag drops nothing")
        kp = self.frames(self.rec.keypoints[self.camera])
        self.assertFalse([f for f in kp if self.first <= f <= self.last])
        self.assertTrue([f for f in kp if f < self.first], f"no {self.camera} keypoints before")
        self.assertTrue([f for f in kp if f > self.last], f"no {self.camera} keypoints after")

    def test_skeletons_continue_during_the_gap(self):
        frames = self.frames(self.rec.skeletons)
        during = [f for f in frames if self.first <= f <= self.last]
        self.assertGreaterEqual(len(during), 3, f"skeleton frames {frames}")
        # the other pair's cameras carried them
        for name in ("cam1", "cam3"):
            kp = self.frames(self.rec.keypoints[name])
            self.assertTrue(set(during) <= set(kp), f"{name}: {kp}")

    def test_the_silent_cameras_partner_keeps_its_view(self):
        # camera_timeout 1 s = 5 frames, then the stand-in subscribes and synchronises (measured
        # with the 128-px model: its first sets at frames 17-18); the bag gives it frames up to 24,
        # since a slower model (the 192-px one takes every other instant on 2 cores) gets fewer.
        late = set(range(self.first + 6, self.last + 1))
        kp4 = set(self.frames(self.rec.keypoints["cam4"]))
        self.assertGreaterEqual(len(late & kp4), 1, f"cam4 keypoints at frames {sorted(kp4)}")
        with self.rec.lock:
            skeletons = [m for _, m in self.rec.skeletons]
        views = {frame_of(m.header.stamp.to_nsec()): max(m.num_views) for m in skeletons
                 if len(m.num_views)}
        late_views = [views[f] for f in sorted(late) if f in views]
        rospy.loginfo("dropout: views per skeleton by frame %s", sorted(views.items()))
        self.assertTrue(late_views)
        self.assertGreaterEqual(max(late_views), 3, f"{sorted(views.items())}")
        stand_in = [v for k, v in self.rec.pair_diagnostics().items() if "stand-in" in k]
        self.assertEqual(len(stand_in), 1, f"{list(self.rec.pair_diagnostics())}")
        self.assertGreater(int(stand_in[0]["processed"]), 0, f"{stand_in[0]}")

    def test_skeletons_at_the_returned_camera_stamps(self):
        skeletons = set(self.frames(self.rec.skeletons))
        back = [f for f in self.frames(self.rec.keypoints[self.camera]) if f > self.last]
        self.assertTrue(set(back) & skeletons, f"no skeleton at {self.camera}'s frames {back}")

    def test_gap_does_not_stall_the_output(self):
        latencies = {frame_of(s): lat for s, lat in self.rec.skeleton_latencies()}
        during = [lat for f, lat in latencies.items() if self.first <= f <= self.last]
        self.assertTrue(during)
        # At most camera_timeout of waiting for the silent camera, once, never per frame; no
        # wall-clock constant: the rest is the graph's own promise (graph_recorder).
        promised = self.rec.promised_latency()
        timeout = rospy.get_param("~camera_timeout")
        self.assertLess(max(during), timeout + 1.5 * promised, f"{during}, promised {promised}")
        late = [lat for f, lat in latencies.items() if self.first + 7 <= f <= self.last]
        self.assertTrue(late)
        self.assertLess(max(late), 1.5 * promised, f"{late}, promised {promised}")
        tri = self.rec.triangulation_diagnostics()
        self.assertGreater(int(tri.get("skeletons published (partial)", 0)), 0, f"{tri}")
        self.assertGreater(int(tri.get("skeletons published (all views)", 0)), 0, f"{tri}")
        rospy.loginfo("dropout: latencies during the gap %s (promised %.3f s); triangulation %s",
                      [round(x, 3) for x in during], promised, tri)


if __name__ == "__main__":
    rospy.init_node("test_camera_dropout")
    rostest.rosrun("transfusion_pose", "camera_dropout", CameraDropout)
