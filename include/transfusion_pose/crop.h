// The square person crop of the official pipeline: side = scale[0]*200 px around a centre, mapped
// to a size x size network input by the official affine (only scale[0] is used).
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "transfusion_pose/camera_model.h"

namespace transfusion_pose {

class Crop {
 public:
  Crop() = default;
  // Throws std::invalid_argument for a non-finite centre, side <= 0 or size <= 0.
  Crop(const Eigen::Vector2d& centre, double side, int size);

  // Reference box rule (H36M-Toolbox _infer_box, in metres): corners root+(-1.0,-0.9) and
  // root+(+1.0,+1.1) in camera x,y at the root's depth, pinhole-projected; centre = midpoint,
  // side = box width. No padding. Throws if the root is behind the camera.
  static Crop fromRoot(const CameraModel& camera, const Eigen::Vector3d& root_world, int size);
  // Square crop of side max(width, height) centred on the image (fallback before any tracking).
  static Crop fullFrame(int width, int height, int size);

  const Eigen::Vector2d& centre() const { return centre_; }
  double side() const { return side_; }
  double scale() const { return side_ / 200.0; }
  int size() const { return size_; }
  // Box in original pixels (x, y, w, h).
  cv::Rect2d box() const;

  // Image -> crop affine, computed like the official get_affine_transform (float32 points through
  // cv::getAffineTransform) so it matches to ~1e-5 px.
  cv::Matx23d affine() const;
  cv::Matx23d inverseAffine() const;
  Eigen::Vector2d toCrop(const Eigen::Vector2d& image_px) const;
  Eigen::Vector2d toImage(const Eigen::Vector2d& crop_px) const;
  // cv::warpAffine INTER_LINEAR, BORDER_CONSTANT 0, size x size, into out (reused).
  void warp(const cv::Mat& image, cv::Mat& out) const;

 private:
  Eigen::Vector2d centre_ = Eigen::Vector2d::Zero();
  double side_ = 200.0;
  int size_ = 256;
};

}  // namespace transfusion_pose
