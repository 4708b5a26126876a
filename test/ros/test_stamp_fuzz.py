#!/usr/bin/python3
"""rostest: Keypoints2D with hostile stamps (0, 3 ms, the 32-bit end, backwards, duplicates,
random) and malformed arrays on two cameras, then good keypoints of the bag's ground truth on
all four. The manager must survive (one such stamp used to abort it: "Time is out of dual 32-bit
range"), reject the bad messages with a count, and triangulate the good instants with all views.
Then cam4's clock runs 100 s ahead: its keypoints are ignored and counted with one WARN, and the
other three cameras' instants go on without waiting for it."""
import math
import os
import random
import sys
import time
import unittest

import rospy
import rostest
from rosgraph_msgs.msg import Log

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import (keypoints_message, triangulation_test_inputs)  # noqa: E402


GOOD_FRAMES = 10
FUZZED = ("cam1", "cam2")
OFF_CLOCK = "cam4"


def hostile_stamps(now):
    rng = random.Random(7)
    stamps = [rospy.Time(0), rospy.Time(0, 3_000_000), rospy.Time(4294967295, 999_999_999),
              rospy.Time(4294967295, 0), rospy.Time(1, 0), now - rospy.Duration(30),
              now + rospy.Duration(100), now, now]  # the last two: duplicates
    stamps += [rospy.Time(rng.randrange(0, 2 ** 32), rng.randrange(0, 10 ** 9)) for _ in range(12)]
    return stamps


class StampFuzz(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rig, cls.rec, truth, pubs = triangulation_test_inputs(queue_size=50)
        cls.logs = []
        rospy.Subscriber("/rosout", Log, cls.logs.append, queue_size=500)
        cams = {c.name: c for c in cls.rig.cameras}
        for stamp in hostile_stamps(rospy.Time.now()):
            for name in FUZZED:
                pubs[name].publish(keypoints_message(cams[name], truth[0], stamp))
            time.sleep(0.02)
        broken = keypoints_message(cams["cam1"], truth[0], rospy.Time.now())
        broken.x = broken.x[:5]  # malformed: arrays of different lengths
        pubs["cam1"].publish(broken)
        poisoned = keypoints_message(cams["cam2"], truth[0], rospy.Time.now())
        poisoned.x = [float("nan")] + list(poisoned.x[1:])  # a valid joint that is not finite
        pubs["cam2"].publish(poisoned)
        time.sleep(1.5)  # fuzzed groups flushed, a reset after the huge stamps
        cls.good = {}
        rate = rospy.Rate(5)
        for i in range(GOOD_FRAMES):
            stamp = rospy.Time.now()
            cls.good[stamp.to_nsec()] = truth[i % len(truth)]
            for c in cls.rig.cameras:
                pubs[c.name].publish(keypoints_message(c, truth[i % len(truth)], stamp))
            rate.sleep()
        time.sleep(2.5)
        cls.skewed = {}
        rate = rospy.Rate(5)  # a new one: the old one's next tick is long past (two at once)
        for i in range(GOOD_FRAMES):
            stamp = rospy.Time.now()
            cls.skewed[stamp.to_nsec()] = truth[i % len(truth)]
            for c in cls.rig.cameras:
                ahead = rospy.Duration(100) if c.name == OFF_CLOCK else rospy.Duration(0)
                pubs[c.name].publish(keypoints_message(c, truth[i % len(truth)], stamp + ahead))
            rate.sleep()
        time.sleep(2.5)

    def test_good_instants_triangulate_with_all_views(self):
        good = [m for _, m in self.rec.skeletons if m.header.stamp.to_nsec() in self.good]
        for msg in good:
            X = self.good[msg.header.stamp.to_nsec()]
            err = [1000 * math.dist([p.x, p.y, p.z], x) for p, x in zip(msg.positions, X)]
            self.assertLess(max(err), 1.0)
        # The first good instant may go out without the fuzzed cameras: after 1.5 s of silence
        # they count as timed out until they are heard again.
        full = [m for m in good if list(m.num_views) == [4] * 17]
        self.assertGreaterEqual(len(full), GOOD_FRAMES - 2, "the nodelet stopped serving")

    def test_a_camera_off_clock_is_ignored_and_not_waited_for(self):
        skewed = [m for _, m in self.rec.skeletons if m.header.stamp.to_nsec() in self.skewed]
        three = [m for m in skewed if list(m.num_views) == [3] * 17]
        self.assertGreaterEqual(len(three), GOOD_FRAMES - 1, [list(m.num_views) for m in skewed])
        stamps = sorted(self.skewed)
        for msg in three:
            X = self.skewed[msg.header.stamp.to_nsec()]
            err = [1000 * math.dist([p.x, p.y, p.z], x) for p, x in zip(msg.positions, X)]
            self.assertLess(max(err), 1.0, f"instant {stamps.index(msg.header.stamp.to_nsec())}: "
                                           f"{[round(e) for e in err]}")
        diag = self.rec.triangulation_diagnostics()
        self.assertGreaterEqual(int(diag[f"keypoints off clock {OFF_CLOCK}"]), GOOD_FRAMES - 1, diag)
        warns = [m.msg for m in self.logs if m.level == Log.WARN and "ahead of the other cameras" in m.msg]
        self.assertEqual(len(warns), 1, warns)
        self.assertIn(OFF_CLOCK, warns[0])

    def test_bad_messages_are_counted(self):
        diag = self.rec.triangulation_diagnostics()
        self.assertTrue(diag, "no triangulation diagnostics: the manager is gone?")
        self.assertGreaterEqual(int(diag["keypoints rejected cam1"]), 2, f"{diag}")  # zero, malformed
        self.assertGreaterEqual(int(diag["keypoints rejected cam2"]), 2, f"{diag}")  # zero, NaN
        self.assertEqual(int(diag["callback errors"]), 0, f"{diag}")  # nothing even threw

    def test_manager_is_alive(self):
        import rosnode  # answers only while the process lives (the master keeps dead nodes)
        self.assertTrue(rosnode.rosnode_ping("/transfusion_pose_manager", max_count=1))


if __name__ == "__main__":
    rospy.init_node("test_stamp_fuzz")
    rostest.rosrun("transfusion_pose", "stamp_fuzz", StampFuzz)
