// CameraModel against OpenCV: projection == cv::projectPoints, undistortion == cv::undistortPoints
// (P = K), rays through pixels, and the validation errors.
#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <random>
#include <stdexcept>

#include "transfusion_pose/camera_model.h"

using transfusion_pose::CameraIntrinsics;
using transfusion_pose::CameraModel;

namespace {

CameraIntrinsics intrinsics(const std::string& model, std::vector<double> D) {
  CameraIntrinsics in;
  in.width = 1280;
  in.height = 960;
  in.K << 910.5, 0, 641.2, 0, 905.25, 478.9, 0, 0, 1;
  in.distortion_model = model;
  in.D = std::move(D);
  return in;
}

// A camera 3 m from the origin looking roughly at it (optical z towards the origin).
Eigen::Isometry3d lookingAtOrigin() {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  const Eigen::Vector3d C(2.0, -1.5, 1.6);
  const Eigen::Vector3d z = (-C).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  pose.linear().col(0) = x;
  pose.linear().col(1) = y;
  pose.linear().col(2) = z;
  pose.translation() = C;
  return pose;
}

const std::vector<double> kPlumbBob = {-0.21, 0.25, -0.0014, -0.001, -0.003};  // H36M-like
const std::vector<double> kRational = {0.35, -0.12, 0.0007, -0.0009, 0.01, 0.61, -0.05, 0.03};
const std::vector<double> kMild = {-0.05, 0.01, 0.0005, -0.0003, 0.0};

// World points in front of the camera whose projections cover the image and a margin.
std::vector<Eigen::Vector3d> pointsInView(const CameraModel& cam, int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-40, cam.width() + 40), v(-40, cam.height() + 40);
  std::uniform_real_distribution<double> depth(0.5, 8.0);
  std::vector<Eigen::Vector3d> out;
  const Eigen::Matrix3d Kinv = cam.K().inverse();
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d d = Kinv * Eigen::Vector3d(u(rng), v(rng), 1.0);
    out.push_back(cam.R().transpose() * (d * depth(rng)) + cam.centre());
  }
  return out;
}

std::vector<cv::Point2d> cvProject(const CameraModel& cam, const std::vector<Eigen::Vector3d>& X) {
  std::vector<cv::Point3d> pts;
  for (const auto& p : X) pts.emplace_back(p.x(), p.y(), p.z());
  cv::Matx33d R;
  cv::Matx33d K;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) {
      R(r, c) = cam.R()(r, c);
      K(r, c) = cam.K()(r, c);
    }
  cv::Vec3d rvec;
  cv::Rodrigues(R, rvec);
  const Eigen::Vector3d t = -cam.R() * cam.centre();
  std::vector<cv::Point2d> uv;
  cv::projectPoints(pts, rvec, cv::Vec3d(t.x(), t.y(), t.z()), K, cam.intrinsics().D, uv);
  return uv;
}

template <typename F>
void expectInvalid(F&& f, const std::vector<std::string>& fragments) {
  try {
    f();
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    for (const auto& s : fragments)
      EXPECT_NE(std::string(e.what()).find(s), std::string::npos) << e.what() << " lacks " << s;
  }
}

}  // namespace

class ProjectionVsOpenCv
    : public ::testing::TestWithParam<std::pair<std::string, std::vector<double>>> {};

TEST_P(ProjectionVsOpenCv, EqualsProjectPoints) {
  const CameraModel cam(intrinsics(GetParam().first, GetParam().second), lookingAtOrigin(), "c");
  const auto X = pointsInView(cam, 500, 1);
  const auto ref = cvProject(cam, X);
  double worst = 0;
  for (size_t i = 0; i < X.size(); ++i) {
    const Eigen::Vector2d p = cam.project(X[i]);
    worst = std::max({worst, std::abs(p.x() - ref[i].x), std::abs(p.y() - ref[i].y)});
  }
  EXPECT_LT(worst, 1e-9);
}

TEST_P(ProjectionVsOpenCv, DistortUndistortRoundTrip) {
  const CameraModel cam(intrinsics(GetParam().first, GetParam().second), lookingAtOrigin(), "c");
  for (const auto& X : pointsInView(cam, 300, 2)) {
    const Eigen::Vector2d ideal = cam.projectPinhole(X);
    const Eigen::Vector2d distorted = cam.project(X);
    EXPECT_LT((cam.distortPixel(ideal) - distorted).norm(), 1e-9);
    EXPECT_LT((cam.undistortPixel(distorted) - ideal).norm(), 1e-8);
  }
}

INSTANTIATE_TEST_SUITE_P(
    Models, ProjectionVsOpenCv,
    ::testing::Values(std::make_pair(std::string("plumb_bob"), kPlumbBob),
                      std::make_pair(std::string("rational_polynomial"), kRational),
                      std::make_pair(std::string("none"), std::vector<double>{}),
                      std::make_pair(std::string(""), std::vector<double>{})));

TEST(CameraModel, UndistortEqualsOpenCvForMildDistortion) {
  const CameraModel cam(intrinsics("plumb_bob", kMild), lookingAtOrigin(), "c");
  std::vector<cv::Point2d> distorted;
  for (const auto& X : pointsInView(cam, 300, 3)) {
    const Eigen::Vector2d p = cam.project(X);
    distorted.emplace_back(p.x(), p.y());
  }
  cv::Matx33d K(910.5, 0, 641.2, 0, 905.25, 478.9, 0, 0, 1);
  std::vector<cv::Point2d> cv_default, cv_converged;
  cv::undistortPoints(distorted, cv_default, K, kMild, cv::noArray(), K);
  cv::undistortPoints(distorted, cv_converged, K, kMild, cv::noArray(), K,
                      cv::TermCriteria(cv::TermCriteria::COUNT, 200, 0));
  double worst_default = 0, worst_converged = 0;
  for (size_t i = 0; i < distorted.size(); ++i) {
    const Eigen::Vector2d ours = cam.undistortPixel({distorted[i].x, distorted[i].y});
    worst_default =
        std::max(worst_default, std::hypot(ours.x() - cv_default[i].x, ours.y() - cv_default[i].y));
    worst_converged = std::max(
        worst_converged, std::hypot(ours.x() - cv_converged[i].x, ours.y() - cv_converged[i].y));
  }
  EXPECT_LT(worst_converged, 1e-8);  // same fixed point
  EXPECT_LT(worst_default, 1e-2);    // OpenCV's default stops after 5 iterations
}

TEST(CameraModel, RayThroughProjectionHitsThePoint) {
  const CameraModel cam(intrinsics("rational_polynomial", kRational), lookingAtOrigin(), "c");
  for (const auto& X : pointsInView(cam, 200, 4)) {
    const Eigen::Vector3d ray = cam.pixelToRay(cam.project(X));
    EXPECT_NEAR(ray.norm(), 1.0, 1e-12);
    EXPECT_LT(ray.cross((X - cam.centre()).normalized()).norm(), 1e-9);
    EXPECT_GT(ray.dot(X - cam.centre()), 0);
    // Without undistortion the pinhole pixel gives the same ray.
    const Eigen::Vector3d pinhole = cam.pixelToRay(cam.projectPinhole(X), false);
    EXPECT_LT((pinhole - ray).norm(), 1e-9);
  }
}

TEST(CameraModel, PoseAndProjectionMatrix) {
  const Eigen::Isometry3d pose = lookingAtOrigin();
  const CameraModel cam(intrinsics("plumb_bob", kPlumbBob), pose, "c");
  EXPECT_LT((cam.worldTcam().matrix() - pose.matrix()).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT((cam.centre() - pose.translation()).norm(), 1e-15);
  EXPECT_LT((cam.R() - pose.linear().transpose()).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT(cam.toCamera(cam.centre()).norm(), 1e-15);
  // The origin is straight ahead on the optical axis, 3 m... of depth |C|.
  EXPECT_NEAR(cam.toCamera(Eigen::Vector3d::Zero()).z(), pose.translation().norm(), 1e-12);
  const Eigen::Matrix<double, 3, 4> P = cam.projectionMatrix();
  for (const auto& X : pointsInView(cam, 50, 5)) {
    const Eigen::Vector3d h = P * X.homogeneous();
    EXPECT_LT((h.hnormalized() - cam.projectPinhole(X)).norm(), 1e-9);
  }
}

TEST(CameraModel, PointsBehindTheCameraHaveNoPixel) {
  const CameraModel cam(intrinsics("plumb_bob", kPlumbBob), lookingAtOrigin(), "c");
  const Eigen::Vector3d behind = cam.centre() + (cam.centre() - Eigen::Vector3d::Zero());
  EXPECT_FALSE(cam.project(behind).allFinite());
  EXPECT_FALSE(cam.projectPinhole(behind).allFinite());
  EXPECT_FALSE(cam.project(cam.centre()).allFinite());
}

TEST(CameraModel, RejectsBadIntrinsics) {
  const Eigen::Isometry3d pose = lookingAtOrigin();
  auto in = intrinsics("plumb_bob", kPlumbBob);
  in.K(0, 0) = std::nan("");
  expectInvalid([&] { CameraModel(in, pose, "left"); }, {"left", "K"});
  in = intrinsics("plumb_bob", kPlumbBob);
  in.K(1, 1) = 0;
  expectInvalid([&] { CameraModel(in, pose, "left"); }, {"left", "K", "focal"});
  in = intrinsics("plumb_bob", kPlumbBob);
  in.K(0, 0) = -900;
  expectInvalid([&] { CameraModel(in, pose, "left"); }, {"left", "focal"});
  in = intrinsics("plumb_bob", kPlumbBob);
  in.K(2, 2) = 2;
  expectInvalid([&] { CameraModel(in, pose, "left"); }, {"left", "K"});
  in = intrinsics("plumb_bob", kPlumbBob);
  in.width = 0;
  expectInvalid([&] { CameraModel(in, pose, "left"); }, {"left", "image size"});
  in = intrinsics("plumb_bob", kPlumbBob);
  in.height = -3;
  expectInvalid([&] { CameraModel(in, pose, "left"); }, {"left", "image size"});
  expectInvalid(
      [&] {
        CameraModel(intrinsics("plumb_bob", {0.1, 0.2, 0, 0}), pose, "left");
      },
      {"left", "D", "5"});
  expectInvalid([&] { CameraModel(intrinsics("rational_polynomial", kPlumbBob), pose, "left"); },
                {"left", "D", "8"});
  expectInvalid([&] { CameraModel(intrinsics("none", {0.1}), pose, "left"); }, {"left", "D"});
  expectInvalid(
      [&] {
        CameraModel(intrinsics("equidistant", {0, 0, 0, 0}), pose, "left");
      },
      {"left", "distortion_model", "equidistant"});
  expectInvalid(
      [&] {
        CameraModel(intrinsics("plumb_bob", {0.1, INFINITY, 0, 0, 0}), pose, "left");
      },
      {"left", "D", "finite"});
}

TEST(CameraModel, RejectsBadPose) {
  const auto in = intrinsics("plumb_bob", kPlumbBob);
  Eigen::Isometry3d pose = lookingAtOrigin();
  pose.translation().y() = std::nan("");
  expectInvalid([&] { CameraModel(in, pose, "right"); }, {"right", "translation"});
  pose = lookingAtOrigin();
  pose.linear()(0, 1) = INFINITY;
  expectInvalid([&] { CameraModel(in, pose, "right"); }, {"right", "rotation"});
  pose = lookingAtOrigin();
  pose.linear() *= 1.01;  // scaled: not orthonormal
  expectInvalid([&] { CameraModel(in, pose, "right"); }, {"right", "rotation", "orthonormal"});
  pose = lookingAtOrigin();
  pose.linear().col(0) *= -1;  // a reflection
  expectInvalid([&] { CameraModel(in, pose, "right"); }, {"right", "rotation", "determinant"});
}
