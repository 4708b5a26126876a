// ViewPublisher: one camera's outputs of the pair nodelet: <camera>/keypoints (header = the input
// image's) and the debug and heatmap images, drawn only while someone subscribes.
#pragma once

#include <image_transport/image_transport.h>
#include <ros/ros.h>
#include <sensor_msgs/Image.h>

#include <opencv2/core.hpp>
#include <string>

#include "transfusion_pose/network.h"
#include "transfusion_pose/pipeline.h"

namespace transfusion_pose {

class ViewPublisher {
 public:
  ViewPublisher(ros::NodeHandle& nh, image_transport::ImageTransport& it, std::string camera);

  bool wantsHeatmaps() const { return heatmap_.getNumSubscribers() > 0; }
  // The keypoints found in `image` (its header and size).
  void publish(const sensor_msgs::Image& image, const ViewOutput& out);
  // Nobody in view (the localiser): every joint invalid, no crop.
  void publishNobody(const sensor_msgs::Image& image);
  // Lazily: nothing is drawn without a subscriber.
  void publishImages(const std_msgs::Header& header, const cv::Mat& image, const ViewOutput& out,
                     const std::string& label, const NetworkMetadata& meta);

 private:
  std::string camera_;
  ros::Publisher keypoints_;
  image_transport::Publisher debug_, heatmap_;
};

}  // namespace transfusion_pose
