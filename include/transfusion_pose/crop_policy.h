// Which square each view's network input is cut from: an external person ROI when one is fresh,
// else the last 3D root (triangulated, or found by the person localiser when there was none)
// projected with the reference box rule, else the full-frame square (at start without a
// localiser, and once the track is older than track_timeout).
#pragma once

#include <Eigen/Core>
#include <map>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "transfusion_pose/camera_model.h"
#include "transfusion_pose/crop.h"

namespace transfusion_pose {

enum class CropSource { kFullFrame, kFeedback, kRoi, kGroundTruth, kLocaliser };
std::string toString(CropSource source);

struct CropPolicyOptions {
  double track_timeout = 1.0;  // s: feedback older (or newer, after a time jump) than this is stale
  double roi_timeout = 0.5;    // s: same for external ROIs
  double roi_scale = 1.0;      // square side = roi_scale * max(roi width, roi height)
  double min_side = 16.0;      // px: smaller boxes are treated as broken and ignored
};

// Not thread-safe; the pair nodelet guards it with its own mutex.
class CropPolicy {
 public:
  // Throws std::invalid_argument naming the option for non-positive timeouts/scale.
  explicit CropPolicy(const CropPolicyOptions& options = {});
  const CropPolicyOptions& options() const { return options_; }
  // New timeouts / scale from the next choose() on (the track and ROIs are kept); throws like the
  // constructor and then keeps the old options.
  void setOptions(const CropPolicyOptions& options);

  // Times are seconds on any one clock (ROS stamps live, frame indices offline).
  // origin: kFeedback for a triangulated root, kLocaliser for one from the person localiser
  // (reported by choose() until the next root).
  void setRoot(const Eigen::Vector3d& root_world, double time,
               CropSource origin = CropSource::kFeedback);
  void setRoi(const std::string& camera_name, const cv::Rect2d& roi, double time);
  void reset();      // forget the track and all ROIs (bag loop, time jump)
  void clearRoot();  // forget the track only (the localiser found nobody)
  // An external ROI of `camera` fresh enough for `time` (the ROI rule applies).
  bool hasRoi(const std::string& camera_name, double time) const;

  // The person localiser's turn at `time`: when there is no fresh track, or `confirm_period`
  // (same clock; <= 0: never) has passed since `last_run`; never while every one of `cameras`
  // has a fresh ROI.
  bool localiserDue(const std::vector<std::string>& cameras, double time, double last_run,
                    double confirm_period) const;
  // Its answer: nullptr (nobody) ends the track; a root with no track, or farther than
  // `merge_distance` (m) from it, (re)seeds it. Returns true when it seeded.
  bool applyLocaliser(const Eigen::Vector3d* root, double time, double merge_distance);
  bool hasRoot() const { return has_root_; }
  // A root fresh enough for `time` (within track_timeout): when false, the localiser should run.
  bool tracking(double time) const;
  const Eigen::Vector3d& root() const { return root_; }

  // The crop for `camera` at `time`; `source` (optional) says which rule chose it.
  Crop choose(const CameraModel& camera, int size, double time, CropSource* source = nullptr) const;

  // A crop is usable when it is finite, at least min_side, and overlaps the image.
  bool usable(const Crop& crop, int width, int height) const;

 private:
  struct StampedRoi {
    cv::Rect2d roi;
    double time = 0;
  };
  CropPolicyOptions options_;
  bool has_root_ = false;
  Eigen::Vector3d root_ = Eigen::Vector3d::Zero();
  double root_time_ = 0;
  CropSource root_origin_ = CropSource::kFeedback;
  std::map<std::string, StampedRoi> rois_;
};

}  // namespace transfusion_pose
