// The paper's epipolar field S' = (1 - |n . d|)^gamma between the token rays of two views: n is the
// normal of the plane through both camera centres and a ray of view a, d a ray of view b. It is the
// target of the GPE loss and a plot/test aid.
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace transfusion_pose {

// rays_*: L x 3 CV_32FC1 unit directions in the world frame. Returns La x Lb, clamped below at 1e-5
// as the official code does. Throws std::invalid_argument for coincident centres or bad shapes.
Eigen::MatrixXf epipolarField(const cv::Mat& rays_a, const Eigen::Vector3d& centre_a,
                              const cv::Mat& rays_b, const Eigen::Vector3d& centre_b,
                              double gamma = 10.0);

}  // namespace transfusion_pose
