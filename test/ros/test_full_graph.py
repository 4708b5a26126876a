#!/usr/bin/python3
"""rostest: the whole graph on main.bag. Keypoints2D per camera and Skeleton3D come out with the
input stamps, TF frames resolve at those stamps, markers are present; with a trained model (not
the random test export) the MPJPE against the bag's ground truth stays under ~mpjpe_bound_mm.
~crops roi (full_graph.test): crops from the bag's ROIs; live (cold_start.test): no ROIs, the
person localiser finds the person from a cold start."""
import json
import math
import os
import sys
import unittest

import rospy
import rostest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import GraphRecorder, bag_input_stamps, has_root, is_delete_all  # noqa: E402

JOINT_FRAMES = ["r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "torso", "neck",
                "nose", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow",
                "r_wrist"]


class FullGraph(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rec = GraphRecorder(rospy.get_param("~rig"))
        cls.rec.wait_for_graph()
        cls.rec.wait_for_end_of_bag()
        with open(rospy.get_param("~model_info")) as f:
            cls.model_info = json.load(f)
        cls.body_id = rospy.get_param("~body_id", "b0001")

    def test_keypoints_per_camera_with_input_stamps(self):
        # The bag's stamps: on a loaded machine the recorder connected after the first frames.
        inputs = bag_input_stamps(rospy.get_param("~bag"), self.rec.cameras)
        for name, msgs in self.rec.keypoints.items():
            self.assertGreaterEqual(len(msgs), 3, f"{name}: too few Keypoints2D")
            for _, msg in msgs:
                self.assertIn(msg.header.stamp.to_nsec(), inputs[name],
                              f"{name}: keypoints stamp not an input stamp")
                self.assertEqual(msg.camera_name, name)
                self.assertEqual(len(msg.x), 17)
                self.assertEqual(msg.joint_names[0], "root")
                self.assertTrue(msg.header.frame_id.endswith("_optical_frame"))
                self.assertGreater(msg.crop.width, 0)
                self.assertLessEqual(msg.crop.x_offset + msg.crop.width, msg.image_width)

    def test_skeletons_with_input_stamps(self):
        stamps = self.rec.all_input_stamps()
        self.assertGreaterEqual(len(self.rec.skeletons), 5)
        previous = 0
        for _, msg in self.rec.skeletons:
            s = msg.header.stamp.to_nsec()
            self.assertIn(s, stamps)
            self.assertGreater(s, previous, "skeleton stamps must increase")
            previous = s
            self.assertEqual(msg.header.frame_id, self.rec.world_frame)
            self.assertEqual(len(msg.positions), 17)
            self.assertEqual(msg.body_id, self.body_id)
        self.assertTrue(any(has_root(m) for _, m in self.rec.skeletons))

    def test_tf_frames_resolve_at_skeleton_stamps(self):
        buf = self.rec.tf_buffer
        checked = 0
        for _, msg in self.rec.skeletons:
            if not has_root(msg):
                continue
            stamp = msg.header.stamp
            body = f"body_{self.body_id}"
            t = buf.lookup_transform(self.rec.world_frame, body, stamp, rospy.Duration(0.5))
            root = msg.root
            mid = [(msg.positions[1].x + msg.positions[4].x) / 2,
                   (msg.positions[1].y + msg.positions[4].y) / 2,
                   (msg.positions[1].z + msg.positions[4].z) / 2]
            origin = [t.transform.translation.x, t.transform.translation.y,
                      t.transform.translation.z]
            # body frame at the hip midpoint (REP-155), the root when a hip is missing
            expected = mid if msg.num_views[1] > 0 and msg.num_views[4] > 0 else \
                [root.x, root.y, root.z]
            self.assertLess(math.dist(origin, expected), 1e-4)
            for j, frame in enumerate(JOINT_FRAMES, start=1):
                if msg.num_views[j] == 0:
                    continue
                tj = buf.lookup_transform(self.rec.world_frame, f"{frame}_{self.body_id}", stamp,
                                          rospy.Duration(0.5))
                p = msg.positions[j]
                self.assertLess(math.dist([tj.transform.translation.x, tj.transform.translation.y,
                                           tj.transform.translation.z], [p.x, p.y, p.z]), 1e-4)
            checked += 1
        self.assertGreater(checked, 0, "no skeleton with a root to check TF on")
        for cam in self.rec.cameras:
            buf.lookup_transform(self.rec.world_frame, cam["frame_id"], rospy.Time(0))

    def test_markers(self):
        self.assertTrue(self.rec.markers, "no MarkerArray")
        first = self.rec.markers[0][1]
        self.assertTrue(is_delete_all(first.markers[0]),
                        "the first MarkerArray must start with DELETEALL")
        skeleton_stamps = {m.header.stamp.to_nsec() for _, m in self.rec.skeletons}
        joints = 0
        for _, array in self.rec.markers:
            for marker in array.markers:
                self.assertIn(marker.header.stamp.to_nsec(), skeleton_stamps)
                self.assertEqual(marker.header.frame_id, self.rec.world_frame)
                if marker.ns == "joints":
                    joints += 1
                    self.assertAlmostEqual(marker.lifetime.to_sec(), 0.25, places=3)
        self.assertGreater(joints, 0)

    def test_latency_and_report(self):
        latencies = [lat for _, lat in self.rec.skeleton_latencies()]
        self.assertTrue(latencies)
        tri = self.rec.triangulation_diagnostics()
        pairs = self.rec.pair_diagnostics()
        promised = self.rec.promised_latency()
        tail = latencies[len(latencies) // 2:]
        report = {
            "skeletons": len(self.rec.skeletons),
            "input_instants": len(self.rec.all_input_stamps()),
            "latency_wall_s_mean": sum(latencies) / len(latencies),
            "latency_wall_s_max": max(latencies),
            "latency_wall_s_second_half_mean": sum(tail) / len(tail),
            "latency_promised_s": promised,
            "triangulation": tri,
            "pairs": pairs,
            "mpjpe_mm": self.mpjpe_mm()[0],
            "model": self.model_info,
        }
        path = rospy.get_param("~report", "")
        if path:
            with open(path, "w") as f:
                json.dump(report, f, indent=1, default=str)
        rospy.loginfo("full graph: %s", json.dumps(report, default=str))
        # No backlog once started (as in test_overload.py): within the graph's own promise.
        self.assertLess(sum(tail) / len(tail), promised, f"{tail}, promised {promised:.3f} s")
        self.assertLess(max(tail), 1.5 * promised, f"{tail}, promised {promised:.3f} s")

    def mpjpe_mm(self):
        """(MPJPE in mm over the skeletons that have a ground-truth stamp, their count); joints
        without views are left out, as in evaluate.py."""
        errors = []
        for _, msg in self.rec.skeletons:
            gt = self.rec.ground_truth.get(msg.header.stamp.to_nsec())
            if gt is None:
                continue
            per_joint = [math.dist([p.x, p.y, p.z], [g.x, g.y, g.z]) * 1000.0
                         for p, g, n in zip(msg.positions, gt.positions, msg.num_views) if n > 0]
            if per_joint:
                errors.append(sum(per_joint) / len(per_joint))
        return (sum(errors) / len(errors) if errors else None), len(errors)

    def test_crops_come_from_the_expected_rule(self):
        """~crops roi: every crop from the bag's person ROIs; live (no ROIs, cold start): the
        localiser found the person on every pair and the track took over."""
        pairs = self.rec.pair_diagnostics()
        sources = {k: v for status in pairs.values() for k, v in status.items()
                   if k.startswith("crop source")}
        self.assertEqual(len(sources), 4, pairs)
        if rospy.get_param("~crops", "roi") == "roi":
            self.assertEqual(set(sources.values()), {"roi"}, sources)
            return
        self.assertLessEqual(set(sources.values()), {"feedback", "localiser"}, sources)
        # One crop policy serves every pair: the first pair's localiser run seeds the track, the
        # others confirm it.
        self.assertGreaterEqual(sum(int(s["localiser locks"]) for s in pairs.values()), 1, pairs)
        for name, status in pairs.items():
            self.assertGreaterEqual(int(status["localiser runs"]), 1, f"{name}: {status}")

    def test_mpjpe_against_ground_truth(self):
        bound = str(rospy.get_param("~mpjpe_bound_mm", "")).strip()
        if self.model_info.get("random", True) or not bound:
            self.skipTest("random test model or no ~mpjpe_bound_mm: accuracy not asserted")
        mpjpe, count = self.mpjpe_mm()
        self.assertTrue(count, "no skeleton matched a ground-truth stamp")
        rospy.loginfo("MPJPE over %d skeletons: %.1f mm (bound %s)", count, mpjpe, bound)
        self.assertLess(mpjpe, float(bound))


if __name__ == "__main__":
    rospy.init_node("test_full_graph")
    rostest.rosrun("transfusion_pose", "full_graph", FullGraph)
