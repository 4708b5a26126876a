#!/usr/bin/python3
"""rostest: the triangulation nodelet's temporal filter on the bag's ground-truth joints (a
walking person, 5 Hz) as Keypoints2D. Every input stamp gets exactly one skeleton with that
stamp; the left wrist lost for one instant and a whole instant without joints are PREDICTED
(faint markers) close to the truth; a jump back in time resets the filter, whose first output
is the measurement itself. A bad ~filter_* parameter stops the nodelet with an error naming it."""
import math
import os
import subprocess
import sys
import time
import unittest

import numpy as np
import rospy
import rostest
from rosgraph_msgs.msg import Log

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import (keypoints_message, triangulation_test_inputs)  # noqa: E402

from transfusion_pose.msg import Skeleton3D  # noqa: E402

PERIOD = 0.2          # s between instants (the bag's 5 Hz)
LOST_WRIST = 12       # instant without the left wrist in every view
LOST_FRAME = 20       # instant without any joint
AFTER_JUMP = 5        # instants after the jump back
LWRI = 13


class TemporalFilter(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rig, cls.rec, truth, pubs = triangulation_test_inputs()
        start = rospy.Time.now()
        cls.truth, cls.order = {}, []  # stamp ns -> (17, 3); stamps in sending order
        plan = [(start + rospy.Duration(i * PERIOD), truth[i]) for i in range(len(truth))]
        back = start - rospy.Duration(30.0)  # more than ~backwards_tolerance back: a bag loop
        plan += [(back + rospy.Duration(i * PERIOD), truth[i]) for i in range(AFTER_JUMP)]
        cls.first_after_jump = plan[len(truth)][0].to_nsec()
        cls.lost_wrist = plan[LOST_WRIST][0].to_nsec()
        cls.lost_frame = plan[LOST_FRAME][0].to_nsec()
        rate = rospy.Rate(1.0 / PERIOD)
        for i, (stamp, X) in enumerate(plan):
            cls.truth[stamp.to_nsec()] = X
            cls.order.append(stamp.to_nsec())
            for c in cls.rig.cameras:
                k = keypoints_message(c, X, stamp)
                if i == LOST_WRIST:
                    k.valid[LWRI] = False
                if i == LOST_FRAME:
                    k.valid = [False] * len(k.valid)
                pubs[c.name].publish(k)
            rate.sleep()
        time.sleep(2.5)

    def by_stamp(self):
        return {m.header.stamp.to_nsec(): m for _, m in self.rec.skeletons}

    def errors_mm(self, msg):
        X = self.truth[msg.header.stamp.to_nsec()]
        return [1000 * math.dist([p.x, p.y, p.z], x) for p, x in zip(msg.positions, X)]

    def test_keeps_the_input_stamps(self):
        stamps = [m.header.stamp.to_nsec() for _, m in self.rec.skeletons]
        self.assertEqual(len(stamps), len(set(stamps)), "a stamp published twice")
        self.assertEqual(stamps, self.order, "one skeleton per input stamp, in order")

    def test_measured_joints_follow_the_truth(self):
        msgs = [m for s, m in self.by_stamp().items()
                if s not in (self.lost_wrist, self.lost_frame)]
        statuses = np.array([list(m.status) for m in msgs])
        self.assertEqual(statuses.shape[1], 17)
        # Exact inputs: the gate lets (nearly) all of them in.
        self.assertGreaterEqual((statuses == Skeleton3D.MEASURED).mean(), 0.95)
        errors = np.array([self.errors_mm(m) for m in msgs])
        print(f"measured joints: median {np.median(errors):.1f} mm, max {errors.max():.1f} mm",
              file=sys.stderr)
        self.assertLess(float(np.median(errors)), 30.0)
        self.assertLess(float(errors.max()), 250.0)

    def test_lost_wrist_is_predicted(self):
        msg = self.by_stamp()[self.lost_wrist]
        self.assertEqual(msg.status[LWRI], Skeleton3D.PREDICTED)
        self.assertEqual(msg.num_views[LWRI], 0)
        self.assertEqual([s for j, s in enumerate(msg.status) if j != LWRI],
                         [Skeleton3D.MEASURED] * 16)
        print(f"lost wrist: {self.errors_mm(msg)[LWRI]:.1f} mm", file=sys.stderr)
        self.assertLess(self.errors_mm(msg)[LWRI], 200.0)  # 0.2 s of a swinging wrist
        markers = [m for _, a in self.rec.markers for m in a.markers
                   if m.header.stamp.to_nsec() == self.lost_wrist and m.ns == "joints"]
        alpha = {m.id: m.color.a for m in markers}
        self.assertLess(alpha[LWRI], 1.0, "a predicted joint is drawn faint")
        self.assertEqual(alpha[0], 1.0)

    def test_whole_lost_instant_is_predicted(self):
        msg = self.by_stamp()[self.lost_frame]
        self.assertEqual(list(msg.status), [Skeleton3D.PREDICTED] * 17)
        self.assertEqual(list(msg.num_views), [0] * 17)
        print(f"lost instant: mean {np.mean(self.errors_mm(msg)):.1f} mm", file=sys.stderr)
        # 0.2 s of walking (the joints move 169 mm mean); the root's gait bob sampled at 5 Hz makes
        # its last vertical velocity point the wrong way (README, "Temporal filter": 166 mm).
        self.assertLess(float(np.mean(self.errors_mm(msg))), 200.0)

    def test_jump_back_resets_the_filter(self):
        msg = self.by_stamp()[self.first_after_jump]
        self.assertEqual(list(msg.status), [Skeleton3D.MEASURED] * 17)
        self.assertLess(max(self.errors_mm(msg)), 1.0, "a fresh filter starts at the measurement")
        diag = self.rec.triangulation_diagnostics()
        self.assertGreaterEqual(int(diag["resets (time went back)"]), 1, f"{diag}")
        self.assertEqual(diag["temporal filter"], "on")
        self.assertGreaterEqual(int(diag["filter: predicted joints"]), 18, f"{diag}")

    def test_bad_parameter_is_named(self):
        fatal = []
        sub = rospy.Subscriber("/rosout", Log, lambda m: fatal.append(m.msg)
                               if m.level >= Log.FATAL else None, queue_size=100)
        time.sleep(1.0)  # subscribed before the nodelet starts
        loader = subprocess.Popen(
            ["rosrun", "nodelet", "nodelet", "load", "transfusion_pose/TriangulationNodelet",
             "transfusion_pose_manager", "--no-bond", "__name:=bad_filter",
             f"_rig:={rospy.get_param('~rig')}", "_filter_gate:=-1"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.time() + 30
            while time.time() < deadline and not any("~filter_gate" in m for m in fatal):
                time.sleep(0.2)
        finally:
            loader.terminate()
            loader.wait(10)
            sub.unregister()
        self.assertTrue(any("~filter_gate: must be" in m for m in fatal), f"{fatal}")
        # The good nodelet in the same manager is unaffected.
        self.assertTrue(self.rec.triangulation_diagnostics())


if __name__ == "__main__":
    rospy.init_node("test_temporal_filter")
    rostest.rosrun("transfusion_pose", "temporal_filter", TemporalFilter)
