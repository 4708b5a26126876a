// StandInPairs: silence by stamps, the stand-in most like the lost pair, none while the pair is
// whole, none without a live partner, restart after a time jump, bad arguments.
#include <gtest/gtest.h>

#include "transfusion_pose/rig.h"
#include "transfusion_pose/stand_in_pairs.h"

using namespace transfusion_pose;

namespace {

const std::string kSource = TRANSFUSION_POSE_SOURCE_DIR;

// H36M S9: cam1..cam4 at the room's corners, pairs (cam1, cam3) and (cam2, cam4).
struct S9 {
  Rig rig = loadRig(kSource + "/config/rigs/h36m_s9.yaml");
  int c1 = rig.index("cam1"), c2 = rig.index("cam2"), c3 = rig.index("cam3"),
      c4 = rig.index("cam4");
  std::vector<std::pair<int, int>> pairs{{c1, c3}, {c2, c4}};
};

}  // namespace

TEST(StandInPairs, NoStandInWhileEveryPairIsWhole) {
  S9 s;
  StandInPairs plan(s.rig, s.pairs, 1.0);
  for (double t = 0; t < 3; t += 0.1)
    for (int c : {s.c1, s.c2, s.c3, s.c4}) plan.heard(c, t);
  EXPECT_TRUE(plan.plan().empty());
}

TEST(StandInPairs, ADeadCamerasPartnerGetsTheMostSimilarLiveCamera) {
  S9 s;
  StandInPairs plan(s.rig, s.pairs, 1.0);
  for (double t = 0; t < 1.0; t += 0.1)
    for (int c : {s.c1, s.c2, s.c3, s.c4}) plan.heard(c, t);
  for (double t = 1.0; t < 2.5; t += 0.1)  // cam2 stops
    for (int c : {s.c1, s.c3, s.c4}) plan.heard(c, t);
  EXPECT_FALSE(plan.alive(s.c2));
  const auto standins = plan.plan();
  ASSERT_EQ(standins.size(), 1u);
  EXPECT_EQ(standins[0].orphan, s.c4);
  // The expected partner: of cam1 and cam3, the one whose optical axis makes the angle with
  // cam4's closest to cam2's (computed here from the rig independently of the class).
  const auto axis = [&](int c) { return s.rig.cameras[c].world_T_cam.linear().col(2).eval(); };
  const auto angle = [&](int a, int b) { return std::acos(axis(a).dot(axis(b))); };
  const double lost = angle(s.c4, s.c2);
  const int expected =
      std::abs(angle(s.c4, s.c1) - lost) < std::abs(angle(s.c4, s.c3) - lost) ? s.c1 : s.c3;
  EXPECT_EQ(standins[0].partner, expected);
}

TEST(StandInPairs, TheCameraComingBackEndsTheStandIn) {
  S9 s;
  StandInPairs plan(s.rig, s.pairs, 1.0);
  for (int c : {s.c1, s.c2, s.c3, s.c4}) plan.heard(c, 0.0);
  for (int c : {s.c1, s.c3, s.c4}) plan.heard(c, 2.0);
  EXPECT_EQ(plan.plan().size(), 1u);
  plan.heard(s.c2, 2.0);
  EXPECT_TRUE(plan.plan().empty());
}

TEST(StandInPairs, NoStandInWithoutALivePartner) {
  S9 s;
  StandInPairs plan(s.rig, s.pairs, 1.0);
  for (int c : {s.c1, s.c2, s.c3, s.c4}) plan.heard(c, 0.0);
  plan.heard(s.c4, 2.0);  // only cam4 is left
  EXPECT_TRUE(plan.plan().empty());
  EXPECT_TRUE(plan.alive(s.c4));
  EXPECT_FALSE(plan.alive(s.c1));
}

TEST(StandInPairs, ATimeJumpBackRestarts) {
  S9 s;
  StandInPairs plan(s.rig, s.pairs, 1.0);
  for (int c : {s.c1, s.c2, s.c3, s.c4}) plan.heard(c, 1000.0);
  plan.heard(s.c1, 10.0);  // a bag loop: only what is heard from now on counts
  EXPECT_TRUE(plan.alive(s.c1));
  EXPECT_FALSE(plan.alive(s.c3));
  for (int c : {s.c2, s.c3, s.c4}) plan.heard(c, 10.0);
  EXPECT_TRUE(plan.plan().empty());
}

TEST(StandInPairs, RejectsBadArguments) {
  S9 s;
  EXPECT_THROW(StandInPairs(s.rig, s.pairs, 0.0), std::invalid_argument);
  EXPECT_THROW(StandInPairs(s.rig, {{0, 9}}, 1.0), std::invalid_argument);
  EXPECT_THROW(StandInPairs(s.rig, {{1, 1}}, 1.0), std::invalid_argument);
}

TEST(StandInPairs, OldImagesInFlightAfterALoopDoNotMakeTheNewOnesSilent) {
  S9 s;
  StandInPairs plan(s.rig, s.pairs, 1.0);
  for (int c : {s.c1, s.c2, s.c3, s.c4}) plan.heard(c, 1005.8);
  plan.heard(s.c1, 1000.0);  // the loop
  plan.heard(s.c2, 1005.9);  // cam2's last old image, still in flight
  for (int c : {s.c2, s.c3, s.c4}) plan.heard(c, 1000.0);
  for (int c : {s.c1, s.c2, s.c3, s.c4}) EXPECT_TRUE(plan.alive(c));
  EXPECT_TRUE(plan.plan().empty());
}
