// The JSON pose file offline_pipeline writes and the synthetic engine's ground truth uses:
// {"world_frame", "joint_names" (H36M 17), "frames": [{"id", "joints_3d" (metres), "confidence",
//  "num_views", "reprojection_error", "status",
//  "views": {"<camera>": {"joints_2d", "confidence", "visible", "crop": [x,y,w,h]}}}]}
// Optional keys may be absent (the ground truth has no confidences, predictions no "visible").
#pragma once

#include <Eigen/Core>
#include <map>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace transfusion_pose {

struct ViewRecord {
  std::vector<Eigen::Vector2d> joints_2d;  // original-image pixels
  std::vector<float> confidence;           // may be empty
  std::vector<bool> visible;               // may be empty (ground truth only)
  bool has_crop = false;
  cv::Rect2d crop;  // x, y, w, h in original pixels
};

struct FrameRecord {
  std::string id;                          // numbers in the file are read as their decimal text
  std::vector<Eigen::Vector3d> joints_3d;  // metres; NaN for null entries
  std::vector<float> confidence;           // may be empty
  std::vector<int> num_views;              // may be empty; 0 = joint not triangulated
  std::vector<float> reprojection_error;   // may be empty; px, mean over the views used
  std::vector<int> status;                 // may be empty; JointStatus (joint_filter.h) values
  std::map<std::string, ViewRecord> views;
};

struct PoseFile {
  std::string world_frame = "world";
  std::vector<std::string> joint_names;
  std::vector<FrameRecord> frames;
};

// Throws std::runtime_error naming the file and the offending key (frame id, camera).
PoseFile readPoseFile(const std::string& path);
PoseFile parsePoseFile(const std::string& json_text, const std::string& source);
void writePoseFile(const PoseFile& file, const std::string& path);
std::string formatPoseFile(const PoseFile& file);

}  // namespace transfusion_pose
