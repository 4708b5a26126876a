// ImageInput: one camera's images as a message_filters source of sensor_msgs/Image, from
//   * image_transport (raw, or an installed plugin such as compressed), or
//   * a built-in sensor_msgs/CompressedImage subscription on <topic>/compressed decoded with
//     OpenCV, for platforms without the compressed_image_transport plugin (Debian 12).
// ~image_transport picks the transport; ~compressed_decoder (auto|plugin|opencv) picks who decodes
// "compressed": auto takes the plugin where it is installed, else the built-in decoder (one WARN
// line naming the missing package).
#pragma once

#include <cv_bridge/cv_bridge.h>
#include <image_transport/image_transport.h>
#include <image_transport/subscriber_filter.h>
#include <message_filters/simple_filter.h>
#include <ros/ros.h>
#include <sensor_msgs/CompressedImage.h>
#include <sensor_msgs/Image.h>

#include <algorithm>
#include <atomic>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace transfusion_pose {

enum class CompressedDecoder { kAuto, kPlugin, kOpenCv };

inline CompressedDecoder parseCompressedDecoder(const std::string& name) {
  if (name == "auto") return CompressedDecoder::kAuto;
  if (name == "plugin") return CompressedDecoder::kPlugin;
  if (name == "opencv") return CompressedDecoder::kOpenCv;
  throw std::invalid_argument("compressed_decoder: expected auto, plugin or opencv, got '" + name +
                              "'");
}

inline const char* compressedDecoderName(CompressedDecoder decoder) {
  switch (decoder) {
    case CompressedDecoder::kAuto:
      return "auto";
    case CompressedDecoder::kPlugin:
      return "plugin";
    case CompressedDecoder::kOpenCv:
      return "opencv";
  }
  return "auto";
}

inline bool transportInstalled(const image_transport::ImageTransport& it,
                               const std::string& transport) {
  const std::vector<std::string> loadable = it.getLoadableTransports();
  return std::find(loadable.begin(), loadable.end(), "image_transport/" + transport) !=
         loadable.end();
}

// The package that provides an image_transport plugin, as Debian/Ubuntu name it.
inline std::string transportPackage(const std::string& transport) {
  std::string dashed = transport;
  std::replace(dashed.begin(), dashed.end(), '_', '-');
  return transport + "_image_transport (ros-noetic-" + dashed + "-image-transport)";
}

// True when `transport` goes through the built-in decoder here; throws (naming the missing
// package) when the transport cannot be had at all.
inline bool useBuiltInDecoder(const image_transport::ImageTransport& it,
                              const std::string& transport, CompressedDecoder decoder) {
  const bool compressed = transport == "compressed";
  if (!compressed && decoder == CompressedDecoder::kOpenCv)
    throw std::invalid_argument(
        "compressed_decoder: opencv decodes only image_transport "
        "'compressed', not '" +
        transport + "'");
  if (transport == "raw") return false;
  if (compressed && decoder == CompressedDecoder::kOpenCv) return true;
  if (transportInstalled(it, transport)) return false;
  if (compressed && decoder == CompressedDecoder::kAuto) return true;
  throw std::runtime_error(
      "image_transport: the '" + transport + "' plugin is not installed (package " +
      transportPackage(transport) + ")" +
      (compressed ? "; compressed_decoder:=auto or opencv decodes it built in" : ""));
}

// Two, not one: the camera callbacks of a pair share the nodelet's queue thread, so a one-deep
// queue lost one camera's frame of an instant whenever a callback stalled.
constexpr uint32_t kCameraQueue = 2;

class ImageInput : public message_filters::SimpleFilter<sensor_msgs::Image> {
 public:
  void subscribe(image_transport::ImageTransport& it, ros::NodeHandle& nh, const std::string& topic,
                 const std::string& transport, bool built_in, const ros::NodeHandle& pnh) {
    topic_ = nh.resolveName(topic);
    if (built_in) {
      compressed_ = nh.subscribe<sensor_msgs::CompressedImage>(topic + "/compressed", kCameraQueue,
                                                               &ImageInput::onCompressed, this);
      return;
    }
    plugin_.subscribe(it, topic, kCameraQueue, image_transport::TransportHints(transport, {}, pnh));
    plugin_.registerCallback(
        [this](const sensor_msgs::ImageConstPtr& image) { this->signalMessage(image); });
  }
  void unsubscribe() {
    plugin_.unsubscribe();
    compressed_.shutdown();
  }
  uint64_t decodeFailures() const { return decode_failures_; }

 private:
  void onCompressed(const sensor_msgs::CompressedImageConstPtr& msg) {
    cv::Mat bgr;
    try {
      if (msg->format.find("compressedDepth") == std::string::npos)
        bgr = cv::imdecode(msg->data, cv::IMREAD_COLOR);
    } catch (const cv::Exception&) {
      bgr.release();
    }
    if (bgr.empty()) {
      ++decode_failures_;
      ROS_ERROR_THROTTLE(5.0, "%s/compressed: cannot decode a '%s' image (%zu bytes); dropped",
                         topic_.c_str(), msg->format.c_str(), msg->data.size());
      return;
    }
    signalMessage(cv_bridge::CvImage(msg->header, "bgr8", bgr).toImageMsg());
  }

  std::string topic_;
  image_transport::SubscriberFilter plugin_;
  ros::Subscriber compressed_;
  std::atomic<uint64_t> decode_failures_{0};
};

}  // namespace transfusion_pose
