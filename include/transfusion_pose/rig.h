// The rig file: cameras (topics, frames, intrinsics, world_T_optical poses) and fusion pairs.
#pragma once

#include <Eigen/Geometry>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "transfusion_pose/camera_model.h"

namespace transfusion_pose {

// Plausibility bounds of a rig file, the same in rig.py (test/data/rigs/errors.yaml pins both):
// finite values beyond them are typos or unit errors (mm for m), and fail at load time rather than
// as a 100 GB allocation or a NaN pose later.
struct RigLimits {
  static constexpr int kMaxImageSide = 32768;      // px
  static constexpr double kMaxFocalPx = 1e6;       // px
  static constexpr double kMaxDistortion = 1e3;    // |coefficient|
  static constexpr double kMaxTranslationM = 1e4;  // m from the world origin
};

// Errors name the file, the camera and the key.
class RigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct RigCamera {
  std::string name, image_topic, camera_info_topic, frame_id;
  CameraIntrinsics intrinsics;
  Eigen::Isometry3d world_T_cam = Eigen::Isometry3d::Identity();
  CameraModel model() const { return CameraModel(intrinsics, world_T_cam, name); }
};

struct Rig {
  std::string world_frame = "world";
  std::vector<RigCamera> cameras;
  std::vector<std::pair<std::string, std::string>> pairs;
  std::string source;  // the file it was loaded from, for error messages ("" when built in code)
  int index(const std::string& camera_name) const;                // -1 when absent
  const RigCamera& camera(const std::string& camera_name) const;  // throws RigError
};

// Parses and validates a rig YAML (format in README). Intrinsics are a camera_calibration_parsers
// YAML path relative to the rig file or a camera_info_manager URL (resolveCalibrationUrl), or
// inline with the same keys.
Rig loadRig(const std::string& path);
// A camera_info_manager URL or a plain path -> the file path: ${NAME} -> camera_name,
// ${ROS_HOME} -> $ROS_HOME (else ~/.ros), file:///abs/path, package://PKG/rest (PKG found on
// ROS_PACKAGE_PATH by its package.xml, as rospack does; the core stays ROS-free), a relative path
// against base_dir. Throws RigError for another scheme or a package that is not found.
std::string resolveCalibrationUrl(const std::string& url, const std::string& base_dir,
                                  const std::string& camera_name);
// Parses a camera_calibration_parsers YAML file into intrinsics (throws RigError naming the file).
CameraIntrinsics loadCalibrationYaml(const std::string& path);

}  // namespace transfusion_pose
