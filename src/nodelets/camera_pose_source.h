// CameraPoseSource: a camera's world pose at an image stamp, from TF (world <- the image's optical
// frame) when TF is used, else, or when TF has no answer, the rig file's pose. The fallback is
// warned once per camera and counted, so a missing static TF is visible but never stops the graph.
// Shared by the pair and triangulation nodelets.
#pragma once

#include <ros/ros.h>
#include <tf2_ros/buffer.h>

#include <atomic>
#include <memory>
#include <string>
#include <vector>

#include "ros_conversions.h"
#include "transfusion_pose/rig.h"

namespace transfusion_pose {

class CameraPoseSource {
 public:
  // buffer == nullptr: rig poses only. `wait`: how long the first lookup per camera may block
  // (later lookups never wait once TF has missed for that camera).
  CameraPoseSource(const Rig& rig, std::string rig_path, tf2_ros::Buffer* buffer, double wait,
                   std::string logger)
      : rig_(rig),
        rig_path_(std::move(rig_path)),
        buffer_(buffer),
        wait_(wait),
        logger_(std::move(logger)),
        state_(rig.cameras.size()) {}

  Eigen::Isometry3d worldTcam(int camera, const std::string& frame, const ros::Time& stamp) {
    const RigCamera& rc = rig_.cameras.at(static_cast<size_t>(camera));
    State& state = state_[static_cast<size_t>(camera)];
    if (buffer_) {
      try {
        const ros::Duration timeout(state.missing > 0 ? 0.0 : wait_);
        return toIsometry(buffer_->lookupTransform(rig_.world_frame, frame, stamp, timeout));
      } catch (const tf2::TransformException& e) {
        ++state.missing;
        if (!state.warned.exchange(true))
          ROS_WARN_NAMED(logger_,
                         "no TF %s <- %s at the image stamp (%s); using the pose of %s "
                         "for camera %s",
                         rig_.world_frame.c_str(), frame.c_str(), e.what(), rig_path_.c_str(),
                         rc.name.c_str());
      }
    }
    return rc.world_T_cam;
  }

  uint64_t missing(int camera) const { return state_.at(static_cast<size_t>(camera)).missing; }
  void resetCounters() {
    for (State& s : state_) s.missing = 0;
  }

 private:
  struct State {
    std::atomic<uint64_t> missing{0};
    std::atomic<bool> warned{false};
  };
  const Rig& rig_;
  std::string rig_path_;
  tf2_ros::Buffer* buffer_;
  double wait_;
  std::string logger_;
  std::vector<State> state_;
};

}  // namespace transfusion_pose
