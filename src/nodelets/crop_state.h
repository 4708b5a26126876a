// CropState: what the pair nodelet's threads share about crops, behind one lock: the crop policy
// (written by the ROI and skeleton callbacks, read by the worker per view) and the fusion options
// (read by the worker per set). dynamic_reconfigure retunes both under the same lock (mutex()),
// so a change takes effect between two views, never within one.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "pair_fusion_parameters.h"
#include "transfusion_pose/crop_policy.h"
#include "transfusion_pose/pipeline.h"

namespace transfusion_pose {

class CropState {
 public:
  // flip_refusal: flipTestRefusal() of the loaded model ("" when flip_test may be switched on).
  CropState(const CropPolicyOptions& crop, const PairFusionOptions& fusion,
            std::string flip_refusal = "")
      : policy_(crop), fusion_(fusion), flip_refusal_(std::move(flip_refusal)) {}

  std::mutex& mutex() { return mutex_; }

  void setRoi(const std::string& camera, const cv::Rect2d& roi, double time) {
    std::lock_guard<std::mutex> lock(mutex_);
    policy_.setRoi(camera, roi, time);
  }
  void setRoot(const Eigen::Vector3d& root, double time) {
    std::lock_guard<std::mutex> lock(mutex_);
    policy_.setRoot(root, time);
  }
  Crop choose(const CameraModel& camera, int size, double time, CropSource* rule) const {
    std::lock_guard<std::mutex> lock(mutex_);
    return policy_.choose(camera, size, time, rule);
  }
  PairFusionOptions fusion() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return fusion_;
  }
  bool localiserDue(const std::vector<std::string>& cameras, double time, double last_run,
                    double confirm_period) const {
    std::lock_guard<std::mutex> lock(mutex_);
    return policy_.localiserDue(cameras, time, last_run, confirm_period);
  }
  // The root being followed at `time`, if the track is fresh (the localiser confirms it).
  std::optional<Eigen::Vector3d> trackedRoot(double time) const {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!policy_.tracking(time)) return std::nullopt;
    return policy_.root();
  }
  bool applyLocaliser(const Eigen::Vector3d* root, double time, double merge_distance) {
    std::lock_guard<std::mutex> lock(mutex_);
    return policy_.applyLocaliser(root, time, merge_distance);
  }

  // A dynamic_reconfigure request; the caller (Reconfigure) holds mutex().
  void applyLocked(PairFusionConfig& request, const PairFusionConfig& in_force,
                   std::vector<Refusal>* refused) {
    applyConfig(request, in_force, fusion_, policy_, flip_refusal_, refused);
  }

 private:
  mutable std::mutex mutex_;
  CropPolicy policy_;
  PairFusionOptions fusion_;
  std::string flip_refusal_;
};

}  // namespace transfusion_pose
