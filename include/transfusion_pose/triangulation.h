// Multi-view triangulation of the 2D joints: the official confidence-threshold view rule with the
// official DLT, or (the default) confidence weighting with the weighted ray midpoint, outlier-view
// rejection by reprojection error, and a bone-length check that re-selects the views of a joint
// left metres from its parent. The midpoint measures each view's miss in metres beside its ray,
// which for crops scaled to the person (crop side ~ focal / depth) is the network's error in crop
// pixels times one common factor: the least-squares point of the network's own error model. The
// unnormalised DLT weights views by their pixel coordinates and depth instead, and lets a wrong
// close-up view pull the point (measured: tools/triangulate_poses, README).
// Reprojection errors are judged relative to each view's crop side (the person's size in that
// view, the scale at which the network errs), not in pixels: one threshold then holds for every
// camera resolution and distance.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "transfusion_pose/camera_model.h"
#include "transfusion_pose/heatmap_decoding.h"

namespace transfusion_pose {

struct TriangulationOptions {
  enum class ViewRule {
    kOfficial,  // views with conf > 0.85, threshold stepping down 0.05 until >= 2 views; equal
                // weights
    kWeighted   // every view with conf >= min_confidence, the ray midpoint weighted by conf^2
  };
  ViewRule rule = ViewRule::kWeighted;
  double official_threshold = 0.85;
  double official_step = 0.05;
  double min_confidence = 0.05;
  // After a first solve, drop the view of the largest relative reprojection error while that
  // exceeds this fraction of its crop side and more than min_views remain. <= 0 disables
  // rejection.
  double max_reprojection_fraction = 0.05;
  int min_views = 2;
  // Check each view's left/right labels against the other views first (left_right.h).
  bool left_right_check = true;
  // A joint further from its parent than this times the limb's nominal length (skeleton.h) is
  // solved again from the subset of its views that gives a plausible bone (triangulateJointNear).
  // Two wrong views always meet somewhere: reprojection error cannot reject them, bone length
  // can. <= 0 disables the check.
  double max_bone_ratio = 1.5;
};

// "weighted" / "official", as the ~view_rule parameter names them. parseViewRule
// throws std::invalid_argument naming view_rule for any other name.
TriangulationOptions::ViewRule parseViewRule(const std::string& name);
const char* viewRuleName(TriangulationOptions::ViewRule rule);

// The inlier radius of the bone-length re-selection and the truncation of the left/right check
// (fractions of a crop side) when max_reprojection_fraction is off.
constexpr double kFallbackReprojectionFraction = 0.05;

struct View2D {
  const CameraModel* camera = nullptr;
  std::vector<Joint2D> joints;  // kNumJoints, distorted pixels
  double crop_side = 0.0;       // side of the square crop the network saw (px); <= 0: the width
};

// A view's crop side in pixels: crop_side, or the camera's image width when it is not positive
// (a full-frame crop).
double cropSide(const View2D& view);

struct TriangulatedJoint {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // world, metres
  float confidence = 0.f;                              // mean confidence of the views used
  int num_views = 0;
  double reprojection_error = 0.0;  // mean over the views used, pixels
  std::vector<int> views;           // indices (into the cameras/views) of the views used
  bool valid = false;
};

struct Skeleton3DEstimate {
  std::vector<TriangulatedJoint> joints;  // kNumJoints
  int left_right_exchanges = 0;           // (view, pair) labels the left/right check exchanged
  int bone_corrections = 0;   // joints the bone-length check solved again from other views
  int implausible_bones = 0;  // joints it left too far from their parent: no view subset fits
  Eigen::Vector3d root = Eigen::Vector3d::Zero();
  bool valid = false;  // root joint valid
};

// Whether a view's joint may take part: finite and valid with a positive confidence, and under
// the weighted rule at least min_confidence (the official rule then picks by its own threshold).
bool jointQualifies(const Joint2D& joint, const TriangulationOptions& options);

// A view's weight in the weighted rule's ray midpoint: the squared confidence, the weight the
// DLT's confidence-weighted rows gave each view's squares.
inline double rayWeight(double confidence) { return confidence * confidence; }

// Plain (weighted) DLT on undistorted pixels. Needs >= 2 projections; throws std::invalid_argument.
// The official rule's solver (pymvg find3d).
Eigen::Vector3d triangulateDlt(const std::vector<Eigen::Matrix<double, 3, 4>>& projections,
                               const std::vector<Eigen::Vector2d>& undistorted_pixels,
                               const std::vector<double>& weights);

// The point nearest the rays (centres, unit directions) in weighted least squares: the minimum of
// sum_i w_i |(I - d_i d_i^T)(X - c_i)|^2. Needs >= 2 rays with positive weight (throws
// std::invalid_argument); NaN when they are parallel. The weighted rule's solver, with w =
// rayWeight(confidence).
Eigen::Vector3d triangulateMidpoint(const std::vector<Eigen::Vector3d>& centres,
                                    const std::vector<Eigen::Vector3d>& directions,
                                    const std::vector<double>& weights);

// One joint seen by several cameras (distorted pixels); crop_sides (px, one per camera, or empty:
// the image widths) scale the reprojection errors. Returns valid=false when fewer than
// min_views views qualify.
TriangulatedJoint triangulateJoint(const std::vector<const CameraModel*>& cameras,
                                   const std::vector<Joint2D>& observations,
                                   const TriangulationOptions& options,
                                   const std::vector<double>& crop_sides = {});

// A joint whose bone to its triangulated parent is longer than max_length, solved again: every
// pair of its qualifying views seeds a solution that takes in the other views reprojecting within
// max_reprojection_fraction of their crop side (kFallbackReprojectionFraction when that is off);
// among the solutions with a bone of at most max_length, the one with the most views wins, then
// the least mean reprojection error. Returns false and leaves `joint` unchanged when no pair gives
// a plausible bone.
bool triangulateJointNear(const std::vector<const CameraModel*>& cameras,
                          const std::vector<Joint2D>& observations,
                          const TriangulationOptions& options, const Eigen::Vector3d& parent,
                          double max_length, TriangulatedJoint& joint,
                          const std::vector<double>& crop_sides = {});

// All joints, then the bone-length check from the root outwards (a joint is checked against its
// parent only when the parent passed). Throws std::invalid_argument for fewer than 2 views, null
// cameras or wrong joint counts.
Skeleton3DEstimate triangulateSkeleton(const std::vector<View2D>& views,
                                       const TriangulationOptions& options);

// The triangulation step over every view that has 2D joints. Unlike triangulateSkeleton it never
// throws for fewer than two views: it returns an invalid skeleton. The root falls back to the hip
// midpoint when the root joint itself could not be triangulated.
Skeleton3DEstimate triangulateViews(const std::vector<View2D>& views,
                                    const TriangulationOptions& options);

// REP-155 body frame of a skeleton: origin at the hip midpoint (the root joint when a hip is
// missing), z up along root -> neck, x forward (out of the chest), y to the body's left. Falls back
// to the world axes when the hips/neck are missing or degenerate.
Eigen::Isometry3d bodyPose(const Skeleton3DEstimate& skeleton);

}  // namespace transfusion_pose
