// A calibrated camera: pinhole K with OpenCV distortion (plumb_bob, rational_polynomial) and its
// pose in the world. Built from the fields of a sensor_msgs/CameraInfo plus world_T_optical; the
// ROS adapter lives outside the core.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

namespace transfusion_pose {

// The subset of sensor_msgs/CameraInfo the geometry needs.
struct CameraIntrinsics {
  int width = 0;
  int height = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  std::vector<double> D;                       // plumb_bob: k1 k2 p1 p2 k3; rational_polynomial: 8
  std::string distortion_model = "plumb_bob";  // also accepts "" (no distortion) and "none"
};

class CameraModel {
 public:
  CameraModel() = default;
  // world_T_cam: pose of the optical frame in the world (REP-103 optical: z forward, x right, y
  // down). Throws std::invalid_argument naming the camera and the field for NaN/zero focal length,
  // bad image size, unknown distortion model or coefficient count, non-finite or non-rigid pose.
  CameraModel(const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& world_T_cam,
              const std::string& name = "camera");

  const std::string& name() const { return name_; }
  int width() const { return intrinsics_.width; }
  int height() const { return intrinsics_.height; }
  const CameraIntrinsics& intrinsics() const { return intrinsics_; }
  const Eigen::Matrix3d& K() const { return intrinsics_.K; }
  const Eigen::Matrix3d& R() const { return R_; }            // world -> camera
  const Eigen::Vector3d& centre() const { return centre_; }  // camera centre in world (metres)
  Eigen::Isometry3d worldTcam() const;

  Eigen::Vector3d toCamera(const Eigen::Vector3d& X_world) const;
  // Distorted pixel of a world point (same as cv::projectPoints). Both projections return NaN for
  // points on or behind the camera plane (camera z <= 0), which have no image.
  Eigen::Vector2d project(const Eigen::Vector3d& X_world) const;
  // Pinhole pixel without distortion.
  Eigen::Vector2d projectPinhole(const Eigen::Vector3d& X_world) const;
  // Distort / undistort in pixel space (undistorted pixels use the same K; same as
  // cv::undistortPoints with P = K).
  Eigen::Vector2d distortPixel(const Eigen::Vector2d& undistorted) const;
  Eigen::Vector2d undistortPixel(const Eigen::Vector2d& distorted) const;
  // Unit ray direction in the world frame through a pixel; undistort=false treats it as pinhole
  // (the official GPE does this).
  Eigen::Vector3d pixelToRay(const Eigen::Vector2d& pixel, bool undistort = true) const;
  // P = K [R | -R C].
  Eigen::Matrix<double, 3, 4> projectionMatrix() const;

 private:
  std::string name_;
  CameraIntrinsics intrinsics_;
  Eigen::Matrix3d R_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d centre_ = Eigen::Vector3d::Zero();
};

}  // namespace transfusion_pose
