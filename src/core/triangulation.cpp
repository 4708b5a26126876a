#include "transfusion_pose/triangulation.h"

#include <Eigen/SVD>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "transfusion_pose/left_right.h"
#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {
namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();
// The official loop gives up once the threshold falls below this (triangulate.py).
constexpr double kOfficialFloor = -1.0;

void validateOptions(const TriangulationOptions& o) {
  if (!std::isfinite(o.official_threshold))
    throw std::invalid_argument("TriangulationOptions: official_threshold must be finite");
  if (!(std::isfinite(o.official_step) && o.official_step > 0))
    throw std::invalid_argument("TriangulationOptions: official_step must be positive");
  if (!std::isfinite(o.min_confidence))
    throw std::invalid_argument("TriangulationOptions: min_confidence must be finite");
  if (std::isnan(o.max_reprojection_error))
    throw std::invalid_argument("TriangulationOptions: max_reprojection_error must not be NaN");
  if (o.min_views < 2)
    throw std::invalid_argument("TriangulationOptions: min_views must be at least 2, got " +
                                std::to_string(o.min_views));
}

bool usable(const Joint2D& j) {
  return j.valid && std::isfinite(j.x) && std::isfinite(j.y) && std::isfinite(j.confidence);
}

// Official view rule: views with conf > thr, thr stepping down while at most one view passes and
// thr has not fallen below -1. Views whose joint is invalid (peak <= 0) are never candidates.
std::vector<int> officialViews(const std::vector<Joint2D>& obs, const TriangulationOptions& o) {
  double thr = o.official_threshold;
  std::vector<int> selected;
  while (true) {
    selected.clear();
    for (int i = 0; i < static_cast<int>(obs.size()); ++i)
      if (usable(obs[i]) && obs[i].confidence > thr) selected.push_back(i);
    if (thr < kOfficialFloor) break;
    if (selected.size() > 1) break;
    const double next = thr - o.official_step;
    if (next == thr) break;  // step below the threshold's precision: would never terminate
    thr = next;
  }
  return selected;
}

}  // namespace

bool jointQualifies(const Joint2D& joint, const TriangulationOptions& options) {
  if (!usable(joint) || !(joint.confidence > 0)) return false;
  return options.rule != TriangulationOptions::ViewRule::kWeighted ||
         joint.confidence >= options.min_confidence;
}

Eigen::Vector3d triangulateDlt(const std::vector<Eigen::Matrix<double, 3, 4>>& projections,
                               const std::vector<Eigen::Vector2d>& undistorted_pixels,
                               const std::vector<double>& weights) {
  const size_t n = projections.size();
  if (undistorted_pixels.size() != n || (!weights.empty() && weights.size() != n))
    throw std::invalid_argument("triangulateDlt: " + std::to_string(n) + " projections but " +
                                std::to_string(undistorted_pixels.size()) + " pixels and " +
                                std::to_string(weights.size()) + " weights");
  int effective = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!projections[i].allFinite())
      throw std::invalid_argument("triangulateDlt: projection " + std::to_string(i) +
                                  " is not finite");
    if (!undistorted_pixels[i].allFinite())
      throw std::invalid_argument("triangulateDlt: pixel " + std::to_string(i) + " is not finite");
    const double w = weights.empty() ? 1.0 : weights[i];
    if (!(std::isfinite(w) && w >= 0))
      throw std::invalid_argument("triangulateDlt: weight " + std::to_string(i) +
                                  " must be finite and non-negative");
    effective += w > 0;
  }
  if (effective < 2)
    throw std::invalid_argument(
        "triangulateDlt: needs at least 2 views with positive weight, got " +
        std::to_string(effective));

  // Rows x P[2] - P[0] and y P[2] - P[1] in pixel units, unconditioned, as pymvg's find3d.
  Eigen::MatrixX4d A(2 * n, 4);
  for (size_t i = 0; i < n; ++i) {
    const auto& P = projections[i];
    const double w = weights.empty() ? 1.0 : weights[i];
    A.row(2 * i) = w * (undistorted_pixels[i].x() * P.row(2) - P.row(0));
    A.row(2 * i + 1) = w * (undistorted_pixels[i].y() * P.row(2) - P.row(1));
  }
  const Eigen::JacobiSVD<Eigen::MatrixX4d> svd(A, Eigen::ComputeFullV);
  const Eigen::Vector4d X = svd.matrixV().col(3);
  return X.head<3>() / X(3);  // non-finite for a point at infinity; callers check
}

TriangulatedJoint triangulateJoint(const std::vector<const CameraModel*>& cameras,
                                   const std::vector<Joint2D>& observations,
                                   const TriangulationOptions& options) {
  validateOptions(options);
  if (cameras.size() != observations.size())
    throw std::invalid_argument("triangulateJoint: " + std::to_string(cameras.size()) +
                                " cameras but " + std::to_string(observations.size()) +
                                " observations");
  for (size_t i = 0; i < cameras.size(); ++i)
    if (!cameras[i])
      throw std::invalid_argument("triangulateJoint: camera " + std::to_string(i) + " is null");

  TriangulatedJoint result;
  std::vector<int> used;
  if (options.rule == TriangulationOptions::ViewRule::kOfficial) {
    used = officialViews(observations, options);
  } else {
    for (int i = 0; i < static_cast<int>(observations.size()); ++i)
      if (jointQualifies(observations[i], options)) used.push_back(i);
  }
  const bool weighted = options.rule == TriangulationOptions::ViewRule::kWeighted;
  result.views = used;
  result.num_views = static_cast<int>(used.size());
  if (result.num_views < options.min_views) return result;

  const auto solve = [&](const std::vector<int>& views) {
    std::vector<Eigen::Matrix<double, 3, 4>> P;
    std::vector<Eigen::Vector2d> pixels;
    std::vector<double> weights;
    for (int v : views) {
      const Joint2D& o = observations[v];
      P.push_back(cameras[v]->projectionMatrix());
      pixels.push_back(cameras[v]->undistortPixel(Eigen::Vector2d(o.x, o.y)));
      weights.push_back(weighted ? static_cast<double>(o.confidence) : 1.0);
    }
    return triangulateDlt(P, pixels, weights);
  };
  // Distorted-pixel reprojection error; infinite behind the camera (project gives NaN there).
  const auto errors = [&](const Eigen::Vector3d& X, const std::vector<int>& views) {
    std::vector<double> e;
    for (int v : views) {
      const double d =
          (cameras[v]->project(X) - Eigen::Vector2d(observations[v].x, observations[v].y)).norm();
      e.push_back(std::isfinite(d) ? d : kInfinity);
    }
    return e;
  };

  Eigen::Vector3d X = solve(used);
  std::vector<double> err = errors(X, used);
  if (options.max_reprojection_error > 0) {
    while (static_cast<int>(used.size()) > options.min_views) {
      size_t worst = 0;
      for (size_t i = 1; i < err.size(); ++i)
        if (err[i] > err[worst]) worst = i;
      if (!(err[worst] > options.max_reprojection_error)) break;
      used.erase(used.begin() + static_cast<std::ptrdiff_t>(worst));
      X = solve(used);
      err = errors(X, used);
    }
  }

  result.position = X;
  result.views = used;
  result.num_views = static_cast<int>(used.size());
  double error_sum = 0.0, confidence_sum = 0.0;
  for (size_t i = 0; i < used.size(); ++i) {
    error_sum += err[i];
    confidence_sum += observations[used[i]].confidence;
  }
  result.reprojection_error = error_sum / used.size();
  result.confidence = static_cast<float>(confidence_sum / used.size());
  // A point behind a camera that "sees" it (infinite error) or at infinity is no joint.
  result.valid = X.allFinite() && std::isfinite(result.reprojection_error);
  return result;
}

Skeleton3DEstimate triangulateSkeleton(const std::vector<View2D>& given_views,
                                       const TriangulationOptions& options) {
  validateOptions(options);
  std::vector<View2D> checked;
  if (options.left_right_check) checked = given_views;  // the caller's views stay as they are
  const std::vector<View2D>& views = options.left_right_check ? checked : given_views;
  if (views.size() < 2)
    throw std::invalid_argument("triangulateSkeleton: needs at least 2 views, got " +
                                std::to_string(views.size()));
  std::vector<const CameraModel*> cameras;
  for (size_t v = 0; v < views.size(); ++v) {
    if (!views[v].camera)
      throw std::invalid_argument("triangulateSkeleton: view " + std::to_string(v) +
                                  " has no camera");
    if (views[v].joints.size() != static_cast<size_t>(kNumJoints))
      throw std::invalid_argument("triangulateSkeleton: view " + std::to_string(v) + " ('" +
                                  views[v].camera->name() + "') has " +
                                  std::to_string(views[v].joints.size()) + " joints, expected " +
                                  std::to_string(kNumJoints));
    cameras.push_back(views[v].camera);
  }
  Skeleton3DEstimate estimate;
  if (options.left_right_check) estimate.left_right_exchanges = assignLeftRight(checked, options);
  estimate.joints.resize(kNumJoints);
  std::vector<Joint2D> observations(views.size());
  for (int j = 0; j < kNumJoints; ++j) {
    for (size_t v = 0; v < views.size(); ++v) observations[v] = views[v].joints[j];
    estimate.joints[j] = triangulateJoint(cameras, observations, options);
  }
  estimate.root = estimate.joints[0].position;
  estimate.valid = estimate.joints[0].valid;
  return estimate;
}

TriangulationOptions::ViewRule parseViewRule(const std::string& name) {
  if (name == "weighted") return TriangulationOptions::ViewRule::kWeighted;
  if (name == "official") return TriangulationOptions::ViewRule::kOfficial;
  throw std::invalid_argument("view_rule: expected 'weighted' or 'official', got '" + name + "'");
}

const char* viewRuleName(TriangulationOptions::ViewRule rule) {
  return rule == TriangulationOptions::ViewRule::kOfficial ? "official" : "weighted";
}

Skeleton3DEstimate triangulateViews(const std::vector<View2D>& views,
                                    const TriangulationOptions& options) {
  Skeleton3DEstimate skeleton;
  skeleton.joints.assign(kNumJoints, TriangulatedJoint());
  std::vector<View2D> usable;
  for (const View2D& view : views)
    if (view.camera != nullptr && static_cast<int>(view.joints.size()) == kNumJoints)
      usable.push_back(view);
  if (usable.size() < 2) return skeleton;
  skeleton = triangulateSkeleton(usable, options);
  const int root = jointIndex("root"), rhip = jointIndex("rhip"), lhip = jointIndex("lhip");
  if (!skeleton.joints[root].valid && skeleton.joints[rhip].valid && skeleton.joints[lhip].valid) {
    skeleton.root = 0.5 * (skeleton.joints[rhip].position + skeleton.joints[lhip].position);
    skeleton.valid = true;
  } else if (skeleton.joints[root].valid) {
    skeleton.root = skeleton.joints[root].position;
    skeleton.valid = true;
  }
  return skeleton;
}

Eigen::Isometry3d bodyPose(const Skeleton3DEstimate& skeleton) {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  if (static_cast<int>(skeleton.joints.size()) != kNumJoints) return pose;
  const auto& j = skeleton.joints;
  const int rhip = jointIndex("rhip"), lhip = jointIndex("lhip"), neck = jointIndex("neck");
  const bool hips = j[rhip].valid && j[lhip].valid;
  const Eigen::Vector3d origin =
      hips ? Eigen::Vector3d(0.5 * (j[rhip].position + j[lhip].position)) : skeleton.root;
  pose.translation() = origin;
  if (!hips || !j[neck].valid) return pose;
  const Eigen::Vector3d up = j[neck].position - origin;
  const Eigen::Vector3d left = j[lhip].position - j[rhip].position;
  if (up.norm() < 1e-6 || left.norm() < 1e-6) return pose;
  const Eigen::Vector3d z = up.normalized();
  const Eigen::Vector3d y_raw = left - left.dot(z) * z;  // hips are not exactly orthogonal to up
  if (y_raw.norm() < 1e-6) return pose;
  const Eigen::Vector3d y = y_raw.normalized();
  Eigen::Matrix3d rotation;
  rotation.col(0) = y.cross(z);  // forward: right-handed with y left and z up
  rotation.col(1) = y;
  rotation.col(2) = z;
  pose.linear() = rotation;
  return pose;
}

}  // namespace transfusion_pose
