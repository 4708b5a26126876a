#include "transfusion_pose/debug_image.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {

cv::Mat drawView(const cv::Mat& image, const ViewOutput& view, const std::string& label) {
  cv::Mat canvas = image.clone();
  // Lines stay visible on large images.
  const double scale = std::max(1.0, std::max(image.cols, image.rows) / 640.0);
  const int thick = static_cast<int>(std::lround(2 * scale));
  const cv::Rect2d box = view.crop.box();
  cv::rectangle(canvas, cv::Point2d(box.x, box.y),
                cv::Point2d(box.x + box.width, box.y + box.height), cv::Scalar(0, 255, 0), thick);
  if (view.joints.size() == static_cast<size_t>(kNumJoints)) {
    auto point = [&](int j) { return cv::Point2d(view.joints[j].x, view.joints[j].y); };
    for (const auto& limb : limbs()) {
      if (!view.joints[limb.first].valid || !view.joints[limb.second].valid) continue;
      cv::line(canvas, point(limb.first), point(limb.second), cv::Scalar(255, 128, 0), thick,
               cv::LINE_AA);
    }
    for (int j = 0; j < kNumJoints; ++j)
      if (view.joints[j].valid)
        cv::circle(canvas, point(j), 2 * thick, cv::Scalar(0, 0, 255), -1, cv::LINE_AA);
  }
  cv::putText(canvas, label, cv::Point(8, static_cast<int>(20 * scale)), cv::FONT_HERSHEY_SIMPLEX,
              0.6 * scale, cv::Scalar(0, 255, 0), thick);
  return canvas;
}

cv::Mat drawHeatmaps(const cv::Mat& image, const ViewOutput& view, const NetworkMetadata& meta) {
  const int hm = meta.heatmapSize();
  if (hm <= 0 || view.heatmaps.size() != static_cast<size_t>(meta.channels) * hm * hm) return {};
  // The training targets' peak is 1: max over the H36M joints' channels is 0..1.
  cv::Mat peak(hm, hm, CV_32F, cv::Scalar(0));
  for (int channel : meta.union_to_h36m) {
    if (channel < 0 || channel >= meta.channels) continue;
    const cv::Mat map(
        hm, hm, CV_32F,
        const_cast<float*>(view.heatmaps.data()) + static_cast<size_t>(channel) * hm * hm);
    cv::max(peak, map, peak);
  }
  cv::Mat peak8, colour, resized, crop, blend;
  peak.convertTo(peak8, CV_8U, 255.0);  // saturates outside 0..1
  cv::applyColorMap(peak8, colour, cv::COLORMAP_JET);
  cv::resize(colour, resized, cv::Size(meta.image_size, meta.image_size), 0, 0, cv::INTER_NEAREST);
  view.crop.warp(image, crop);
  cv::addWeighted(crop, 0.5, resized, 0.5, 0.0, blend);
  return blend;
}

}  // namespace transfusion_pose
