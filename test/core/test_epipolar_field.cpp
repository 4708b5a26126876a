// The epipolar field S' = (1 - |n.d|)^gamma (official lib/core/function.py training loss): a
// hand-computed value, ~1 for rays that see one 3D point, range [1e-5, 1], shape, and the symmetry
// between the two directions.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <stdexcept>

#include "transfusion_pose/epipolar_field.h"
#include "transfusion_pose/gpe.h"
#include "transfusion_pose/rig.h"

using namespace transfusion_pose;

namespace {

const std::string kRig = std::string(TRANSFUSION_POSE_SOURCE_DIR) + "/config/rigs/h36m_s9.yaml";
const Eigen::Vector3d kRoot(-0.2, 0.3, 0.9);

cv::Mat raysOf(const std::vector<Eigen::Vector3d>& dirs) {
  cv::Mat m(static_cast<int>(dirs.size()), 3, CV_32FC1);
  for (int i = 0; i < m.rows; ++i)
    for (int c = 0; c < 3; ++c) m.at<float>(i, c) = static_cast<float>(dirs[i][c]);
  return m;
}

struct PairRays {
  CameraModel a, b;
  cv::Mat rays_a, rays_b;
};

PairRays h36mPair(const std::string& first, const std::string& second) {
  const Rig rig = loadRig(kRig);
  PairRays p{rig.camera(first).model(), rig.camera(second).model(), {}, {}};
  cropRays(p.a, Crop::fromRoot(p.a, kRoot, 256), 8, Eigen::Matrix3d::Identity(), p.rays_a);
  cropRays(p.b, Crop::fromRoot(p.b, kRoot, 256), 8, Eigen::Matrix3d::Identity(), p.rays_b);
  return p;
}

}  // namespace

TEST(EpipolarField, HandComputedValue) {
  // C_a at the origin, C_b one metre along x, ray a along z: the epipolar plane is y = 0 and its
  // normal is y. A ray of b tilted by theta out of that plane gives (1 - sin theta)^gamma.
  const double theta = 0.1;
  const cv::Mat a = raysOf({Eigen::Vector3d::UnitZ()});
  const cv::Mat b = raysOf({Eigen::Vector3d(0, std::sin(theta), std::cos(theta)),
                            Eigen::Vector3d(-0.3, 0, 1).normalized(), Eigen::Vector3d::UnitY()});
  const Eigen::MatrixXf f = epipolarField(a, Eigen::Vector3d::Zero(), b, Eigen::Vector3d::UnitX());
  ASSERT_EQ(f.rows(), 1);
  ASSERT_EQ(f.cols(), 3);
  EXPECT_NEAR(f(0, 0), std::pow(1 - std::sin(theta), 10.0), 1e-6);
  EXPECT_NEAR(f(0, 1), 1.0, 1e-6);  // in the plane
  EXPECT_FLOAT_EQ(f(0, 2), 1e-5f);  // perpendicular: clamped
  const Eigen::MatrixXf g2 =
      epipolarField(a, Eigen::Vector3d::Zero(), b, Eigen::Vector3d::UnitX(), 2.0);
  EXPECT_NEAR(g2(0, 0), std::pow(1 - std::sin(theta), 2.0), 1e-6);
}

TEST(EpipolarField, RaysSeeingOnePointScoreOne) {
  const Rig rig = loadRig(kRig);
  const CameraModel a = rig.camera("cam1").model(), b = rig.camera("cam3").model();
  std::vector<Eigen::Vector3d> da, db;
  for (const Eigen::Vector3d& X : {Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(0.5, -0.4, 1.7),
                                   Eigen::Vector3d(-1.2, 0.8, 0.1)}) {
    da.push_back((X - a.centre()).normalized());
    db.push_back((X - b.centre()).normalized());
  }
  const Eigen::MatrixXf f = epipolarField(raysOf(da), a.centre(), raysOf(db), b.centre());
  for (int i = 0; i < 3; ++i) EXPECT_GT(f(i, i), 1.0f - 1e-5f) << i;
  // Different points mostly lie off each other's epipolar planes.
  EXPECT_LT(f(0, 2), 0.9f);
}

TEST(EpipolarField, RangeShapeAndSymmetryOnH36mTokens) {
  const PairRays p = h36mPair("cam1", "cam3");
  const Eigen::MatrixXf ab = epipolarField(p.rays_a, p.a.centre(), p.rays_b, p.b.centre());
  const Eigen::MatrixXf ba = epipolarField(p.rays_b, p.b.centre(), p.rays_a, p.a.centre());
  ASSERT_EQ(ab.rows(), 1024);
  ASSERT_EQ(ab.cols(), 1024);
  EXPECT_GE(ab.minCoeff(), 1e-5f);
  EXPECT_LE(ab.maxCoeff(), 1.0f);
  EXPECT_GT(ab.maxCoeff(), 0.999f);  // every crop pair shares epipolar lines
  const double mean = ab.cast<double>().mean();
  EXPECT_GT(mean, 0.05);
  EXPECT_LT(mean, 0.9);
  // Both directions vanish on the same epipolar geometry; they differ only by the ray-baseline
  // sine each normal is divided by (reference: mean |ef12 - ef21^T| = 0.013 on S9 cam1/cam3).
  const double asym = (ab - ba.transpose()).cwiseAbs().cast<double>().mean();
  EXPECT_LT(asym, 0.05);
  // Running the official loss code on S9 cam1-cam3 (its synthetic root is kRoot): min 7.8e-3,
  // mean 0.373, mean |ef12 - ef21^T| = 0.013, and 0.037 without the transpose.
  EXPECT_NEAR(ab.minCoeff(), 7.8e-3, 1e-4);
  EXPECT_NEAR(mean, 0.373, 1e-3);
  EXPECT_NEAR(asym, 0.013, 1e-3);
  EXPECT_NEAR((ab - ba).cwiseAbs().cast<double>().mean(), 0.037, 1e-3);
  // Exact identity behind it: |det(d_a, B, d_b)| = (1 - S_ab^(1/g)) |d_a x B| = (1 - S_ba^(1/g))
  // |d_b x B|, checked where neither value is clamped.
  const Eigen::Vector3d B = p.b.centre() - p.a.centre();
  int checked = 0;
  for (int i = 0; i < 1024; i += 37)
    for (int j = 0; j < 1024; j += 41) {
      if (ab(i, j) < 1e-4f || ba(j, i) < 1e-4f) continue;
      const Eigen::Vector3d da(p.rays_a.at<float>(i, 0), p.rays_a.at<float>(i, 1),
                               p.rays_a.at<float>(i, 2));
      const Eigen::Vector3d db(p.rays_b.at<float>(j, 0), p.rays_b.at<float>(j, 1),
                               p.rays_b.at<float>(j, 2));
      const double lhs = (1 - std::pow(ab(i, j), 0.1)) * da.normalized().cross(B).norm();
      const double rhs = (1 - std::pow(ba(j, i), 0.1)) * db.normalized().cross(B).norm();
      EXPECT_NEAR(lhs, rhs, 1e-5 * B.norm());
      ++checked;
    }
  EXPECT_GT(checked, 100);
}

TEST(EpipolarField, AcceptsDoubleRaysAndRejectsBadInput) {
  const cv::Mat a = raysOf({Eigen::Vector3d::UnitZ(), Eigen::Vector3d::UnitX()});
  cv::Mat a64;
  a.convertTo(a64, CV_64F);
  const Eigen::Vector3d ca = Eigen::Vector3d::Zero(), cb(1, 0.2, 0);
  EXPECT_LT((epipolarField(a64, ca, a, cb) - epipolarField(a, ca, a, cb)).cwiseAbs().maxCoeff(),
            1e-6f);
  EXPECT_THROW(epipolarField(a, ca, a, ca), std::invalid_argument);  // coincident centres
  EXPECT_THROW(epipolarField(cv::Mat(), ca, a, cb), std::invalid_argument);
  EXPECT_THROW(epipolarField(cv::Mat::zeros(4, 2, CV_32F), ca, a, cb), std::invalid_argument);
  EXPECT_THROW(epipolarField(cv::Mat::zeros(4, 1, CV_32FC3), ca, a, cb), std::invalid_argument);
  EXPECT_THROW(epipolarField(cv::Mat::zeros(4, 3, CV_8U), ca, a, cb), std::invalid_argument);
  EXPECT_THROW(epipolarField(a, ca, a, cb, 0.0), std::invalid_argument);
  EXPECT_THROW(epipolarField(a, Eigen::Vector3d(NAN, 0, 0), a, cb), std::invalid_argument);
  cv::Mat bad = a.clone();
  bad.at<float>(0, 1) = NAN;
  EXPECT_THROW(epipolarField(bad, ca, a, cb), std::invalid_argument);
}
