#include "transfusion_pose/crop.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>

namespace transfusion_pose {
namespace {

// The official code measures boxes in units of 200 px ("scale").
constexpr double kPixelsPerScaleUnit = 200.0;
// H36M-Toolbox box around the root joint, camera x/y offsets in metres at the root depth.
constexpr double kBoxLeft = -1.0, kBoxTop = -0.9, kBoxRight = 1.0, kBoxBottom = 1.1;

// The official get_affine_transform(center, scale, rot=0, (size, size)) point triples: centre,
// half a side above it, and the right-angle corner; float32 as in the original, which makes the
// matrix differ from the closed form by ~3e-5 px (kept on purpose for bit compatibility).
void pointTriples(const Eigen::Vector2d& centre, double scale, int size, cv::Point2f src[3],
                  cv::Point2f dst[3]) {
  const double half_src = scale * kPixelsPerScaleUnit * 0.5;
  const float half_dst = static_cast<float>(size * 0.5);
  src[0] = cv::Point2f(static_cast<float>(centre.x()), static_cast<float>(centre.y()));
  src[1] = cv::Point2f(static_cast<float>(centre.x()), static_cast<float>(centre.y() - half_src));
  // get_3rd_point(a, b) = b + (-(a - b).y, (a - b).x), evaluated in float32.
  const cv::Point2f d = src[0] - src[1];
  src[2] = src[1] + cv::Point2f(-d.y, d.x);
  dst[0] = cv::Point2f(half_dst, half_dst);
  dst[1] = cv::Point2f(half_dst, 0.f);
  const cv::Point2f e = dst[0] - dst[1];
  dst[2] = dst[1] + cv::Point2f(-e.y, e.x);
}

cv::Matx23d toMatx(const cv::Mat& m) {
  cv::Matx23d out;
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 3; ++c) out(r, c) = m.at<double>(r, c);
  return out;
}

Eigen::Vector2d apply(const cv::Matx23d& m, const Eigen::Vector2d& p) {
  return {m(0, 0) * p.x() + m(0, 1) * p.y() + m(0, 2), m(1, 0) * p.x() + m(1, 1) * p.y() + m(1, 2)};
}

}  // namespace

Crop::Crop(const Eigen::Vector2d& centre, double side, int size)
    : centre_(centre), side_(side), size_(size) {
  if (!centre.allFinite()) throw std::invalid_argument("Crop: centre must be finite");
  if (!std::isfinite(side) || side <= 0)
    throw std::invalid_argument("Crop: side must be a positive number of pixels, got " +
                                std::to_string(side));
  if (size <= 0)
    throw std::invalid_argument("Crop: size must be positive, got " + std::to_string(size));
}

Crop Crop::fromRoot(const CameraModel& camera, const Eigen::Vector3d& root_world, int size) {
  if (!root_world.allFinite())
    throw std::invalid_argument("Crop::fromRoot: root for camera '" + camera.name() +
                                "' must be finite");
  const Eigen::Vector3d root = camera.toCamera(root_world);
  if (!(root.z() > 0))
    throw std::invalid_argument("Crop::fromRoot: root is behind camera '" + camera.name() +
                                "' (depth " + std::to_string(root.z()) + " m)");
  // Pinhole (fx, fy, cx, cy) only, as the official box: no distortion, no skew.
  const Eigen::Matrix3d& K = camera.K();
  const auto u = [&](double x) { return K(0, 0) * x / root.z() + K(0, 2); };
  const auto v = [&](double y) { return K(1, 1) * y / root.z() + K(1, 2); };
  const double u0 = u(root.x() + kBoxLeft), u1 = u(root.x() + kBoxRight);
  const double v0 = v(root.y() + kBoxTop), v1 = v(root.y() + kBoxBottom);
  return Crop(Eigen::Vector2d(0.5 * (u0 + u1), 0.5 * (v0 + v1)), u1 - u0, size);
}

Crop Crop::fullFrame(int width, int height, int size) {
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("Crop::fullFrame: width and height must be positive, got " +
                                std::to_string(width) + "x" + std::to_string(height));
  // Same corner convention as the official box: crop pixel 0 is the box's left/top edge.
  return Crop(Eigen::Vector2d(0.5 * width, 0.5 * height), std::max(width, height), size);
}

cv::Rect2d Crop::box() const {
  return cv::Rect2d(centre_.x() - 0.5 * side_, centre_.y() - 0.5 * side_, side_, side_);
}

cv::Matx23d Crop::affine() const {
  cv::Point2f src[3], dst[3];
  pointTriples(centre_, scale(), size_, src, dst);
  return toMatx(cv::getAffineTransform(src, dst));
}

cv::Matx23d Crop::inverseAffine() const {
  cv::Point2f src[3], dst[3];
  pointTriples(centre_, scale(), size_, src, dst);
  return toMatx(cv::getAffineTransform(dst, src));
}

Eigen::Vector2d Crop::toCrop(const Eigen::Vector2d& image_px) const {
  return apply(affine(), image_px);
}

Eigen::Vector2d Crop::toImage(const Eigen::Vector2d& crop_px) const {
  return apply(inverseAffine(), crop_px);
}

void Crop::warp(const cv::Mat& image, cv::Mat& out) const {
  if (image.empty()) throw std::invalid_argument("Crop::warp: image is empty");
  cv::warpAffine(image, out, cv::Mat(affine()), cv::Size(size_, size_), cv::INTER_LINEAR,
                 cv::BORDER_CONSTANT, cv::Scalar::all(0));
}

}  // namespace transfusion_pose
