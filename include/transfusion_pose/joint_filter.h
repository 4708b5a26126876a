// Temporal filter of one person's triangulated skeleton: a causal constant-velocity Kalman filter
// per joint (measurement noise from the triangulation's number of views and reprojection error,
// chi-square outlier gate, re-initialisation after repeated rejections), short gaps bridged by
// prediction, and a soft bone-length constraint towards a running median of each limb's length.
// Used by the triangulation nodelet and offline_pipeline; no ROS.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <deque>
#include <string>
#include <vector>

#include "transfusion_pose/triangulation.h"

namespace transfusion_pose {

// Per-joint status of a filtered skeleton; the values are those of Skeleton3D.msg's constants.
enum class JointStatus : uint8_t {
  kMissing = 0,    // no position (never seen, or not seen for longer than max_prediction)
  kMeasured = 1,   // filtered from this instant's triangulation
  kPredicted = 2,  // no accepted measurement this instant (missing or gated out): prediction
};

// Every default lives here (the nodelet's ~filter_* parameters and offline_pipeline's --filter-*
// flags read jointFilterParameters()). Measured on the walking sequences of
// scripts/evaluate_joint_filter.py (README, "Temporal filter").
struct JointFilterOptions {
  bool enabled = true;
  // m: standard deviation of a joint triangulated from 2 views with no reprojection error; it
  // shrinks with sqrt(2 / views) and grows with (1 + reprojection_error / reprojection_scale).
  // Twice the shipped model's (0.017 m per axis, RMS, on the H36M S9 walking sequence): as low an
  // MPJPE there as the model's own value with process noise 3, and at 5 Hz the gate keeps a
  // swinging ankle (0.15, set for the 150-mm model of 2026-12-15, doubled the MPJPE; README).
  double measurement_noise = 0.03;
  double reprojection_scale = 10.0;  // px
  // m^2/s^3: spectral density of the white acceleration of the constant-velocity model.
  double process_noise = 10.0;
  double initial_velocity = 1.5;  // m/s: standard deviation of a new track's (unknown) velocity
  // Squared Mahalanobis distance (3 degrees of freedom) above which a measurement is rejected
  // as an outlier (16.27: chi-square 99.9 %).
  double gate = 16.27;
  // Consecutive rejections after which the joint is re-initialised at the measurement, so a
  // wrong track (e.g. a left/right swap) is not kept forever.
  int max_rejections = 3;
  // s: a joint without an accepted measurement is predicted for up to this long, then missing.
  double max_prediction = 0.35;
  // s: while predicted, a joint's velocity relative to the root decays with this time constant,
  // so a lost limb moves with the body (0: its own constant velocity; the root keeps its own).
  double prediction_time_constant = 0.02;
  // s: a forward stamp jump larger than this (or any backward one) resets the filter.
  double max_time_jump = 1.0;
  // 0..1: fraction of a bone's deviation from its estimated length removed per pass (0: off).
  double bone_stiffness = 0.8;
  int bone_window = 100;     // measured lengths kept per bone for the running median
  int bone_min_samples = 5;  // lengths needed before a bone is constrained
};

// The numeric options by name (the field names above), for the ROS / command-line adapters.
struct JointFilterParameter {
  const char* name;
  double* real = nullptr;  // exactly one of real / integer is set
  int* integer = nullptr;
};
std::vector<JointFilterParameter> jointFilterParameters(JointFilterOptions& options);

// "" when the options are usable, else "<field name>: <problem>".
std::string jointFilterOptionsProblem(const JointFilterOptions& options);

struct FilteredSkeleton {
  // Positions filtered/predicted; valid = status != kMissing; confidence, num_views and
  // reprojection_error are this instant's triangulation (0 when not triangulated). root as in
  // triangulateViews (root joint, else hip midpoint), valid when one of those is.
  Skeleton3DEstimate skeleton;
  std::vector<JointStatus> status;  // kNumJoints
  bool reset = false;               // the filter was reset before this instant (time jump)
};

// The measurement as a disabled filter passes it: kMeasured where triangulated, else kMissing.
// Throws std::invalid_argument unless it has kNumJoints joints.
FilteredSkeleton unfiltered(const Skeleton3DEstimate& measured);

class JointFilter {
 public:
  // Throws std::invalid_argument with jointFilterOptionsProblem's text for bad options.
  explicit JointFilter(const JointFilterOptions& options = {});

  // One instant (stamp in seconds, increasing). With enabled = false: unfiltered(measured).
  FilteredSkeleton update(double stamp, const Skeleton3DEstimate& measured);
  // Forgets every track and bone length (bag loop, time jump).
  void reset();

  const JointFilterOptions& options() const { return options_; }
  // Current estimate of a limb's length (index into limbs()), 0 while unknown.
  double boneLength(size_t limb) const;
  uint64_t resets() const { return resets_; }
  uint64_t rejections() const { return rejections_; }

 private:
  struct Track {
    bool active = false;
    Eigen::Vector3d position = Eigen::Vector3d::Zero(), velocity = Eigen::Vector3d::Zero();
    Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();  // per axis (isotropic noise)
    double last_measured = 0;                              // stamp of the last accepted one
    int rejected_in_a_row = 0;
  };
  double measurementVariance(const TriangulatedJoint& joint) const;
  void initialise(Track& track, const Eigen::Vector3d& z, double variance, double stamp) const;
  void constrainBones(std::vector<Eigen::Vector3d>& positions,
                      const std::vector<JointStatus>& status) const;

  JointFilterOptions options_;
  std::vector<Track> tracks_;
  std::vector<std::deque<double>> bone_samples_;
  std::vector<double> bone_lengths_;
  bool has_stamp_ = false;
  double last_stamp_ = 0;
  uint64_t resets_ = 0, rejections_ = 0;
};

}  // namespace transfusion_pose
