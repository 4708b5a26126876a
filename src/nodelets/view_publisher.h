// ViewPublisher: one camera's outputs of the pair nodelet: <camera>/keypoints (header = the input
// image's; the nodelet sends them per instant, InstantOutbox) and the debug and heatmap images,
// drawn only while someone subscribes.
#pragma once

#include <image_transport/image_transport.h>
#include <ros/ros.h>
#include <sensor_msgs/Image.h>

#include <opencv2/core.hpp>
#include <string>

#include "transfusion_pose/Keypoints2D.h"
#include "transfusion_pose/network.h"
#include "transfusion_pose/pipeline.h"

namespace transfusion_pose {

class ViewPublisher {
 public:
  ViewPublisher(ros::NodeHandle& nh, image_transport::ImageTransport& it, std::string camera);

  bool wantsHeatmaps() const { return heatmap_.getNumSubscribers() > 0; }
  // The keypoints found in `image` (its header and size), to send().
  Keypoints2D keypoints(const sensor_msgs::Image& image, const ViewOutput& out) const;
  // Nobody in view (the localiser): every joint invalid, no crop.
  Keypoints2D nobody(const sensor_msgs::Image& image) const;
  void send(const Keypoints2D& keypoints) { keypoints_.publish(keypoints); }
  // Lazily: nothing is drawn without a subscriber.
  void publishImages(const std_msgs::Header& header, const cv::Mat& image, const ViewOutput& out,
                     const std::string& label, const NetworkMetadata& meta);

 private:
  std::string camera_;
  ros::Publisher keypoints_;
  image_transport::Publisher debug_, heatmap_;
};

}  // namespace transfusion_pose
