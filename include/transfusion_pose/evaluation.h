// Accuracy of a pose file against ground truth, as the official evaluation: MPJPE in mm in the
// world frame without alignment (mean over frames of the per-frame joint mean), and the 2D joint
// detection rate (JDR: a joint counts when within threshold original pixels of the truth, rate per
// joint over all views and frames, then averaged over joints).
#pragma once

#include <array>
#include <string>

#include "transfusion_pose/pose_file.h"
#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

// Reference rule (official MultiViewH36M.evaluate): 0.5 * image_size / 10 original pixels, i.e.
// 12.8 px for the 256-px network, whatever the crop side.
double jdrThreshold(int network_image_size);

// The JDR radius of this project's summaries and tables (original pixels): the reference rule at
// the 128-px input of the models shipped up to session 38, kept for every model, so that models
// of another input size are scored at the same radius (the rule would widen it with the input).
inline constexpr double kJdrRadiusPx = 6.4;

struct Evaluation {
  int frames = 0;            // predicted frames with ground truth
  int unmatched_frames = 0;  // predicted frames without ground truth (ignored)
  int missing_joints = 0;    // predicted joints not triangulated (left out of MPJPE)
  double mpjpe_mm = 0;       // NaN when nothing was triangulated
  std::array<double, kNumJoints> mpjpe_per_joint_mm{};
  int occluded_frames = 0;       // frames where some joint is not visible in some view
  double mpjpe_occluded_mm = 0;  // MPJPE over those frames (NaN when none)
  double jdr_threshold_px = 0;
  int jdr_views = 0;  // view records compared
  double jdr = 0;     // in [0, 1]
  std::array<double, kNumJoints> jdr_per_joint{};
  double jdr_visible = 0;  // JDR over visible ground-truth joints only
};

// Joints are matched by name when both files list joint_names. Throws std::runtime_error when the
// files cannot be matched (unknown joint names, wrong joint counts).
Evaluation evaluate(const PoseFile& prediction, const PoseFile& ground_truth,
                    double jdr_threshold_px);

// One JSON line (keys as the struct fields, per-joint values keyed by joint name; NaN -> null).
std::string toJsonLine(const Evaluation& evaluation);

}  // namespace transfusion_pose
