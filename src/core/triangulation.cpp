#include "transfusion_pose/triangulation.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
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
  if (std::isnan(o.max_reprojection_fraction))
    throw std::invalid_argument("TriangulationOptions: max_reprojection_fraction must not be NaN");
  if (o.min_views < 2)
    throw std::invalid_argument("TriangulationOptions: min_views must be at least 2, got " +
                                std::to_string(o.min_views));
  if (std::isnan(o.max_bone_ratio))
    throw std::invalid_argument("TriangulationOptions: max_bone_ratio must not be NaN");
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

double cropSide(const View2D& view) {
  if (view.crop_side > 0 && std::isfinite(view.crop_side)) return view.crop_side;
  return view.camera != nullptr ? static_cast<double>(view.camera->width()) : 0.0;
}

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

Eigen::Vector3d triangulateMidpoint(const std::vector<Eigen::Vector3d>& centres,
                                    const std::vector<Eigen::Vector3d>& directions,
                                    const std::vector<double>& weights) {
  const size_t n = centres.size();
  if (directions.size() != n || (!weights.empty() && weights.size() != n))
    throw std::invalid_argument("triangulateMidpoint: " + std::to_string(n) + " centres but " +
                                std::to_string(directions.size()) + " directions and " +
                                std::to_string(weights.size()) + " weights");
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  int effective = 0;
  for (size_t i = 0; i < n; ++i) {
    const double w = weights.empty() ? 1.0 : weights[i];
    if (!(std::isfinite(w) && w >= 0))
      throw std::invalid_argument("triangulateMidpoint: weight " + std::to_string(i) +
                                  " must be finite and non-negative");
    if (!centres[i].allFinite() || !directions[i].allFinite() || !(directions[i].norm() > 0))
      throw std::invalid_argument("triangulateMidpoint: ray " + std::to_string(i) +
                                  " is not finite");
    if (w == 0) continue;
    const Eigen::Vector3d d = directions[i].normalized();
    const Eigen::Matrix3d off_ray = w * (Eigen::Matrix3d::Identity() - d * d.transpose());
    A += off_ray;
    b += off_ray * centres[i];
    ++effective;
  }
  if (effective < 2)
    throw std::invalid_argument(
        "triangulateMidpoint: needs at least 2 rays with positive weight, got " +
        std::to_string(effective));
  // Parallel rays leave A singular along them: no point.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(A);
  if (!(eigen.eigenvalues()(0) > 1e-12 * eigen.eigenvalues()(2)))
    return Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  return A.ldlt().solve(b);
}

namespace {

// One joint's observations: the rule's solve over a subset of the views (the weighted ray
// midpoint, or the official DLT) and its per-view distorted-pixel reprojection errors, also
// relative to each view's crop side.
class JointViews {
 public:
  JointViews(const std::vector<const CameraModel*>& cameras,
             const std::vector<Joint2D>& observations, const TriangulationOptions& options,
             const std::vector<double>& crop_sides)
      : cameras_(cameras), observations_(observations), options_(options) {
    validateOptions(options);
    if (cameras.size() != observations.size())
      throw std::invalid_argument("triangulateJoint: " + std::to_string(cameras.size()) +
                                  " cameras but " + std::to_string(observations.size()) +
                                  " observations");
    if (!crop_sides.empty() && crop_sides.size() != cameras.size())
      throw std::invalid_argument("triangulateJoint: " + std::to_string(cameras.size()) +
                                  " cameras but " + std::to_string(crop_sides.size()) +
                                  " crop sides");
    for (size_t i = 0; i < cameras.size(); ++i) {
      if (!cameras[i])
        throw std::invalid_argument("triangulateJoint: camera " + std::to_string(i) + " is null");
      sides_.push_back(cropSide(View2D{cameras[i], {}, crop_sides.empty() ? 0.0 : crop_sides[i]}));
      if (!(sides_.back() > 0))
        throw std::invalid_argument("triangulateJoint: camera " + std::to_string(i) + " ('" +
                                    cameras[i]->name() + "') has no crop side and no image width");
      // Each view's ray once: the rejection and the bone re-selection solve many subsets.
      const Joint2D& o = observations[i];
      rays_.push_back(options.rule == TriangulationOptions::ViewRule::kWeighted && usable(o)
                          ? cameras[i]->pixelToRay(Eigen::Vector2d(o.x, o.y))
                          : Eigen::Vector3d::Zero());
    }
  }

  // The views the rule lets vote.
  std::vector<int> candidates() const {
    if (options_.rule == TriangulationOptions::ViewRule::kOfficial)
      return officialViews(observations_, options_);
    std::vector<int> used;
    for (int i = 0; i < static_cast<int>(observations_.size()); ++i)
      if (jointQualifies(observations_[i], options_)) used.push_back(i);
    return used;
  }

  Eigen::Vector3d solve(const std::vector<int>& views) const {
    if (options_.rule == TriangulationOptions::ViewRule::kWeighted) {
      std::vector<Eigen::Vector3d> centres, directions;
      std::vector<double> weights;
      for (int v : views) {
        const Joint2D& o = observations_[v];
        centres.push_back(cameras_[v]->centre());
        directions.push_back(rays_[v]);
        weights.push_back(rayWeight(o.confidence));
      }
      return triangulateMidpoint(centres, directions, weights);
    }
    std::vector<Eigen::Matrix<double, 3, 4>> P;  // the official rule: DLT, equal weights
    std::vector<Eigen::Vector2d> pixels;
    for (int v : views) {
      const Joint2D& o = observations_[v];
      P.push_back(cameras_[v]->projectionMatrix());
      pixels.push_back(cameras_[v]->undistortPixel(Eigen::Vector2d(o.x, o.y)));
    }
    return triangulateDlt(P, pixels, {});
  }

  // Infinite behind the camera (project gives NaN there).
  double error(const Eigen::Vector3d& X, int v) const {
    const double d =
        (cameras_[v]->project(X) - Eigen::Vector2d(observations_[v].x, observations_[v].y)).norm();
    return std::isfinite(d) ? d : kInfinity;
  }

  std::vector<double> errors(const Eigen::Vector3d& X, const std::vector<int>& views) const {
    std::vector<double> e;
    for (int v : views) e.push_back(error(X, v));
    return e;
  }

  // The error in fractions of view v's crop side.
  double relative(double error, int v) const { return error / sides_[v]; }

  TriangulatedJoint result(const Eigen::Vector3d& X, const std::vector<int>& used,
                           const std::vector<double>& err) const {
    TriangulatedJoint r;
    r.position = X;
    r.views = used;
    r.num_views = static_cast<int>(used.size());
    double error_sum = 0.0, confidence_sum = 0.0;
    for (size_t i = 0; i < used.size(); ++i) {
      error_sum += err[i];
      confidence_sum += observations_[used[i]].confidence;
    }
    r.reprojection_error = error_sum / used.size();
    r.confidence = static_cast<float>(confidence_sum / used.size());
    // A point behind a camera that "sees" it (infinite error) or at infinity is no joint.
    r.valid = X.allFinite() && std::isfinite(r.reprojection_error);
    return r;
  }

 private:
  const std::vector<const CameraModel*>& cameras_;
  const std::vector<Joint2D>& observations_;
  const TriangulationOptions& options_;
  std::vector<double> sides_;          // px, per camera
  std::vector<Eigen::Vector3d> rays_;  // weighted rule: each usable view's ray (world, unit)
};

}  // namespace

TriangulatedJoint triangulateJoint(const std::vector<const CameraModel*>& cameras,
                                   const std::vector<Joint2D>& observations,
                                   const TriangulationOptions& options,
                                   const std::vector<double>& crop_sides) {
  const JointViews joint(cameras, observations, options, crop_sides);
  std::vector<int> used = joint.candidates();
  if (static_cast<int>(used.size()) < options.min_views) {
    TriangulatedJoint result;
    result.views = used;
    result.num_views = static_cast<int>(used.size());
    return result;
  }
  Eigen::Vector3d X = joint.solve(used);
  std::vector<double> err = joint.errors(X, used);
  if (options.max_reprojection_fraction > 0) {
    while (static_cast<int>(used.size()) > options.min_views) {
      size_t worst = 0;
      for (size_t i = 1; i < err.size(); ++i)
        if (joint.relative(err[i], used[i]) > joint.relative(err[worst], used[worst])) worst = i;
      if (!(joint.relative(err[worst], used[worst]) > options.max_reprojection_fraction)) break;
      used.erase(used.begin() + static_cast<std::ptrdiff_t>(worst));
      X = joint.solve(used);
      err = joint.errors(X, used);
    }
  }
  return joint.result(X, used, err);
}

bool triangulateJointNear(const std::vector<const CameraModel*>& cameras,
                          const std::vector<Joint2D>& observations,
                          const TriangulationOptions& options, const Eigen::Vector3d& parent,
                          double max_length, TriangulatedJoint& out,
                          const std::vector<double>& crop_sides) {
  const JointViews joint(cameras, observations, options, crop_sides);
  const std::vector<int> candidates = joint.candidates();
  const double inlier = options.max_reprojection_fraction > 0 ? options.max_reprojection_fraction
                                                              : kFallbackReprojectionFraction;
  const auto plausible = [&](const TriangulatedJoint& r) {
    return r.valid && (r.position - parent).norm() <= max_length;
  };
  const auto better = [](const TriangulatedJoint& a, const TriangulatedJoint& b) {
    return a.num_views != b.num_views ? a.num_views > b.num_views
                                      : a.reprojection_error < b.reprojection_error;
  };
  bool found = false;
  TriangulatedJoint best;
  const int n = static_cast<int>(candidates.size());
  for (int a = 0; a < n; ++a)
    for (int b = a + 1; b < n; ++b) {
      const std::vector<int> seed = {candidates[a], candidates[b]};
      const Eigen::Vector3d X = joint.solve(seed);
      TriangulatedJoint r = joint.result(X, seed, joint.errors(X, seed));
      if (!plausible(r)) continue;
      std::vector<int> grown;
      for (int v : candidates)
        if (v == seed[0] || v == seed[1] || joint.relative(joint.error(X, v), v) <= inlier)
          grown.push_back(v);
      if (grown.size() > seed.size()) {
        const Eigen::Vector3d Y = joint.solve(grown);
        const TriangulatedJoint g = joint.result(Y, grown, joint.errors(Y, grown));
        if (plausible(g)) r = g;  // else the pair alone stands
      }
      if (r.num_views < options.min_views) continue;
      if (!found || better(r, best)) best = r;
      found = true;
    }
  if (found) out = best;
  return found;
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
  std::vector<double> sides;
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
    sides.push_back(cropSide(views[v]));
  }
  Skeleton3DEstimate estimate;
  if (options.left_right_check) estimate.left_right_exchanges = assignLeftRight(checked, options);
  estimate.joints.resize(kNumJoints);
  std::vector<Joint2D> observations(views.size());
  for (int j = 0; j < kNumJoints; ++j) {
    for (size_t v = 0; v < views.size(); ++v) observations[v] = views[v].joints[j];
    estimate.joints[j] = triangulateJoint(cameras, observations, options, sides);
  }
  if (options.max_bone_ratio > 0) {
    // limbs() lists each parent before its children, so a parent is final when its child is
    // checked; a child is measured only against a parent that passed.
    std::vector<bool> trusted(kNumJoints, true);
    const auto& limb = limbs();
    for (size_t i = 0; i < limb.size(); ++i) {
      const int parent = limb[i].first, child = limb[i].second;
      TriangulatedJoint& joint = estimate.joints[child];
      if (!joint.valid) continue;
      if (!trusted[parent] || !estimate.joints[parent].valid) {
        trusted[child] = false;  // unchecked
        continue;
      }
      const Eigen::Vector3d& from = estimate.joints[parent].position;
      const double max_length = options.max_bone_ratio * nominalLimbLengths()[i];
      if ((joint.position - from).norm() <= max_length) continue;
      for (size_t v = 0; v < views.size(); ++v) observations[v] = views[v].joints[child];
      if (triangulateJointNear(cameras, observations, options, from, max_length, joint, sides)) {
        ++estimate.bone_corrections;
      } else {
        ++estimate.implausible_bones;
        trusted[child] = false;
      }
    }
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
