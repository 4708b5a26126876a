// Triangulation: DLT against cv::triangulatePoints, a known 3D skeleton through the distorted
// H36M S9 cameras, outlier-view rejection, the bone-length check, the official view rule, and bad
// input.
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/calib3d.hpp>
#include <random>
#include <stdexcept>
#include <string>

#include "h36m_cameras.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/skeleton.h"
#include "transfusion_pose/triangulation.h"

using namespace transfusion_pose;

namespace {

// A standing H36M-like skeleton in metres (world z up), joint order of skeleton.h.
std::vector<Eigen::Vector3d> skeleton3d() {
  return {{0.10, 0.20, 0.95}, {0.00, 0.20, 0.95}, {0.00, 0.22, 0.50},  {0.00, 0.25, 0.08},
          {0.20, 0.20, 0.95}, {0.20, 0.18, 0.50}, {0.20, 0.15, 0.08},  {0.10, 0.21, 1.18},
          {0.10, 0.22, 1.45}, {0.10, 0.12, 1.55}, {0.10, 0.20, 1.68},  {0.28, 0.22, 1.42},
          {0.35, 0.15, 1.15}, {0.40, 0.05, 0.92}, {-0.08, 0.22, 1.42}, {-0.15, 0.28, 1.15},
          {-0.12, 0.05, 1.00}};
}

std::vector<View2D> project(const std::vector<CameraModel>& cams,
                            const std::vector<Eigen::Vector3d>& X, float confidence = 0.9f) {
  std::vector<View2D> views;
  for (const CameraModel& cam : cams) {
    View2D v;
    v.camera = &cam;
    for (const auto& p : X) {
      const Eigen::Vector2d uv = cam.project(p);
      v.joints.push_back({uv.x(), uv.y(), confidence, true});
    }
    views.push_back(v);
  }
  return views;
}

std::vector<const CameraModel*> pointers(const std::vector<CameraModel>& cams) {
  std::vector<const CameraModel*> out;
  for (const auto& c : cams) out.push_back(&c);
  return out;
}

std::vector<Joint2D> observe(const std::vector<CameraModel>& cams, const Eigen::Vector3d& X,
                             const std::vector<float>& conf) {
  std::vector<Joint2D> obs;
  for (size_t i = 0; i < cams.size(); ++i) {
    const Eigen::Vector2d uv = cams[i].project(X);
    obs.push_back({uv.x(), uv.y(), conf[i], true});
  }
  return obs;
}

}  // namespace

TEST(Triangulation, DltEqualsOpenCvTriangulatePoints) {
  const auto cams = h36mCameras();
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 2.0);
  cv::Mat P1(3, 4, CV_64F), P2(3, 4, CV_64F);
  const auto M1 = cams[0].projectionMatrix(), M2 = cams[2].projectionMatrix();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) {
      P1.at<double>(r, c) = M1(r, c);
      P2.at<double>(r, c) = M2(r, c);
    }
  const auto X = skeleton3d();
  cv::Mat x1(2, static_cast<int>(X.size()), CV_64F), x2 = x1.clone();
  std::vector<std::vector<Eigen::Vector2d>> px(X.size());
  for (size_t i = 0; i < X.size(); ++i) {
    const Eigen::Vector2d a =
        cams[0].projectPinhole(X[i]) + Eigen::Vector2d(noise(rng), noise(rng));
    const Eigen::Vector2d b =
        cams[2].projectPinhole(X[i]) + Eigen::Vector2d(noise(rng), noise(rng));
    x1.at<double>(0, i) = a.x(), x1.at<double>(1, i) = a.y();
    x2.at<double>(0, i) = b.x(), x2.at<double>(1, i) = b.y();
    px[i] = {a, b};
  }
  cv::Mat Xh;
  cv::triangulatePoints(P1, P2, x1, x2, Xh);
  double worst = 0, worst_truth = 0;
  for (size_t i = 0; i < X.size(); ++i) {
    const Eigen::Vector3d ref(Xh.at<double>(0, i) / Xh.at<double>(3, i),
                              Xh.at<double>(1, i) / Xh.at<double>(3, i),
                              Xh.at<double>(2, i) / Xh.at<double>(3, i));
    const Eigen::Vector3d ours = triangulateDlt({M1, M2}, px[i], {});
    worst = std::max(worst, (ours - ref).norm());
    worst_truth = std::max(worst_truth, (ours - X[i]).norm());
  }
  EXPECT_LT(worst, 1e-9);
  EXPECT_GT(worst_truth, 1e-4);  // the noise is real, so the agreement is not trivial
  EXPECT_LT(worst_truth, 0.05);
}

TEST(Triangulation, RecoversSkeletonThroughDistortedCameras) {
  const auto cams = h36mCameras();
  const auto X = skeleton3d();
  for (auto rule :
       {TriangulationOptions::ViewRule::kOfficial, TriangulationOptions::ViewRule::kWeighted}) {
    TriangulationOptions options;
    options.rule = rule;
    const Skeleton3DEstimate est = triangulateSkeleton(project(cams, X), options);
    ASSERT_EQ(est.joints.size(), static_cast<size_t>(kNumJoints));
    EXPECT_TRUE(est.valid);
    EXPECT_LT((est.root - X[0]).norm(), 1e-6);
    for (int j = 0; j < kNumJoints; ++j) {
      const TriangulatedJoint& t = est.joints[j];
      EXPECT_TRUE(t.valid) << j;
      EXPECT_LT((t.position - X[j]).norm(), 1e-6) << j;
      EXPECT_EQ(t.num_views, 4);
      EXPECT_EQ(t.views, (std::vector<int>{0, 1, 2, 3}));
      EXPECT_LT(t.reprojection_error, 1e-6);
      EXPECT_FLOAT_EQ(t.confidence, 0.9f);
    }
  }
  // Skipping undistortion would cost millimetres (reference: 1-9 mm): the test would notice.
  std::vector<Eigen::Matrix<double, 3, 4>> P;
  std::vector<Eigen::Vector2d> raw;
  for (const auto& c : cams) {
    P.push_back(c.projectionMatrix());
    raw.push_back(c.project(X[13]));
  }
  EXPECT_GT((triangulateDlt(P, raw, {}) - X[13]).norm(), 1e-3);
}

TEST(Triangulation, OutlierViewIsRejected) {
  const auto cams = h36mCameras();
  const Eigen::Vector3d X(0.3, -0.1, 1.2);
  auto obs = observe(cams, X, {0.9f, 0.8f, 0.95f, 0.7f});
  obs[1].x += 80.0;  // a wrong detection in cam2
  TriangulationOptions options;
  const TriangulatedJoint kept = triangulateJoint(pointers(cams), obs, options);
  EXPECT_TRUE(kept.valid);
  EXPECT_EQ(kept.views, (std::vector<int>{0, 2, 3}));
  EXPECT_EQ(kept.num_views, 3);
  EXPECT_LT((kept.position - X).norm(), 1e-6);
  EXPECT_LT(kept.reprojection_error, 1e-6);
  EXPECT_NEAR(kept.confidence, (0.9 + 0.95 + 0.7) / 3, 1e-6);
  options.max_reprojection_fraction = 0;  // disabled: the outlier pulls the point away
  const TriangulatedJoint all = triangulateJoint(pointers(cams), obs, options);
  EXPECT_EQ(all.num_views, 4);
  EXPECT_GT((all.position - X).norm(), 5e-3);
  EXPECT_GT(all.reprojection_error, 5.0);
  // Never below min_views: with two views left nothing more is dropped.
  options.max_reprojection_fraction = 1e-12;
  options.min_views = 3;
  EXPECT_EQ(triangulateJoint(pointers(cams), obs, options).num_views, 3);
}

// The same 30-px error is gross where the crops (the person) are 300 px wide and within the
// network's precision where they are 3000 px wide: rejection judges it relative to the crop side.
TEST(Triangulation, ReprojectionErrorIsJudgedRelativeToTheCropSide) {
  const auto cams = h36mCameras();
  const Eigen::Vector3d X(0.3, -0.1, 1.2);
  auto obs = observe(cams, X, {0.9f, 0.8f, 0.95f, 0.7f});
  obs[1].x += 30.0;
  const TriangulationOptions options;
  EXPECT_EQ(triangulateJoint(pointers(cams), obs, options, {300, 300, 300, 300}).num_views, 3);
  EXPECT_EQ(triangulateJoint(pointers(cams), obs, options, {3000, 3000, 3000, 3000}).num_views, 4);
  // without crop sides the image width (1000 px) is the scale: 0.03 of it, 30 px, is not exceeded
  // by the outlier's own share of the error
  EXPECT_EQ(triangulateJoint(pointers(cams), obs, options).num_views, 4);
  EXPECT_THROW(triangulateJoint(pointers(cams), obs, options, {300, 300}), std::invalid_argument);
  std::vector<View2D> views(2);
  views[0].camera = &cams[0];
  EXPECT_DOUBLE_EQ(cropSide(views[0]), 1000.0);
  views[0].crop_side = 250.0;
  EXPECT_DOUBLE_EQ(cropSide(views[0]), 250.0);
  EXPECT_DOUBLE_EQ(cropSide(views[1]), 0.0);  // no camera, no crop: no scale
}

// Two confident views agree on a wrist a metre from the elbow: reprojection error cannot reject
// them (two rays always meet), so the greedy rejection drops the two right views instead. The
// bone-length check finds the pair of views that puts the wrist within reach of the elbow.
TEST(Triangulation, BoneTooLongIsSolvedAgainFromTheViewsThatFit) {
  const auto cams = h36mCameras();
  const auto X = skeleton3d();
  const int lwri = jointIndex("lwri");
  const Eigen::Vector3d wrong = X[lwri] + Eigen::Vector3d(0.0, -0.9, 0.3);
  auto views = project(cams, X);
  for (int v : {0, 1}) views[v].joints[lwri].confidence = 0.6f;
  for (int v : {2, 3}) {
    const Eigen::Vector2d uv = cams[v].project(wrong);
    views[v].joints[lwri] = {uv.x(), uv.y(), 0.95f, true};
  }
  TriangulationOptions options;
  options.left_right_check = false;  // the wrong views are no left/right exchange
  options.max_bone_ratio = 0;        // off: the greedy rejection keeps the wrong pair
  const Skeleton3DEstimate unchecked = triangulateSkeleton(views, options);
  EXPECT_LT((unchecked.joints[lwri].position - wrong).norm(), 1e-6);
  EXPECT_EQ(unchecked.joints[lwri].views, (std::vector<int>{2, 3}));
  EXPECT_EQ(unchecked.bone_corrections, 0);

  options.max_bone_ratio = TriangulationOptions().max_bone_ratio;
  const Skeleton3DEstimate checked = triangulateSkeleton(views, options);
  const TriangulatedJoint& wrist = checked.joints[lwri];
  EXPECT_TRUE(wrist.valid);
  EXPECT_LT((wrist.position - X[lwri]).norm(), 1e-6);
  EXPECT_EQ(wrist.views, (std::vector<int>{0, 1}));
  EXPECT_LT(wrist.reprojection_error, 1e-6);
  EXPECT_NEAR(wrist.confidence, 0.6, 1e-6);
  EXPECT_EQ(checked.bone_corrections, 1);
  EXPECT_EQ(checked.implausible_bones, 0);
  for (int j = 0; j < kNumJoints; ++j) {  // the plausible joints are left as they were
    if (j != lwri) {
      EXPECT_LT((checked.joints[j].position - X[j]).norm(), 1e-6) << j;
    }
  }
}

// Every view puts the elbow a metre off: no subset fits, so it stays (counted), and the wrist is
// not judged against an elbow that failed the check.
TEST(Triangulation, BoneNoViewsFitIsLeftAndCountedAndItsChildNotJudged) {
  const auto cams = h36mCameras();
  auto X = skeleton3d();
  const int lelb = jointIndex("lelb"), lwri = jointIndex("lwri");
  X[lelb] += Eigen::Vector3d(0.0, -1.0, 0.0);
  TriangulationOptions options;
  const Skeleton3DEstimate est = triangulateSkeleton(project(cams, X), options);
  EXPECT_LT((est.joints[lelb].position - X[lelb]).norm(), 1e-6);
  EXPECT_EQ(est.joints[lelb].num_views, 4);
  EXPECT_LT((est.joints[lwri].position - X[lwri]).norm(), 1e-6);
  EXPECT_EQ(est.implausible_bones, 1);
  EXPECT_EQ(est.bone_corrections, 0);

  const Eigen::Vector3d shoulder = X[jointIndex("lsho")];
  TriangulatedJoint joint;
  joint.position = Eigen::Vector3d(7, 7, 7);
  std::vector<Joint2D> obs;
  for (const View2D& v : project(cams, X)) obs.push_back(v.joints[lelb]);
  EXPECT_FALSE(triangulateJointNear(pointers(cams), obs, options, shoulder, 0.4, joint));
  EXPECT_EQ(joint.position, Eigen::Vector3d(7, 7, 7));  // unchanged
  EXPECT_TRUE(triangulateJointNear(pointers(cams), obs, options, shoulder, 1.5, joint));
  EXPECT_LT((joint.position - X[lelb]).norm(), 1e-6);
  EXPECT_EQ(joint.num_views, 4);  // the seed pair took in the other two views

  options.max_bone_ratio = std::nan("");
  EXPECT_THROW(triangulateSkeleton(project(cams, X), options), std::invalid_argument);
}

TEST(Triangulation, ViewRuleNamesRoundTripAndUnknownOnesNameTheParameter) {
  using Rule = TriangulationOptions::ViewRule;
  for (const Rule rule : {Rule::kWeighted, Rule::kOfficial})
    EXPECT_EQ(parseViewRule(viewRuleName(rule)), rule);
  EXPECT_STREQ(viewRuleName(TriangulationOptions().rule), "weighted");
  try {
    parseViewRule("bogus");
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("view_rule"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("bogus"), std::string::npos) << e.what();
  }
}

TEST(Triangulation, OfficialViewRule) {
  const auto cams = h36mCameras();
  const Eigen::Vector3d X(-0.2, 0.4, 0.6);
  TriangulationOptions options;
  options.rule = TriangulationOptions::ViewRule::kOfficial;
  options.max_reprojection_fraction = 0;
  const auto views = [&](const std::vector<float>& conf) {
    return triangulateJoint(pointers(cams), observe(cams, X, conf), options).views;
  };
  // conf > 0.85 passes at once.
  EXPECT_EQ(views({0.9f, 0.3f, 0.2f, 0.95f}), (std::vector<int>{0, 3}));
  EXPECT_EQ(views({0.9f, 0.86f, 0.87f, 0.95f}), (std::vector<int>{0, 1, 2, 3}));
  // One view above 0.85: the threshold steps 0.80, ..., 0.40 until a second passes; equal weights.
  EXPECT_EQ(views({0.52f, 0.43f, 0.2f, 0.1f}), (std::vector<int>{0, 1}));
  EXPECT_EQ(views({0.99f, 0.43f, 0.44f, 0.1f}), (std::vector<int>{0, 1, 2}));
  // Low but positive peaks: it walks down to ~0 and takes all of them.
  EXPECT_EQ(views({0.01f, 0.02f, 0.005f, 0.001f}), (std::vector<int>{0, 1, 2, 3}));
  // Invalid joints (peak <= 0) are never used: one valid view is not enough.
  auto obs = observe(cams, X, {0.7f, -0.2f, -0.1f, 0.0f});
  for (int i = 1; i < 4; ++i) obs[i].valid = false;
  const TriangulatedJoint single = triangulateJoint(pointers(cams), obs, options);
  EXPECT_FALSE(single.valid);
  EXPECT_EQ(single.num_views, 1);
  // Weighted rule: views under min_confidence are left out, the rest weighted.
  options.rule = TriangulationOptions::ViewRule::kWeighted;
  options.min_confidence = 0.3;
  EXPECT_EQ(views({0.52f, 0.43f, 0.2f, 0.1f}), (std::vector<int>{0, 1}));
  const TriangulatedJoint w =
      triangulateJoint(pointers(cams), observe(cams, X, {0.9f, 0.4f, 0.35f, 0.1f}), options);
  EXPECT_TRUE(w.valid);
  EXPECT_LT((w.position - X).norm(), 1e-6);
}

TEST(Triangulation, WeightsPullTowardsConfidentViews) {
  const auto cams = h36mCameras();
  const Eigen::Vector3d X(0.1, 0.1, 1.0);
  std::vector<Eigen::Matrix<double, 3, 4>> P;
  std::vector<Eigen::Vector2d> px;
  for (const auto& c : cams) {
    P.push_back(c.projectionMatrix());
    px.push_back(c.projectPinhole(X));
  }
  px[3].x() += 15.0;
  const double equal = (triangulateDlt(P, px, {}) - X).norm();
  const double down = (triangulateDlt(P, px, {1, 1, 1, 0.05}) - X).norm();
  const double zero = (triangulateDlt(P, px, {1, 1, 1, 0}) - X).norm();
  EXPECT_LT(down, 0.2 * equal);
  EXPECT_LT(zero, 1e-9);
}

// The weighted rule's solver: exact on exact rays, pulled towards heavy rays, NaN for parallel
// ones.
TEST(Triangulation, MidpointOfTheRays) {
  const auto cams = h36mCameras();
  const Eigen::Vector3d X(0.1, 0.1, 1.0);
  std::vector<Eigen::Vector3d> centres, directions;
  for (const auto& c : cams) {
    centres.push_back(c.centre());
    directions.push_back(c.pixelToRay(c.project(X)));
  }
  EXPECT_LT((triangulateMidpoint(centres, directions, {}) - X).norm(), 1e-9);
  directions[3] = cams[3].pixelToRay(cams[3].project(X) + Eigen::Vector2d(15.0, 0.0));
  const double equal = (triangulateMidpoint(centres, directions, {}) - X).norm();
  const double down = (triangulateMidpoint(centres, directions, {1, 1, 1, 0.05}) - X).norm();
  EXPECT_GT(equal, 1e-3);
  EXPECT_LT(down, 0.2 * equal);
  EXPECT_LT((triangulateMidpoint(centres, directions, {1, 1, 1, 0}) - X).norm(), 1e-9);
  // the same ray twice: no point
  EXPECT_FALSE(triangulateMidpoint({centres[0], centres[0]}, {directions[0], directions[0]}, {})
                   .allFinite());
  EXPECT_THROW(triangulateMidpoint({centres[0]}, {directions[0]}, {}), std::invalid_argument);
  EXPECT_THROW(triangulateMidpoint(centres, directions, {1, 1, 1, -1}), std::invalid_argument);
  EXPECT_THROW(triangulateMidpoint(centres, directions, {1, 0, 0, 0}), std::invalid_argument);
  EXPECT_THROW(triangulateMidpoint({centres[0], centres[1]},
                                   {directions[0], Eigen::Vector3d(NAN, 0, 1)}, {}),
               std::invalid_argument);
  EXPECT_THROW(triangulateMidpoint(centres, {directions[0]}, {}), std::invalid_argument);
}

TEST(Triangulation, BadInputIsAClearErrorNeverACrash) {
  const auto cams = h36mCameras();
  const auto X = skeleton3d();
  const TriangulationOptions options;
  auto views = project(cams, X);
  // Fewer than two views overall.
  EXPECT_THROW(triangulateSkeleton({}, options), std::invalid_argument);
  EXPECT_THROW(triangulateSkeleton({views[0]}, options), std::invalid_argument);
  // A view without camera, a view with the wrong number of joints.
  auto no_camera = views;
  no_camera[2].camera = nullptr;
  EXPECT_THROW(triangulateSkeleton(no_camera, options), std::invalid_argument);
  auto short_view = views;
  short_view[1].joints.pop_back();
  try {
    triangulateSkeleton(short_view, options);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("cam2"), std::string::npos) << e.what();
  }
  // NaN pixels: that view is unusable for the joint; with two views left it is invalid.
  auto nan_views = std::vector<View2D>(views.begin(), views.begin() + 2);
  nan_views[0].joints[5].x = NAN;
  const Skeleton3DEstimate est = triangulateSkeleton(nan_views, options);
  EXPECT_FALSE(est.joints[5].valid);
  EXPECT_EQ(est.joints[5].num_views, 1);
  EXPECT_TRUE(est.joints[4].valid);
  EXPECT_LT((est.joints[4].position - X[4]).norm(), 1e-6);
  // All joints invalid in every view: an invalid skeleton, no exception.
  auto empty = views;
  for (auto& v : empty)
    for (auto& j : v.joints) j.valid = false;
  EXPECT_FALSE(triangulateSkeleton(empty, options).valid);
  // Raw DLT: NaN, size mismatches, a single view, negative weights.
  const auto P0 = cams[0].projectionMatrix(), P1 = cams[1].projectionMatrix();
  const Eigen::Vector2d ok(100, 200);
  EXPECT_THROW(triangulateDlt({P0, P1}, {ok, Eigen::Vector2d(NAN, 1)}, {}), std::invalid_argument);
  EXPECT_THROW(triangulateDlt({P0, P1}, {ok}, {}), std::invalid_argument);
  EXPECT_THROW(triangulateDlt({P0}, {ok}, {}), std::invalid_argument);
  EXPECT_THROW(triangulateDlt({}, {}, {}), std::invalid_argument);
  EXPECT_THROW(triangulateDlt({P0, P1}, {ok, ok}, {1.0, -1.0}), std::invalid_argument);
  EXPECT_THROW(triangulateDlt({P0, P1}, {ok, ok}, {1.0, 0.0}), std::invalid_argument);
  // Mismatched camera/observation counts and impossible options.
  EXPECT_THROW(triangulateJoint(pointers(cams), {views[0].joints[0]}, options),
               std::invalid_argument);
  TriangulationOptions bad;
  bad.official_step = 0;
  bad.rule = TriangulationOptions::ViewRule::kOfficial;
  EXPECT_THROW(triangulateSkeleton(views, bad), std::invalid_argument);
  bad = TriangulationOptions();
  bad.min_views = 1;
  EXPECT_THROW(triangulateSkeleton(views, bad), std::invalid_argument);
}

TEST(Triangulation, PointBehindTheCamerasIsInvalid) {
  // Two parallel pinhole cameras; pixels of a point 2 m behind them (the pinhole formula does not
  // care about the sign of z). The DLT solves it, but no camera can see it: not a valid joint.
  CameraIntrinsics in;
  in.width = 640;
  in.height = 480;
  in.K << 500, 0, 320, 0, 500, 240, 0, 0, 1;
  in.distortion_model = "none";
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  const CameraModel a(in, pose, "a");
  pose.translation() = Eigen::Vector3d(1.0, 0, 0);
  const CameraModel b(in, pose, "b");
  const auto pixel = [&](const CameraModel& cam, const Eigen::Vector3d& X) {
    const Eigen::Vector3d h = cam.projectionMatrix() * X.homogeneous();
    return Joint2D{h.x() / h.z(), h.y() / h.z(), 0.9f, true};
  };
  const TriangulationOptions options;
  const Eigen::Vector3d front(0.4, 0.1, 3.0), behind(0.4, 0.1, -2.0);
  const TriangulatedJoint seen =
      triangulateJoint({&a, &b}, {pixel(a, front), pixel(b, front)}, options);
  EXPECT_TRUE(seen.valid);
  EXPECT_LT((seen.position - front).norm(), 1e-9);
  const TriangulatedJoint ghost =
      triangulateJoint({&a, &b}, {pixel(a, behind), pixel(b, behind)}, options);
  EXPECT_LT((ghost.position - behind).norm(), 1e-9);
  EXPECT_FALSE(ghost.valid);
  EXPECT_EQ(ghost.num_views, 2);
}
