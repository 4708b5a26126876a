// ROS <-> core conversions shared by the nodelets: CameraInfo -> CameraIntrinsics, TF ->
// Isometry3d, Keypoints2D <-> Joint2D, Skeleton3DEstimate -> Skeleton3D. Header-only, ROS side
// only.
#pragma once

#include <geometry_msgs/Point.h>
#include <geometry_msgs/TransformStamped.h>
#include <ros/console.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/RegionOfInterest.h>
#include <tf2_eigen/tf2_eigen.h>

#include <cmath>
#include <string>
#include <vector>

#include "transfusion_pose/Keypoints2D.h"
#include "transfusion_pose/Skeleton3D.h"
#include "transfusion_pose/camera_model.h"
#include "transfusion_pose/crop.h"
#include "transfusion_pose/heatmap_decoding.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/skeleton.h"
#include "transfusion_pose/triangulation.h"

namespace transfusion_pose {

// Empty string when the CameraInfo is usable, else why not (uncalibrated cameras publish K = 0).
inline std::string cameraInfoProblem(const sensor_msgs::CameraInfo& info) {
  if (info.width == 0 || info.height == 0) return "image size is 0";
  if (!(info.K[0] > 0) || !(info.K[4] > 0) || info.K[8] != 1.0)
    return "K is not a calibrated camera matrix (fx, fy must be > 0, K[8] = 1)";
  for (double k : info.K)
    if (!std::isfinite(k)) return "K has non-finite entries";
  return "";
}

// Empty string when an image + camera_info of `camera` can be used together, else why not, naming
// the topic.
inline std::string viewInputProblem(const sensor_msgs::Image& image,
                                    const sensor_msgs::CameraInfo& info, const RigCamera& camera) {
  const std::string problem = cameraInfoProblem(info);
  if (!problem.empty())
    return camera.camera_info_topic + ": unusable camera_info (" + problem + ")";
  if (image.width != info.width || image.height != info.height)
    return camera.image_topic + ": image is " + std::to_string(image.width) + "x" +
           std::to_string(image.height) + " but " + camera.camera_info_topic + " says " +
           std::to_string(info.width) + "x" + std::to_string(info.height);
  return "";
}

// A skeleton whose root can steer the crops: the pelvis, or both hips, triangulated.
inline bool skeletonHasRoot(const Skeleton3D& msg) {
  const int rhip = jointIndex("rhip"), lhip = jointIndex("lhip");
  return msg.num_views.size() == static_cast<size_t>(kNumJoints) &&
         (msg.num_views[0] > 0 || (msg.num_views[rhip] > 0 && msg.num_views[lhip] > 0));
}

// Only the raw-image (K, D) part: the rectification R / P of stereo calibrations is not used, the
// 2D joints are found on the unrectified image.
inline CameraIntrinsics toIntrinsics(const sensor_msgs::CameraInfo& info) {
  CameraIntrinsics in;
  in.width = static_cast<int>(info.width);
  in.height = static_cast<int>(info.height);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) in.K(r, c) = info.K[3 * r + c];
  in.D = info.D;
  in.distortion_model = info.distortion_model;
  // All-zero coefficients are common with any model name: treat them as no distortion.
  bool all_zero = true;
  for (double d : in.D) all_zero = all_zero && d == 0.0;
  if (all_zero) {
    in.D.clear();
    in.distortion_model = "none";
  }
  return in;
}

inline Eigen::Isometry3d toIsometry(const geometry_msgs::TransformStamped& transform) {
  return tf2::transformToEigen(transform);
}

inline geometry_msgs::Point toPoint(const Eigen::Vector3d& p) {
  geometry_msgs::Point out;
  out.x = p.x();
  out.y = p.y();
  out.z = p.z();
  return out;
}

// The crop as a RegionOfInterest, clipped to the image (the message cannot hold negative offsets).
inline sensor_msgs::RegionOfInterest toRoi(const Crop& crop, int width, int height) {
  const cv::Rect2d box = crop.box();
  const double x0 = std::max(0.0, std::floor(box.x)), y0 = std::max(0.0, std::floor(box.y));
  const double x1 = std::min<double>(width, std::ceil(box.x + box.width));
  const double y1 = std::min<double>(height, std::ceil(box.y + box.height));
  sensor_msgs::RegionOfInterest roi;
  roi.x_offset = static_cast<uint32_t>(x0);
  roi.y_offset = static_cast<uint32_t>(y0);
  roi.width = static_cast<uint32_t>(std::max(0.0, x1 - x0));
  roi.height = static_cast<uint32_t>(std::max(0.0, y1 - y0));
  roi.do_rectify = false;
  return roi;
}

inline Keypoints2D toKeypoints(const std::vector<Joint2D>& joints, const Crop& crop,
                               const std::string& camera_name, int width, int height) {
  Keypoints2D msg;
  msg.camera_name = camera_name;
  msg.image_width = width;
  msg.image_height = height;
  for (const auto& name : jointNames()) msg.joint_names.push_back(name);
  for (const Joint2D& joint : joints) {
    msg.x.push_back(static_cast<float>(joint.x));
    msg.y.push_back(static_cast<float>(joint.y));
    msg.confidence.push_back(joint.confidence);
    msg.valid.push_back(joint.valid);
  }
  msg.crop = toRoi(crop, width, height);
  return msg;
}

// Empty string when the message holds kNumJoints joints in our order, else why not.
inline std::string keypointsProblem(const Keypoints2D& msg) {
  // A zero stamp is a driver that never set it; it would group with nothing and reset the rest.
  if (msg.header.stamp.isZero()) return "header.stamp is zero (unset?)";
  const size_t n = msg.x.size();
  if (n != static_cast<size_t>(kNumJoints))
    return "expected " + std::to_string(kNumJoints) + " joints, got " + std::to_string(n);
  if (msg.y.size() != n || msg.confidence.size() != n || msg.valid.size() != n)
    return "x, y, confidence and valid differ in length";
  for (size_t j = 0; j < n; ++j)  // a NaN would poison the DLT of every view of the instant
    if (msg.valid[j] &&
        !(std::isfinite(msg.x[j]) && std::isfinite(msg.y[j]) && std::isfinite(msg.confidence[j])))
      return "joint " + std::to_string(j) + " is valid but not finite";
  if (!msg.joint_names.empty()) {
    if (msg.joint_names.size() != n) return "joint_names has the wrong length";
    for (size_t j = 0; j < n; ++j)
      if (msg.joint_names[j] != jointNames()[j])
        return "joint " + std::to_string(j) + " is '" + msg.joint_names[j] + "', expected '" +
               jointNames()[j] + "'";
  }
  return "";
}

// Empty string when the keypoints were found on an image of the camera's size, else why not.
inline std::string keypointsSizeProblem(const Keypoints2D& msg, const CameraIntrinsics& in) {
  if (static_cast<int>(msg.image_width) == in.width &&
      static_cast<int>(msg.image_height) == in.height)
    return "";
  return "keypoints of a " + std::to_string(msg.image_width) + "x" +
         std::to_string(msg.image_height) + " image but the camera is " + std::to_string(in.width) +
         "x" + std::to_string(in.height);
}

inline std::vector<Joint2D> toJoints(const Keypoints2D& msg) {
  std::vector<Joint2D> joints(msg.x.size());
  for (size_t j = 0; j < joints.size(); ++j) {
    joints[j].x = msg.x[j];
    joints[j].y = msg.y[j];
    joints[j].confidence = msg.confidence[j];
    joints[j].valid = msg.valid[j];
    if (!joints[j].valid) joints[j].confidence = 0.f;  // never let an invalid joint vote
  }
  return joints;
}

inline Skeleton3D toSkeletonMsg(const Skeleton3DEstimate& skeleton, const std::string& body_id) {
  Skeleton3D msg;
  msg.body_id = body_id;
  for (const auto& name : jointNames()) msg.joint_names.push_back(name);
  for (const TriangulatedJoint& joint : skeleton.joints) {
    msg.positions.push_back(toPoint(joint.valid ? joint.position : Eigen::Vector3d::Zero()));
    msg.confidence.push_back(joint.valid ? joint.confidence : 0.f);
    msg.num_views.push_back(joint.valid ? static_cast<uint8_t>(joint.num_views) : 0);
    msg.reprojection_error.push_back(joint.valid ? static_cast<float>(joint.reprojection_error)
                                                 : 0.f);
  }
  msg.root = toPoint(skeleton.root);
  return msg;
}

// On a bag loop tf2_ros's TransformListener ("Detected jump back in time ... Clearing TF
// buffer", one per listener) and message_filters' ApproximateTime (logged under
// ros.transfusion_pose_sync, see pair_fusion_nodelet.cpp) warn several times per loop; the
// nodelets log their own reset once and count it in the diagnostics. Lowers those two loggers to
// ERROR for the process (the README says so).
inline void quietTimeJumpLoggers() {
  for (const char* name : {ROSCONSOLE_ROOT_LOGGER_NAME ".tf2_ros",
                           ROSCONSOLE_ROOT_LOGGER_NAME ".transfusion_pose_sync"})
    if (ros::console::set_logger_level(name, ros::console::levels::Error))
      ros::console::notifyLoggerLevelsChanged();
}

}  // namespace transfusion_pose
