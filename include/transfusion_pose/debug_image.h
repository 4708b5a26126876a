// Debug images of one view for a person looking at the pipeline (rqt_image_view, rviz): the
// crop box, the 2D skeleton and a label on the original image; the heatmap peaks blended over the
// crop the network saw. ROS-free (the pair nodelet publishes them lazily).
#pragma once

#include <opencv2/core.hpp>
#include <string>

#include "transfusion_pose/network.h"
#include "transfusion_pose/pipeline.h"

namespace transfusion_pose {

// BGR copy of `image` with the crop (green), limbs (blue) and valid joints (red), `label` on top.
cv::Mat drawView(const cv::Mat& image, const ViewOutput& view, const std::string& label);

// The crop (meta.image_size square) blended 50/50 with a JET map of the maximum over the H36M
// joints' heatmaps (0..1). Empty when `view` holds no heatmaps of `meta`'s size.
cv::Mat drawHeatmaps(const cv::Mat& image, const ViewOutput& view, const NetworkMetadata& meta);

}  // namespace transfusion_pose
