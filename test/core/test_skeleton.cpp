// The H36M skeleton of the official code (official lib/dataset/joints_dataset.py union joints,
// multiview_h36m.py actual joints): names and order, union channel map, the body.py limbs, and
// REP-155 frame names.
#include <gtest/gtest.h>

#include <set>

#include "transfusion_pose/skeleton.h"

using namespace transfusion_pose;

TEST(Skeleton, JointNamesInOfficialOrder) {
  const std::array<std::string, kNumJoints> expected = {
      "root", "rhip", "rkne", "rank", "lhip", "lkne", "lank", "belly", "neck",
      "nose", "head", "lsho", "lelb", "lwri", "rsho", "relb", "rwri"};
  EXPECT_EQ(jointNames(), expected);
  EXPECT_EQ(kNumJoints, 17);
  EXPECT_EQ(kNumUnionJoints, 20);
  for (int j = 0; j < kNumJoints; ++j) EXPECT_EQ(jointIndex(expected[j]), j);
  EXPECT_EQ(jointIndex("thorax"), -1);  // a union-only joint
  EXPECT_EQ(jointIndex(""), -1);
}

TEST(Skeleton, UnionChannelMap) {
  const std::array<int, kNumJoints> expected = {0,  1,  2,  3,  4,  5,  6,  7, 9,
                                                11, 12, 14, 15, 16, 17, 18, 19};
  EXPECT_EQ(unionToH36m(), expected);
  // The three unsupervised union channels (thorax 8, upper neck 10, head top 13) are never used.
  const std::set<int> used(unionToH36m().begin(), unionToH36m().end());
  for (int unused : {8, 10, 13}) EXPECT_EQ(used.count(unused), 0u);
  EXPECT_EQ(used.size(), static_cast<size_t>(kNumJoints));
  EXPECT_LT(*used.rbegin(), kNumUnionJoints);
}

TEST(Skeleton, NominalLimbLengthsAreAnAdultsAndSymmetric) {
  const auto& l = limbs();
  const auto& len = nominalLimbLengths();
  ASSERT_EQ(len.size(), l.size());
  const auto length = [&](int parent, int child) {
    for (size_t i = 0; i < l.size(); ++i)
      if (l[i] == std::make_pair(parent, child)) return len[i];
    return -1.0;
  };
  for (double v : len) EXPECT_GT(v, 0.05);
  // left and right limbs alike: hips, thighs, shins, shoulders, upper arms, forearms
  EXPECT_DOUBLE_EQ(length(0, 1), length(0, 4));
  EXPECT_DOUBLE_EQ(length(1, 2), length(4, 5));
  EXPECT_DOUBLE_EQ(length(2, 3), length(5, 6));
  EXPECT_DOUBLE_EQ(length(8, 11), length(8, 14));
  EXPECT_DOUBLE_EQ(length(11, 12), length(14, 15));
  EXPECT_DOUBLE_EQ(length(12, 13), length(15, 16));
  // ankle to head top along the chain: a 1.75 m adult less the ankle's height above the floor
  const double chain =
      length(2, 3) + length(1, 2) + length(0, 7) + length(7, 8) + length(8, 9) + length(9, 10);
  EXPECT_NEAR(chain, 1.68, 0.06);
}

TEST(Skeleton, LimbsFromBodyPy) {
  const auto& l = limbs();
  ASSERT_EQ(l.size(), 16u);
  using E = std::pair<int, int>;
  EXPECT_EQ(l.front(), E(0, 1));
  EXPECT_EQ(l[1], E(0, 4));
  EXPECT_EQ(l[2], E(0, 7));
  EXPECT_EQ(l.back(), E(15, 16));
  const std::set<E> edges(l.begin(), l.end());
  for (const E& e : {E(1, 2), E(2, 3), E(4, 5), E(5, 6), E(7, 8), E(8, 9), E(8, 11), E(8, 14),
                     E(9, 10), E(11, 12), E(12, 13), E(14, 15)})
    EXPECT_EQ(edges.count(e), 1u) << e.first << "-" << e.second;
  // A tree over all 17 joints: every joint but the root is a child exactly once.
  std::vector<int> parents(kNumJoints, 0);
  for (const E& e : l) ++parents[e.second];
  EXPECT_EQ(parents[0], 0);
  for (int j = 1; j < kNumJoints; ++j) EXPECT_EQ(parents[j], 1) << jointNames()[j];
}

TEST(Skeleton, Rep155FrameNames) {
  EXPECT_EQ(bodyFrameName("a1"), "body_a1");
  EXPECT_EQ(jointFrameName(0, "a1"), "body_a1");  // the root is the body frame itself
  EXPECT_EQ(jointFrameName(7, "a1"), "torso_a1");
  EXPECT_EQ(jointFrameName(13, "a1"), "l_wrist_a1");
  EXPECT_EQ(jointFrameName(16, "a1"), "r_wrist_a1");
  EXPECT_EQ(jointFrameName(3, "a1"), "r_ankle_a1");
  EXPECT_EQ(jointFrameName(8, "a1"), "neck_a1");
  EXPECT_EQ(jointFrameName(9, "a1"), "nose_a1");
  EXPECT_EQ(jointFrameName(10, "a1"), "head_a1");
  // All distinct, so TF never gets two joints on one frame.
  std::set<std::string> names;
  for (int j = 0; j < kNumJoints; ++j) names.insert(jointFrameName(j, "x"));
  EXPECT_EQ(names.size(), static_cast<size_t>(kNumJoints));
  // Out of range: a name, never a crash.
  EXPECT_EQ(jointFrameName(17, "x"), "joint17_x");
  EXPECT_EQ(jointFrameName(-1, "x"), "joint-1_x");
}

TEST(Skeleton, RecognisesItsOwnFrameNames) {
  for (int j = 0; j < transfusion_pose::kNumJoints; ++j)
    EXPECT_TRUE(transfusion_pose::isBodyFrameName(transfusion_pose::jointFrameName(j, "b0001")));
  EXPECT_TRUE(transfusion_pose::isBodyFrameName("body_x7k2p"));
  EXPECT_TRUE(transfusion_pose::isBodyFrameName("/l_wrist_b0001"));
  for (const char* other :
       {"cam1_optical_frame", "world", "body_", "l_wrist", "base_link", "r_hip_camera_link"})
    EXPECT_FALSE(transfusion_pose::isBodyFrameName(other)) << other;
}
