#include "view_publisher.h"

#include <cv_bridge/cv_bridge.h>

#include <utility>
#include <vector>

#include "ros_conversions.h"
#include "transfusion_pose/debug_image.h"

namespace transfusion_pose {

ViewPublisher::ViewPublisher(ros::NodeHandle& nh, image_transport::ImageTransport& it,
                             std::string camera)
    : camera_(std::move(camera)),
      keypoints_(nh.advertise<Keypoints2D>(camera_ + "/keypoints", 5)),
      debug_(it.advertise(camera_ + "/debug_image", 1)),
      heatmap_(it.advertise(camera_ + "/heatmap_image", 1)) {}

Keypoints2D ViewPublisher::keypoints(const sensor_msgs::Image& image, const ViewOutput& out) const {
  Keypoints2D msg = toKeypoints(out.joints, out.crop, camera_, static_cast<int>(image.width),
                                static_cast<int>(image.height));
  msg.header = image.header;
  return msg;
}

Keypoints2D ViewPublisher::nobody(const sensor_msgs::Image& image) const {
  Keypoints2D msg = toKeypoints(std::vector<Joint2D>(kNumJoints), Crop(), camera_,
                                static_cast<int>(image.width), static_cast<int>(image.height));
  msg.crop = sensor_msgs::RegionOfInterest();
  msg.header = image.header;
  return msg;
}

void ViewPublisher::publishImages(const std_msgs::Header& header, const cv::Mat& image,
                                  const ViewOutput& out, const std::string& label,
                                  const NetworkMetadata& meta) {
  if (debug_.getNumSubscribers() > 0)
    debug_.publish(cv_bridge::CvImage(header, "bgr8", drawView(image, out, label)).toImageMsg());
  if (heatmap_.getNumSubscribers() > 0) {
    const cv::Mat blend = drawHeatmaps(image, out, meta);
    if (!blend.empty()) heatmap_.publish(cv_bridge::CvImage(header, "bgr8", blend).toImageMsg());
  }
}

}  // namespace transfusion_pose
