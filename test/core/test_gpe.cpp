// GPE rays: token grid (values from running the official code), unit rays that re-project onto
// their tokens, the pair frame and its invariance to a global rigid motion, and the float32
// official path.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <map>
#include <stdexcept>

#include "transfusion_pose/gpe.h"
#include "transfusion_pose/rig.h"

using namespace transfusion_pose;

namespace {

const std::string kRig = std::string(TRANSFUSION_POSE_SOURCE_DIR) + "/config/rigs/h36m_s9.yaml";
const Eigen::Vector3d kRoot(-0.2, 0.3, 0.9);  // a standing person's pelvis in the H36M world

Eigen::Vector3d row(const cv::Mat& rays, int t) {
  return Eigen::Vector3d(rays.at<float>(t, 0), rays.at<float>(t, 1), rays.at<float>(t, 2));
}

// The same camera after moving the whole rig by G (world' = G world).
CameraModel moved(const CameraModel& cam, const Eigen::Isometry3d& G) {
  return CameraModel(cam.intrinsics(), G * cam.worldTcam(), cam.name());
}

}  // namespace

TEST(Gpe, TokenGridOfficialValues) {
  const auto grid = tokenGrid(256, 8);
  ASSERT_EQ(grid.size(), 1024u);
  EXPECT_EQ(grid[0], Eigen::Vector2d(3.5, 3.5));
  EXPECT_EQ(grid[1], Eigen::Vector2d(11.5, 3.5));
  EXPECT_EQ(grid[31], Eigen::Vector2d(251.5, 3.5));
  EXPECT_EQ(grid[32], Eigen::Vector2d(3.5, 11.5));
  EXPECT_EQ(grid[3 * 32 + 5], Eigen::Vector2d(43.5, 27.5));
  EXPECT_EQ(grid[1023], Eigen::Vector2d(251.5, 251.5));
  const auto coarse = tokenGrid(64, 4);
  ASSERT_EQ(coarse.size(), 256u);
  EXPECT_EQ(coarse[17], Eigen::Vector2d(5.5, 5.5));
  EXPECT_THROW(tokenGrid(256, 0), std::invalid_argument);
  EXPECT_THROW(tokenGrid(256, 7), std::invalid_argument);
  EXPECT_THROW(tokenGrid(0, 8), std::invalid_argument);
}

TEST(Gpe, FrameNames) {
  for (GpeFrame f : {GpeFrame::kWorld, GpeFrame::kPair, GpeFrame::kNone})
    EXPECT_EQ(parseGpeFrame(toString(f)), f);
  EXPECT_EQ(toString(GpeFrame::kPair), "pair");
  EXPECT_THROW(parseGpeFrame("camera"), std::invalid_argument);
}

TEST(Gpe, RaysAreUnitAndReprojectOntoTheirTokens) {
  const Rig rig = loadRig(kRig);
  for (const RigCamera& rc : rig.cameras) {
    const CameraModel cam = rc.model();
    const Crop crop = Crop::fromRoot(cam, kRoot, 256);
    cv::Mat rays;
    cropRays(cam, crop, 8, Eigen::Matrix3d::Identity(), rays);
    ASSERT_EQ(rays.rows, 1024);
    ASSERT_EQ(rays.cols, 3);
    ASSERT_EQ(rays.type(), CV_32FC1);
    const auto grid = tokenGrid(256, 8);
    double worst_norm = 0, worst_px = 0;
    for (int t = 0; t < rays.rows; ++t) {
      const Eigen::Vector3d d = row(rays, t);
      worst_norm = std::max(worst_norm, std::abs(d.norm() - 1.0));
      const Eigen::Vector2d expected = crop.toImage(grid[t]);
      worst_px = std::max(worst_px, (cam.projectPinhole(cam.centre() + 3.0 * d) - expected).norm());
    }
    EXPECT_LT(worst_norm, 1e-6) << rc.name;
    EXPECT_LT(worst_px, 2e-3) << rc.name;  // float32 directions, ~1e-7 rad
    // The centre token looks at the crop centre, which is near the root.
    const Eigen::Vector3d to_root = (kRoot - cam.centre()).normalized();
    EXPECT_GT(row(rays, 16 * 32 + 16).dot(to_root), 0.995) << rc.name;
  }
}

TEST(Gpe, OfficialFloat32PathWithin2e4OfDoublePath) {
  const Rig rig = loadRig(kRig);
  std::map<std::string, double> deviation;  // max abs component deviation, the reference's measure
  for (const RigCamera& rc : rig.cameras) {
    const CameraModel cam = rc.model();
    const Crop crop = Crop::fromRoot(cam, kRoot, 256);
    cv::Mat exact, official;
    cropRays(cam, crop, 8, Eigen::Matrix3d::Identity(), exact);
    cropRaysOfficial(cam, crop, 8, official);
    ASSERT_EQ(official.rows, 1024);
    ASSERT_EQ(official.type(), CV_32FC1);
    double worst = 0;
    for (int t = 0; t < 1024; ++t)
      worst = std::max(worst, (row(exact, t) - row(official, t)).cwiseAbs().maxCoeff());
    deviation[rc.name] = worst;
    EXPECT_LT(worst, 2e-4) << rc.name;
    // The float32 cancellation on ~5000 mm coordinates is really reproduced.
    EXPECT_GT(worst, 1e-5) << rc.name;
  }
  // Running the official code measured 1.66e-4 on S9 cam1 around its synthetic root (kRoot).
  EXPECT_NEAR(deviation["cam1"], 1.66e-4, 5e-6);
}

TEST(Gpe, PairFrameIsRightHandedAndFollowsTheBaseline) {
  const Rig rig = loadRig(kRig);
  const CameraModel a = rig.camera("cam1").model(), b = rig.camera("cam3").model();
  const Eigen::Matrix3d M = pairFrame(a, b);
  EXPECT_LT((M * M.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_NEAR(M.determinant(), 1.0, 1e-12);
  EXPECT_LT((M.row(0).transpose() - (b.centre() - a.centre()).normalized()).norm(), 1e-12);
  // z is the mean optical axis made orthogonal to x: it lies in their span, facing forward.
  const Eigen::Vector3d za = a.R().row(2), zb = b.R().row(2);
  const Eigen::Vector3d z = M.row(2);
  const Eigen::Vector3d x = M.row(0);
  const Eigen::Vector3d mean_axis = za + zb;
  EXPECT_GT(z.dot(mean_axis), 0);
  EXPECT_NEAR(z.dot(x), 0.0, 1e-12);
  EXPECT_LT(z.cross(mean_axis - mean_axis.dot(x) * x).norm(), 1e-12);
  EXPECT_LT((Eigen::Vector3d(M.row(2)).cross(Eigen::Vector3d(M.row(0))) - Eigen::Vector3d(M.row(1)))
                .norm(),
            1e-12);
  // Swapping the cameras flips the baseline and keeps z.
  const Eigen::Matrix3d N = pairFrame(b, a);
  EXPECT_LT((N.row(0) + M.row(0)).norm(), 1e-12);
  EXPECT_LT((N.row(2) - M.row(2)).norm(), 1e-12);
}

TEST(Gpe, PairFrameRaysInvariantToGlobalRigidMotion) {
  const Rig rig = loadRig(kRig);
  const CameraModel a = rig.camera("cam2").model(), b = rig.camera("cam4").model();
  Eigen::Isometry3d G = Eigen::Isometry3d::Identity();
  G.linear() = Eigen::AngleAxisd(1.1, Eigen::Vector3d(0.3, -0.5, 0.8).normalized()).matrix();
  G.translation() = Eigen::Vector3d(12.0, -3.0, 7.5);
  const CameraModel a2 = moved(a, G), b2 = moved(b, G);
  const Eigen::Matrix3d M = pairFrame(a, b), M2 = pairFrame(a2, b2);
  // The frame moves with the rig: M2 = M G^-1.
  EXPECT_LT((M2 - M * G.linear().transpose()).cwiseAbs().maxCoeff(), 1e-12);
  for (const CameraModel* cams : {&a, &b}) {
    const CameraModel& cam = *cams;
    const CameraModel cam2 = moved(cam, G);
    const Crop crop = Crop::fromRoot(cam, kRoot, 256);
    const Crop crop2 = Crop::fromRoot(cam2, G * kRoot, 256);
    EXPECT_LT((crop.centre() - crop2.centre()).norm(), 1e-9);
    cv::Mat pair, pair2, world, world2;
    cropRays(cam, crop, 8, M, pair);
    cropRays(cam2, crop2, 8, M2, pair2);
    cropRays(cam, crop, 8, Eigen::Matrix3d::Identity(), world);
    cropRays(cam2, crop2, 8, Eigen::Matrix3d::Identity(), world2);
    double pair_diff = 0, world_diff = 0;
    for (int t = 0; t < pair.rows; ++t) {
      pair_diff = std::max(pair_diff, (row(pair, t) - row(pair2, t)).norm());
      world_diff = std::max(world_diff, (row(world, t) - row(world2, t)).norm());
    }
    EXPECT_LT(pair_diff, 1e-6);
    EXPECT_GT(world_diff, 0.1);  // world-frame rays do change: the official GPE is rig-bound
  }
}

TEST(Gpe, RejectsDegenerateInput) {
  const Rig rig = loadRig(kRig);
  const CameraModel a = rig.camera("cam1").model();
  EXPECT_THROW(pairFrame(a, a), std::invalid_argument);
  // Two cameras at one place but looking in different directions: still no baseline.
  Eigen::Isometry3d turned = a.worldTcam();
  turned.linear() = turned.linear() * Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitY()).matrix();
  try {
    pairFrame(a, CameraModel(a.intrinsics(), turned, "twin"));
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("coincident"), std::string::npos) << e.what();
  }
  cv::Mat rays;
  const Crop crop = Crop::fromRoot(a, kRoot, 256);
  EXPECT_THROW(cropRays(a, crop, 8, 2.0 * Eigen::Matrix3d::Identity(), rays),
               std::invalid_argument);
  EXPECT_THROW(cropRays(a, crop, 7, Eigen::Matrix3d::Identity(), rays), std::invalid_argument);
}
