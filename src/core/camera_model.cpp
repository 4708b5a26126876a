#include "transfusion_pose/camera_model.h"

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace transfusion_pose {
namespace {

// A rotation is accepted when R R^T = I to this tolerance (covers float-printed calibrations).
constexpr double kOrthonormalTolerance = 1e-6;
// Newton on the lens model stops once the step is below this (normalised units, ~1e-9 px).
constexpr double kUndistortTolerance = 1e-12;
constexpr int kUndistortMaxIterations = 50;

[[noreturn]] void fail(const std::string& camera, const std::string& field,
                       const std::string& what) {
  throw std::invalid_argument("camera '" + camera + "': " + field + ": " + what);
}

// Number of coefficients each supported model needs.
int distortionCount(const std::string& model) {
  if (model.empty() || model == "none") return 0;
  if (model == "plumb_bob") return 5;
  if (model == "rational_polynomial") return 8;
  return -1;
}

// OpenCV's lens model on normalised coordinates (k1 k2 p1 p2 k3 [k4 k5 k6]); optionally its
// Jacobian, used by Newton's undistortion.
struct Lens {
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0, k4 = 0, k5 = 0, k6 = 0;

  explicit Lens(const std::vector<double>& D) {
    const auto at = [&D](size_t i) { return i < D.size() ? D[i] : 0.0; };
    k1 = at(0), k2 = at(1), p1 = at(2), p2 = at(3), k3 = at(4), k4 = at(5), k5 = at(6), k6 = at(7);
  }

  Eigen::Vector2d distort(const Eigen::Vector2d& p, Eigen::Matrix2d* jacobian = nullptr) const {
    const double x = p.x(), y = p.y();
    const double r2 = x * x + y * y;
    const double num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6));
    const double radial = num / den;
    const Eigen::Vector2d out(x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                              y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y);
    if (jacobian) {
      // d(radial)/d(r2) by the quotient rule; d(r2)/dx = 2x.
      const double dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2);
      const double dden = k4 + r2 * (2 * k5 + 3 * k6 * r2);
      const double dradial = (dnum * den - num * dden) / (den * den);
      const double jxy = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y;
      *jacobian << radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x, jxy, jxy,
          radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x;
    }
    return out;
  }
};

}  // namespace

CameraModel::CameraModel(const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& world_T_cam,
                         const std::string& name)
    : name_(name), intrinsics_(intrinsics) {
  if (intrinsics.width <= 0 || intrinsics.height <= 0)
    fail(name, "image size",
         "width and height must be positive, got " + std::to_string(intrinsics.width) + "x" +
             std::to_string(intrinsics.height));
  const Eigen::Matrix3d& K = intrinsics.K;
  if (!K.allFinite()) fail(name, "K", "camera matrix has non-finite entries");
  if (!(K(0, 0) > 0) || !(K(1, 1) > 0))
    fail(name, "K",
         "focal lengths must be positive, got fx=" + std::to_string(K(0, 0)) +
             " fy=" + std::to_string(K(1, 1)));
  if (K(1, 0) != 0 || K(2, 0) != 0 || K(2, 1) != 0 || std::abs(K(2, 2) - 1) > 1e-12)
    fail(name, "K", "camera matrix must be upper triangular with K(2,2) = 1");

  const int expected = distortionCount(intrinsics.distortion_model);
  if (expected < 0)
    fail(name, "distortion_model",
         "unknown model '" + intrinsics.distortion_model +
             "' (expected plumb_bob, rational_polynomial, none or empty)");
  if (static_cast<int>(intrinsics.D.size()) != expected)
    fail(name, "D",
         intrinsics.distortion_model + " needs " + std::to_string(expected) +
             " coefficients, got " + std::to_string(intrinsics.D.size()));
  for (double d : intrinsics.D)
    if (!std::isfinite(d)) fail(name, "D", "distortion coefficients must be finite");

  const Eigen::Matrix3d rotation = world_T_cam.linear();
  const Eigen::Vector3d translation = world_T_cam.translation();
  if (!translation.allFinite()) fail(name, "pose translation", "must be finite");
  if (!rotation.allFinite()) fail(name, "pose rotation", "must be finite");
  if ((rotation * rotation.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() >
          kOrthonormalTolerance ||
      rotation.determinant() < 0)
    fail(name, "pose rotation", "must be orthonormal with determinant +1 (a rigid pose)");

  R_ = rotation.transpose();
  centre_ = translation;
}

Eigen::Isometry3d CameraModel::worldTcam() const {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = R_.transpose();
  pose.translation() = centre_;
  return pose;
}

Eigen::Vector3d CameraModel::toCamera(const Eigen::Vector3d& X_world) const {
  return R_ * (X_world - centre_);
}

Eigen::Vector2d CameraModel::project(const Eigen::Vector3d& X_world) const {
  const Eigen::Vector3d Xc = toCamera(X_world);
  // Points on or behind the camera plane have no image; NaN makes every consumer notice.
  if (!(Xc.z() > 0)) return Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  const Eigen::Vector2d xd = Lens(intrinsics_.D).distort(Xc.head<2>() / Xc.z());
  const Eigen::Matrix3d& K = intrinsics_.K;
  return {K(0, 0) * xd.x() + K(0, 1) * xd.y() + K(0, 2), K(1, 1) * xd.y() + K(1, 2)};
}

Eigen::Vector2d CameraModel::projectPinhole(const Eigen::Vector3d& X_world) const {
  const Eigen::Vector3d Xc = toCamera(X_world);
  if (!(Xc.z() > 0)) return Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  return (intrinsics_.K * (Xc / Xc.z())).head<2>();
}

Eigen::Vector2d CameraModel::distortPixel(const Eigen::Vector2d& undistorted) const {
  const Eigen::Matrix3d& K = intrinsics_.K;
  const Eigen::Vector3d n = K.triangularView<Eigen::Upper>().solve(undistorted.homogeneous());
  const Eigen::Vector2d xd = Lens(intrinsics_.D).distort(n.head<2>());
  return {K(0, 0) * xd.x() + K(0, 1) * xd.y() + K(0, 2), K(1, 1) * xd.y() + K(1, 2)};
}

Eigen::Vector2d CameraModel::undistortPixel(const Eigen::Vector2d& distorted) const {
  const Eigen::Matrix3d& K = intrinsics_.K;
  const Eigen::Vector2d target =
      K.triangularView<Eigen::Upper>().solve(distorted.homogeneous()).head<2>();
  Eigen::Vector2d x = target;
  bool any_distortion = false;
  for (double d : intrinsics_.D) any_distortion |= d != 0;
  if (any_distortion) {
    // Newton with the analytic Jacobian: OpenCV's fixed point (5 iterations by default) stops
    // short on strong lenses; Newton converges in a handful of steps to machine precision.
    // Far outside the calibrated field a lens model may not be invertible; keep the iterate with
    // the smallest residual so the result degrades gracefully instead of diverging.
    const Lens lens(intrinsics_.D);
    Eigen::Matrix2d J;
    Eigen::Vector2d best = x;
    double best_residual = std::numeric_limits<double>::infinity();
    for (int it = 0; it < kUndistortMaxIterations; ++it) {
      const Eigen::Vector2d residual = target - lens.distort(x, &J);
      const double residual_norm = residual.norm();
      if (!(residual_norm < best_residual)) break;
      best = x;
      best_residual = residual_norm;
      const Eigen::Vector2d step = J.partialPivLu().solve(residual);
      if (!step.allFinite() || step.cwiseAbs().sum() < kUndistortTolerance) {
        if (step.allFinite()) best = x + step;
        break;
      }
      x += step;
    }
    x = best;
  }
  return {K(0, 0) * x.x() + K(0, 1) * x.y() + K(0, 2), K(1, 1) * x.y() + K(1, 2)};
}

Eigen::Vector3d CameraModel::pixelToRay(const Eigen::Vector2d& pixel, bool undistort) const {
  const Eigen::Vector2d ideal = undistort ? undistortPixel(pixel) : pixel;
  const Eigen::Vector3d d_cam =
      intrinsics_.K.triangularView<Eigen::Upper>().solve(ideal.homogeneous());
  return (R_.transpose() * d_cam).normalized();
}

Eigen::Matrix<double, 3, 4> CameraModel::projectionMatrix() const {
  Eigen::Matrix<double, 3, 4> Rt;
  Rt.leftCols<3>() = R_;
  Rt.col(3) = -R_ * centre_;
  return intrinsics_.K * Rt;
}

}  // namespace transfusion_pose
