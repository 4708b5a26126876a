#!/usr/bin/python3
"""rostest: dynamic_reconfigure of the nodelets (cfg/Triangulation.cfg, cfg/PairFusion.cfg).

The triangulation nodelet gets the bag's ground-truth joints as Keypoints2D from four cameras,
cam1/cam2 with confidence 0.9 and cam3/cam4 with 0.3. With the default ~min_confidence every
joint is triangulated from 4 views; raised to 0.5 (at run time) only the two confident cameras
vote, lowered again all four do. A value outside the .cfg range is clamped; an unknown
~view_rule is refused by name (an ERROR on /rosout) and put back, while the rest of the same
request is taken. With the knees' left/right labels exchanged in cam3 and cam4 (outlier-view rejection off), the default
~left_right_check puts them back (the knees where they are); switched off at run time, the knees
are triangulated from inconsistent views. The pair nodelet's server clamps and takes its crop
and decoding settings.
"""
import json
import os
import sys
import time
import unittest

import dynamic_reconfigure.client
import rospy
import numpy as np
import rostest
from rosgraph_msgs.msg import Log

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import keypoints_message, triangulation_test_inputs  # noqa: E402

CONFIDENCE = {"cam1": 0.9, "cam2": 0.9, "cam3": 0.3, "cam4": 0.3}
FRAMES = 4  # instants per phase
KNEES = (2, 5)  # rkne, lkne in skeleton.JOINTS
EXCHANGED = ("cam3", "cam4")  # cameras whose knee labels the "exchanged" phases swap


class Reconfigure(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.errors = []
        cls.rosout = rospy.Subscriber("/rosout", Log, cls._on_log, queue_size=100)
        cls.rig, cls.rec, cls.truth, cls.pubs = triangulation_test_inputs()
        cls.client = dynamic_reconfigure.client.Client("/triangulation", timeout=30)
        cls.frame = 0
        cls.views = {}      # phase -> [num_views per skeleton]
        cls.knee_errors = {}  # phase -> [worst knee error (m) per skeleton]
        cls.responses = {}  # phase -> the server's config after the request
        cls.phase("default", None)
        cls.phase("raised", {"min_confidence": 0.5})
        cls.phase("lowered", {"min_confidence": 0.05})
        cls.responses["clamped"] = cls.client.update_configuration({"min_confidence": 5.0})
        cls.clamped_param = rospy.get_param("/triangulation/min_confidence")
        cls.phase("bogus", {"view_rule": "bogus", "min_confidence": 0.5})
        cls.bogus_param = rospy.get_param("/triangulation/view_rule")
        time.sleep(1.0)  # the ERROR line's way through /rosout
        cls.responses["official"] = cls.client.update_configuration({"view_rule": "official"})
        # Without the outlier-view rejection, which could also drop the exchanged views.
        cls.client.update_configuration({"view_rule": "weighted", "min_confidence": 0.05,
                                         "max_reprojection_fraction": 0.0})
        cls.exchanges = {"before": cls._exchanges()}
        cls.phase("exchanged", None, exchange_knees=True)
        cls.exchanges["exchanged"] = cls._exchanges()
        cls.phase("unchecked", {"left_right_check": False}, exchange_knees=True)
        cls.exchanges["unchecked"] = cls._exchanges()

    @classmethod
    def _exchanges(cls):
        """The triangulation's 'left/right labels exchanged' counter, once the diagnostics (1 Hz)
        have caught up with the last phase."""
        time.sleep(2.5)
        return int(cls.rec.triangulation_diagnostics().get("left/right labels exchanged", -1))

    @classmethod
    def _on_log(cls, msg):
        if msg.level >= Log.ERROR:
            cls.errors.append(msg.msg)

    @classmethod
    def phase(cls, name, request, exchange_knees=False):
        if request is not None:
            cls.responses[name] = cls.client.update_configuration(request)
        stamps, truths = [], {}
        rate = rospy.Rate(5)
        for _ in range(FRAMES):
            X = cls.truth[cls.frame % len(cls.truth)]
            cls.frame += 1
            stamp = rospy.Time.now()
            stamps.append(stamp.to_nsec())
            truths[stamp.to_nsec()] = X
            for c in cls.rig.cameras:
                seen = X
                if exchange_knees and c.name in EXCHANGED:
                    seen = X.copy()
                    seen[list(KNEES)] = X[list(KNEES[::-1])]
                cls.pubs[c.name].publish(keypoints_message(c, seen, stamp, CONFIDENCE[c.name]))
            rate.sleep()
        deadline = time.time() + 10.0
        while time.time() < deadline and not cls._skeletons(stamps[-1:]):
            time.sleep(0.1)
        cls.views[name] = [list(m.num_views) for m in cls._skeletons(stamps)]
        cls.knee_errors[name] = [
            max(np.linalg.norm(np.array([m.positions[j].x, m.positions[j].y, m.positions[j].z]) -
                               truths[m.header.stamp.to_nsec()][j]) for j in KNEES)
            for m in cls._skeletons(stamps)]

    @classmethod
    def _skeletons(cls, stamps):
        with cls.rec.lock:
            return [m for _, m in cls.rec.skeletons if m.header.stamp.to_nsec() in stamps]

    def assertViews(self, phase, views):
        self.assertGreaterEqual(len(self.views[phase]), FRAMES - 1, phase)
        for num_views in self.views[phase]:
            self.assertEqual(num_views, [views] * 17, phase)

    def test_default_min_confidence_uses_all_four_views(self):
        self.assertViews("default", 4)

    def test_raising_min_confidence_drops_the_unconfident_views(self):
        self.assertAlmostEqual(self.responses["raised"]["min_confidence"], 0.5)
        self.assertViews("raised", 2)

    def test_lowering_it_brings_them_back(self):
        self.assertAlmostEqual(self.responses["lowered"]["min_confidence"], 0.05)
        self.assertViews("lowered", 4)

    def test_out_of_range_value_is_clamped(self):
        self.assertAlmostEqual(self.responses["clamped"]["min_confidence"], 1.0)
        self.assertAlmostEqual(self.clamped_param, 1.0)

    def test_unknown_view_rule_is_refused_by_name_and_the_rest_taken(self):
        response = self.responses["bogus"]
        self.assertEqual(response["view_rule"], "weighted")
        self.assertAlmostEqual(response["min_confidence"], 0.5)
        self.assertEqual(self.bogus_param, "weighted")
        self.assertTrue(any("~view_rule" in e and "bogus" in e for e in self.errors),
                        self.errors)
        self.assertViews("bogus", 2)
        self.assertEqual(self.responses["official"]["view_rule"], "official")

    def test_left_right_check_puts_exchanged_knees_back_and_can_be_switched_off(self):
        checked, unchecked = self.knee_errors["exchanged"], self.knee_errors["unchecked"]
        self.assertGreaterEqual(len(checked), FRAMES - 1)
        self.assertGreaterEqual(len(unchecked), FRAMES - 1)
        self.assertLess(max(checked), 0.001, checked)
        # exact keypoints: exact knees when checked; pulled 1-6 cm toward each other when not
        self.assertGreater(min(unchecked), 0.005, unchecked)
        self.assertFalse(self.responses["unchecked"]["left_right_check"])
        # counted in the diagnostics: cam3 and cam4 per instant while checked, none when not
        e = self.exchanges
        self.assertGreaterEqual(e["before"], 0, e)
        self.assertGreaterEqual(e["exchanged"] - e["before"], 2 * (FRAMES - 1), e)
        self.assertLessEqual(e["exchanged"] - e["before"], 2 * FRAMES, e)
        self.assertEqual(e["unchecked"], e["exchanged"], e)

    def test_pair_nodelet_takes_and_clamps(self):
        client = dynamic_reconfigure.client.Client("/pair_fusion", timeout=60)
        defaults = client.get_configuration(timeout=10)
        self.assertEqual((defaults["subpixel"], defaults["flip_test"], defaults["roi_scale"],
                          defaults["subpixel_blur"]), (True, False, 1.0, 1.0))
        response = client.update_configuration(
            {"subpixel": False, "flip_test": True, "track_timeout": 0.5, "roi_scale": 100.0,
             "subpixel_blur": -2.0})
        self.assertFalse(response["subpixel"])
        self.assertAlmostEqual(response["subpixel_blur"], 0.0)  # the .cfg's minimum
        # The shipped model's GPE is in the pair frame; prepare.sh's stand-in random export (no
        # shipped model) is a world-frame one, for which the flip test is refused.
        with open(os.path.join(os.environ["TRANSFUSION_POSE_TEST_DATA"], "model.json")) as f:
            random_model = json.load(f)["random"]
        self.assertEqual(response["flip_test"], not random_model)
        self.assertAlmostEqual(response["track_timeout"], 0.5)
        self.assertAlmostEqual(response["roi_scale"], 10.0)  # the .cfg's maximum
        self.assertAlmostEqual(rospy.get_param("/pair_fusion/roi_scale"), 10.0)


if __name__ == "__main__":
    rospy.init_node("test_reconfigure")
    rostest.rosrun("transfusion_pose", "reconfigure", Reconfigure)
