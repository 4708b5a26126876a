// CameraTfListener: fills a tf2 buffer from /tf and /tf_static like tf2_ros::TransformListener,
// except the frames the package publishes itself (body_<id>, <joint>_<id>, see isBodyFrameName):
// the nodelets only need camera poses, and hearing their own body frames back gave a flood of
// TF_OLD_DATA warnings after every time jump. Clears the buffer when ROS time goes back (bag
// loop), as tf2_ros's listener does.
#pragma once

#include <ros/ros.h>
#include <tf2_msgs/TFMessage.h>
#include <tf2_ros/buffer.h>

#include <atomic>
#include <mutex>
#include <string>

#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

class CameraTfListener {
 public:
  CameraTfListener(tf2_ros::Buffer& buffer, ros::NodeHandle& nh) : buffer_(buffer) {
    buffer_.setUsingDedicatedThread(true);  // the manager's threads fill it while others wait
    ros::NodeHandle root(nh, "/");
    tf_ = root.subscribe<tf2_msgs::TFMessage>(
        "tf", 100, [this](const tf2_msgs::TFMessageConstPtr& m) { insert(*m, false); });
    tf_static_ = root.subscribe<tf2_msgs::TFMessage>(
        "tf_static", 100, [this](const tf2_msgs::TFMessageConstPtr& m) { insert(*m, true); });
  }
  uint64_t ignoredOwnFrames() const { return ignored_; }

 private:
  void insert(const tf2_msgs::TFMessage& msg, bool is_static) {
    std::lock_guard<std::mutex> lock(mutex_);
    const ros::Time now = ros::Time::now();
    if (!last_now_.isZero() && now < last_now_ && !is_static) buffer_.clear();
    last_now_ = now;
    for (const auto& t : msg.transforms) {
      if (isBodyFrameName(t.child_frame_id)) {
        ++ignored_;
        continue;
      }
      try {
        buffer_.setTransform(t, "tf", is_static);
      } catch (const tf2::TransformException&) {
        // tf2 already says why (a NaN, an empty frame); one bad transform never stops the rest.
      }
    }
  }

  tf2_ros::Buffer& buffer_;
  ros::Subscriber tf_, tf_static_;
  std::mutex mutex_;
  ros::Time last_now_;
  std::atomic<uint64_t> ignored_{0};
};

}  // namespace transfusion_pose
