#!/usr/bin/python3
"""rostest: fast.bag at 30 Hz (or faster, overload_fast.test), faster than the network runs; the
overload (input instants per skeleton) is measured and logged. The pair nodelet drops stale sets
(counted in its diagnostics) instead of queueing them, so the latency stays bounded, and its
pairs process the same instants, so the
skeletons keep the views of all four cameras (once the triangulation's wait for views has seen
the pairs' turns)."""
import os
import sys
import unittest

import rospy
import rostest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import GraphRecorder  # noqa: E402


class Overload(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rec = GraphRecorder(rospy.get_param("~rig"))
        cls.rec.wait_for_graph()
        cls.rec.wait_for_end_of_bag()

    def test_drops_are_counted(self):
        # The rig's pairs; on a loaded machine a starved camera may also get a stand-in pair.
        pairs = {k: p for k, p in self.rec.pair_diagnostics().items() if "stand-in" not in k}
        self.assertEqual(len(pairs), 2, f"{list(pairs)}")
        dropped = sum(int(p["dropped"]) for p in pairs.values())
        self.assertGreater(dropped, 0, f"{pairs}")
        for name, p in pairs.items():
            synced, processed = int(p["synchronised"]), int(p["processed"])
            self.assertGreater(processed, 0, name)
            # latest-only: every synchronised set was either processed or dropped
            self.assertLessEqual(synced - processed - int(p["dropped"]) - int(p["failed"]), 1, name)
        rospy.loginfo("overload: %s", {k: {x: p[x] for x in ("synchronised", "processed",
                                                             "dropped", "inference ms (mean)")}
                                       for k, p in pairs.items()})

    def test_latency_stays_bounded(self):
        latencies = [lat for _, lat in self.rec.skeleton_latencies()]
        # At 2.5x the 4-s bag lasts 1.6 s: 7-8 skeletons beside a training run (both pairs each
        # instant); with 2 s of bag 4-6, too few to judge.
        self.assertGreaterEqual(len(latencies), 3)
        # No backlog: once started, the skeletons come within the latest-only promise
        # (graph_recorder; one more set queued per pair adds an instant's turns and exceeds it);
        # each one within 1.5 x (the processing time's spread about its mean).
        promised = self.rec.promised_latency()
        tail = latencies[len(latencies) // 2:]
        rospy.loginfo("overload: %d skeletons of %d instants, latency mean %.3f max %.3f s, of "
                      "the second half mean %.3f s; promised %.3f s", len(latencies),
                      len(self.rec.all_input_stamps()), sum(latencies) / len(latencies),
                      max(latencies), sum(tail) / len(tail), promised)
        self.assertLess(sum(tail) / len(tail), promised, f"{tail}")
        self.assertLess(max(tail), 1.5 * promised, f"{tail}")

    def test_pairs_process_the_same_instants(self):
        # The scheduler's promise, whatever the triangulation's wait makes of it: an instant one
        # pair processed, every pair processed (its keypoints are out for every camera).
        with self.rec.lock:
            stamps = [{m.header.stamp.to_nsec() for _, m in msgs}
                      for msgs in self.rec.keypoints.values()]
        anyone, every = set.union(*stamps), set.intersection(*stamps)
        self.assertGreaterEqual(len(anyone), 3)
        rospy.loginfo("overload: %d of %d processed instants with every camera's keypoints",
                      len(every), len(anyone))
        self.assertGreaterEqual(len(every) / len(anyone), 0.8, f"{len(every)} of {len(anyone)}")

    def test_skeletons_keep_all_views(self):
        with self.rec.lock:
            skeletons = [msg for _, msg in self.rec.skeletons]
        # views of an instant: the cameras that contributed to its best-seen joint
        views = [max(msg.num_views) for msg in skeletons if len(msg.num_views)]
        self.assertGreaterEqual(len(views), 3)
        mean = sum(views) / len(views)
        overload = len(self.rec.all_input_stamps()) / len(skeletons)
        rospy.loginfo("overload %.1fx (input instants per skeleton): views per skeleton mean %.2f "
                      "over %d skeletons (%s), in order %s", overload, mean, len(views),
                      {v: views.count(v) for v in sorted(set(views))}, views)
        tri = self.rec.triangulation_diagnostics()
        keys = ("skeletons published (all views)", "skeletons published (partial)",
                "late keypoints", "wait for views ms", "views per skeleton (mean)")
        rospy.loginfo("overload: triangulation %s, localiser found nobody %s",
                      {k: tri.get(k) for k in keys},
                      {k: p.get("localiser found nobody")
                       for k, p in self.rec.pair_diagnostics().items()})
        self.assertGreater(overload, 1.5, "not overloaded: the test tests nothing")
        if not rospy.get_param("~check_views", True):
            return  # overload_fast: logged only (see overload_fast.test)
        # Until an instant came with every view, the wait for views has not seen the spread of
        # the pairs' turns (and on a loaded machine a pair's first sets may come late); from then
        # on the pairs keep them.
        every = len(self.rec.cameras)
        self.assertIn(every, views[:(len(views) + 1) // 2],
                      f"no skeleton with all views early: {views}")
        learned = views[views.index(every):]
        self.assertGreaterEqual(sum(learned) / len(learned), 3.5, f"{views}")


if __name__ == "__main__":
    rospy.init_node("test_overload")
    rostest.rosrun("transfusion_pose", "overload", Overload)
