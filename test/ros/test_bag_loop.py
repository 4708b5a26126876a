#!/usr/bin/python3
"""rostest: main.bag played with loop (stamps and the sim clock jump back every 6 s). The graph
resets instead of wedging: skeletons keep coming after every jump, and the triangulation
diagnostics count the resets."""
import os
import sys
import time
import unittest

import rospy
import rostest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import GraphRecorder, is_delete_all  # noqa: E402

LOOPS = 3


class BagLoop(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rec = GraphRecorder(rospy.get_param("~rig"))
        cls.rec.wait_for_graph()
        deadline = time.time() + rospy.get_param("~duration", 45.0)
        cls.skeletons = []
        while time.time() < deadline and not rospy.is_shutdown():
            cls.skeletons = list(cls.rec.skeletons)  # snapshot: the bag keeps looping
            jumps = cls.jumps()
            if len(jumps) >= LOOPS and len(cls.skeletons) - jumps[-1] >= 5:
                break
            time.sleep(0.2)
        time.sleep(1.5)  # one more diagnostics period

    @classmethod
    def jumps(cls):
        stamps = [m.header.stamp.to_sec() for _, m in cls.skeletons]
        return [i for i in range(1, len(stamps)) if stamps[i] < stamps[i - 1] - 1.0]

    def test_skeletons_after_every_loop(self):
        jumps = self.jumps()
        self.assertGreaterEqual(len(jumps), LOOPS, f"only {len(jumps)} loops seen")
        bounds = jumps + [len(self.skeletons)]
        rospy.loginfo("bag_loop: skeletons per loop %s; triangulation %s; pairs %s",
                      [b - a for a, b in zip(bounds, bounds[1:])],
                      self.rec.triangulation_diagnostics(), self.rec.pair_diagnostics())
        for a, b in zip(bounds, bounds[1:]):
            self.assertGreaterEqual(b - a, 3, f"loop starting at skeleton {a} wedged")

    def test_stamps_increase_within_a_loop_and_markers_reset(self):
        stamps = [m.header.stamp.to_sec() for _, m in self.skeletons]
        jumps = set(self.jumps())
        for i in range(1, len(stamps)):
            if i not in jumps:
                self.assertGreater(stamps[i], stamps[i - 1])
        clears = sum(1 for _, a in self.rec.markers if a.markers and is_delete_all(a.markers[0]))
        self.assertGreaterEqual(clears, 2, "DELETEALL after a reset")

    def test_resets_counted(self):
        tri = self.rec.triangulation_diagnostics()
        self.assertGreaterEqual(int(tri.get("resets (time went back)", 0)), LOOPS - 1, f"{tri}")
        # The rig's pairs; at a loop's restart on a loaded machine a camera may look silent for
        # camera_timeout and get a stand-in pair that has not processed anything yet.
        pairs = {k: p for k, p in self.rec.pair_diagnostics().items() if "stand-in" not in k}
        self.assertTrue(pairs)
        for name, pair in pairs.items():
            self.assertGreater(int(pair["processed"]), 0, name)
        # static TF survives the TF buffer clears at every jump
        missing = {k: v for k, v in tri.items() if k.startswith("missing TF") and int(v)}
        self.assertFalse(missing, f"{tri}")


if __name__ == "__main__":
    rospy.init_node("test_bag_loop")
    rostest.rosrun("transfusion_pose", "bag_loop", BagLoop)
