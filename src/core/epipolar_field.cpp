#include "transfusion_pose/epipolar_field.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace transfusion_pose {
namespace {

// The official loss target floors the field here (official lib/core/function.py training loss).
constexpr double kFieldFloor = 1e-5;
// F.normalize's eps: a zero vector stays zero instead of becoming NaN.
constexpr double kNormalizeEps = 1e-12;

// L x 3 rays (CV_32F or CV_64F, one channel) as unit rows.
Eigen::MatrixX3d unitRays(const cv::Mat& rays, const char* name) {
  if (rays.empty() || rays.cols != 3 || rays.channels() != 1 ||
      (rays.depth() != CV_32F && rays.depth() != CV_64F))
    throw std::invalid_argument(std::string("epipolarField: ") + name +
                                " must be a non-empty L x 3 single-channel float matrix, got " +
                                std::to_string(rays.rows) + " x " + std::to_string(rays.cols) +
                                " with " + std::to_string(rays.channels()) + " channel(s)");
  Eigen::MatrixX3d out(rays.rows, 3);
  for (int r = 0; r < rays.rows; ++r)
    for (int c = 0; c < 3; ++c)
      out(r, c) = rays.depth() == CV_32F ? rays.at<float>(r, c) : rays.at<double>(r, c);
  if (!out.allFinite())
    throw std::invalid_argument(std::string("epipolarField: ") + name + " must be finite");
  const Eigen::VectorXd norms = out.rowwise().norm().cwiseMax(kNormalizeEps);
  return out.array().colwise() / norms.array();
}

}  // namespace

Eigen::MatrixXf epipolarField(const cv::Mat& rays_a, const Eigen::Vector3d& centre_a,
                              const cv::Mat& rays_b, const Eigen::Vector3d& centre_b,
                              double gamma) {
  if (!(std::isfinite(gamma) && gamma > 0))
    throw std::invalid_argument("epipolarField: gamma must be a positive number");
  if (!centre_a.allFinite() || !centre_b.allFinite())
    throw std::invalid_argument("epipolarField: camera centres must be finite");
  const Eigen::Vector3d baseline = centre_b - centre_a;
  if (!(baseline.norm() > 1e-9))
    throw std::invalid_argument("epipolarField: camera centres coincide (no baseline)");
  const Eigen::MatrixX3d da = unitRays(rays_a, "rays_a");
  const Eigen::MatrixX3d db = unitRays(rays_b, "rays_b");

  // n_i: normal of the epipolar plane through C_a, C_b and ray i of view a (paper Eq. 3).
  Eigen::MatrixX3d n(da.rows(), 3);
  for (Eigen::Index i = 0; i < da.rows(); ++i) {
    const Eigen::Vector3d normal = da.row(i).transpose().cross(baseline);
    n.row(i) = normal.transpose() / std::max(normal.norm(), kNormalizeEps);
  }
  // |n . d| is the sine of the angle between ray j of view b and that plane (Eq. 4).
  const Eigen::MatrixXd cosine = (n * db.transpose()).cwiseAbs();
  Eigen::MatrixXf field(da.rows(), db.rows());
  for (Eigen::Index j = 0; j < field.cols(); ++j)
    for (Eigen::Index i = 0; i < field.rows(); ++i) {
      const double s = std::pow(std::clamp(1.0 - cosine(i, j), 0.0, 1.0), gamma);
      field(i, j) = static_cast<float>(std::max(s, kFieldFloor));
    }
  return field;
}

}  // namespace transfusion_pose
