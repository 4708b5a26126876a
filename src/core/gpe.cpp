#include "transfusion_pose/gpe.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace transfusion_pose {
namespace {

// Below this (metres) two camera centres are taken as one point: no baseline, no pair frame.
constexpr double kMinBaseline = 1e-9;

void checkRotation(const Eigen::Matrix3d& m, const char* what) {
  if (!m.allFinite() ||
      (m * m.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-6 ||
      m.determinant() < 0)
    throw std::invalid_argument(std::string(what) + ": must be a rotation matrix");
}

// Original-image pixels of the token cell centres, through the official inverse crop affine.
std::vector<Eigen::Vector2d> tokenPixels(const Crop& crop, int stride) {
  std::vector<Eigen::Vector2d> grid = tokenGrid(crop.size(), stride);
  const cv::Matx23d inv = crop.inverseAffine();
  for (Eigen::Vector2d& p : grid)
    p = Eigen::Vector2d(inv(0, 0) * p.x() + inv(0, 1) * p.y() + inv(0, 2),
                        inv(1, 0) * p.x() + inv(1, 1) * p.y() + inv(1, 2));
  return grid;
}

}  // namespace

GpeFrame parseGpeFrame(const std::string& name) {
  if (name == "world") return GpeFrame::kWorld;
  if (name == "pair") return GpeFrame::kPair;
  if (name == "none") return GpeFrame::kNone;
  throw std::invalid_argument("gpe frame: expected world, pair or none, got '" + name + "'");
}

std::string toString(GpeFrame frame) {
  switch (frame) {
    case GpeFrame::kWorld:
      return "world";
    case GpeFrame::kPair:
      return "pair";
    case GpeFrame::kNone:
      return "none";
  }
  return "unknown";
}

std::vector<Eigen::Vector2d> tokenGrid(int size, int stride) {
  if (size <= 0) throw std::invalid_argument("tokenGrid: size must be positive");
  if (stride <= 0 || size % stride != 0)
    throw std::invalid_argument("tokenGrid: stride must be a positive divisor of size " +
                                std::to_string(size) + ", got " + std::to_string(stride));
  // Official idx * stride + stride/2 - 0.5: the cell centre when pixel i spans [i-0.5, i+0.5].
  const int n = size / stride;
  const double offset = 0.5 * stride - 0.5;
  std::vector<Eigen::Vector2d> grid;
  grid.reserve(static_cast<size_t>(n) * n);
  for (int row = 0; row < n; ++row)
    for (int col = 0; col < n; ++col)
      grid.emplace_back(stride * col + offset, stride * row + offset);
  return grid;
}

Eigen::Matrix3d pairFrame(const CameraModel& a, const CameraModel& b) {
  const Eigen::Vector3d baseline = b.centre() - a.centre();
  const double length = baseline.norm();
  if (!(length > kMinBaseline))
    throw std::invalid_argument("pairFrame: cameras '" + a.name() + "' and '" + b.name() +
                                "' have coincident centres (no baseline)");
  const Eigen::Vector3d x = baseline / length;
  // Optical axis in the world = camera z axis = third row of world -> camera R.
  Eigen::Vector3d z = a.R().row(2).transpose() + b.R().row(2).transpose();
  z -= z.dot(x) * x;
  const double z_norm = z.norm();
  if (!(z_norm > 1e-9))
    throw std::invalid_argument("pairFrame: mean optical axis of '" + a.name() + "' and '" +
                                b.name() + "' is parallel to their baseline");
  z /= z_norm;
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d world_to_pair;
  world_to_pair.row(0) = x.transpose();
  world_to_pair.row(1) = y.transpose();
  world_to_pair.row(2) = z.transpose();
  return world_to_pair;
}

void cropRays(const CameraModel& camera, const Crop& crop, int stride,
              const Eigen::Matrix3d& world_to_frame, cv::Mat& out) {
  checkRotation(world_to_frame, "cropRays: world_to_frame");
  const std::vector<Eigen::Vector2d> pixels = tokenPixels(crop, stride);
  out.create(static_cast<int>(pixels.size()), 3, CV_32FC1);
  // Pinhole K only: the official rays ignore lens distortion (official joints_dataset.py rays: R^T
  // K^-1 [u,v,1], no distortion term).
  const Eigen::Matrix3d cam_to_frame = world_to_frame * camera.R().transpose();
  for (size_t t = 0; t < pixels.size(); ++t) {
    const Eigen::Vector3d d_cam =
        camera.K().triangularView<Eigen::Upper>().solve(pixels[t].homogeneous());
    const Eigen::Vector3d d = (cam_to_frame * d_cam).normalized();
    float* row = out.ptr<float>(static_cast<int>(t));
    for (int i = 0; i < 3; ++i) row[i] = static_cast<float>(d[i]);
  }
}

void cropRaysOfficial(const CameraModel& camera, const Crop& crop, int stride, cv::Mat& out) {
  const std::vector<Eigen::Vector2d> pixels = tokenPixels(crop, stride);
  out.create(static_cast<int>(pixels.size()), 3, CV_32FC1);
  const Eigen::Matrix3d& K = camera.K();
  const Eigen::Vector3d centre_mm = camera.centre() * 1000.0;
  const Eigen::Vector3f centre_f = centre_mm.cast<float>();
  for (size_t t = 0; t < pixels.size(); ++t) {
    // Official: the point at camera depth 1 mm, in world mm (float64), stored as float32; the
    // model then subtracts the float32 centre and normalises in float32 (F.normalize, eps 1e-12).
    const double xn = (pixels[t].x() - K(0, 2)) / K(0, 0);
    const double yn = (pixels[t].y() - K(1, 2)) / K(1, 1);
    const Eigen::Vector3d point_mm =
        camera.R().transpose() * Eigen::Vector3d(xn, yn, 1.0) + centre_mm;
    const Eigen::Vector3f v = point_mm.cast<float>() - centre_f;
    const float norm = std::max(std::sqrt(v.x() * v.x() + v.y() * v.y() + v.z() * v.z()), 1e-12f);
    float* row = out.ptr<float>(static_cast<int>(t));
    for (int i = 0; i < 3; ++i) row[i] = v[i] / norm;
  }
}

}  // namespace transfusion_pose
