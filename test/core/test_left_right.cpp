// Left/right labels per view: exchanged labels in a minority of views are put back before the
// triangulation, clean views are left alone, and the triangulated limbs no longer collapse.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <string>

#include "h36m_cameras.h"
#include "transfusion_pose/left_right.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/skeleton.h"
#include "transfusion_pose/triangulation.h"

using namespace transfusion_pose;

namespace {

// A walking H36M-like skeleton in metres (world z up): the legs and arms apart, joint order of
// skeleton.h.
std::vector<Eigen::Vector3d> skeleton3d() {
  return {{0.10, 0.20, 0.95},  {-0.02, 0.20, 0.95}, {-0.05, 0.45, 0.52}, {-0.05, 0.60, 0.10},
          {0.22, 0.20, 0.95},  {0.25, 0.00, 0.50},  {0.25, -0.15, 0.08}, {0.10, 0.21, 1.18},
          {0.10, 0.22, 1.45},  {0.10, 0.32, 1.55},  {0.10, 0.20, 1.68},  {0.28, 0.22, 1.42},
          {0.35, 0.40, 1.15},  {0.40, 0.55, 0.95},  {-0.08, 0.22, 1.42}, {-0.15, 0.00, 1.15},
          {-0.12, -0.15, 0.95}};
}

std::vector<View2D> project(const std::vector<CameraModel>& cams,
                            const std::vector<Eigen::Vector3d>& X, double noise_px = 0.0) {
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, noise_px > 0 ? noise_px : 1.0);
  std::vector<View2D> views;
  for (const CameraModel& cam : cams) {
    View2D v;
    v.camera = &cam;
    for (const auto& p : X) {
      const Eigen::Vector2d uv = cam.project(p);
      const double dx = noise_px > 0 ? noise(rng) : 0.0, dy = noise_px > 0 ? noise(rng) : 0.0;
      v.joints.push_back({uv.x() + dx, uv.y() + dy, 0.8f, true});
    }
    views.push_back(v);
  }
  return views;
}

void exchange(View2D& view, const char* limb) {
  std::swap(view.joints[jointIndex(std::string("l") + limb)],
            view.joints[jointIndex(std::string("r") + limb)]);
}

// The check only swaps labels: every joint is exactly where `expected` has it.
void expectJoints(const std::vector<View2D>& views, const std::vector<View2D>& expected) {
  ASSERT_EQ(views.size(), expected.size());
  for (size_t v = 0; v < views.size(); ++v)
    for (int j = 0; j < kNumJoints; ++j)
      EXPECT_EQ(views[v].joints[j].x, expected[v].joints[j].x) << "view " << v << " joint " << j;
}

double jointError(const Skeleton3DEstimate& s, const std::vector<Eigen::Vector3d>& X,
                  const char* name) {
  return (s.joints[jointIndex(name)].position - X[jointIndex(name)]).norm();
}

}  // namespace

TEST(LeftRight, PairsAreTheSixLimbJoints) {
  ASSERT_EQ(leftRightPairs().size(), 6u);
  for (const auto& [l, r] : leftRightPairs()) {
    ASSERT_GE(l, 0);
    ASSERT_GE(r, 0);
    EXPECT_EQ(jointNames()[l].substr(1), jointNames()[r].substr(1));
    EXPECT_EQ(jointNames()[l][0], 'l');
    EXPECT_EQ(jointNames()[r][0], 'r');
  }
}

TEST(LeftRight, CleanViewsAreLeftAlone) {
  const auto cams = h36mCameras();
  auto views = project(cams, skeleton3d(), 1.5);
  const auto before = views;
  EXPECT_EQ(assignLeftRight(views, TriangulationOptions()), 0);
  expectJoints(views, before);
}

TEST(LeftRight, TwoAgainstTwoEquallyConfidentViewsKeepTheFirstViewsLabels) {
  // No geometry can tell which half is right: the first qualifying view keeps its labels.
  const auto cams = h36mCameras();
  auto views = project(cams, skeleton3d(), 1.0);
  const auto first = views[0].joints[jointIndex("lkne")];
  exchange(views[2], "kne");
  exchange(views[3], "kne");
  EXPECT_EQ(assignLeftRight(views, TriangulationOptions()), 2);
  EXPECT_EQ(views[0].joints[jointIndex("lkne")].x, first.x);
}

TEST(LeftRight, ExchangedLabelsInAMinorityOfViewsArePutBack) {
  const auto cams = h36mCameras();
  const auto X = skeleton3d();
  const auto truth = project(cams, X, 1.5);
  auto views = truth;
  exchange(views[1], "kne");
  exchange(views[1], "ank");
  exchange(views[2], "wri");
  exchange(views[3], "elb");
  EXPECT_EQ(assignLeftRight(views, TriangulationOptions()), 4);
  expectJoints(views, truth);
}

TEST(LeftRight, TheGlobalLabellingFollowsTheMajorityOfViews) {
  // Three of four views exchanged: the geometry alone cannot tell "one view wrong" from "three
  // views wrong"; the network's majority decides, so the one odd view is exchanged.
  const auto cams = h36mCameras();
  const auto X = skeleton3d();
  auto views = project(cams, X, 1.0);
  for (int v = 1; v < 4; ++v) exchange(views[v], "kne");
  EXPECT_EQ(assignLeftRight(views, TriangulationOptions()), 1);
  const int l = jointIndex("lkne");
  const Eigen::Vector2d expected = cams[0].project(X[jointIndex("rkne")]);
  EXPECT_NEAR(views[0].joints[l].x, expected.x(), 5.0);  // view 0 now agrees with the others
}

TEST(LeftRight, TriangulationNoLongerCollapsesTheLimbs) {
  const auto cams = h36mCameras();
  const auto X = skeleton3d();
  auto views = project(cams, X, 1.5);
  // Two of four views exchanged: as labelled, the knees are inconsistent. Two against two is a
  // tie for the geometry; the exchanged views are the less confident ones, as with a network
  // unsure of the side.
  for (int v = 0; v < 2; ++v) {
    exchange(views[v], "kne");
    for (const char* knee : {"lkne", "rkne"}) views[v].joints[jointIndex(knee)].confidence = 0.5f;
  }
  exchange(views[2], "wri");
  TriangulationOptions off;
  off.left_right_check = false;
  off.max_bone_ratio = 0;  // the bone-length check alone would rescue some of them too
  const Skeleton3DEstimate plain = triangulateSkeleton(views, off);
  const Skeleton3DEstimate checked = triangulateSkeleton(views, TriangulationOptions());
  EXPECT_EQ(plain.left_right_exchanges, 0);
  EXPECT_EQ(checked.left_right_exchanges, 3);
  // As labelled, the outlier-view rejection rescues some of these joints but not all: the worst
  // stays centimetres off (4.5 with the ray midpoint and relative rejection), the checked ones
  // are within 1 cm.
  double worst_plain = 0.0;
  for (const char* joint : {"lkne", "rkne", "lwri", "rwri"}) {
    worst_plain = std::max(worst_plain, jointError(plain, X, joint));
    EXPECT_LT(jointError(checked, X, joint), 0.01) << joint;
  }
  EXPECT_GT(worst_plain, 0.03);
  // The caller's views are not changed by the check.
  EXPECT_NEAR(views[2].joints[jointIndex("lwri")].x, cams[2].project(X[jointIndex("rwri")]).x(),
              6.0);
}

TEST(LeftRight, TooFewQualifyingViewsChangeNothing) {
  const auto cams = h36mCameras();
  auto views = project(cams, skeleton3d());
  exchange(views[1], "kne");
  TriangulationOptions o;
  o.min_confidence = 0.9;  // above every view's 0.8: no view qualifies
  EXPECT_EQ(assignLeftRight(views, o), 0);
  views[0].joints[jointIndex("lank")].valid = false;  // a pair missing in one view
  for (size_t v = 2; v < views.size(); ++v) views[v].joints[jointIndex("rank")].valid = false;
  exchange(views[1], "ank");
  EXPECT_EQ(assignLeftRight(views, TriangulationOptions()), 1);  // knees only: ankles unjudged
}

TEST(LeftRight, MoreViewsThanTheExhaustiveLimitAreCheckedGreedily) {
  // 12 views (the four H36M cameras three times, independent noise): too many for every
  // combination, so single exchanges from the network's labels put the odd views back.
  const auto four = h36mCameras();
  std::vector<CameraModel> cams;
  for (int k = 0; k < 3; ++k) cams.insert(cams.end(), four.begin(), four.end());
  ASSERT_GT(static_cast<int>(cams.size()), kMaxLeftRightViews);
  const auto X = skeleton3d();
  const auto truth = project(cams, X, 1.5);
  auto views = truth;
  exchange(views[1], "kne");
  exchange(views[6], "kne");
  exchange(views[11], "kne");
  exchange(views[4], "wri");
  EXPECT_EQ(assignLeftRight(views, TriangulationOptions()), 4);
  expectJoints(views, truth);
  // Clean views stay as they are.
  auto clean = truth;
  EXPECT_EQ(assignLeftRight(clean, TriangulationOptions()), 0);
}
