// Input of the geometry positional encoding (GPE): one unit ray per transformer token, through the
// token's cell centre in the crop, mapped back to the original image and out of the camera.
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "transfusion_pose/camera_model.h"
#include "transfusion_pose/crop.h"

namespace transfusion_pose {

// world: the official frame (ties a model to one rig's world frame). pair: pair-canonical frame
// (x along the baseline C_a->C_b, z the mean optical axis orthogonalised to x, y = z x x) so a
// model does not depend on where a rig's world frame is. none: rays unused by the model.
enum class GpeFrame { kWorld, kPair, kNone };
GpeFrame parseGpeFrame(const std::string& name);  // throws std::invalid_argument
std::string toString(GpeFrame frame);

// Crop pixels stride*j + stride/2 - 0.5 of the (size/stride)^2 tokens, x fastest (row-major
// tokens).
std::vector<Eigen::Vector2d> tokenGrid(int size, int stride);

// Rotation world -> pair frame. Throws std::invalid_argument for coincident camera centres.
Eigen::Matrix3d pairFrame(const CameraModel& a, const CameraModel& b);

// Unit rays (pinhole K only, no distortion, as the official code) of every token of the crop,
// rotated by world_to_frame (identity for the world frame). out: L x 3 CV_32FC1, reallocated only
// when needed.
void cropRays(const CameraModel& camera, const Crop& crop, int stride,
              const Eigen::Matrix3d& world_to_frame, cv::Mat& out);

// Bit-compatible official path (world frame, millimetres): float32 point at camera depth 1 mm minus
// the float32 centre, normalised in float32 (official lib/dataset/joints_dataset.py __getitem__
// rays: a point at depth 1 mm minus the float32 camera centre).
void cropRaysOfficial(const CameraModel& camera, const Crop& crop, int stride, cv::Mat& out);

}  // namespace transfusion_pose
